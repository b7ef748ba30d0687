"""The local carrier's fast kernel sums (meshmark_jax/carriers/local_kernel.py) against a
direct float64 evaluation of the descriptor from a k-d tree's pairs."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial import cKDTree

import meshmark_jax as mm
from meshmark_jax.carriers.local_dense import descriptor_sums
from meshmark_jax.carriers.local_kernel import kernel_values
from meshmark_jax.carriers.local_units import (
    LocalUnits,
    _oriented_normals,
    descriptor_radius,
)
from meshmark_jax.core.mesh import vertex_areas


def _reference(mesh, radii):
    """h at each radius, every pair within the largest radius, exact kernels, float64."""
    v = np.asarray(mesh.vertices, np.float64)
    n, w = len(v), vertex_areas(mesh)
    pairs = cKDTree(v).query_pairs(max(radii), output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
    j = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
    d2 = np.sum((v[i] - v[j]) ** 2, axis=1)

    def kernel(sigma, r):
        return sp.csr_matrix((w[j] * kernel_values(d2, sigma, r), (i, j)), shape=(n, n))

    def mean(k, x):
        return (k @ x) / np.asarray(k.sum(axis=1)).ravel()[:, None]

    k0 = kernel(radii[0] / 2, radii[0])
    m = mean(k0, v)
    cov = np.stack([mean(k0, v * v[:, [a]]) for a in range(3)], axis=1) - m[:, :, None] * m[:, None]
    normal = np.linalg.eigh(cov)[1][:, :, 0]
    normal *= np.where(np.sum(normal * _oriented_normals(v, mesh.faces), 1) < 0, -1.0, 1.0)[:, None]
    out = []
    for r in radii:
        diff = mean(kernel(r / 4, r), v) - mean(kernel(r / 2, r), v)
        out.append(np.sum(normal * diff, axis=1) / r)
    return np.stack(out)


@pytest.fixture(scope="module")
def spot():
    return mm.load_mesh(mm.bundled_mesh_path())


def test_fast_sums_match_the_direct_descriptor(spot):
    settings = LocalUnits(edge_scale=0.0)  # the radius the tolerances were measured at
    rho = descriptor_radius(spot, settings)
    radii = [rho * g for g in (1.0, 1.2, 1.5)]
    v = np.asarray(spot.vertices, np.float64)
    fast = descriptor_sums(
        v, vertex_areas(spot), _oriented_normals(v, spot.faces), radii, method="knots"
    )
    exact = _reference(spot, radii)
    theta = np.arctan(fast / settings.h0)
    theta_exact = np.arctan(exact / settings.h0)
    error = np.degrees(np.abs(theta - theta_exact))
    # units are 1.5 degrees wide; measured: max 0.01, p99 0.0025 degrees (spot subdivided)
    assert np.quantile(error, 0.99) < 0.01
    assert error.max() < 0.05


def test_blocks_do_not_change_a_sum(spot):
    """The same vertices in another order (other Z-order blocks, other source chunks)."""
    rho = descriptor_radius(spot, LocalUnits(edge_scale=0.0))
    v = np.asarray(spot.vertices, np.float64)
    w = vertex_areas(spot)
    o = _oriented_normals(v, spot.faces)
    perm = np.random.default_rng(3).permutation(len(v))
    a = descriptor_sums(v, w, o, [rho, 1.3 * rho], method="knots")
    b = descriptor_sums(v[perm], w[perm], o[perm], [rho, 1.3 * rho], method="knots")
    b = b[:, np.argsort(perm)]
    assert np.quantile(np.abs(a - b), 0.999) < 1e-5
