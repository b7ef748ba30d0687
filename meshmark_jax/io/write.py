"""Writing: atomic, never over the input, keeping the template's layout, verified on reading.

Every write is checked before it is kept: the new file is read back with ``load_mesh`` (the
reader the detector uses) and its triangles' corners are compared with the mesh that was meant
to be written, within the format's precision (``Format.precision``). A mismatch raises
``WriteVerificationError`` and leaves nothing behind: the output (and any ``.bin`` written beside
it) is removed, the input untouched.

Files are written as one transaction (``Staging``): each to a hidden folder beside its
destination, under its own name, then all published at once with ``os.link``, which fails when
the name exists, so the no-overwrite check and the write are one step and two writers of one
output cannot both succeed. A failure, an interrupt or SIGTERM before the end takes back what
was published and leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import signal
import struct
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from ..errors import (
    MeshFormatError,
    MeshGeometryError,
    MeshmarkError,
    OutputExistsError,
    WriteVerificationError,
)
from ..mesh import Mesh
from .formats import FORMATS, Format
from .read import load_mesh
from .rows import PositionMap, Written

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


#: The staging folders' names: hidden, and marked as temporary (``.tmp``).
STAGE_PREFIX, STAGE_SUFFIX = ".meshmark-", ".tmp"
#: ``os.link`` errors meaning the filesystem has no hard links (then: reserve, then rename).
_NO_LINKS = {errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK,
             errno.ENOSYS}  # fmt: skip


def _write_file(path: Path, data: bytes) -> None:
    """Create ``path`` (it must not exist) with mode 0666 less the umask, write, fsync."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    with open(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM (delivered after the block) so that a few renames are not
    cut halfway; a no-op where the platform has no ``pthread_sigmask``."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


