"""The write transaction: files staged beside their destinations, then published together.

Files are written as one transaction (``Staging``): each to a hidden folder beside its
destination, under its own name, then all published at once with ``os.link``, which fails when
the name exists, so the no-overwrite check and the write are one step and two writers of one
output cannot both succeed. A failure, an interrupt or SIGTERM before the end takes back what
was published and leaves nothing behind. ``write`` builds its verified writes on it; the CLI
stages the mark record (and heatmap) with the mesh.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import signal
import tempfile
from collections.abc import Iterable
from pathlib import Path

from ..core.errors import MeshFormatError, MeshmarkError, OutputExistsError

__all__ = ["STAGE_PREFIX", "STAGE_SUFFIX", "Staging"]


#: The staging folders' names: hidden, and marked as temporary (``.tmp``).
STAGE_PREFIX, STAGE_SUFFIX = ".meshmark-", ".tmp"
#: ``os.link`` errors meaning the filesystem has no hard links (then: reserve, then rename).
_NO_LINKS = {errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK, errno.ENOSYS}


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
