"""The surface carrier's deterministic quadrature (carriers/surface_quadrature.py, session 8):
the rules' exactness, the tiers, the solid angle they add up to, the same z from two
triangulations of one surface, and the session-7 detector kept by name."""

import math

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.carriers import SurfaceCells, detect_surface, embed_surface
from meshmark_jax.carriers.surface_quadrature import (
    CENTROID,
    CORNERS,
    TINY,
    subdivision_levels,
    surface_quadrature,
    triangle_rule,
)
from meshmark_jax.carriers.surface_stats import sample_geometry, surface_frame

from .test_surface_carrier import KEY, Z_DECIDE, bumpy_sphere


def monomial_mean(i: int, j: int) -> float:
    """Mean of x^i y^j over the reference triangle (0, 0), (1, 0), (0, 1)."""
    return 2.0 * math.factorial(i) * math.factorial(j) / math.factorial(i + j + 2)


@pytest.mark.parametrize("level", [1, 2, 3])
def test_triangle_rule_is_exact_for_quadratics(level):
    rule = triangle_rule(level)
    assert rule.shape == (3 * level * level, 3)
    assert np.allclose(rule.sum(axis=1), 1.0, atol=1e-15) and (rule > 0).all()
    x, y = rule[:, 1], rule[:, 2]
    for i, j in [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]:
        assert np.mean(x**i * y**j) == pytest.approx(monomial_mean(i, j), abs=1e-14)
    # degree 3 is not exact for one triangle (a check that the test can fail)
    if level == 1:
        assert abs(np.mean(x**3) - monomial_mean(3, 0)) > 1e-3


def test_levels_follow_the_angular_size_tiers():
    # angular sizes A_f / d_f^2 summing to 20 with samples = 20: h = 1 (d_f = 2 for all)
    size = np.array([0.1, 0.25, 0.5, 1.0, 2.9, 15.25])
    levels = subdivision_levels(2.0 * size * 4.0, np.full(6, 4.0), 20)
    assert TINY == 0.25
    assert levels.tolist() == [CORNERS, CORNERS, CENTROID, CENTROID, 1, 3]
    # a sub-triangle of level s holds three points of size g / (3 s^2) <= h
    assert 15.25 / (3 * 3**2) <= 1.0 < 15.25 / (3 * 2**2)


def ellipsoid(level: int = 4) -> mm.Mesh:
    ico = trimesh.creation.icosphere(level)
    return mm.make_mesh(np.asarray(ico.vertices) * [1.6, 1.0, 0.7], ico.faces)


@pytest.mark.parametrize("samples", [200, 3_000, 40_000, 400_000])
def test_weights_add_up_to_the_full_solid_angle(samples):
    """A closed surface around the centre subtends 4 pi: every tier's weights (corners, centroid
    and corners, subdivided three-point rule) add up to it."""
    mesh = ellipsoid()
    points, normals, areas = surface_quadrature(mesh, samples, np.zeros(3))
    frame = surface_frame(mesh)._replace(centre=np.zeros(3))
    weight = sample_geometry(points, normals, areas, frame)[3]
    # the vertex rule is of degree 1 (measured 2.1e-3 low), the others of degree 2
    assert weight.sum() == pytest.approx(4 * math.pi, rel=5e-3 if samples == 200 else 1e-3)
    faces = len(mesh.faces)
    if samples == 200:  # every face is tiny: one point a vertex
        assert len(points) == mesh.n_vertices
    if samples == 3_000:  # most faces get the centroid and corners rule
        size = 2 * trimesh.Trimesh(mesh.vertices, mesh.faces).area_faces
        size = size / np.sum(mesh.vertices[mesh.faces].mean(axis=1) ** 2, axis=1)
        levels = subdivision_levels(size, np.ones(faces), samples)
        assert np.mean(levels == CENTROID) > 0.5
    if samples == 400_000:  # every face is subdivided: at least three points a face
        assert len(points) >= 3 * faces


def test_points_do_not_depend_on_the_order_of_faces_or_corners():
    mesh = ellipsoid(3)
    f = np.asarray(mesh.faces)
    rng = np.random.default_rng(3)
    shuffled = mm.make_mesh(mesh.vertices, np.roll(f[rng.permutation(len(f))], 1, axis=1))
    frame = surface_frame(mesh)
    for samples in (2_000, 20_000, 200_000):
        a = sample_geometry(*surface_quadrature(mesh, samples, frame.centre), frame)
        b = sample_geometry(*surface_quadrature(shuffled, samples, frame.centre), frame)
        for k in (0, 1, 3):  # r, theta, weight: the same values in another order (phi wraps)
            got, want = a[k], b[k]
            assert np.allclose(np.sort(got), np.sort(want), rtol=1e-12, atol=1e-15)


def test_two_triangulations_of_one_surface_give_nearly_the_same_z():
    """Midpoint subdivision keeps the piecewise-linear surface exactly; the quadrature's z
    moves by less than 0.3 (measured 0.05 and 0.15), where 60,000 random points move it by
    0.75."""
    marked = embed_surface(bumpy_sphere(4), KEY)
    v, f = trimesh.remesh.subdivide(marked.vertices, marked.faces)
    finer = mm.make_mesh(v, f)
    v2, f2 = trimesh.remesh.subdivide(v, f)
    finest = mm.make_mesh(v2, f2)
    z = [detect_surface(m, KEY).z for m in (marked, finer, finest)]
    assert min(z) > 10.0 and max(z) - min(z) < 0.3


def test_monte_carlo_keeps_the_session_7_detector_and_reads_the_same_marks():
    old = SurfaceCells.monte_carlo()
    assert (old.sampling, old.samples) == ("random", 250_000)
    assert SurfaceCells().sampling == "quadrature" and SurfaceCells().samples == 30_000
    assert SurfaceCells.monte_carlo(samples=50_000).samples == 50_000
    marked = embed_surface(bumpy_sphere(4), KEY, SurfaceCells())
    assert np.array_equal(marked.vertices, embed_surface(bumpy_sphere(4), KEY, old).vertices)
    new_z, old_z = detect_surface(marked, KEY).z, detect_surface(marked, KEY, old).z
    assert new_z > Z_DECIDE and old_z > Z_DECIDE and abs(new_z - old_z) < 1.0
