"""The crop mode's embedding (opt-in, by name: ``mm.embed(..., carriers="crop")``; issue 22,
benchmarks/RESULTS-crop-local.md, sessions 13-14). Its detector is ``crop.detect_crop``.

**The layout** (session 13's "local pair", section 5; the surface mark now the default's,
whitened where the mesh fixes a whitened frame). ``choose_crop`` writes the local mark
(``local.embed_local`` with ``crop.CROP_LOCAL``) and then the surface mark, the variant
``pair_affine_embed.surface_variant`` picks on the input (``"surface-affine"`` or
``"surface"``), at ``CROP_SURFACE``'s amplitude 1.8e-4 of the diagonal (the default's 2.2e-4
less a fifth, so that the local mark goes in at full strength within MRMS 0.02 % on the
bunny; the surface mark reads z 13-16 unattacked, far over the 5.2 a decision at 1e-6
needs). The interval mark is not written: in session 13's measurements every attack of the
pair's table was carried by the surface part, and the budget cannot hold three marks at
strength.

**The ladder and the self-check** are ``pair_embed.pair_ladder``'s, with the local mark as its
first mark (``pair_embed.BaseMark``): the local reach (``Params.reach`` of the local rule)
steps down ``CROP_REACHES`` (inf, 3, 2, 1.5) until the pair fits MRMS 0.02 %, and where the
surface mark does not take (z below ``pair_embed.PAIR_MIN_SURFACE_Z`` at first look or on a
pair: small or holed meshes), the fallback is the interval mark at full strength (as the
default's) followed by the local mark on the same reach ladder. ``CropEmbedding.carriers``
names the marks written, for the mark record: ``("local", "surface-affine")``, ``("local",
"surface")`` or ``("intervals", "local")``.

The local units are computed once, on the input, and every rung marks the same units (the
rule's moves are far below rho: ``local.embed_local``). Refinement is not offered: the units
belong to the input's vertices.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..embedding.embed import embed
from .crop import CROP_LOCAL
from .local import embed_local, local_frame
from .local_units import LocalUnits
from .pair_affine_embed import AFFINE_SURFACE, surface_variant
from .pair_embed import (
    PAIR_MAX_MRMS_PCT,
    PAIR_MIN_SURFACE_Z,
    PLAIN_SURFACE,
    BaseMark,
    PairEmbedding,
    pair_ladder,
)
from .surface_cells import SurfaceCells

__all__ = [
    "CROP_REACHES",
    "CROP_SURFACE",
    "CropEmbedding",
    "choose_crop",
]

#: The surface mark's settings in the crop mode (module docstring).
CROP_SURFACE = SurfaceCells(amplitude=1.8e-4)
#: The local mark's reaches, tried in order until the result fits the budget.
CROP_REACHES = (math.inf, 3.0, 2.0, 1.5)


class CropEmbedding(NamedTuple):
    """Result of ``choose_crop``.

    Attributes:
        mesh: the marked mesh (same faces).
        reach: the local mark's reach (``Params.reach`` of its rule).
        mrms_pct: the result's MRMS, % of the diagonal (None where not measured).
        surface_z: the surface part's z on the result, plain mesh (None where not checked).
        carriers: the marks written (module docstring).
        gap: the input's whitened gap (l1 - l2) / l1 (0 where it cannot be whitened).
    """

    mesh: Mesh
    reach: float
    mrms_pct: float | None
    surface_z: float | None
    carriers: tuple
    gap: float


def _local_base(source: Mesh, local: LocalUnits, max_mrms_pct) -> BaseMark:
    """The local mark as ``pair_ladder``'s first mark, on the input's units (computed once),
    and its fallback: the interval mark at full strength, then the local mark climbing
    ``CROP_REACHES`` until the result fits ``max_mrms_pct`` against ``source``."""
    from ..metrics.report import distortion_report  # not on the detection path

    theta, centres = local_frame(source, local)

    def mark(mesh, key, params, reach, options):
        inner = dataclasses.replace(params or Params(), reach=reach)
        return embed_local(mesh, key, local, inner, coordinate=theta, centres=centres)

    def alone(mesh, key, params, surface_z, options):
        intervals = embed(mesh, key, params, **options)  # its own self-check, as the default's
        reaches = CROP_REACHES if max_mrms_pct is not None else CROP_REACHES[:1]
        mrms = None
        for reach in reaches:
            marked = mark(intervals, key, params, reach, options)
            if max_mrms_pct is None:
                break
            mrms = float(distortion_report(source, marked)["mrms_pct"])
            if mrms <= max_mrms_pct:
                break
        return PairEmbedding(marked, reach, mrms, surface_z, ("intervals", "local"))

    return BaseMark("local", CROP_REACHES, mark, alone)


def choose_crop(
    mesh: Mesh,
    key,
    local: LocalUnits | None = None,
    settings: SurfaceCells | None = None,
    *,
    params: Params | None = None,
    max_mrms_pct: float | None = PAIR_MAX_MRMS_PCT,
    min_surface_z: float | None = PAIR_MIN_SURFACE_Z,
    **embed_options,
) -> CropEmbedding:
    """Mark ``mesh`` for ``key`` with the crop mode's marks (module docstring).

    Args:
        mesh: a valid mesh.
        key: the key (each carrier draws its labels in its own domain).
        local: the local carrier's settings (``crop.CROP_LOCAL``; the detector must use the
            same).
        settings: the surface carrier's (``CROP_SURFACE``).
        params: the interval mark's settings (``Params()``: the fallback's, and b,
            min_vertices and H of the local rule); each rung replaces the local rule's reach.
        max_mrms_pct: the budget (None: the first reach alone, MRMS not measured).
        min_surface_z: the self-check's level (None: the surface mark always).
        **embed_options: ``embedding.embed.embed``'s (``method``, ``config``, ``progress``,
            ``check``) for the fallback's interval mark.

    Returns:
        ``CropEmbedding``.

    Raises:
        MeshGeometryError: the mesh has no usable local unit for this key.
    """
    validate_mesh(mesh)
    variant, gap = surface_variant(mesh)
    surface = AFFINE_SURFACE if variant == "surface-affine" else PLAIN_SURFACE
    chosen = pair_ladder(
        mesh,
        key,
        surface,
        settings or CROP_SURFACE,
        params=params,
        max_mrms_pct=max_mrms_pct,
        min_surface_z=min_surface_z,
        base=_local_base(mesh, local or CROP_LOCAL, max_mrms_pct),
        **embed_options,
    )
    return CropEmbedding(*chosen[:5], gap=gap)
