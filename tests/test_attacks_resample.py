"""Tests of meshmark_jax.attacks.resample: each re-sampling keeps the surface, its resolution
parameter sets the vertex count, and the input is never touched."""

from __future__ import annotations

import builtins
import math
from pathlib import Path

import numpy as np
import pytest

from meshmark_jax import Mesh, load_mesh, make_mesh
from meshmark_jax import attacks as A
from meshmark_jax.attacks import resample
from meshmark_jax.core.errors import MeshmarkError, MissingExtraError
from meshmark_jax.metrics.proximity import point_to_mesh_distance

SPOT = Path(__file__).resolve().parents[1] / "meshmark_jax" / "data" / "spot.obj"


@pytest.fixture(scope="module")
def spot() -> Mesh:
    return load_mesh(SPOT)


def _hausdorff(a: Mesh, b: Mesh) -> float:
    """Symmetric Hausdorff on the vertices and 4000 area samples of each side (exact
    point-to-surface distances)."""
    pa, _ = resample._surface_samples(a, 4000, 1)
    pb, _ = resample._surface_samples(b, 4000, 2)
    ab = point_to_mesh_distance(np.concatenate([a.vertices, pa]), b).max()
    ba = point_to_mesh_distance(np.concatenate([b.vertices, pb]), a).max()
    return float(max(ab, ba))


def _untouched(mesh: Mesh, attack) -> Mesh:
    v, f = mesh.vertices.copy(), mesh.faces.copy()
    out = attack(mesh)
    np.testing.assert_array_equal(mesh.vertices, v)
    np.testing.assert_array_equal(mesh.faces, f)
    assert out.vertices is not mesh.vertices
    return out


def test_mean_edge_length_of_a_unit_square():
    square = make_mesh([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    assert resample.mean_edge_length(square) == pytest.approx((4 + math.sqrt(2)) / 5)


def test_exported_from_attacks():
    for name in ("remesh_isotropic", "rescan", "sdf_extract"):
        assert getattr(A, name) is getattr(resample, name)
        assert name in A.__all__


def test_missing_gpytoolbox_names_the_extra(spot, monkeypatch):
    real_import = builtins.__import__

    def no_gpytoolbox(name, *args, **kwargs):
        if name == "gpytoolbox" or name.startswith("gpytoolbox."):
            raise ImportError("no gpytoolbox")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_gpytoolbox)
    for attack in (resample.remesh_isotropic, resample.rescan, resample.sdf_extract):
        with pytest.raises(MissingExtraError, match=r"meshmark-jax\[resample\]"):
            attack(spot)


@pytest.mark.parametrize(
    "call",
    [
        lambda m: resample.remesh_isotropic(m, scale=0.0),
        lambda m: resample.remesh_isotropic(m, iterations=0),
        lambda m: resample.remesh_isotropic(m, edge_length=-1.0),
        lambda m: resample.rescan(m, n_samples=10),
        lambda m: resample.rescan(m, depth=2),
        lambda m: resample.rescan(m, normals="guessed"),
        lambda m: resample.sdf_extract(m, resolution=4),
        lambda m: resample.sdf_extract(m, resolution=64.5),
    ],
)
def test_bad_settings_are_refused(spot, call):
    with pytest.raises(MeshmarkError):
        call(spot)


def test_remesh_isotropic_keeps_the_surface_and_sets_the_density(spot):
    pytest.importorskip("gpytoolbox")
    h = resample.mean_edge_length(spot)
    same = _untouched(spot, resample.remesh_isotropic)
    coarse = resample.remesh_isotropic(spot, scale=2.0)
    assert 0.7 * spot.n_vertices < same.n_vertices < 1.3 * spot.n_vertices
    # Twice the edge length: about a quarter of the vertices.
    assert 0.15 < coarse.n_vertices / same.n_vertices < 0.4
    assert resample.mean_edge_length(same) == pytest.approx(h, rel=0.25)
    assert resample.mean_edge_length(coarse) == pytest.approx(2 * h, rel=0.25)
    # Vertices are projected onto the input: the surface moves by a fraction of an edge.
    assert point_to_mesh_distance(same.vertices, spot).max() < 1e-6 * h
    assert _hausdorff(spot, same) < 1.0 * h
    assert _hausdorff(spot, coarse) < 1.5 * (2 * h)


def test_rescan_keeps_the_surface_and_depth_sets_the_density(spot):
    pytest.importorskip("gpytoolbox")
    h = resample.mean_edge_length(spot)
    fine = _untouched(spot, lambda m: resample.rescan(m, depth=8))
    coarse = resample.rescan(spot, depth=7)
    # One octree level more: cells of half the size, about four times the vertices.
    assert 2.5 < fine.n_vertices / coarse.n_vertices < 6.0
    assert _hausdorff(spot, fine) < 0.5 * h
    assert _hausdorff(spot, coarse) < 1.0 * h
    # Seeded: the same call gives the same mesh; another seed another sampling.
    again = resample.rescan(spot, depth=7)
    np.testing.assert_array_equal(again.vertices, coarse.vertices)
    other = resample.rescan(spot, depth=7, seed=1)
    assert other.n_vertices != coarse.n_vertices or not np.array_equal(
        other.vertices, coarse.vertices
    )


def test_rescan_with_estimated_normals(spot):
    pytest.importorskip("gpytoolbox")
    out = resample.rescan(spot, depth=7, normals="estimated")
    assert _hausdorff(spot, out) < 1.0 * resample.mean_edge_length(spot)


def test_estimated_normals_of_a_plane_are_its_normal():
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.random((200, 2)), np.zeros(200)])
    oriented = np.tile([0.0, 0.0, -1.0], (200, 1))
    normals = resample._estimated_normals(points, oriented, 8)
    np.testing.assert_allclose(normals, oriented, atol=1e-9)


