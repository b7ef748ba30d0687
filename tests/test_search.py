"""Frame search: candidate frames that leave added geometry out, with an exact combined p."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.core.analysis import distinct_faces
from meshmark_jax.core.keys import labelled_intervals
from meshmark_jax.core.statistics import Samples, Thresholds
from meshmark_jax.detection.detect import detect_one_arrays, p_value_from_z, z_threshold
from meshmark_jax.detection.search import (
    bonferroni_weights,
    combine_p,
    component_labels,
    crop_search,
    polar_angles,
    robust_analyses,
    robust_candidates,
    split_intervals,
    z_equivalent,
)


def test_combine_p_weighted_bonferroni_by_hand():
    w = bonferroni_weights(3)
    np.testing.assert_allclose(w, [0.5, 0.25, 0.25])
    p, best = combine_p(np.array([1e-8, 1e-12, 0.3]), w)
    assert int(best) == 1 and p == pytest.approx(4e-12)
    p, best = combine_p(np.array([[0.6, 1e-3], [0.9, 1e-2]]), np.array([0.5, 0.5]))
    np.testing.assert_allclose(p, [1.0, 2e-3])
    np.testing.assert_array_equal(best, [0, 0])
    assert bonferroni_weights(1).tolist() == [1.0]


def test_z_equivalent_inverts_the_one_test_bound():
    z = np.array([0.5, 2.0, 5.3, 9.0, 13.7])
    np.testing.assert_allclose(z_equivalent(p_value_from_z(z)), z, rtol=1e-9)
    assert z_equivalent(np.array(1.0)) == 0.0
    assert float(z_equivalent(np.array(1e-6))) == pytest.approx(z_threshold(1e-6))


def test_component_labels_numbered_by_size():
    faces = np.array([[0, 1, 2], [3, 4, 5], [4, 5, 6], [5, 6, 7]])
    lab = component_labels(9, faces)
    np.testing.assert_array_equal(lab[:8], [1, 1, 1, 0, 0, 0, 0, 0])
    assert lab[8] == 2  # a vertex in no face is a component of its own


def test_component_labels_match_scipy_on_random_graphs():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(3, 400))
        faces = rng.integers(0, n, (int(rng.integers(1, n)), 3))
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
        graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
        count, labels = connected_components(graph, directed=False)
        sizes = np.bincount(labels)
        rank = np.empty_like(sizes)
        rank[np.argsort(-sizes, kind="stable")] = np.arange(count)
        np.testing.assert_array_equal(component_labels(n, faces), rank[labels])


def test_normal_tails_match_scipy():
    from scipy.special import ndtr, ndtri

    from meshmark_jax.core.score import normal_isf, normal_sf

    z = np.linspace(0.0, 30.0, 601)
    np.testing.assert_allclose(normal_sf(z), ndtr(-z), rtol=1e-12)
    p = np.logspace(-300, np.log10(0.5), 601)
    np.testing.assert_allclose(normal_isf(p), -ndtri(p), rtol=1e-12, atol=1e-15)


def test_candidates_of_a_clean_mesh_are_the_plain_frame_alone(spot):
    cands = robust_candidates(spot.vertices, distinct_faces(spot.faces))
    assert [c.name for c in cands] == ["plain"]


def test_candidates_leave_out_added_triangles(spot):
    tri = attacks.add_triangles(spot, 3, 0.3, seed=0)
    cands = robust_candidates(tri.vertices, distinct_faces(tri.faces))
    by_name = {c.name: c.face_weights for c in cands}
    n = spot.faces.shape[0]
    assert set(by_name) >= {"plain", "largest"}
    np.testing.assert_array_equal(by_name["largest"], np.r_[np.ones(n), np.zeros(3)])
    joined = attacks.add_triangles(spot, 3, 0.3, seed=0, connected=True)
    cands = robust_candidates(joined.vertices, distinct_faces(joined.faces))
    trimmed = {c.name: c.face_weights for c in cands}["trimmed"]
    assert trimmed[:n].sum() >= n - 5 and trimmed[n:].sum() == 0


def test_unattacked_detection_unchanged_by_the_default_search(spot_marked):
    plain = mm.detect(spot_marked, 1234, search="off", carriers="intervals")
    robust = mm.detect(spot_marked, 1234, carriers="intervals")
    assert robust.frames_tested == 1 and robust.frame == "plain"
    assert robust.z == plain.z and robust.p_value == plain.p_value


@pytest.mark.parametrize(
    "attack",
    [
        lambda m: attacks.add_triangles(m, 1, 0.3, seed=3),
        lambda m: attacks.add_triangles(m, 50, 0.3, seed=4),
        lambda m: attacks.add_triangles(m, 3, 0.3, seed=6, connected=True),
        lambda m: attacks.add_mesh(m, attacks.simplify(m, 0.7)),
    ],
    ids=["one-triangle", "fifty-triangles", "three-joined", "second-mesh"],
)
def test_added_geometry_no_longer_hides_the_mark(spot_marked, attack):
    attacked = attack(spot_marked)
    plain = mm.detect(attacked, 1234, search="off", carriers="intervals")
    found = mm.detect(attacked, 1234, carriers="intervals")
    assert not plain.watermarked  # the attack works on the plain frame
    assert found.watermarked and found.frame != "plain" and found.frames_tested >= 2
    # the combined bound pays the Bonferroni weight of the winning candidate, no more
    w = 0.5 / (found.frames_tested - 1)
    expected = min(1.0, p_value_from_z(_raw_z(attacked, found)) / w)
    assert found.p_value == pytest.approx(expected, abs=0)
    assert found.z >= z_threshold(1e-6)


def _raw_z(mesh, found):
    """z of the winning candidate computed directly from its analysis."""
    from meshmark_jax.detection.detect import detect

    cands = robust_analyses(mesh)
    an = cands.analyses[cands.names.index(found.frame)]
    return detect(an, 1234).z


def test_detect_many_with_search_equals_the_loop(spot_marked):
    attacked = attacks.add_triangles(spot_marked, 2, 0.3, seed=9)
    keys = [1234, 1, 2, 3, 77]
    batch = mm.detect_many(attacked, keys, method="vmap", chunk=2, carriers="intervals")
    loop = [mm.detect(attacked, k, carriers="intervals") for k in keys]
    np.testing.assert_allclose(batch.p_value, [d.p_value for d in loop], rtol=1e-4)
    np.testing.assert_allclose(batch.z, [d.z for d in loop], rtol=1e-5, atol=1e-5)
    assert batch.frame.tolist() == [d.frame for d in loop]
    assert batch.watermarked.tolist() == [True, False, False, False, False]


def test_wrong_keys_stay_null_with_the_search(spot_marked):
    attacked = attacks.add_triangles(spot_marked, 1, 0.3, seed=3)
    batch = mm.detect_many(attacked, range(5000, 5400), carriers="intervals")
    assert batch.frames_tested >= 2
    # each p is a valid bound, so at most ~alpha of 400 wrong keys fall below it
    assert np.mean(batch.p_value <= 0.05) <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 400)
    assert not batch.watermarked.any()


def test_split_intervals_partition_the_labels():
    iv = labelled_intervals(mm.Key.from_secret(5))
    halves = split_intervals(iv)
    a, b = np.asarray(halves.choose.labels), np.asarray(halves.test.labels)
    assert not np.any((a != 0) & (b != 0))  # disjoint
    np.testing.assert_array_equal(a + b, iv.labels)  # together: every label
    assert np.all(a[1::2] == 0) and np.all(b[0::2] == 0)
    assert abs(int(np.sum(a != 0)) - int(np.sum(b != 0))) <= 1


def test_crop_search_recovers_a_displaced_centre_and_tests_on_the_other_half(spot_marked):
    cands = robust_analyses(spot_marked)
    an = cands.analyses[0]
    axis = np.asarray(an.frame.axis)
    moved = an._replace(frame=an.frame._replace(center=an.frame.center + 0.009 * axis))
    iv = labelled_intervals(mm.Key.from_secret(1234))
    theta = polar_angles(cands.vertices, an.frame.axis, moved.frame.center)
    lost = detect_one_arrays(Samples(theta, an.d, an.valid), iv, Thresholds(0.6, 10))
    assert float(lost.z) < 3.0  # 0.009 of the extent along the axis hides the mark
    found = crop_search(cands.vertices, cands.faces, moved, iv, mm.Params())
    assert np.linalg.norm(found.center - np.asarray(an.frame.center)) < 0.003
    assert float(found.test.z) > 4.0 and found.z_choose > 4.0
    wrong = crop_search(
        cands.vertices, cands.faces, moved, labelled_intervals(mm.Key.from_secret(99)), mm.Params()
    )
    assert float(wrong.test.z) < 3.0  # the test half stays null for a wrong key


def test_crop_mode_costs_an_unattacked_mesh_at_most_a_factor_two(spot_marked):
    plain = mm.detect(spot_marked, 1234, search="off", carriers="intervals")
    full = mm.detect(spot_marked, 1234, search=True, carriers="intervals")
    assert full.frames_tested == 2 and full.frame == "plain"
    assert full.p_value == pytest.approx(2 * plain.p_value, rel=1e-6, abs=0)
    assert plain.z - 0.5 < full.z < plain.z


def test_unknown_search_mode_is_refused(spot):
    with pytest.raises(mm.MeshmarkError, match="search must be one of"):
        mm.detect(spot, 1, search="everything", carriers="intervals")


def test_cli_detect_finds_the_mark_beside_an_added_triangle(tmp_path, spot, capsys):
    import json

    from meshmark_jax.cli import main

    key = mm.Key.from_secret("search test passphrase")
    path = tmp_path / "suspect.obj"
    mm.save_mesh(attacks.add_triangles(mm.embed(spot, key), 1, 0.3, seed=3), path)
    args = ["detect", str(path), "--key", "search test passphrase", "--json"]
    assert main(args) == 0
    found = json.loads(capsys.readouterr().out)
    assert found["watermarked"] is True and found["frame"] == "largest"
    assert main(args + ["--search", "off"]) == 0
    assert json.loads(capsys.readouterr().out)["watermarked"] is False
