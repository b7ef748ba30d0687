"""Session 10 of the local carrier: the residual about a centre the surface sets
(``meshmark_jax/carriers/local_centre.py``, ``LocalUnits.depth``)."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.local import detect_local, detect_local_many, embed_local
from meshmark_jax.carriers.local_centre import (
    centre_move,
    local_residual,
    patch_centres,
    patches,
)
from meshmark_jax.carriers.local_units import LocalUnits, descriptor_radius, local_params
from meshmark_jax.core.analysis import neighbourhood_operator
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.score import p_value_from_z

KEY = "local carrier centre test key"
#: the tests' wider units, the residual about local centres one rho deep
S10 = LocalUnits(t_deg=2.0, eps_deg=1.0, depth=1.0)


@pytest.fixture(scope="module")
def mesh():
    """spot subdivided once (11,702 vertices), as in test_local_carrier.py."""
    return attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")


def _residual(mesh, rho, depth=1.0):
    _, mean, normal = patches(mesh, rho)
    op = neighbourhood_operator(mesh, local_params(S10))
    return local_residual(mesh.vertices, op, patch_centres(mean, normal, depth, rho))


def test_settings_checked():
    with pytest.raises(MeshmarkError, match="depth"):
        LocalUnits(depth=0.1)
    assert LocalUnits().depth == 0  # the global centre stays the default


def test_residual_formula_against_a_loop(mesh):
    """d_i = |x_i - c_i| - mean over the 1-ring of |x_j - c_i| (the umbrella operator)."""
    rho = descriptor_radius(mesh, S10)
    _, mean, normal = patches(mesh, rho)
    centres = patch_centres(mean, normal, 1.0, rho)
    d = local_residual(mesh.vertices, neighbourhood_operator(mesh, local_params(S10)), centres)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    ring = [set() for _ in range(len(v))]
    for a, b in ((0, 1), (1, 2), (2, 0)):
        for i, j in zip(f[:, a], f[:, b], strict=True):
            ring[i].add(j)
            ring[j].add(i)
    for i in np.random.default_rng(0).choice(len(v), 50, replace=False):
        others = np.linalg.norm(v[list(ring[i])] - centres[i], axis=1)
        want = np.linalg.norm(v[i] - centres[i]) - others.mean()
        assert d[i] == pytest.approx(want, rel=1e-9, abs=1e-12)
    # the centre lies rho inside the patch mean, along the least-variance axis
    assert np.allclose(np.linalg.norm(centres - mean, axis=1), rho)


def test_residual_unmoved_by_a_crop_away_from_the_cut(mesh):
    """Vertices farther than 1.1 rho from the cut keep d (float32 kernel sums: to 1e-3 of
    the residuals' spread), where the global centre's d_r moves for most of them."""
    from scipy.spatial import cKDTree

    from meshmark_jax.core.analysis import analyse

    rho = descriptor_radius(mesh, S10)
    cropped = attacks.crop(mesh, 0.3, axis=0, side="low")
    idx = cKDTree(mesh.vertices).query(cropped.vertices)[1]
    rim = np.asarray(cropped.vertices)[_boundary(cropped)]
    far = cKDTree(rim).query(cropped.vertices)[0] > 1.1 * rho
    assert far.sum() > 1000  # about 1,500 of 8,200 on spot at 16 edges
    d0, d1 = _residual(mesh, rho)[idx], _residual(cropped, rho)
    spread = np.std(d0)
    assert np.quantile(np.abs(d1 - d0)[far], 0.99) < 1e-3 * spread
    # the global centre's residual (about the crop's own centre) does move
    a0, a1 = analyse(mesh), analyse(cropped)
    g0 = np.asarray(a0.d, np.float64)[idx] * a0.norm.scale
    g1 = np.asarray(a1.d, np.float64) * a1.norm.scale
    assert np.mean(np.abs(g1 - g0)[far] > 1e-3 * np.std(g0)) > 0.5


def _boundary(m):
    from meshmark_jax.carriers.local_units import boundary_vertices

    return boundary_vertices(m.faces, m.n_vertices)


def test_residual_scales_with_a_similarity(mesh):
    rho = descriptor_radius(mesh, S10)
    rotation = attacks.random_rotation_matrix(3)
    moved = attacks.similarity(mesh, rotation, scale=2.5, translation=(1.0, -2.0, 0.5))
    d0, d1 = _residual(mesh, rho), _residual(moved, 2.5 * rho)
    assert np.quantile(np.abs(d1 - 2.5 * d0), 0.999) < 1e-3 * np.std(2.5 * d0)


def test_centre_move_changes_the_residual_by_the_offset(mesh):
    """Moving vertex i by delta along its ray from c_i changes d_i by delta (to first order:
    the ring's distances to c_i are unchanged), so the rule's offsets land."""
    rho = descriptor_radius(mesh, S10)
    _, mean, normal = patches(mesh, rho)
    centres = patch_centres(mean, normal, 1.0, rho)
    op = neighbourhood_operator(mesh, local_params(S10))
    v = np.asarray(mesh.vertices, np.float64)
    d0 = local_residual(v, op, centres)
    picked = np.random.default_rng(1).choice(len(v), 200, replace=False)
    delta = np.zeros(len(v))
    delta[picked] = 1e-3 * rho * np.where(np.arange(200) % 2 == 0, 1.0, -1.0)
    keep = np.ones(len(v), bool)
    keep[picked] = False
    moved = centre_move(v, centres, delta)
    assert np.array_equal(moved[keep], v[keep])  # unmoved rows bit-identical
    d1 = local_residual(moved, op, centres)
    lone = _isolated(mesh, picked)
    change = (d1 - d0)[picked[lone]]
    assert np.allclose(change, delta[picked[lone]], rtol=1e-6, atol=1e-9 * rho)


def _isolated(mesh, picked):
    """Which of ``picked`` have no other picked vertex in their 1-ring."""
    f = np.asarray(mesh.faces)
    chosen = np.zeros(mesh.n_vertices, bool)
    chosen[picked] = True
    count = np.zeros(mesh.n_vertices, int)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        np.add.at(count, f[:, a], chosen[f[:, b]])
        np.add.at(count, f[:, b], chosen[f[:, a]])
    return count[picked] == 0


def test_marked_detected_and_null_calibrated(mesh):
    """The local-centre mark is read by its own detector, not by the global-centre one
    (the statistic changed), and 300 wrong keys stay under their level."""
    marked = embed_local(mesh, KEY, S10)
    own = detect_local(marked, KEY, S10)
    assert own.z > 4.0 and own.p_value < 1e-3
    other = detect_local(marked, KEY, LocalUnits(t_deg=2.0, eps_deg=1.0))
    assert other.z < own.z - 1.0
    assert detect_local(mesh, KEY, S10).z < 3.0
    wrong = detect_local_many(marked, range(10**6, 10**6 + 300), S10)
    assert np.mean(wrong.p_value <= 0.05) <= 0.05
    assert np.allclose(wrong.p_value, np.minimum(1.0, p_value_from_z(wrong.z)))
    assert abs(wrong.z.mean()) < 0.3 and 0.6 < wrong.z.std() < 1.3
