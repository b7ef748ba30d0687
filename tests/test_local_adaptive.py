"""Session 15 of the local carrier: a rho per vertex (``LocalUnits.local_rho``,
meshmark_jax/carriers/local_adaptive.py), set by the edges around the vertex, so that a crop
keeps it away from the cut on an adaptive mesh (the bundled spot: its edges range from 0.34
to 1.7 times the median, 5 % to 95 %, and a crop of 10 % moves the median by up to 5 %)."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.crop import CROP_LOCAL
from meshmark_jax.carriers.local import detect_local, embed_local, local_frame
from meshmark_jax.carriers.local_adaptive import local_edge_length
from meshmark_jax.carriers.local_centre import patches
from meshmark_jax.carriers.local_units import (
    LocalUnits,
    boundary_vertices,
    descriptor_radius,
    local_coordinate,
    median_edge_length,
    residual_smoother,
    shape_patches,
)
from meshmark_jax.core.errors import MeshmarkError

KEY = "local rho test key"
LOCAL = dataclasses.replace(CROP_LOCAL, local_rho=8, search_factors=(1.0,))


@pytest.fixture(scope="module")
def spot():
    return mm.load_mesh(mm.bundled_mesh_path())


def _far_from_cut(original, cropped, rho):
    """Indices into ``original`` of the cropped mesh's vertices farther than their own rho
    from its boundary, and those vertices' indices in ``cropped``."""
    v = np.asarray(cropped.vertices, np.float64)
    distance, index = cKDTree(np.asarray(original.vertices)).query(v)
    assert distance.max() == 0.0  # a crop keeps the positions it keeps
    rim = boundary_vertices(cropped.faces, cropped.n_vertices)
    gap, _ = cKDTree(v[rim]).query(v)
    far = np.flatnonzero(gap > rho)
    return index[far], far


def test_settings_checked(spot):
    assert LocalUnits().local_rho == 0 and np.ndim(descriptor_radius(spot, LocalUnits())) == 0
    with pytest.raises(MeshmarkError, match="local_rho"):
        LocalUnits(local_rho=-1)
    with pytest.raises(MeshmarkError, match="local_rho"):
        LocalUnits(local_rho=8, edge_scale=0.0)
    with pytest.raises(MeshmarkError, match="local_rho"):
        LocalUnits(local_rho=8, smooth=(0.0, 0.5, 0.25), highpass=0.0)


def test_rho_per_vertex_survives_a_crop_where_the_median_moves(spot):
    """Crop 10 % at y low: the median edge moves by 5.3 %, rho_i of every vertex farther
    than rho_i from the cut not at all (float64: measured 0; tolerance 1e-9). Break tried:
    rho_i normalised by the mesh's median (exp(g) x median / geometric mean): the far
    vertices' rho then moves by 1.0 % and the test fails."""
    cropped = attacks.crop(spot, 0.1, axis=1, side="low")
    assert abs(median_edge_length(cropped) / median_edge_length(spot) - 1.0) > 0.03
    rho, rho_cut = descriptor_radius(spot, LOCAL), descriptor_radius(cropped, LOCAL)
    assert rho.shape == (spot.n_vertices,) and rho_cut.shape == (cropped.n_vertices,)
    before, after = _far_from_cut(spot, cropped, rho_cut)
    assert len(after) > 0.25 * cropped.n_vertices
    assert np.max(np.abs(rho_cut[after] / rho[before] - 1.0)) < 1e-9
    # with no rings, exp(g^(0)_i) is the geometric mean of vertex i's own edges
    f = np.asarray(spot.faces)
    sides = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = np.unique(np.sort(sides, axis=1), axis=0)
    v = np.asarray(spot.vertices, np.float64)
    own = local_edge_length(v, edges, 0)
    for i in (0, 100, 2000):
        mine = edges[(edges == i).any(axis=1)]
        lengths = np.linalg.norm(v[mine[:, 0]] - v[mine[:, 1]], axis=1)
        assert abs(own[i] / np.exp(np.mean(np.log(lengths))) - 1.0) < 1e-12
    ratio = rho / (16.0 * median_edge_length(spot))
    assert ratio.min() < 0.6 and ratio.max() > 1.3  # spot is adaptive: rho varies


