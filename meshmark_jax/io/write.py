"""Writing: atomic, never over the input, keeping the template's layout, verified on reading.

Every write is checked before it is kept: the new file is read back with ``load_mesh`` (the
reader the detector uses) and its triangles' corners are compared with the mesh that was meant
to be written, within the format's precision (``Format.precision``). A mismatch raises
``WriteVerificationError`` and leaves nothing behind: the output (and any ``.bin`` written beside
it) is removed, the input untouched.

Files are written as one transaction (``staging.Staging``, also importable from here): each
to a hidden folder beside its destination, under its own name, then all published at once with
``os.link``, which fails when the name exists, so the no-overwrite check and the write are one
step and two writers of one output cannot both succeed. A failure, an interrupt or SIGTERM
before the end takes back what was published and leaves nothing behind.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..core.errors import (
    MeshFormatError,
    MeshGeometryError,
    MeshmarkError,
    OutputExistsError,
    WriteVerificationError,
)
from ..core.mesh import Mesh
from .formats import FORMATS, Format
from .read import load_mesh
from .rows import PositionMap, Written
from .staging import Staging

__all__ = [
    "Staging",
    "atomic_write_bytes",
    "check_output_path",
    "is_conversion",
    "save_mesh",
    "stage_verified",
    "verify_written",
    "write_verified",
]


def check_output_path(path: Path, template: Path | None, force: bool) -> None:
    """Raise unless ``path`` may be written: a supported suffix, not the template, absent
    (or ``force``), in an existing folder, and (same format) a template that can be rewritten.
    Callers check before doing the work."""
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise MeshFormatError(f"{path}: unsupported output extension {path.suffix!r}")
    if template is not None and path.exists() and os.path.samefile(path, template):
        raise OutputExistsError(f"{path}: refusing to overwrite the input file")
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists (pass force=True / --force to replace it)")
    if not path.parent.exists():
        raise MeshFormatError(f"{path.parent}: output folder does not exist")
    template = Path(template) if template is not None else None
    if template is None or is_conversion(template, path) or fmt.check_template is None:
        return
    try:
        fmt.check_template(template, template.read_bytes(), path, force)
    except OutputExistsError:
        raise
    except MeshFormatError as exc:
        raise MeshFormatError(f"{template}: {exc}") from None
    except (OSError, ValueError, KeyError, IndexError, TypeError) as exc:
        raise MeshFormatError(f"{template}: cannot be rewritten ({exc})") from None


def is_conversion(template: Path | None, path: Path) -> bool:
    """True when writing ``path`` from ``template`` changes the format (a plain file is written)."""
    return template is not None and Path(template).suffix.lower() != Path(path).suffix.lower()


def atomic_write_bytes(path: str | os.PathLike, data: bytes, verify=None) -> None:
    """Write ``data`` to ``path`` through a staged file in the same folder and a rename.

    Args:
        path: the destination (replaced if it exists).
        data: its bytes.
        verify: optional callable given the staged file's path (same name, so same suffix)
            before the rename; an exception from it removes the staged file and propagates.
    """
    with Staging() as staging:
        staged = staging.write_bytes(path, data)
        if verify is not None:
            verify(staged)
        staging.publish(force=True)


def _plain_bytes(mesh: Mesh, fmt: Format, suffix: str) -> Written:
    import trimesh

    out = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    data = out.export(file_type=suffix.lstrip("."), **dict(fmt.export_options))
    if isinstance(data, dict):  # glTF: one file, buffers embedded
        data = next(v for k, v in data.items() if k.endswith(suffix))
    return Written(data if isinstance(data, bytes) else data.encode())


def _template_bytes(mesh: Mesh, template: Path, original: Mesh, path: Path) -> Written:
    pmap = PositionMap(np.asarray(original.vertices, np.float64), mesh.vertices)
    raw = template.read_bytes()
    try:
        return FORMATS[template.suffix.lower()].rewrite(raw, pmap, template, path)
    except MeshFormatError:
        raise
    except (ValueError, IndexError, KeyError, TypeError, UnicodeDecodeError, struct.error) as exc:
        raise MeshFormatError(f"{template}: could not rewrite the template ({exc})") from None


def verify_written(tmp: Path, mesh: Mesh, path: Path) -> Mesh:
    """Read ``tmp`` back with ``load_mesh`` and check it holds ``mesh``'s triangles.

    Returns:
        The mesh read back.

    Raises:
        WriteVerificationError: unreadable, other faces, or corners off by more than the
            format's precision times the largest coordinate.
    """
    try:
        back = load_mesh(tmp)
    except MeshmarkError as exc:
        reason = str(exc).replace(str(tmp), str(path))
        raise WriteVerificationError(
            f"{path}: the written file does not read back ({reason})"
        ) from None
    want = mesh.vertices[mesh.faces]
    got = back.vertices[back.faces]
    if got.shape != want.shape:
        raise WriteVerificationError(
            f"{path}: the written file reads back with {back.n_faces} faces, not {mesh.n_faces}"
        )
    tol = FORMATS[path.suffix.lower()].precision * max(float(np.abs(want).max()), 1e-300)
    err = float(np.abs(got - want).max()) if want.size else 0.0
    if not err <= tol:
        raise WriteVerificationError(
            f"{path}: the written file reads back up to {err:.3g} away from the mesh written "
            f"(tolerance {tol:.3g}); nothing kept"
        )
    return back


def stage_verified(
    staging: Staging,
    mesh: Mesh,
    path: str | os.PathLike,
    *,
    template: str | os.PathLike | None = None,
    original: Mesh | None = None,
    force: bool = False,
    accept: Callable[[Mesh], None] | None = None,
) -> Mesh:
    """``write_verified`` up to, not including, publication: the file (and any companion
    ``.bin``) is written into ``staging``, read back and checked; ``staging.publish`` then puts
    it in place with whatever else was staged (the CLI stages the mark record with it).

    Returns:
        The staged file as ``load_mesh`` reads it.
    """
    path = Path(path)
    tpl = Path(template) if template is not None else None
    check_output_path(path, tpl, force)
    verts = np.asarray(mesh.vertices, np.float64)
    if not np.all(np.isfinite(verts)):
        raise MeshGeometryError("refusing to write a mesh with NaN or Inf coordinates")
    mesh = Mesh(verts, np.asarray(mesh.faces, np.int64))
    if tpl is None or is_conversion(tpl, path):
        written = _plain_bytes(mesh, FORMATS[path.suffix.lower()], path.suffix.lower())
    else:
        if original is None:
            original = load_mesh(tpl)
        written = _template_bytes(mesh, tpl, original, path)
    for companion, data in written.companions:
        staging.write_bytes(companion, data)
    staged = staging.write_bytes(path, written.data)
    back = verify_written(staged, mesh, path)
    if accept is not None:
        accept(back)
    return back


def write_verified(
    mesh: Mesh,
    path: str | os.PathLike,
    *,
    template: str | os.PathLike | None = None,
    original: Mesh | None = None,
    force: bool = False,
    accept: Callable[[Mesh], None] | None = None,
) -> Mesh:
    """``save_mesh``, returning the mesh read back from the written file.

    Args:
        mesh, path, template, original, force: as for ``save_mesh``.
        accept: optional last check given the mesh read back, before the file is kept; an
            exception from it removes everything written (the CLI runs its self-check here).

    Returns:
        The written file as ``load_mesh`` reads it (what ``detect`` will see).
    """
    with Staging() as staging:
        back = stage_verified(
            staging, mesh, path, template=template, original=original, force=force, accept=accept
        )
        staging.publish(force=force)
    return back


def save_mesh(
    mesh: Mesh,
    path: str | os.PathLike,
    *,
    template: str | os.PathLike | None = None,
    original: Mesh | None = None,
    force: bool = False,
) -> Path:
    """Write ``mesh`` atomically and check that the file reads back as ``mesh``.

    With ``template`` (the file ``original`` was loaded from) in the same format as ``path``,
    the template's bytes are copied and only the coordinates of its vertex rows change: each
    row takes the new position of the unique vertex it was merged into. Without a template, or
    when ``path``'s suffix names another format (a conversion), trimesh writes a plain file of
    ``path``'s format (positions and triangles only). Either way the written file is read back
    with ``load_mesh`` and compared with ``mesh`` before it is kept.

    Args:
        mesh: mesh to write; with a template, on the same unique vertices as ``original``.
        path: output file. Never the template itself.
        template: the input file whose layout to keep.
        original: the mesh as loaded from ``template`` (loaded again if omitted).
        force: replace an existing output file.

    Raises:
        OutputExistsError: ``path`` is the template, or exists and ``force`` is false.
        MeshFormatError: the template cannot be rewritten.
        WriteVerificationError: the written file did not read back as ``mesh`` (removed).
    """
    write_verified(mesh, path, template=template, original=original, force=force)
    return Path(path)
