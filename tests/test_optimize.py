"""The optax-optimised embedding against the real attacks, under an MRMS budget."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.frame import canonical_frame, normalise
from meshmark_jax.core.keys import labelled_intervals
from meshmark_jax.core.score import z_threshold
from meshmark_jax.embedding.attack_maps import (
    attacked_positions,
    attacked_radii,
    attacked_soft_z,
    build_map,
    correspondence,
)
from meshmark_jax.embedding.optimize import (
    OptimizeConfig,
    Progress,
    build_problem,
    compiled_chunk,
    mrms_proxy,
    optimize,
)
from meshmark_jax.metrics.distortion import mrms, point_to_mesh_distance

KEY = 77
# spot has 2.9k vertices: a coarser mesh needs a larger budget for the same z.
FAST = OptimizeConfig(
    max_mrms=0.05, steps=20, refresh_every=10, attacks=(("quadric", 0.5), ("vtk", 0.5))
)


@pytest.fixture(scope="module")
def optimised(spot):
    events = []
    config = FAST.replace(verify_mrms=False)  # the kept iterate exactly (no final rescaling)
    return optimize(spot, KEY, config=config, progress=events.append), events


def test_detects_and_moves_radially(spot, optimised):
    result, _ = optimised
    params = mm.Params()
    marked = result.mesh
    assert np.array_equal(marked.faces, spot.faces)
    assert result.detection.z > z_threshold(params.alpha) and result.detection.watermarked
    assert mm.detect(spot, KEY, params).z < 3.0  # the mark was not there before
    center = canonical_frame(spot, params).center
    a, b = spot.vertices - center, marked.vertices - center
    cross = np.linalg.norm(np.cross(a, b), axis=1) / np.linalg.norm(a, axis=1) ** 2
    assert cross.max() < 1e-6  # every vertex moved along its ray
    assert np.count_nonzero(np.linalg.norm(b - a, axis=1)) > 0


def test_keeps_the_best_checked_iterate(optimised):
    """The returned mesh is the iterate whose worst hard z over the attack set was best."""
    result, events = optimised
    worst = [min(e.hard_z) for e in events]
    best = int(np.argmax(worst))
    assert result.best_step == events[best].step and events[best].best
    assert result.hard_z == dict(zip(events[best].names, events[best].hard_z, strict=True))
    assert result.detection.z == pytest.approx(events[best].hard_z[0], abs=1e-4)
    assert result.soft_z == dict(zip(events[best].names, events[best].soft_z_now, strict=True))
    for name, hard in result.hard_z.items():  # soft counts at tau_end track the hard ones
        assert abs(result.soft_z[name] - hard) < 2.0, name  # (spot: ~30 vertices/interval)


def test_meets_and_uses_the_budget(spot):
    for budget in (0.05, 0.02):
        events = []
        result = optimize(
            spot, KEY, config=FAST.replace(max_mrms=budget, steps=10), progress=events.append
        )
        proxy = [e.mrms_proxy for e in events]
        assert max(proxy) <= budget * 1.0001 and proxy[-1] >= 0.99 * budget  # every iterate
        real = mrms(spot, result.mesh)
        assert real == pytest.approx(result.mrms, rel=1e-9)
        assert 0.85 * budget < real <= budget  # met, and the budget is used


def test_mrms_proxy_matches_metro(spot):
    """The closed-form proxy against Metro's sampled MRMS, for a rough (independent) and a
    smooth offset field (the smooth one needs the cross terms of the in-face integral)."""
    from meshmark_jax.embedding.rule import radial_move

    problem, an = build_problem(spot, mm.Key.from_secret(KEY), mm.Params())
    center = np.asarray(an.frame.center, np.float64) * an.norm.scale + an.norm.offset
    rough = np.random.default_rng(3).standard_normal(spot.n_vertices) * 2e-4
    smooth = 2e-4 * (1.5 + np.sin(8.0 * np.asarray(an.theta)))
    for delta in (rough, smooth):
        moved = mm.Mesh(radial_move(spot.vertices, center, delta * an.norm.scale), spot.faces)
        proxy = float(mrms_proxy(jnp.asarray(delta, jnp.float32), problem))
        assert proxy == pytest.approx(mrms(spot, moved), rel=0.05)


def test_correspondence_on_the_surface(spot):
    vtk_out = attacks.simplify(spot, 0.5, method="vtk")
    tri, bary, dist = correspondence(vtk_out.vertices, spot)
    back = np.einsum("mk,mkd->md", bary, spot.vertices[spot.faces[tri]])
    np.testing.assert_allclose(back, vtk_out.vertices, atol=1e-12)  # VTK keeps input vertices
    quad = attacks.simplify(spot, 0.5)
    tri, bary, dist = correspondence(quad.vertices, spot)
    assert np.all(bary >= 0) and np.allclose(bary.sum(axis=1), 1.0)
    exact = point_to_mesh_distance(quad.vertices, spot)
    assert np.quantile(dist - exact, 0.99) < 1e-9  # the closest triangle, almost always
    back = np.einsum("mk,mkd->md", bary, spot.vertices[spot.faces[tri]])
    np.testing.assert_allclose(np.linalg.norm(back - quad.vertices, axis=1), dist, atol=1e-9)


def _map_and_real(spot, name, level, delta):
    """The map's attacked radii at ``delta`` and the real attack's, in one normalisation."""
    params = mm.Params()
    problem, an = build_problem(spot, mm.Key.from_secret(KEY), params)
    iv = labelled_intervals(mm.Key.from_secret(KEY), params)
    ref = build_map(name, level, spot, np.zeros(spot.n_vertices), an.norm.scale, params, iv)
    r_map = attacked_radii(
        name,
        level,
        ref.amap,
        jnp.asarray(delta, jnp.float32),
        problem.directions,
        problem.umbrella,
        jax.random.PRNGKey(0),
    )
    _, norm = normalise(
        attacks.smooth(spot, 30, 0.03).vertices if name == "smooth" else spot.vertices
    )
    return problem, an, ref, np.asarray(r_map)[: spot.n_vertices], norm


def test_smoothing_map_is_the_real_smoothing(spot):
    delta = np.random.default_rng(0).standard_normal(spot.n_vertices) * 1e-3
    problem, an, ref, r_map, norm = _map_and_real(spot, "smooth", 30, delta)
    center = np.asarray(an.frame.center, np.float64) * an.norm.scale + an.norm.offset
    from meshmark_jax.embedding.rule import radial_move

    moved = mm.Mesh(radial_move(spot.vertices, center, delta * an.norm.scale), spot.faces)
    real = (attacks.smooth(moved, 30, 0.03).vertices - norm.offset) / norm.scale
    r_real = np.linalg.norm(real - np.asarray(ref.amap.center, np.float64), axis=1)
    np.testing.assert_allclose(r_map, r_real, atol=3e-6)
    unmoved = np.linalg.norm(
        np.asarray(ref.amap.base)[: spot.n_vertices] - np.asarray(ref.amap.center), axis=1
    )
    assert np.abs(r_real - unmoved).max() > 1e-4  # the offsets did reach the attacked mesh


def test_map_reproduces_the_real_attack_at_the_refresh(spot):
    params = mm.Params()
    for name, level in (("quadric", 0.5), ("vtk", 0.5), ("quantize", 8)):
        problem, an, ref, _, _ = _map_and_real(spot, name, level, np.zeros(spot.n_vertices))
        real = (
            attacks.simplify(spot, level, name) if name != "quantize" else attacks.quantize(spot, 8)
        )
        assert ref.n_vertices == real.n_vertices
        assert ref.hard_z == pytest.approx(
            mm.detect(real, KEY, params, carriers="intervals").z, abs=1e-3
        )


def test_noise_map_draws_the_attacks_law_afresh(spot):
    """In the loop the noise is uniform on [-A, A] per coordinate, A the real attack's
    amplitude (``attacks.noise``) in the attacked normalisation, and a new draw per step."""
    problem, an, ref, _, _ = _map_and_real(spot, "noise", 0.3, np.zeros(spot.n_vertices))
    n = spot.n_vertices
    clean = np.asarray(ref.amap.base)[:n]
    draws = [
        np.asarray(
            attacked_positions(
                "noise",
                0.3,
                ref.amap,
                jnp.zeros(n),
                problem.directions,
                problem.umbrella,
                jax.random.PRNGKey(s),
            )
        )[:n]
        - clean
        for s in (1, 2)
    ]
    _, norm = normalise(spot.vertices)
    real = (attacks.noise(spot, 0.3, seed=4).vertices - spot.vertices) / norm.scale
    amp = np.abs(real).max()
    for e in draws:
        assert np.abs(e).max() == pytest.approx(amp, rel=0.01)
        assert e.std() == pytest.approx(amp / np.sqrt(3.0), rel=0.03)  # uniform's sd
    assert np.corrcoef(draws[0].ravel(), draws[1].ravel())[0, 1] < 0.05  # resampled


def test_quantisation_is_straight_through(spot):
    """Forward: the real grid (the map's hard z is the real attack's, above); backward: the
    derivative of the unrounded positions, not floor's zero."""
    problem, an, ref, _, _ = _map_and_real(spot, "quantize", 8, np.zeros(spot.n_vertices))
    n = spot.n_vertices
    w = jnp.asarray(np.random.default_rng(1).standard_normal(n), jnp.float32)

    def total(delta, name):
        p = attacked_positions(
            name, 8, ref.amap, delta, problem.directions, problem.umbrella, jax.random.PRNGKey(0)
        )
        return jnp.sum(p[:n] @ jnp.ones(3) * w)

    g_q = jax.grad(total)(jnp.zeros(n), "quantize")
    g_id = jax.grad(total)(jnp.zeros(n), "vtk")  # the same map, unrounded
    assert float(jnp.abs(g_q).max()) > 0.1
    np.testing.assert_allclose(np.asarray(g_q), np.asarray(g_id), rtol=1e-5, atol=1e-6)


