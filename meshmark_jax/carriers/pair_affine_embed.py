"""The embedding of the pair with the whitened surface mark (experimental, by name only;
issue 21, benchmarks/RESULTS-stretch.md, session 12): the interval mark and, where the mesh's
whitened frame is well determined, the surface mark in that frame. Its detector is
``pair_affine.detect_pair_affine``. The same reach ladder, MRMS budget and self-check as
``pair_embed``, so that ``carriers.default`` can be pointed at it.

**Embedding** (``embed_pair_affine`` / ``choose_pair_affine``). The interval mark at the
pair's reach (``pair_embed.pair_params``, ``PAIR_REACHES`` until the pair fits
``PAIR_MAX_MRMS_PCT``), then the surface mark: ``surface_affine.embed_surface_affine``
(``"surface-affine"``) where the input's whitened gap ``(l1 - l2) / l1`` is at least
``MIN_WHITENED_GAP`` and the whitening accepts the mesh, else ``surface.embed_surface``
(``"surface"``, the 0.4.0 pair's); ``carriers`` in the result names which, for the mark
record. The self-check (``PAIR_MIN_SURFACE_Z``, the variant written, plain mesh) falls back to
the interval mark alone at full strength, as ``pair_embed.choose_pair`` does.
"""

from __future__ import annotations

from typing import NamedTuple

from ..core.errors import MeshGeometryError
from ..core.mesh import Mesh
from ..core.params import Params
from .surface import detect_surface, embed_surface
from .surface_affine import (
    MIN_WHITENED_GAP,
    detect_surface_affine,
    embed_surface_affine,
    whitened_gaps,
)
from .surface_cells import SurfaceCells

__all__ = [
    "PairAffineEmbedding",
    "choose_pair_affine",
    "embed_pair_affine",
    "surface_variant",
]


class PairAffineEmbedding(NamedTuple):
    """Result of ``choose_pair_affine`` (``pair_embed.PairEmbedding``'s fields).

    Attributes:
        mesh: the marked mesh.
        reach: the interval mark's ``Params.reach`` (``inf``: the interval mark alone).
        mrms_pct: the result's MRMS (% of the diagonal; None if not measured).
        surface_z: the surface part's z on the pair, plain mesh (None if not checked).
        carriers: ``("intervals", "surface-affine")``, ``("intervals", "surface")`` (the
            whitened frame refused the mesh) or ``("intervals",)`` (the self-check failed).
        gap: the input's whitened gap (l1 - l2) / l1 (0 where it cannot be whitened).
    """

    mesh: Mesh
    reach: float
    mrms_pct: float | None
    surface_z: float | None
    carriers: tuple
    gap: float


def surface_variant(mesh: Mesh) -> tuple[str, float]:
    """``(variant, gap)``: ``"surface-affine"`` where the whitened gap of ``mesh`` is at least
    ``MIN_WHITENED_GAP``, else ``"surface"`` (also where the mesh cannot be whitened, gap
    0): the embedding's choice, from the mesh alone."""
    try:
        gap = float(whitened_gaps(mesh)[0])
    except MeshGeometryError:
        return "surface", 0.0
    return ("surface-affine" if gap >= MIN_WHITENED_GAP else "surface"), gap


def _surface_mark(variant: str, mesh: Mesh, key, settings) -> Mesh:
    if variant == "surface-affine":
        return embed_surface_affine(mesh, key, settings, min_gap=None)
    return embed_surface(mesh, key, settings)


def _surface_z(variant: str, mesh: Mesh, key, settings) -> float:
    if variant == "surface-affine":
        return float(detect_surface_affine(mesh, key, settings, search="off").z)
    return float(detect_surface(mesh, key, settings, search="off").z)


#: ``choose_pair_affine``'s defaults: ``pair_embed``'s constants (read there lazily: this
#: module's detection half imports no embedder).
_PAIR_DEFAULT = object()


def choose_pair_affine(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    *,
    params: Params | None = None,
    max_mrms_pct=_PAIR_DEFAULT,
    min_surface_z=_PAIR_DEFAULT,
    **embed_options,
) -> PairAffineEmbedding:
    """The pair with the surface variant ``surface_variant`` picks (module docstring).

    Args and the ladder: as ``pair_embed.choose_pair``: ``max_mrms_pct``
    (``PAIR_MAX_MRMS_PCT`` if omitted; None: ``PAIR_REACH`` alone, MRMS not measured) and
    ``min_surface_z`` (``PAIR_MIN_SURFACE_Z`` if omitted; None: no self-check).
    """
    from ..embedding.embed import embed  # not on the detection path
    from ..metrics.report import distortion_report
    from .pair_embed import PAIR_MAX_MRMS_PCT, PAIR_MIN_SURFACE_Z, PAIR_REACHES, pair_params

    budget = PAIR_MAX_MRMS_PCT if max_mrms_pct is _PAIR_DEFAULT else max_mrms_pct
    floor = PAIR_MIN_SURFACE_Z if min_surface_z is _PAIR_DEFAULT else min_surface_z
    variant, gap = surface_variant(mesh)
    base = params or Params()

    def alone(z):
        marked = embed(mesh, key, params, **embed_options)
        return PairAffineEmbedding(marked, base.reach, None, z, ("intervals",), gap)

    if floor is not None:  # a first look, the surface mark alone: does it take here?
        first = _surface_z(variant, _surface_mark(variant, mesh, key, settings), key, settings)
        if first < floor:
            return alone(first)
    mrms_pct = surface_z = None
    for reach in PAIR_REACHES if budget is not None else PAIR_REACHES[:1]:
        inner = pair_params(params, reach=min(reach, base.reach))
        intervals = embed(mesh, key, inner, **{**embed_options, "check": False})
        pair = _surface_mark(variant, intervals, key, settings)
        if floor is not None:
            surface_z = _surface_z(variant, pair, key, settings)
            if surface_z < floor:
                return alone(surface_z)
        if budget is None:
            break
        mrms_pct = float(distortion_report(mesh, pair)["mrms_pct"])
        if mrms_pct <= budget:
            break
    return PairAffineEmbedding(pair, reach, mrms_pct, surface_z, ("intervals", variant), gap)


def embed_pair_affine(mesh: Mesh, key, settings: SurfaceCells | None = None, **options) -> Mesh:
    """``choose_pair_affine(...).mesh``: the marked mesh (same faces)."""
    return choose_pair_affine(mesh, key, settings, **options).mesh
