"""Distortion metrics: Metro's MRMS and Hausdorff, vertex SNR, displacement, the report.

Everything here runs on the host in NumPy/SciPy. Surface metrics follow Metro (Cignoni et al.
1998; MeshLab's Hausdorff filter is Metro), as the benchmark of Wang et al. (SMI 2010) does:
points are sampled on one surface (area-uniform, with a fixed seed, plus the mesh's vertices),
the exact distance from each sample to the *other* surface is measured, and the one-sided
figures of the two directions are combined:

.. math::

    d_{\\mathrm{RMS}}(A \\to B) = \\Big(\\tfrac{1}{|S_A|} \\sum_{p \\in S_A} d(p, B)^2\\Big)^{1/2},
    \\qquad \\mathrm{MRMS}(A, B) = \\max\\big(d_{\\mathrm{RMS}}(A \\to B),
    d_{\\mathrm{RMS}}(B \\to A)\\big),

and the Hausdorff distance uses ``max`` in place of the RMS. Relative figures are in % of the
bounding-box diagonal of the *first* (reference) mesh.

Distances are exact point-to-triangle distances (``proximity``, libigl's AABB tree), not a
sampled approximation; ``distortion_report`` bounds its time (``max_seconds``) by measuring
fewer points where the tree is slow, and says so in its ``method``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ..core.errors import MeshGeometryError
from ..core.mesh import Mesh, triangle_areas
from ..core.progress import Progress
from .proximity import (
    _check_mesh,
    build_surface_index,
    closest_point_on_triangle,
    distances_within,
    point_to_mesh_distance,
    point_triangle_distance,
)

DEFAULT_SAMPLES = 50_000  # area samples per surface; the vertices are added
__all__ = [
    "DEFAULT_FIRST_ORDER_VERTICES", "DEFAULT_MAX_VERTICES", "DEFAULT_REPORT_SECONDS",
    "DEFAULT_SAMPLES", "SurfaceDistances", "bbox_diagonal", "closest_point_on_triangle",
    "distortion_report", "first_order_rms", "hausdorff", "max_displacement", "mrms",
    "point_to_mesh_distance", "point_triangle_distance", "rms_one_sided", "sample_surface",
    "surface_distances", "vertex_snr_db",
]


def _check_same_vertex_count(original: Mesh, modified: Mesh) -> None:
    _check_mesh(original, "original")
    _check_mesh(modified, "modified")
    if original.vertices.shape != modified.vertices.shape:
        raise MeshGeometryError(
            "original and modified must have the same vertices (n, 3) in the same order, got "
            f"{original.vertices.shape} and {modified.vertices.shape}; use mrms/hausdorff for "
            "meshes whose connectivity differs"
        )


def bbox_diagonal(mesh: Mesh) -> float:
    """Length of the diagonal of the axis-aligned bounding box of ``mesh.vertices``."""
    v = mesh.vertices
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


# ----------------------------------------------------------------------------------------------
# Sampling and surface metrics


def sample_surface(
    mesh: Mesh, n_samples: int = DEFAULT_SAMPLES, seed: int = 0, include_vertices: bool = True
) -> np.ndarray:
    """Area-uniform random points on a mesh, plus its (referenced) vertices.

    Args:
        mesh: the surface.
        n_samples: number of random points (area-uniform over the faces).
        seed: seed of ``np.random.default_rng``; the same seed gives the same points.
        include_vertices: append the vertices that faces use, as Metro's vertex sampling does.

    Returns:
        ``(n_samples [+ n_used_vertices], 3) float`` points on the surface.
    """
    _check_mesh(mesh, "mesh")
    n_samples = int(n_samples)
    if n_samples < 0:
        raise MeshGeometryError(f"n_samples must be >= 0, got {n_samples}")
    corners = mesh.vertices[mesh.faces]
    area = triangle_areas(mesh.vertices, mesh.faces)
    total = area.sum()
    parts = []
    if n_samples and total > 0:
        rng = np.random.default_rng(seed)
        face = rng.choice(area.size, size=n_samples, p=area / total)
        r1, r2 = rng.random(n_samples), rng.random(n_samples)
        s = np.sqrt(r1)  # uniform on the triangle (Osada et al. 2002)
        bary = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
        parts.append(np.einsum("mk,mkd->md", bary, corners[face]))
    if include_vertices:
        parts.append(mesh.vertices[np.flatnonzero(np.bincount(mesh.faces.ravel()))])
    if not parts:
        raise MeshGeometryError("mesh has zero area and include_vertices=False: nothing to sample")
    return np.concatenate(parts, axis=0)


class SurfaceDistances(NamedTuple):
    """Per-sample distances of the two directions of a Metro comparison.

    Attributes:
        a_to_b: ``(s_a,) float`` distances from samples of ``a`` to the surface of ``b``.
        b_to_a: ``(s_b,) float`` distances from samples of ``b`` to the surface of ``a``.
        diagonal: bounding-box diagonal of ``a`` (the unit of relative figures).
    """

    a_to_b: np.ndarray
    b_to_a: np.ndarray
    diagonal: float


def surface_distances(
    a: Mesh, b: Mesh, n_samples: int = DEFAULT_SAMPLES, seed: int = 0
) -> SurfaceDistances:
    """Sample both surfaces and measure exact distances to the other (Metro's two directions)."""
    _check_mesh(a, "a")
    _check_mesh(b, "b")
    a_to_b = point_to_mesh_distance(sample_surface(a, n_samples, seed), b)
    b_to_a = point_to_mesh_distance(sample_surface(b, n_samples, seed), a)
    return SurfaceDistances(a_to_b, b_to_a, bbox_diagonal(a))


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(d * d)))


