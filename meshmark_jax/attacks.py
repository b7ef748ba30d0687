"""The benchmark's attacks (Wang, Lavoue, Denis, Baskurt et al., SMI 2010), each a pure function.

Every attack takes a ``Mesh`` and returns a *new* ``Mesh``; input arrays are never modified.
Random attacks take an explicit ``seed`` (``np.random.default_rng(seed)``), so the same call
gives the same mesh. Levels mean what the benchmark's attack tool means:

* noise: amplitude in % of the mean distance of the vertices to their centroid;
* smoothing: Laplacian, ``v += lambda (mean of the 1-ring - v)`` with ``lambda = 0.03``;
* quantisation: ``2^R`` levels per axis over the bounding box;
* simplification: the fraction of faces removed (on a closed manifold mesh ``E = 3F/2``, so this
  is also the fraction of edges the benchmark's edge collapse removes);
* cropping: the fraction of vertices cut away by a plane.

Attacks that keep the vertex count and order (similarity, noise, smoothing, quantisation, flip)
keep vertex correspondence, so vertex metrics (SNR, displacement) apply to them.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import numpy as np

from .errors import MeshGeometryError, MeshmarkError, MissingExtraError
from .mesh import Mesh, merge_duplicate_positions, validate_mesh

Attack = Callable[[Mesh], Mesh]

__all__ = [
    "ATTACKS",
    "Attack",
    "add_mesh",
    "add_triangles",
    "chain",
    "crop",
    "flip",
    "noise",
    "quantize",
    "random_rotation_matrix",
    "reorder",
    "rotate",
    "similarity",
    "simplify",
    "smooth",
    "standard_attack_set",
    "subdivide",
]


# ----------------------------------------------------------------------------------------------
# Helpers


def _check_mesh(mesh: Mesh) -> None:
    if not isinstance(mesh, Mesh):
        raise MeshGeometryError(f"expected a meshmark_jax.mesh.Mesh, got {type(mesh)!r}")
    validate_mesh(mesh)


def _check_range(name: str, value: float, low: float, high: float, *, high_open: bool = False):
    ok = low <= value < high if high_open else low <= value <= high
    if not (ok and math.isfinite(value)):
        bracket = ")" if high_open else "]"
        raise MeshmarkError(f"{name} must lie in [{low}, {high}{bracket}, got {value!r}")


def _compact(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """Merge duplicate positions, drop collapsed faces and unreferenced vertices."""
    merged = merge_duplicate_positions(
        np.asarray(vertices, np.float64), np.asarray(faces, np.int64).reshape(-1, 3)
    )
    f = merged.faces
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    f = f[keep]
    used = np.zeros(merged.vertices.shape[0], dtype=bool)
    used[f.ravel()] = True
    new_index = np.cumsum(used) - 1
    return Mesh(merged.vertices[used].copy(), new_index[f].astype(np.int64))


def _mean_distance_to_centroid(vertices: np.ndarray) -> float:
    return float(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1).mean())


# ----------------------------------------------------------------------------------------------
# Similarity transforms


def random_rotation_matrix(seed: int) -> np.ndarray:
    """A rotation drawn uniformly from SO(3) (QR of a Gaussian matrix, signs fixed).

    Returns:
        ``(3, 3) float`` orthogonal matrix with determinant +1.
    """
    rng = np.random.default_rng(seed)
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))  # makes the distribution uniform (Mezzadri 2007)
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _axis_vector(axis) -> np.ndarray:
    if isinstance(axis, str):
        names = {"x": 0, "y": 1, "z": 2}
        if axis.lower() not in names:
            raise MeshmarkError(f"axis must be 'x', 'y', 'z' or a 3-vector, got {axis!r}")
        out = np.zeros(3)
        out[names[axis.lower()]] = 1.0
        return out
    vec = np.asarray(axis, dtype=np.float64)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)) or np.linalg.norm(vec) == 0:
        raise MeshmarkError(f"axis must be 'x', 'y', 'z' or a non-zero 3-vector, got {axis!r}")
    return vec / np.linalg.norm(vec)


def _rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues' formula: rotation by ``angle_rad`` about the unit vector ``axis``."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle_rad) * k + (1 - math.cos(angle_rad)) * (k @ k)


def similarity(
    mesh: Mesh,
    rotation: np.ndarray | None = None,
    scale: float = 1.0,
    translation: Sequence[float] = (0.0, 0.0, 0.0),
    seed: int = 0,
) -> Mesh:
    """Rotate, scale uniformly and translate: ``v' = scale * R v + t``.

    Args:
        mesh: input mesh (``(n, 3)`` vertices).
        rotation: ``(3, 3)`` rotation matrix, or None for ``random_rotation_matrix(seed)``.
        scale: uniform scale factor, > 0.
        translation: ``(3,)`` translation.
        seed: seed of the random rotation (used only when ``rotation`` is None).

    Raises:
        MeshmarkError: ``rotation`` is not a proper rotation, ``scale`` <= 0, bad translation.
    """
    _check_mesh(mesh)
    r = random_rotation_matrix(seed) if rotation is None else np.asarray(rotation, np.float64)
    if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-8):
        raise MeshmarkError(f"rotation must be an orthogonal (3, 3) matrix, got {r!r}")
    if np.linalg.det(r) < 0:
        raise MeshmarkError(
            "rotation has determinant -1 (a reflection, which flips face orientation); "
            "pass a proper rotation"
        )
    scale = float(scale)
    if not (scale > 0 and math.isfinite(scale)):
        raise MeshmarkError(f"scale must be a finite number > 0, got {scale!r}")
    t = np.asarray(translation, np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise MeshmarkError(f"translation must be 3 finite numbers, got {translation!r}")
    return Mesh(scale * mesh.vertices @ r.T + t, mesh.faces.copy())


def rotate(mesh: Mesh, axis, angle_deg: float, center: Sequence[float] | None = None) -> Mesh:
    """Rotate by ``angle_deg`` degrees about an axis through ``center`` (default the origin).

    Args:
        mesh: input mesh.
        axis: ``'x'``, ``'y'``, ``'z'`` or a ``(3,)`` direction (normalised here).
        angle_deg: angle in degrees, right-handed about ``axis``.
        center: ``(3,)`` point on the rotation axis; None for the origin.
    """
    _check_mesh(mesh)
    r = _rotation_about(_axis_vector(axis), math.radians(float(angle_deg)))
    c = np.zeros(3) if center is None else np.asarray(center, np.float64)
    if c.shape != (3,):
        raise MeshmarkError(f"center must be a 3-vector, got {center!r}")
    return Mesh((mesh.vertices - c) @ r.T + c, mesh.faces.copy())


def flip(mesh: Mesh, axis=None) -> Mesh:
    """Turn the mesh 180 degrees about its centroid so that its principal axis reverses.

    A proper rotation (orientation is kept), which tests a frame's sign rule.

    Args:
        mesh: input mesh.
        axis: axis of the half-turn; None for the direction of least vertex variance, which
            is perpendicular to the principal (largest-variance) axis of the vertices.
    """
    _check_mesh(mesh)
    centroid = mesh.vertices.mean(axis=0)
    if axis is None:
        centred = mesh.vertices - centroid
        _, eigvecs = np.linalg.eigh(centred.T @ centred)
        turn_axis = eigvecs[:, 0]
    else:
        turn_axis = _axis_vector(axis)
    return rotate(mesh, turn_axis, 180.0, center=centroid)


# ----------------------------------------------------------------------------------------------
# File attacks


def reorder(mesh: Mesh, seed: int = 0) -> Mesh:
    """Randomly permute vertices and faces, and rotate each face's indices cyclically.

    Geometry and face orientation are unchanged; only the order of the rows changes.

    Args:
        mesh: input mesh.
        seed: seed of the permutations.
    """
    _check_mesh(mesh)
    rng = np.random.default_rng(seed)
    n, f = mesh.n_vertices, mesh.n_faces
    order = rng.permutation(n)  # new row i holds old vertex order[i]
    new_index = np.empty(n, dtype=np.int64)
    new_index[order] = np.arange(n)
    faces = new_index[mesh.faces]
    shift = rng.integers(0, 3, size=f)
    cols = (np.arange(3)[None, :] + shift[:, None]) % 3  # cyclic: orientation is kept
    faces = np.take_along_axis(faces, cols, axis=1)
    faces = faces[rng.permutation(f)]
    return Mesh(mesh.vertices[order].copy(), faces.astype(np.int64))


# ----------------------------------------------------------------------------------------------
# Simplification


def _simplify_vtk(vertices: np.ndarray, faces: np.ndarray, ratio: float):
    try:
        import vtk
        from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray, vtk_to_numpy
    except ImportError:
        raise MissingExtraError(
            "simplify(method='vtk') needs VTK: pip install 'meshmark-jax[vtk]'"
        ) from None
    points = vtk.vtkPoints()
    points.SetData(numpy_to_vtk(np.ascontiguousarray(vertices, np.float64), deep=True))
    cells = vtk.vtkCellArray()
    offsets = np.arange(0, 3 * faces.shape[0] + 1, 3, dtype=np.int64)
    cells.SetData(
        numpy_to_vtkIdTypeArray(offsets, deep=True),
        numpy_to_vtkIdTypeArray(np.ascontiguousarray(faces, np.int64).ravel(), deep=True),
    )
    poly = vtk.vtkPolyData()
    poly.SetPoints(points)
    poly.SetPolys(cells)
    decimate = vtk.vtkDecimatePro()
    decimate.SetInputData(poly)
    decimate.SetTargetReduction(ratio)
    decimate.PreserveTopologyOn()
    decimate.SplittingOff()  # splitting would tear the mesh into duplicated vertices
    decimate.BoundaryVertexDeletionOn()
    decimate.Update()
    out = decimate.GetOutput()
    out_vertices = vtk_to_numpy(out.GetPoints().GetData()).astype(np.float64)
    conn = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).astype(np.int64)
    return out_vertices, conn.reshape(-1, 3)


def simplify(mesh: Mesh, ratio: float, method: str = "quadric") -> Mesh:
    """Remove a fraction ``ratio`` of the faces (0.5 keeps half of them).

    Args:
        mesh: input mesh.
        ratio: fraction of faces removed, in [0, 1).
        method: ``"quadric"``: quadric-error edge collapse (Garland-Heckbert, through
            ``fast-simplification`` via ``trimesh``), asked for the exact target face count;
            ``"vtk"``: VTK's ``vtkDecimatePro`` (Schroeder vertex decimation) with
            PreserveTopology on and splitting off, target reduction = ``ratio``. With topology
            preserved VTK may stop short of the target on meshes with many boundary or
            non-manifold vertices; on closed manifold meshes (spot, fish, the Stanford bunny)
            it reaches the target to within a face.

    Returns:
        A new ``Mesh`` with duplicate positions merged, collapsed faces and unreferenced
        vertices removed.

    Raises:
        MissingExtraError: ``method="vtk"`` and VTK is not installed.
        MeshmarkError: bad ``ratio`` or ``method``.
    """
    _check_mesh(mesh)
    _check_range("ratio", float(ratio), 0.0, 1.0, high_open=True)
    if ratio == 0:
        return Mesh(mesh.vertices.copy(), mesh.faces.copy())
    if method == "quadric":
        import trimesh

        target = max(1, int(round((1.0 - ratio) * mesh.n_faces)))
        source = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces.copy(), process=False)
        result = source.simplify_quadric_decimation(face_count=target)
        vertices, faces = np.asarray(result.vertices), np.asarray(result.faces)
    elif method == "vtk":
        vertices, faces = _simplify_vtk(mesh.vertices, mesh.faces, float(ratio))
    else:
        raise MeshmarkError(f"method must be 'quadric' or 'vtk', got {method!r}")
    out = _compact(vertices, faces)
    if out.n_faces == 0:
        raise MeshGeometryError(f"simplify(ratio={ratio}) left no faces")
    return out


# ----------------------------------------------------------------------------------------------
# Geometry attacks


def noise(mesh: Mesh, amplitude_pct: float, kind: str = "uniform", seed: int = 0) -> Mesh:
    """Add independent noise to each coordinate of each vertex.

    With ``A = amplitude_pct / 100 * mean_i |v_i - centroid|``, ``"uniform"`` draws from
    ``[-A, A]`` and ``"gaussian"`` from ``N(0, A^2)``.

    Args:
        mesh: input mesh.
        amplitude_pct: ``A`` in % of the mean vertex distance to the centroid, >= 0.
        kind: ``"uniform"`` (the benchmark's default) or ``"gaussian"``.
        seed: seed of the noise.
    """
    _check_mesh(mesh)
    _check_range("amplitude_pct", float(amplitude_pct), 0.0, math.inf, high_open=True)
    amplitude = amplitude_pct / 100.0 * _mean_distance_to_centroid(mesh.vertices)
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        delta = rng.uniform(-amplitude, amplitude, size=mesh.vertices.shape)
    elif kind == "gaussian":
        delta = rng.normal(0.0, amplitude, size=mesh.vertices.shape)
    else:
        raise MeshmarkError(f"kind must be 'uniform' or 'gaussian', got {kind!r}")
    return Mesh(mesh.vertices + delta, mesh.faces.copy())


def _neighbour_mean_operator(n_vertices: int, faces: np.ndarray):
    """Sparse ``(n, n)`` operator giving the mean of each vertex's 1-ring (0 rows if none)."""
    import scipy.sparse as sp

    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=0)
    edges = np.concatenate([edges, edges[:, ::-1]], axis=0)
    adjacency = sp.coo_matrix(
        (np.ones(edges.shape[0]), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices)
    ).tocsr()
    adjacency.data[:] = 1.0  # an edge shared by two faces counts once
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    inv_degree = np.divide(1.0, degree, out=np.zeros_like(degree), where=degree > 0)
    return sp.diags(inv_degree) @ adjacency, degree > 0


