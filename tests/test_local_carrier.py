"""The experimental local carrier (meshmark_jax/carriers/local*.py): units that the mesh
alone decides and that a similarity and a crop keep, detection, calibration on wrong keys,
and the exact combination with the default carrier."""

import math

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.local import (
    combine_p_values,
    detect_local,
    detect_local_many,
    detect_with_local,
    embed_local,
    local_evidence,
)
from meshmark_jax.carriers.local_units import (
    LocalUnits,
    descriptor_radius,
    local_coordinate,
    local_key,
)
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.keys import Key, stack_intervals
from meshmark_jax.core.score import p_value_from_z

KEY = "local carrier test key"
#: wider units than the default, so that the 11,700-vertex test mesh fills them
SETTINGS = LocalUnits(t_deg=2.0, eps_deg=1.0)
AREA = LocalUnits(t_deg=2.0, eps_deg=1.0, edge_scale=0.0, rim=False)  # sessions 7-8
#: the factor search of a study (8 factors): the null test covers the Bonferroni step
SEARCH = LocalUnits.study(step=1.04, largest=1.35, t_deg=2.0, eps_deg=1.0)


@pytest.fixture(scope="module")
def mesh():
    """spot subdivided once (11,702 vertices): large enough for wide local units."""
    return attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")


@pytest.fixture(scope="module")
def marked(mesh):
    return embed_local(mesh, KEY, SETTINGS)


def test_settings_checked():
    with pytest.raises(MeshmarkError, match="scale"):
        LocalUnits(scale=0.0)
    with pytest.raises(MeshmarkError, match="search_factors"):
        LocalUnits(search_factors=())
    assert len(LocalUnits.study().search_factors) == 24


def test_units_unchanged_by_a_similarity(mesh):
    moved = attacks.similarity(
        mesh, attacks.random_rotation_matrix(4), scale=3.7, translation=(5.0, -2.0, 1.0)
    )
    a, b = local_coordinate(mesh, SETTINGS), local_coordinate(moved, SETTINGS)
    # float32 sums (carriers/local_kernel.py): 28 of 11,714 vertices over 1e-4 rad, max
    # 7e-4 rad (0.04 degree, units 2 degrees wide); float64 sums kept all under 1e-4
    assert np.mean(np.abs(a - b) < 1e-4) > 0.995
    assert np.max(np.abs(a - b)) < 2e-3


@pytest.mark.parametrize("settings", [SETTINGS, AREA], ids=["edge-rho", "area-rho"])
def test_units_exact_away_from_a_crop(mesh, settings):
    """Vertices farther than rho from every removed vertex keep their coordinate exactly
    once rho is the uncropped one (the factor: uncropped rho over cropped rho, by the
    default rho of 16 median edges; sqrt(A / A_crop) for the area-based rho)."""
    from scipy.spatial import cKDTree

    cropped = attacks.crop(mesh, 0.3, axis=1, side="high")
    factor = descriptor_radius(mesh, settings) / descriptor_radius(cropped, settings)
    theta = local_coordinate(cropped, settings, factor)
    tree = cKDTree(np.asarray(mesh.vertices))
    _, idx = tree.query(np.asarray(cropped.vertices))
    kept = np.zeros(mesh.n_vertices, bool)
    kept[idx] = True
    gone = cKDTree(np.asarray(mesh.vertices)[~kept])
    rho = descriptor_radius(mesh, settings)
    far = gone.query(np.asarray(cropped.vertices))[0] > 1.1 * rho  # + an edge: vertex areas
    assert far.mean() > 0.3
    base = local_coordinate(mesh, settings)[idx]
    assert np.mean(np.abs(theta[far] - base[far]) < 1e-4) > 0.995
    # and most of the others differ: the test sees what a crop changes
    assert np.mean(np.abs(theta[~far] - base[~far]) > 1e-4) > 0.5


def test_local_labels_are_their_own(mesh):
    ours = stack_intervals([local_key(KEY)]).labels[0]
    default = stack_intervals([Key.from_secret(KEY)]).labels[0]
    n = min(np.count_nonzero(ours), np.count_nonzero(default))
    assert np.mean(ours[:n] == default[:n]) < 0.75


def test_marked_detected_unmarked_not(mesh, marked):
    found = detect_local(marked, KEY, SETTINGS)
    clean = detect_local(mesh, KEY, SETTINGS)
    assert found.z > 4.0 and found.p_value < 1e-3
    assert clean.z < 3.0 and not clean.watermarked
    assert mm.metrics.mrms(mesh, marked) < 0.1  # % of the diagonal


def test_null_calibrated_over_wrong_keys(marked):
    """300 wrong keys, the 8-factor search: the p-value keeps the false-alarm rate under its
    level, and it is the Bonferroni bound over the 8 factors. (The rates alone cannot see a
    missing factor 8 at 300 keys: the Pinelis/Hoeffding bound is conservative, and the max
    over factors without it measured 0.07 at level 0.05 against 0.01 with it, both under
    the 0.088 allowed here; hence the explicit check of the formula.)"""
    wrong = [Key.from_secret(90_000 + i) for i in range(300)]
    ev = local_evidence(marked, SEARCH)
    det = detect_local_many(marked, wrong, SEARCH, evidence=ev)
    assert det.z_factors.shape == (300, 8)
    for level in (0.05, 0.2):
        bound = level + 3 * math.sqrt(level * (1 - level) / 300)
        assert np.mean(det.p_value <= level) <= bound
    expected = np.minimum(1.0, 8 * p_value_from_z(det.z_factors.max(axis=1)))
    np.testing.assert_allclose(det.p_value, expected, rtol=1e-12)
    one = det.z_factors[:, 0]
    assert abs(one.mean()) < 0.3 and 0.6 < one.std() < 1.3


def test_many_keys_equal_one_key(marked):
    keys = [KEY, "another key"]
    many = detect_local_many(marked, keys, SETTINGS)
    for k, key in enumerate(keys):
        assert abs(detect_local(marked, key, SETTINGS).z - many.z[k]) < 1e-5


def test_combination_is_weighted_bonferroni():
    assert combine_p_values(1e-8, 0.3) == pytest.approx(2e-8)
    assert combine_p_values(0.9, 0.4) == 0.8
    assert combine_p_values(1e-8, 1e-9, (0.9, 0.1)) == pytest.approx(1e-8)
    with pytest.raises(MeshmarkError):
        combine_p_values(0.1, 0.1, (0.5, 0.6))


def test_combined_costs_an_unattacked_mark_at_most_two(mesh):
    globally = mm.embed(
        mesh, KEY, carriers="intervals"
    )  # the local carrier joins the interval mark
    both = detect_with_local(globally, KEY, SETTINGS)
    assert both.p_value <= 2 * both.global_detection.p_value * (1 + 1e-9)
    assert both.watermarked and both.global_detection.watermarked