def _scaled(value: float, diagonal: float, relative: bool) -> float:
    if not relative:
        return value
    if diagonal <= 0:
        raise MeshGeometryError("reference mesh has a zero bounding-box diagonal")
    return 100.0 * value / diagonal


def rms_one_sided(
    source: Mesh,
    target: Mesh,
    n_samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    relative: bool = False,
) -> float:
    """One-sided RMS distance from the surface of ``source`` to the surface of ``target``.

    Args:
        source: the sampled mesh.
        target: the mesh distances are measured to.
        n_samples: area-uniform samples on ``source`` (its vertices are added).
        seed: sampling seed.
        relative: if True, in % of the bounding-box diagonal of ``source``; else absolute.
    """
    d = point_to_mesh_distance(sample_surface(source, n_samples, seed), target)
    return _scaled(_rms(d), bbox_diagonal(source), relative)


def mrms(
    a: Mesh, b: Mesh, n_samples: int = DEFAULT_SAMPLES, seed: int = 0, relative: bool = True
) -> float:
    """Maximum of the two one-sided RMS surface distances (Metro's MRMS).

    .. math:: \\mathrm{MRMS} = \\max(d_{\\mathrm{RMS}}(a \\to b), d_{\\mathrm{RMS}}(b \\to a))

    Args:
        a: reference mesh (its bounding-box diagonal is the unit when ``relative``).
        b: compared mesh; its connectivity may differ from ``a``'s.
        n_samples: area-uniform samples per surface (vertices are added).
        seed: sampling seed.
        relative: if True (default) in % of the bounding-box diagonal of ``a``; else absolute.
    """
    sd = surface_distances(a, b, n_samples, seed)
    return _scaled(max(_rms(sd.a_to_b), _rms(sd.b_to_a)), sd.diagonal, relative)


def hausdorff(
    a: Mesh, b: Mesh, n_samples: int = DEFAULT_SAMPLES, seed: int = 0, relative: bool = True
) -> float:
    """Symmetric Hausdorff distance between two surfaces, on the samples of ``mrms``.

    Args:
        a: reference mesh (its bounding-box diagonal is the unit when ``relative``).
        b: compared mesh.
        n_samples: area-uniform samples per surface (vertices are added).
        seed: sampling seed.
        relative: if True (default) in % of the bounding-box diagonal of ``a``; else absolute.
    """
    sd = surface_distances(a, b, n_samples, seed)
    return _scaled(max(float(sd.a_to_b.max()), float(sd.b_to_a.max())), sd.diagonal, relative)


