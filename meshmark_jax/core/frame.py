"""Canonical frame (sec. 2): centroid, principal axis to z, spherical coordinates.

Two sets of moments are offered. The paper's (eqs 1-2) average the vertices; 15-50 %
simplification tilts that axis by 0.5-9 degrees (fish, bunny, dilo; see
benchmarks/RESULTS-experiment.md) because decimation removes vertices unevenly. The default
integrates over the surface instead: each triangle contributes its area times the exact first,
second and third moments of a uniform density on it, which depend on the shape, not on how
densely it is sampled.

Work is split the usual way: ``normalise`` runs on the host in float64 (translation and scale
out of the way, so float32 in the kernels never overflows for coordinates of 1e30 or underflows
for 1e-30), the moments and the eigen-decomposition run in ``jax.jit`` in float32.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .errors import MeshGeometryError
from .lapack_kernels import preload as _preload_lapack
from .mesh import Mesh
from .params import Params

__all__ = [
    "F32",
    "canonical_frame",
    "eigen_gap",
    "face_areas",
    "Frame",
    "Normalisation",
    "normalise",
    "principal_frame",
    "spherical",
    "surface_moments",
]

F32 = jnp.float32


class Normalisation(NamedTuple):
    """Host-side similarity taking input coordinates to a unit-sized box at the origin.

    ``x_normalised = (x - offset) / scale``.
    """

    offset: np.ndarray  # (3,) float64
    scale: float


class Frame(NamedTuple):
    """Canonical frame: centroid, principal axis and the covariance's eigenvalues.

    ``principal_frame`` (and so ``Analysis.frame``) gives it in the normalised coordinates
    of the kernels (``normalise``); ``canonical_frame`` in the mesh's own units.

    Attributes:
        center: ``(3,)`` centroid K (eq 1, or its surface version).
        axis: ``(3,)`` unit principal axis u, sign fixed so the third moment along it is >= 0.
        eigenvalues: ``(3,)`` eigenvalues of the covariance C (eq 2), ascending (squared
            units of the coordinates the frame is in).
        skewness: third central moment along ``axis`` over (second moment)^(3/2); near 0 the
            sign of the axis is ill-determined.
    """

    center: jax.Array
    axis: jax.Array
    eigenvalues: jax.Array
    skewness: jax.Array


def normalise(vertices: np.ndarray) -> tuple[np.ndarray, Normalisation]:
    """Translate the bounding-box centre to 0 and scale the largest extent to 1 (float64).

    Args:
        vertices: ``(n, 3)`` positions.

    Returns:
        ``(n, 3) float32`` normalised positions and the ``Normalisation`` used.

    Raises:
        MeshGeometryError: all vertices coincide.
    """
    v = np.asarray(vertices, np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    offset = 0.5 * (lo + hi)
    scale = float(np.max(hi - lo))
    if not np.isfinite(scale) or scale <= 0.0 or scale < 1e-300:
        raise MeshGeometryError("all vertices coincide: the mesh has no extent")
    out = ((v - offset) / scale).astype(np.float32)
    return out, Normalisation(offset, scale)


def _cubic_sum(f):
    """Complete homogeneous symmetric polynomial h3 of the three columns of ``f (m, 3)``."""
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    return (
        a * a * a
        + b * b * b
        + c * c * c
        + a * a * (b + c)
        + b * b * (a + c)
        + c * c * (a + b)
        + a * b * c
    )


def face_areas(tri: jax.Array, floor: float | None = None) -> jax.Array:
    """Areas ``(f,)`` of triangles given by their corners ``tri (f, 3, 3)`` (jit; the host
    version is ``mesh.triangle_areas``).

    Args:
        tri: ``(f, 3, 3)`` corners.
        floor: if given, the squared doubled area is floored at it before the root, so that
            the gradient stays finite on zero-area triangles.
    """
    cross = jnp.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if floor is None:
        return 0.5 * jnp.linalg.norm(cross, axis=1)
    return 0.5 * jnp.sqrt(jnp.maximum(jnp.sum(cross * cross, axis=1), floor))


def surface_moments(vertices: jax.Array, faces: jax.Array, face_weights: jax.Array | None = None):
    """Area, centroid and second moment of a uniform density on the surface.

    For a triangle (a, b, c) of area A:  int x dA = A (a + b + c) / 3 and
    int x x^T dA = A / 12 (a a^T + b b^T + c c^T + s s^T) with s = a + b + c.

    Args:
        vertices: ``(n, 3) float32``.
        faces: ``(f, 3) int32``.
        face_weights: optional ``(f,)`` density of each triangle (default 1): 0 leaves a
            triangle out, as the frame search's robust candidates do (``search``).

    Returns:
        ``(area (), centroid (3,), second (3, 3))`` with ``second = int x x^T dA / area``.
    """
    tri = vertices[faces]  # (f, 3, 3)
    area = face_areas(tri)
    if face_weights is not None:
        area = area * face_weights
    total = jnp.sum(area)
    s = jnp.sum(tri, axis=1)  # (f, 3)
    centroid = jnp.sum(area[:, None] * s, axis=0) / (3.0 * total)
    outer = jnp.einsum("fki,fkj->fij", tri, tri) + jnp.einsum("fi,fj->fij", s, s)
    second = jnp.einsum("f,fij->ij", area, outer) / (12.0 * total)
    return total, centroid, second


@partial(jax.jit, static_argnames=("moments",))
def principal_frame(
    vertices: jax.Array,
    faces: jax.Array,
    moments: str = "surface",
    face_weights: jax.Array | None = None,
    vertex_weights: jax.Array | None = None,
) -> Frame:
    """Centroid, principal axis and its sign (sec. 2, eqs 1-2).

    Args:
        vertices: ``(n, 3) float32`` normalised positions.
        faces: ``(f, 3) int32`` triangles (used by ``moments="surface"``).
        moments: ``"surface"`` or ``"vertex"`` (static).
        face_weights: optional ``(f,)`` weight of each triangle in the surface moments.
        vertex_weights: optional ``(n,)`` weight of each vertex in the vertex moments (eqs
            1-2 weighted). Both default to 1, the canonical frame; the frame search
            (``search``) sets them to 0 on geometry it leaves out.

    Returns:
        ``Frame``. The axis sign makes the third central moment along it non-negative.
    """
    vertices = vertices.astype(F32)
    if moments == "vertex":
        if vertex_weights is None:
            center = jnp.mean(vertices, axis=0)  # eq 1
            x = vertices - center
            cov = x.T @ x / x.shape[0]  # eq 2 (normalised; the scale does not move the axis)
        else:
            wv = vertex_weights.astype(F32)
            total_v = jnp.maximum(jnp.sum(wv), 1e-30)
            center = jnp.sum(wv[:, None] * vertices, axis=0) / total_v
            x = vertices - center
            cov = (wv[:, None] * x).T @ x / total_v
    else:
        total, center, second = surface_moments(vertices, faces, face_weights)
        cov = second - jnp.outer(center, center)
    _preload_lapack()  # at trace time: jaxlib's eigh kernels without all of scipy.linalg
    evals, evecs = jnp.linalg.eigh(cov)
    axis = evecs[:, 2]
    if moments == "vertex":
        proj = (vertices - center) @ axis
        if vertex_weights is None:
            m3 = jnp.mean(proj**3)
            m2 = jnp.mean(proj**2)
        else:
            m3 = jnp.sum(wv * proj**3) / total_v
            m2 = jnp.sum(wv * proj**2) / total_v
    else:
        tri = vertices[faces]
        area = face_areas(tri)  # the same expression as in surface_moments: XLA shares it
        if face_weights is not None:
            area = area * face_weights
        f = (tri - center) @ axis  # (f, 3) linear coordinate at the corners
        m3 = jnp.sum(area * _cubic_sum(f)) / (10.0 * total)  # int f^3 dA = A h3 / 10
        m2 = evals[2]
    sign = jnp.where(m3 < 0, -1.0, 1.0).astype(F32)
    skew = jnp.abs(m3) / jnp.maximum(m2, 1e-30) ** 1.5
    return Frame(center, axis * sign, evals, skew)


@jax.jit
def spherical(vertices: jax.Array, frame: Frame):
    """Radius and polar angle of each vertex in the canonical frame.

    Args:
        vertices: ``(n, 3) float32`` normalised positions.
        frame: ``Frame``.

    Returns:
        ``r (n,)`` distances to the centre and ``theta (n,)`` in [0, pi], the angle to the
        principal axis (the azimuth phi is never used by the scheme).
    """
    x = vertices.astype(F32) - frame.center
    r = jnp.linalg.norm(x, axis=1)
    cos = (x @ frame.axis) / jnp.maximum(r, 1e-30)
    theta = jnp.arccos(jnp.clip(cos, -1.0, 1.0))
    return r, theta


def eigen_gap(frame: Frame) -> float:
    """Relative gap (l1 - l2) / l1 between the two largest eigenvalues (0: axis undefined)."""
    ev = np.asarray(frame.eigenvalues, np.float64)
    return float((ev[2] - ev[1]) / ev[2]) if ev[2] > 0 else 0.0


def canonical_frame(mesh: Mesh, params: Params | None = None) -> Frame:
    """Canonical frame of a mesh in *input* coordinates (centre in the mesh's units).

    Args:
        mesh: the mesh.
        params: selects ``moments``; ``Params()`` if omitted.
    """
    params = params or Params()
    v32, norm = normalise(mesh.vertices)
    fr = principal_frame(
        jnp.asarray(v32), jnp.asarray(mesh.faces, jnp.int32), moments=params.moments
    )
    center = np.asarray(fr.center, np.float64) * norm.scale + norm.offset
    return Frame(
        center,
        np.asarray(fr.axis, np.float64),
        np.asarray(fr.eigenvalues, np.float64) * norm.scale**2,
        np.asarray(fr.skewness, np.float64),
    )
