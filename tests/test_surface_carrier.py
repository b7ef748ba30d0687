"""The experimental surface carrier (meshmark_jax/carriers): settings, cells, labels, frame,
the per-cell regression against a NumPy reference, detection, the many-key path, invariances,
a re-meshing attack, smoothness of the embedding and untouched inputs."""

import hashlib
import math

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.carriers import (
    SURFACE_LABEL_DOMAIN,
    SurfaceCells,
    cell_grid,
    detect_surface,
    detect_surface_many,
    embed_surface,
    surface_displacement,
    surface_frame,
    surface_labels,
)
from meshmark_jax.carriers.surface_cells import bump, locate
from meshmark_jax.carriers.surface_stats import cell_statistics, surface_samples, unit_mesh
from meshmark_jax.core.errors import MeshmarkError, NotAMeshError
from meshmark_jax.core.keys import Key
from meshmark_jax.core.score import z_threshold

from .test_layout import FORBIDDEN, import_graph, reachable

KEY = "surface carrier test key"
#: decision level of the two-frame test at alpha 1e-6 (Bonferroni)
Z_DECIDE = z_threshold(0.5e-6)
WRONG_KEYS = [Key.from_secret(50_000 + i) for i in range(50)]


def bumpy_sphere(level: int = 5) -> mm.Mesh:
    """An icosphere stretched to three distinct extents with three bumps, so that u1 and u2
    are well separated and each has a clear third moment (10,242 vertices at level 5)."""
    ico = trimesh.creation.icosphere(level)
    p = np.asarray(ico.vertices)
    r = (
        1.0
        + 0.25 * np.exp(-6 * np.sum((p - [1, 0, 0]) ** 2, 1))
        + 0.12 * np.exp(-8 * np.sum((p - [0, 1, 0]) ** 2, 1))
        + 0.10 * np.exp(-10 * np.sum((p - [0, 0, 1]) ** 2, 1))
    )
    return mm.make_mesh(p * r[:, None] * [1.3, 1.0, 0.8], ico.faces)


@pytest.fixture(scope="module")
def spot(spot11k) -> mm.Mesh:
    """Here "spot" is the subdivided spot of conftest (``spot11k``)."""
    return spot11k


@pytest.fixture(scope="module")
def marked_spot(spot) -> mm.Mesh:
    return embed_surface(spot, KEY)


@pytest.fixture(scope="module")
def marked_spot_z(marked_spot) -> float:
    return detect_surface(marked_spot, KEY).z


# ------------------------------------------------------------------------------------------
# Settings, cells, bump, labels


@pytest.mark.parametrize(
    "change",
    [
        {"cell_deg": 0.5},
        {"cell_deg": 45.0},
        {"amplitude": 0.0},
        {"amplitude": 0.1},
        {"samples": 10},
        {"samples": 2.5e5},
        {"seed": -1},
        {"seed": True},
        {"min_samples": 7},
        {"min_cover": 0.0},
        {"sigma_floor": 1.0},
    ],
)
def test_settings_are_validated(change):
    with pytest.raises(MeshmarkError, match=f"SurfaceCells.{next(iter(change))}"):
        SurfaceCells(**change)


def test_grid_has_398_cells_covering_the_sphere_but_the_caps():
    grid = cell_grid(SurfaceCells())
    assert grid.n_cells == 398
    assert len(grid.n_phi) == 18 and grid.n_phi[0] == grid.n_phi[-1] == 0  # caps dropped
    cap = 2 * 2 * np.pi * (1 - math.cos(grid.band_width))  # the two polar caps
    assert grid.solid_angle.sum() == pytest.approx(4 * np.pi - cap, rel=1e-12)
    cell, u, v = locate(grid, np.array([0.01, np.pi / 2, np.pi - 0.01]), np.array([1.0, 0.0, 3.0]))
    assert cell[0] == cell[2] == 398 and 0 <= cell[1] < 398
    assert np.all(np.abs(u) <= 0.5) and np.all(np.abs(v) <= 0.5)


def test_bump_vanishes_on_edges_and_is_orthogonal_to_cubics():
    t = (np.arange(2000) + 0.5) / 2000 - 0.5  # midpoint rule on [-1/2, 1/2)
    u, v = np.meshgrid(t, t, indexing="ij")
    psi = bump(u, v)
    assert np.sqrt(np.mean(psi**2)) == pytest.approx(1.0, abs=1e-6)
    assert psi.max() == pytest.approx(4.0, abs=1e-4)
    for i in range(4):
        for j in range(4 - i):
            assert abs(np.mean(psi * u**i * v**j)) < 1e-6, (i, j)
    edge = np.array([-0.5, 0.5])
    assert np.allclose(bump(edge, 0.1 * edge), 0.0, atol=1e-12)
    h = 1e-5  # slope at the edge: one-sided difference (the curvature term is ~240 h)
    assert abs(bump(np.array([0.5 - h]), np.array([0.0]))[0]) / h < 1e-2


