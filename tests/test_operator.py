"""Neighbourhood operator H against a dense NumPy reference."""

import jax.numpy as jnp
import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.operator import build_neighbourhood, mesh_edges, neighbour_mean, residual


def dense_umbrella(faces, n):
    a = np.zeros((n, n))
    for f in faces:
        for i in range(3):
            p, q = f[i], f[(i + 1) % 3]
            if p != q:
                a[p, q] = a[q, p] = 1
    deg = a.sum(1)
    return a / np.where(deg > 0, deg, 1)[:, None], deg > 0


def test_hand_case_tetrahedron_plus_isolated_vertex():
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    mesh = mm.Mesh(np.zeros((5, 3)), faces)  # vertex 4 is isolated
    op = build_neighbourhood(mesh)
    r = jnp.array([1.0, 2.0, 3.0, 4.0, 9.0])
    np.testing.assert_allclose(np.asarray(neighbour_mean(op, r))[:4], [3.0, 8 / 3, 7 / 3, 2.0])
    np.testing.assert_allclose(np.asarray(residual(op, r)), [-2.0, -2 / 3, 2 / 3, 2.0, 0.0],
                               rtol=1e-6)
    assert np.asarray(op.valid).tolist() == [True, True, True, True, False]


@pytest.mark.parametrize("kind", ["umbrella", "area"])
def test_operator_rows_sum_to_one_and_scale_covariant(spot, kind):
    op = build_neighbourhood(spot, kind)
    n = spot.n_vertices
    rows = np.bincount(np.asarray(op.receivers), np.asarray(op.weights), minlength=n)
    np.testing.assert_allclose(rows[np.asarray(op.valid)], 1.0, rtol=1e-5)
    r = jnp.asarray(np.random.default_rng(1).random(n), jnp.float32)
    np.testing.assert_allclose(np.asarray(residual(op, 3.5 * r)),
                               3.5 * np.asarray(residual(op, r)), rtol=1e-4, atol=1e-6)  # eq 4


def test_umbrella_matches_dense_reference(spot):
    sub = mm.Mesh(spot.vertices, spot.faces[:400])
    n = int(sub.faces.max()) + 1
    sub = mm.Mesh(spot.vertices[:n], sub.faces)
    h, valid = dense_umbrella(sub.faces, n)
    r = np.random.default_rng(2).random(n)
    op = build_neighbourhood(sub)
    got = np.asarray(residual(op, jnp.asarray(r, jnp.float32)))
    np.testing.assert_allclose(got[valid], (r - h @ r)[valid], atol=1e-5)
    assert len(mesh_edges(sub.faces, n)) == int(np.count_nonzero(np.triu(h > 0)))
