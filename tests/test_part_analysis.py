"""Part candidates analysed on their own sub-mesh (``part_analysis.py``) give the numbers
of the whole-size analysis they replace (``candidates.candidate_arrays``)."""

from __future__ import annotations

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.core.keys import labelled_intervals
from meshmark_jax.core.mesh import Mesh
from meshmark_jax.core.score import score_one
from meshmark_jax.core.statistics import Thresholds
from meshmark_jax.detection import part_analysis
from meshmark_jax.detection.candidates import robust_analyses


@pytest.fixture(scope="module")
def scene(spot):
    """Marked spot beside a larger unmarked copy of itself (rotated, 1.5x, moved aside)."""
    marked = mm.embed(spot, 77)
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    other = spot.vertices @ rot.T * 1.5 + np.array([4.0, 0.0, 0.0])
    v = np.concatenate([other, marked.vertices])
    f = np.concatenate([spot.faces, spot.faces + spot.n_vertices])
    return Mesh(v, f)


def _z_and_frames(mesh, params):
    cands = robust_analyses(mesh, params)
    iv = labelled_intervals(mm.Key.from_secret(77), params)
    z = [float(score_one(an.samples, iv, Thresholds.of(params)).z) for an in cands.analyses]
    frames = [(np.asarray(an.frame.axis), np.asarray(an.frame.center)) for an in cands.analyses]
    return cands.names, z, frames, cands.analyses


def test_submesh_parts_match_the_whole_size_analysis(scene, monkeypatch):
    params = mm.Params()
    names, z_new, frames_new, analyses = _z_and_frames(scene, params)
    assert any(n.startswith("component") for n in names)
    sizes = [an.theta.shape[0] for an in analyses]
    assert min(sizes[1:]) < sizes[0]  # the parts ran at their own, smaller size
    monkeypatch.setattr(part_analysis, "SUBMESH_OPERATORS", ())
    names_old, z_old, frames_old, _ = _z_and_frames(scene, params)
    assert names == names_old
    # float32 rounding of another normalisation flips a vertex or two at a threshold: 0.04
    np.testing.assert_allclose(z_new, z_old, atol=0.1)
    assert max(z_new) > 6.0  # the marked part is found
    for (a1, c1), (a0, c0) in zip(frames_new, frames_old, strict=True):
        assert abs(abs(float(a1 @ a0)) - 1.0) < 1e-6
        np.testing.assert_allclose(c1, c0, atol=1e-5)


def test_detect_names_the_marked_part_and_keeps_its_z(scene, spot):
    det = mm.detect(scene, 77)
    assert det.watermarked and f"{spot.n_vertices:,} vertices" in det.frame
    alone = mm.detect(mm.embed(spot, 77), 77).z
    assert det.z > alone - 1.0
