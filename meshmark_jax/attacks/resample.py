"""Attacks that sample the same surface anew: isotropic re-meshing, re-scanning (surface samples
and screened Poisson reconstruction) and signed-distance extraction (FuncEvade).

All three keep the surface and throw the vertex list away, so a detector that reads the
vertices sees a different sampling of the same shape (issue 20; Zhu et al., "Mesh Watermark
Removal Attack and Mitigation: A Novel Perspective of Function Space", arXiv 2311.12059). Each
has its resolution as a parameter:

* ``remesh_isotropic``: target edge length (Botsch-Kobbelt remeshing, projected onto the
  input), ``scale`` times the input's mean edge length; about ``N / scale^2`` vertices;
* ``rescan``: ``n_samples`` area-uniform points with normals, reconstructed by screened
  Poisson at octree ``depth``; the vertex count follows the depth (about ``4^depth``
  times the area of the shape in units of its bounding cube);
* ``sdf_extract``: the signed distance to the surface on a grid of ``resolution`` cells along
  the longest side, marching cubes at 0; about ``resolution^2`` vertices.

They need the ``resample`` extra (gpytoolbox, scikit-image): ``pip install
'meshmark-jax[resample]'``.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import MeshGeometryError, MeshmarkError, MissingExtraError
from ..core.mesh import Mesh, triangle_areas
from ._checks import _check_mesh, _check_range, _compact

__all__ = ["mean_edge_length", "remesh_isotropic", "rescan", "sdf_extract"]

_HINT = "pip install 'meshmark-jax[resample]'"
#: Coarsest grid of the narrow-band signed distance, in cells along the longest side.
_COARSEST_CELLS = 16
#: Empty cells kept around the bounding box of the grid, so the isosurface closes inside it.
_GRID_PAD_CELLS = 3
_SQRT3 = math.sqrt(3.0)


def _gpytoolbox(what: str):
    try:
        import gpytoolbox
    except ImportError:
        raise MissingExtraError(f"{what} needs gpytoolbox: {_HINT}") from None
    return gpytoolbox


def mean_edge_length(mesh: Mesh) -> float:
    """Mean length of the unique undirected edges of ``mesh``."""
    f = np.asarray(mesh.faces, np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    e = np.unique(e[e[:, 0] != e[:, 1]], axis=0)
    v = np.asarray(mesh.vertices, np.float64)
    return float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())


def _finish(vertices, faces, what: str) -> Mesh:
    out = _compact(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
    if out.n_faces == 0:
        raise MeshGeometryError(f"{what} left no faces")
    return out


def remesh_isotropic(
    mesh: Mesh, scale: float = 1.0, *, edge_length: float | None = None, iterations: int = 10
) -> Mesh:
    """Isotropic re-meshing: the same surface with edges of one length, new vertices.

    Botsch and Kobbelt's remeshing ("A remeshing approach to multiresolution modeling", SGP
    2004: split long edges, collapse short ones, flip to valence 6, tangential smoothing,
    projection onto the input), through ``gpytoolbox.remesh_botsch`` with ``project=True``.

    Args:
        mesh: input mesh (not modified).
        scale: target edge length in units of the input's mean edge length (``1.0``: the
            same density, about as many vertices; ``2.0``: about a quarter of them).
        edge_length: the target edge length in the mesh's units; overrides ``scale``.
        iterations: remeshing iterations.

    Returns:
        A new ``Mesh``.

    Raises:
        MissingExtraError: gpytoolbox is not installed.
        MeshmarkError: bad ``scale``, ``edge_length`` or ``iterations``.
    """
    _check_mesh(mesh)
    _check_range("scale", float(scale), 1e-3, 1e3)
    if int(iterations) != iterations or iterations < 1:
        raise MeshmarkError(f"iterations must be a positive integer, got {iterations!r}")
    target = scale * mean_edge_length(mesh) if edge_length is None else float(edge_length)
    if not (math.isfinite(target) and target > 0):
        raise MeshmarkError(f"edge_length must be positive and finite, got {edge_length!r}")
    gpy = _gpytoolbox("remesh_isotropic")
    vertices = np.array(mesh.vertices, np.float64)
    faces = np.array(mesh.faces, np.int32)
    u, g = gpy.remesh_botsch(vertices, faces, i=int(iterations), h=target, project=True)
    return _finish(u, g, f"remesh_isotropic(edge length {target:.3g})")


def _estimated_normals(points: np.ndarray, oriented: np.ndarray, neighbours: int) -> np.ndarray:
    """PCA normals of the ``neighbours`` nearest samples, flipped to agree with ``oriented``."""
    from scipy.spatial import cKDTree

    _, idx = cKDTree(points).query(points, k=neighbours)
    local = points[idx] - points[idx].mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))
    normals = vectors[:, :, 0]  # the eigenvector of the smallest eigenvalue
    flip = np.sum(normals * oriented, axis=1) < 0
    return np.where(flip[:, None], -normals, normals)


def _surface_samples(mesh: Mesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-uniform points of the surface and the unit normal of each one's triangle."""
    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    area = triangle_areas(v, f)
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(f), size=n, p=area / area.sum())
    u = rng.random((n, 2))
    fold = u.sum(axis=1) > 1.0
    u[fold] = 1.0 - u[fold]
    a, b, c = v[f[tri, 0]], v[f[tri, 1]], v[f[tri, 2]]
    points = a + u[:, :1] * (b - a) + u[:, 1:] * (c - a)
    normals = np.cross(b - a, c - a)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    return points, normals


