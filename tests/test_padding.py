"""One padding rule (padding.py): key counts and mesh sizes of one bucket share compilations."""

import jax
import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.core.keys import LabelledIntervals, stack_intervals
from meshmark_jax.core.padding import padded_size
from meshmark_jax.detection.detect import check_axis

COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


def _count_compilations(fn):
    """Run ``fn()`` and count the XLA compilations it triggered (jax.monitoring events)."""
    seen = []

    def listener(event, duration_secs, **kwargs):
        if event == COMPILE_EVENT:
            seen.append(kwargs.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        out = fn()
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    return out, seen


def test_key_counts_1_100_1000_1001_compile_at_most_twice(spot):
    params = mm.Params()
    an = mm.analyse(spot.copy() if hasattr(spot, "copy") else spot, params, pad=True)
    check_axis(an)  # eager one-off work of every call, outside the count
    iv = stack_intervals(range(7000, 8001), params)
    runs = {}

    def calls():
        for k in (1, 100, 1000, 1001):
            runs[k] = mm.detect_many(an, LabelledIntervals(*(a[:k] for a in iv)), params)

    _, compiled = _count_compilations(calls)
    assert len(compiled) <= 2, compiled
    # the padding keys change nothing: the keys common to two calls score the same
    np.testing.assert_allclose(runs[1000].z, runs[1001].z[:1000], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(runs[100].z, runs[1000].z[:100], rtol=1e-6, atol=1e-6)
    assert runs[1001].z.shape == (1001,)


def test_meshes_of_one_bucket_detect_without_compiling_again(spot):
    params = mm.Params()
    smaller = attacks.simplify(spot, 0.05)
    for a, b in ((spot.n_vertices, smaller.n_vertices), (spot.n_faces, smaller.n_faces)):
        assert a != b and padded_size(a, 256) == padded_size(b, 256)
    first = mm.detect(spot, 5, params, search="off")
    again, compiled = _count_compilations(lambda: mm.detect(smaller, 5, params, search="off"))
    assert compiled == [], sorted(set(compiled))
    assert first.n_intervals > 0 and again.n_intervals > 0


def test_robust_candidates_compile_once_per_bucket(spot):
    params = mm.Params()

    def attack(m):  # joined triangles (trimmed) and loose ones (largest component)
        joined = attacks.add_triangles(m, 3, 0.3, seed=6, connected=True)
        return attacks.add_triangles(joined, 2, 0.3, seed=2)

    first = mm.detect(attack(spot), 5, params)
    smaller = attack(attacks.simplify(spot, 0.05))
    assert first.frames_tested >= 3  # plain, largest, trimmed candidates: all analysed
    again, compiled = _count_compilations(lambda: mm.detect(smaller, 5, params))
    assert again.frames_tested >= 3
    assert compiled == [], sorted(set(compiled))