def test_soft_z_of_the_maps_tends_to_the_hard_z(spot):
    """At a small tau the soft z of each attacked mesh (through its map, at the refresh)
    is the detector's z on the real attacked mesh."""
    params = mm.Params()
    for name, level in (("quadric", 0.5), ("vtk", 0.7), ("smooth", 30), ("quantize", 8)):
        problem, an, ref, _, _ = _map_and_real(spot, name, level, np.zeros(spot.n_vertices))
        soft = attacked_soft_z(
            name,
            level,
            ref.amap,
            jnp.zeros(spot.n_vertices),
            problem.directions,
            problem.umbrella,
            jax.random.PRNGKey(0),
            problem.intervals,
            params.b,
            0.01,
            params.min_vertices,
        )
        assert abs(float(soft) - ref.hard_z) < 0.3, name


def test_user_optimizer_is_used_compiled_once_and_best_kept(spot):
    """A user's optax transformation drives the steps (here Adam climbing the loss, so z
    falls), the earlier, better iterate is the one returned, and a config reused with the
    same optimizer object compiles its step once."""
    worse = FAST.replace(optimizer=optax.adam(-0.05), steps=10, verify_mrms=False)
    result = optimize(spot, KEY, config=worse)
    first, last = result.history
    assert min(last.hard_z) < min(first.hard_z) - 0.3 and last.hard_z[0] < first.hard_z[0]
    assert result.best_step == 0 and first.best and not last.best
    assert result.detection.z == pytest.approx(first.hard_z[0], abs=1e-4)
    misses = compiled_chunk.cache_info().misses
    optimize(spot, KEY + 1, config=worse)
    assert compiled_chunk.cache_info().misses == misses
    assert compiled_chunk(worse.static(mm.Params()), worse.optimizer)._cache_size() == 1


