"""The soft detection ratio: NumPy reference, limit tau -> 0, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import meshmark_jax as mm
from meshmark_jax.core.analysis import analyse
from meshmark_jax.core.frame import normalise
from meshmark_jax.core.keys import labelled_intervals
from meshmark_jax.core.operator import build_neighbourhood
from meshmark_jax.core.score import detection_arrays
from meshmark_jax.core.statistics import Samples, Thresholds
from meshmark_jax.detection.soft import (
    soft_ratio,
    soft_ratio_jit,
    soft_ratio_radii,
    soft_ratio_vertices,
)

from . import reference

# Largest |soft - hard| of D_w and of z over the cases of test_tends_to_hard (spot unmarked and
# marked, three keys) must stay under these bounds. Measured maxima on spot (D_w / z), t_deg 1.4:
# tau 1: 0.32 / 2.1, 0.3: 0.17 / 1.4, 0.1: 0.057 / 0.44, 0.03: 0.014 / 0.26, 0.01: 0.0053 / 0.075;
# t_deg 0.7: 0.31 / 1.3, 0.15 / 0.92, 0.039 / 0.15, 0.0058 / 0.11, 0.0016 / 0.093.
# benchmarks/RESULTS-optimize.md has the table on fish and the bunny. The bounds keep a margin
# for retuned defaults.
TAU_BOUNDS = [  # (tau, bound on |D_w error|, bound on |z error|)
    (1.0, 0.45, 3.2),
    (0.3, 0.25, 2.1),
    (0.1, 0.09, 0.7),
    (0.03, 0.025, 0.4),
    (0.01, 0.01, 0.15),
]


def small_mesh(seed=0):
    """A bumpy ellipsoid (642 vertices), so the principal axis is well defined."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(seed)
    v = sphere.vertices * (1.0 + 0.02 * rng.standard_normal((len(sphere.vertices), 1)))
    return mm.make_mesh(v * np.array([1.0, 1.3, 2.0]), sphere.faces)


SMALL_PARAMS = mm.Params(t_deg=12.0, eps_deg=6.0, min_vertices=8)


def test_matches_numpy_reference(spot):
    params = mm.Params()
    an = analyse(spot, params)
    iv = labelled_intervals(mm.Key.from_secret(11), params)
    for tau in (0.5, 0.05):
        got = soft_ratio_jit(an.samples, iv, Thresholds.of(params), tau)
        ref = reference.soft_detection(
            np.asarray(an.theta),
            np.asarray(an.d),
            np.asarray(an.valid),
            iv,
            params.b,
            tau,
            params.min_vertices,
        )
        assert int(got.n_intervals) == ref["n_intervals"]
        np.testing.assert_allclose(float(got.ratio), ref["ratio"], rtol=2e-4, atol=2e-6)
        np.testing.assert_allclose(float(got.null_mean), ref["null_mean"], rtol=2e-4)
        np.testing.assert_allclose(float(got.z), ref["z"], rtol=2e-3, atol=2e-3)
        np.testing.assert_allclose(np.asarray(got.margin), ref["margin"], atol=2e-5)
        # z is sqrt(M) times the cosine between the margins and the all-ones vector.
        mg = np.asarray(got.margin, np.float64)
        assert float(got.z) == pytest.approx(mg.sum() / np.sqrt((mg**2).sum()), rel=1e-3)
        assert float(got.z) <= np.sqrt(int(got.n_intervals)) + 1e-4


def test_tends_to_hard(spot, spot_marked):
    params = mm.Params()
    errors = {tau: [0.0, 0.0] for tau, _, _ in TAU_BOUNDS}
    for mesh in (spot, spot_marked):
        an = analyse(mesh, params)
        for key in (5, 1234, 99):
            iv = labelled_intervals(mm.Key.from_secret(key), params)
            hard = detection_arrays(an.samples, iv, Thresholds.of(params))
            for tau, _, _ in TAU_BOUNDS:
                soft = soft_ratio_jit(an.samples, iv, Thresholds.of(params), tau)
                assert int(soft.n_intervals) == int(hard.n_intervals)
                e = errors[tau]
                e[0] = max(e[0], abs(float(soft.ratio - hard.ratio)))
                e[1] = max(e[1], abs(float(soft.z - hard.z)))
    for tau, bound_ratio, bound_z in TAU_BOUNDS:
        assert errors[tau][0] <= bound_ratio, (tau, errors[tau])
        assert errors[tau][1] <= bound_z, (tau, errors[tau])
    # The error shrinks with tau (down to the float32 floor reached around tau = 0.01).
    ratio_err = [errors[tau][0] for tau, _, _ in TAU_BOUNDS]
    assert all(a > b for a, b in zip(ratio_err[:-1], ratio_err[1:], strict=True)), ratio_err