def smooth(mesh: Mesh, iterations: int, lam: float = 0.03) -> Mesh:
    """Laplacian smoothing, repeated ``iterations`` times.

    .. math:: v_i \\leftarrow v_i + \\lambda \\Big(\\frac{1}{|N(i)|}\\sum_{j \\in N(i)} v_j
        - v_i\\Big)

    The 1-ring operator is built once with ``scipy.sparse``; vertices no face uses stay put.

    Args:
        mesh: input mesh.
        iterations: number of smoothing steps, >= 0.
        lam: step ``lambda`` (the benchmark uses 0.03).
    """
    _check_mesh(mesh)
    if int(iterations) != iterations or iterations < 0:
        raise MeshmarkError(f"iterations must be an integer >= 0, got {iterations!r}")
    _check_range("lam", float(lam), 0.0, 1.0)
    operator, has_neighbours = _neighbour_mean_operator(mesh.n_vertices, mesh.faces)
    v = mesh.vertices.copy()
    step = lam * has_neighbours[:, None]
    for _ in range(int(iterations)):
        v = v + step * (operator @ v - v)
    return Mesh(v, mesh.faces.copy())


def quantize(mesh: Mesh, bits: int) -> Mesh:
    """Uniform quantisation of each coordinate to ``2^bits`` levels over the bounding box.

    Axis ``k`` is cut into ``2^bits`` equal cells over ``[min_k, max_k]``; each value is
    snapped to the *centre* of its cell (the maximum is put in the last cell), so the error
    is at most half a cell, ``(max_k - min_k) / 2^(bits+1)``. An axis of zero extent is left
    unchanged. Vertex count and order are kept (vertices that fall into the same cell are not
    merged), so vertex metrics still apply.

    Args:
        mesh: input mesh.
        bits: ``R``, bits per coordinate, in [1, 52].
    """
    _check_mesh(mesh)
    if int(bits) != bits or not 1 <= bits <= 52:
        raise MeshmarkError(f"bits must be an integer in [1, 52], got {bits!r}")
    levels = 2 ** int(bits)
    lo = mesh.vertices.min(axis=0)
    extent = mesh.vertices.max(axis=0) - lo
    step = np.where(extent > 0, extent / levels, 1.0)
    cell = np.clip(np.floor((mesh.vertices - lo) / step), 0, levels - 1)
    snapped = lo + (cell + 0.5) * step
    return Mesh(np.where(extent > 0, snapped, mesh.vertices), mesh.faces.copy())


