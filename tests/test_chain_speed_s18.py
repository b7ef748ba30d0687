"""Session 18: the crop-chain detection's host work made faster without changing what it reads
(benchmarks/RESULTS-crop-chain.md, "Session 18"): each block's sources copied into its items
block by block (``local_adaptive._fill_items``), each block's item sums added by rank
(``local_adaptive._block_sums``) and the gap test's bounds repeated over each box's run
(``local_kernel._gap2``). Each path against the one it replaced, on the bundled spot."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.carriers.crop import CROP_SMOOTH
from meshmark_jax.carriers.local_adaptive import (
    GROUP,
    ITEM_SOURCES,
    _block_sums,
    _group_items,
)
from meshmark_jax.carriers.local_kernel import SPLIT, TARGETS, _cells, _morton, _sources_many
from meshmark_jax.carriers.local_units import descriptor_radius, vertex_areas


@pytest.fixture(scope="module")
def spot():
    return mm.load_mesh(mm.bundled_mesh_path())


def _group(spot):
    """The first group of the smooth part's dense pass on spot (its largest radius)."""
    v = np.asarray(spot.vertices, np.float64)
    rho = np.full(len(v), 1.0612 * float(descriptor_radius(spot, CROP_SMOOTH)))
    side = float(np.median(rho)) / SPLIT
    order, table = _cells(v, side)
    tgt = _morton(v, float(np.median(rho)) / 8.0)[: GROUP * TARGETS]
    return v, vertex_areas(spot), rho, tgt, order, table, side


def test_items_filled_block_by_block_are_the_slot_scatter(spot):
    """``_group_items``' sources, copied into their items block by block, are session 17's
    arrays bit for bit: each source written to its block's first item's first slot plus its
    rank in the block, its position about the block's centre rounded from float64, zeros in
    the padding (exact equality: the same float64 differences rounded once). Break tried:
    each block's copy starting one slot late (``at + 1``): fails."""
    v, weight, rho, tgt, order, table, side = _group(spot)
    x, r, y, w, items, centre = _group_items(v, weight, rho, tgt, order, table, side)
    blocks = len(items)
    full = np.concatenate([tgt, np.full(blocks * TARGETS - len(tgt), tgt[-1])])  # as there
    pos = v[full].reshape(blocks, TARGETS, 3)
    reach = rho[full].reshape(blocks, TARGETS).max(axis=1)
    box = (pos.min(axis=1), pos.max(axis=1))
    src, _, box = _sources_many(v, order, table, box, side, reach)
    per = np.bincount(box, minlength=blocks)
    slot = np.arange(len(src)) + np.repeat(
        (np.cumsum(items) - items) * ITEM_SOURCES - (np.cumsum(per) - per), per
    )
    y0 = np.zeros((len(y) * ITEM_SOURCES, 3), np.float32)
    w0 = np.zeros(len(y) * ITEM_SOURCES, np.float32)
    y0[slot] = v[src] - np.repeat(centre, per, axis=0)
    w0[slot] = weight[src]
    assert items.max() >= 2  # some block fills more than one item
    assert np.array_equal(y, y0.reshape(y.shape))
    assert np.array_equal(w, w0.reshape(w.shape))


def test_block_sums_by_rank_are_each_blocks_items_added_in_order():
    """``_block_sums`` adds each block's float32 items in float64, item after item: equal to
    a loop over each block's items (exact: the same additions in the same order), and to
    ``np.add.reduceat``'s sums, which session 17 took, within 1e-12 of the sum of their
    sizes (reduceat adds a long segment in another order: the last bits differ), for blocks
    of 1 to 40 items and a block of one item after the longest. Break tried: the second
    items left out (ranks from 2): fails."""
    rng = np.random.default_rng(18)
    items = np.concatenate([rng.integers(1, 41, 60), [40, 1]])
    parts = rng.standard_normal((int(items.sum()), 8, 5)).astype(np.float32)
    got = _block_sums(parts, items)
    start = np.cumsum(items) - items
    for b, (s, k) in enumerate(zip(start, items, strict=True)):
        want = parts[s].astype(np.float64)
        for q in range(1, k):
            want = want + parts[s + q]
        assert np.array_equal(got[b], want)
    old = np.add.reduceat(parts, start, axis=0, dtype=np.float64)
    scale = np.add.reduceat(np.abs(parts), start, axis=0, dtype=np.float64)
    assert np.max(np.abs(got - old) / scale) < 1e-12


def test_every_mask_reads_at_one_padded_size(spot, monkeypatch):
    """``local.local_evidence`` pads every mask's sorted structures to one size, the bucket of
    the most valid vertices (the plain reading's), so the band's readings share its compiled
    statistics: on spot cropped 30 % the smooth part's band leaves fewer vertices, in a
    smaller bucket where each mask took its own, and the z of every factor and mask for three
    keys is as with each mask's own bucket (tol 1e-5: float32 statistics of the same counts).
    Break tried: the size left out (each mask's own bucket): the sizes differ, fails."""
    from meshmark_jax import attacks
    from meshmark_jax.carriers import local

    cut = attacks.crop(spot, 0.3, axis=0, side="low")
    keys = [20, 21, 22]
    shared = local.local_evidence(cut, CROP_SMOOTH)
    sizes = {int(sm.theta.values.shape[0]) for sm in shared}
    built = local.sorted_mesh
    monkeypatch.setattr(local, "sorted_mesh", lambda t, d, ok, size=None: built(t, d, ok))
    own = local.local_evidence(cut, CROP_SMOOTH)
    monkeypatch.undo()
    assert len({int(sm.theta.values.shape[0]) for sm in own}) == 2  # two buckets before
    assert len(sizes) == 1 and sizes == {max(int(sm.theta.values.shape[0]) for sm in own)}
    a = local.detect_local_many(cut, keys, CROP_SMOOTH, evidence=shared)
    b = local.detect_local_many(cut, keys, CROP_SMOOTH, evidence=own)
    assert a.z_factors.shape == (3, 8)  # four factors x two masks
    assert np.max(np.abs(np.asarray(a.z_factors) - np.asarray(b.z_factors))) < 1e-5
