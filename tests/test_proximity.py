"""Tests of meshmark_jax.proximity against brute-force and hand-worked references."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from meshmark_jax import Mesh, load_mesh, make_mesh
from meshmark_jax.core.errors import MeshGeometryError
from meshmark_jax.metrics.distortion import bbox_diagonal, sample_surface
from meshmark_jax.metrics.proximity import (
    _FIRST_CHUNK,
    build_surface_index,
    distances_within,
    point_to_mesh_distance,
    point_triangle_distance,
    surface_distance,
)

SPOT = Path(__file__).resolve().parents[1] / "meshmark_jax" / "data" / "spot.obj"
SHARED_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"


@pytest.fixture(scope="module")
def spot() -> Mesh:
    return load_mesh(SPOT)


def _reference_distance(p, a, b, c):
    """Plain reference: plane projection if inside, else the nearest of the three edges."""

    def segment(p, x, y):
        t = np.clip(np.dot(p - x, y - x) / np.dot(y - x, y - x), 0.0, 1.0)
        return np.linalg.norm(p - (x + t * (y - x))), x + t * (y - x)

    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    q = p - np.dot(p - a, n) * n
    # Barycentric coordinates of q by areas.
    total = np.dot(np.cross(b - a, c - a), n)
    u = np.dot(np.cross(c - b, q - b), n) / total
    v = np.dot(np.cross(a - c, q - c), n) / total
    w = 1.0 - u - v
    if u >= 0 and v >= 0 and w >= 0:
        return np.linalg.norm(p - q), q
    return min((segment(p, a, b), segment(p, b, c), segment(p, c, a)), key=lambda r: r[0])


def _region(q, a, b, c, tol=1e-9):
    """Voronoi region of the closest point q: 'a', 'b', 'c', 'ab', 'bc', 'ca' or 'face'."""
    scale = max(np.linalg.norm(b - a), np.linalg.norm(c - a))
    for name, x in (("a", a), ("b", b), ("c", c)):
        if np.linalg.norm(q - x) < tol * scale:
            return name
    for name, x, y in (("ab", a, b), ("bc", b, c), ("ca", c, a)):
        d = y - x
        t = np.dot(q - x, d) / np.dot(d, d)
        if np.linalg.norm(q - (x + t * d)) < tol * scale:
            return name
    return "face"


def test_point_triangle_distance_matches_reference_in_every_region():
    rng = np.random.default_rng(0)
    n = 3000
    a, b, c = (rng.normal(size=(n, 3)) for _ in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    bary = rng.uniform(-1.0, 2.0, size=(n, 3))
    bary /= bary.sum(axis=1, keepdims=True) + (np.abs(bary.sum(axis=1, keepdims=True)) < 0.1)
    p = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c + rng.normal(size=(n, 1)) * normal
    got = point_triangle_distance(p, a, b, c)
    regions = {}
    expected = np.empty(n)
    for i in range(n):
        expected[i], q = _reference_distance(p[i], a[i], b[i], c[i])
        name = _region(q, a[i], b[i], c[i])
        regions[name] = regions.get(name, 0) + 1
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    assert set(regions) == {"a", "b", "c", "ab", "bc", "ca", "face"}
    assert min(regions.values()) >= 20


def test_point_triangle_distance_hand_cases():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    points = np.array(
        [[0.25, 0.25, 2.0], [-1.0, -1.0, 0.0], [2.0, 0.0, 0.0], [0.5, -3.0, 4.0], [1.0, 1.0, 0.0]]
    )
    expected = [2.0, math.sqrt(2.0), 1.0, 5.0, math.sqrt(0.5)]
    np.testing.assert_allclose(point_triangle_distance(points, a, b, c), expected, rtol=1e-12)


def test_degenerate_triangle_is_its_edges():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([2.0, 0, 0])
    points = np.array([[1.5, 1.0, 0.0], [-1.0, 0.0, 0.0], [3.0, 0.0, 3.0]])
    got = point_triangle_distance(points, a, b, c)
    np.testing.assert_allclose(got, [1.0, 1.0, math.sqrt(10.0)], rtol=1e-12)


def brute_distance(points: np.ndarray, mesh: Mesh) -> np.ndarray:
    """``(m,)`` distances to the closest of all of ``mesh``'s triangles, tried one by one."""
    corners = mesh.vertices[mesh.faces]
    return point_triangle_distance(
        points[:, None], corners[None, :, 0], corners[None, :, 1], corners[None, :, 2]
    ).min(axis=1)