def subdivide(mesh: Mesh, scheme: str = "midpoint") -> Mesh:
    """One iteration of subdivision: every face becomes four.

    Args:
        mesh: input mesh.
        scheme: ``"midpoint"`` (new vertices at edge midpoints, old ones kept in place and
            first, in their order) or ``"loop"`` (Loop's scheme, which also moves the old ones).
    """
    _check_mesh(mesh)
    from trimesh import remesh

    if scheme == "midpoint":
        vertices, faces = remesh.subdivide(mesh.vertices.copy(), mesh.faces.copy())
    elif scheme == "loop":
        vertices, faces = remesh.subdivide_loop(
            mesh.vertices.copy(), mesh.faces.copy(), iterations=1
        )
    else:
        raise MeshmarkError(f"scheme must be 'midpoint' or 'loop', got {scheme!r}")
    merged = merge_duplicate_positions(
        np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    )
    return Mesh(merged.vertices.copy(), merged.faces.copy())


def crop(
    mesh: Mesh,
    fraction: float,
    axis: int | str | None = None,
    seed: int = 0,
    side: str | None = None,
) -> Mesh:
    """Cut away ``fraction`` of the vertices on one side of a plane perpendicular to an axis.

    The plane sits at the ``fraction`` quantile of the vertex coordinates along ``axis``;
    those vertices, and every face that uses one, are removed and the rest re-indexed.
    Vertices left without a face are removed too, so slightly more than ``fraction`` may go.

    Args:
        mesh: input mesh.
        fraction: fraction of vertices removed, in [0, 1).
        axis: 0/1/2 or 'x'/'y'/'z'; None for the longest bounding-box axis.
        seed: picks the side when ``side`` is None.
        side: ``"low"`` (cut the smallest coordinates), ``"high"``, or None (random by seed).
    """
    _check_mesh(mesh)
    _check_range("fraction", float(fraction), 0.0, 1.0, high_open=True)
    v = mesh.vertices
    if axis is None:
        axis_index = int(np.argmax(v.max(axis=0) - v.min(axis=0)))
    elif isinstance(axis, str) and axis.lower() in ("x", "y", "z"):
        axis_index = "xyz".index(axis.lower())
    elif isinstance(axis, int | np.integer) and 0 <= int(axis) <= 2:
        axis_index = int(axis)
    else:
        raise MeshmarkError(f"axis must be 0, 1, 2, 'x', 'y', 'z' or None, got {axis!r}")
    if side is None:
        side = "low" if np.random.default_rng(seed).random() < 0.5 else "high"
    if side not in ("low", "high"):
        raise MeshmarkError(f"side must be 'low', 'high' or None, got {side!r}")
    coordinate = v[:, axis_index] if side == "low" else -v[:, axis_index]
    n_removed = int(round(fraction * mesh.n_vertices))
    removed = np.zeros(mesh.n_vertices, dtype=bool)
    removed[np.argsort(coordinate, kind="stable")[:n_removed]] = True
    faces = mesh.faces[~removed[mesh.faces].any(axis=1)]
    if faces.shape[0] == 0:
        raise MeshGeometryError(f"crop(fraction={fraction}) removed every face")
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[faces.ravel()] = True
    new_index = np.cumsum(used) - 1
    return Mesh(v[used].copy(), new_index[faces].astype(np.int64))