# ----------------------------------------------------------------------------------------------
# Vertex-correspondence metrics


def vertex_snr_db(original: Mesh, modified: Mesh) -> float:
    """Signal-to-noise ratio of a vertex displacement, in dB.

    .. math::

        \\mathrm{SNR} = 10 \\log_{10} \\frac{\\sum_i \\lVert v_i - \\bar v \\rVert^2}
        {\\sum_i \\lVert v'_i - v_i \\rVert^2}

    with :math:`\\bar v` the vertex centroid of ``original``. Returns ``inf`` when nothing moved.

    Raises:
        MeshGeometryError: the meshes do not have the same vertex count.
    """
    _check_same_vertex_count(original, modified)
    v, w = original.vertices, modified.vertices
    signal = float(np.sum((v - v.mean(axis=0)) ** 2))
    noise = float(np.sum((w - v) ** 2))
    if noise == 0:
        return math.inf
    if signal == 0:
        raise MeshGeometryError("original has all vertices at one point: SNR is undefined")
    return 10.0 * math.log10(signal / noise)


def max_displacement(original: Mesh, modified: Mesh, relative: bool = False) -> float:
    """Largest vertex displacement ``max_i |v'_i - v_i|``.

    Args:
        original: reference mesh.
        modified: same vertices ``(n, 3)`` in the same order, moved.
        relative: if True in % of the bounding-box diagonal of ``original``; else absolute.
    """
    _check_same_vertex_count(original, modified)
    disp = float(np.linalg.norm(modified.vertices - original.vertices, axis=1).max())
    return _scaled(disp, bbox_diagonal(original), relative)


#: ``distortion_report`` measures every vertex up to this many; beyond, a random subset of
#: this size stands for them (an unbiased estimate of the mean square; see the function).
DEFAULT_MAX_VERTICES = 100_000
#: Beyond this many used vertices, when the two meshes share their faces (an embedding's
#: output), the report's surface figures are first-order estimates (``first_order_rms``).
DEFAULT_FIRST_ORDER_VERTICES = 1_000_000
#: ``distortion_report``'s default time budget, seconds (benchmarks/RESULTS-speed.md).
DEFAULT_REPORT_SECONDS = 60.0


