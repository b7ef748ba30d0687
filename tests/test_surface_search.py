"""The surface carrier's frame search (``carriers.surface_search``) and the pair of carriers
(``combined.embed_pair``): added geometry found through the default detector's candidates,
the weighted Bonferroni bound, the plain path kept, and the many-key path."""

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers import detect_surface, detect_surface_many, embed_surface
from meshmark_jax.carriers.combined import detect_either
from meshmark_jax.carriers.pair_embed import (
    PAIR_MAX_MRMS_PCT,
    PAIR_MIN_SURFACE_Z,
    PAIR_REACH,
    PAIR_REACHES,
    choose_pair,
    embed_pair,
)
from meshmark_jax.carriers.surface_cells import SurfaceCells
from meshmark_jax.carriers.surface_search import surface_candidates
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.detection.candidates import bonferroni_weights
from meshmark_jax.metrics.report import distortion_report

KEY = "surface search test key"


@pytest.fixture(scope="module")
def marked(spot11k) -> mm.Mesh:
    return embed_surface(spot11k, KEY)


@pytest.fixture(scope="module")
def with_box(marked) -> mm.Mesh:
    """The marked spot and an unmarked box of the same diagonal (1,538 vertices) beside it."""
    box = trimesh.creation.box(extents=[1, 1, 1])
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.1)
    return attacks.add_mesh(marked, mm.make_mesh(v, f), offset=(1.0, 0.0, 0.0))


def test_an_added_box_hides_the_mark_from_the_plain_mesh_but_not_from_the_search(marked, with_box):
    alone = detect_surface(marked, KEY, search="off")
    off = detect_surface(with_box, KEY, search="off")
    on = detect_surface(with_box, KEY)
    assert alone.z > 10
    assert off.z < 4 and not off.watermarked  # the box moves the frame: z 2.0 measured
    assert on.watermarked and on.candidate.startswith("component 1 of 2")
    # the candidate is the marked spot itself: its z, and p paying the candidate's weight
    assert on.z == pytest.approx(alone.z, abs=1e-6)
    assert on.candidates_tested == 3
    weight = bonferroni_weights(3)[1]
    assert on.p_value == pytest.approx(alone.p_value / weight, rel=1e-6, abs=0)


@pytest.mark.parametrize("connected", [False, True])
def test_added_triangles_are_left_out(marked, connected):
    attacked = attacks.add_triangles(marked, 50, 0.3, seed=0, connected=connected)
    assert not detect_surface(attacked, KEY, search="off").watermarked
    on = detect_surface(attacked, KEY)
    assert on.watermarked and on.z > 10
    assert on.candidate == ("trimmed" if connected else "largest")


def test_one_component_keeps_the_plain_p_exactly(marked):
    on, off = detect_surface(marked, KEY), detect_surface(marked, KEY, search="off")
    assert on.candidates_tested == 1 and on.candidate == "plain"
    assert on.p_value == off.p_value and on.z == off.z


def test_many_keys_match_one_key_with_the_search(with_box):
    keys = [KEY, "another key", 77]
    many = detect_surface_many(with_box, keys)
    assert len(many.candidate_names) == 3
    for k, key in enumerate(keys):
        one = detect_surface(with_box, key)
        assert many.z[k] == pytest.approx(one.z, abs=1e-9)
        assert many.p_value[k] == pytest.approx(one.p_value, rel=1e-9, abs=0)
        assert many.candidate_names[many.candidate[k]] == one.candidate


def test_wrong_keys_on_a_scene_stay_calibrated(with_box):
    """400 wrong keys: the combined bound is conservative, so at most ~alpha of them (plus
    binomial slack) fall at or below alpha."""
    many = detect_surface_many(with_box, [10_000 + i for i in range(400)])
    assert (many.p_value <= 0.05).sum() <= 0.05 * 400 + 3 * np.sqrt(0.05 * 400)
    assert many.p_value.min() > 1e-4


def test_unknown_search_is_refused(marked):
    with pytest.raises(MeshmarkError):
        detect_surface(marked, KEY, search="sideways")
    found = surface_candidates(marked, SurfaceCells(), False)
    assert found.names == ("plain",) and found.weights.tolist() == [1.0]


def test_the_pair_stays_in_budget_and_either_detector_finds_it(spot11k):
    chosen = choose_pair(spot11k, KEY)
    assert chosen.reach == PAIR_REACH == 3.0  # 0.017 % measured at reach 3
    assert chosen.mrms_pct <= PAIR_MAX_MRMS_PCT
    assert chosen.mrms_pct == pytest.approx(
        distortion_report(spot11k, chosen.mesh)["mrms_pct"], rel=1e-9
    )
    pair = embed_pair(spot11k, KEY)
    assert np.array_equal(pair.vertices, chosen.mesh.vertices)
    hit = detect_either(pair, KEY)
    assert hit.watermarked and hit.intervals.watermarked and hit.surface.watermarked
    assert not detect_either(pair, "not the key").watermarked


def test_a_tighter_budget_lowers_the_reach(spot11k):
    at_three = choose_pair(spot11k, KEY, max_mrms_pct=None)
    tight = choose_pair(spot11k, KEY, max_mrms_pct=0.015, check=False)
    assert at_three.reach == 3.0 and tight.reach in PAIR_REACHES[1:]
    assert tight.mrms_pct <= 0.015 or tight.reach == PAIR_REACHES[-1]
    assert tight.mrms_pct < distortion_report(spot11k, at_three.mesh)["mrms_pct"]


def test_detect_either_passes_the_search_to_the_surface_part(with_box):
    on = detect_either(with_box, KEY)
    assert on.watermarked and on.carrier == "surface"
    assert on.surface.candidate.startswith("component 1 of 2")
    off = detect_either(with_box, KEY, search="off")
    assert not off.watermarked and off.surface.candidate == "plain"


def test_the_self_check_keeps_the_default_mark_where_the_surface_mark_does_not_take(spot11k):
    """The bundled spot (2.9k vertices, 7 a cell) keeps about 9 % of the bump (surface z
    about 4): ``embed_pair`` gives the default mark at full strength instead; the subdivided
    spot takes the surface mark (z about 13) and keeps the pair."""
    spot = mm.load_mesh(mm.bundled_mesh_path())
    small = choose_pair(spot, KEY)
    assert small.carriers == ("intervals",) and small.surface_z < PAIR_MIN_SURFACE_Z
    assert small.reach == mm.Params().reach
    assert np.array_equal(small.mesh.vertices, mm.embed(spot, KEY).vertices)
    assert mm.detect(small.mesh, KEY).watermarked
    kept = choose_pair(spot11k, KEY)
    assert kept.carriers == ("intervals", "surface") and kept.surface_z >= PAIR_MIN_SURFACE_Z
    assert choose_pair(spot, KEY, min_surface_z=None).carriers == ("intervals", "surface")
