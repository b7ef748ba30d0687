"""Detection: the watermark is found with its key after similarity transforms and reordering;
wrong keys and the original are not; detect_many equals the loop."""

import warnings

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.detection.detect import IllConditionedAxisWarning, z_threshold

from .conftest import rotation


def transformed(mesh, rot, scale=1.0, shift=(0.0, 0.0, 0.0), seed=None):
    v = scale * mesh.vertices @ rot.T + np.asarray(shift)
    f = mesh.faces
    if seed is not None:
        rng = np.random.default_rng(seed)
        perm = rng.permutation(len(v))
        inv = np.empty_like(perm)
        inv[perm] = np.arange(len(v))
        v, f = v[perm], inv[f][rng.permutation(len(f))]
    return mm.Mesh(v, f)


def test_watermarked_spot_detected_and_original_not(spot, spot_marked):
    det = mm.detect(spot_marked, 1234)
    assert det.watermarked and det.p_value < 1e-6 and det.z > z_threshold(1e-6)
    assert det.n_intervals > 40
    assert det.ratio < det.null_mean  # eq 17: D_w drops below its null
    orig = mm.detect(spot, 1234)
    assert not orig.watermarked and orig.p_value > 1e-3


@pytest.mark.parametrize(
    "case",
    [
        dict(rot=rotation([1, 0, 0], 180)),  # flips the principal axis
        dict(rot=rotation([0, 1, 0], 180), scale=0.01),
        dict(rot=rotation([1, 2, 3], 41), scale=25.0, shift=(100.0, -7.0, 3.0)),
        dict(rot=np.eye(3), seed=5),  # vertex and face reordering
    ],
)
def test_detection_survives_similarity_and_reordering(spot_marked, case):
    det = mm.detect(transformed(spot_marked, **case), 1234)
    assert det.watermarked and det.p_value < 1e-6


@pytest.mark.parametrize("method", ["sorted", "vmap"])
def test_detect_many_equals_loop(spot_marked, method):
    keys = [1234, 1, 2, 3, "x", bytes(32)] + list(range(100, 110))
    batch = mm.detect_many(spot_marked, keys, chunk=4, method=method)
    loop = [mm.detect(spot_marked, k) for k in keys]
    np.testing.assert_allclose(batch.ratio, [d.ratio for d in loop], rtol=1e-6)
    np.testing.assert_allclose(batch.z, [d.z for d in loop], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(batch.n_intervals, [d.n_intervals for d in loop])
    np.testing.assert_array_equal(batch.watermarked, [d.watermarked for d in loop])
    assert batch.watermarked.tolist()[0] and not any(batch.watermarked[1:])


def test_wrong_keys_follow_the_null(spot_marked):
    # the interval statistic's z (the default detector reports the z of a combined p)
    batch = mm.detect_many(spot_marked, range(5000, 5300), carriers="intervals")
    assert abs(float(np.mean(batch.z))) < 0.25
    assert 0.75 < float(np.std(batch.z)) < 1.25
    assert not batch.watermarked.any()
    # Hoeffding: P(p <= a) <= a; at a = 0.05 expect <= 15 of 300 (plus binomial slack)
    assert int(np.sum(batch.p_value <= 0.05)) <= 25


def test_paper_preset_detects_unattacked(spot):
    params = mm.Params.paper()
    marked = mm.embed(spot, 9, params)
    assert mm.detect(marked, 9, params).watermarked
    assert not mm.detect(marked, 10, params).watermarked


def test_ill_conditioned_axis_warns():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3)
    mesh = mm.Mesh(np.asarray(sphere.vertices), np.asarray(sphere.faces))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        det = mm.detect(mesh, 1)
    assert det.eigen_gap < 0.02
    assert any(issubclass(w.category, IllConditionedAxisWarning) for w in rec)