def rescan(
    mesh: Mesh,
    n_samples: int | None = None,
    *,
    depth: int = 9,
    screening: float = 4.0,
    normals: str = "face",
    neighbours: int = 12,
    seed: int = 0,
) -> Mesh:
    """Re-scan: area-uniform samples of the surface with normals, then screened Poisson.

    A scanner's view of the surface: ``n_samples`` points drawn uniformly by area, each with a
    normal, from which screened Poisson reconstruction (Kazhdan and Hoppe, ToG 2013; the
    official code through ``gpytoolbox.point_cloud_to_mesh``) rebuilds a closed surface at
    octree ``depth``.

    Args:
        mesh: input mesh (not modified).
        n_samples: points sampled; ``None``: twice the input's vertex count.
        depth: Poisson octree depth (the output's resolution: cells of 2^-depth of the
            bounding cube).
        screening: the screening weight (how strongly the surface is held to the points).
        normals: ``"face"`` (each sample's triangle normal) or ``"estimated"`` (PCA of its
            ``neighbours`` nearest samples, oriented to agree with the triangle's normal, as
            a scanner that knows which side it looked from would).
        neighbours: samples per PCA normal (``normals="estimated"``).
        seed: seed of the sampling.

    Raises:
        MissingExtraError: gpytoolbox is not installed.
        MeshmarkError: bad ``n_samples``, ``depth``, ``screening``, ``normals``.
    """
    _check_mesh(mesh)
    n = 2 * mesh.n_vertices if n_samples is None else n_samples
    if int(n) != n or n < 100:
        raise MeshmarkError(f"n_samples must be an integer >= 100, got {n_samples!r}")
    if int(depth) != depth or not 4 <= depth <= 12:
        raise MeshmarkError(f"depth must be an integer in [4, 12], got {depth!r}")
    _check_range("screening", float(screening), 0.0, 1e6)
    if normals not in ("face", "estimated"):
        raise MeshmarkError(f"normals must be 'face' or 'estimated', got {normals!r}")
    if int(neighbours) != neighbours or neighbours < 3:
        raise MeshmarkError(f"neighbours must be an integer >= 3, got {neighbours!r}")
    gpy = _gpytoolbox("rescan")
    points, face_normals = _surface_samples(mesh, int(n), seed)
    if normals == "estimated":
        face_normals = _estimated_normals(points, face_normals, int(neighbours))
    u, g = gpy.point_cloud_to_mesh(
        points, face_normals, psr_depth=int(depth), psr_screening_weight=float(screening)
    )
    return _finish(u, g, f"rescan(depth={depth})")


class _SignedDistance:
    """Signed distance to a triangle mesh: exact distance (AABB tree), sign from the fast
    generalised winding number (inside where its magnitude exceeds 1/2, so an open mesh is
    closed across its holes, and a mesh whose faces all point inwards, winding -1 inside,
    is read as the same solid)."""

    def __init__(self, mesh: Mesh, gpy):
        self.vertices = np.asarray(mesh.vertices, np.float64)
        self.faces = np.asarray(mesh.faces, np.int32)
        self.gpy = gpy
        self.tree = gpy.squared_distance_precompute(self.vertices, self.faces)
        self.bvh = gpy.fast_winding_number_precompute(self.vertices, self.faces)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        gpy, v, f = self.gpy, self.vertices, self.faces
        sq, _, _ = gpy.squared_distance(points, v, f, use_cpp=True, cpp_aabb=self.tree)
        inside = np.abs(gpy.fast_winding_number(points, v, f, fwn_bvh=self.bvh)) > 0.5
        return np.where(inside, -1.0, 1.0) * np.sqrt(np.maximum(sq, 0.0))