def add_triangles(
    mesh: Mesh,
    count: int,
    edge_fraction: float = 0.3,
    seed: int = 0,
    connected: bool = False,
) -> Mesh:
    """Add ``count`` large random triangles (the cheapest attack on an area-weighted frame).

    Each triangle is equilateral with an edge of ``edge_fraction`` times the bounding-box
    diagonal, randomly oriented, its centre uniform in the bounding box grown by half the
    edge. With ``connected``, each instead joins three random existing vertices (no new
    vertex, and one connected component with the mesh).

    Args:
        mesh: input mesh.
        count: triangles to add (>= 1).
        edge_fraction: edge length over the bounding-box diagonal, in (0, 2].
        seed: random seed.
        connected: reuse existing vertices instead of adding three per triangle.
    """
    _check_mesh(mesh)
    if int(count) != count or count < 1:
        raise MeshmarkError(f"count must be a positive integer, got {count!r}")
    _check_range("edge_fraction", float(edge_fraction), 0.0, 2.0)
    rng = np.random.default_rng(seed)
    v = mesh.vertices
    n = v.shape[0]
    if connected:
        new = rng.choice(n, size=(int(count), 3), replace=True)
        new = new[(new[:, 0] != new[:, 1]) & (new[:, 1] != new[:, 2]) & (new[:, 0] != new[:, 2])]
        return Mesh(v.copy(), np.concatenate([mesh.faces, new]).astype(np.int64))
    lo, hi = v.min(axis=0), v.max(axis=0)
    edge = float(edge_fraction) * float(np.linalg.norm(hi - lo))
    h = math.sqrt(3) / 2
    unit = np.array([[1.0, 0.0, 0.0], [-0.5, h, 0.0], [-0.5, -h, 0.0]])  # unit circumradius
    corners = []
    for _ in range(int(count)):
        rot = random_rotation_matrix(int(rng.integers(2**31)))
        centre = rng.uniform(lo - edge / 2, hi + edge / 2)
        corners.append(centre + (edge / math.sqrt(3)) * unit @ rot.T)
    added = np.concatenate(corners)
    faces = np.arange(added.shape[0], dtype=np.int64).reshape(-1, 3) + n
    return Mesh(np.concatenate([v, added]), np.concatenate([mesh.faces, faces]))


