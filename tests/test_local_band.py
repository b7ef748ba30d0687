"""Session 9 part 2 of the local carrier: the band of vertices near the boundary left out
(``LocalUnits.band``, ``local_units.rim_band``), against the loss of the coordinate of
kept vertices whose descriptor ball a cut halves."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.local import _rim, _samples, _smoother, embed_with_local
from meshmark_jax.carriers.local_units import (
    LocalUnits,
    boundary_vertices,
    descriptor_radius,
    local_coordinate,
    local_params,
    rim_band,
)
from meshmark_jax.core.analysis import analyse
from meshmark_jax.core.errors import MeshmarkError

BAND = LocalUnits(t_deg=2.0, eps_deg=1.0, band=0.5)


@pytest.fixture(scope="module")
def cropped():
    """spot subdivided once (11,702 vertices), cropped by 30 % (a cut, so a rim)."""
    mesh = attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")
    return attacks.crop(mesh, 0.3, axis=1, side="high")


def test_band_checked():
    with pytest.raises(MeshmarkError, match="band"):
        LocalUnits(band=-0.1)
    with pytest.raises(MeshmarkError, match="band"):
        LocalUnits(band=4.0)


def test_rim_band_against_brute_force(cropped):
    """The band is every vertex within ``width`` of a boundary vertex (a direct O(n m)
    distance check); width 0 is the rim alone."""
    rim = boundary_vertices(cropped.faces, cropped.n_vertices)
    np.testing.assert_array_equal(rim_band(cropped, 0.0), rim)
    width = 0.5 * descriptor_radius(cropped, BAND)
    v = np.asarray(cropped.vertices, np.float64)
    nearest = np.min(np.linalg.norm(v[:, None, :] - v[rim][None, :, :], axis=2), axis=1)
    ours = rim_band(cropped, width)
    np.testing.assert_array_equal(ours, nearest <= width)
    assert 3 * rim.sum() < ours.sum() < 0.5 * cropped.n_vertices


def test_band_left_out_of_the_statistics_and_the_mean(cropped):
    """With ``band`` the band's vertices are invalid, the others stay as valid as with
    the rim alone, and the band's residuals reach no kept vertex's local mean."""
    lp = local_params(BAND)
    an = analyse(cropped, lp, pad=True)
    theta = local_coordinate(cropped, BAND)
    n = cropped.n_vertices
    band = _rim(cropped, BAND)
    rim_only = _rim(cropped, LocalUnits(t_deg=2.0, eps_deg=1.0))
    assert band.sum() > 3 * rim_only.sum()
    smoother = _smoother(cropped, BAND)
    valid = np.asarray(_samples(an, theta, smoother, band).valid)[:n]
    valid_rim = np.asarray(_samples(an, theta, smoother, rim_only).valid)[:n]
    assert not valid[band].any()
    np.testing.assert_array_equal(valid[~band], valid_rim[~band])
    loud = np.asarray(an.d).copy()
    loud[:n][band] *= 1000.0
    a = np.asarray(_samples(an, theta, smoother, band).d)[:n]
    b = np.asarray(_samples(an._replace(d=loud), theta, smoother, band).d)[:n]
    assert np.array_equal(a[~band], b[~band])


def test_embed_with_local_checks_its_method():
    mesh = mm.load_mesh(mm.bundled_mesh_path())
    with pytest.raises(MeshmarkError, match="method"):
        embed_with_local(mesh, "k", LocalUnits(), method="optimised")