def test_units_far_from_the_cut_keep_their_coordinate(spot):
    """theta (not interleaved) of the vertices farther than rho_i from a 10 % crop's cut:
    p99 within 0.01 degree and max within 0.1 (t / 4 is 0.19) with a rho per vertex
    (measured p99 0.0022, max 0.048: float32 sums in blocks of other vertices tilt spot's
    large patches' least-variance axes by up to 1e-3, as at the one rho held fixed); with
    the mesh's one rho, which the crop moves by 5 %, most of them move by more than t / 4.
    Break tried: the kernel's per-target radius replaced by the block's largest (``r`` of
    ``_adaptive_pass`` filled with ``big``): p99 grows to degrees and this fails."""
    settings = dataclasses.replace(LOCAL, interleave=0)
    cropped = attacks.crop(spot, 0.1, axis=1, side="low")
    rho_cut = descriptor_radius(cropped, settings)
    before, after = _far_from_cut(spot, cropped, rho_cut)
    theta, theta_cut = local_coordinate(spot, settings), local_coordinate(cropped, settings)
    move = np.degrees(np.abs(theta_cut[after] - theta[before]))
    assert np.quantile(move, 0.99) < 0.01 and move.max() < 0.1
    one = dataclasses.replace(settings, local_rho=0)
    g_theta, g_cut = local_coordinate(spot, one), local_coordinate(cropped, one)
    g_move = np.degrees(np.abs(g_cut[after] - g_theta[before]))
    assert np.mean(g_move > settings.t_deg / 4) > 0.5


