"""Writing: atomic, never over the input, keeping the template file's layout."""

from __future__ import annotations

import os
import struct
import tempfile
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError, MeshGeometryError, OutputExistsError
from ..mesh import Mesh
from .formats import FORMATS
from .rows import PositionMap


def check_output_path(path: Path, template: Path | None, force: bool) -> None:
    """Raise unless ``path`` may be written: a supported suffix, not the template, absent
    (or ``force``), in an existing folder. Callers check before doing the work."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise MeshFormatError(f"{path}: unsupported output extension {path.suffix!r}")
    if template is not None and path.exists() and os.path.samefile(path, template):
        raise OutputExistsError(f"{path}: refusing to overwrite the input file")
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists (pass force=True / --force to replace it)")
    if not path.parent.exists():
        raise MeshFormatError(f"{path.parent}: output folder does not exist")


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a mesh is not a secret
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _plain_bytes(mesh: Mesh, suffix: str) -> bytes:
    import trimesh

    out = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    data = out.export(file_type=suffix.lstrip("."))
    return data if isinstance(data, bytes) else data.encode()


def _template_bytes(mesh: Mesh, template: Path, original: Mesh) -> bytes:
    pmap = PositionMap(np.asarray(original.vertices, np.float64), mesh.vertices)
    raw = template.read_bytes()
    try:
        return FORMATS[template.suffix.lower()].rewrite(raw, pmap, template)
    except MeshFormatError:
        raise
    except (ValueError, IndexError, UnicodeDecodeError, struct.error) as exc:
        raise MeshFormatError(f"{template}: could not rewrite the template ({exc})") from None


def save_mesh(
    mesh: Mesh,
    path: str | os.PathLike,
    *,
    template: str | os.PathLike | None = None,
    original: Mesh | None = None,
    force: bool = False,
) -> Path:
    """Write ``mesh`` atomically.

    With ``template`` (the file ``original`` was loaded from), the template's bytes are copied
    and only the coordinates of its vertex rows change: each row takes the new position of the
    unique vertex it was merged into. The output keeps the template's format. Without a
    template, trimesh writes a plain file in the format of ``path``'s extension.

    Args:
        mesh: mesh to write; with a template, on the same unique vertices as ``original``.
        path: output file. Never the template itself.
        template: the input file whose layout to keep.
        original: the mesh as loaded from ``template`` (loaded again if omitted).
        force: replace an existing output file.

    Raises:
        OutputExistsError: ``path`` is the template, or exists and ``force`` is false.
        MeshFormatError: the template cannot be rewritten.
    """
    path = Path(path)
    tpl = Path(template) if template is not None else None
    check_output_path(path, tpl, force)
    verts = np.asarray(mesh.vertices, np.float64)
    if not np.all(np.isfinite(verts)):
        raise MeshGeometryError("refusing to write a mesh with NaN or Inf coordinates")
    mesh = Mesh(verts, np.asarray(mesh.faces))
    if tpl is None:
        atomic_write_bytes(path, _plain_bytes(mesh, path.suffix.lower()))
        return path
    if tpl.suffix.lower() != path.suffix.lower():
        raise MeshFormatError(
            f"output {path.name} must keep the input's format ({tpl.suffix}) to keep its layout"
        )
    if original is None:
        from .read import load_mesh

        original = load_mesh(tpl)
    atomic_write_bytes(path, _template_bytes(mesh, tpl, original))
    return path
