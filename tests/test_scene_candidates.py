"""Scenes in one mesh: each sizeable component and each group of components is a candidate."""

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.core.analysis import distinct_faces
from meshmark_jax.detection.candidates import (
    GROUP_GAP,
    MAX_PART_CANDIDATES,
    MIN_PART_VERTICES,
    component_groups,
    robust_analyses,
    robust_candidates,
)
from meshmark_jax.detection.detect import z_threshold

KEY = 1234


def merged(*meshes: mm.Mesh) -> mm.Mesh:
    """One mesh holding every input (the first input's vertices first)."""
    offsets = np.cumsum([0] + [m.n_vertices for m in meshes])[:-1]
    faces = [m.faces + o for m, o in zip(meshes, offsets, strict=True)]
    return mm.Mesh(np.concatenate([m.vertices for m in meshes]), np.concatenate(faces))


def ellipsoid(diag: float, centre, subdivisions: int = 5) -> mm.Mesh:
    """An unmarked ellipsoid (10,242 vertices at 5 subdivisions) of box diagonal ``diag``."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(sphere.vertices) * [1.0, 0.7, 0.5]
    v = v / np.linalg.norm(np.ptp(v, axis=0)) * diag + np.asarray(centre, float)
    return mm.Mesh(v, np.asarray(sphere.faces, np.int64))


def extent(mesh: mm.Mesh) -> tuple[np.ndarray, float]:
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    return 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))


@pytest.fixture(scope="module")
def beside(spot_marked) -> mm.Mesh:
    """The marked spot beside an unmarked ellipsoid 1.5 times its size (listed first)."""
    centre, diag = extent(spot_marked)
    return merged(ellipsoid(1.5 * diag, centre + [2.0 * diag, 0.0, 0.0]), spot_marked)


def test_marked_model_beside_a_larger_one_is_found_and_named(spot_marked, beside):
    alone = mm.detect(spot_marked, KEY)
    plain = mm.detect(beside, KEY, search="off")
    found = mm.detect(beside, KEY)
    assert not plain.watermarked  # the larger model drags the frame off the mark
    assert found.watermarked and found.z >= z_threshold(1e-6)
    assert alone.z - 1.0 < found.z <= alone.z
    assert found.frame.startswith("component 2 of 2: 2,930 vertices about (")
    # the name places the part in the file's coordinates: spot's box centre
    where = np.array(found.frame.split("(")[1].rstrip(")").split(","), float)
    np.testing.assert_allclose(where, extent(spot_marked)[0], atol=2e-3)


def test_detect_many_names_the_part_for_every_key(spot_marked, beside):
    batch = mm.detect_many(beside, [KEY, 5, 6], method="vmap")
    assert batch.watermarked.tolist() == [True, False, False]
    assert batch.frame[0].startswith("component 2 of 2")


def test_unmarked_scene_is_not_detected(spot, beside):
    centre, diag = extent(spot)
    scene = merged(ellipsoid(1.5 * diag, centre + [2.0 * diag, 0.0, 0.0]), spot)
    batch = mm.detect_many(scene, range(100, 300))
    assert batch.frames_tested >= 3
    assert not batch.watermarked.any()
    # every candidate's p is exact and the combination a bound: few small p under the null
    assert np.mean(batch.p_value <= 0.05) <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 200)


@pytest.mark.parametrize("gap", [1.0, 0.02], ids=["apart", "packed"])
def test_a_model_of_two_components_is_found_as_a_group(spot, gap):
    centre, diag = extent(spot)
    # a small ball on spot's back: one model, two components, marked as one
    ball = ellipsoid(0.25 * diag, centre + [0.0, 0.25 * diag, 0.0], subdivisions=3)
    model = mm.embed(merged(spot, ball), KEY)
    lo, hi = model.vertices.min(axis=0), model.vertices.max(axis=0)
    other = ellipsoid(1.5 * diag, [0.0, 0.0, 0.0])
    width = np.ptp(other.vertices[:, 0])
    # the larger model's box ``gap`` x spot's diagonal beside the model's box (0.02: the
    # near groups join the two models, the overlapping ones keep spot and its ball)
    other = other._replace(
        vertices=other.vertices + [hi[0] + gap * diag + width / 2, 0.5 * (lo[1] + hi[1]), 0.0]
    )
    scene = merged(other, model)
    found = mm.detect(scene, KEY)
    assert found.watermarked
    assert found.frame.startswith("group of 2 components (2, 3): 3,572 vertices")
    assert found.z > mm.detect(model, KEY).z - 1.0


def test_component_groups_link_boxes_closer_than_the_gap():
    lo = np.array([[0.0, 0, 0], [1.05, 0, 0], [5.0, 0, 0], [5.5, 0.5, 0.5], [9.0, 0, 0]])
    hi = lo + 1.0  # unit boxes: diagonal sqrt(3)
    gap = GROUP_GAP * np.sqrt(3.0)
    assert 0.05 < gap  # 0 and 1 are 0.05 apart: linked; 3 overlaps 2
    groups = component_groups(lo, hi)
    assert groups[0] == groups[1] and groups[2] == groups[3]
    assert len({groups[0], groups[2], groups[4]}) == 3
    far = lo.copy()
    far[1, 0] = 1.0 + 1.01 * gap
    assert component_groups(far, far + 1.0)[0] != component_groups(far, far + 1.0)[1]
    overlapping = component_groups(lo, hi, 0.0)  # boxes that overlap (or touch) only
    assert overlapping[0] != overlapping[1] and overlapping[2] == overlapping[3]


def test_small_parts_are_left_out_and_the_parts_are_capped(spot):
    centre, diag = extent(spot)
    small = [ellipsoid(0.3 * diag, centre + [2.0 * diag * (k + 1), 0, 0], 2) for k in range(3)]
    assert small[0].n_vertices < MIN_PART_VERTICES
    names = [c.name for c in robust_candidates(*_inputs(merged(spot, *small)))]
    assert names[0] == "plain" and not any(n.startswith("component") for n in names)
    many = [
        ellipsoid(diag, centre + [2.0 * diag * (k + 1), 0, 0], 4)
        for k in range(MAX_PART_CANDIDATES + 6)
    ]
    names = [c.name for c in robust_candidates(*_inputs(merged(spot, *many)))]
    parts = [n for n in names if n.startswith(("component", "group"))]
    assert len(parts) == MAX_PART_CANDIDATES
    assert parts[0].startswith("component 1 of ")  # the largest first


def test_the_weights_keep_the_combined_bound_exact(beside):
    cands = robust_analyses(beside)
    assert len(cands.names) == len(cands.analyses) >= 3
    assert cands.weights.sum() <= 1.0 + 1e-12 and np.all(cands.weights > 0)
    assert cands.weights[0] == pytest.approx(0.5)  # the plain frame keeps half


def _inputs(mesh: mm.Mesh):
    return mesh.vertices, distinct_faces(mesh.faces)