def test_labels_are_the_domain_separated_shake256_bits():
    labels = surface_labels(KEY)
    assert labels.dtype == np.int8 and labels.shape == (398,)
    assert set(np.unique(labels)) == {-1, 1}
    material = Key.from_secret(KEY).material
    assert SURFACE_LABEL_DOMAIN == b"meshmark-jax/surface-cells/v1"  # fixed forever (v1)
    raw = hashlib.shake_256(b"meshmark-jax/surface-cells/v1" + material).digest(50)
    first = [(raw[0] >> (7 - k)) & 1 for k in range(8)]  # most significant bit first
    assert labels[:8].tolist() == [2 * b - 1 for b in first]
    assert np.array_equal(surface_labels(KEY), labels)
    golden = "10000010001101001000110000110111"  # integer key 7, first 32 cells (v1, pinned)
    assert "".join("1" if x > 0 else "0" for x in surface_labels(7)[:32]) == golden
    other = surface_labels(Key.from_secret(1))
    assert 0.35 < np.mean(other != labels) < 0.65
    # an extendable output: a finer grid extends the same labels
    assert np.array_equal(surface_labels(KEY, SurfaceCells(cell_deg=8.0))[:398], labels)


# ------------------------------------------------------------------------------------------
# Frame and the regression


def rotation(seed: int = 3) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))  # a proper rotation


def test_frame_is_orthonormal_and_turns_with_the_mesh():
    mesh = bumpy_sphere(3)
    fr = surface_frame(mesh)
    assert np.allclose(fr.axes @ fr.axes.T, np.eye(3), atol=1e-12)
    assert np.cross(fr.axes[0], fr.axes[1]) @ fr.axes[2] == pytest.approx(1.0)
    assert abs(fr.axes[0] @ [1, 0, 0]) > 0.99 and fr.axes[0][0] > 0  # the big bump is at +x
    rot = rotation()
    moved = mm.make_mesh(mesh.vertices @ rot.T * 7.0 + [1, -2, 3], mesh.faces)
    fr2 = surface_frame(moved)
    assert np.allclose(fr2.axes, fr.axes @ rot.T, atol=1e-5)
    assert np.allclose(fr2.centre, fr.centre @ rot.T * 7.0 + [1, -2, 3], atol=1e-5)


def test_cell_regression_matches_a_least_squares_reference():
    unit, _ = unit_mesh(bumpy_sphere(3))
    settings = SurfaceCells(samples=20_000)
    from meshmark_jax.carriers.surface_stats import _normalised_frame, spherical_coordinates

    fr = _normalised_frame(unit.vertices, unit.faces)
    grid = cell_grid(settings)
    pts, nrm, area = surface_samples(unit, fr, settings.samples, settings.seed)
    stats = cell_statistics(pts, nrm, area, fr, grid, settings)
    r, theta, phi, d = spherical_coordinates(pts, fr)
    cell, u, v = locate(grid, theta, phi)
    w = area / len(r) * np.abs(np.sum(nrm * d, axis=1)) / r**2
    for j in np.flatnonzero(stats.used)[::40]:
        s = cell == j
        cols = np.stack(
            [np.ones(s.sum()), u[s], v[s], u[s] ** 2, u[s] * v[s], v[s] ** 2, bump(u[s], v[s])],
            axis=1,
        )
        sw = np.sqrt(w[s])
        beta = np.linalg.lstsq(cols * sw[:, None], r[s] * sw, rcond=None)[0]
        resid = r[s] - cols @ beta
        assert stats.coefficient[j] == pytest.approx(beta[-1], rel=1e-6, abs=1e-12)
        assert stats.spread[j] == pytest.approx(
            np.sqrt(np.sum(w[s] * resid**2) / w[s].sum()), rel=1e-6
        )
        assert stats.count[j] == s.sum()


# ------------------------------------------------------------------------------------------
# Detection


