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


def _signed_volumes(c: np.ndarray) -> np.ndarray:
    """``(f,)`` signed volumes ``det(v1, v2, v3) / 6`` of the tetrahedra from the origin, for
    corners ``c (3 corners, 3 coordinates, f)``."""
    a, b, d = c
    cross = (b[1] * d[2] - b[2] * d[1], b[2] * d[0] - b[0] * d[2], b[0] * d[1] - b[1] * d[0])
    return (a[0] * cross[0] + a[1] * cross[1] + a[2] * cross[2]) / 6.0


def fourth_moment(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``M (3, 3)`` of the module docstring for the closed solid of ``faces`` (float64).

    Written on rows of all faces, ``(3 corners, 3 coordinates, f)``: numpy's batched 3 x 3
    products cost 5-10 times as much for the horse's 97k faces."""
    v = np.asarray(vertices, np.float64)
    c = np.ascontiguousarray(v[np.asarray(faces, np.int64)].transpose(1, 2, 0))
    volume = _signed_volumes(c)
    total = float(np.sum(volume))
    if total == 0.0:
        raise ValueError("the faces enclose no volume")
    centre = (c.sum(axis=0) @ volume) / (4.0 * total)  # the tetrahedra's centroids
    c = c - centre[None, :, None]
    volume = _signed_volumes(c)
    gram = {}  # v_p . v_q for p <= q, (f,) each
    for p in range(3):
        for q in range(p, 3):
            gram[p, q] = c[p][0] * c[q][0] + c[p][1] * c[q][1] + c[p][2] * c[q][2]
    weight = {}  # volume * sum_pq w_pqrs (v_p . v_q) for r <= s (w is symmetric in all four)
    for r in range(3):
        for s in range(r, 3):
            terms = ((2.0 - (p == q)) * _WEIGHTS[p, q, r, s] * gram[p, q] for p, q in gram)
            weight[r, s] = volume * sum(terms)
    m = np.zeros((3, 3))
    for r in range(3):
        y = sum(weight[min(r, s), max(r, s)] * c[s] for s in range(3))  # (3, f)
        m += c[r] @ y.T
    m /= total
    return 0.5 * (m + m.T)


def fourth_moment_axes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(eigenvalues (3,) descending, eigenvectors (3, 3) as columns)`` of ``fourth_moment``:
    the same shapes as the surface covariance's in ``surface_stats``, which signs and uses
    them."""
    evals, evecs = np.linalg.eigh(fourth_moment(vertices, faces))
    return evals[::-1], evecs[:, ::-1]
