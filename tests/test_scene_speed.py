"""The scene detector's speed-ups give the numbers of the slower code they replace (session 8):
the sliced operator of a part (``part_analysis.slice_operator``), the longest edges
(``candidates.longest_edges``), and parts under ``MIN_PART_VERTICES`` left untested."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.core.analysis import connectivity, distinct_faces, neighbourhood_operator
from meshmark_jax.core.frame import normalise
from meshmark_jax.core.mesh import Mesh
from meshmark_jax.core.operator import build_neighbourhood, neighbour_mean
from meshmark_jax.detection import part_analysis
from meshmark_jax.detection.candidates import (
    MIN_PART_VERTICES,
    longest_edges,
    robust_analyses,
    robust_candidates,
)


def _ball(subdivisions: int, centre, radius: float) -> Mesh:
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(sphere.vertices) * radius * [1.0, 0.8, 0.6] + np.asarray(centre, float)
    return Mesh(v, np.asarray(sphere.faces, np.int64))


def _merged(*meshes: Mesh) -> Mesh:
    v, f, off = [], [], 0
    for m in meshes:
        v.append(m.vertices)
        f.append(np.asarray(m.faces) + off)
        off += m.n_vertices
    return Mesh(np.concatenate(v), np.concatenate(f))


@pytest.fixture(scope="module")
def scene(spot):
    lo, hi = spot.vertices.min(axis=0), spot.vertices.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    ball = _ball(4, hi + [0.8 * diag, 0.0, 0.0], 0.6 * diag)  # 2,562 vertices
    return _merged(ball, spot)


@pytest.mark.parametrize("operator", ["umbrella", "area"])
def test_sliced_operator_is_the_sub_meshs_own(scene, spot, operator):
    params = mm.Params(operator=operator)
    conn = connectivity(scene, params)
    op = neighbourhood_operator(scene, params, conn)
    inside = np.zeros(scene.n_vertices, bool)
    inside[scene.n_vertices - spot.n_vertices :] = True  # spot: the second component
    local = np.cumsum(inside) - 1
    sliced = part_analysis.slice_operator(op, inside, local)
    v32, _ = normalise(spot.vertices)
    own = build_neighbourhood(Mesh(v32.astype(np.float64), spot.faces), operator)
    np.testing.assert_array_equal(np.asarray(sliced.valid), np.asarray(own.valid))
    x = np.random.default_rng(3).normal(size=spot.n_vertices).astype(np.float32)
    np.testing.assert_allclose(
        np.asarray(neighbour_mean(sliced, x)), np.asarray(neighbour_mean(own, x)), atol=1e-5
    )


def test_parts_with_the_scene_operator_match_a_fresh_build(scene, monkeypatch):
    """The sliced path (default) and ``analyse`` on the sub-mesh (``op=None``) agree."""
    params = mm.Params()
    fast = robust_analyses(scene, params)
    real = part_analysis.submesh_analysis

    def fresh(mesh, faces, cand, params, norm, op=None):
        return real(mesh, faces, cand, params, norm, None)

    monkeypatch.setattr("meshmark_jax.detection.candidates.submesh_analysis", fresh)
    slow = robust_analyses(scene, params)
    assert fast.names == slow.names and any(n.startswith("component") for n in fast.names)
    for a, b in zip(fast.analyses, slow.analyses, strict=True):
        assert a.theta.shape == b.theta.shape
        np.testing.assert_allclose(np.asarray(a.theta), np.asarray(b.theta), atol=1e-5)
        np.testing.assert_allclose(np.asarray(a.d), np.asarray(b.d), atol=1e-6)
        np.testing.assert_array_equal(np.asarray(a.valid), np.asarray(b.valid))


def test_longest_edges_match_the_norm_of_the_corners():
    rng = np.random.default_rng(5)
    v = rng.normal(size=(500, 3)) * [1.0, 3.0, 0.2]
    f = rng.integers(0, 500, size=(2000, 3))
    corners = v[f]
    expect = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
    np.testing.assert_array_equal(longest_edges(v, f), expect)


def test_a_part_too_small_to_carry_a_mark_is_not_tested(spot):
    """A 642-vertex ball beside spot is no part (under 1,000 a default mark reaches z 3.9 at
    most); a 2,562-vertex one is, and its name gives its size."""
    lo, hi = spot.vertices.min(axis=0), spot.vertices.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    for subdivisions, expect_part in ((3, False), (4, True)):
        ball = _ball(subdivisions, hi + [0.8 * diag, 0.0, 0.0], 0.3 * diag)
        assert (ball.n_vertices >= MIN_PART_VERTICES) == expect_part
        mesh = _merged(spot, ball)
        names = [c.name for c in robust_candidates(mesh.vertices, distinct_faces(mesh.faces))]
        parts = [n for n in names if n.startswith("component")]
        assert bool(parts) == expect_part, names
        if expect_part:
            assert any(f"{ball.n_vertices:,} vertices" in n for n in parts)
