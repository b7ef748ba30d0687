"""Both carriers of one key tested together (experimental, asked for by name only).

``detect_either`` runs the default detector (``meshmark_jax.detect``: the polar-angle
intervals) and the surface carrier's (``detect_surface``) on the same mesh for the same key,
and combines their p-values by the weighted Bonferroni rule

.. math::

    p = \\min\\big(1,\\ \\min(p_I / w,\\ p_S / (1 - w))\\big),

w = ``weight``. Each of p_I and p_S is itself a bound on its false-alarm probability under
the null (a mesh that does not carry this key's mark), so by the union bound

.. math::

    P(p \\le \\alpha) \\le P(p_I \\le w \\alpha) + P(p_S \\le (1 - w) \\alpha) \\le \\alpha,

whatever the dependence between the two statistics: the combined p-value is exact in the same
sense as each of its parts. The price is a stricter level for each carrier (at w = 1/2,
alpha / 2 each: about 0.1 in z at 1e-6).

A mesh marked by both (``embed_pair``: ``mm.embed`` at ``Params(reach=PAIR_REACH)``, then
``embed_surface``, each with the key) is then detected when either mark survives: the interval
carrier where vertices are kept (simplification subsets, cropping with the frame search), the
surface carrier where the surface is re-sampled (re-meshing, re-scanning, SDF extraction).
Both detectors test the default detector's candidate frames against added geometry
(``search``; ``surface_search`` for the surface carrier).

**The pair's strength.** ``PAIR_REACH = 3``: the interval mark moves only tail vertices within
3 thresholds (``Params.reach``), about half the default's MRMS, so that with the surface mark
at its default amplitude (2.2e-4 of the diagonal) the pair stays within MRMS 0.02 % of the
diagonal. Chosen on fish and dilo (benchmarks/RESULTS-resampling.md, session 8: bunny
0.0177 %, horse 0.0147 %; session 9 over keys).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from ..core.errors import MeshmarkError
from ..core.mesh import Mesh
from ..core.params import Params
from ..detection.candidates import combine_p
from ..detection.detect import Detection, detect
from ..embedding.embed import embed
from .surface import SurfaceDetection, detect_surface, embed_surface
from .surface_cells import SurfaceCells

__all__ = [
    "PAIR_REACH",
    "EitherDetection",
    "combine_p_values",
    "detect_either",
    "embed_pair",
    "pair_params",
]

#: ``Params.reach`` of the pair's interval mark (module docstring).
PAIR_REACH = 3.0


class EitherDetection(NamedTuple):
    """Result of ``detect_either``.

    Attributes:
        p_value: the weighted Bonferroni bound (module docstring).
        watermarked: ``p_value <= alpha``.
        carrier: which part gave ``p_value``: ``"intervals"`` or ``"surface"``.
        weight: w, the intervals' share of alpha.
        alpha: the decision level.
        intervals: the default detector's ``Detection``.
        surface: the surface carrier's ``SurfaceDetection``.
    """

    p_value: float
    watermarked: bool
    carrier: str
    weight: float
    alpha: float
    intervals: Detection
    surface: SurfaceDetection


def combine_p_values(p_intervals: float, p_surface: float, weight: float = 0.5) -> tuple:
    """``(p, carrier)``: min(1, min(p_I / w, p_S / (1 - w))) and the part that gave it."""
    if not 0.0 < weight < 1.0:
        raise MeshmarkError(f"weight must lie in (0, 1), got {weight!r}")
    p, best = combine_p(np.array([p_intervals, p_surface], np.float64), [weight, 1.0 - weight])
    return float(p), ("intervals", "surface")[int(best)]


def detect_either(
    mesh: Mesh,
    key,
    params: Params | None = None,
    settings: SurfaceCells | None = None,
    *,
    weight: float = 0.5,
    search: str | bool = "robust",
) -> EitherDetection:
    """Test ``mesh`` for ``key``'s mark on either carrier (module docstring).

    Args:
        mesh: the suspect mesh.
        key: the key.
        params: the default detector's settings (``Params()``); its ``alpha`` is the level.
        settings: the surface carrier's (``SurfaceCells()``).
        weight: the intervals' share w of alpha, in (0, 1).
        search: the frame search of both (``detect``'s argument; the surface carrier reads
            ``"crop"`` as ``"robust"``: it has no crop search).

    Returns:
        ``EitherDetection``.
    """
    params = params or Params()
    if not 0.0 < weight < 1.0:
        raise MeshmarkError(f"weight must lie in (0, 1), got {weight!r}")
    intervals = detect(mesh, key, params, search=search)
    surface = detect_surface(mesh, key, settings, alpha=params.alpha, search=search)
    p_value, carrier = combine_p_values(intervals.p_value, surface.p_value, weight)
    return EitherDetection(
        p_value, p_value <= params.alpha, carrier, float(weight), params.alpha, intervals, surface
    )


def pair_params(params: Params | None = None) -> Params:
    """The pair's interval settings: ``params`` (``Params()``) with ``reach = PAIR_REACH``."""
    return dataclasses.replace(params or Params(), reach=PAIR_REACH)


def embed_pair(mesh: Mesh, key, settings: SurfaceCells | None = None, **embed_options) -> Mesh:
    """Mark ``mesh`` with both carriers for ``key`` (module docstring); detect with
    ``detect_either(marked, key)``.

    The interval mark first (``mm.embed`` with ``pair_params()``: ``Params(reach=3)``), then
    the surface mark on the result (``embed_surface``, ``SurfaceCells()``). ``reach`` acts on
    the embedding only, so ``detect_either`` reads the interval part with ``Params()``.

    Args:
        mesh: a valid mesh.
        key: the key (``Key``, passphrase, 32 raw bytes or integer).
        settings: the surface carrier's (``SurfaceCells()``).
        **embed_options: passed to ``mm.embed`` (``method``, ``check``, ``progress``).

    Returns:
        ``Mesh``: the marked mesh, same faces.
    """
    intervals = embed(mesh, key, pair_params(), **embed_options)
    return embed_surface(intervals, key, settings)
