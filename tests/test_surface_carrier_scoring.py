"""The surface carrier's fast paths and its combination with the default detector: the two
frames sharing one pass of sample geometry, the sorted-query sampler against a plain
reference, ``score_surface`` against the per-key detector, and ``detect_either``'s weighted
Bonferroni p-value."""

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.carriers import (
    SurfaceCells,
    analyse_surface,
    cell_grid,
    detect_surface,
    embed_surface,
    score_surface,
)
from meshmark_jax.carriers.combined import combine_p_values, detect_either
from meshmark_jax.carriers.surface_cells import surface_labels_many
from meshmark_jax.carriers.surface_stats import (
    _normalised_frame,
    cell_statistics,
    flip_u2,
    regress_cells,
    sample_geometry,
    surface_evidence,
    surface_samples,
    unit_mesh,
)
from meshmark_jax.core.errors import MeshmarkError

from .test_surface_carrier import bumpy_sphere

KEY = "surface scoring test key"


@pytest.fixture(scope="module")
def unit_sphere():
    unit, _ = unit_mesh(bumpy_sphere(3))
    return unit, _normalised_frame(unit.vertices, unit.faces)


def reference_samples(mesh, frame, n: int, seed: int):
    """The sampler as first written: every face's corners gathered, unsorted queries."""
    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    tri = v[f]
    height = (tri - frame.centre) @ frame.axes[0]
    order = np.argsort(height.mean(axis=1), kind="stable")
    turn = (np.argmax(height[order], axis=1)[:, None] + np.arange(3)) % 3
    tri = np.take_along_axis(tri[order], turn[:, :, None], axis=1)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    cdf = np.cumsum(double_area)
    rng = np.random.default_rng(seed)
    face = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(f) - 1)
    a, b = rng.random(n), rng.random(n)
    fold = a + b > 1.0
    a, b = np.where(fold, 1.0 - a, a), np.where(fold, 1.0 - b, b)
    t = tri[face]
    points = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    return points, cross[face] / double_area[face, None], 0.5 * cdf[-1]


def test_sampler_gives_the_reference_points_exactly(unit_sphere):
    unit, frame = unit_sphere
    got = surface_samples(unit, frame, 30_000, 5)
    want = reference_samples(unit, frame, 30_000, 5)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    assert got[2] == want[2]
    other = surface_samples(unit, frame, 30_000, 6)[0]  # another seed: other points
    assert np.abs(other - got[0]).max() > 1e-3


def test_flipped_frame_is_phi_plus_pi(unit_sphere):
    unit, frame = unit_sphere
    settings = SurfaceCells.monte_carlo(samples=40_000)  # the random points: this test's sampler
    grid = cell_grid(settings)
    pts, nrm, area = surface_samples(unit, frame, settings.samples, settings.seed)
    r, theta, phi, weight = sample_geometry(pts, nrm, area, frame)
    shared = regress_cells(r, theta, np.mod(phi + np.pi, 2 * np.pi), weight, grid, settings)
    direct = cell_statistics(pts, nrm, area, flip_u2(frame), grid, settings)
    assert np.array_equal(shared.used, direct.used) and shared.used.sum() > 300
    assert np.allclose(shared.evidence, direct.evidence, rtol=1e-9, atol=1e-12)
    same = cell_statistics(pts, nrm, area, frame, grid, settings)  # the unflipped frame
    assert np.abs(same.evidence - direct.evidence).max() > 0.1  # differs: the flip matters
    # the detector's evidence (one pass of geometry for both frames) is the two frames'
    found = surface_evidence(unit, settings)
    assert np.allclose(found.evidence[0], same.evidence, rtol=1e-9, atol=1e-12)
    assert np.allclose(found.evidence[1], direct.evidence, rtol=1e-9, atol=1e-12)
    assert np.array_equal(found.used, np.stack([same.used, direct.used]))


