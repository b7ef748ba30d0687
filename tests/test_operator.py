"""Neighbourhood operator H against a dense NumPy reference."""

import jax.numpy as jnp
import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.core.analysis import connectivity
from meshmark_jax.core.operator import (
    ball_candidates,
    ball_length,
    ball_neighbourhood,
    ball_pairs,
    build_neighbourhood,
    candidate_neighbours,
    mesh_edges,
    neighbour_mean,
    residual,
    ring_mask,
)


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
    np.testing.assert_allclose(
        np.asarray(residual(op, r)), [-2.0, -2 / 3, 2 / 3, 2.0, 0.0], rtol=1e-6
    )
    assert np.asarray(op.valid).tolist() == [True, True, True, True, False]


@pytest.mark.parametrize("kind", ["umbrella", "area"])
def test_operator_rows_sum_to_one_and_scale_covariant(spot, kind):
    op = build_neighbourhood(spot, kind)
    n = spot.n_vertices
    rows = np.bincount(np.asarray(op.receivers), np.asarray(op.weights), minlength=n)
    np.testing.assert_allclose(rows[np.asarray(op.valid)], 1.0, rtol=1e-5)
    r = jnp.asarray(np.random.default_rng(1).random(n), jnp.float32)
    np.testing.assert_allclose(
        np.asarray(residual(op, 3.5 * r)), 3.5 * np.asarray(residual(op, r)), rtol=1e-4, atol=1e-6
    )  # eq 4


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


def dense_ball(vertices, faces, radius):
    """Dense reference of the ball operator: area_j x (Gaussian(|v_i - v_j|) minus its value at
    the radius, + 1e-3 on mesh edges), rows normalised."""
    n = len(vertices)
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    va = np.zeros(n)
    for k in range(3):
        np.add.at(va, faces[:, k], area / 3)
    rho = radius * np.sqrt(area.sum())
    dist2 = np.sum((vertices[:, None] - vertices[None]) ** 2, axis=2)
    ring, _ = dense_umbrella(faces, n)
    near = ((dist2 < rho**2) | (ring > 0)) & ~np.eye(n, dtype=bool)
    kernel = np.maximum(np.exp(-dist2 / (2 * (0.5 * rho) ** 2)) - np.exp(-2.0), 0.0)
    kernel = kernel + 1e-3 * (ring > 0)  # mesh edges keep a floor weight
    w = np.where(near, kernel * va[None, :], 0.0)
    rows = w.sum(1)
    return w / np.where(rows > 0, rows, 1)[:, None], rows > 0


@pytest.fixture(scope="module")
def spot_patch(spot):
    """The first 400 faces of spot, vertices renumbered (a small open patch)."""
    used, inverse = np.unique(spot.faces[:400], return_inverse=True)
    return mm.Mesh(spot.vertices[used], inverse.reshape(-1, 3))


def test_ball_matches_dense_reference(spot_patch):
    v, f = spot_patch.vertices, spot_patch.faces
    h, valid = dense_ball(v, f, 0.3)
    r = np.random.default_rng(3).random(len(v))
    op = build_neighbourhood(spot_patch, "ball", 0.3)
    pairs = ball_pairs(spot_patch, ball_length(spot_patch, 0.3))
    assert len(pairs) == int(np.count_nonzero(np.triu(h > 0)))
    assert len(pairs) > 2 * len(mesh_edges(f, len(v)))  # wider than the 1-ring
    got = np.asarray(residual(op, jnp.asarray(r, jnp.float32)))
    np.testing.assert_allclose(got[valid], (r - h @ r)[valid], atol=1e-5)


def moved_copy(mesh, amplitude, seed=5):
    """The mesh with every vertex moved by ``amplitude`` x the bbox diagonal (Gaussian)."""
    diag = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    step = np.random.default_rng(seed).standard_normal(mesh.vertices.shape)
    return mm.Mesh(mesh.vertices + amplitude * diag * step, mesh.faces)


def assert_same_operator(a, b, r):
    """Same neighbours (non-zero weights), validity and H r as a fresh build."""
    np.testing.assert_array_equal(np.asarray(a.valid), np.asarray(b.valid))
    assert np.count_nonzero(np.asarray(a.weights)) == np.count_nonzero(np.asarray(b.weights))
    np.testing.assert_allclose(
        np.asarray(residual(a, r)), np.asarray(residual(b, r)), rtol=0, atol=1e-6
    )


def test_ball_candidates_give_the_fresh_operator(spot):
    """Candidate pairs searched once weigh to the operator of a fresh search, on the mesh
    itself and on moved copies: embedding-sized moves (1e-4 of the diagonal: the pairs are
    kept and the shape does not change) and large ones (every vertex 1e-2: searched
    afresh)."""
    cand = ball_candidates(spot, 0.02)
    r = jnp.asarray(np.linalg.norm(spot.vertices - spot.vertices.mean(0), axis=1), jnp.float32)
    for amplitude, kept in [(0.0, True), (1e-4, True), (1e-2, False)]:
        mesh = moved_copy(spot, amplitude)
        fresh = build_neighbourhood(mesh, "ball", 0.02)
        cached = build_neighbourhood(mesh, "ball", 0.02, candidates=cand)
        assert (len(cached.senders) == 2 * (len(cand.pairs) + cand.spare)) == kept
        assert_same_operator(cached, fresh, r)


