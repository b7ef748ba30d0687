"""Per-interval statistics and D_w against the NumPy reference (eqs 6-7, 9-10, 14-15)."""

import jax
import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.core.keys import LabelledIntervals, labelled_intervals
from meshmark_jax.core.score import detection_arrays
from meshmark_jax.core.statistics import Samples, Thresholds, interval_statistics

from . import reference

_stats = jax.jit(interval_statistics, static_argnames=("thresholds",))


@pytest.mark.parametrize("key", [3, 17])
def test_statistics_and_ratio_match_reference(spot, key):
    params = mm.Params()
    an = mm.analyse(spot, params)
    iv = labelled_intervals(key, params)
    theta, d, valid = (np.asarray(a) for a in (an.theta, an.d, an.valid))
    ref = reference.detection(theta, d, valid, iv, params.b, params.min_vertices)
    st = _stats(an.samples, iv, Thresholds.of(params))
    assert (ref["count"] == 0).any() and ref["usable"].sum() > 50  # empty intervals included
    for name in ("count", "n_neg", "n_pos", "tail_r", "tail_l", "usable"):  # exact counts
        np.testing.assert_array_equal(np.asarray(getattr(st, name)), ref[name], err_msg=name)
    np.testing.assert_allclose(np.asarray(st.sigma_l), ref["sigma_l"], rtol=1e-5, atol=0)
    np.testing.assert_allclose(np.asarray(st.sigma_r), ref["sigma_r"], rtol=1e-5, atol=0)
    out = detection_arrays(an.samples, iv, Thresholds.of(params))
    assert int(out.n_intervals) == ref["n_intervals"]
    for name in ("ratio", "null_mean", "null_sd", "z"):
        assert float(getattr(out, name)) == pytest.approx(ref[name], rel=1e-5), name


def test_hand_worked_interval():
    # one interval [0, 1) holding six vertices; the rest of [0, pi] empty
    iv = LabelledIntervals(
        np.array([0.0, 4.0], np.float32),
        np.array([1.0, 4.0], np.float32),
        np.array([1, 0], np.int32),
    )
    theta = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 2.0], np.float32)
    d = np.array([-2.0, -1.0, 0.5, 1.0, 3.0, -3.0, 9.0], np.float32)
    valid = np.ones(7, bool)
    st = interval_statistics(Samples(theta, d, valid), iv, Thresholds(b=1.0, min_vertices=3))
    # sigma_l^2 = (4 + 1 + 9) / (3 - 1) = 7; right tail: d > sqrt(7) -> {3.0}
    assert float(st.sigma_l[0]) == pytest.approx(np.sqrt(7.0), rel=1e-6)
    # sigma_r^2 = (0.25 + 1 + 9) / 2 = 5.125; left tail: d < -sqrt(5.125) -> {-3.0}
    assert float(st.sigma_r[0]) == pytest.approx(np.sqrt(5.125), rel=1e-6)
    assert float(st.count[0]) == 6 and float(st.tail_r[0]) == 1 and float(st.tail_l[0]) == 1
    assert float(st.n_neg[0]) == 3 and float(st.n_pos[0]) == 3
    assert bool(st.usable[0]) and not bool(st.usable[1])
    ref = reference.statistics(theta, d, valid, iv, 1.0, 3)
    np.testing.assert_array_equal(ref["tail_r"], [1, 0])
    np.testing.assert_allclose(ref["sigma_l"], [np.sqrt(7.0), 0.0])
    # label 0 (a padding column of stacked keys) never takes part, however full the interval
    unlabelled = iv._replace(labels=np.array([0, 0], np.int32))
    st0 = interval_statistics(Samples(theta, d, valid), unlabelled, Thresholds(1.0, 3))
    assert float(st0.count[0]) == 6 and not bool(st0.usable[0])
    assert not reference.statistics(theta, d, valid, unlabelled, 1.0, 3)["usable"].any()
