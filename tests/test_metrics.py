"""Tests of meshmark_jax.metrics against known answers and brute-force references."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax import Mesh, load_mesh, make_mesh
from meshmark_jax.errors import MeshGeometryError
from meshmark_jax.metrics import (
    bbox_diagonal,
    distortion_report,
    hausdorff,
    max_displacement,
    mrms,
    point_to_mesh_distance,
    point_triangle_distance,
    rms_one_sided,
    sample_surface,
    vertex_snr_db,
)
from meshmark_jax.proximity import _build_anchor_index, _query_block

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
    # A file with shuffled face lines: a third of the faces span the model. The anchor index
    # must keep a small coverage radius (not one near the model's size) and stay exact.
    rng = np.random.default_rng(5)
    faces = spot.faces.copy()
    rows = rng.choice(len(faces), len(faces) // 3, replace=False)
    faces[rows, 0] = rng.integers(0, spot.n_vertices, rows.size)
    mesh = make_mesh(spot.vertices, faces)
    index = _build_anchor_index(mesh)
    assert index.coverage <= bbox_diagonal(mesh) / 256 * 1.5**6  # a few growth steps at most
    points = spot.vertices[rng.choice(spot.n_vertices, 300, replace=False)]
    points = points + rng.normal(0.0, 0.01, points.shape)
    brute = brute_distance(points, mesh)
    np.testing.assert_allclose(point_to_mesh_distance(points, mesh), brute, atol=1e-12)


def _grid_plane(n=12, size=1.0):
    xs = np.linspace(0.0, size, n)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return make_mesh(vertices, faces)


def test_translated_plane_has_mrms_and_hausdorff_h():
    plane = _grid_plane()
    h = 0.0123
    moved = Mesh(plane.vertices + [0.0, 0.0, h], plane.faces)
    diag = math.sqrt(2.0)
    assert bbox_diagonal(plane) == pytest.approx(diag)
    assert mrms(plane, moved, n_samples=2000) == pytest.approx(100 * h / diag, rel=1e-9)
    assert hausdorff(plane, moved, n_samples=2000) == pytest.approx(100 * h / diag, rel=1e-9)
    assert hausdorff(plane, moved, n_samples=2000, relative=False) == pytest.approx(h, rel=1e-9)
    assert mrms(plane, moved, n_samples=2000, relative=False) == pytest.approx(h, rel=1e-9)


def test_mrms_is_the_larger_one_sided_rms():
    # b is a plus a copy lifted by 0.5: every point of a lies on b (a -> b is 0), while half
    # of b (by area and by vertices) lies 0.5 from a, so b -> a is near 0.5 sqrt(1/2).
    a = _grid_plane()
    n = a.n_vertices
    b = Mesh(np.concatenate([a.vertices, a.vertices + [0.0, 0.0, 0.5]]),
             np.concatenate([a.faces, a.faces + n]))  # fmt: skip
    ab = rms_one_sided(a, b, n_samples=4000)
    ba = rms_one_sided(b, a, n_samples=4000)
    assert ab < 1e-12 and ba == pytest.approx(0.5 * math.sqrt(0.5), rel=0.05)
    for first, second in ((a, b), (b, a)):
        assert mrms(first, second, n_samples=4000, relative=False) == ba
        assert hausdorff(first, second, n_samples=4000, relative=False) == pytest.approx(0.5)


def test_scaled_sphere_one_sided_distances_are_about_one_percent():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    a = make_mesh(sphere.vertices, sphere.faces)
    b = Mesh(a.vertices * 1.01, a.faces)
    ab = rms_one_sided(a, b, n_samples=5000)
    ba = rms_one_sided(b, a, n_samples=5000)
    # Facets of a lie slightly inside the unit sphere, so distances are 0.01 * |p| <= 0.01.
    assert 0.0098 < ab <= 0.0100 + 1e-12
    assert 0.0098 < ba <= 0.0100 + 1e-12
    # Relative to the diagonal of a (2 * sqrt(3) for the unit sphere's box, near enough).
    assert mrms(a, b, n_samples=5000) == pytest.approx(
        100 * max(ab, ba) / bbox_diagonal(a), rel=1e-2
    )


def test_identical_meshes_have_zero_distance(spot):
    assert mrms(spot, spot, n_samples=3000) < 1e-10
    assert hausdorff(spot, spot, n_samples=3000) < 1e-10


def test_sampling_is_seeded_and_area_uniform():
    plane = _grid_plane()
    s1 = sample_surface(plane, 20000, seed=5, include_vertices=False)
    s2 = sample_surface(plane, 20000, seed=5, include_vertices=False)
    np.testing.assert_array_equal(s1, s2)
    # Uniform on the unit square: each quarter holds about a quarter of the samples.
    frac = np.mean((s1[:, 0] < 0.5) & (s1[:, 1] < 0.5))
    assert abs(frac - 0.25) < 0.01
    assert sample_surface(plane, 10, seed=0).shape == (10 + 144, 3)


def test_vertex_snr_hand_case():
    vertices = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    faces = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    )
    original = make_mesh(vertices, faces)
    moved = Mesh(vertices + [0.1, 0.0, 0.0], faces)
    # signal = 6 (unit vectors about a zero centroid), noise = 6 * 0.01 -> 20 dB.
    assert vertex_snr_db(original, moved) == pytest.approx(20.0, abs=1e-9)
    assert vertex_snr_db(original, original) == math.inf


def test_max_displacement_absolute_and_relative(spot):
    moved_vertices = spot.vertices.copy()
    moved_vertices[7] += [0.0, 0.3, 0.4]
    moved_vertices[9] += [0.1, 0.0, 0.0]
    moved = Mesh(moved_vertices, spot.faces)
    assert max_displacement(spot, moved) == pytest.approx(0.5)
    assert max_displacement(spot, moved, relative=True) == pytest.approx(50.0 / bbox_diagonal(spot))


def test_distortion_report_is_consistent(spot):
    rng = np.random.default_rng(4)
    moved = Mesh(spot.vertices + rng.uniform(-1e-3, 1e-3, spot.vertices.shape), spot.faces)
    report = distortion_report(spot, moved, n_samples=4000)
    diagonal = bbox_diagonal(spot)
    assert report["mrms_pct"] == pytest.approx(100.0 * report["mrms"] / diagonal, rel=1e-12)
    assert report["hausdorff_pct"] == pytest.approx(100.0 * report["hausdorff"] / diagonal)
    assert max(report["rms_a_to_b"], report["rms_b_to_a"]) <= report["hausdorff"]
    assert report["mrms"] == pytest.approx(max(report["rms_a_to_b"], report["rms_b_to_a"]))
    assert report["snr_db"] == pytest.approx(vertex_snr_db(spot, moved))
    assert report["max_displacement"] <= math.sqrt(3) * 1e-3
    # The surface moves by less than the vertices do.
    assert report["hausdorff"] <= report["max_displacement"] + 1e-12
    different = Mesh(spot.vertices[:-1], spot.faces[(spot.faces < spot.n_vertices - 1).all(1)])
    assert math.isnan(distortion_report(spot, different, n_samples=1000)["snr_db"])


def _unit_square_grid():
    """A 9 x 9 grid of the unit square in the plane z = 0: ``(vertices (81, 3), faces)``."""
    g = np.linspace(0.0, 1.0, 9)
    x, y = np.meshgrid(g, g, indexing="ij")
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange(x.size).reshape(9, 9)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return vertices, faces


def test_distortion_report_of_a_known_displacement():
    """A unit square lifted by h: every surface point is exactly h from the other surface,
    so MRMS = Hausdorff = h, and the SNR is the vertex spread over n h^2."""
    vertices, faces = _unit_square_grid()
    square = make_mesh(vertices, faces)
    h = 0.01
    lifted = Mesh(vertices + [0.0, 0.0, h], faces)
    report = distortion_report(square, lifted, n_samples=2000)
    for name in ("mrms", "rms_a_to_b", "rms_b_to_a", "hausdorff", "max_displacement"):
        assert report[name] == pytest.approx(h, rel=1e-9), name
    diagonal = math.sqrt(2.0)
    assert report["bbox_diagonal"] == pytest.approx(diagonal)
    assert report["mrms_pct"] == pytest.approx(100.0 * h / diagonal, rel=1e-9)
    assert report["hausdorff_pct"] == pytest.approx(100.0 * h / diagonal, rel=1e-9)
    spread = np.sum((vertices - vertices.mean(axis=0)) ** 2)
    n = vertices.shape[0]
    assert report["snr_db"] == pytest.approx(10.0 * math.log10(spread / (n * h * h)))


def test_vertex_metrics_reject_different_vertex_counts(spot):
    smaller = Mesh(spot.vertices[:-1], spot.faces[(spot.faces < spot.n_vertices - 1).all(1)])
    with pytest.raises(MeshGeometryError, match="same vertices"):
        vertex_snr_db(spot, smaller)
    with pytest.raises(MeshGeometryError, match="same vertices"):
        max_displacement(spot, smaller)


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


def _time_limit(seconds: float):
    """Raise TimeoutError in the main thread after ``seconds`` (a hang becomes a failure)."""
    import contextlib
    import signal

    @contextlib.contextmanager
    def guard():
        def on_alarm(signum, frame):
            raise TimeoutError(f"did not finish within {seconds} s")

        old = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, seconds)
        try:
            yield
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)

    return guard()


def test_anchor_index_ends_when_faces_exceed_the_budget(spot):
    # More faces than anchors allowed (a 4M-face mesh against the 2M budget did this): the
    # coverage must stop growing once every face has one anchor, and stay exact.
    with _time_limit(30):
        index = _build_anchor_index(spot, budget=spot.n_faces // 4)
    assert math.isfinite(index.coverage)
    assert index.triangle_of_anchor.size == spot.n_faces  # one anchor (its ball's centre) each
    corners = spot.vertices[spot.faces]
    radius = np.linalg.norm(corners - corners.mean(axis=1, keepdims=True), axis=2).max(axis=1)
    assert index.coverage <= radius.max() + 1e-12
    rng = np.random.default_rng(3)
    points = spot.vertices[rng.choice(spot.n_vertices, 200, replace=False)]
    points = points + rng.normal(0.0, 0.02, points.shape)
    brute = brute_distance(points, spot)
    np.testing.assert_allclose(_query_block(index, points), brute, atol=1e-12)


def test_distortion_report_samples_vertices_beyond_max_vertices(spot):
    rng = np.random.default_rng(6)
    moved = Mesh(spot.vertices + rng.normal(0, 2e-4, spot.vertices.shape), spot.faces)
    exact = distortion_report(spot, moved, n_samples=2000)
    assert exact["exact"] and exact["vertex_samples"] == spot.n_vertices
    assert isinstance(exact["n_samples"], int)
    sampled = distortion_report(spot, moved, n_samples=2000, max_vertices=600)
    assert not sampled["exact"] and sampled["vertex_samples"] == 600
    # The same area samples and a subset of the vertices: the maximum cannot grow.
    assert sampled["hausdorff"] <= exact["hausdorff"]
    # 600 of 2,930 vertices, weighted: the MRMS estimate is within a few per cent.
    assert sampled["mrms"] == pytest.approx(exact["mrms"], rel=0.05)
    assert sampled["mrms"] != exact["mrms"]
    assert sampled["snr_db"] == exact["snr_db"]


def test_first_order_report_against_the_exact_one(spot):
    """Beyond ``first_order_above`` vertices the report estimates the RMS figures from the
    displacements: exact for a rigid lift (every point h from the other surface), within a
    few per cent of Metro's figure on a real embedding, and Hausdorff by its upper bound."""
    vertices, faces = _unit_square_grid()
    lifted = Mesh(vertices + [0.0, 0.0, 0.01], faces)
    fo = distortion_report(make_mesh(vertices, faces), lifted, n_samples=2000, first_order_above=0)
    assert fo["method"] == "first-order" and not fo["exact"]
    assert fo["rms_a_to_b"] == pytest.approx(0.01, rel=1e-9)
    assert fo["rms_b_to_a"] == pytest.approx(0.01, rel=1e-9)
    spot_marked = mm.embed(spot, 7, check=False)
    exact = distortion_report(spot, spot_marked, max_vertices=None)
    assert exact["method"] == "metro"
    assert distortion_report(spot, spot_marked, n_samples=2000)["method"] == "metro"  # default
    fo = distortion_report(spot, spot_marked, first_order_above=0)
    assert fo["mrms"] == pytest.approx(exact["mrms"], rel=0.05)
    # with few area samples the vertices dominate Metro's figure, and the estimate's
    few = distortion_report(spot, spot_marked, 200, max_vertices=None)
    fo_few = distortion_report(spot, spot_marked, 200, first_order_above=0)
    assert fo_few["mrms"] == pytest.approx(few["mrms"], rel=0.08)
    assert fo["hausdorff"] == fo["max_displacement"] >= exact["hausdorff"]
    assert fo["snr_db"] == exact["snr_db"]
