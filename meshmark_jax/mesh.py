"""Mesh I/O: the ``Mesh`` pytree, loading through trimesh, and a writer that keeps the file.

The analysis works on *unique positions*: OBJ files with UVs split a vertex along texture seams
and STL files are triangle soups, so rows that share a position are merged (first occurrence
keeps its place) before the neighbourhood graph is built. Writing goes the other way: a
watermarked mesh is written by rewriting the coordinates of the input file's own vertex rows
(``save_mesh(..., template=path)``), so every row, face, UV, normal, colour and comment stays
where it was and only positions move. Writes are atomic (temporary file + rename) and never
touch the input.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import re
import struct
import tempfile
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .errors import MeshFormatError, MeshGeometryError, OutputExistsError

SUPPORTED_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")


class Mesh(NamedTuple):
    """A triangle mesh on unique vertex positions (a pytree).

    Attributes:
        vertices: ``(n, 3) float64`` positions, one row per unique position.
        faces: ``(f, 3) int64`` vertex indices of the triangles.
    """

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])


def make_mesh(vertices, faces, *, check: bool = True) -> Mesh:
    """Build a ``Mesh`` from array-likes, copying them, and validate it.

    Args:
        vertices: ``(n, 3)`` positions.
        faces: ``(f, 3)`` triangle indices into ``vertices``.
        check: raise ``MeshGeometryError`` on NaN/Inf, out-of-range indices or no faces.
    """
    v = np.array(vertices, dtype=np.float64, copy=True)
    f = np.array(faces, dtype=np.int64, copy=True)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshGeometryError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.size == 0:
        f = f.reshape(0, 3)
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshGeometryError(f"faces must have shape (f, 3) (triangles), got {f.shape}")
    if check:
        validate_mesh(Mesh(v, f))
    return Mesh(v, f)


def validate_mesh(mesh: Mesh) -> None:
    """Raise ``MeshGeometryError`` if a mesh cannot be watermarked or analysed.

    Checks, in order: some vertices, finite coordinates, a finite non-zero extent, some
    faces, face indices in range, and a non-zero total surface area (collinear points and
    all-degenerate faces have none, so no canonical frame exists).
    """
    v, f = mesh.vertices, mesh.faces
    if v.shape[0] == 0:
        raise MeshGeometryError("mesh has no vertices")
    if not np.all(np.isfinite(v)):
        bad = int(np.count_nonzero(~np.isfinite(v).all(axis=1)))
        raise MeshGeometryError(f"mesh has {bad} vertices with NaN or Inf coordinates")
    if f.shape[0] == 0:
        raise MeshGeometryError("mesh has no faces (a point cloud cannot be watermarked)")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise MeshGeometryError(
            f"face indices must lie in [0, {v.shape[0]}), found [{f.min()}, {f.max()}]"
        )
    lo, hi = v.min(axis=0), v.max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        extent = float(np.max(hi - lo))
    if not np.isfinite(extent):
        raise MeshGeometryError("mesh extent overflows float64 (coordinates near 1e308)")
    if extent <= 0.0:
        raise MeshGeometryError("all vertices coincide: the mesh has no extent")
    # Area on the unit-sized box, so 1e-30 and 1e30 scales neither underflow nor overflow.
    area = 2.0 * triangle_areas((v - 0.5 * (lo + hi)) / extent, f)
    if not np.any(area > 1e-14):
        raise MeshGeometryError(
            f"all {f.shape[0]} faces have zero area (collinear or coincident points): "
            "the mesh has no surface"
        )


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of each triangle, ``(f,) float64``, for ``vertices (n, 3)`` and ``faces (f, 3)``."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    p0 = v[f[:, 0]]
    a, b = v[f[:, 1]] - p0, v[f[:, 2]] - p0
    # |a x b| written out per component: np.cross and np.linalg.norm cost 3x more here
    cx = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    cy = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    cz = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


def merge_duplicate_positions(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """Merge rows with identical positions; the first occurrence keeps its order.

    Args:
        vertices: ``(m, 3)`` rows, possibly repeated (UV seams, STL soups).
        faces: ``(f, 3)`` indices into the rows.

    Returns:
        ``Mesh`` on unique positions with faces re-indexed.
    """
    if vertices.shape[0] == 0:
        return Mesh(vertices.reshape(0, 3).astype(np.float64), faces.reshape(0, 3))
    v = np.asarray(vertices, np.float64)
    # Rows equal as floats (so -0.0 == 0.0) fall in one run of a lexicographic sort; the
    # stable sort puts each run's first occurrence first. (np.unique(axis=0) is 4x slower.)
    order = np.lexsort((v[:, 2], v[:, 1], v[:, 0]))
    sv = v[order]
    new_run = np.ones(order.size, bool)
    new_run[1:] = np.any(sv[1:] != sv[:-1], axis=1)
    run = np.cumsum(new_run) - 1  # run id of each sorted row
    first = order[new_run]  # first occurrence of each run
    keep = np.sort(first)  # unique rows in first-occurrence order
    rank_of_run = np.empty(first.size, np.int64)
    rank_of_run[np.argsort(first, kind="stable")] = np.arange(first.size)
    inverse = np.empty(order.size, np.int64)
    inverse[order] = rank_of_run[run]
    new_vertices = v[keep]
    new_faces = inverse[faces] if faces.size else faces.reshape(0, 3)
    return Mesh(np.asarray(new_vertices, np.float64), np.asarray(new_faces, np.int64))


def _check_readable(path: Path) -> None:
    if not path.exists():
        raise MeshFormatError(f"{path}: no such file")
    if path.is_dir():
        raise MeshFormatError(f"{path}: is a directory, not a mesh file")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise MeshFormatError(
            f"{path}: unsupported extension {path.suffix!r} (supported: "
            + ", ".join(SUPPORTED_SUFFIXES)
            + ")"
        )
    if path.stat().st_size == 0:
        raise MeshFormatError(f"{path}: file is empty")


_TEXT_SUFFIXES = (".obj", ".off")


@contextlib.contextmanager
def _quiet():
    """Silence trimesh's log records and NumPy warnings while parsing untrusted files."""
    logger = logging.getLogger("trimesh")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def _text_source(path: Path, raw: bytes) -> io.BytesIO:
    """Check that an OBJ/OFF file is text and hand trimesh UTF-8 bytes.

    Non-UTF-8 bytes (Latin-1 comments or material names) are read as Latin-1 rather than
    left to trimesh's optional charset guesser; NUL bytes mean binary data, not a text mesh.
    """
    if b"\0" in raw:
        raise MeshFormatError(
            f"{path}: binary data (NUL byte at offset {raw.index(bytes(1))}) in a text "
            f"{path.suffix.upper().lstrip('.')} file"
        )
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        raw = raw.decode("latin-1").encode("utf-8")
    return io.BytesIO(raw)


