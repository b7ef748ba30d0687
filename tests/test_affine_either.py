"""Blind detection in either frame (``detection/either_frame.py``)."""

from __future__ import annotations

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.mesh import Mesh
from meshmark_jax.core.score import z_from_p
from meshmark_jax.detection.either_frame import (
    NEW,
    OLD,
    affine_fit,
    detect_either_frame,
    detect_many_either_frame,
)

KEY = 1234


@pytest.fixture(scope="module")
def spot_affine(spot) -> Mesh:
    return mm.embed(spot, KEY, NEW, carriers="intervals")


@pytest.mark.parametrize("made", ["similarity", "affine+area"])
def test_either_finds_both_kinds_of_mark_at_the_bonferroni_price(made, spot_marked, spot_affine):
    """The combined bound is min(1, 2 min(p_sim, p_aff)) of the two one-setting detections,
    the frame named is the mark's, and the z cost is small (under 0.4 at z about 8-9).

    Seen to fail: with the weights left out (p = min p) the bound is half of 2 min p; with
    the affine frame's test dropped an affine mark is not found (z -0.5)."""
    suspect = spot_marked if made == "similarity" else spot_affine
    det = detect_either_frame(suspect, KEY)
    p_sim, p_aff = (mm.detect(suspect, KEY, p, carriers="intervals").p_value for p in (OLD, NEW))
    expected = min(1.0, 2.0 * min(p_sim, p_aff))
    assert det.p_value == pytest.approx(expected, rel=1e-6, abs=0)
    assert det.frame.startswith(made + ": ")
    assert det.watermarked
    one = mm.detect(suspect, KEY, OLD if made == "similarity" else NEW, carriers="intervals")
    assert 0.0 < one.z - det.z < 0.4
    assert det.z == pytest.approx(float(z_from_p(expected)), abs=1e-6)


def test_many_either_equals_either_key_by_key(spot_affine):
    """``detect_many_either_frame`` gives ``detect_either_frame``'s p and z for each key (the
    mark's key among wrong ones), and wrong keys are not called marked.

    Seen to fail: with the two batches' choice inverted (``best == 1`` for the similarity
    frame) the mark's key reports the wrong frame's z."""
    keys = [KEY, 7, 8, 9]
    batch = detect_many_either_frame(spot_affine, keys)
    for i, k in enumerate(keys):
        one = detect_either_frame(spot_affine, k)
        assert batch.p_value[i] == pytest.approx(one.p_value, rel=1e-4, abs=1e-12)
        assert batch.z[i] == pytest.approx(one.z, abs=1e-3)
        assert str(batch.frame[i]) == one.frame
    assert batch.watermarked.tolist() == [True, False, False, False]


def test_a_mesh_the_affine_frame_refuses_is_tested_in_the_similarity_frame_alone():
    """A sheet bounds no solid: the affine test is skipped (decided by the mesh alone) and
    the bound is the similarity frame's with weight 1.

    Seen to fail: with the refusal turned into a p-value of 1 at weight 1/2 the bound
    doubles."""
    g = np.stack(np.meshgrid(np.linspace(0, 1, 60), np.linspace(0, 0.7, 45)), -1).reshape(-1, 2)
    idx = np.arange(60 * 45).reshape(45, 60)
    q = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    sheet = Mesh(
        np.c_[g, 0.05 * np.sin(6 * g[:, 0]) * np.cos(5 * g[:, 1])],
        np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]),
    )
    marked = mm.embed(sheet, 5, OLD, check=False, carriers="intervals")
    det = detect_either_frame(marked, 5)
    one = mm.detect(marked, 5, OLD, carriers="intervals")
    assert det.p_value == pytest.approx(one.p_value, rel=1e-9, abs=0)
    assert det.frame.startswith("similarity: ")
    batch = detect_many_either_frame(marked, [5, 6])
    assert batch.p_value[0] == pytest.approx(one.p_value, rel=1e-4, abs=0)


def test_weights_are_checked(spot_marked):
    with pytest.raises(MeshmarkError, match="weights"):
        detect_either_frame(spot_marked, KEY, weights=(0.7, 0.7))


def test_affine_fit_follows_the_size_rule_and_the_whitened_gap(spot, spot11k):
    """spot (2.9k vertices) is too small, its subdivided copy (11.7k, the same surface) is
    suited; both have the whitened gap 0.122 of session 10 (to 0.01).

    Seen to fail: with the plain (unwhitened) gap the figure is 0.71."""
    small, big = affine_fit(spot), affine_fit(spot11k)
    assert not small.suited and "vertices" in small.reason
    assert big.suited and big.reason == ""
    assert small.whitened_gap == pytest.approx(0.122, abs=0.01)
    assert big.whitened_gap == pytest.approx(small.whitened_gap, abs=0.01)


def test_affine_fit_is_invariant_to_stretch_and_refuses_a_round_solid(spot11k):
    """A stretch 1.3 and a shear 0.2 leave the whitened gap within 0.002; a sphere has no
    whitened axis (gap under 0.02) and is refused for it.

    Seen to fail: with the gap taken before the whitening, the stretched copy's is 0.54
    against 0.71; with the gap check dropped the sphere (10k vertices) is called suited."""
    import trimesh

    a = np.array([0.48, 0.6, 0.64])
    lin = (np.eye(3) + 0.3 * np.outer(a, a)) @ (np.eye(3) + 0.2 * np.outer([1, 0, 0], [0, 0, 1]))
    stretched = Mesh(np.asarray(spot11k.vertices) @ lin.T, np.asarray(spot11k.faces))
    assert affine_fit(stretched).whitened_gap == pytest.approx(
        affine_fit(spot11k).whitened_gap, abs=0.002
    )
    s = trimesh.creation.icosphere(subdivisions=5)
    fit = affine_fit(Mesh(np.asarray(s.vertices), np.asarray(s.faces)))
    assert not fit.suited and fit.whitened_gap < 0.02 and "ill-conditioned" in fit.reason