def test_marked_spot_is_detected_and_unmarked_or_wrong_keys_are_not(
    spot, marked_spot, marked_spot_z
):
    found = detect_surface(marked_spot, KEY)
    assert found.watermarked and found.z > 10.0 and found.z == marked_spot_z
    assert found.frames_tested == 2 and found.n_cells >= 390 and found.alpha == 1e-6
    assert found.z <= math.sqrt(398)
    bound = 2 * mm.core.score.p_value_from_z(found.z)
    assert found.p_value == pytest.approx(bound, rel=1e-9, abs=0)
    clean = detect_surface(spot, KEY)
    assert not clean.watermarked and clean.z < 4.5
    for mesh in (spot, marked_spot):
        wrong = detect_surface_many(mesh, WRONG_KEYS)
        assert wrong.z.max() < 4.5 and not wrong.watermarked.any()
        assert 0.0 < wrong.z.mean() < 1.5  # the larger of two N(0, 1): mean about 0.56


def test_many_keys_give_the_one_key_numbers(marked_spot):
    keys = [KEY, *WRONG_KEYS[:5], 7]
    settings = SurfaceCells(samples=40_000)  # fewer points: the same code, a faster test
    many = detect_surface_many(marked_spot, keys, settings, alpha=1e-3)
    assert many.z.shape == (7,) and many.z_frames.shape == (7, 2)
    for k, key in enumerate(keys):
        one = detect_surface(marked_spot, key, settings, alpha=1e-3)
        assert abs(many.z[k] - one.z) < 1e-9
        assert np.allclose(many.z_frames[k], one.z_frames, atol=1e-9, rtol=0)
        assert many.p_value[k] == pytest.approx(one.p_value, rel=1e-9, abs=0)
        assert bool(many.watermarked[k]) == one.watermarked
        assert many.n_cells[k] == one.n_cells


@pytest.mark.parametrize("how", ["similarity", "vertex order", "face order"])
def test_detection_is_invariant(marked_spot, marked_spot_z, how):
    v, f = np.asarray(marked_spot.vertices), np.asarray(marked_spot.faces)
    rng = np.random.default_rng(11)
    if how == "similarity":
        moved = mm.make_mesh(v @ rotation().T * 0.03 + [40.0, -5.0, 2.0], f)
    elif how == "vertex order":
        perm = rng.permutation(len(v))
        inverse = np.argsort(perm)
        moved = mm.make_mesh(v[perm], inverse[f])
    else:
        moved = mm.make_mesh(v, np.roll(f[rng.permutation(len(f))], 1, axis=1))
    # reordering gives the same surface points (canonical face and corner order), a
    # similarity the same up to rounding (measured: 1e-11); another seed moves z by ~0.1
    tolerance = 1e-6 if how == "similarity" else 1e-9
    assert detect_surface(moved, KEY).z == pytest.approx(marked_spot_z, abs=tolerance)


def test_detection_survives_isotropic_remeshing():
    pytest.importorskip("gpytoolbox")
    from meshmark_jax.attacks import remesh_isotropic

    mesh = bumpy_sphere(5)
    marked = embed_surface(mesh, KEY)
    remeshed = remesh_isotropic(marked, 1.0)
    assert abs(remeshed.n_vertices - mesh.n_vertices) < 0.2 * mesh.n_vertices
    found = detect_surface(remeshed, KEY)
    assert found.watermarked and found.z > 12.0


# ------------------------------------------------------------------------------------------
# Embedding


