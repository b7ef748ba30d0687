"""Session 17: the crop-chain mode's detection made faster without changing what it reads
(benchmarks/RESULTS-crop-chain.md, "Session 17"): the cell search's rows cut to the reach
(``local_kernel._row_span``), the sources written into their items by one slot each
(``local_adaptive._group_items``) and the smooth part's kernel pairs from
``local_adaptive.pairs_within``. Each path against the one it replaced, on the bundled spot."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.carriers.crop import CROP_SMOOTH
from meshmark_jax.carriers.local_adaptive import pairs_within
from meshmark_jax.carriers.local_kernel import _cells, _morton, _row_span, _sources_many
from meshmark_jax.carriers.local_smooth import smooth_operators
from meshmark_jax.carriers.local_units import descriptor_radius, residual_smoother


@pytest.fixture(scope="module")
def spot():
    return mm.load_mesh(mm.bundled_mesh_path())


def _boxes(v, side, count, seed, size=64, reaches=(0.5, 4.0)):
    """``count`` boxes of ``size`` vertices consecutive in Z order and reaches of
    ``reaches`` cells (uniform)."""
    blocks = _morton(v, side / 4.0)[: size * count].reshape(count, size)
    reach = side * np.random.default_rng(seed).uniform(*reaches, count)
    return v[blocks].min(axis=1), v[blocks].max(axis=1), reach


def test_rows_cut_to_the_reach_keep_every_source(spot):
    """With the rows of cells cut to the reach (``_row_span``), ``_sources_many`` still gives,
    box after box, exactly the vertices within each box's reach (brute force over all
    vertices), in the order of the cells (sorted by cell code, then by the cells' own order),
    with their gaps to the box (tol 1e-12), for boxes of 4 and 64 vertices at reaches of 0.5
    to 4 cells, where the corners of the old search's cube of rows are cut. Break tried:
    each row's x-y gap measured from its cells' low corners only (``hi`` = ``lo``):
    vertices of the rows beside the box are missed and this fails."""
    v = np.asarray(spot.vertices, np.float64)
    side = 0.5 * float(descriptor_radius(spot, CROP_SMOOTH))
    order, table = _cells(v, side)
    rank = np.empty(len(v), np.int64)
    rank[order] = np.arange(len(v))  # each vertex's place in the cells' order
    for size in (4, 64):
        low, high, reach = _boxes(v, side, 24, seed=3, size=size)
        src, gap2, box = _sources_many(v, order, table, (low, high), side, reach)
        for b in range(len(low)):
            gap = np.maximum(np.maximum(low[b] - v, v - high[b]), 0.0)
            inside = np.flatnonzero(np.sum(gap * gap, axis=1) < reach[b] ** 2)
            mine = src[box == b]
            assert np.array_equal(mine, inside[np.argsort(rank[inside], kind="stable")])
            assert np.max(np.abs(gap2[box == b] - np.sum(gap[mine] ** 2, axis=1))) < 1e-12


def test_rows_beyond_the_reach_are_left_out(spot):
    """``_row_span`` empties the rows whose x-y gap to the box is at least the reach and
    shortens the others along z: for boxes of 4 vertices at reaches of 1.5 to 3 cells (the
    passes' cells are half their reach), at most 85 % of the cells of the old search's cube
    of rows remain (measured 78 %), and no row over the box is emptied. Break tried: every
    row kept whole (its span the cube's z range): 100 %, fails."""
    v = np.asarray(spot.vertices, np.float64)
    side = 0.5 * float(descriptor_radius(spot, CROP_SMOOTH))
    _, (codes, grid_low, dims) = _cells(v, side)
    low, high, reach = _boxes(v, side, 24, seed=4, size=4, reaches=(1.5, 3.0))
    cube = [
        np.floor((c + sign * reach[:, None]) / side).astype(np.int64) - grid_low
        for c, sign in ((low, -1.0), (high, 1.0))
    ]
    first, last = np.maximum(cube[0], 0), np.minimum(cube[1], dims - 1)
    over = [np.floor(c / side).astype(np.int64) - grid_low for c in (low, high)]
    kept = whole = 0
    for b in range(len(low)):
        i, j = np.meshgrid(
            np.arange(first[b, 0], last[b, 0] + 1), np.arange(first[b, 1], last[b, 1] + 1)
        )
        i, j = i.ravel(), j.ravel()
        at = np.full(len(i), b)
        z_first, z_last = _row_span(i, j, at, (low, high), reach, side, grid_low, first, last)
        kept += np.sum(np.maximum(z_last - z_first + 1, 0))
        whole += len(i) * (last[b, 2] - first[b, 2] + 1)
        inside = (i >= over[0][b, 0]) & (i <= over[1][b, 0])
        inside &= (j >= over[0][b, 1]) & (j <= over[1][b, 1])
        assert inside.any() and np.all(z_last[inside] >= z_first[inside])
    assert kept < 0.85 * whole


def _reference_pairs(v, radius):
    """The smoother's pairs and kernel written out directly (sessions 9-16's code): every
    pair nearer than ``radius`` (the k-d tree's order), window (1 - d^2/r^2)^2 times a
    Gaussian of sigma r / 2."""
    from scipy.spatial import cKDTree

    pairs = cKDTree(v).query_pairs(radius, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d2 = np.sum((v[i] - v[j]) ** 2, axis=1)
    keep = d2 < radius * radius
    i, j, d2 = i[keep], j[keep], d2[keep]
    return i, j, (1.0 - d2 / radius**2) ** 2 * np.exp(-d2 / (2.0 * (radius / 2.0) ** 2))


def test_pairs_within_are_the_smoothers(spot):
    """``pairs_within`` (the one-radius path of ``residual_smoother`` since session 17, and
    so of the smooth part's operators) gives every pair within the radius, in the k-d tree's
    order, with the kernel written out (tol 1e-12); ``smooth_operators`` smooths with it, and
    takes a ``known`` kernel of its outer radius as it is. Break tried: the kernel's sigma r
    instead of r / 2 (``-0.5 * q`` in ``_pair_kernel``): the kernels differ by up to 0.15 and
    this fails."""
    v = np.asarray(spot.vertices, np.float64)
    rho = float(descriptor_radius(spot, CROP_SMOOTH))
    for radius in (0.25 * rho, 0.5 * rho):
        i0, j0, k0 = _reference_pairs(v, radius)
        i, j, k = pairs_within(v, radius)
        assert np.array_equal(i, i0) and np.array_equal(j, j0)
        assert np.max(np.abs(k - k0)) < 1e-12
        old = residual_smoother(spot, radius)
        assert np.array_equal(old.i, i0) and np.max(np.abs(old.k - k0)) < 1e-12
    ops = smooth_operators(spot, rho, *CROP_SMOOTH.smooth)
    outer = CROP_SMOOTH.smooth[1] * rho
    i0, j0, k0 = _reference_pairs(v, outer)
    assert np.array_equal(ops.outer.i, i0) and np.max(np.abs(ops.outer.k - k0)) < 1e-12
    shared = residual_smoother(spot, outer)
    assert smooth_operators(spot, rho, *CROP_SMOOTH.smooth, known=(outer, shared)).outer is shared
    assert (
        smooth_operators(spot, rho, *CROP_SMOOTH.smooth, known=(0.9 * outer, shared)).outer
        is not shared
    )


def test_smooth_evidence_builds_its_kernel_and_residual_once(spot, monkeypatch):
    """``local_evidence`` with ``CROP_SMOOTH`` (highpass 0.25 and an outer kernel at 0.25 rho)
    builds the one kernel once, not twice, and takes the residual once per mask, not once per
    factor of rho (four here); the results themselves are checked by the smooth part's tests
    (tests/test_crop_smooth.py, tests/test_local_smooth.py). Breaks tried: ``known`` not passed
    (two kernels), the residual taken inside the loop over factors (four)."""
    from meshmark_jax.carriers import local, local_samples, local_smooth

    built, taken = [], []
    real_smoother, real_residual = local_samples.residual_smoother, local._residual

    def smoother(mesh, radius):
        built.append(radius)
        return real_smoother(mesh, radius)

    def residual(*args):
        taken.append(1)
        return real_residual(*args)

    monkeypatch.setattr(local_samples, "residual_smoother", smoother)
    monkeypatch.setattr(local_smooth, "residual_smoother", smoother)
    monkeypatch.setattr(local, "_residual", residual)
    evidence = local.local_evidence(spot, CROP_SMOOTH)
    assert len(evidence) == len(CROP_SMOOTH.search_factors) == 4
    assert len(built) == 1 and len(taken) == 1
