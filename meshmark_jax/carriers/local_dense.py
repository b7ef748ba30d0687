"""The dense descriptor pass at one radius or a few, without its host loop (session 16 part 2).

``descriptor_sums(..., method="auto")`` (here since this session) takes this pass for up to
``local_kernel.DENSE_RADII`` radii: the exact windowed Gaussians, evaluated densely (one
radius: ``local_kernel._single_sums``; several: ``local_kernel._dense_sums``, the fine and
coarse kernels of each radius and the first radius's y y^T). It serves the crop mode's
five factors of one rho (``carriers="crop-0.5"``: ``local_centre.patches_at`` /
``frames_at``) and the crop-chain mode's smooth part (``crop.CROP_SMOOTH``, four factors,
through ``local_units.shape_descriptors``).

Session 15 took the blocks of ``local_kernel.TARGETS`` targets one by one on the host
(each its sources by ``local_kernel._sources`` and its chunks of 1,024 sources) and
dispatched each block's chunks one call at a time: on igea cropped 30 %, 1,470 blocks and
3.95 s of a 5.5 s pass in those dispatches. Here the pass is the per-vertex pass's loop
(``local_adaptive._adaptive_pass``, session 16): groups of ``local_adaptive.GROUP`` blocks
prepared at once (``local_kernel._sources_many``), their sources in items of
``local_adaptive.ITEM_SOURCES``, ``local_adaptive.ITEMS`` items a dispatch of one compiled
shape, a group's sums read back once the next is dispatched, each block's items added in
float64. Only the kernel differs: ``_dense_sums`` in a loop of ``DENSE_BATCH`` items a step
within each dispatch (``_item_dense_sums``) at several radii, ``local_adaptive._item_sums``
(``_single_sums`` with every target at the same radius) at one. Every radius in one pass
reads the sources within the largest, as before; the sums equal session 15's up to the
order of float32 additions.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .local_adaptive import _adaptive_pass
from .local_kernel import (
    DENSE_RADII,
    SPLIT,
    _cells,
    _dense_finish,
    _dense_sums,
    _knot_pass,
    _morton,
    _single_finish,
)

__all__ = ["dense_pass", "descriptor_sums"]


#: items a step of ``_item_dense_sums``' loop (``lax.map``'s batch; session 16 part 2)
DENSE_BATCH = 4


@jax.jit
def _item_dense_sums(x, y, w, radii):
    """``local_kernel._dense_sums`` of a dispatch's items, from zero, ``DENSE_BATCH`` items
    a step of a loop compiled into the dispatch (``lax.map``): ``(ITEMS, T, 8 S + 6)``, each
    item's targets ``x`` ``(ITEMS, T, 3)`` against its sources ``y`` ``(ITEMS, ITEM_SOURCES,
    3)`` and areas ``w``, at the S ``radii`` (float32). A ``vmap`` of all ``ITEMS`` at once
    (the per-vertex pass's ``_item_sums``) holds the 2 S kernels of every item, 84 MB at
    five radii, and took 9.6-10.0 s for igea's pass at four radii against 5.8-6.3 s for
    session 15's loop; batches of 2, 4, 8 and 16 items took 4.8-5.0, 4.2-4.4, 4.9 and 5.1 s
    (igea cropped 30 %, load 4, benchmarks/RESULTS-crop-local.md, session 16 part 2)."""
    zero = jnp.zeros((x.shape[1], 8 * radii.shape[0] + 6), jnp.float32)

    def item(one):
        return _dense_sums(zero, *one, radii)

    return jax.lax.map(item, (x, y, w), batch_size=DENSE_BATCH)


def _dense_items(x, y, w, r, *, radii):
    """``_item_dense_sums`` in ``local_adaptive._group_dispatch``'s call (the targets' own
    radii ``r`` unused: every target takes all of ``radii``)."""
    del r
    return _item_dense_sums(x, y, w, radii)


def dense_pass(v, weight, oriented, radii, patches: bool):
    """``descriptor_sums``' dense path: h ``(S, n)`` at the S ``radii``, and
    with ``patches`` the patch means m_{rho/2} and normals n at ``radii[0]``, ``(n, 3)``
    each (``descriptor_sums``' arguments; ``v`` float64)."""
    n, big = len(v), float(np.max(radii))
    one = len(radii) == 1
    sums = {} if one else {"sums": functools.partial(_dense_items, radii=radii.astype(np.float32))}
    acc, tgt, centre = _adaptive_pass(v, weight, oriented, np.full(n, big), **sums)
    finish = _single_finish if one else _dense_finish
    h, mean, normal = finish(acc, oriented[tgt], big if one else radii)
    out = np.empty((len(radii), n))
    out[:, tgt] = h.T
    if not patches:
        return out
    means, normals = np.empty((n, 3)), np.empty((n, 3))
    means[tgt], normals[tgt] = mean + centre, normal
    return out, means, normals


def descriptor_sums(
    v: np.ndarray,
    weight: np.ndarray,
    oriented: np.ndarray,
    radii,
    *,
    patches: bool = False,
    method: str = "auto",
):
    """h_i at each radius rho of ``radii`` (``local_units`` module docstring), ``(S, n)``.

    Args:
        v: ``(n, 3)`` positions.
        weight: ``(n,)`` vertex areas.
        oriented: ``(n, 3)`` unit vertex normals that orient the least-variance axis.
        radii: S values of rho; the normal is that of the first (rho/2 kernel).
        patches: also return each vertex's patch mean m_{rho/2} and normal n at
            ``radii[0]``, ``(n, 3)`` each (``local_centre``: the residual's local centre);
            not with the knots.
        method: ``"dense"``: the kernels evaluated exactly (``_single_sums`` at one radius,
            ``_dense_sums`` at several: two matrix products a radius and chunk);
            ``"knots"``: one pass through the knots for all radii (sessions 8-14's path for
            several radii); ``"auto"`` (default): dense up to ``DENSE_RADII`` radii (the
            crop mode's five factors, session 15), else the knots.
    """
    v = np.asarray(v, np.float64)
    radii = np.asarray([float(r) for r in radii])
    if method not in ("auto", "dense", "knots"):
        raise ValueError(f"method must be 'auto', 'dense' or 'knots', got {method!r}")
    dense = method == "dense" or (method == "auto" and len(radii) <= DENSE_RADII)
    if patches and not dense:
        raise ValueError("patches need the dense kernels")
    if dense:  # exact kernels: no knots, no scatter (session 9 part 2, session 15)
        return dense_pass(v, weight, oriented, radii, patches)
    big = float(radii.max())
    order, table = _cells(v, big / SPLIT)
    blocks = _morton(v, big / 8.0)
    return _knot_pass(v, weight, oriented, radii, order, table, blocks)
