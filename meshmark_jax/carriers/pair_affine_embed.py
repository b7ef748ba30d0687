"""The embedding of the pair with the whitened surface mark, the default embedding of 0.5.0
(``carriers.default.embed``; issue 21, benchmarks/RESULTS-stretch.md, sessions 12-13): the
interval mark and, where the mesh's whitened frame is well determined, the surface mark in
that frame. Its detector is ``pair_affine.detect_pair_affine``. The reach ladder, MRMS budget,
first look, refinement and self-check are ``pair_embed.pair_ladder``'s, the one home shared
with 0.4.0's pair (``pair_embed.choose_pair``).

**Embedding** (``embed_pair_affine`` / ``choose_pair_affine``). The interval mark at the
pair's reach (``pair_embed.pair_params``, ``PAIR_REACHES`` until the pair fits
``PAIR_MAX_MRMS_PCT``), then the surface mark: ``surface_affine.embed_surface_affine``
(``"surface-affine"``) where the input's whitened gap ``(l1 - l2) / l1`` is at least
``MIN_WHITENED_GAP`` and the whitening accepts the mesh, else ``surface.embed_surface``
(``"surface"``, the 0.4.0 pair's); ``carriers`` in the result names which, for the mark
record. The self-check (``PAIR_MIN_SURFACE_Z``, the variant written, plain mesh) falls back to
the interval mark alone at full strength, as ``pair_embed.choose_pair`` does. The embedding
imports ``pair_embed`` (an embedder); the detector imports neither.
"""

from __future__ import annotations

from typing import NamedTuple

from ..core.errors import MeshGeometryError
from ..core.mesh import Mesh
from ..core.params import Params
from .pair_embed import (
    PAIR_MAX_MRMS_PCT,
    PAIR_MIN_SURFACE_Z,
    PLAIN_SURFACE,
    SurfaceMark,
    pair_ladder,
)
from .surface_affine import (
    MIN_WHITENED_GAP,
    detect_surface_affine,
    embed_surface_affine,
    whitened_gaps,
)
from .surface_cells import SurfaceCells

__all__ = [
    "AFFINE_SURFACE",
    "PairAffineEmbedding",
    "choose_pair_affine",
    "embed_pair_affine",
    "surface_mark",
    "surface_variant",
]


class PairAffineEmbedding(NamedTuple):
    """Result of ``choose_pair_affine``: ``pair_embed.PairEmbedding``'s fields and ``gap``.

    Attributes:
        mesh: the marked mesh.
        reach: the interval mark's ``Params.reach`` (``inf``: the interval mark alone).
        mrms_pct: the result's MRMS (% of the diagonal; None if not measured).
        surface_z: the surface part's z on the pair, plain mesh (None if not checked).
        carriers: ``("intervals", "surface-affine")``, ``("intervals", "surface")`` (the
            whitened frame refused the mesh) or ``("intervals",)`` (the self-check failed).
        gap: the input's whitened gap (l1 - l2) / l1 (0 where it cannot be whitened).
        refined: the input was refined before marking (``refine=True``), as
            ``PairEmbedding.refined``.
    """

    mesh: Mesh
    reach: float
    mrms_pct: float | None
    surface_z: float | None
    carriers: tuple
    gap: float
    refined: bool = False


def surface_variant(mesh: Mesh) -> tuple[str, float]:
    """``(variant, gap)``: ``"surface-affine"`` where the whitened gap of ``mesh`` is at least
    ``MIN_WHITENED_GAP``, else ``"surface"`` (also where the mesh cannot be whitened, gap
    0): the embedding's choice, from the mesh alone."""
    try:
        gap = float(whitened_gaps(mesh)[0])
    except MeshGeometryError:
        return "surface", 0.0
    return ("surface-affine" if gap >= MIN_WHITENED_GAP else "surface"), gap


def _mark_affine(mesh: Mesh, key, settings) -> Mesh:
    return embed_surface_affine(mesh, key, settings, min_gap=None)


def _read_affine(mesh: Mesh, key, settings) -> float:
    return float(detect_surface_affine(mesh, key, settings, search="off").z)


#: The whitened surface mark, as ``pair_embed.pair_ladder`` writes and reads it.
AFFINE_SURFACE = SurfaceMark("surface-affine", _mark_affine, _read_affine)


def surface_mark(mesh: Mesh) -> tuple[SurfaceMark, float]:
    """``(mark, gap)``: the surface mark ``surface_variant`` picks on ``mesh`` (``AFFINE_SURFACE``
    or ``pair_embed.PLAIN_SURFACE``) and the gap it read; the choice of every pair that writes
    the default's surface mark (``choose_pair_affine``, ``crop_embed.choose_crop``)."""
    variant, gap = surface_variant(mesh)
    return (AFFINE_SURFACE if variant == "surface-affine" else PLAIN_SURFACE), gap


def choose_pair_affine(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    *,
    params: Params | None = None,
    max_mrms_pct: float | None = PAIR_MAX_MRMS_PCT,
    min_surface_z: float | None = PAIR_MIN_SURFACE_Z,
    refine: bool = False,
    **embed_options,
) -> PairAffineEmbedding:
    """The pair with the surface variant ``surface_variant`` picks on the input (module
    docstring; the default embedding of 0.5.0, ``carriers.default.embed``).

    Args and the ladder: ``pair_embed.choose_pair``'s (``pair_embed.pair_ladder`` is the one
    home of both): ``max_mrms_pct`` (None: ``PAIR_REACH`` alone, MRMS not measured),
    ``min_surface_z`` (None: no self-check, the pair always), ``refine`` (an adaptive mesh
    on which the surface mark does not take is refined first: ``pair_embed.refinable``) and
    ``embed_options`` (``embedding.embed.embed``'s: ``method``, ``config``, ``progress``,
    ``check``).
    """
    surface, gap = surface_mark(mesh)
    chosen = pair_ladder(
        mesh,
        key,
        surface,
        settings,
        params=params,
        max_mrms_pct=max_mrms_pct,
        min_surface_z=min_surface_z,
        refine=refine,
        **embed_options,
    )
    return PairAffineEmbedding(*chosen[:5], gap=gap, refined=chosen.refined)


def embed_pair_affine(mesh: Mesh, key, settings: SurfaceCells | None = None, **options) -> Mesh:
    """``choose_pair_affine(...).mesh``: the marked mesh (same faces)."""
    return choose_pair_affine(mesh, key, settings, **options).mesh
