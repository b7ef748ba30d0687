"""Session 11 of the local carrier: the residual of the surface's smoothings
(``meshmark_jax/carriers/local_smooth.py``, ``LocalUnits.smooth``) and the pair smoother."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.local import detect_local, embed_local
from meshmark_jax.carriers.local_smooth import smooth_move, smooth_operators, smooth_residual
from meshmark_jax.carriers.local_units import (
    LocalUnits,
    _oriented_normals,
    descriptor_radius,
    residual_smoother,
)
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.mesh import vertex_areas

KEY = "local carrier smooth test key"
#: the smooth residual of session 11: the height above the smoothing at rho / 4
S11 = LocalUnits(smooth=(0.0, 0.25, 0.0), highpass=0.25)


@pytest.fixture(scope="module")
def mesh():
    """spot subdivided once (11,702 vertices), as in test_local_carrier.py."""
    return attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")


def test_settings_checked():
    with pytest.raises(MeshmarkError, match="smooth"):
        LocalUnits(smooth=(0.5, 0.25, 0.0))
    with pytest.raises(MeshmarkError, match="smooth"):
        LocalUnits(smooth=(0.0, 0.25))
    assert LocalUnits().smooth == ()  # the 1-ring residual stays the default


def test_pair_smoother_against_a_loop(mesh):
    """S x at sample vertices: the windowed Gaussian, area-weighted mean, written out."""
    v = np.asarray(mesh.vertices, np.float64)
    a = vertex_areas(mesh)
    radius = 4.0 * float(
        np.median(np.linalg.norm(v[mesh.faces[:, 0]] - v[mesh.faces[:, 1]], axis=1))
    )
    x = np.random.default_rng(1).normal(size=len(v))
    got = residual_smoother(mesh, radius) @ x
    for i in np.random.default_rng(0).choice(len(v), 40, replace=False):
        d2 = np.sum((v - v[i]) ** 2, axis=1)
        k = np.where(d2 < radius**2, (1 - d2 / radius**2) ** 2, 0.0) * np.exp(-2 * d2 / radius**2)
        assert got[i] == pytest.approx(np.sum(a * k * x) / np.sum(a * k), rel=1e-9, abs=1e-12)


def test_residual_formula_and_similarity(mesh):
    """d = n . (x - S x) with n the unit area-weighted normal; d scales with a similarity."""
    rho = descriptor_radius(mesh, S11)
    ops = smooth_operators(mesh, rho, 0.0, 0.25)
    d = smooth_residual(mesh.vertices, ops)
    v = np.asarray(mesh.vertices, np.float64)
    n = _oriented_normals(v, np.asarray(mesh.faces))
    want = np.sum(n * (v - residual_smoother(mesh, 0.25 * rho) @ v), axis=1)
    np.testing.assert_allclose(d, want, rtol=1e-9, atol=1e-12 * np.std(d))
    rot = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))[0]
    moved = attacks.similarity(mesh, rot, scale=2.5, translation=(1.0, -2.0, 0.5))
    rho2 = descriptor_radius(moved, S11)
    assert rho2 == pytest.approx(2.5 * rho, rel=1e-6)
    d2 = smooth_residual(moved.vertices, smooth_operators(moved, rho2, 0.0, 0.25))
    assert np.percentile(np.abs(d2 - 2.5 * d), 99.9) < 1e-4 * np.std(2.5 * d)


def test_move_changes_the_residual_by_the_offset(mesh):
    """Without bumps, x_i moves by delta_i n_i, so d_i moves by delta_i less the moves' pull
    on its mean, n_i . (S (n delta))_i, and no unmoved row of x changes."""
    rho = descriptor_radius(mesh, S11)
    ops = smooth_operators(mesh, rho, 0.0, 0.25)
    v = np.asarray(mesh.vertices, np.float64)
    delta = np.zeros(len(v))
    picked = np.random.default_rng(3).choice(len(v), 20, replace=False)
    delta[picked] = 1e-4 * rho
    moved = smooth_move(v, ops, delta)
    assert np.array_equal(moved[delta == 0], v[delta == 0])
    change = smooth_residual(moved, ops) - smooth_residual(v, ops)
    pull = np.sum(ops.normals * (ops.outer @ (ops.normals * delta[:, None])), axis=1)
    np.testing.assert_allclose(change[picked], (delta - pull)[picked], rtol=1e-6)
    # the pull is small: each moved vertex keeps most of its offset
    assert np.all(change[picked] > 0.7 * delta[picked])


def test_residual_survives_simplification_where_the_ring_does_not(mesh):
    """The property the residual was built for: after a 50 % simplification, its values at
    the surviving vertices correlate with the original's at the nearest original vertex
    (measured 0.98-1.00 on spot-loop and dilo), the 1-ring residual's do not (0.08-0.21)."""
    from scipy.spatial import cKDTree

    rho = descriptor_radius(mesh, S11)
    simple = attacks.simplify(mesh, 0.5)
    idx = cKDTree(np.asarray(mesh.vertices)).query(np.asarray(simple.vertices))[1]
    d0 = smooth_residual(mesh.vertices, smooth_operators(mesh, rho, 0.0, 0.25))
    d1 = smooth_residual(simple.vertices, smooth_operators(simple, rho, 0.0, 0.25))
    assert np.corrcoef(d0[idx], d1)[0, 1] > 0.9
    # the 1-ring's residual (the umbrella operator's d_r), same meshes
    from meshmark_jax.core.analysis import analyse

    r0, r1 = (np.asarray(analyse(m, mm.Params()).d)[: m.n_vertices] for m in (mesh, simple))
    assert abs(np.corrcoef(r0[idx], r1)[0, 1]) < 0.5


def test_marked_mesh_detected(mesh):
    """The local mark with the smooth residual: detected on the marked mesh (z 4.2 at these
    settings), not on the unmarked one."""
    marked = embed_local(mesh, KEY, S11)
    assert mm.metrics.mrms(mesh, marked) < 0.03
    assert detect_local(marked, KEY, S11).z > 3.0
    assert abs(detect_local(mesh, KEY, S11).z) < 3.0