def _upsample(values: np.ndarray) -> np.ndarray:
    """Trilinear refinement of a node grid ``(a, b, c)`` to ``(2a - 1, 2b - 1, 2c - 1)``."""
    out = values
    for axis in range(3):
        n = out.shape[axis]
        shape = list(out.shape)
        shape[axis] = 2 * n - 1
        fine = np.empty(shape, out.dtype)
        even = [slice(None)] * 3
        odd = [slice(None)] * 3
        even[axis], odd[axis] = slice(0, None, 2), slice(1, None, 2)
        fine[tuple(even)] = out
        lo, hi = [slice(None)] * 3, [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        fine[tuple(odd)] = 0.5 * (out[tuple(lo)] + out[tuple(hi)])
        out = fine
    return out


def _corners(values: np.ndarray):
    """The eight corner values of every cell of a node grid, as views ``(a-1, b-1, c-1)``."""
    return [
        values[
            i : values.shape[0] - 1 + i, j : values.shape[1] - 1 + j, k : values.shape[2] - 1 + k
        ]
        for i in (0, 1)
        for j in (0, 1)
        for k in (0, 1)
    ]


def _cells_to_refine(values: np.ndarray, margin: float) -> np.ndarray:
    """Cells the surface may cross: mixed signs, or no corner farther than ``margin``.

    The distance is 1-Lipschitz, so a cell with one corner farther than its diagonal plus
    the finest cell's diagonal (``margin``) holds no zero and no finest-grid node near one.
    """
    corners = _corners(values)
    positive = np.all([c > 0 for c in corners], axis=0)
    negative = np.all([c <= 0 for c in corners], axis=0)
    far = np.max([np.abs(c) for c in corners], axis=0) > margin
    return ~((positive | negative) & far)


def _nodes_of_cells(cells: np.ndarray) -> np.ndarray:
    """Nodes of the refined grid that lie in (or on) the marked cells, ``bool`` grid."""
    a, b, c = cells.shape
    nodes = np.zeros((2 * a + 1, 2 * b + 1, 2 * c + 1), bool)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                nodes[i : i + 2 * a : 2, j : j + 2 * b : 2, k : k + 2 * c : 2] |= cells
    return nodes


def _narrow_band_grid(distance, origin: np.ndarray, cells: np.ndarray, levels: int, step: float):
    """Signed distances on the finest node grid, exact wherever the isosurface can pass.

    Starts on a grid ``2^levels`` times coarser than the finest, evaluated everywhere; each
    refinement evaluates only the nodes of the cells ``_cells_to_refine`` keeps and fills
    the others by trilinear interpolation (of one sign there, so marching cubes makes no
    triangle from them).
    """
    coarse = step * 2**levels
    axes = [origin[d] + coarse * np.arange(cells[d] + 1) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    values = distance(grid.reshape(-1, 3)).reshape(grid.shape[:3])
    for level in range(levels):
        s = coarse / 2**level
        refine = _cells_to_refine(values, _SQRT3 * (s + step))
        exact_before = np.zeros(tuple(2 * n - 1 for n in values.shape), bool)
        exact_before[::2, ::2, ::2] = True
        values = _upsample(values)
        todo = np.argwhere(_nodes_of_cells(refine) & ~exact_before)
        if len(todo):
            values[tuple(todo.T)] = distance(origin + todo * (s / 2))
    return values


def sdf_extract(mesh: Mesh, resolution: int = 256) -> Mesh:
    """FuncEvade-style extraction: signed distance on a grid, marching cubes at 0.

    The surface is replaced by the zero level set of its signed distance function, sampled on
    a regular grid of ``resolution`` cells along the longest side of the bounding box (plus a
    few empty cells of margin), as an attacker who fits the SDF and isosurfaces it would get
    with a perfect fit. The distance is exact (AABB tree) and its sign the generalised
    winding number's, computed in a narrow band around the surface only
    (``_narrow_band_grid``); the result equals that of the full grid. Marching cubes is
    scikit-image's (Lewiner).

    Args:
        mesh: input mesh (not modified).
        resolution: grid cells along the longest side, in [8, 1024].

    Raises:
        MissingExtraError: gpytoolbox or scikit-image is not installed.
        MeshmarkError: bad ``resolution``.
    """
    _check_mesh(mesh)
    if int(resolution) != resolution or not 8 <= resolution <= 1024:
        raise MeshmarkError(f"resolution must be an integer in [8, 1024], got {resolution!r}")
    gpy = _gpytoolbox("sdf_extract")
    try:
        from skimage.measure import marching_cubes
    except ImportError:
        raise MissingExtraError(f"sdf_extract needs scikit-image: {_HINT}") from None
    v = np.asarray(mesh.vertices, np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    step = float((hi - lo).max()) / int(resolution)
    levels = max(0, int(math.floor(math.log2(resolution / _COARSEST_CELLS))))
    coarse = step * 2**levels
    cells = np.ceil(((hi - lo) + 2 * _GRID_PAD_CELLS * step) / coarse).astype(int)
    origin = 0.5 * (lo + hi) - 0.5 * coarse * cells
    values = _narrow_band_grid(_SignedDistance(mesh, gpy), origin, cells, levels, step)
    if not (values.min() < 0.0 < values.max()):
        raise MeshGeometryError(
            f"sdf_extract(resolution={resolution}): the winding number finds no inside (a mesh "
            "without volume, or one thinner than a grid cell everywhere)"
        )
    spacing = (step, step, step)
    verts, faces, _, _ = marching_cubes(
        values.astype(np.float32), level=0.0, spacing=spacing, allow_degenerate=False
    )
    return _finish(verts + origin, faces, f"sdf_extract(resolution={resolution})")
