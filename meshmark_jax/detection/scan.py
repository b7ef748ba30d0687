"""Collection scans: every registered key against every mesh of a folder tree.

The job of a model marketplace or an archive checking its files for its owners' marks. Each
file is loaded and analysed once, then ``detect_many`` scores it against all keys (the key
schedules are built once per scan, not per file). Results stream out one row per
(file, key) as files finish; a file that cannot be read or analysed gives one error row and
the scan goes on.

Three engines: in-process (``workers=1``), a local ``ProcessPoolExecutor`` (``workers=N``,
spawned processes, since JAX must not be forked), or an existing Dask distributed cluster
(``scheduler="tcp://host:port"``; needs ``pip install "meshmark-jax[dask]"``). Workers are
sent absolute paths, made on the client (a Dask worker runs in its own folder, and must see
the files at the same paths); rows name each file as it was given.

KEYFILE format (UTF-8 text, one key per line; blank lines and lines starting with ``#`` are
ignored):

    path/to/owner.key                 a key file written by 'meshmark keygen' (relative paths
                                      are taken from the KEYFILE's folder); named by its stem
    alice<TAB>0123...ef               a name, a TAB, then the 64 hex digits of 32 raw bytes

A KEYFILE holding hex lines holds secrets: keep it mode 0600 (``add_keys`` writes it so).
Rows name keys by their name and public fingerprint, never by their material.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
import warnings
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import NamedTuple, TextIO

import numpy as np

from ..core.errors import MeshmarkError, MissingExtraError, SecretError
from ..core.keys import Key, LabelledIntervals, stack_intervals
from ..core.params import Params
from ..io.formats import SUPPORTED_SUFFIXES

__all__ = [
    "COLUMNS",
    "MESH_SUFFIXES",
    "add_keys",
    "find_meshes",
    "format_for",
    "NamedKey",
    "read_keyfile",
    "rows_to_text",
    "RowWriter",
    "scan",
    "scan_file",
]

#: File suffixes a folder walk picks up (case-insensitive): the ones the loader reads.
MESH_SUFFIXES = SUPPORTED_SUFFIXES
#: Columns of a result row, in CSV order.
COLUMNS = (
    "file",
    "vertices",
    "key",
    "fingerprint",
    "z",
    "p_value",
    "watermarked",
    "carrier",
    "n_intervals",
    "ratio",
    "seconds",
    "note",
    "error",
)


class NamedKey(NamedTuple):
    """A key and the public name it is reported under (``repr`` hides the material)."""

    name: str
    key: Key


# ---------------------------------------------------------------- keys


def read_keyfile(path: str | os.PathLike) -> list[NamedKey]:
    """Read a KEYFILE (format in the module docstring).

    Raises:
        SecretError: unreadable file, a bad line (its number is given, never its text), an
            empty list, or two keys with one name.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise SecretError(f"{path}: cannot read key list ({exc.__class__.__name__})") from None
    out: list[NamedKey] = []
    for number, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if "\t" in line:
            name, _, hexdigits = (part.strip() for part in line.partition("\t"))
            try:
                material = bytes.fromhex(hexdigits)
            except ValueError:
                material = b""
            if not name or len(material) != 32:
                raise SecretError(f"{path}, line {number}: expected NAME<TAB>64 hex digits")
            out.append(NamedKey(name, Key(material)))
        else:
            key_path = Path(line).expanduser()
            key_path = key_path if key_path.is_absolute() else path.parent / key_path
            out.append(NamedKey(key_path.stem, Key.from_file(key_path)))
    if not out:
        raise SecretError(f"{path}: the key list holds no keys")
    names = [k.name for k in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SecretError(f"{path}: key names must be unique, repeated: {', '.join(dup)}")
    return out


def add_keys(keyfile: str | os.PathLike, keys: Iterable[NamedKey]) -> Path:
    """Append ``NAME<TAB>hex`` lines to a KEYFILE, creating it with mode 0600."""
    keyfile = Path(keyfile)
    lines = []
    for item in keys:
        if not item.name or any(c in item.name for c in "\t\r\n") or item.name.startswith("#"):
            raise SecretError(f"a key name must be one line without tabs, got {item.name!r}")
        lines.append(f"{item.name}\t{item.key.material.hex()}\n")
    fd = os.open(keyfile, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    with os.fdopen(fd, "a", encoding="utf-8") as fh:
        fh.writelines(lines)
    os.chmod(keyfile, 0o600)
    return keyfile


# ---------------------------------------------------------------- files


def find_meshes(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Mesh files under ``paths``: folders are walked (sorted, ``MESH_SUFFIXES`` only),
    files named explicitly are kept whatever their suffix; duplicates dropped."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            for root, dirs, files in os.walk(p):
                dirs.sort()
                found += [
                    Path(root) / f for f in sorted(files) if Path(f).suffix.lower() in MESH_SUFFIXES
                ]
        else:
            found.append(p)
    seen, out = set(), []
    for f in found:
        if f not in seen:
            seen.add(f)
            out.append(f)
    return out


def _error_row(path: Path, message: str, seconds: float) -> dict:
    row = dict.fromkeys(COLUMNS)
    row.update(file=str(path), seconds=seconds, error=message)
    return row


def scan_file(
    path: str | os.PathLike,
    intervals: LabelledIntervals,
    names: Sequence[str],
    fingerprints: Sequence[str],
    params: Params,
    search: str | bool = "robust",
    finish=None,
) -> list[dict]:
    """Rows of one file against every key (``intervals`` stacked ``(K, M)``, pure NumPy).

    Never raises for a bad file: a ``MeshmarkError``, ``OSError`` or other failure of
    loading or analysis gives a single row whose ``error`` says what went wrong.
    ``search`` is ``detect``'s (the frames tested; ``search.py``). ``finish``: a picklable
    ``finish(mesh, batch, search) -> DetectionBatch`` that adds another carrier's evidence
    to the interval carrier's (``carriers.default.SurfacePart``; None: the intervals alone),
    or, where ``finish.whole`` is true, ``finish(mesh, None, search)`` alone, which tests
    the interval carrier too (``carriers.default.PairAffinePart``).
    """
    from ..core.analysis import analyse
    from ..io import load_mesh
    from .detect import IllConditionedAxisWarning, detect_many

    path = Path(path)
    t0 = time.perf_counter()
    try:
        mesh = load_mesh(path)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", IllConditionedAxisWarning)
            # padded to size buckets: files of similar size share one compilation
            if getattr(finish, "whole", False):  # the finish tests every part itself
                batch = finish(mesh, None, search)
            elif search in (False, "off"):
                batch = detect_many(analyse(mesh, params, pad=True), intervals, params)
            else:
                batch = detect_many(mesh, intervals, params, search=search, pad=True)
            if finish is not None and not getattr(finish, "whole", False):
                batch = finish(mesh, batch, search)
    except (MeshmarkError, OSError) as exc:
        return [_error_row(path, str(exc), time.perf_counter() - t0)]
    except Exception as exc:  # noqa: BLE001 - a scan reports any failure and goes on
        return [_error_row(path, f"{exc.__class__.__name__}: {exc}", time.perf_counter() - t0)]
    note = (
        "ill-conditioned principal axis"
        if any(issubclass(w.category, IllConditionedAxisWarning) for w in caught)
        else None
    )
    seconds = time.perf_counter() - t0
    return [
        {
            "file": str(path),
            "vertices": mesh.n_vertices,
            "key": name,
            "fingerprint": fp,
            "z": float(batch.z[i]),
            "p_value": float(batch.p_value[i]),
            "watermarked": bool(batch.watermarked[i]),
            "carrier": "intervals" if batch.carrier is None else str(batch.carrier[i]),
            "n_intervals": int(batch.n_intervals[i]),
            "ratio": float(batch.ratio[i]),
            "seconds": seconds,
            "note": note,
            "error": None,
        }
        for i, (name, fp) in enumerate(zip(names, fingerprints, strict=True))
    ]


# worker-process state of the process pool: the key schedules, sent once per process
_WORKER_STATE: tuple | None = None


def _init_worker(intervals, names, fingerprints, params, search="robust", finish=None) -> None:
    global _WORKER_STATE
    from ..core.compile_cache import enable_from_environment

    enable_from_environment()  # the command line's cache choice, passed on by environment
    _WORKER_STATE = (intervals, names, fingerprints, params, search, finish)


def _scan_in_worker(path: str) -> list[dict]:
    return scan_file(path, *_WORKER_STATE)


def scan(
    paths: Iterable[str | os.PathLike],
    keys: Sequence[NamedKey | Key],
    params: Params | None = None,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: TextIO | None = None,
    search: str | bool = "robust",
    finish=None,
) -> Iterator[dict]:
    """Scan mesh files (folders walked) for every key; yields rows as files finish.

    Args:
        paths: files and folders.
        keys: ``NamedKey``s (or bare ``Key``s, named by fingerprint).
        params: scheme settings (must match the embedding's); ``Params()`` if omitted.
        workers: local processes (1: in this process).
        scheduler: address of a Dask distributed scheduler; overrides ``workers``.
        progress: a stream for a plain-text progress bar (e.g. ``sys.stderr``), or None.
        search: the frames tested, as for ``detect`` (default ``"robust"``).
        finish: ``scan_file``'s (``carriers.default.scan`` passes the default detector's).

    Yields:
        dicts with the fields of ``COLUMNS``: one per (file, key), or one with ``error`` per
        file that failed.
    """
    params = params or Params()
    named = [k if isinstance(k, NamedKey) else _named(Key.from_secret(k)) for k in keys]
    if not named:
        raise SecretError("no keys to scan for")
    typed = [str(f) for f in find_meshes(paths)]
    # workers read absolute paths (a Dask worker runs in its own folder, often on another
    # host sharing the files); rows name each file as it was typed
    files = [os.path.abspath(f) for f in typed]
    as_typed = dict(zip(files, typed, strict=True))
    intervals = stack_intervals([k.key for k in named], params)
    names = [k.name for k in named]
    fps = [k.key.fingerprint for k in named]
    bar = _FileBar(len(files), progress)
    shared = (intervals, names, fps, params, search, finish)
    if scheduler is not None:
        results = _dask_results(scheduler, files, shared)
    elif workers > 1 and len(files) > 1:
        results = _pool_results(workers, files, shared)
    else:
        results = (scan_file(f, *shared) for f in files)
    try:
        for rows in results:
            bar.update(error=rows[0]["error"] is not None)
            for row in rows:
                yield _as_typed(row, as_typed)
    finally:
        bar.close()


def _as_typed(row: dict, as_typed: dict[str, str]) -> dict:
    """The row with its file named as typed (and so in its error message)."""
    path = row["file"]
    typed = as_typed.get(path, path)
    if typed == path:
        return row
    out = dict(row, file=typed)
    if out["error"]:
        out["error"] = out["error"].replace(path, typed)
    return out


def _named(key: Key) -> NamedKey:
    return NamedKey(key.fingerprint, key)


def _pool_results(workers, files, shared: tuple) -> Iterator[list[dict]]:
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # JAX is multithreaded: never fork it
    with ProcessPoolExecutor(
        max_workers=min(workers, len(files)),
        mp_context=ctx,
        initializer=_init_worker,
        initargs=shared,
    ) as pool:
        futures = [pool.submit(_scan_in_worker, f) for f in files]
        for fut in as_completed(futures):
            yield fut.result()


def _dask_results(address, files, shared: tuple) -> Iterator[list[dict]]:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise MissingExtraError(
            "--scheduler needs Dask distributed: pip install 'meshmark-jax[dask]'"
        ) from None
    with Client(address) as client:
        # a list of one item: scatter sends the tuple whole, once to every worker
        [sent] = client.scatter([shared], broadcast=True)
        futures = [client.submit(_scan_with, f, sent, pure=False) for f in files]
        for fut in dask_completed(futures):
            yield fut.result()


def _scan_with(path: str, shared: tuple) -> list[dict]:
    return scan_file(path, *shared)


class _FileBar:
    """A one-line text progress bar (``\\r``-rewritten on a terminal, lines otherwise)."""

    def __init__(self, total: int, stream: TextIO | None, width: int = 30):
        self.total, self.stream, self.width = total, stream, width
        self.done = self.errors = 0
        self.t0 = time.perf_counter()
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())

    def update(self, error: bool = False) -> None:
        self.done += 1
        self.errors += int(error)
        if self.stream is None:
            return
        filled = self.width * self.done // max(self.total, 1)
        rate = self.done / max(time.perf_counter() - self.t0, 1e-9)
        text = (
            f"[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} files"
            f"  {rate:.2f} files/s  {self.errors} errors"
        )
        self.stream.write(("\r" + text) if self.tty else (text + "\n"))
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None and self.tty and self.done:
            self.stream.write("\n")
            self.stream.flush()


# ---------------------------------------------------------------- output


class RowWriter:
    """Stream rows to CSV (header first) or JSON lines, flushing after every file."""

    def __init__(self, stream: TextIO, fmt: str):
        if fmt not in ("csv", "json"):
            raise MeshmarkError(f"output format must be csv or json, got {fmt!r}")
        self.stream, self.fmt = stream, fmt
        self._csv = None
        if fmt == "csv":
            self._csv = csv.DictWriter(stream, fieldnames=COLUMNS, extrasaction="ignore")
            self._csv.writeheader()

    def write(self, rows: Iterable[dict]) -> None:
        for row in rows:
            if self._csv is not None:
                self._csv.writerow({k: ("" if v is None else v) for k, v in row.items()})
            else:
                self.stream.write(json.dumps(_jsonable(row)) + "\n")
        self.stream.flush()


def _jsonable(row: dict) -> dict:
    out = {}
    for k, v in row.items():
        if isinstance(v, float) and not np.isfinite(v):
            v = None
        out[k] = v
    return out


def format_for(path: str | os.PathLike | None) -> str:
    """``json`` for ``.json``/``.jsonl``/``.ndjson`` outputs, else ``csv``."""
    if path is None:
        return "csv"
    return "json" if Path(path).suffix.lower() in (".json", ".jsonl", ".ndjson") else "csv"


def rows_to_text(rows: Iterable[dict], fmt: str = "csv") -> str:
    """All rows as one CSV or JSON-lines string (for tests and small scans)."""
    buf = io.StringIO()
    RowWriter(buf, fmt).write(rows)
    return buf.getvalue()
