"""The dense descriptor pass at one radius or a few, without its host loop (session 16 part 2).

``local_kernel.descriptor_sums(..., method="auto")`` takes this pass for up to
``local_kernel.DENSE_RADII`` radii: the exact windowed Gaussians, evaluated densely (one
radius: ``local_kernel._single_sums``; several: ``local_kernel._dense_sums``, the fine and
coarse kernels of each radius and the first radius's y y^T). It serves the crop mode's
five factors of one rho (``carriers="crop-0.5"``: ``local_centre.patches_at`` /
``frames_at``) and the crop-chain mode's smooth part (``crop.CROP_SMOOTH``, four factors,
through ``local_units.shape_descriptors``).

Session 15 took the blocks of ``local_kernel.TARGETS`` targets one by one on the host
(each its sources by ``local_kernel._sources`` and its chunks of ``DENSE_SOURCES``) and
dispatched each block's chunks one call at a time: on igea cropped 30 %, 1,470 blocks and
3.95 s of a 5.5 s pass in those dispatches. Here the pass is the per-vertex pass's loop
(``local_adaptive._adaptive_pass``, session 16): groups of ``local_adaptive.GROUP`` blocks
prepared at once (``local_kernel._sources_many``), their sources in items of
``local_adaptive.ITEM_SOURCES``, ``local_adaptive.ITEMS`` items a dispatch of one compiled
shape, a group's sums read back once the next is dispatched, each block's items added in
float64. Only the kernel differs: a ``vmap`` of ``_dense_sums`` (``_item_dense_sums``) at
several radii, ``local_adaptive._item_sums`` (``_single_sums`` with every target at the
same radius) at one. Every radius in one pass reads the sources within the largest, as
before; the sums equal session 15's up to the order of float32 additions.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .local_adaptive import _adaptive_pass
from .local_kernel import _dense_finish, _dense_sums, _single_finish

__all__ = ["dense_pass"]


@jax.jit
def _item_dense_sums(x, y, w, radii):
    """``local_kernel._dense_sums`` of a dispatch's items at once (``vmap``, from zero):
    ``(ITEMS, T, 8 S + 6)``, each item's targets ``x`` ``(ITEMS, T, 3)`` against its sources
    ``y`` ``(ITEMS, ITEM_SOURCES, 3)`` and areas ``w``, at the S ``radii`` (float32)."""
    zero = jnp.zeros((x.shape[1], 8 * radii.shape[0] + 6), jnp.float32)
    return jax.vmap(_dense_sums, in_axes=(None, 0, 0, 0, None))(zero, x, y, w, radii)


def _dense_items(x, y, w, r, *, radii):
    """``_item_dense_sums`` in ``local_adaptive._group_dispatch``'s call (the targets' own
    radii ``r`` unused: every target takes all of ``radii``)."""
    del r
    return _item_dense_sums(x, y, w, radii)


def dense_pass(v, weight, oriented, radii, patches: bool):
    """``local_kernel.descriptor_sums``' dense path: h ``(S, n)`` at the S ``radii``, and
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
