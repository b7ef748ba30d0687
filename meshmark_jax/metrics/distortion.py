"""Distortion metrics: Metro's MRMS and Hausdorff, vertex SNR, displacement.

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
sampled approximation. The command line's report of them, within a time budget, is
``report.distortion_report`` (re-exported from ``meshmark_jax.metrics``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..core.errors import MeshGeometryError
from ..core.mesh import Mesh, triangle_areas
from .proximity import (
    _check_mesh,
    closest_point_on_triangle,
    point_to_mesh_distance,
    point_triangle_distance,
)

DEFAULT_SAMPLES = 50_000  # area samples per surface; the vertices are added
__all__ = [
    "DEFAULT_SAMPLES",
    "SurfaceDistances",
    "bbox_diagonal",
    "closest_point_on_triangle",
    "hausdorff",
    "max_displacement",
    "mrms",
    "point_to_mesh_distance",
    "point_triangle_distance",
    "rms_one_sided",
    "sample_surface",
    "surface_distances",
    "vertex_snr_db",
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