def distortion_report(
    original: Mesh,
    modified: Mesh,
    n_samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    *,
    max_vertices: int | None = DEFAULT_MAX_VERTICES,
    first_order_above: int | None = DEFAULT_FIRST_ORDER_VERTICES,
    max_seconds: float | None = DEFAULT_REPORT_SECONDS,
    progress: Callable | None = None,
) -> dict[str, float]:
    """All distortion figures of ``modified`` against ``original``.

    Surface figures use Metro's samples (``n_samples`` area-uniform points plus the
    vertices). A mesh with more than ``max_vertices`` used vertices has a random subset of
    ``max_vertices`` of them measured instead, each weighted by ``n_used / max_vertices``,
    so the mean square distance (hence MRMS) is an unbiased estimate of the exact figure's,
    and Hausdorff, a maximum over fewer points, can only be lower than on all of them
    (``max_displacement`` bounds it from above when the vertices correspond).
    ``max_vertices=None`` measures every vertex. Beyond ``first_order_above`` used vertices
    (``None``: never), meshes with the same faces get ``first_order_rms`` (seconds, not
    minutes, at millions of vertices) and Hausdorff's upper bound ``max_displacement``.
    ``max_seconds`` (``None``: no limit) bounds the surface figures' time: each side measures
    its samples in a seeded random order until its share (half, then the rest) is spent; a
    side cut short gives meshes with the same faces ``first_order_rms``, others the measured
    subset (``"metro-sampled"``). SNR and displacement are exact, ``nan`` when the vertex
    counts differ. ``progress`` gets ``progress.Progress("distortion", i, 2)`` per direction.

    Returns:
        dict with keys ``mrms_pct``, ``mrms``, ``rms_a_to_b``, ``rms_b_to_a`` (absolute),
        ``hausdorff_pct``, ``hausdorff``, ``snr_db``, ``max_displacement``,
        ``max_displacement_pct``, ``bbox_diagonal``, ``n_samples`` (int), ``exact`` (bool:
        every vertex measured), ``vertex_samples`` (int, vertices measured per side) and
        ``method`` (``"metro"``, ``"metro-sampled"`` or ``"first-order"``).
    """
    _check_mesh(original, "original")
    _check_mesh(modified, "modified")
    if max_vertices is not None and int(max_vertices) < 1:
        raise MeshGeometryError(f"max_vertices must be >= 1 or None, got {max_vertices}")
    rms_ab, rms_ba, haus, vertex_samples, method = _surface_figures(
        original, modified, n_samples, seed, max_vertices, first_order_above, max_seconds,
        progress)  # fmt: skip
    diagonal, mrms_abs = bbox_diagonal(original), max(rms_ab, rms_ba)
    return {"mrms_pct": _scaled(mrms_abs, diagonal, True), "mrms": mrms_abs,
            "rms_a_to_b": rms_ab, "rms_b_to_a": rms_ba,
            "hausdorff_pct": _scaled(haus, diagonal, True), "hausdorff": haus,
            **_correspondence_figures(original, modified, diagonal), "bbox_diagonal": diagonal,
            "n_samples": int(n_samples), "exact": method == "metro",
            "vertex_samples": vertex_samples, "method": method}  # fmt: skip


def _surface_figures(original, modified, n_samples, seed, max_vertices, first_order_above,
                     max_seconds, progress):  # fmt: skip
    """Both one-sided RMS, Hausdorff, vertices measured per side and the method's name."""
    used = np.flatnonzero(np.bincount(original.faces.ravel()))  # np.unique, 20x faster
    start = time.perf_counter()
    budget = math.inf if max_seconds is None else max(float(max_seconds), 0.0)
    same = _same_faces(original, modified)
    first_order = first_order_above is not None and used.size > int(first_order_above) and same
    if not first_order:
        ab = _one_side(original, modified, n_samples, seed, max_vertices, start + budget / 2)
        if progress is not None:
            progress(Progress("distortion", 1, 2))
        ba = _one_side(modified, original, n_samples, seed, max_vertices, start + budget)
        first_order = same and not (ab[3] and ba[3])  # a side cut short by the budget
    if first_order:
        out = (*first_order_rms(original, modified, n_samples, used=used),
               max_displacement(original, modified), 0, "first-order")  # fmt: skip
    else:
        n_modified = np.count_nonzero(np.bincount(modified.faces.ravel()))
        exact = ab[2] == used.size and ba[2] == n_modified
        out = (ab[0], ba[0], max(ab[1], ba[1]), int(max(ab[2], ba[2])),
               "metro" if exact and ab[3] and ba[3] else "metro-sampled")  # fmt: skip
    if progress is not None:
        progress(Progress("distortion", 2, 2))
    return out


def _same_faces(a: Mesh, b: Mesh) -> bool:
    return a.vertices.shape == b.vertices.shape and np.array_equal(a.faces, b.faces)


