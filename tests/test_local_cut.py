"""Session 17: the detection-side band at a cut (``LocalUnits.cut_band``, ``cut_loop``,
``cut_either``; ``carriers/local_cut.py``): the vertices near a long boundary loop are left
out of the local part's statistics at detection, a mesh's own short holes are left alone, the
embedding does not change, and with ``cut_either`` (the crop mode's) both masks are read at
twice the p."""

import dataclasses

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers import local
from meshmark_jax.carriers.crop import CROP_LOCAL
from meshmark_jax.carriers.default import embed_report
from meshmark_jax.carriers.local_cut import boundary_loops, cut_band
from meshmark_jax.carriers.local_units import (
    LocalUnits,
    boundary_vertices,
    descriptor_radius,
)
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.score import p_value_from_z

#: The crop mode's local settings without any band (the rim alone), and with a band alone.
PLAIN = dataclasses.replace(CROP_LOCAL, cut_band=0.0, cut_either=False)
BANDED = dataclasses.replace(PLAIN, cut_band=0.5, cut_loop=2.0)
EITHER = dataclasses.replace(BANDED, cut_either=True)


def _punched(mesh: mm.Mesh, centre: int) -> mm.Mesh:
    """``mesh`` less the triangles around vertex ``centre``: a hole one ring wide."""
    faces = np.asarray(mesh.faces)
    keep = ~np.any(faces == centre, axis=1)
    return mm.make_mesh(np.asarray(mesh.vertices), faces[keep])


@pytest.fixture(scope="module")
def spot_loop():
    """spot after one Loop subdivision (11.7k vertices)."""
    return attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")


@pytest.fixture(scope="module")
def cut_and_hole(spot_loop):
    """spot_loop cropped 30 % at y high (a cut about 3.4 median rho long) with a one-ring
    hole punched at the vertex farthest from the cut (about 0.4 median rho long)."""
    cut = attacks.crop(spot_loop, 0.3, axis=1, side="high")
    v = np.asarray(cut.vertices)
    return _punched(cut, int(np.argmin(v[:, 1])))


def test_settings_checked():
    for bad in ({"cut_band": -0.1}, {"cut_band": 3.5}, {"cut_loop": -1.0}, {"cut_either": 1}):
        with pytest.raises(MeshmarkError, match=next(iter(bad))):
            LocalUnits(**bad)


def test_boundary_loops_hand_worked():
    """A unit square of two triangles and, apart, a right triangle with legs 2: two loops,
    of lengths 4 and 4 + 2 sqrt 2; no label off the boundary (here every vertex is on it)."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [5, 0, 0], [7, 0, 0], [5, 2, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]])
    labels, lengths = boundary_loops(mm.make_mesh(v.astype(float), f))
    assert len(lengths) == 2
    assert labels[0] == labels[1] == labels[2] == labels[3] != labels[4]
    np.testing.assert_allclose(lengths[labels[0]], 4.0, rtol=1e-12)
    np.testing.assert_allclose(lengths[labels[4]], 4.0 + 2.0 * np.sqrt(2.0), rtol=1e-12)


def test_band_near_the_cut_not_near_the_hole(cut_and_hole):
    """The band is every vertex within 0.5 rho_i of the cut's loop (a brute-force distance
    check), none of the hole's; with loop 0 the hole's ring is in it too."""
    mesh = cut_and_hole
    rho = descriptor_radius(mesh, CROP_LOCAL)
    labels, lengths = boundary_loops(mesh)
    assert len(lengths) == 2
    cut_loop, hole_loop = np.argmax(lengths), np.argmin(lengths)
    assert lengths[hole_loop] < 1.0 * np.median(rho) < 2.0 * np.median(rho) < lengths[cut_loop]
    v = np.asarray(mesh.vertices, np.float64)
    on_cut = labels == cut_loop
    nearest = np.min(np.linalg.norm(v[:, None, :] - v[on_cut][None, :, :], axis=2), axis=1)
    band = cut_band(mesh, rho, 0.5, 2.0)
    np.testing.assert_array_equal(band, nearest < 0.5 * rho)
    assert not band[labels == hole_loop].any()
    assert 2 * on_cut.sum() < band.sum() < 0.5 * mesh.n_vertices
    every = cut_band(mesh, rho, 0.5, 0.0)
    assert every[labels == hole_loop].all() and np.all(every >= band)
    assert not cut_band(mesh, rho, 0.0, 2.0).any()


def test_detection_leaves_the_band_out(cut_and_hole, monkeypatch):
    """``local_evidence`` passes the rim and the band to ``_samples``; without ``cut_band``
    the rim alone."""
    seen = []
    real = local._samples
    monkeypatch.setattr(
        local,
        "_samples",
        lambda an, th, sm, rim, *res: seen.append(rim) or real(an, th, sm, rim, *res),
    )
    mesh = cut_and_hole
    rim = boundary_vertices(mesh.faces, mesh.n_vertices)
    band = cut_band(mesh, descriptor_radius(mesh, CROP_LOCAL), 0.5, 2.0)
    local.local_evidence(mesh, BANDED)
    np.testing.assert_array_equal(seen[-1], rim | band)
    local.local_evidence(mesh, PLAIN)
    np.testing.assert_array_equal(seen[-1], rim)


def test_embedding_ignores_the_band(cut_and_hole):
    """``embed_local`` writes the same mark with or without ``cut_band`` (detection only, so
    marks written before stay valid)."""
    mesh = cut_and_hole
    plain = local.embed_local(mesh, 20, PLAIN)
    banded = local.embed_local(mesh, 20, EITHER)
    np.testing.assert_allclose(banded.vertices, plain.vertices, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def marked_cut(spot_loop):
    """The crop mode's mark (key 20) on spot_loop, cropped 30 % at x low."""
    marked = embed_report(spot_loop, 20, carriers="crop").mesh
    return attacks.crop(marked, 0.3, axis=0, side="low")


def test_marked_cropped_copy_still_detected(marked_cut):
    """With the band the local part still finds the cropped mark (measured z 6.3 with the
    band, 4.3 without; threshold 5)."""
    got = local.detect_local(marked_cut, 20, BANDED)
    assert got.z > 5.0 and got.p_value < 1e-6
    assert local.detect_local(marked_cut, 21, BANDED).z < 4.0


def test_either_reads_both_masks_at_twice_the_p(marked_cut, spot_loop):
    """``cut_either``: on a cut mesh the local part is read with the rim alone and with the
    band, and reports the better z at twice its p (Bonferroni over the two masks); on a
    closed mesh the two masks are one, read once at no cost."""
    plain = local.detect_local(marked_cut, 20, PLAIN)
    banded = local.detect_local(marked_cut, 20, BANDED)
    got = local.detect_local(marked_cut, 20, EITHER)
    assert len(local.local_evidence(marked_cut, EITHER)) == 2
    best = max(plain.z, banded.z)
    np.testing.assert_allclose(got.z, best, rtol=0, atol=1e-4)
    np.testing.assert_allclose(got.p_value, min(1.0, 2 * p_value_from_z(best)), rtol=1e-3)
    assert got.z_factors.shape == (2,) and got.factor == 1.0
    assert len(local.local_evidence(spot_loop, EITHER)) == 1
    closed = local.detect_local(spot_loop, 20, EITHER)
    alone = local.detect_local(spot_loop, 20, PLAIN)
    np.testing.assert_allclose(closed.p_value, alone.p_value, rtol=1e-3)
