"""Session 16 part 2: the dense descriptor pass without its host loop (``local_dense.
dense_pass``: ``local_adaptive._adaptive_pass``'s groups and items, ``local_kernel.
_dense_sums`` in a ``lax.map``) against direct float64 sums, at one radius and at several."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.carriers import local_adaptive
from meshmark_jax.carriers.crop import CROP_LOCAL_05, CROP_SMOOTH
from meshmark_jax.carriers.local_dense import descriptor_sums
from meshmark_jax.carriers.local_units import LocalUnits, _oriented_normals, descriptor_radius
from meshmark_jax.core.mesh import vertex_areas

from .test_local_adaptive import _direct_patch
from .test_local_kernel import _reference


@pytest.fixture(scope="module")
def spot():
    return mm.load_mesh(mm.bundled_mesh_path())


def _degrees(h, h0=0.05):
    return np.degrees(np.arctan(np.asarray(h) / h0))


@pytest.mark.parametrize(
    "factors", [(1.0,), CROP_SMOOTH.search_factors, CROP_LOCAL_05.search_factors]
)
def test_dense_pass_matches_the_direct_sums(spot, factors, monkeypatch):
    """h at every radius (theta at h0 = 0.05: p99 within 0.002 degree, max within 0.02;
    measured at 1, 4 and 5 radii: p99 0.00012-0.00029, max 0.0009-0.0024), the patch means
    at ``radii[0]`` within 1e-5 rho (measured 3e-7 to 8.5e-7) and the normals within 1e-5
    (1 - |n . n'|; measured 1.7e-9 at most) of every 7th vertex's, against float64 sums
    over all vertices (``test_local_kernel._reference``, ``test_local_adaptive.
    _direct_patch``). ``GROUP`` is cut to 8 blocks so that spot's 46 blocks make 6 groups,
    each read back after the next is dispatched.
    Breaks tried: the kernel's radii reversed in ``local_dense._dense_items`` (every h but
    the middle one's at another radius: theta's p99 over 0.005 degree at 4 and 5 radii);
    the blocks' centres left off the patch means (``means[tgt] = mean``: 1.3 rho off at
    every radius count): both fail this."""
    monkeypatch.setattr(local_adaptive, "GROUP", 8)
    v, area = np.asarray(spot.vertices, np.float64), vertex_areas(spot)
    oriented = _oriented_normals(v, spot.faces)
    rho = descriptor_radius(spot, LocalUnits())
    radii = [rho * g for g in factors]
    h, mean, normal = descriptor_sums(v, area, oriented, radii, patches=True)
    assert h.shape == (len(radii), spot.n_vertices)
    error = np.abs(_degrees(h) - _degrees(_reference(spot, radii)))
    assert np.all(np.quantile(error, 0.99, axis=1) < 0.002)
    assert error.max() < 0.02
    rows = np.arange(0, spot.n_vertices, 7)
    full = np.full(len(v), radii[0])
    direct = [_direct_patch(v, area, oriented, full, i) for i in rows]
    moved = np.linalg.norm(mean[rows] - np.array([d[1] for d in direct]), axis=1) / rho
    assert moved.max() < 1e-5
    tilt = 1.0 - np.abs(np.sum(normal[rows] * np.array([d[2] for d in direct]), axis=1))
    assert tilt.max() < 1e-5
