"""The carrier interface: the paper's carrier through the shared path, and a new carrier added
without touching the statistics, the score, the rule or the detectors (docs/architecture.md)."""

import jax.numpy as jnp
import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.core.carrier import INTERVALS, Carrier, one_plan
from meshmark_jax.core.keys import Key, labelled_intervals, uniform_streams
from meshmark_jax.core.statistics import Units, interval_statistics, unit_statistics
from meshmark_jax.detection.units import detect_units, detect_units_many
from meshmark_jax.embedding.embed import embed_with

BANDS = 90  # 2-degree bands of theta


def band_plan(keys, params):
    """Each key's label of each band: its first BANDS uniforms, +1 below 1/2."""
    u = uniform_streams([Key.from_secret(k) for k in keys], BANDS, params.schedule)
    return jnp.asarray(np.where(u < 0.5, 1, -1).astype(np.int32))


def band_units(samples, labels):
    band = jnp.clip(jnp.floor(samples.theta / (jnp.pi / BANDS)), 0, BANDS - 1).astype(jnp.int32)
    return Units(jnp.where(samples.valid, band, BANDS), labels)


#: the worked example of docs/architecture.md: equal theta bands, labels from the key
EQUAL_BANDS = Carrier("equal-bands", band_plan, band_units)


def test_the_papers_carrier_through_the_shared_path_matches_detect(spot):
    params = mm.Params()
    marked = mm.embed(spot, "carrier", params, carriers="intervals")
    keys = ["carrier", *range(20)]
    batch = detect_units_many(marked, keys, INTERVALS, params)
    plain = mm.detect_many(marked, keys, params, method="vmap", carriers="intervals")
    assert np.allclose(batch.z, plain.z, atol=1e-4)
    assert np.array_equal(batch.n_intervals, plain.n_intervals)
    one = detect_units(marked, "carrier", INTERVALS, params)
    plain_one = mm.detect(marked, "carrier", params, search="off", carriers="intervals")
    assert one.watermarked and abs(one.z - plain_one.z) < 1e-4
    # one key's plan is its labelled intervals
    plan = one_plan(INTERVALS, "carrier", params)
    ref = labelled_intervals("carrier", params)
    assert all(np.array_equal(a, b) for a, b in zip(plan, ref, strict=True))


def test_unit_statistics_of_interval_units_are_the_interval_statistics(spot):
    params = mm.Params()
    an = mm.analyse(spot, params)
    iv = labelled_intervals(7, params)
    thr = mm.core.statistics.Thresholds.of(params)
    a = interval_statistics(an.samples, iv, thr)
    b = unit_statistics(an.samples.d, INTERVALS.units(an.samples, iv), thr)
    for x, y in zip(a, b, strict=True):
        assert np.allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=0)


def test_a_new_carrier_embeds_and_detects_through_the_shared_code(spot):
    params = mm.Params()
    marked = embed_with(spot, "bands", EQUAL_BANDS, params)
    moved = np.linalg.norm(marked.vertices - spot.vertices, axis=1) > 0
    assert 0.02 < moved.mean() < 0.6  # the rule moves tail vertices only
    det = detect_units(marked, "bands", EQUAL_BANDS, params)
    assert det.watermarked and det.z > 6.0
    assert det.n_intervals > 60  # most bands usable
    wrong = detect_units_many(marked, range(200), EQUAL_BANDS, params)
    assert abs(float(np.mean(wrong.z))) < 0.3 and 0.7 < float(np.std(wrong.z)) < 1.3
    assert not wrong.watermarked.any()
    # the unmarked mesh does not carry the key; the paper's carrier does not see this mark
    assert detect_units(spot, "bands", EQUAL_BANDS, params).z < 3.0
    assert mm.detect(marked, "bands", params, search="off").z < 3.5


def test_a_carrier_with_too_few_vertices_per_unit_is_refused(spot):
    tiny = Carrier(
        "one-vertex-units",
        EQUAL_BANDS.plan,
        lambda s, lab: Units(jnp.full(s.theta.shape, BANDS, jnp.int32), lab),
    )
    with pytest.raises(mm.MeshGeometryError, match="nothing to embed"):
        embed_with(spot, "bands", tiny, mm.Params())
