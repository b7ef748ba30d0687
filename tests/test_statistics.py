"""Per-interval statistics and D_w against a plain NumPy reference (eqs 6-7, 9-10, 14-15)."""

import jax
import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.keys import labelled_intervals
from meshmark_jax.score import detection_arrays
from meshmark_jax.statistics import Samples, Thresholds, interval_statistics


def reference(theta, d, valid, iv, b, min_vertices):
    """Loop-per-interval NumPy version of the statistics and of the detector."""
    rows = []
    for s, e, lab in zip(iv.starts, iv.ends, iv.labels, strict=True):
        x = d[(theta >= s) & (theta < e) & valid].astype(np.float64)
        neg, pos = x[x < 0], x[x > 0]
        sl = np.sqrt(np.sum(neg**2) / max(len(neg) - 1, 1))  # eq 6
        sr = np.sqrt(np.sum(pos**2) / max(len(pos) - 1, 1))  # eq 7
        n = len(x)
        pr = np.sum(x > b * sl) / max(n, 1)  # eq 9
        pl = np.sum(x < -b * sr) / max(n, 1)  # eq 10
        ok = lab != 0 and n >= min_vertices and len(neg) >= 2 and len(pos) >= 2
        rows.append((n, sl, sr, pr, pl, ok, lab))
    n, sl, sr, pr, pl, ok, lab = map(np.array, zip(*rows, strict=True))
    sig = np.where(lab == 1, pr, pl)[ok]  # eq 14
    ratio = sig.mean()  # eq 15
    mu = (0.5 * (pr + pl))[ok].mean()
    sd = np.sqrt(np.sum((0.5 * (pr - pl))[ok] ** 2)) / ok.sum()
    return dict(count=n, sigma_l=sl, sigma_r=sr, pr=pr, pl=pl, usable=ok, ratio=ratio,
                z=(mu - ratio) / sd)


@pytest.mark.parametrize("key", [3, 17])
def test_statistics_and_ratio_match_reference(spot, key):
    params = mm.Params()
    an = mm.analyse(spot, params)
    iv = labelled_intervals(key, params)
    theta, d, valid = (np.asarray(a) for a in (an.theta, an.d, an.valid))
    ref = reference(theta, d, valid, iv, params.b, params.min_vertices)
    st = jax.jit(interval_statistics, static_argnames=("thresholds",))(
        an.samples, iv, Thresholds.of(params))
    np.testing.assert_array_equal(np.asarray(st.count), ref["count"])
    np.testing.assert_allclose(np.asarray(st.sigma_l), ref["sigma_l"], rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(np.asarray(st.sigma_r), ref["sigma_r"], rtol=1e-4, atol=1e-9)
    n = np.maximum(ref["count"], 1)
    np.testing.assert_allclose(np.asarray(st.tail_r) / n, ref["pr"], atol=1.5 / n.min())
    np.testing.assert_array_equal(np.asarray(st.usable), ref["usable"])
    out = detection_arrays(an.samples, iv, Thresholds.of(params))
    assert float(out.ratio) == pytest.approx(ref["ratio"], abs=2e-4)
    assert float(out.z) == pytest.approx(ref["z"], abs=0.05)


def test_hand_worked_interval():
    # one interval [0, 1) holding six vertices; the rest of [0, pi] empty
    iv = mm.keys.LabelledIntervals(np.array([0.0, 4.0], np.float32),
                                   np.array([1.0, 4.0], np.float32), np.array([1, 0], np.int32))
    theta = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 2.0], np.float32)
    d = np.array([-2.0, -1.0, 0.5, 1.0, 3.0, -3.0, 9.0], np.float32)
    valid = np.ones(7, bool)
    st = interval_statistics(Samples(theta, d, valid), iv, Thresholds(b=1.0, min_vertices=3))
    # sigma_l^2 = (4 + 1 + 9) / (3 - 1) = 7; right tail: d > sqrt(7) -> {3.0}
    assert float(st.sigma_l[0]) == pytest.approx(np.sqrt(7.0), rel=1e-6)
    # sigma_r^2 = (0.25 + 1 + 9) / 2 = 5.125; left tail: d < -sqrt(5.125) -> {-3.0}
    assert float(st.sigma_r[0]) == pytest.approx(np.sqrt(5.125), rel=1e-6)
    assert float(st.count[0]) == 6 and float(st.tail_r[0]) == 1 and float(st.tail_l[0]) == 1
    assert bool(st.usable[0]) and not bool(st.usable[1])
