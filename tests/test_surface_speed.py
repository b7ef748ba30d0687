"""The surface detector's shared work (session 9, detector speed): the frame search reads each
candidate from slices of the whole mesh's face table and normalisation, and the two frames'
regressions share the polar angle's part. Each shared quantity is checked against the same
quantity computed on its own (the candidate's sub-mesh, a frame alone)."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.surface_cells import SurfaceCells, cell_grid
from meshmark_jax.carriers.surface_quadrature import face_table, surface_quadrature, table_rows
from meshmark_jax.carriers.surface_regression import regress_cells, regress_frames
from meshmark_jax.carriers.surface_search import candidate_submesh, surface_candidates
from meshmark_jax.carriers.surface_stats import (
    _normalised_frame,
    sample_geometry,
    surface_evidence,
    unit_mesh,
)
from meshmark_jax.core.analysis import distinct_faces
from meshmark_jax.detection.candidates import robust_candidates

SETTINGS = SurfaceCells()


@pytest.fixture(scope="module")
def scene() -> mm.Mesh:
    """Spot with 3 large triangles added: the plain mesh, the largest part and more."""
    spot = mm.load_mesh(mm.bundled_mesh_path())
    return attacks.add_triangles(spot, 3, seed=2)


def test_each_candidate_read_from_the_plain_table_equals_its_own_submesh(scene):
    found = surface_candidates(scene, SETTINGS)
    assert len(found.names) >= 2, found.names  # the test needs a candidate besides plain
    faces = distinct_faces(scene.faces)
    cands = robust_candidates(np.asarray(scene.vertices, np.float64), faces)
    for cand, evidence in zip(cands, found.evidence, strict=True):
        own = surface_evidence(
            candidate_submesh(scene.vertices, faces, cand.face_weights), SETTINGS
        )
        # only rounding differs (the whole mesh's normalisation instead of the candidate's)
        np.testing.assert_allclose(evidence.evidence, own.evidence, rtol=0, atol=1e-7)
        np.testing.assert_array_equal(evidence.used, own.used)
        np.testing.assert_allclose(evidence.frame.axes, own.frame.axes, atol=1e-10)
        np.testing.assert_allclose(evidence.frame.centre, own.frame.centre, atol=1e-10)


def test_a_sliced_face_table_equals_the_table_of_the_sliced_faces(scene):
    unit, _ = unit_mesh(scene)
    index = np.flatnonzero(np.arange(scene.n_faces) % 3 != 1)
    sliced = table_rows(face_table(unit.vertices, unit.faces), index)
    own = face_table(unit.vertices, unit.faces[index])
    for name, a, b in zip(own._fields, sliced, own, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15, err_msg=name)


def test_the_face_table_frame_and_quadrature_keep_the_surface_moments(scene):
    """The covariance from the table against the exact moments written out per face."""
    unit, _ = unit_mesh(scene)
    tri = unit.vertices[unit.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    s = tri.sum(axis=1)
    centre = (area @ s) / (3 * area.sum())
    second = np.einsum("f,fki,fkj->ij", area, tri, tri) + np.einsum("f,fi,fj->ij", area, s, s)
    cov = second / (12 * area.sum()) - np.outer(centre, centre)
    frame = _normalised_frame(unit.vertices, unit.faces)
    np.testing.assert_allclose(frame.centre, centre, atol=1e-13)
    evals = np.linalg.eigvalsh(cov)[::-1]
    np.testing.assert_allclose(frame.eigenvalues, evals, rtol=1e-10)
    points, _, areas = surface_quadrature(unit, SETTINGS.samples, frame.centre)
    assert np.all(areas > 0) and len(points) == len(areas)
    # the interior points (of faces above the centroid rule) carry exactly their faces' area
    assert areas.sum() <= area.sum() * (1 + 1e-12)


def test_the_frames_regressed_together_equal_each_frame_alone(scene):
    unit, _ = unit_mesh(scene)
    frame = _normalised_frame(unit.vertices, unit.faces)
    points, normals, areas = surface_quadrature(unit, SETTINGS.samples, frame.centre)
    r, theta, phi, weight = sample_geometry(points, normals, areas, frame)
    grid = cell_grid(SETTINGS)
    azimuths = [phi, np.mod(phi + np.pi, 2 * np.pi), np.mod(-phi, 2 * np.pi)]
    together = regress_frames(r, theta, azimuths, weight, grid, SETTINGS)
    for az, shared in zip(azimuths, together, strict=True):
        alone = regress_cells(r, theta, az, weight, grid, SETTINGS)
        np.testing.assert_array_equal(shared.used, alone.used)
        np.testing.assert_allclose(shared.evidence, alone.evidence, rtol=0, atol=1e-12)
    # the frames differ: a regression that reused one azimuth for all would pass the above
    # only if the frames' evidence were equal
    assert np.max(np.abs(together[0].evidence - together[1].evidence)) > 0.1


# Session 10: ``detect_either`` builds what its two detectors share once (``shared=True``) and
# can stop after the intervals (``early=True``).


@pytest.fixture(scope="module")
def pair_scene(spot_marked) -> mm.Mesh:
    """Both marks on spot (the interval mark of conftest's ``spot_marked``, the surface mark
    on it) and 3 large triangles added: several candidate surfaces for both carriers."""
    from meshmark_jax.carriers.surface import embed_surface

    return attacks.add_triangles(embed_surface(spot_marked, 1234), 3, seed=2)


def _parts(hit):
    return (
        hit.intervals.z,
        hit.intervals.p_value,
        hit.surface.z,
        hit.surface.p_value,
        hit.p_value,
    )


@pytest.mark.parametrize("which", ["marked", "null"])
def test_the_shared_path_gives_the_unshared_z_and_p(pair_scene, spot, which):
    from meshmark_jax.carriers.combined import detect_either

    mesh = pair_scene if which == "marked" else attacks.add_triangles(spot, 3, seed=2)
    shared = detect_either(mesh, 1234)
    alone = detect_either(mesh, 1234, shared=False)
    assert shared.surface.candidates_tested >= 2 and shared.intervals.frames_tested >= 2
    assert shared.surface.candidates_tested == alone.surface.candidates_tested
    assert shared.intervals.frames_tested == alone.intervals.frames_tested
    assert (shared.surface.candidate, shared.intervals.frame) == (
        alone.surface.candidate,
        alone.intervals.frame,
    )
    # the same arrays in the same order: equal to rounding (stated tolerance 1e-9 in z)
    np.testing.assert_allclose(_parts(shared), _parts(alone), rtol=1e-9, atol=1e-9)
    if which == "marked":
        # spot (2.9k vertices) under-samples the bump: surface z about 3 (conftest)
        assert shared.watermarked and shared.surface.z > 2.5 and shared.intervals.z > 5.0
    else:
        assert not shared.watermarked


def test_the_early_exit_reports_a_bound_no_smaller_than_the_full_p(spot_marked, spot):
    from meshmark_jax.carriers.combined import detect_either

    full = detect_either(spot_marked, 1234)
    early = detect_either(spot_marked, 1234, early=True)
    assert full.intervals.p_value <= 0.5 * full.alpha  # the intervals decide alone here
    assert early.surface is None and early.watermarked and early.carrier == "intervals"
    assert early.p_value >= full.p_value
    assert early.p_value == pytest.approx(min(1.0, 2.0 * full.intervals.p_value), rel=1e-12, abs=0)
    # an unmarked mesh never stops early: the full test, the same p
    null_full, null_early = detect_either(spot, 1234), detect_either(spot, 1234, early=True)
    assert null_early.surface is not None and not null_early.watermarked
    assert null_early.p_value == pytest.approx(null_full.p_value, rel=1e-12, abs=0)


def test_a_passphrase_is_stretched_once(spot, monkeypatch):
    from meshmark_jax.carriers.combined import detect_either
    from meshmark_jax.core import keys

    calls = []
    original = keys.Key.from_passphrase.__func__

    def counting(cls, passphrase):
        calls.append(passphrase)
        return original(cls, passphrase)

    monkeypatch.setattr(keys.Key, "from_passphrase", classmethod(counting))
    detect_either(spot, "a passphrase")
    assert len(calls) == 1


# Session 11: the default detector within 2x of the interval detector. The flipped frame's
# sums come from the first frame's in the bands of an even number of cells, the residual sum
# of squares from the sums (no second pass over the points), and ``mm.detect`` imports no
# embedder.


def _reference_cells(r, theta, phi, weight, grid, settings):
    """Each cell's weighted least squares by ``numpy.linalg.lstsq`` on the sqrt(w)-scaled
    columns, its residual rms from the residuals themselves: (evidence (M,), used (M,))."""
    from meshmark_jax.carriers.surface_cells import bump, locate

    cell, u, v = locate(grid, theta, phi)
    m = grid.n_cells
    coefficient, spread = np.zeros(m), np.zeros(m)
    used = np.zeros(m, bool)
    for j in range(m):
        at = cell == j
        w = weight[at]
        if at.sum() < settings.min_samples or w.sum() / grid.solid_angle[j] < settings.min_cover:
            continue
        uj, vj = u[at], v[at]
        columns = np.stack([np.ones_like(uj), uj, vj, uj**2, uj * vj, vj**2, bump(uj, vj)], 1)
        root = np.sqrt(w)[:, None]
        beta = np.linalg.lstsq(columns * root, r[at] * root[:, 0], rcond=None)[0]
        residual = r[at] - columns @ beta
        used[j], coefficient[j] = True, beta[-1]
        spread[j] = np.sqrt(np.sum(w * residual**2) / w.sum())
    floor = settings.sigma_floor * np.median(spread[used])
    return np.where(used, coefficient / np.maximum(spread, floor), 0.0), used


def test_the_flipped_frame_from_the_first_frames_sums_equals_a_reference_fit(scene):
    from meshmark_jax.carriers.surface_regression import flip_targets, regress_flipped

    unit, _ = unit_mesh(scene)
    frame = _normalised_frame(unit.vertices, unit.faces)
    points, normals, areas = surface_quadrature(unit, SETTINGS.samples, frame.centre)
    r, theta, phi, weight = sample_geometry(points, normals, areas, frame)
    grid = cell_grid(SETTINGS)
    below, above = flip_targets(grid)
    assert 0 < np.sum(below == above) < grid.n_cells  # both kinds of band are exercised
    flipped = np.mod(phi + np.pi, 2 * np.pi)
    stats = regress_flipped(r, theta, phi, weight, grid, SETTINGS)
    for shared, az in zip(stats, [phi, flipped], strict=True):
        evidence, used = _reference_cells(r, theta, az, weight, grid, SETTINGS)
        assert used.sum() > 100
        np.testing.assert_array_equal(shared.used, used)
        # the quadratic form of the sums against residuals summed point by point
        np.testing.assert_allclose(shared.evidence, evidence, rtol=0, atol=1e-8)


def test_the_detector_imports_no_embedder():
    """``mm.detect`` and ``mm.detect_many`` (both carriers) load neither the embedder nor the
    attacks, the metrics, the studies or the command line (a fresh process)."""
    import subprocess
    import sys

    code = (
        "import sys, meshmark_jax as mm\n"
        "m = mm.load_mesh(mm.bundled_mesh_path())\n"
        "d = mm.detect(m, 'a'); b = mm.detect_many(m, ['a', 'b'])\n"
        "assert d.carriers_tested == 3 and b.carriers_tested == 3\n"  # spot's gap: the band
        "bad = ('embedding', 'attacks', 'metrics', 'evaluation', 'cli')\n"
        "print(sorted(n for n in sys.modules if n.split('.')[:2][-1] in bad"
        " and n.startswith('meshmark_jax.')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_pairs_embedding_moved_out_of_the_detector_with_a_message():
    from meshmark_jax.carriers import combined, pair_embed

    assert callable(pair_embed.embed_pair) and pair_embed.PAIR_REACH == 3.0
    with pytest.raises(AttributeError, match="moved to meshmark_jax.carriers.pair_embed"):
        combined.embed_pair  # noqa: B018
    with pytest.raises(ImportError):  # Python's own message for ``from ... import``
        from meshmark_jax.carriers.combined import choose_pair  # noqa: F401


def test_the_many_key_default_shares_the_candidates_and_gives_the_unshared_figures(pair_scene):
    """0.4.0's many-key detector (``mm.detect_many(carriers="pair-0.4")``) finds the
    candidate surfaces once for both carriers (``combined.shared_inputs``); each key's z, p
    and surface z equal the interval carrier's own ``detect_many`` finished by a
    ``SurfacePart`` that finds them again (to 1e-9)."""
    from meshmark_jax.carriers.default import SurfacePart, detect_many
    from meshmark_jax.detection.detect import detect_many as detect_many_intervals

    keys = [mm.Key.from_secret(k) for k in (1234, 77, 78)]
    shared = detect_many(pair_scene, keys, carriers="pair-0.4")
    base = detect_many_intervals(pair_scene, keys, mm.Params())
    alone = SurfacePart(keys, mm.Params().alpha)(pair_scene, base, "robust")
    assert shared.frames_tested == alone.frames_tested >= 2
    for field in ("z", "p_value", "surface_z"):
        np.testing.assert_allclose(
            getattr(shared, field), getattr(alone, field), rtol=1e-9, atol=1e-9
        )
    assert list(shared.carrier) == list(alone.carrier)
    assert shared.watermarked.tolist() == [True, False, False]


# Session 12: near-duplicate candidates are merged (``surface_search.merged_candidates``): a
# strict subset that leaves out a sliver of a candidate's area, with nearly its frame, stands
# for it.


@pytest.fixture(scope="module")
def sliver() -> mm.Mesh:
    """Spot with one long thin triangle joining a vertex, its neighbour and the vertex
    farthest from it: an outsized triangle of the same component (the "trimmed" candidate
    leaves it out), of a tiny share of the area (as the horse's 26 long faces)."""
    spot = mm.load_mesh(mm.bundled_mesh_path())
    v, f = np.asarray(spot.vertices), np.asarray(spot.faces)
    a, c = int(f[0, 0]), int(f[0, 1])
    b = int(np.argmax(np.linalg.norm(v - v[a], axis=1)))
    return mm.Mesh(v, np.concatenate([f, [[a, b, c]]]))


def _area_share_and_distance(mesh):
    from meshmark_jax.carriers.surface_search import frame_distance

    unit, _ = unit_mesh(mesh)
    table = face_table(unit.vertices, unit.faces)
    faces = distinct_faces(unit.faces)
    cands = robust_candidates(np.asarray(mesh.vertices, np.float64), faces)
    mask = cands[-1].face_weights > 0
    share = 1.0 - table.double_area[mask].sum() / table.double_area.sum()
    frames = [_normalised_frame(unit.vertices, faces[c.face_weights > 0]) for c in cands]
    return [c.name for c in cands], share, frame_distance(frames[0], frames[-1])


def test_a_sliver_candidate_stands_for_the_plain_mesh_with_the_whole_weight(sliver):
    from meshmark_jax.carriers.surface_cells import surface_labels_many
    from meshmark_jax.carriers.surface_search import score_candidates

    names, share, distance = _area_share_and_distance(sliver)
    assert names == ["plain", "trimmed"]
    # the case the rule is for: a sliver of the area, the frame well within the tolerance
    assert 0 < share < 0.01 and distance < 0.05 * np.deg2rad(SETTINGS.cell_deg)
    every = surface_candidates(sliver, SETTINGS, merge=(0.0, 0.0))
    merged = surface_candidates(sliver, SETTINGS)
    assert every.names == ("plain", "trimmed") and every.weights.tolist() == [0.5, 0.5]
    assert merged.names == ("trimmed",) and merged.weights.tolist() == [1.0]
    # the kept candidate's evidence is the one computed without the merge
    np.testing.assert_array_equal(merged.evidence[0].evidence, every.evidence[1].evidence)
    labels = surface_labels_many([1234, 77], SETTINGS)
    before, after = score_candidates(every, labels), score_candidates(merged, labels)
    p_trimmed = before.p_candidates[1]
    np.testing.assert_allclose(after.p_value, np.minimum(1.0, p_trimmed), rtol=1e-12)


def test_the_merge_leaves_candidates_apart_when_the_area_or_the_frame_differs(sliver, scene):
    # 3 large added triangles: far more than 1 % of the area, the frames far apart
    every, merged = (
        surface_candidates(scene, SETTINGS, merge=(0.0, 0.0)),
        surface_candidates(scene, SETTINGS),
    )
    assert len(every.names) >= 2 and merged.names == every.names
    np.testing.assert_array_equal(merged.weights, every.weights)
    # the sliver's share is below 1 % but above 1e-4: a tighter area tolerance keeps both
    _, share, distance = _area_share_and_distance(sliver)
    assert share > 1e-4
    tight = surface_candidates(sliver, SETTINGS, merge=(1e-4, 0.05))
    assert tight.names == ("plain", "trimmed")
    # and a frame tolerance below the frames' distance keeps both too
    width = np.deg2rad(SETTINGS.cell_deg)
    apart = surface_candidates(sliver, SETTINGS, merge=(0.01, 0.5 * distance / width))
    assert apart.names == ("plain", "trimmed")


def test_merged_candidates_needs_a_strict_subset():
    from meshmark_jax.carriers.surface_search import merged_candidates
    from meshmark_jax.carriers.surface_stats import SurfaceFrame

    frame = SurfaceFrame(np.zeros(3), np.eye(3), np.ones(2), np.array([3.0, 2.0, 1.0]))
    area = np.ones(1000)
    whole = np.ones(1000, bool)
    most = whole.copy()
    most[:5] = False  # 0.5 % of the area left out
    other = whole.copy()
    other[5:9] = False  # larger than ``most``, not a superset of it
    frames = [frame] * 3
    assert merged_candidates([whole, most], area, frames[:2], SETTINGS, 0.01, 0.05) == [1]
    # neither of two overlapping candidates is a subset of the other: both kept
    assert merged_candidates([most, other], area, frames[:2], SETTINGS, 0.01, 0.05) == [0, 1]
    # a chain: the whole mesh and ``most`` both stand on their common subset
    common = most & other
    kept = merged_candidates([whole, most, common], area, frames, SETTINGS, 0.01, 0.05)
    assert kept == [2]
    # u2 up to its sign (the detector tests both), u1 with it
    flipped = frame._replace(axes=np.diag([1.0, -1.0, -1.0]))
    assert merged_candidates([whole, most], area, [frame, flipped], SETTINGS, 0.01, 0.05) == [1]
    turned = frame._replace(axes=np.diag([-1.0, -1.0, 1.0]))
    assert merged_candidates([whole, most], area, [frame, turned], SETTINGS, 0.01, 0.05) == [0, 1]


def test_both_frames_sums_from_half_cells_equal_each_frames_own_sums(scene):
    """``surface_halves``: the two frames' ``CellSums`` from one pass over half cells against
    ``cell_sums`` of each frame's own located points (the turned azimuth through ``locate``)."""
    from meshmark_jax.carriers.surface_cells import bump_factor, bump_parts, locate
    from meshmark_jax.carriers.surface_halves import both_frames, half_sums
    from meshmark_jax.carriers.surface_regression import (
        _DEGREES,
        _polar_part,
        cell_sums,
        flip_targets,
    )

    unit, _ = unit_mesh(scene)
    frame = _normalised_frame(unit.vertices, unit.faces)
    points, normals, areas = surface_quadrature(unit, SETTINGS.samples, frame.centre)
    r, theta, phi, weight = sample_geometry(points, normals, areas, frame)
    grid = cell_grid(SETTINGS)
    keep, (cell, u, v), rk, wu, gu = _polar_part(r, theta, phi, weight, grid)
    gv, cosine = bump_parts(v)
    sums = half_sums(cell, wu, v, gu, gv, cosine, rk, grid.n_cells)
    halves = both_frames(sums, *flip_targets(grid), _DEGREES)
    for (gram, moment, square, count), az in zip(
        halves, [phi, np.mod(phi + np.pi, 2 * np.pi)], strict=True
    ):
        c, _, vv = (part[keep] for part in locate(grid, theta, az))
        own = cell_sums(c, wu, vv, gu * bump_factor(vv), rk, grid.n_cells)
        np.testing.assert_array_equal(count, own.count)
        scale = np.max(np.abs(own.gram), axis=(1, 2))[:, None, None]
        np.testing.assert_allclose(
            gram / np.maximum(scale, 1e-300),
            own.gram / np.maximum(scale, 1e-300),
            rtol=0,
            atol=1e-12,
        )
        for name, a in (("moment", moment), ("square", square)):
            b = getattr(own, name)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.max(np.abs(b)), err_msg=name)