def test_candidate_neighbours_search_around_far_moves(spot):
    """A vertex that moved past half the slack has its neighbours searched; new ones fill
    the spare slots; with no slack, another vertex count or too many new pairs: None."""
    cand = ball_candidates(spot, 0.02, reach=1.25)
    length = ball_length(spot, 0.02)
    pairs, keep = candidate_neighbours(cand, spot, length)
    assert pairs.shape == (len(cand.pairs) + cand.spare, 2)
    assert np.count_nonzero(keep) == len(ball_pairs(spot, length))
    r = jnp.asarray(np.linalg.norm(spot.vertices - spot.vertices.mean(0), axis=1), jnp.float32)
    v = spot.vertices.copy()
    far = 100
    nearest = np.argsort(np.linalg.norm(v - v[far], axis=1))
    v[far] = v[nearest[40]]  # jumps onto a vertex well outside its old candidate ball
    assert np.linalg.norm(spot.vertices[far] - v[far]) > 2 * (cand.length - length)
    moved = mm.Mesh(v, spot.faces)
    pairs, keep = candidate_neighbours(cand, moved, length)
    assert pairs.shape == (len(cand.pairs) + cand.spare, 2)
    assert np.any(keep[len(cand.pairs) :])  # it gained pairs that were no candidates
    assert_same_operator(
        build_neighbourhood(moved, "ball", 0.02, candidates=cand),
        build_neighbourhood(moved, "ball", 0.02),
        r,
    )
    assert candidate_neighbours(cand, spot, cand.length * 1.01) is None  # no slack left
    assert candidate_neighbours(cand, mm.Mesh(spot.vertices[:-1], spot.faces[:10]), length) is None
    assert candidate_neighbours(cand, moved_copy(spot, 1e-2), length) is None  # > spare


def test_connectivity_for_moves_keeps_d_r(spot):
    """The embedding passes' analysis (candidates searched once) gives the detector's d_r:
    identical on the unmoved mesh, within float tolerance on a moved copy."""
    params = mm.Params(operator="ball", radius=0.02)
    conn = connectivity(spot, params, for_moves=True)
    assert conn.op is None and conn.ball is not None
    assert connectivity(spot, params).ball is None  # detection searches the radius only
    assert connectivity(spot, mm.Params(), for_moves=True).ball is None  # umbrella
    for amplitude in [0.0, 1e-4]:
        mesh = moved_copy(spot, amplitude)
        fresh, cached = mm.analyse(mesh, params), mm.analyse(mesh, params, conn)
        np.testing.assert_array_equal(np.asarray(fresh.valid), np.asarray(cached.valid))
        spread = float(np.std(np.asarray(fresh.d)[np.asarray(fresh.valid)]))
        np.testing.assert_allclose(
            np.asarray(cached.d), np.asarray(fresh.d), rtol=0, atol=1e-4 * spread
        )


def ball_weights_reference(v, faces, senders, receivers, radius, ring):
    """NumPy ball weights for given pairs: area_j x kernel(|v_i - v_j|), rows normalised."""
    tri = v[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    va = np.zeros(len(v))
    for k in range(3):
        np.add.at(va, faces[:, k], area / 3)
    rho = radius * np.sqrt(area.sum())
    w = np.exp(-np.sum((v[receivers] - v[senders]) ** 2, 1) / (2 * (0.5 * rho) ** 2))
    w = np.maximum(w - np.exp(-2.0), 0.0) + 1e-3 * ring
    w = w * (va[senders] + 1e-12 * va.max())
    row = np.bincount(receivers, w, minlength=len(v))
    return w / np.where(row > 0, row, 1)[receivers]


def test_ball_neighbourhood_in_jit_matches_references(spot):
    """The jnp ball weights (which the optimiser differentiates) equal the host build's on
    the mesh, a NumPy reference on a moved copy (same pairs), and have finite gradients."""
    import jax

    host = build_neighbourhood(spot, "ball", 0.02)
    faces = jnp.asarray(spot.faces, jnp.int32)
    snd, rcv = np.asarray(host.senders), np.asarray(host.receivers)
    ring = ring_mask(
        np.stack([np.minimum(snd, rcv), np.maximum(snd, rcv)], 1).astype(np.int64),
        spot.faces,
        spot.n_vertices,
    ).astype(np.float32)
    apply = jax.jit(
        lambda v: ball_neighbourhood(
            v, faces, host.senders, host.receivers, host.valid, 0.02, jnp.asarray(ring)
        )
    )
    got = apply(jnp.asarray(spot.vertices, jnp.float32))
    # float32 vs float64: near the rim the kernel is a difference of two close numbers
    np.testing.assert_allclose(
        np.asarray(got.weights), np.asarray(host.weights), rtol=1e-4, atol=3e-5
    )
    moved = moved_copy(spot, 1e-3)
    got = apply(jnp.asarray(moved.vertices, jnp.float32))
    ref = ball_weights_reference(moved.vertices, spot.faces, snd, rcv, 0.02, ring)
    np.testing.assert_allclose(np.asarray(got.weights), ref, rtol=1e-4, atol=3e-5)
    assert np.abs(ref - np.asarray(host.weights)).max() > 1e-3  # the weights did move
    r = jnp.asarray(np.random.default_rng(4).random(spot.n_vertices), jnp.float32)
    v0 = jnp.asarray(spot.vertices, jnp.float32)
    grad = jax.grad(lambda v: jnp.sum(residual(apply(v), r) ** 2))(v0)
    assert np.all(np.isfinite(np.asarray(grad))) and np.abs(np.asarray(grad)).max() > 0