def test_weights_drop_vertices(spot):
    """A 0/1 weight is the same as removing the vertex from the statistics."""
    params = mm.Params()
    an = analyse(spot, params)
    iv = labelled_intervals(mm.Key.from_secret(3), params)
    keep = np.random.default_rng(0).random(spot.n_vertices) > 0.3
    th = Thresholds.of(params)
    a = soft_ratio_jit(an.samples, iv, th, 0.1, jnp.asarray(keep, jnp.float32))
    b = soft_ratio_jit(Samples(an.theta, an.d, an.valid & jnp.asarray(keep)), iv, th, 0.1)
    full = soft_ratio_jit(an.samples, iv, th, 0.1)
    np.testing.assert_allclose(float(a.ratio), float(b.ratio), rtol=1e-5)
    np.testing.assert_allclose(float(a.z), float(b.z), rtol=1e-4)
    assert abs(float(a.z) - float(full.z)) > 0.05  # the weights changed something
    ref = reference.soft_detection(
        np.asarray(an.theta),
        np.asarray(an.d),
        np.asarray(an.valid),
        iv,
        params.b,
        0.1,
        params.min_vertices,
        weights=keep,
    )
    np.testing.assert_allclose(float(a.z), ref["z"], rtol=2e-3, atol=2e-3)


def _small_setup():
    mesh = small_mesh()
    v32, _ = normalise(mesh.vertices)
    op = build_neighbourhood(mm.make_mesh(v32, mesh.faces), SMALL_PARAMS.operator)
    an = analyse(mesh, SMALL_PARAMS)
    iv = labelled_intervals(mm.Key.from_secret(21), SMALL_PARAMS)
    return mesh, v32, op, an, iv


def test_gradients_residuals_and_radii():
    _, _, op, an, iv = _small_setup()
    p = SMALL_PARAMS
    with jax.enable_x64(True):
        d = jnp.asarray(np.asarray(an.d), jnp.float64)
        r = jnp.asarray(np.asarray(an.r), jnp.float64)
        th = Thresholds.of(p)
        assert int(soft_ratio(Samples(an.theta, d, an.valid), iv, th, 0.2).n_intervals) > 5

        def z_of_r(x):
            return soft_ratio_radii(x, an.theta, an.valid, op, iv, th, 0.2).z

        z_of_r = jax.jit(z_of_r)
        check_grads(z_of_r, (r,), order=1, modes=("fwd", "rev"), eps=1e-6, atol=1e-5, rtol=1e-5)
        g = np.asarray(jax.grad(z_of_r)(r))
        assert np.count_nonzero(np.abs(g) > 1e-6) > 50  # many vertices pull on z


def test_gradients_vertices():
    """Through the frame (centroid, eigh axis) in float32: looser tolerances."""
    mesh, v32, op, an, iv = _small_setup()
    p = SMALL_PARAMS
    faces = jnp.asarray(mesh.faces, jnp.int32)

    def ratio_of_v(v):  # membership fixed at the unperturbed theta, as the optimiser uses it
        return soft_ratio_vertices(
            v, faces, op, iv, Thresholds.of(p), 0.3, membership_theta=an.theta
        ).ratio

    # d_r is ~8e-3 here and the sigmoids ~2e-3 wide: finite differences need eps ~ 1e-4.
    check_grads(
        jax.jit(ratio_of_v),
        (jnp.asarray(v32),),
        order=1,
        modes=("fwd", "rev"),
        eps=1e-4,
        atol=5e-3,
        rtol=1e-2,
    )