def add_mesh(mesh: Mesh, other: Mesh, offset: Sequence[float] = (1.2, 0.0, 0.0)) -> Mesh:
    """Place a copy of ``other``, scaled to ``mesh``'s size, beside ``mesh`` (one file).

    ``other`` is scaled so that its bounding-box diagonal equals ``mesh``'s and centred at
    ``mesh``'s bounding-box centre plus ``offset`` times that diagonal.

    Args:
        mesh: input mesh.
        other: the mesh to add (e.g. another model simplified to some fraction of the count).
        offset: displacement of the added copy, in diagonals of ``mesh``.
    """
    _check_mesh(mesh)
    _check_mesh(other)
    v, w = mesh.vertices, other.vertices
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    w_centre = 0.5 * (w.min(axis=0) + w.max(axis=0))
    scale = diag / max(float(np.linalg.norm(np.ptp(w, axis=0))), 1e-300)
    placed = (w - w_centre) * scale + centre + diag * np.asarray(offset, np.float64)
    faces = np.concatenate([mesh.faces, other.faces + v.shape[0]]).astype(np.int64)
    return Mesh(np.concatenate([v, placed]), faces)


# ----------------------------------------------------------------------------------------------
# Composition and the benchmark's set


def chain(mesh: Mesh, *attacks: Attack) -> Mesh:
    """Apply attacks in order: ``chain(m, f, g) == g(f(m))``.

    Args:
        mesh: input mesh.
        *attacks: callables ``Mesh -> Mesh`` (e.g. ``functools.partial(noise, ...)``).
    """
    _check_mesh(mesh)
    out = mesh
    for attack in attacks:
        if not callable(attack):
            raise MeshmarkError(f"every attack must be a callable Mesh -> Mesh, got {attack!r}")
        out = attack(out)
    return out


