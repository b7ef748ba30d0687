"""The many-key detector (batched.py) against the one-key statistics, the vmap path and NumPy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.core.keys import LabelledIntervals, labelled_intervals, stack_intervals
from meshmark_jax.core.padding import padded_size
from meshmark_jax.core.statistics import Samples, Thresholds, interval_statistics
from meshmark_jax.detection import batched

from .conftest import shared_mesh_path

_one = jax.jit(interval_statistics, static_argnames=("thresholds",))
_sorted = jax.jit(batched.sorted_statistics, static_argnames=("thresholds",))


def _stats_one(theta, d, valid, iv, b, min_vertices):
    return _one(Samples(theta, d, valid), iv, Thresholds(b, min_vertices))


def _stats_sorted(sm, iv, b, min_vertices):
    return _sorted(sm, iv, Thresholds(b, min_vertices))


def _arrays(an):
    return tuple(np.asarray(a) for a in (an.theta, an.d, an.valid))


def _assert_same_stats(ref, got):
    for name in ("count", "n_neg", "n_pos", "tail_r", "tail_l", "usable"):
        np.testing.assert_array_equal(
            np.asarray(getattr(got, name)), np.asarray(getattr(ref, name)), err_msg=name
        )
    for name in ("sigma_l", "sigma_r"):
        np.testing.assert_allclose(
            np.asarray(getattr(got, name)), np.asarray(getattr(ref, name)), rtol=2e-5, err_msg=name
        )


def _assert_same_batch(ref, got, z_atol=1e-4):
    np.testing.assert_array_equal(got.n_intervals, ref.n_intervals)
    np.testing.assert_allclose(got.ratio, ref.ratio, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(got.null_mean, ref.null_mean, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(got.null_sd, ref.null_sd, rtol=1e-4, atol=1e-8)
    np.testing.assert_allclose(got.z, ref.z, rtol=1e-4, atol=z_atol)
    np.testing.assert_array_equal(got.watermarked, ref.watermarked)


def test_hand_worked_interval_and_an_empty_one():
    # [0, 1) holds six vertices, [1.5, 1.6) none, [2.5, 3) one; padding intervals at 4.0
    iv = LabelledIntervals(
        np.array([0.0, 1.5, 2.5, 4.0], np.float32),
        np.array([1.0, 1.6, 3.0, 4.0], np.float32),
        np.array([1, -1, 1, 0], np.int32),
    )
    theta = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 2.0, 2.7, 0.0], np.float32)
    d = np.array([-2.0, -1.0, 0.5, 1.0, 3.0, -3.0, 9.0, 4.0, 7.0], np.float32)
    valid = np.array([1, 1, 1, 1, 1, 1, 1, 1, 0], bool)  # the last vertex takes no part
    st = _stats_sorted(batched.sorted_mesh(theta, d, valid), iv, b=1.0, min_vertices=3)
    # as statistics.py's hand-worked case: sigma_l^2 = 14 / 2, sigma_r^2 = 10.25 / 2
    np.testing.assert_allclose(np.asarray(st.sigma_l)[0], np.sqrt(7.0), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(st.sigma_r)[0], np.sqrt(5.125), rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(st.count), [6, 0, 1, 0])
    np.testing.assert_array_equal(np.asarray(st.tail_r), [1, 0, 1, 0])  # 3.0; 4.0 > b * 0
    np.testing.assert_array_equal(np.asarray(st.tail_l), [1, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(st.usable), [True, False, False, False])
    _assert_same_stats(_stats_one(theta, d, valid, iv, b=1.0, min_vertices=3), st)


@pytest.mark.parametrize("inclusive", [False, True])
def test_count_below_equals_searchsorted(inclusive):
    rng = np.random.default_rng(0)
    values = np.concatenate(
        [
            rng.standard_normal(3000) * 1e-3,
            np.zeros(50),
            -np.zeros(20),
            np.full(40, 2.5e-4),
            rng.standard_normal(30) * 10.0,
            [1e-30, -1e-30, 3.0e38],
        ]
    ).astype(np.float32)
    grid = batched.grid_index(values, padded_size(values.size, batched.MIN_BUCKET))
    queries = np.concatenate(
        [
            values[::7],
            rng.standard_normal(500) * 1e-3,
            [0.0, -0.0, -1e9, 1e9, np.inf, -np.inf, 2.5e-4],
        ]
    ).astype(np.float32)
    got = jax.jit(batched.count_below)(grid, jnp.asarray(queries), inclusive)
    want = np.searchsorted(np.sort(values), queries, side="right" if inclusive else "left")
    np.testing.assert_array_equal(np.asarray(got), want)


@pytest.mark.parametrize("bits", [1, 2, 4])
def test_wavelet_count_less_equals_brute_force(bits):
    rng = np.random.default_rng(bits)
    size = 1536
    ranks = rng.permutation(size)
    levels = -(-size.bit_length() // bits)
    table = batched.wavelet_matrix(ranks, levels, bits)
    assert table.shape == (levels, size + 1, 2**bits - 1)
    sm = batched.SortedMesh(None, None, None, jnp.asarray(table))
    lo = rng.integers(0, size + 1, 400)
    hi = np.minimum(lo + rng.integers(0, 300, 400), size)
    c = rng.integers(0, size + 1, 400)
    got = jax.jit(batched.count_less)(sm, *(jnp.asarray(a, jnp.int32) for a in (lo, hi, c)))
    want = [int(np.sum(ranks[a:b] < t)) for a, b, t in zip(lo, hi, c, strict=True)]
    np.testing.assert_array_equal(np.asarray(got), want)


@pytest.mark.parametrize("key", [3, 17, 1234])
def test_statistics_equal_the_one_key_statistics(spot_marked, key):
    params = mm.Params()
    theta, d, valid = _arrays(mm.analyse(spot_marked, params))
    iv = labelled_intervals(key, params)
    ref = _stats_one(theta, d, valid, iv, b=params.b, min_vertices=params.min_vertices)
    got = _stats_sorted(
        batched.sorted_mesh(theta, d, valid), iv, b=params.b, min_vertices=params.min_vertices
    )
    _assert_same_stats(ref, got)


def test_detect_many_equals_vmap_and_detect_on_spot(spot_marked):
    keys = [1234, "x", bytes(32)] + list(range(300))
    an = mm.analyse(spot_marked)
    fast = mm.detect_many(an, keys, chunk=64, method="sorted")  # 303: not a multiple of 64
    slow = mm.detect_many(an, keys, method="vmap")
    _assert_same_batch(slow, fast)
    assert fast.watermarked[0] and not fast.watermarked[1:].any()
    for i in (0, 1, 2, 150):
        one = mm.detect(an, keys[i])
        assert fast.n_intervals[i] == one.n_intervals
        assert fast.z[i] == pytest.approx(one.z, rel=1e-4, abs=1e-4)
        assert fast.p_value[i] == pytest.approx(one.p_value, rel=1e-3, abs=1e-12)


def test_detect_many_equals_vmap_on_a_shared_mesh():
    mesh = mm.load_mesh(shared_mesh_path("stanford-bunny.obj"))
    params = mm.Params()
    an = mm.analyse(mesh, params)
    iv = stack_intervals(range(10_000, 10_400), params)
    fast = mm.detect_many(an, iv, params)  # "auto" takes the sorted path for 400 keys
    slow = mm.detect_many(an, iv, params, method="vmap")
    _assert_same_batch(slow, fast)
    theta, d, valid = _arrays(an)
    sm = batched.sorted_mesh(theta, d, valid)
    for k in (0, 199, 399):
        one = LabelledIntervals(*(a[k] for a in iv))
        _assert_same_stats(
            _stats_one(theta, d, valid, one, b=params.b, min_vertices=params.min_vertices),
            _stats_sorted(sm, one, b=params.b, min_vertices=params.min_vertices),
        )


@pytest.mark.parametrize("count", [1, 5, 37])
def test_key_counts_not_a_multiple_of_the_chunk(spot, count):
    params = mm.Params()
    iv = stack_intervals(range(50, 50 + count), params)
    an = mm.analyse(spot, params)
    theta, d, valid = _arrays(an)
    out = batched.detect_sorted(
        batched.sorted_mesh(theta, d, valid), iv, Thresholds.of(params), chunk=16
    )
    assert out.z.shape == (count,)
    ref = mm.detect_many(an, iv, params, method="vmap")
    np.testing.assert_array_equal(out.n_intervals, ref.n_intervals)
    np.testing.assert_allclose(out.z, ref.z, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(out.ratio, ref.ratio, rtol=1e-5, atol=1e-7)


def test_meshes_in_one_bucket_share_one_compilation(spot):
    params = mm.Params()
    an = mm.analyse(spot, params)
    theta, d, valid = _arrays(an)
    iv = stack_intervals(range(8), params)
    fewer = valid.copy()
    fewer[::10] = False  # 2637 of 2930 vertices: the same 3072 bucket
    assert padded_size(int(valid.sum()), 1024) == padded_size(int(fewer.sum()), 1024) == 3072
    batched.detect_sorted(batched.sorted_mesh(theta, d, valid), iv, Thresholds.of(params), chunk=8)
    before = batched._chunk_detect._cache_size()
    out = batched.detect_sorted(
        batched.sorted_mesh(theta, d, fewer), iv, Thresholds.of(params), chunk=8
    )
    assert batched._chunk_detect._cache_size() == before
    ref = mm.detect_many(
        mm.Analysis(an.frame, an.r, an.theta, an.d, jnp.asarray(fewer), an.norm),
        iv,
        params,
        method="vmap",
    )
    np.testing.assert_array_equal(out.n_intervals, ref.n_intervals)
    np.testing.assert_allclose(out.z, ref.z, rtol=1e-4, atol=1e-4)


def test_padding_rule_and_a_too_small_size():
    sizes = [padded_size(n, 1024) for n in (1, 1024, 1025, 1537, 2049, 34834, 134345)]
    assert sizes == [1024, 1024, 1280, 1792, 2560, 40960, 163840]
    every = [padded_size(n) for n in range(1, 20_000)]
    assert all(n <= s <= max(4, 1.25 * n) for n, s in enumerate(every, 1))
    assert sorted({padded_size(n) for n in range(1025, 2049)}) == [1280, 1536, 1792, 2048]
    with pytest.raises(ValueError, match="padded size"):
        batched.sorted_mesh(
            np.zeros(10, np.float32), np.zeros(10, np.float32), np.ones(10, bool), size=8
        )


def test_unknown_method_is_refused(spot):
    with pytest.raises(ValueError, match="unknown detect_many method"):
        mm.detect_many(spot, [1], method="loop")