def _check_ply_sizes(path: Path, raw: bytes) -> None:
    """Reject a PLY whose header declares more data than the file holds.

    Catches truncated files with a clear message, and keeps a forged header
    (``element vertex 4000000000``) from making the parser allocate gigabytes.
    """
    if not raw.startswith(b"ply"):
        raise MeshFormatError(f"{path}: not a PLY file (no 'ply' magic)")
    try:
        fmt, elements, body = _parse_ply_header(raw)
    except (ValueError, KeyError, IndexError):
        raise MeshFormatError(f"{path}: PLY header is malformed") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshFormatError(f"{path}: unknown PLY format {fmt!r}")
    if any(count < 0 for _, count, _ in elements):
        raise MeshFormatError(f"{path}: PLY header declares a negative element count")
    available = len(raw) - body
    if fmt == "ascii":
        needed = sum(count for _, count, _ in elements) * 2  # >= one value and a newline
        what = "lines"
    else:
        # A list property costs at least its count field; np.dtype sizes fixed ones.
        needed = 0
        for _, count, props in elements:
            row = sum(1 if t is None else np.dtype(t).itemsize for _, t in props)
            needed += count * row
        what = "bytes"
    if needed > available:
        raise MeshFormatError(
            f"{path}: PLY is truncated (header declares at least {needed} {what} of data, "
            f"file has {available})"
        )


def _check_stl(path: Path, raw: bytes) -> bool:
    """True for a binary STL (its size is fixed by its triangle count), False for ASCII."""
    if len(raw) >= 84:
        (count,) = struct.unpack("<I", raw[80:84])
        if len(raw) == 84 + 50 * count:
            return True
    if not raw.lstrip().startswith(b"solid") or b"\0" in raw:
        size = 84 + 50 * struct.unpack("<I", raw[80:84])[0] if len(raw) >= 84 else None
        raise MeshFormatError(
            f"{path}: neither binary STL (header implies {size} bytes, file has {len(raw)}) "
            "nor ASCII STL (no 'solid' text header)"
        )
    return False