ATTACKS: dict[str, Callable[..., Mesh]] = {
    "similarity": similarity,
    "rotate": rotate,
    "flip": flip,
    "reorder": reorder,
    "simplify": simplify,
    "noise": noise,
    "smooth": smooth,
    "quantize": quantize,
    "subdivide": subdivide,
    "crop": crop,
}


def standard_attack_set(
    seed: int = 0, simplify_method: str = "quadric"
) -> list[tuple[str, float | int | str, Attack]]:
    """The benchmark's attacks at its levels, as ``(name, level, attack)`` triples.

    Levels: noise 0.05/0.1/0.3/0.5 % (uniform), smoothing 5/10/30/50 iterations
    (lambda 0.03), quantisation 11/10/9/8/7 bits, simplification 10/30/50/70 % of faces,
    midpoint and Loop subdivision, cropping 10/30/50 % of vertices, a random similarity
    (rotation, scale in [0.5, 2], translation) and a random reordering. The sqrt(3)
    subdivision of the benchmark is not included.

    Args:
        seed: seed passed to every random attack.
        simplify_method: ``"quadric"`` or ``"vtk"`` (needs the ``vtk`` extra).
    """
    rng = np.random.default_rng(seed)
    scale = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    translation = tuple(float(x) for x in rng.uniform(-1.0, 1.0, 3))
    p = functools.partial
    attacks: list[tuple[str, float | int | str, Attack]] = [
        (
            "similarity",
            "random",
            p(similarity, rotation=None, scale=scale, translation=translation, seed=seed),
        ),
        ("reorder", "random", p(reorder, seed=seed)),
    ]
    attacks += [("noise", a, p(noise, amplitude_pct=a, seed=seed)) for a in (0.05, 0.1, 0.3, 0.5)]
    attacks += [("smoothing", n, p(smooth, iterations=n, lam=0.03)) for n in (5, 10, 30, 50)]
    attacks += [("quantization", r, p(quantize, bits=r)) for r in (11, 10, 9, 8, 7)]
    attacks += [
        ("simplification", pct, p(simplify, ratio=pct / 100, method=simplify_method))
        for pct in (10, 30, 50, 70)
    ]
    attacks += [("subdivision", s, p(subdivide, scheme=s)) for s in ("midpoint", "loop")]
    attacks += [("crop", pct, p(crop, fraction=pct / 100, seed=seed)) for pct in (10, 30, 50)]
    return attacks
