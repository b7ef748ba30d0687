"""The one registry of attacks: names, level checks, and its users (optimiser, presets)."""

import pytest

import meshmark_jax as mm
from meshmark_jax import attacks as A
from meshmark_jax.embedding.attack_maps import ATTACK_KINDS, check_attacks
from meshmark_jax.evaluation.presets import paper_attacks


def test_the_optimiser_offers_exactly_the_attacks_with_a_map():
    assert set(ATTACK_KINDS) == {
        "quadric",
        "vtk",
        "smooth",
        "noise",
        "quantize",
        "loop",
        "midpoint",
    }
    assert all(A.REGISTRY[name].follows for name in ATTACK_KINDS)
    with pytest.raises(mm.MeshmarkError, match="no map of attack 'crop'"):
        check_attacks([("crop", 0.1)])


@pytest.mark.parametrize(
    "name,level,message",
    [
        ("quadric", 1.0, "lie in \\(0, 1\\)"),
        ("smooth", 2.5, "positive integer"),
        ("noise", 0.0, "positive"),
        ("quantize", "eight", "must be a number"),
        ("decimate", 0.5, "unknown attack 'decimate'"),
    ],
)
def test_bad_levels_and_names_are_refused_with_the_reason(name, level, message):
    with pytest.raises(mm.MeshmarkError, match=message):
        A.registry.check_level(name, level)


def test_one_name_one_attack(spot):
    # the old spelling is the default simplifier; run() is the function at the registry's level
    assert check_attacks([("simplify", 0.5), ("smooth", 3)]) == (("quadric", 0.5), ("smooth", 3.0))
    simplified = A.run(spot, "simplify", 0.5)
    assert simplified.n_faces == A.simplify(spot, 0.5).n_faces
    assert abs(simplified.n_faces - spot.n_faces / 2) <= 0.02 * spot.n_faces
    smoothed = A.run(spot, "smooth", 5)
    ref = A.smooth(spot, 5, lam=A.registry.SMOOTH_LAMBDA)
    assert abs(smoothed.vertices - ref.vertices).max() == 0.0
    assert A.run(spot, "noise", 0.1, seed=3).n_vertices == spot.n_vertices


def test_the_benchmark_set_keeps_its_rows():
    rows = [(label, shown) for label, shown, _ in A.standard_attack_set(seed=0)]
    assert rows[:2] == [("similarity", "random"), ("reorder", "random")]
    assert rows[2:] == (
        [("noise", a) for a in (0.05, 0.1, 0.3, 0.5)]
        + [("smoothing", n) for n in (5, 10, 30, 50)]
        + [("quantization", r) for r in (11, 10, 9, 8, 7)]
        + [("simplification", p) for p in (10, 30, 50, 70)]
        + [("subdivision", "midpoint"), ("subdivision", "loop")]
        + [("crop", p) for p in (10, 30, 50)]
    )


def test_the_benchmark_rows_run_their_attack_at_the_tables_level(spot):
    rows = {(label, shown): fn for label, shown, fn in A.standard_attack_set(seed=0)}
    simplified = rows[("simplification", 30)](spot)
    assert abs(simplified.n_faces - 0.7 * spot.n_faces) <= 0.02 * spot.n_faces
    cropped = rows[("crop", 50)](spot)
    assert abs(cropped.n_vertices - 0.5 * spot.n_vertices) <= 0.05 * spot.n_vertices
    ((_, _, fn),) = [r for r in paper_attacks(levels=(40,))]
    assert abs(fn(spot).n_faces - 0.6 * spot.n_faces) <= 0.02 * spot.n_faces
