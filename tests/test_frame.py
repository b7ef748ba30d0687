"""Canonical frame against NumPy references, and its invariances."""

import jax.numpy as jnp
import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.core.frame import normalise, principal_frame, spherical, surface_moments

from .conftest import rotation


def reference_surface_moments(v, f):
    """Monte-Carlo-free reference: exact per-triangle formulas in float64, looped."""
    area_t, c_t, m2_t = 0.0, np.zeros(3), np.zeros((3, 3))
    for a, b, c in v[f]:
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
        # Second moment of a triangle by 3-point-free exact formula via barycentric samples:
        # int x x^T dA = A/12 (sum v v^T + s s^T)
        s = a + b + c
        area_t += area
        c_t += area * s / 3
        m2_t += area / 12 * (np.outer(a, a) + np.outer(b, b) + np.outer(c, c) + np.outer(s, s))
    return area_t, c_t / area_t, m2_t / area_t


def test_triangle_second_moment_matches_quadrature():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=(3, 3))
    # high-order quadrature by dense barycentric sampling on a grid
    n = 400
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    keep = i + j < n
    u, w = (i[keep] + 1 / 3) / n, (j[keep] + 1 / 3) / n
    pts = a + u[:, None] * (b - a) + w[:, None] * (c - a)
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
    quad = pts.T @ pts / pts.shape[0]
    _, _, m2 = reference_surface_moments(np.stack([a, b, c]), np.array([[0, 1, 2]]))
    np.testing.assert_allclose(m2, quad, rtol=0, atol=2e-2 * np.abs(quad).max())
    assert area > 0


def test_surface_moments_match_reference(spot):
    v32, _ = normalise(spot.vertices)
    area, cen, m2 = surface_moments(jnp.asarray(v32), jnp.asarray(spot.faces, jnp.int32))
    ra, rc, rm2 = reference_surface_moments(v32.astype(np.float64), spot.faces)
    np.testing.assert_allclose(float(area), ra, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(cen), rc, atol=1e-6)
    np.testing.assert_allclose(np.asarray(m2), rm2, atol=1e-6)


@pytest.mark.parametrize("moments", ["surface", "vertex"])
def test_principal_axis_matches_numpy(spot, moments):
    v32, _ = normalise(spot.vertices)
    v = v32.astype(np.float64)
    if moments == "vertex":
        k = v.mean(axis=0)
        cov = (v - k).T @ (v - k) / len(v)
    else:
        _, k, m2 = reference_surface_moments(v, spot.faces)
        cov = m2 - np.outer(k, k)
    u = np.linalg.eigh(cov)[1][:, 2]
    fr = principal_frame(jnp.asarray(v32), jnp.asarray(spot.faces, jnp.int32), moments=moments)
    assert abs(abs(float(np.dot(np.asarray(fr.axis), u))) - 1) < 1e-5
    np.testing.assert_allclose(np.asarray(fr.center), k, atol=1e-6)


@pytest.mark.parametrize("moments", ["surface", "vertex"])
def test_frame_invariances_including_axis_flip(spot, moments):
    params = mm.Params(moments=moments)
    an0 = mm.analyse(spot, params)
    for rot in [rotation([1, 0, 0], 180), rotation([0.3, 1, -0.2], 73), rotation([0, 0, 1], 180)]:
        moved = mm.Mesh(2.7 * spot.vertices @ rot.T + np.array([5.0, -3.0, 1e3]), spot.faces)
        an1 = mm.analyse(moved, params)
        np.testing.assert_allclose(np.asarray(an1.theta), np.asarray(an0.theta), atol=2e-4)
        # d_r in input units scales with the mesh (eq 4)
        d0 = np.asarray(an0.d) * an0.norm.scale * 2.7
        d1 = np.asarray(an1.d) * an1.norm.scale
        np.testing.assert_allclose(d1, d0, atol=2e-5 * np.abs(d0).max())


def test_canonical_frame_in_input_units(spot):
    fr = mm.canonical_frame(spot)
    moved = mm.Mesh(spot.vertices * 10 + 4.0, spot.faces)
    fr2 = mm.canonical_frame(moved)
    np.testing.assert_allclose(fr2.center, fr.center * 10 + 4.0, atol=1e-4)
    np.testing.assert_allclose(fr2.axis, fr.axis, atol=1e-5)
    np.testing.assert_allclose(fr2.eigenvalues, fr.eigenvalues * 100, rtol=1e-4)


def test_spherical_hand_case():
    fr = mm.Frame(jnp.zeros(3), jnp.array([0.0, 0.0, 1.0]), jnp.ones(3), jnp.ones(()))
    v = jnp.array([[0.0, 0.0, 2.0], [1.0, 0.0, 0.0], [0.0, 0.0, -3.0], [1.0, 0.0, 1.0]])
    r, theta = spherical(v, fr)
    np.testing.assert_allclose(np.asarray(r), [2, 1, 3, np.sqrt(2)], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(theta), [0, np.pi / 2, np.pi, np.pi / 4], atol=1e-6)