def test_default_optimizer_moves(optimised):
    _, events = optimised
    assert events[-1].hard_z[0] > events[0].hard_z[0] + 0.5  # the steps raise the clean z


def test_progress_callback_and_silence(spot, capsys):
    events = []
    optimize(spot, KEY, config=FAST.replace(steps=10, verify_mrms=False), progress=events.append)
    assert all(isinstance(e, Progress) for e in events)
    assert [e.step for e in events] == [0, 10]
    assert events[0].names == ("none", "quadric 0.5", "vtk 0.5")
    assert np.isnan(events[0].soft_z[0]) and np.isfinite(events[1].soft_z[0])
    mm.embed(spot, KEY, method="optimized", config=FAST.replace(steps=10, verify_mrms=False))
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""


def test_fragile_only_by_name(spot):
    assert OptimizeConfig().attacks  # the default optimises against attacks
    result = optimize(
        spot, KEY, config=OptimizeConfig.fragile(max_mrms=0.05, steps=10, refresh_every=10)
    )
    assert list(result.hard_z) == ["none"] and result.detection.z > 3.0


def test_bad_configuration(spot):
    with pytest.raises(MeshmarkError, match="max_mrms"):
        OptimizeConfig(max_mrms=0)
    with pytest.raises(MeshmarkError, match="steps"):
        OptimizeConfig(steps=0)
    with pytest.raises(MeshmarkError, match="unknown attack"):
        OptimizeConfig(attacks=(("melt", 1),))
    with pytest.raises(MeshmarkError, match="GradientTransformation"):
        OptimizeConfig(optimizer="adam")
    with pytest.raises(TypeError, match="method='optimized'"):
        mm.embed(spot, KEY, config=FAST)
    with pytest.raises(TypeError, match="OptimizeConfig"):
        optimize(spot, KEY, config={"steps": 3})
    assert hash(FAST) == hash(FAST.replace())  # hashable, equal by value