def test_score_surface_is_the_per_key_detector():
    mesh = bumpy_sphere(4)
    settings = SurfaceCells(samples=60_000)
    marked = embed_surface(mesh, KEY, settings)
    found = analyse_surface(marked, settings)
    keys = [KEY, 1, 2, "three"]
    batch = score_surface(found, surface_labels_many(keys, settings), alpha=1e-4)
    for k, key in enumerate(keys):
        one = detect_surface(marked, key, settings, alpha=1e-4)
        assert abs(batch.z[k] - one.z) < 1e-9 and bool(batch.watermarked[k]) == one.watermarked
    labels = surface_labels_many([KEY], settings)[0].astype(float)
    by_hand = [labels @ x / np.linalg.norm(x) for x in found.evidence]
    assert np.allclose(batch.z_frames[0], by_hand, atol=1e-12)
    assert batch.watermarked[0] and not batch.watermarked[1:].any()


def test_combined_p_value_is_the_weighted_bonferroni_bound():
    assert combine_p_values(1e-8, 1e-3) == (pytest.approx(2e-8), "intervals")
    assert combine_p_values(1e-3, 1e-8, weight=0.25) == (pytest.approx(1e-8 / 0.75), "surface")
    assert combine_p_values(0.9, 0.8)[0] == 1.0
    for bad in (0.0, 1.0, -0.1):
        with pytest.raises(MeshmarkError, match="weight"):
            combine_p_values(0.1, 0.1, weight=bad)


@pytest.fixture(scope="module")
def spot11k() -> mm.Mesh:
    mesh = mm.load_mesh(mm.bundled_mesh_path())
    v, f = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
    return mm.make_mesh(v, f)


def test_either_carrier_finds_its_own_mark(spot11k):
    by_surface = detect_either(embed_surface(spot11k, KEY), KEY)
    assert by_surface.watermarked and by_surface.carrier == "surface"
    assert by_surface.p_value == pytest.approx(2 * by_surface.surface.p_value, rel=1e-12, abs=0)
    assert by_surface.p_value <= 2e-6 and by_surface.surface.z > 8.0
    by_intervals = detect_either(mm.embed(spot11k, KEY, carriers="intervals"), KEY)
    assert by_intervals.watermarked and by_intervals.carrier == "intervals"
    expected = 2 * by_intervals.intervals.p_value
    assert by_intervals.p_value == pytest.approx(expected, rel=1e-12, abs=0)
    clean = detect_either(spot11k, KEY)
    assert not clean.watermarked and clean.p_value > 1e-4
    with pytest.raises(MeshmarkError, match="weight"):
        detect_either(spot11k, KEY, weight=1.0)


def test_mirrored_copy_is_found_only_with_mirror_frames(spot11k):
    marked = embed_surface(spot11k, KEY)
    v, f = np.asarray(marked.vertices), np.asarray(marked.faces)
    mirrored = mm.make_mesh(v * [1.0, -1.0, 1.0], f[:, ::-1])  # a reflection, faces turned
    plain = detect_surface(mirrored, KEY)
    assert plain.frames_tested == 2 and not plain.watermarked and plain.z < 4.0
    settings = SurfaceCells(mirrors=True)
    found = detect_surface(mirrored, KEY, settings)
    assert found.frames_tested == 4 and found.z_frames.shape == (4,)
    assert found.watermarked and int(np.argmax(found.z_frames)) >= 2  # a mirrored frame
    unmirrored = detect_surface(marked, KEY)
    assert abs(found.z - unmirrored.z) < 0.5  # the same surface, read the other way round
    assert found.p_value == pytest.approx(
        min(1.0, 4 * mm.core.score.p_value_from_z(found.z)), rel=1e-9, abs=0
    )
    again = detect_surface(marked, KEY, settings)  # unmirrored: rows 0, 1 are the 2-frame z
    assert np.allclose(again.z_frames[:2], unmirrored.z_frames, atol=1e-9)
    with pytest.raises(MeshmarkError, match="mirrors"):
        SurfaceCells(mirrors=1)