def test_point_to_mesh_distance_matches_brute_force(spot):
    rng = np.random.default_rng(1)
    lo, hi = spot.vertices.min(axis=0), spot.vertices.max(axis=0)
    near = sample_surface(spot, 150, seed=3, include_vertices=False)
    near += rng.normal(scale=0.01 * np.linalg.norm(hi - lo), size=near.shape)
    far = rng.uniform(lo - (hi - lo), hi + (hi - lo), size=(100, 3))
    points = np.concatenate([near, far])
    brute = brute_distance(points, spot)
    np.testing.assert_allclose(point_to_mesh_distance(points, spot), brute, rtol=0, atol=1e-12)


def test_point_to_mesh_distance_with_a_few_huge_triangles():
    # A fine grid plus one huge triangle: the anchors of the big one must be found.
    grid = trimesh.creation.box(extents=(1.0, 1.0, 1.0)).subdivide().subdivide().subdivide()
    big_v = np.array([[-50.0, -50.0, 5.0], [50.0, -50.0, 5.0], [0.0, 50.0, 5.0]])
    vertices = np.concatenate([grid.vertices, big_v])
    n = len(grid.vertices)
    faces = np.concatenate([grid.faces, [[n, n + 1, n + 2]]])
    mesh = make_mesh(vertices, faces)
    rng = np.random.default_rng(2)
    points = rng.uniform(-30, 30, size=(400, 3))
    brute = brute_distance(points, mesh)
    np.testing.assert_allclose(point_to_mesh_distance(points, mesh), brute, atol=1e-12)


