"""Session 9 of the local carrier (meshmark_jax/carriers/local*.py): rho from the median
edge length (``LocalUnits.edge_scale``), so that one factor of rho serves after a crop,
and the mesh's rim left out of the statistics (``LocalUnits.rim``)."""

import math

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.local import (
    _samples,
    _smoother,
    detect_local_many,
    embed_local,
    local_evidence,
)
from meshmark_jax.carriers.local_units import (
    LocalUnits,
    boundary_vertices,
    descriptor_radius,
    local_coordinate,
    local_params,
    median_edge_length,
)
from meshmark_jax.core.analysis import analyse
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.keys import Key
from meshmark_jax.core.score import p_value_from_z

KEY = "local carrier scale test key"
#: session 9's settings (one factor of rho), with the tests' wider units
S9 = LocalUnits(t_deg=2.0, eps_deg=1.0, edge_scale=16.0, rim=True)


@pytest.fixture(scope="module")
def mesh():
    """spot subdivided once (11,702 vertices), as in test_local_carrier.py."""
    return attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")


@pytest.fixture(scope="module")
def sheet():
    """A wavy height field on a regular 100 x 100 grid: evenly sampled, so its median edge
    is crop-stable (an icosheet's is not: a 30 % crop moves it by 4 %)."""
    x, y = np.meshgrid(np.linspace(0, 1, 100), np.linspace(0, 1, 100), indexing="ij")
    v = np.stack([x, y, 0.05 * np.sin(6 * x) * np.cos(5 * y)], -1).reshape(-1, 3)
    i = (np.arange(99)[:, None] * 100 + np.arange(99)[None, :]).ravel()
    faces = np.concatenate(
        [np.stack([i, i + 100, i + 1], 1), np.stack([i + 1, i + 100, i + 101], 1)]
    )
    return mm.Mesh(v, faces)


def test_settings_checked():
    with pytest.raises(MeshmarkError, match="edge_scale"):
        LocalUnits(edge_scale=0.5)
    assert LocalUnits().edge_scale == 16 and LocalUnits().rim  # session 9's by default


def test_edge_rho_follows_a_similarity_and_not_a_crop(sheet):
    """rho = 16 median edges scales with a similarity, and a 30 % crop of an evenly sampled
    mesh keeps it within 1 % while it takes 16 % off sqrt(area) (the area-based rho)."""
    by_area = LocalUnits(edge_scale=0.0, rim=False)
    moved = attacks.similarity(
        sheet, attacks.random_rotation_matrix(3), scale=3.7, translation=(1.0, 2.0, -4.0)
    )
    rho = descriptor_radius(sheet, S9)
    assert descriptor_radius(moved, S9) == pytest.approx(3.7 * rho, rel=1e-9)
    assert rho == pytest.approx(16.0 * median_edge_length(sheet), rel=1e-12)
    cropped = attacks.crop(sheet, 0.3, axis=0, side="low")
    assert descriptor_radius(cropped, S9) == pytest.approx(rho, rel=0.01)
    shrink = descriptor_radius(cropped, by_area) / descriptor_radius(sheet, by_area)
    assert shrink < 0.9


def test_median_edge_length_against_trimesh(mesh):
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    assert median_edge_length(mesh) == pytest.approx(
        float(np.median(tm.edges_unique_length)), rel=1e-12
    )


def test_boundary_vertices_against_trimesh(mesh):
    assert not boundary_vertices(mesh.faces, mesh.n_vertices).any()  # spot is closed
    cropped = attacks.crop(mesh, 0.3, axis=1, side="high")
    ours = boundary_vertices(cropped.faces, cropped.n_vertices)
    tm = trimesh.Trimesh(cropped.vertices, cropped.faces, process=False)
    edges = tm.edges_sorted[trimesh.grouping.group_rows(tm.edges_sorted, require_count=1)]
    assert ours.sum() > 50
    np.testing.assert_array_equal(np.flatnonzero(ours), np.unique(edges))


def test_rim_left_out_and_not_leaked(mesh):
    """With ``rim``, the rim's vertices are invalid and their residuals reach no other
    vertex's local mean: scaling them by 1000 changes no kept residual. Without it they
    do (the test sees the leak)."""
    cropped = attacks.crop(mesh, 0.3, axis=1, side="high")
    lp = local_params(S9)
    an = analyse(cropped, lp, pad=True)
    theta = local_coordinate(cropped, S9)
    smoother = _smoother(cropped, S9)
    rim = boundary_vertices(cropped.faces, cropped.n_vertices)
    n = cropped.n_vertices
    loud = np.asarray(an.d).copy()
    loud[:n][rim] *= 1000.0
    noisy = an._replace(d=loud)
    for which, leaks in ((rim, False), (None, True)):
        a = np.asarray(_samples(an, theta, smoother, which).d)[:n]
        b = np.asarray(_samples(noisy, theta, smoother, which).d)[:n]
        changed = np.abs(a - b) > 1e-6 * np.abs(a).max()
        if leaks:
            assert changed[~rim].mean() > 0.01
        else:
            assert not changed[~rim].any()
            assert not np.asarray(_samples(an, theta, smoother, which).valid)[:n][rim].any()


def test_one_factor_null_calibrated_after_a_crop(mesh):
    """300 wrong keys on the marked mesh cropped by 30 %, session 9's one factor: the rates
    stay under their levels, p is the one-test bound (no factor), and z is about N(0, 1)."""
    marked = embed_local(mesh, KEY, S9)
    suspect = attacks.crop(marked, 0.3, axis=0, side="low")
    wrong = [Key.from_secret(70_000 + i) for i in range(300)]
    det = detect_local_many(suspect, wrong, S9, evidence=local_evidence(suspect, S9))
    assert det.z_factors.shape == (300, 1)
    for level in (0.05, 0.2):
        bound = level + 3 * math.sqrt(level * (1 - level) / 300)
        assert np.mean(det.p_value <= level) <= bound
    np.testing.assert_allclose(det.p_value, np.minimum(1.0, p_value_from_z(det.z)), rtol=1e-12)
    assert abs(det.z.mean()) < 0.3 and 0.6 < det.z.std() < 1.3
    # the key's own mark, uncropped (on this unevenly sampled mesh the crop moves the
    # median edge by 4 %, and the mark's z falls to about 2.5: RESULTS-crop-local.md)
    assert detect_local_many(marked, [KEY], S9).z[0] > 4.0
