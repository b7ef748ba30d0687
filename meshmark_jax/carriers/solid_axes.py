"""Axes of a closed solid from its fourth volume moments: the whitened surface mark's frame
(``SurfaceCells(axes="volume")``, the whitened carrier's default since session 13; issue 21,
benchmarks/RESULTS-stretch.md, session 13).

**Why.** In the whitened frame (``detection.affine``) the solid's second volume moments are
the identity, so its axes must come from something else. Session 11 took them from the
whitened *surface's* covariance (``surface_stats``). That tensor's second gap is small on
elongated models (the horse: ``(l2 - l3) / l2 = 0.097``), and its area weights move under
quantisation (8 bits snaps the horse's vertices to a grid of about its edge length, and the
area a face keeps depends on how it lies against the grid's axes): the axes u2, u3 turn by
2.5 degrees about u1, and the mark, read in cells of 10 degrees, falls from z 16.4 to 0.5
(read in the marked mesh's own frame, the same copy reads 12.5). Volumes hardly move under
such an edit.

**What.** The tensor

.. math::

    M = \\frac{1}{V} \\int_V |x - c|^2 (x - c)(x - c)^T \\, dV,

c the solid's centroid: a rotation of the solid turns M the same way, so its eigenvectors
are a frame of the whitened solid that an affine map of the input leaves in place (up to the
whitening's own rotation, which they fix). On the horse, bunny and fish its axes move by
0.01-0.16 degrees under 8-bit quantisation (the surface covariance's: 0.3-2.5), 0.01 under
0.1 % noise and 0.00-0.09 under 50 % simplification.

**How.** Exactly, by signed tetrahedra from c: for a tetrahedron with corners c, v1, v2, v3
(relative to c) the point is ``x = sum_k lambda_k v_k`` with ``lambda`` uniform on the
simplex (Dirichlet(1, 1, 1, 1)), whose fourth moments are ``E[lambda_p lambda_q lambda_r
lambda_s] = prod(n_k!) / 840`` (n_k: how often corner k occurs among p, q, r, s). So

.. math::

    \\int_T |x|^2 x x^T = |T| \\sum_{p,q,r,s} \\frac{\\prod n_k!}{840}
    (v_p \\cdot v_q)\\, v_r v_s^T ,

summed over the faces with the signed volume ``det(v1, v2, v3) / 6``. The solid must be
closed and consistently oriented (``detection.affine.closed_solid`` closes a mesh's holes);
the signs fall out of the orientation, so the result does not depend on it.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

__all__ = ["fourth_moment", "fourth_moment_axes"]


def _dirichlet_weights() -> np.ndarray:
    """``(3, 3, 3, 3)``: ``prod(n_k!) / 840`` for each corner index tuple (p, q, r, s)."""
    w = np.zeros((3, 3, 3, 3))
    for index in itertools.product(range(3), repeat=4):
        w[index] = math.prod(math.factorial(index.count(k)) for k in range(3)) / 840.0
    return w


_WEIGHTS = _dirichlet_weights()


def _solid_centroid(corners: np.ndarray) -> tuple[np.ndarray, float]:
    """The centroid and the signed volume of the solid of ``corners (f, 3, 3)``."""
    volume = np.linalg.det(corners) / 6.0  # tetrahedra from the origin
    total = float(np.sum(volume))
    if total == 0.0:
        raise ValueError("the faces enclose no volume")
    return (volume @ corners.sum(axis=1)) / (4.0 * total), total


def fourth_moment(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``M (3, 3)`` of the module docstring for the closed solid of ``faces`` (float64)."""
    v = np.asarray(vertices, np.float64)
    corners = v[np.asarray(faces, np.int64)]  # (f, 3 corners, 3)
    centre, total = _solid_centroid(corners)
    corners = corners - centre
    volume = np.linalg.det(corners) / 6.0
    gram = np.einsum("fpa,fqa->fpq", corners, corners)  # v_p . v_q
    weight = np.einsum("pqrs,fpq->frs", _WEIGHTS, gram) * volume[:, None, None]
    m = np.einsum("frs,fri,fsj->ij", weight, corners, corners) / total
    return 0.5 * (m + m.T)


def fourth_moment_axes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(eigenvalues (3,) descending, eigenvectors (3, 3) as columns)`` of ``fourth_moment``:
    the same shapes as the surface covariance's in ``surface_stats``, which signs and uses
    them."""
    evals, evecs = np.linalg.eigh(fourth_moment(vertices, faces))
    return evals[::-1], evecs[:, ::-1]