def straddling_points(mesh: mm.Mesh, gap: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of points 2 ``gap`` rad apart on either side of cell edges (theta and phi)."""
    fr = surface_frame(mesh)
    grid = cell_grid(SurfaceCells())
    rows = []
    for band in range(2, 16):  # the band edges, at several azimuths
        for phi in np.linspace(0.1, 6.2, 7):
            rows.append((band * grid.band_width, phi, gap, 0.0))
        n = grid.n_phi[band]
        for col in range(n):  # the column edges of band ``band``, mid-band
            rows.append(((band + 0.5) * grid.band_width, 2 * np.pi * col / n, 0.0, gap))
    rows = np.array(rows)

    def point(theta, phi):
        d = (
            np.cos(theta)[:, None] * fr.axes[0]
            + (np.sin(theta) * np.cos(phi))[:, None] * fr.axes[1]
            + (np.sin(theta) * np.sin(phi))[:, None] * fr.axes[2]
        )
        return fr.centre + 0.5 * d

    a = point(rows[:, 0] - rows[:, 2], rows[:, 1] - rows[:, 3])
    b = point(rows[:, 0] + rows[:, 2], rows[:, 1] + rows[:, 3])
    return a, b


def test_embedding_is_a_smooth_field_across_cell_edges():
    mesh = bumpy_sphere(3)
    a, b = straddling_points(mesh)
    # unreferenced vertices: they do not change the frame (surface moments use the faces)
    probe = mm.make_mesh(np.concatenate([mesh.vertices, a, b]), mesh.faces)
    settings = SurfaceCells()
    d = surface_displacement(probe, KEY, settings)
    n, k = mesh.n_vertices, len(a)
    diagonal = float(np.linalg.norm(np.ptp(probe.vertices, axis=0)))
    jump = np.linalg.norm(d[n : n + k] - d[n + k :], axis=1)
    assert jump.max() < 1e-4 * settings.amplitude * diagonal
    interior = np.linalg.norm(d[:n], axis=1)
    assert interior.max() > 2.0 * settings.amplitude * diagonal  # the field is not zero
    assert interior.max() <= 4.0 * settings.amplitude * diagonal * (1 + 1e-9)  # peak of psi
    # the probes lie inside the box, so the mesh's own vertices move exactly as without them
    assert np.array_equal(d[:n], surface_displacement(mesh, KEY, settings))


def test_embedding_leaves_its_input_untouched_and_moves_radially():
    mesh = bumpy_sphere(3)
    before = (mesh.vertices.copy(), mesh.faces.copy())
    mesh.vertices.setflags(write=False)
    mesh.faces.setflags(write=False)
    marked = embed_surface(mesh, KEY)
    detect_surface(marked, KEY)
    detect_surface_many(mesh, [KEY, 3])
    assert np.array_equal(mesh.vertices, before[0]) and np.array_equal(mesh.faces, before[1])
    assert marked.faces is not mesh.faces and np.array_equal(marked.faces, mesh.faces)
    move = marked.vertices - mesh.vertices
    radial = mesh.vertices - surface_frame(mesh).centre
    cos = np.abs(np.sum(move * radial, 1)) / np.maximum(
        np.linalg.norm(move, axis=1) * np.linalg.norm(radial, axis=1), 1e-300
    )
    assert np.all(cos[np.linalg.norm(move, axis=1) > 0] > 1 - 1e-9)


def test_bad_input_raises_the_projects_errors(spot):
    with pytest.raises(NotAMeshError):
        detect_surface(trimesh.creation.box(), KEY)
    with pytest.raises(MeshmarkError, match="SurfaceCells"):
        embed_surface(spot, KEY, settings={"cell_deg": 10})
    with pytest.raises(MeshmarkError, match="at least one key"):
        detect_surface_many(spot, [])
    with pytest.raises(MeshmarkError, match="alpha"):
        detect_surface(spot, KEY, alpha=2.0)


def test_carriers_stay_off_attacks_metrics_evaluation_and_cli():
    # the surface carrier, its units and the pair's detector (``carriers.combined``); not
    # ``carriers.local``, whose ``embed_with_local``, nor ``carriers.pair_embed``, whose
    # ``embed_pair``, runs the default embedding (and so reaches the optimiser's attacks), nor
    # the whitened pair's embedding ``carriers.pair_affine_embed`` (its detector,
    # ``carriers.pair_affine``, is checked with the others), nor the experimental triple
    # (``carriers.triple`` reads the local carrier, which holds ``embed_with_local``), nor the
    # crop mode (``carriers.crop`` reads the local carrier too; ``carriers.crop_embed``)
    graph = import_graph()
    embedders = (
        "meshmark_jax.carriers.local",
        "meshmark_jax.carriers.pair_embed",
        "meshmark_jax.carriers.pair_affine_embed",
        "meshmark_jax.carriers.triple",
        "meshmark_jax.carriers.triple_embed",
        "meshmark_jax.carriers.crop",
        "meshmark_jax.carriers.crop_embed",
        "meshmark_jax.carriers.default",
        # the crop-chain smooth mark's optimiser (session 18): it reruns a simplification
        # (``attacks``) and ties it back (``embedding.attack_maps``); no detector imports it
        "meshmark_jax.carriers.smooth_linear",
        "meshmark_jax.carriers.smooth_optimize",
    )
    carriers = [m for m in graph if m.startswith("meshmark_jax.carriers") and m not in embedders]
    assert {
        "meshmark_jax.carriers.surface",
        "meshmark_jax.carriers.combined",
        "meshmark_jax.carriers.pair_affine",
    } <= set(carriers)
    for name in carriers:
        bad = sorted(m for m in reachable(graph, name) if m.split(".")[1] in FORBIDDEN)
        assert not bad, f"{name} reaches {bad}"
    assert mm.carriers.detect_surface is detect_surface