def _count_points(path: Path, raw: bytes) -> int:
    """Vertices of a file trimesh read as a point cloud (0 when it holds nothing)."""
    import trimesh

    try:
        with _quiet():
            source = _text_source(path, raw) if path.suffix.lower() in _TEXT_SUFFIXES else None
            kind = path.suffix.lower().lstrip(".")
            cloud = trimesh.load(source or str(path), file_type=kind, process=False)
        return int(len(getattr(cloud, "vertices", ())))
    except Exception:  # only used to word the error message
        return 0


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a mesh file (OBJ, PLY, OFF, STL, GLB/glTF) into a ``Mesh`` on unique positions.

    Polygons are fan-triangulated by trimesh; rows sharing a position are merged. Vertices
    that no face uses are dropped by trimesh for OBJ and kept (as isolated vertices, which
    the analysis ignores) for the other formats; ``save_mesh`` writes them back unchanged.

    Raises:
        MeshFormatError: missing, empty, unreadable, truncated or unsupported file.
        MeshGeometryError: NaN/Inf coordinates, no faces (point cloud), no vertices, no extent,
            no surface area.
    """
    import trimesh

    path = Path(path)
    _check_readable(path)
    suffix = path.suffix.lower()
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MeshFormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    text = suffix in _TEXT_SUFFIXES
    if suffix == ".ply":
        _check_ply_sizes(path, raw)
    elif suffix == ".stl":
        text = not _check_stl(path, raw)
    try:
        with _quiet():
            if text:
                source = _text_source(path, raw)
                loaded = trimesh.load(
                    source, file_type=suffix.lstrip("."), force="mesh", process=False
                )
            else:
                loaded = trimesh.load(str(path), force="mesh", process=False)
            vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), np.float64)
            faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), np.int64)
    except MeshFormatError:
        raise
    except Exception as exc:  # trimesh raises many types for garbled files
        reason = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise MeshFormatError(f"{path}: could not be read as a mesh ({reason})") from None
    if vertices.ndim != 2 or vertices.shape[-1:] != (3,):
        raise MeshFormatError(f"{path}: vertices have shape {vertices.shape}, expected (n, 3)")
    faces = faces.reshape(-1, 3) if faces.size else np.zeros((0, 3), np.int64)
    if faces.shape[0] == 0:
        points = vertices.shape[0] or _count_points(path, raw)
        if points == 0:
            raise MeshFormatError(f"{path}: no vertices or faces could be read")
        raise MeshGeometryError(
            f"{path}: {points} points and no faces: a point cloud cannot be watermarked"
        )
    if not np.all(np.isfinite(vertices)):
        bad = int(np.count_nonzero(~np.isfinite(vertices).all(axis=1)))
        raise MeshGeometryError(f"{path}: {bad} vertices have NaN or Inf coordinates")
    if faces.min() < 0 or faces.max() >= vertices.shape[0]:
        raise MeshFormatError(
            f"{path}: face indices must lie in [0, {vertices.shape[0]}), "
            f"found [{faces.min()}, {faces.max()}]"
        )
    mesh = merge_duplicate_positions(vertices, faces)
    try:
        validate_mesh(mesh)
    except MeshGeometryError as exc:
        raise MeshGeometryError(f"{path}: {exc}") from None
    return mesh


# ----------------------------------------------------------------------------------------------
# Writing


def check_output_path(path: Path, template: Path | None, force: bool) -> None:
    """Raise unless ``path`` may be written: a supported suffix, not the template, absent
    (or ``force``), in an existing folder. Callers check before doing the work."""
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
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


class _PositionMap:
    """Maps a template file's position rows to new positions via the original unique mesh."""

    def __init__(self, original: np.ndarray, new: np.ndarray):
        from scipy.spatial import cKDTree

        if original.shape != new.shape:
            raise MeshGeometryError(
                f"original and new meshes differ in shape: {original.shape} vs {new.shape}"
            )
        self.original = original
        self.new = new
        self.tree = cKDTree(original)
        extent = np.ptp(original, axis=0).max() if original.size else 1.0
        self.tol = 1e-6 * max(float(extent), 1e-300)

    def __call__(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(new_rows (m, 3), changed (m,) bool)`` for ``rows (m, 3)``."""
        rows = np.asarray(rows, np.float64)
        dist, idx = self.tree.query(rows)
        matched = dist <= self.tol
        if rows.shape[0] and not matched.any():
            raise MeshFormatError("the template file does not match the original mesh")
        # Rows no face uses were dropped on loading; they keep their position.
        moved = matched & np.any(self.new[idx] != self.original[idx], axis=1)
        out = np.where(moved[:, None], self.new[idx], rows)
        return out, moved


def _fmt(x: float) -> str:
    return repr(float(x)) if abs(x) < 1e16 else f"{x:.17g}"


def _rewrite_obj(text: str, pmap: _PositionMap) -> str:
    lines = text.splitlines(keepends=True)
    rows, where = [], []
    for i, line in enumerate(lines):
        if line.startswith(("v ", "v\t")):
            tok = line.split()
            rows.append([float(tok[1]), float(tok[2]), float(tok[3])])
            where.append(i)
    if not rows:
        raise MeshFormatError("template OBJ has no 'v' rows")
    new, moved = pmap(np.array(rows))
    for k, i in enumerate(where):
        if moved[k]:
            tok = lines[i].split()
            ending = lines[i][len(lines[i].rstrip("\r\n")) :]
            tok[1:4] = [_fmt(c) for c in new[k]]
            lines[i] = " ".join(tok) + ending
    return "".join(lines)


def _rewrite_off(text: str, pmap: _PositionMap) -> str:
    lines = text.splitlines(keepends=True)
    content = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not content:
        raise MeshFormatError("template OFF is empty")
    head = lines[content[0]].split()
    if not head[0].upper().endswith("OFF"):
        raise MeshFormatError("template OFF has no OFF header")
    if len(head) >= 4:
        counts, first = head[1:4], 1
    else:
        counts, first = lines[content[1]].split(), 2
    n = int(counts[0])
    where = content[first : first + n]
    rows = np.array([[float(t) for t in lines[i].split()[:3]] for i in where])
    new, moved = pmap(rows)
    for k, i in enumerate(where):
        if moved[k]:
            tok = lines[i].split()
            ending = lines[i][len(lines[i].rstrip("\r\n")) :]
            tok[0:3] = [_fmt(c) for c in new[k]]
            lines[i] = " ".join(tok) + ending
    return "".join(lines)


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


def _parse_ply_header(data: bytes):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshFormatError("template PLY has no valid header")
    nl = data.find(b"\n", end)
    body_start = nl + 1
    header = data[:body_start].decode("ascii", errors="replace").splitlines()
    fmt, elements = None, []
    for line in header:
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "element":
            elements.append((tok[1], int(tok[2]), []))
        elif tok[0] == "property" and elements:
            if tok[1] == "list":
                elements[-1][2].append((tok[4], None))
            else:
                elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
    return fmt, elements, body_start


def _rewrite_ply(data: bytes, pmap: _PositionMap) -> bytes:
    fmt, elements, body = _parse_ply_header(data)
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise MeshFormatError("template PLY has no vertex element")
    vi = names.index("vertex")
    _, n, props = elements[vi]
    pnames = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(pnames):
        raise MeshFormatError("template PLY vertex element lacks x, y, z")
    if fmt == "ascii":
        lines = data[body:].decode("ascii").splitlines(keepends=True)
        skip = sum(e[1] for e in elements[:vi])
        where = range(skip, skip + n)
        cols = [pnames.index(c) for c in "xyz"]
        rows = np.array([[float(lines[i].split()[c]) for c in cols] for i in where])
        new, moved = pmap(rows)
        for k, i in enumerate(where):
            if moved[k]:
                tok = lines[i].split()
                for c, val in zip(cols, new[k], strict=True):
                    tok[c] = _fmt(val)
                ending = lines[i][len(lines[i].rstrip("\r\n")) :]
                lines[i] = " ".join(tok) + ending
        return data[:body] + "".join(lines).encode("ascii")
    if any(t is None for e in elements[: vi + 1] for _, t in e[2]):
        raise MeshFormatError("binary PLY with list properties before or in the vertex element")
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body + sum(
        e[1] * np.dtype([(p, order + t) for p, t in e[2]]).itemsize for e in elements[:vi]
    )
    dtype = np.dtype([(p, order + t) for p, t in props])
    size = n * dtype.itemsize
    if len(data) < offset + size:
        raise MeshFormatError("template PLY is truncated")
    block = np.frombuffer(data, dtype=dtype, count=n, offset=offset).copy()
    rows = np.stack([block[c].astype(np.float64) for c in "xyz"], axis=1)
    new, moved = pmap(rows)
    for j, c in enumerate("xyz"):
        block[c][moved] = new[moved, j].astype(block[c].dtype)
    return data[:offset] + block.tobytes() + data[offset + size :]


def _rewrite_stl(data: bytes, pmap: _PositionMap) -> bytes:
    if len(data) >= 84:
        (count,) = struct.unpack("<I", data[80:84])
        if len(data) == 84 + 50 * count:
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            tri = np.frombuffer(data, dtype=rec, count=count, offset=84).copy()
            rows = tri["v"].reshape(-1, 3).astype(np.float64)
            new, moved = pmap(rows)
            flat = tri["v"].reshape(-1, 3)
            flat[moved] = new[moved].astype(np.float32)
            tri["v"] = flat.reshape(-1, 3, 3)
            return data[:84] + tri.tobytes()
    text = data.decode("ascii", errors="strict")
    lines = text.splitlines(keepends=True)
    where = [i for i, ln in enumerate(lines) if ln.lstrip().startswith("vertex")]
    rows = np.array([[float(t) for t in lines[i].split()[1:4]] for i in where])
    new, moved = pmap(rows)
    for k, i in enumerate(where):
        if moved[k]:
            indent = re.match(r"\s*", lines[i]).group(0)
            lines[i] = indent + "vertex " + " ".join(_fmt(c) for c in new[k]) + "\n"
    return "".join(lines).encode("ascii")


def _rewrite_scene(template: Path, pmap: _PositionMap, suffix: str) -> bytes:
    import trimesh

    scene = trimesh.load(str(template), force="scene", process=False)
    done = set()
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        if name in done:
            continue
        geom = scene.geometry[name]
        local = np.asarray(geom.vertices, np.float64)
        world = trimesh.transformations.transform_points(local, transform)
        new_world, moved = pmap(world)
        new_local = trimesh.transformations.transform_points(new_world, np.linalg.inv(transform))
        verts = local.copy()
        verts[moved] = new_local[moved]
        geom.vertices = verts
        done.add(name)
    return scene.export(file_type=suffix.lstrip("."))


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
    if tpl is None:
        import trimesh

        out = trimesh.Trimesh(verts, np.asarray(mesh.faces), process=False)
        data = out.export(file_type=path.suffix.lower().lstrip("."))
        atomic_write_bytes(path, data if isinstance(data, bytes) else data.encode())
        return path
    if tpl.suffix.lower() != path.suffix.lower():
        raise MeshFormatError(
            f"output {path.name} must keep the input's format ({tpl.suffix}) to keep its layout"
        )
    if original is None:
        original = load_mesh(tpl)
    pmap = _PositionMap(np.asarray(original.vertices, np.float64), verts)
    suffix = tpl.suffix.lower()
    raw = tpl.read_bytes()
    try:
        if suffix == ".obj":
            data = _rewrite_obj(raw.decode("utf-8", errors="surrogateescape"), pmap).encode(
                "utf-8", errors="surrogateescape"
            )
        elif suffix == ".off":
            data = _rewrite_off(raw.decode("utf-8", errors="surrogateescape"), pmap).encode(
                "utf-8", errors="surrogateescape"
            )
        elif suffix == ".ply":
            data = _rewrite_ply(raw, pmap)
        elif suffix == ".stl":
            data = _rewrite_stl(raw, pmap)
        else:
            data = _rewrite_scene(tpl, pmap, suffix)
    except (ValueError, IndexError, UnicodeDecodeError, struct.error) as exc:
        if isinstance(exc, MeshFormatError):
            raise
        raise MeshFormatError(f"{tpl}: could not rewrite the template ({exc})") from None
    atomic_write_bytes(path, data if isinstance(data, bytes) else data.encode())
    return path


def bundled_mesh_path() -> Path:
    """Path of the bundled CC0 'spot' mesh (Keenan Crane), with UVs and normals."""
    return Path(__file__).parent / "data" / "spot.obj"
