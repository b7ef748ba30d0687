"""Session 15: the local kernel's dense path at several radii (``local_kernel._dense_sums``,
``local_centre.patches_at``), which the crop mode's detector reads its five factors of rho
and its centres from, against the float64 reference, the one-radius path and the knots."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.crop import CROP_LOCAL_05 as CROP_LOCAL
from meshmark_jax.carriers.local import local_evidence, local_frame
from meshmark_jax.carriers.local_centre import patches, patches_at
from meshmark_jax.carriers.local_dense import descriptor_sums
from meshmark_jax.carriers.local_units import (
    LocalUnits,
    _oriented_normals,
    coordinate_of,
    descriptor_radius,
)
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.mesh import vertex_areas

from .test_local_kernel import _reference

FACTORS = CROP_LOCAL.search_factors  # 0.5.0's crop mode ("crop-0.5"): (1, .99, 1.01, .98, 1.02)


@pytest.fixture(scope="module")
def spot():
    return mm.load_mesh(mm.bundled_mesh_path())


def _arrays(mesh):
    v = np.asarray(mesh.vertices, np.float64)
    return v, vertex_areas(mesh), _oriented_normals(v, mesh.faces)


def _degrees(h, h0=0.05):
    return np.degrees(np.arctan(np.asarray(h) / h0))


def test_dense_radii_match_the_direct_descriptor(spot):
    """Measured on the bundled spot at 16 median edges: p99 0.0007, max 0.06 degrees at
    each factor (the knots: p99 0.0009); swapping the fine and the coarse sums of the
    radii after the first, or taking every radius's h at the first radius, fails this."""
    rho = descriptor_radius(spot, LocalUnits())
    radii = [rho * g for g in FACTORS]
    dense = descriptor_sums(*_arrays(spot), radii, method="dense")
    error = np.abs(_degrees(dense) - _degrees(_reference(spot, radii)))
    assert dense.shape == (len(radii), spot.n_vertices)
    assert np.all(np.quantile(error, 0.99, axis=1) < 0.005)
    assert error.max() < 0.1


def test_dense_first_radius_is_the_one_radius_pass(spot):
    """h, the patch means and the normals at ``radii[0]`` are those of the one-radius pass
    (the embedding's) up to float32 summation order (other blocks and chunks): measured
    max 3e-6 in h, 3e-7 rho in the means."""
    rho = descriptor_radius(spot, LocalUnits())
    h, mean, normal = patches_at(spot, [rho * g for g in FACTORS])
    h1, mean1, normal1 = patches(spot, rho)
    assert np.quantile(np.abs(h[0] - h1), 0.999) < 2e-5
    assert np.nanmax(np.linalg.norm(mean - mean1, axis=1)) < 1e-4 * rho
    assert np.quantile(np.abs(np.sum(normal * normal1, axis=1)), 0.001) > 1 - 1e-6


def test_dense_ignores_block_order_and_agrees_with_the_knots(spot):
    rho = descriptor_radius(spot, LocalUnits())
    radii = [rho * g for g in FACTORS]
    v, w, o = _arrays(spot)
    dense = descriptor_sums(v, w, o, radii)  # "auto": five radii take the dense path
    assert np.array_equal(dense, descriptor_sums(v, w, o, radii, method="dense"))
    perm = np.random.default_rng(7).permutation(len(v))
    moved = descriptor_sums(v[perm], w[perm], o[perm], radii)[:, np.argsort(perm)]
    assert np.quantile(np.abs(dense - moved), 0.999) < 1e-5
    knots = descriptor_sums(v, w, o, radii, method="knots")
    assert np.quantile(np.abs(dense - knots), 0.99) < 2e-4


def test_crop_evidence_reads_one_dense_pass(spot):
    """The crop mode's detector (``local_evidence``, dense by default) sorts the coordinate
    of ``patches_at``'s one pass at every factor (each sorted value is one of its thetas,
    bit for bit; the knots' thetas differ in float32), and at factor 1 that coordinate is
    the one the embedding cut (``local_frame``) but for float32 rounding. Taking the
    evidence through the knots or the factors out of order fails this."""
    mesh = attacks.crop(attacks.subdivide(spot, "loop"), 0.3, axis=0, side="low")
    radii = [descriptor_radius(mesh, CROP_LOCAL) * g for g in FACTORS]
    dense = coordinate_of(patches_at(mesh, radii)[0], CROP_LOCAL)
    knots = coordinate_of(patches_at(mesh, radii, method="knots")[0], CROP_LOCAL)
    for method, own, other in (("dense", dense, knots), ("knots", knots, dense)):
        evidence = local_evidence(mesh, CROP_LOCAL, method=method)
        assert len(evidence) == len(FACTORS)
        for s, sm in enumerate(evidence):
            values = np.asarray(sm.theta.values)
            values = values[np.isfinite(values)]
            assert len(values) > 0.8 * mesh.n_vertices
            assert np.isin(values, own[s]).all()
            assert np.isin(values, other[s]).mean() < 0.5
    # measured: 99.6 % within 1e-4 rad (the knots: 99.5 %); the rest, up to 0.23 degree, is
    # float32 rounding of the covariance about other blocks' centres, as for the knots
    theta, _ = local_frame(mesh, CROP_LOCAL)
    assert np.mean(np.abs(dense[0] - theta) < 1e-4) > 0.99


def test_methods_checked(spot):
    with pytest.raises(MeshmarkError, match="method"):
        local_evidence(spot, CROP_LOCAL, method="fast")
    with pytest.raises(ValueError, match="patches need"):
        descriptor_sums(*_arrays(spot), [1.0, 1.1], patches=True, method="knots")