def test_surface_samples_are_area_uniform():
    # Two triangles of areas 1/2 and 1 sharing the edge x + y = 1: a third of the samples
    # on the first.
    mesh = make_mesh([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 0]], [[0, 1, 2], [1, 3, 2]])
    points, normals = resample._surface_samples(mesh, 30000, 0)
    first = points[:, 0] + points[:, 1] < 1.0
    assert abs(first.mean() - 1.0 / 3.0) < 0.015  # 5 binomial sd
    assert np.all(points[:, 2] == 0) and np.all(points[:, :2] >= 0)
    np.testing.assert_allclose(np.abs(normals[:, 2]), 1.0)


def test_sdf_extract_keeps_the_surface_and_resolution_sets_the_density(spot):
    pytest.importorskip("gpytoolbox")
    pytest.importorskip("skimage")
    extent = float(np.ptp(spot.vertices, axis=0).max())
    fine = _untouched(spot, lambda m: resample.sdf_extract(m, 64))
    coarse = resample.sdf_extract(spot, 32)
    assert 3.0 < fine.n_vertices / coarse.n_vertices < 5.0  # ~ resolution^2
    # Marching cubes puts vertices on the grid's edges: within a cell of the surface.
    assert _hausdorff(spot, fine) < 1.0 * extent / 64
    assert _hausdorff(spot, coarse) < 1.0 * extent / 32


def test_narrow_band_equals_the_full_grid(spot):
    gpy = pytest.importorskip("gpytoolbox")
    distance = resample._SignedDistance(spot, gpy)
    step, levels = 0.05, 2
    cells = np.array([10, 9, 11])
    origin = spot.vertices.min(axis=0) - 3 * step
    band = resample._narrow_band_grid(distance, origin, cells, levels, step)
    axes = [origin[d] + step * np.arange(cells[d] * 2**levels + 1) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    full = distance(grid.reshape(-1, 3)).reshape(grid.shape[:3])
    assert band.shape == full.shape
    np.testing.assert_array_equal(np.sign(band), np.sign(full))
    near = np.abs(full) <= math.sqrt(3.0) * step
    np.testing.assert_array_equal(band[near], full[near])
    assert near.sum() > 500  # the band is not empty


def test_upsample_is_trilinear():
    grid = np.arange(8.0).reshape(2, 2, 2)  # f = 4x + 2y + z on the unit cube
    fine = resample._upsample(grid)
    x, y, z = np.meshgrid(*[np.linspace(0, 1, 3)] * 3, indexing="ij")
    np.testing.assert_allclose(fine, 4 * x + 2 * y + z)


def test_sdf_extract_reads_an_inward_facing_mesh_as_the_same_solid(spot):
    pytest.importorskip("gpytoolbox")
    pytest.importorskip("skimage")
    inward = Mesh(spot.vertices.copy(), spot.faces[:, ::-1].copy())
    out = resample.sdf_extract(inward, 32)
    same = resample.sdf_extract(spot, 32)
    assert out.n_vertices == same.n_vertices
    np.testing.assert_allclose(np.sort(out.vertices, axis=0), np.sort(same.vertices, axis=0))


def test_sdf_extract_of_an_open_patch_without_inside_is_refused():
    pytest.importorskip("gpytoolbox")
    pytest.importorskip("skimage")
    square = make_mesh([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    with pytest.raises(MeshmarkError, match="no inside"):
        resample.sdf_extract(square, 16)
