"""Embedding: a new mesh, radial moves only, input untouched, unmoved rows bit-identical."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.core.keys import labelled_intervals
from meshmark_jax.core.statistics import Thresholds
from meshmark_jax.embedding.rule import radial_move, rule_offsets

from . import reference


def test_input_untouched_and_topology_kept(spot):
    v0, f0 = spot.vertices.copy(), spot.faces.copy()
    marked = mm.embed(spot, 42)
    np.testing.assert_array_equal(spot.vertices, v0)
    np.testing.assert_array_equal(spot.faces, f0)
    np.testing.assert_array_equal(marked.faces, f0)
    moved = np.any(marked.vertices != v0, axis=1)
    assert 0.01 < moved.mean() < 0.6
    assert marked.vertices is not spot.vertices


def test_moves_are_radial_about_the_centroid(spot):
    marked = mm.embed(spot, 42, mm.Params(passes=1))
    k = mm.canonical_frame(spot).center
    a, b = spot.vertices - k, marked.vertices - k
    cos = np.sum(a * b, 1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
    assert np.all(cos > 1 - 1e-9)


@pytest.mark.parametrize(("target", "reach"), [(0.5, float("inf")), (0.0, 3.0)])
def test_rule_offsets_match_the_eq5_reference(spot, target, reach):
    """Which vertices move and where they land, against the NumPy transcription of eq 5."""
    params = mm.Params()
    an = mm.analyse(spot, params)
    iv = labelled_intervals(42, params)
    delta = np.asarray(rule_offsets(an.samples, iv, Thresholds.of(params), target, reach))
    theta, d, valid = (np.asarray(a) for a in (an.theta, an.d, an.valid))
    want = reference.rule_offsets(theta, d, valid, iv, params.b, params.min_vertices, target, reach)
    moved = want != 0
    assert moved.sum() > 100  # G1 and G2 both at work
    assert (want[moved] < 0).any() and (want[moved] > 0).any()
    np.testing.assert_array_equal(delta != 0, moved)
    # where they land: d_r + delta = +-target * b * sigma of the interval
    np.testing.assert_allclose(
        d[moved] + delta[moved], d[moved] + want[moved], rtol=1e-5, atol=1e-7 * np.abs(d).max()
    )


def test_radial_move_keeps_unmoved_rows_exact():
    v = np.random.default_rng(0).normal(size=(50, 3)) * 1e3 + 7.0
    delta = np.zeros(50)
    delta[:5] = 0.1
    out = radial_move(v, np.array([1.0, 2.0, 3.0]), delta)
    np.testing.assert_array_equal(out[5:], v[5:])
    np.testing.assert_allclose(
        np.linalg.norm(out[:5] - [1, 2, 3], axis=1), np.linalg.norm(v[:5] - [1, 2, 3], axis=1) + 0.1
    )


def test_embedding_deterministic(spot):
    a, b = mm.embed(spot, "k"), mm.embed(spot, "k")
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_ball_operator_embeds_and_detects(spot, monkeypatch):
    """G1/G2 with the ball operator: detected, and searching the ball's pairs once
    (``connectivity(for_moves=True)``) embeds as a fresh search every pass does."""
    import importlib

    from meshmark_jax.core.analysis import connectivity

    embed_module = importlib.import_module("meshmark_jax.embedding.embed")  # not mm.embed

    params = mm.Params(operator="ball", radius=0.02)
    marked = mm.embed(spot, 42, params)
    det = mm.detect(marked, 42, params)
    assert det.watermarked and det.z > 5.0  # spot has 2.9k vertices: 79 intervals
    assert mm.detect(spot, 42, params).z < 3.0
    monkeypatch.setattr(
        embed_module,
        "connectivity",
        lambda mesh, params, for_moves=False: connectivity(mesh, params),
    )
    fresh = mm.embed(spot, 42, params)  # every pass searches its pairs afresh
    np.testing.assert_allclose(marked.vertices, fresh.vertices, rtol=0, atol=1e-6)
    assert mm.detect(fresh, 42, params).z == pytest.approx(det.z, abs=0.05)


def test_area_operator_round_trip(spot):
    """G1/G2 with the area-weighted operator, end to end: found with its key, not without."""
    params = mm.Params(operator="area")
    marked = mm.embed(spot, 42, params)
    det = mm.detect(marked, 42, params)
    assert det.watermarked and det.z > 5.0
    assert mm.detect(spot, 42, params).z < 3.0
    assert not mm.detect(marked, 43, params).watermarked
    # the operator matters: the umbrella H sees a weaker mark than the one embedded for it
    assert mm.detect(marked, 42, mm.Params()).z < det.z


def test_embedding_passes_share_one_compilation():
    """The passes of one embedding, and later embeddings of the same mesh size, reuse one
    compilation of each jitted stage: the frame and d_r, the rule's offsets, the count."""
    import trimesh

    from meshmark_jax.core.analysis import analyse_arrays
    from meshmark_jax.embedding.rule import carrier_offsets, carrier_usable

    sphere = trimesh.creation.icosphere(subdivisions=4)  # 2562 vertices: a size of its own
    rng = np.random.default_rng(1)
    v = sphere.vertices * (1.0 + 0.02 * rng.standard_normal((len(sphere.vertices), 1)))
    mesh = mm.make_mesh(v * np.array([1.0, 1.3, 2.0]), sphere.faces)
    params = mm.Params(passes=4, t_deg=2.0, eps_deg=1.0)
    stages = (analyse_arrays, carrier_offsets, carrier_usable)
    before = [f._cache_size() for f in stages]
    marked = mm.embed(mesh, 1, params, carriers="intervals")
    assert np.any(marked.vertices != mesh.vertices)
    first = [f._cache_size() - b for f, b in zip(stages, before, strict=True)]
    # at most one each (the analysis's bucket may be compiled already: a scene's part
    # candidates analyse their own sub-meshes through the same function)
    assert first[1:] == [1, 1] and first[0] in (0, 1)
    mm.embed(mesh, 2, params, carriers="intervals")  # another key: nothing new to compile
    assert [f._cache_size() - b for f, b in zip(stages, before, strict=True)] == first


def test_options_that_do_not_apply_are_refused(spot):
    with pytest.raises(TypeError, match="steps"):
        mm.embed(spot, 1, steps=80)  # an optimiser option: the rule would ignore it
    with pytest.raises(mm.MeshmarkError, match="unknown embedding method"):
        mm.embed(spot, 1, method="gradient")