def test_cli_method_optimized(tmp_path, spot_path, capsys):
    from meshmark_jax.cli import main

    out = tmp_path / "marked.obj"
    base = ["embed", str(spot_path), str(out), "--key", "a passphrase"]
    assert main(base + ["--method", "optimized", "--lam", "1"]) == 2
    assert "--max-mrms" in capsys.readouterr().err and not out.exists()
    assert main(base + ["--max-mrms", "0.05"]) == 2  # the rule has no budget to meet
    assert "--method optimized only" in capsys.readouterr().err and not out.exists()
    for bad, says in (
        ("quadric", "NAME:LEVEL"),
        ("warp:1", "unknown attack"),
        ("quadric:1.5", "must lie in (0, 1)"),
        (",", "at least one"),
    ):
        assert main(base + ["--method", "optimized", "--attacks", bad]) == 2
        assert says in capsys.readouterr().err and not out.exists()
    assert main(base + ["--method", "optimized", "--steps", "0"]) == 2
    assert "steps must be" in capsys.readouterr().err and not out.exists()
    chosen = base + ["--method", "optimized", "--attacks", "quadric:0.5", "--steps", "10"]
    assert main(chosen + ["--max-mrms", "0.1", "--json"]) == 0
    assert set(json.loads(capsys.readouterr().out)["attacked_z"]) == {"quadric 0.5"}
    out.unlink()
    out.with_name(out.name + ".mark.json").unlink()
    assert main(base + ["--method", "optimized", "--max-mrms", "0.1", "--robust"]) == 0
    said, err = capsys.readouterr()
    assert "--robust is a no-op" in err  # a one-line warning, and the run goes on
    assert "optimise [" in err and "40/40" in err  # the bar, from the progress callback
    line = next(x for x in said.splitlines() if "z after the real attacks" in x)
    for name, level in OptimizeConfig().attacks:  # the kept iterate's z after each attack
        assert f"{name} {level:g} " in line
    marked = mm.load_mesh(out)
    assert mrms(mm.load_mesh(spot_path), marked) <= 0.1
    assert mm.detect(marked, "a passphrase").watermarked


def test_cli_reports_the_kept_iterate_and_warns_on_weak_attacks(capsys):
    from meshmark_jax.cli.embed import _KeptCheck
    from meshmark_jax.cli.embed_summary import print_attacked as _print_attacked
    from meshmark_jax.embedding.optimize import OptimizeCheck

    def event(hard, best):
        names = ("none", "quadric 0.5", "vtk 0.5")
        return OptimizeCheck(0, 10, names, (0.0,) * 3, (0.0,) * 3, hard, hard, 0.01, 0.1, best)

    kept = _KeptCheck(draw=False)
    for hard, best in (
        ((9.0, 4.0, 3.0), True),
        ((10.0, 7.0, 2.5), True),
        ((11.0, 1.0, 1.0), False),
    ):
        kept(event(hard, best))
    assert kept.attacked() == {"quadric 0.5": 7.0, "vtk 0.5": 2.5}  # the last best, not the last
    _print_attacked(kept.attacked(), mm.Params())
    out = capsys.readouterr().out
    assert "quadric 0.5 7.00, vtk 0.5 2.50" in out
    note = next(x for x in out.splitlines() if "note:" in x)
    assert "after vtk 0.5:" in note and "quadric" not in note and "--max-mrms" in note
    _print_attacked({"quadric 0.5": 7.0}, mm.Params())
    assert "note:" not in capsys.readouterr().out
