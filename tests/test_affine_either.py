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
    detect_either,
    detect_many_either,
)

KEY = 1234


@pytest.fixture(scope="module")
def spot_affine(spot) -> Mesh:
    return mm.embed(spot, KEY, NEW)


@pytest.mark.parametrize("made", ["similarity", "affine+area"])
def test_either_finds_both_kinds_of_mark_at_the_bonferroni_price(made, spot_marked, spot_affine):
    """The combined bound is min(1, 2 min(p_sim, p_aff)) of the two one-setting detections,
    the frame named is the mark's, and the z cost is small (under 0.4 at z about 8-9).

    Seen to fail: with the weights left out (p = min p) the bound is half of 2 min p; with
    the affine frame's test dropped an affine mark is not found (z -0.5)."""
    suspect = spot_marked if made == "similarity" else spot_affine
    det = detect_either(suspect, KEY)
    p_sim, p_aff = (mm.detect(suspect, KEY, p).p_value for p in (OLD, NEW))
    expected = min(1.0, 2.0 * min(p_sim, p_aff))
    assert det.p_value == pytest.approx(expected, rel=1e-6)
    assert det.frame.startswith(made + ": ")
    assert det.watermarked
    one = mm.detect(suspect, KEY, OLD if made == "similarity" else NEW)
    assert 0.0 < one.z - det.z < 0.4
    assert det.z == pytest.approx(float(z_from_p(expected)), abs=1e-6)


def test_many_either_equals_either_key_by_key(spot_affine):
    """``detect_many_either`` gives ``detect_either``'s p and z for each key (the mark's key
    among wrong ones), and wrong keys are not called marked.

    Seen to fail: with the two batches' choice inverted (``best == 1`` for the similarity
    frame) the mark's key reports the wrong frame's z."""
    keys = [KEY, 7, 8, 9]
    batch = detect_many_either(spot_affine, keys)
    for i, k in enumerate(keys):
        one = detect_either(spot_affine, k)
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
    marked = mm.embed(sheet, 5, OLD, check=False)
    det = detect_either(marked, 5)
    one = mm.detect(marked, 5, OLD)
    assert det.p_value == pytest.approx(one.p_value, rel=1e-9)
    assert det.frame.startswith("similarity: ")
    batch = detect_many_either(marked, [5, 6])
    assert batch.p_value[0] == pytest.approx(one.p_value, rel=1e-4)


def test_weights_are_checked(spot_marked):
    with pytest.raises(MeshmarkError, match="weights"):
        detect_either(spot_marked, KEY, weights=(0.7, 0.7))
