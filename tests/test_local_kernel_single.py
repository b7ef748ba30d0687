"""The local kernel's one-radius path (session 9 part 2: ``local_kernel._single_sums``, the
exact kernels evaluated densely) against the same float64 reference as the knot path."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.carriers.local_dense import descriptor_sums
from meshmark_jax.carriers.local_units import (
    LocalUnits,
    _oriented_normals,
    descriptor_radius,
    shape_descriptors,
)
from meshmark_jax.core.mesh import vertex_areas

from .test_local_kernel import _reference


@pytest.fixture(scope="module")
def spot():
    return mm.load_mesh(mm.bundled_mesh_path())


def test_one_radius_matches_the_direct_descriptor(spot):
    """rho of the defaults (16 median edges); measured: p99 0.0007, max 0.064 degrees on
    spot subdivided, where the knot path gives p99 0.0009 and the same max."""
    settings = LocalUnits()
    rho = descriptor_radius(spot, settings)
    theta = np.arctan(shape_descriptors(spot, [rho]) / settings.h0)
    theta_exact = np.arctan(_reference(spot, [rho]) / settings.h0)
    error = np.degrees(np.abs(theta - theta_exact))
    assert np.quantile(error, 0.99) < 0.005
    assert error.max() < 0.1


def test_one_radius_agrees_with_the_knots_and_ignores_block_order(spot):
    rho = descriptor_radius(spot, LocalUnits())
    v = np.asarray(spot.vertices, np.float64)
    w = vertex_areas(spot)
    o = _oriented_normals(v, spot.faces)
    one = descriptor_sums(v, w, o, [rho])[0]
    knots = descriptor_sums(v, w, o, [rho, rho], method="knots")[0]
    assert np.quantile(np.abs(one - knots), 0.99) < 2e-4
    perm = np.random.default_rng(5).permutation(len(v))
    moved = descriptor_sums(v[perm], w[perm], o[perm], [rho])[0][np.argsort(perm)]
    assert np.quantile(np.abs(one - moved), 0.999) < 1e-5