def first_order_rms(original: Mesh, modified: Mesh, n_samples: int = DEFAULT_SAMPLES, *, used=None):
    """First-order estimates ``(rms_a_to_b, rms_b_to_a)`` of Metro's one-sided RMS distances,
    for ``modified`` made by moving ``original``'s vertices (same faces).

    For a displacement delta small against the feature size, the distance from a point p of
    one surface to the other is, to first order, n . delta(p) with n the other surface's
    normal (face normal inside a face, where delta is linear; vertex normal at a vertex). Over
    a face with corner components c_i, area-uniform barycentric lambda give a mean
    (sum_i lambda_i c_i)^2 of (sum_i c_i^2 + (sum_i c_i)^2) / 12: the area part needs no
    sampling. Vertices are weighted as in Metro's samples (``n_samples`` area points beside
    every used vertex). O(faces), no distance index; error against the exact report -5 % to
    +12 % on four shared meshes (benchmarks/RESULTS-large.md).
    """
    d = np.asarray(modified.vertices, np.float64) - np.asarray(original.vertices, np.float64)
    f = np.asarray(original.faces, np.int64)
    used = np.unique(f) if used is None else used  # the vertices faces use (callers may know)
    out = []
    for src, dst in ((original, modified), (modified, original)):
        v = np.asarray(dst.vertices, np.float64)
        cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        unit = cross / np.maximum(np.linalg.norm(cross, axis=1), 1e-300)[:, None]
        c = np.stack([np.einsum("gj,gj->g", unit, d[f[:, k]]) for k in range(3)], axis=1)
        per_face = (np.einsum("gk,gk->g", c, c) + c.sum(axis=1) ** 2) / 12.0
        area = triangle_areas(src.vertices, f)
        area_part = float(per_face @ area) / max(float(area.sum()), 1e-300)
        normal = np.stack([np.bincount(f.ravel(), np.repeat(cross[:, j], 3), v.shape[0])
                           for j in range(3)], axis=1)  # fmt: skip
        normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
        at_vertex = np.einsum("ij,ij->i", normal[used], d[used])
        mean_sq = (n_samples * area_part + float(at_vertex @ at_vertex)) / (n_samples + used.size)
        out.append(math.sqrt(mean_sq))
    return out[0], out[1]


def _correspondence_figures(original: Mesh, modified: Mesh, diagonal: float) -> dict:
    """SNR and largest displacement when the vertices correspond; ``nan`` when they do not."""
    if original.vertices.shape != modified.vertices.shape:
        return dict.fromkeys(("snr_db", "max_displacement", "max_displacement_pct"), math.nan)
    disp = max_displacement(original, modified)
    return {"snr_db": vertex_snr_db(original, modified), "max_displacement": disp,
            "max_displacement_pct": _scaled(disp, diagonal, True)}  # fmt: skip


def _one_side(source: Mesh, target: Mesh, n_samples: int, seed: int, max_vertices,
              deadline: float):  # fmt: skip
    """RMS and maximum of the distances from samples of ``source`` to ``target``, vertices
    measured, and whether every sample was: all vertices up to ``max_vertices``, else a
    random subset weighted to stand for all; the samples go in a seeded random order, so
    those measured before ``deadline`` (a ``time.perf_counter`` reading) are a random subset."""
    points = sample_surface(source, n_samples, seed)  # area samples, then the used vertices
    n_used = int(np.count_nonzero(np.bincount(source.faces.ravel())))
    n_area = points.shape[0] - n_used
    weight, keep = 1.0, n_used
    if max_vertices is not None and n_used > int(max_vertices):
        keep = int(max_vertices)
        weight = n_used / keep
        rng = np.random.default_rng([seed, 1])
        pick = np.sort(rng.choice(n_used, keep, replace=False))
        points = np.concatenate([points[:n_area], points[n_area + pick]])
    order = np.random.default_rng([seed, 2]).permutation(points.shape[0])
    index = build_surface_index(target)  # one index on target for both parts
    d = distances_within(index, points[order], None if math.isinf(deadline) else deadline)
    w = np.where(order[: d.size] < n_area, 1.0, weight)
    mean_sq = float(np.sum(w * d * d)) / float(np.sum(w))
    n_vertices = int(np.count_nonzero(order[: d.size] >= n_area))
    return math.sqrt(mean_sq), float(d.max()), n_vertices, d.size == points.shape[0]
