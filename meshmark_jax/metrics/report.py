"""The distortion report of ``meshmark embed``: every figure of ``distortion``, in a time budget.

``distortion_report`` measures MRMS, Hausdorff, vertex SNR and displacement of a marked mesh
against its original. Exact distances (libigl's AABB tree) cost about a microsecond a point on
a well-shaped mesh and far more on a pathological one, so the report bounds its time
(``max_seconds``): it measures every vertex up to ``max_vertices`` and an unbiased random
subset beyond, switches to the first-order estimate (``first_order_rms``) for an embedding's
output on huge meshes, and says in its ``method`` which it did.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..core.errors import MeshGeometryError
from ..core.mesh import Mesh, triangle_areas
from ..core.progress import Progress
from .distortion import (
    DEFAULT_SAMPLES,
    _scaled,
    bbox_diagonal,
    max_displacement,
    sample_surface,
    vertex_snr_db,
)
from .proximity import _check_mesh, build_surface_index, distances_within

__all__ = [
    "DEFAULT_FIRST_ORDER_VERTICES",
    "DEFAULT_MAX_VERTICES",
    "DEFAULT_REPORT_SECONDS",
    "distortion_report",
    "first_order_rms",
]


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
        original, modified, n_samples, seed, max_vertices, first_order_above, max_seconds, progress
    )
    diagonal, mrms_abs = bbox_diagonal(original), max(rms_ab, rms_ba)
    return {
        "mrms_pct": _scaled(mrms_abs, diagonal, True),
        "mrms": mrms_abs,
        "rms_a_to_b": rms_ab,
        "rms_b_to_a": rms_ba,
        "hausdorff_pct": _scaled(haus, diagonal, True),
        "hausdorff": haus,
        **_correspondence_figures(original, modified, diagonal),
        "bbox_diagonal": diagonal,
        "n_samples": int(n_samples),
        "exact": method == "metro",
        "vertex_samples": vertex_samples,
        "method": method,
    }


def _surface_figures(
    original, modified, n_samples, seed, max_vertices, first_order_above, max_seconds, progress
):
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
        out = (
            *first_order_rms(original, modified, n_samples, used=used),
            max_displacement(original, modified),
            0,
            "first-order",
        )
    else:
        n_modified = np.count_nonzero(np.bincount(modified.faces.ravel()))
        exact = ab[2] == used.size and ba[2] == n_modified
        out = (
            ab[0],
            ba[0],
            max(ab[1], ba[1]),
            int(max(ab[2], ba[2])),
            "metro" if exact and ab[3] and ba[3] else "metro-sampled",
        )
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
        normal = np.stack(
            [np.bincount(f.ravel(), np.repeat(cross[:, j], 3), v.shape[0]) for j in range(3)],
            axis=1,
        )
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
    return {
        "snr_db": vertex_snr_db(original, modified),
        "max_displacement": disp,
        "max_displacement_pct": _scaled(disp, diagonal, True),
    }


def _one_side(source: Mesh, target: Mesh, n_samples: int, seed: int, max_vertices, deadline: float):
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
