"""Tests of meshmark_jax.metrics against known answers and brute-force references."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax import Mesh, load_mesh, make_mesh
from meshmark_jax.core.errors import MeshGeometryError
from meshmark_jax.metrics.distortion import (
    bbox_diagonal,
    hausdorff,
    max_displacement,
    mrms,
    rms_one_sided,
    sample_surface,
    vertex_snr_db,
)
from meshmark_jax.metrics.proximity import point_triangle_distance
from meshmark_jax.metrics.report import distortion_report

SPOT = Path(__file__).resolve().parents[1] / "meshmark_jax" / "data" / "spot.obj"


@pytest.fixture(scope="module")
def spot() -> Mesh:
    return load_mesh(SPOT)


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
    b = Mesh(
        np.concatenate([a.vertices, a.vertices + [0.0, 0.0, 0.5]]),
        np.concatenate([a.faces, a.faces + n]),
    )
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


def _brute_distance(points: np.ndarray, mesh: Mesh) -> np.ndarray:
    """Distances to the closest of all of ``mesh``'s triangles, tried one by one in blocks."""
    corners = mesh.vertices[mesh.faces][None]
    return np.concatenate(
        [
            point_triangle_distance(
                block[:, None], corners[:, :, 0], corners[:, :, 1], corners[:, :, 2]
            ).min(axis=1)
            for block in np.array_split(points, max(1, points.shape[0] // 256))
        ]
    )


def test_two_scale_scene_report_matches_a_brute_force_metro():
    """Issue 25's scene, smaller (the anchor grid's cliff: a part far smaller than another):
    the report is Metro's, every sample measured against every triangle."""
    big = trimesh.creation.icosphere(subdivisions=3, radius=100.0)
    tiny = trimesh.creation.icosphere(subdivisions=2, radius=0.5)
    tiny.apply_translation((300.0, 0.0, 0.0))
    vertices = np.concatenate([big.vertices, tiny.vertices])
    scene = make_mesh(vertices, np.concatenate([big.faces, tiny.faces + len(big.vertices)]))
    rng = np.random.default_rng(21)
    moved = Mesh(vertices * (1 + rng.uniform(-2e-3, 2e-3, (len(vertices), 1))), scene.faces)
    report = distortion_report(scene, moved, n_samples=1500, seed=3)
    assert report["method"] == "metro" and report["exact"]
    a_to_b = _brute_distance(sample_surface(scene, 1500, 3), moved)
    b_to_a = _brute_distance(sample_surface(moved, 1500, 3), scene)
    assert report["rms_a_to_b"] == pytest.approx(np.sqrt(np.mean(a_to_b**2)), rel=1e-9)
    assert report["rms_b_to_a"] == pytest.approx(np.sqrt(np.mean(b_to_a**2)), rel=1e-9)
    assert report["hausdorff"] == pytest.approx(max(a_to_b.max(), b_to_a.max()), rel=1e-9)
    assert report["vertex_samples"] == len(vertices)


def test_report_within_a_spent_budget(spot):
    """``max_seconds=0``: each side measures its first chunk (64 random samples) only; the
    same faces then fall back to the first-order figures, other faces keep the subset."""
    rng = np.random.default_rng(22)
    moved = Mesh(spot.vertices + rng.normal(0, 2e-4, spot.vertices.shape), spot.faces)
    exact = distortion_report(spot, moved, n_samples=4000, max_seconds=None)
    spent = distortion_report(spot, moved, n_samples=4000, max_seconds=0)
    first_order = distortion_report(spot, moved, n_samples=4000, first_order_above=0)
    assert exact["method"] == "metro" and spent["method"] == "first-order"
    for name in ("rms_a_to_b", "rms_b_to_a", "hausdorff"):
        assert spent[name] == first_order[name], name
    shuffled = Mesh(moved.vertices, moved.faces[rng.permutation(spot.n_faces)])  # same surface
    whole = distortion_report(spot, shuffled, n_samples=4000, max_seconds=1e6)
    assert whole["method"] == "metro"  # other area samples (face order), the same figures
    assert whole["mrms"] == pytest.approx(exact["mrms"], rel=0.05)
    cut = distortion_report(spot, shuffled, n_samples=4000, max_seconds=0)
    assert cut["method"] == "metro-sampled" and not cut["exact"]
    assert 0 < cut["vertex_samples"] < 64  # vertices among the 64 random samples
    assert cut["mrms"] == pytest.approx(whole["mrms"], rel=0.15)
    assert cut["mrms"] != whole["mrms"]
    assert cut["hausdorff"] <= whole["hausdorff"]  # a maximum over a subset