def test_point_to_mesh_distance_on_a_soup_of_long_triangles(spot):
    # A file with shuffled face lines: a third of the faces span the model (their boxes
    # overlap everywhere, the worst case of a bounding-volume tree); still exact.
    rng = np.random.default_rng(5)
    faces = spot.faces.copy()
    rows = rng.choice(len(faces), len(faces) // 3, replace=False)
    faces[rows, 0] = rng.integers(0, spot.n_vertices, rows.size)
    mesh = make_mesh(spot.vertices, faces)
    points = spot.vertices[rng.choice(spot.n_vertices, 300, replace=False)]
    points = points + rng.normal(0.0, 0.01, points.shape)
    brute = brute_distance(points, mesh)
    np.testing.assert_allclose(point_to_mesh_distance(points, mesh), brute, atol=1e-12)


def test_bad_points_are_rejected(spot):
    with pytest.raises(MeshGeometryError, match=r"\(m, 3\)"):
        point_to_mesh_distance(np.zeros((4, 2)), spot)
    with pytest.raises(MeshGeometryError, match="NaN"):
        point_to_mesh_distance(np.full((2, 3), np.nan), spot)


@pytest.mark.skipif(not (SHARED_MESHES / "fish.off").exists(), reason="shared meshes absent")
def test_fish_distances_agree_with_trimesh():
    fish = load_mesh(SHARED_MESHES / "fish.off")
    rng = np.random.default_rng(6)
    points = sample_surface(fish, 1500, seed=1, include_vertices=False)
    points += rng.normal(scale=0.01 * bbox_diagonal(fish), size=points.shape)
    tm = trimesh.Trimesh(fish.vertices, fish.faces, process=False)
    _, expected, _ = trimesh.proximity.closest_point(tm, points)
    np.testing.assert_allclose(point_to_mesh_distance(points, fish), expected, atol=1e-7)


def two_scale_scene(big=3, small=2, scale=100.0, tiny=0.5, offset=300.0) -> Mesh:
    """Issue 25's scene, smaller: a sphere of radius ``scale`` and one of radius ``tiny``
    ``offset`` away, merged into one mesh (the anchor grid's cliff: the tiny sphere lies
    inside one coverage radius of the big one's triangles)."""
    a = trimesh.creation.icosphere(subdivisions=big, radius=scale)
    b = trimesh.creation.icosphere(subdivisions=small, radius=tiny)
    b.apply_translation((offset, 0.0, 0.0))
    n = len(a.vertices)
    return make_mesh(
        np.concatenate([a.vertices, b.vertices]), np.concatenate([a.faces, b.faces + n])
    )


def test_two_scale_scene_matches_brute_force():
    scene = two_scale_scene()
    rng = np.random.default_rng(11)
    n_big = 642  # icosphere(3)'s vertices; the rest are the tiny sphere's
    tiny_part = scene.vertices[n_big:] + rng.normal(0.0, 1e-3, (scene.n_vertices - n_big, 3))
    big_part = scene.vertices[:300] + rng.normal(0.0, 0.5, (300, 3))
    between = rng.uniform([-150, -150, -150], [320, 150, 150], (300, 3))
    centres = np.array([[0.0, 0.0, 0.0], [300.0, 0.0, 0.0], [300.0, 0.0, 1e-3]])
    points = np.concatenate([tiny_part, big_part, between, centres])
    got = point_to_mesh_distance(points, scene)
    np.testing.assert_allclose(got, brute_distance(points, scene), rtol=1e-12, atol=1e-12)
    # the hand-worked ones: both centres lie a circumradius-to-facet distance inside
    assert 0.95 * 100.0 < got[-3] <= 100.0 and 0.95 * 0.5 < got[-2] <= 0.5


def test_unreferenced_vertices_are_not_surface(spot):
    far = np.array([[50.0, 50.0, 50.0]])
    with_stray = Mesh(np.concatenate([spot.vertices, far]), spot.faces)
    d = point_to_mesh_distance(far, with_stray)
    assert d[0] == pytest.approx(brute_distance(far, spot)[0], rel=1e-12) and d[0] > 10


def test_surface_index_is_reused_and_scale_invariant(spot):
    rng = np.random.default_rng(12)
    points = spot.vertices[rng.choice(spot.n_vertices, 400, replace=False)]
    points = points + rng.normal(0.0, 0.02, points.shape)
    index = build_surface_index(spot)
    first = surface_distance(index, points)
    np.testing.assert_array_equal(surface_distance(index, points), first)
    for factor in (1e-6, 1e6):
        scaled = surface_distance(
            build_surface_index(Mesh(spot.vertices * factor, spot.faces)), points * factor
        )
        np.testing.assert_allclose(scaled / factor, first, rtol=1e-9, atol=1e-15)
    assert surface_distance(index, np.empty((0, 3))).shape == (0,)


class StepClock:
    """A clock that moves ``step`` seconds at every reading: chunk timings become exact."""

    def __init__(self, step: float = 1.0):
        self.readings = itertools.count(0.0, step)

    def __call__(self) -> float:
        return next(self.readings)


def test_distances_within_stops_at_the_deadline(spot):
    points = sample_surface(spot, 20_000, seed=2, include_vertices=False)
    points = points + np.random.default_rng(13).normal(0.0, 0.01, points.shape)
    index = build_surface_index(spot)
    full = surface_distance(index, points)
    assert distances_within(index, points).size == points.shape[0]  # no deadline: all
    lengths = []
    for deadline in (-1.0, 2.5, 4.5, 8.0, 1e9):
        got = distances_within(index, points, deadline=deadline, clock=StepClock())
        np.testing.assert_array_equal(got, full[: got.size])  # a prefix, in order
        lengths.append(got.size)
    assert lengths[0] == _FIRST_CHUNK  # past the deadline already: the first chunk only
    assert lengths == sorted(lengths) and len(set(lengths)) == 5
    assert lengths[1] < points.shape[0] // 4 and lengths[-1] == points.shape[0]


def test_distances_within_short_inputs_ignore_the_deadline(spot):
    index = build_surface_index(spot)
    points = spot.vertices[:_FIRST_CHUNK]
    got = distances_within(index, points, deadline=-1.0, clock=StepClock())
    assert got.size == _FIRST_CHUNK
    np.testing.assert_allclose(distances_within(index, points), 0.0, atol=1e-12)