class Staging:
    """Files written beside their destinations, then published together or not at all.

    Each destination's bytes go to a hidden folder (``.meshmark-XXXX.tmp``) made in the
    destination's folder, under the destination's own name, so that a file can be read back
    (a glTF's relative ``.bin`` resolves) before it is published. ``publish`` then puts every
    file in place, in the order staged:

    - without ``force`` with ``os.link(staged, destination)``, which fails if the name exists:
      the no-overwrite check is the write itself (on a filesystem without hard links, the
      name is reserved with ``O_CREAT | O_EXCL`` and the file renamed over it);
    - with ``force`` with ``os.replace``, keeping a link to any file it replaces.

    If a step fails, what was published is taken back (new files removed, replaced ones
    restored; a file someone else put there meanwhile is left alone) and the error propagates.
    SIGINT and SIGTERM are held while publishing. Leaving the ``with`` block removes the
    staging folders, so an exception or interrupt before ``publish`` leaves nothing behind.

    Example::

        with Staging() as staging:
            staging.write_bytes(out, data)
            staging.write_bytes(record, text)
            staging.publish()
    """

    def __init__(self) -> None:
        self._folders: dict[str, Path] = {}
        self._staged: dict[Path, Path] = {}  # destination -> staged file, in staging order

    def __enter__(self) -> Staging:
        return self

    def __exit__(self, *exc) -> None:
        self.discard()

    def prepare(self, destinations: Iterable[str | os.PathLike]) -> None:
        """Make the staging folders now: a check, before any work, that each destination's
        folder exists and can be written."""
        for destination in destinations:
            self._folder(Path(destination))

    def _folder(self, destination: Path) -> Path:
        parent = destination.parent
        slot = os.path.realpath(parent)
        if slot not in self._folders:
            if not parent.is_dir():
                raise MeshFormatError(f"{parent}: output folder does not exist")
            try:
                made = tempfile.mkdtemp(prefix=STAGE_PREFIX, suffix=STAGE_SUFFIX, dir=parent)
            except OSError as exc:
                raise MeshFormatError(
                    f"{parent}: cannot write in this folder ({exc.strerror or exc})"
                ) from None
            self._folders[slot] = Path(made)
        return self._folders[slot]

    def path(self, destination: str | os.PathLike) -> Path:
        """The staged file for ``destination`` (not created: write it there yourself)."""
        destination = Path(destination)
        if destination in self._staged:
            raise MeshmarkError(f"{destination}: staged twice")
        staged = self._folder(destination) / destination.name
        self._staged[destination] = staged
        return staged

    def staged(self, destination: str | os.PathLike) -> Path:
        """The staged file of a destination already staged."""
        return self._staged[Path(destination)]

    def write_bytes(self, destination: str | os.PathLike, data: bytes) -> Path:
        """Write ``data`` as the staged ``destination``; returns the staged path.

        Raises:
            MeshFormatError: the file could not be written (full disk, ...), naming
                ``destination``.
        """
        staged = self.path(destination)
        try:
            _write_file(staged, data)
        except OSError as exc:
            raise MeshFormatError(
                f"{destination}: could not be written ({exc.strerror or exc}); nothing written"
            ) from None
        return staged

    def publish(self, force: bool = False) -> None:
        """Put every staged file in place, or none (see the class docstring).

        Raises:
            OutputExistsError: a destination exists (without ``force``), perhaps written by
                another process while this one worked.
            MeshFormatError: a destination could not be written.
        """
        done: list[tuple[Path, tuple[int, int], Path | None]] = []
        with _signals_held():
            try:
                for destination, staged in self._staged.items():
                    st = os.stat(staged)
                    backup = _put(staged, destination, force)
                    done.append((destination, (st.st_dev, st.st_ino), backup))
            except BaseException as exc:
                for destination, identity, backup in reversed(done):
                    _take_back(destination, identity, backup)
                if isinstance(exc, FileExistsError):
                    raise OutputExistsError(
                        f"{exc.filename}: exists (it appeared while this ran; pass force=True "
                        "/ --force to replace it); nothing written"
                    ) from None
                if isinstance(exc, OSError):
                    raise MeshFormatError(
                        f"{exc.filename}: could not be written ({exc.strerror or exc}); "
                        "nothing written"
                    ) from None
                raise

    def discard(self) -> None:
        """Remove the staging folders (after ``publish``, only extra links to the files)."""
        with _signals_held():
            for folder in self._folders.values():
                shutil.rmtree(folder, ignore_errors=True)
            self._folders.clear()
            self._staged.clear()


def _put(staged: Path, destination: Path, force: bool) -> Path | None:
    """Publish one file; returns the link kept to a file it replaced (``force``), or None."""
    if force:
        backup = None
        if os.path.lexists(destination):
            backup = staged.with_name(staged.name + ".replaced")
            try:
                os.link(destination, backup, follow_symlinks=False)
            except OSError:
                backup = None  # no hard links here (or a folder): cannot restore it
        try:
            os.replace(staged, destination)
        except OSError as exc:
            raise _named(exc, destination) from None
        return backup
    try:
        os.link(staged, destination)
        return None
    except OSError as exc:
        if exc.errno not in _NO_LINKS:
            raise _named(exc, destination) from None
    try:
        os.close(os.open(destination, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        os.replace(staged, destination)
    except OSError as exc:
        raise _named(exc, destination) from None
    return None


def _named(exc: OSError, path: Path) -> OSError:
    return type(exc)(exc.errno, exc.strerror, str(path))


def _take_back(destination: Path, identity: tuple[int, int], backup: Path | None) -> None:
    """Undo one publication, if ``destination`` is still the file published."""
    try:
        st = os.stat(destination, follow_symlinks=False)
    except OSError:
        return
    if (st.st_dev, st.st_ino) != identity:
        return  # someone else's file now: leave it
    with contextlib.suppress(OSError):
        if backup is not None:
            os.replace(backup, destination)
        else:
            os.unlink(destination)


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
        back = stage_verified(staging, mesh, path, template=template, original=original,
                              force=force, accept=accept)  # fmt: skip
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
