"""The optax-optimised embedding."""

import jax.numpy as jnp
import numpy as np
import optax
import pytest

import meshmark_jax as mm
from meshmark_jax.detect import z_threshold
from meshmark_jax.errors import MeshmarkError
from meshmark_jax.frame import canonical_frame
from meshmark_jax.optimize import (
    build_problem,
    current_operator,
    distortion,
    vertex_geometry,
)

KEY = 77


@pytest.fixture(scope="module")
def optimised(spot):
    return mm.embed(spot, KEY, method="optimized", steps=80, lam=4.0, progress=False,
                    return_info=True)


def test_detects_and_moves_radially(spot, optimised):
    marked, info = optimised
    params = mm.Params()
    assert marked.faces.shape == spot.faces.shape and np.array_equal(marked.faces, spot.faces)
    det = mm.detect(marked, KEY, params)
    assert det.z == pytest.approx(info["detection"]["z"])
    assert det.z > z_threshold(params.alpha) and det.watermarked
    assert mm.detect(spot, KEY, params).z < 3.0  # the mark was not there before
    # Every vertex moved along its ray from the (original) centroid, by a small amount.
    center = canonical_frame(spot, params).center
    a, b = spot.vertices - center, marked.vertices - center
    cross = np.linalg.norm(np.cross(a, b), axis=1) / np.linalg.norm(a, axis=1) ** 2
    assert cross.max() < 1e-6
    moved = np.linalg.norm(b - a, axis=1)
    diag = np.linalg.norm(np.ptp(spot.vertices, axis=0))
    assert 0 < np.count_nonzero(moved) and moved.max() < 0.01 * diag


def test_less_distortion_than_rule_at_detection(spot, optimised):
    """The optimiser reaches a detectable mark with a smaller displacement than G1/G2."""
    marked, _ = optimised
    rule = mm.embed(spot, KEY)
    rms_opt = np.sqrt(np.mean(np.sum((marked.vertices - spot.vertices) ** 2, axis=1)))
    rms_rule = np.sqrt(np.mean(np.sum((rule.vertices - spot.vertices) ** 2, axis=1)))
    assert rms_opt < rms_rule


def test_early_stop(spot):
    marked, info = mm.embed(spot, KEY, method="optimized", steps=400, lam=4.0, target_z=3.0,
                            progress=False, return_info=True, check=False)
    assert info["stopped_early"] and info["steps"] < 400
    assert info["hard_z_fixed_frame"] >= 3.0
    assert mm.detect(marked, KEY).z > 2.5  # frame recomputed: close to the fixed-frame z


def test_zero_lambda_leaves_mesh(spot):
    marked = mm.embed(spot, KEY, method="optimized", steps=20, lam=0.0, progress=False,
                      check=False)
    np.testing.assert_array_equal(marked.vertices, spot.vertices)


def test_progress_bar(spot, capsys):
    mm.embed(spot, KEY, method="optimized", steps=20, progress=True, check=False)
    err = capsys.readouterr().err
    assert "optimise [" in err and "20/20" in err
    mm.embed(spot, KEY, method="optimized", steps=20, progress=False, check=False)
    assert capsys.readouterr().err == ""


def test_any_optax_transformation(spot):
    opt = optax.chain(optax.clip_by_global_norm(10.0), optax.sgd(0.5, momentum=0.9))
    marked, info = mm.embed(spot, KEY, method="optimized", optimizer=opt, steps=40,
                            progress=False, return_info=True, check=False)
    assert info["steps"] == 40 and np.isfinite(info["loss"])
    assert not np.array_equal(marked.vertices, spot.vertices)
    with pytest.raises(MeshmarkError, match="GradientTransformation"):
        mm.embed(spot, KEY, method="optimized", optimizer="adam", progress=False)
    with pytest.raises(MeshmarkError, match="steps"):
        mm.embed(spot, KEY, method="optimized", steps=0, progress=False)


def test_robust_runs_and_detects(spot):
    # spot has 2.9k vertices: each moved vertex is a larger share of the area, so a larger
    # lambda buys the same z as lam = 1 on the 25-35k-vertex meshes of the benchmark.
    marked, info = mm.embed(spot, KEY, method="optimized", robust=True, steps=80, lam=8.0,
                            progress=False, return_info=True, check=False)
    assert info["detection"]["z"] > 3.5  # p <= 2e-3 after 80 steps; the benchmark runs 200
    assert mm.detect(spot, KEY).z < 2.0


def test_distortion_matches_numpy(spot):
    params = mm.Params()
    problem, an = build_problem(spot, mm.Key.from_secret(KEY), params)
    delta = np.random.default_rng(1).standard_normal(spot.n_vertices) * 1e-4
    got = float(distortion(jnp.asarray(delta, jnp.float32), problem, 0.5))
    # NumPy reference: area-weighted normal part + 0.5 x umbrella Laplacian of delta.
    op = problem.umbrella
    h = np.zeros(spot.n_vertices)
    np.add.at(h, np.asarray(op.receivers), np.asarray(op.weights) * delta[np.asarray(op.senders)])
    lap = delta - h
    area, cos = np.asarray(problem.area, float), np.asarray(problem.normal_cos, float)
    ref = (np.sum(area * (delta * cos) ** 2) + 0.5 * np.sum(area * lap**2))
    ref /= (1e-4 * float(problem.diag)) ** 2
    assert got == pytest.approx(ref, rel=1e-4)


def test_vertex_geometry_on_sphere():
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=3)
    area, cos = vertex_geometry(s.vertices, s.faces, np.zeros(3))
    assert area.sum() == pytest.approx(1.0, rel=1e-5)
    assert area.min() > 0.3 / len(s.vertices)
    assert cos.min() > 0.99  # rays from the centre are normal to a sphere


def test_ball_operator_honours_radius(spot):
    """The optimiser's H is the detector's (operator and radius); the distortion's
    Laplacian stays the 1-ring umbrella."""
    from meshmark_jax.analysis import neighbourhood_operator
    from meshmark_jax.operator import mesh_edges, residual

    params = mm.Params(operator="ball", radius=0.03)
    problem, an = build_problem(spot, mm.Key.from_secret(KEY), params)
    want = neighbourhood_operator(spot, params)  # what analyse (and detect) apply
    for got, ref in zip(problem.op, want, strict=True):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(ref))
    narrow = neighbourhood_operator(spot, params.replace(radius=0.01))
    assert len(problem.op.senders) > len(narrow.senders)
    d = np.where(np.asarray(an.valid), np.asarray(residual(problem.op, an.r)), 0.0)
    np.testing.assert_allclose(d, np.asarray(an.d), atol=1e-7)
    assert len(problem.umbrella.senders) == 2 * len(mesh_edges(spot.faces, spot.n_vertices))
    # the ball weights follow the radii: at r0 they are the host build's
    np.testing.assert_allclose(np.asarray(current_operator(an.r, problem).weights),
                               np.asarray(problem.op.weights), rtol=1e-3, atol=1e-6)


def test_ball_operator_optimised_detects(spot):
    params = mm.Params(operator="ball", radius=0.02)
    marked = mm.embed(spot, KEY, params, method="optimized", steps=80, lam=4.0, progress=False)
    assert mm.detect(marked, KEY, params).z > z_threshold(params.alpha)
    assert mm.detect(spot, KEY, params).z < 3.0