def test_per_target_kernel_matches_the_one_radius_pass(spot):
    """The adaptive pass at a constant rho is the one-radius pass (session 15 measured:
    identical, tol 1e-6; session 16's items of 512 sources, added in float64, sum in
    another order than the one-radius pass's float32 chunks of 2048: measured 1.8e-5 in h
    and 1.7e-6 rho in the means; tol 1e-4 and 1e-5 rho), and at spot's varying rho each
    sampled vertex's h, patch mean and normal are the one-radius pass's at that vertex's own
    rho (tol 1e-4 relative to rho: float32 sums in other blocks). Break tried: the targets'
    radii not reordered into the Z-order blocks (``rho[lo : lo + len(tgt)]`` for
    ``rho[tgt]``): the sampled h differ by up to 0.11 and this fails."""
    rho0 = descriptor_radius(spot, LocalUnits())
    h_one, mean_one, _ = patches(spot, rho0)
    h_ad, mean_ad, _ = shape_patches(spot, np.full(spot.n_vertices, rho0))
    assert np.max(np.abs(h_one - h_ad)) < 1e-4
    assert np.max(np.abs(mean_one - mean_ad)) < 1e-5 * rho0
    rho = descriptor_radius(spot, LOCAL)
    h, mean, normal = shape_patches(spot, rho)
    for i in np.argsort(rho)[:: len(rho) // 6]:
        h_i, mean_i, normal_i = patches(spot, float(rho[i]))
        assert abs(h[i] - h_i[i]) < 1e-4
        assert np.max(np.abs(mean[i] - mean_i[i])) < 1e-4 * rho[i]
        assert abs(abs(np.dot(normal[i], normal_i[i])) - 1.0) < 1e-4


def test_smoother_per_vertex_radius(spot):
    """A constant radius gives the scalar smoother (tol 1e-12); with spot's varying radii a
    row is the direct sum over all vertices of a_j k(d_ij; (r_i + r_j) / 2), normalised
    (tol 1e-12). Break tried: every pair at the largest radius: the rows still sum to 1,
    the direct sum differs by 0.2 and this fails."""
    from meshmark_jax.core.mesh import vertex_areas

    r = 0.25 * descriptor_radius(spot, LocalUnits())
    x = np.random.default_rng(3).normal(size=spot.n_vertices)
    one, many = residual_smoother(spot, r), residual_smoother(spot, np.full(spot.n_vertices, r))
    assert np.max(np.abs(one @ x - many @ x)) < 1e-12
    radius = 0.25 * descriptor_radius(spot, LOCAL)
    varied = residual_smoother(spot, radius)
    got = varied @ x
    v, area = np.asarray(spot.vertices, np.float64), vertex_areas(spot)
    for i in np.argsort(radius)[:: len(radius) // 6]:
        d2 = np.sum((v - v[i]) ** 2, axis=1)
        r2 = (0.5 * (radius + radius[i])) ** 2
        k = area * np.maximum(1.0 - d2 / r2, 0.0) ** 2 * np.exp(-2.0 * d2 / r2)
        assert abs(got[i] - np.sum(k * x) / np.sum(k)) < 1e-12


def _direct_patch(v, area, oriented, rho, i):
    """h, m_{rho/2} and the oriented least-variance axis of vertex i at its own rho_i, from
    every vertex, float64 (the ``local_units`` module docstring's sums, written out)."""
    d2 = np.sum((v - v[i]) ** 2, axis=1)
    window = np.maximum(1.0 - d2 / rho[i] ** 2, 0.0) ** 2
    fine = area * window * np.exp(-8.0 * d2 / rho[i] ** 2)
    coarse = area * window * np.exp(-2.0 * d2 / rho[i] ** 2)
    m_fine, m_coarse = fine @ v / fine.sum(), coarse @ v / coarse.sum()
    offset = v - m_coarse
    normal = np.linalg.eigh((coarse[:, None] * offset).T @ offset / coarse.sum())[1][:, 0]
    normal *= np.sign(normal @ oriented[i])
    return normal @ (m_fine - m_coarse) / rho[i], m_coarse, normal


def test_per_vertex_pass_matches_the_direct_sums(spot):
    """Session 16's pass (``_adaptive_pass``: items of ``ITEM_SOURCES`` sources from any
    blocks, ``ITEMS`` a dispatch, each block's items added in float64) against the float64
    sums of every 7th vertex at its own rho: theta (h0 = 0.08, the crop mode's) p99 within
    0.002 degree and max within 0.1 (measured p99 0.00027, max 0.046; session 15's pass:
    0.00052, 0.049), means within 1e-5 rho (measured 9e-7), axes within 1e-5 (3e-7).
    Spot has 2,930 vertices: 46 blocks, 223 items in 4 dispatches, the last one padded.
    Break tried: each block's start in the float64 sums shifted by one item
    (``np.cumsum(items) - items + 1`` in ``_group_finish``): every block gets its
    neighbour's first item, theta moves by 8 degrees (median) and this fails."""
    from meshmark_jax.carriers.local_adaptive import adaptive_sums
    from meshmark_jax.carriers.local_units import _oriented_normals
    from meshmark_jax.core.mesh import vertex_areas

    v, area = np.asarray(spot.vertices, np.float64), vertex_areas(spot)
    oriented = _oriented_normals(v, np.asarray(spot.faces))
    rho = descriptor_radius(spot, LOCAL)
    h, mean, normal = adaptive_sums(v, area, oriented, rho)
    rows = np.arange(0, spot.n_vertices, 7)
    direct = [_direct_patch(v, area, oriented, rho, i) for i in rows]
    theta = np.degrees(np.arctan(h[rows] / 0.08))
    error = np.abs(theta - np.degrees(np.arctan(np.array([d[0] for d in direct]) / 0.08)))
    assert np.quantile(error, 0.99) < 0.002 and error.max() < 0.1
    moved = np.abs(mean[rows] - np.array([d[1] for d in direct])).max(axis=1) / rho[rows]
    assert moved.max() < 1e-5
    tilt = 1.0 - np.abs(np.sum(normal[rows] * np.array([d[2] for d in direct]), axis=1))
    assert tilt.max() < 1e-5


def test_sources_of_many_boxes_are_each_box_s(spot):
    """``local_kernel._sources_many`` (session 16: the per-vertex pass's blocks at once) gives,
    box after box, exactly the vertices within each box's own reach of it (brute force over
    all vertices; reaches from 0.5 to 2 cells), in the order of the one-box ``_sources``, with
    the gaps to the box (tol 1e-12). Break tried: the rows of cells walked with x and y
    swapped (``k % across`` for x): sources missing and this fails."""
    from meshmark_jax.carriers.local_kernel import _cells, _morton, _sources, _sources_many

    v = np.asarray(spot.vertices, np.float64)
    side = 0.5 * float(np.median(descriptor_radius(spot, LOCAL)))
    order, table = _cells(v, side)
    blocks = _morton(v, side / 4.0)[: 64 * 20].reshape(20, 64)
    low, high = v[blocks].min(axis=1), v[blocks].max(axis=1)
    reach = side * np.random.default_rng(2).uniform(0.5, 2.0, len(blocks))
    src, gap2, box = _sources_many(v, order, table, (low, high), side, reach)
    assert np.all(np.diff(box) >= 0)
    for b in range(len(blocks)):
        mine = box == b
        gap = np.maximum(np.maximum(low[b] - v, v - high[b]), 0.0)
        inside = np.flatnonzero(np.sum(gap * gap, axis=1) < reach[b] ** 2)
        assert np.array_equal(np.sort(src[mine]), inside)
        one, _ = _sources(v, order, table, (low[b], high[b]), side, float(reach[b]))
        assert np.array_equal(src[mine], one)
        assert np.max(np.abs(gap2[mine] - np.sum(gap[src[mine]] ** 2, axis=1))) < 1e-12


def test_smoother_pairs_by_levels_are_every_pair(spot):
    """``adaptive_pairs`` finds exactly the pairs i < j with d < (r_i + r_j) / 2, in the
    order of i n + j, with their kernel (tol 1e-12), at spot's radii (a factor 5.6 from the
    smallest to the largest: 5 levels of ``PAIR_LEVEL``, 29 % of the pairs across levels)
    and at those radii scattered by a further factor up to 25 (a factor 123 in all: 12
    levels, 88 % of the pairs across levels), against the brute force over all n^2 / 2
    pairs. Break tried: the pairs across levels left out (no ``sparse_distance_matrix``):
    those 29 % and 88 % are missing and this fails; and each level's reach its smallest
    radius instead of its largest: pairs missing, fails."""
    from meshmark_jax.carriers.local_adaptive import PAIR_LEVEL, adaptive_pairs

    v = np.asarray(spot.vertices, np.float64)
    n = len(v)
    smooth = 0.25 * descriptor_radius(spot, LOCAL)
    scattered = smooth * np.exp(np.random.default_rng(5).uniform(-1.6, 1.6, n))
    i_all, j_all = np.triu_indices(n, 1)
    for radius, levels in ((smooth, 5), (scattered, 12)):
        spread = np.log(radius.max() / radius.min()) / np.log(PAIR_LEVEL)
        assert int(np.floor(spread)) + 1 >= levels
        d2 = np.sum((v[i_all] - v[j_all]) ** 2, axis=1)
        r2 = (0.5 * (radius[i_all] + radius[j_all])) ** 2
        inside = d2 < r2
        i, j, k = adaptive_pairs(v, radius)
        assert np.array_equal(i, i_all[inside]) and np.array_equal(j, j_all[inside])
        q = d2[inside] / r2[inside]
        assert np.max(np.abs(k - (1.0 - q) ** 2 * np.exp(-2.0 * q))) < 1e-12


def test_mark_detected_with_rho_per_vertex(spot):
    """The local mark with a rho per vertex reads z > 4 for its key, |z| < 3.5 for others,
    whole and after a 10 % crop (measured on spot: 6.3 / 5.3 for the key)."""
    marked = embed_local(spot, KEY, LOCAL, coordinate=None, centres=None)
    assert local_frame(marked, LOCAL)[1].shape == (spot.n_vertices, 3)
    cropped = attacks.crop(marked, 0.1, axis=1, side="low")
    for suspect in (marked, cropped):
        assert detect_local(suspect, KEY, LOCAL).z > 4.0
        assert abs(detect_local(suspect, "another key", LOCAL).z) < 3.5


def test_collapsed_edges_are_left_out(spot):
    """Quantised to 6 bits, spot has edges of length 0; rho stays within the range of the
    other edges (0.2-3 x the median here) and finite. Break tried: log(max(length, 1e-300))
    with the collapsed edges counted: rho falls to 1e-100 at their vertices and the kernel's
    cell grid asks for petabytes (dilo after 8 bits, session 15)."""
    quantised = attacks.quantize(spot, 6)
    rho = descriptor_radius(quantised, LOCAL)
    typical = 16.0 * median_edge_length(quantised)
    assert np.all(np.isfinite(rho)) and 0.2 * typical < rho.min() and rho.max() < 3 * typical
