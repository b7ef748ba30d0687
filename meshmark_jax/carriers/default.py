"""The default mark: the interval carrier and the surface carrier of one key, as ``mm.embed``
and ``mm.detect`` call them (release 0.5.0: the surface mark in the whitened frame, which
survives non-uniform scale and shear; 0.4.0's pair by name, ``"pair-0.4"``).

**Why two carriers.** The paper's interval mark (``embedding.embed`` / ``detection.detect``)
lives in the vertex list: it survives whatever keeps most of the vertices (simplification,
noise, smoothing, quantisation, the frame search's crops and added geometry) and dies when the
surface is sampled anew (re-meshing, re-scanning, SDF extraction). The surface mark
(``carriers.surface``) is a smooth field of the direction that any re-sampling inherits, but it
needs a mesh dense enough to carry its cells. So the default embeds both where the surface mark
takes, and the default detector tests both (benchmarks/RESULTS-resampling.md, sessions 9-10).

**Why whitened** (0.5.0; issue 21, benchmarks/RESULTS-stretch.md, sessions 12-13). Both
carriers' frames are invariant to similarities only: a stretch of a few percent along any axis
(a click in a slicer or a modelling tool) erases 0.4.0's pair. The surface mark written in the
mesh's whitened frame (``surface_affine``: the mesh whitened by its solid's volume
covariance, which undoes any affine map up to a rotation, and that rotation fixed by the
solid's fourth moments, ``solid_axes``) is read back after non-uniform scale 1.05 / 1.10 and
shear 0.05 chained with rotation, 50 % simplification and noise (horse and bunny 15/15, 0.4.0's
pair 3/15 each).

**Embedding** (``embed``, ``carriers="auto"``, the default):
``pair_affine_embed.choose_pair_affine``. The interval mark goes in at a reach
(``Params.reach``) of 3, 2 or 1.5, the first that keeps the pair within MRMS 0.02 % of the
diagonal, then the surface mark: the whitened one (``"surface-affine"``) where the input's
whitened gap is at least ``surface_affine.MIN_WHITENED_GAP`` (0.1), else the plain one
(``"surface"``). Where the surface part reads z < ``pair_embed.PAIR_MIN_SURFACE_Z`` on the
result (a mesh too small or holed for its cells), the result is the interval mark alone at
full strength, bit-identical to ``embed(..., carriers="intervals")``. The ladder, the
self-check and ``refine`` are ``pair_embed.pair_ladder``'s, shared with 0.4.0's pair.
``carriers="intervals"`` is the interval mark alone (the 0.3 default); ``"pair"`` keeps the
whitened pair even where the self-check fails; ``"pair-0.4"`` writes 0.4.0's pair
(``pair_embed.choose_pair``: the plain surface mark, with the self-check).

**Detection** (``detect`` / ``detect_many`` / ``scan``, ``carriers="auto"``, the default):
``pair_affine.detect_pair_affine``: the interval part and the surface parts the suspect's own
whitened gap selects (the whitened one, the plain one, or both in the band around the
embedding's threshold), combined by the weighted Bonferroni rule with weights 1/k over the k
parts: the p-value stays a bound on the false-alarm probability whatever the parts'
dependence, since which parts are tested is a function of the suspect alone. The result is
the interval detector's ``Detection`` with ``p_value`` the combined bound, ``z`` the z whose
one-test bound equals it (where p = 1, the winning part's own z if negative, else 0:
``one_test_z``), ``watermarked`` the decision, ``carrier`` the part that gave p
(``"intervals"``, ``"surface-affine"`` or ``"surface"``), ``carriers_tested`` k (2 or 3) and
``surface_z`` the best surface part's own z; every other field is the interval part's.
``carriers="all"`` tests the intervals and both surface variants always (``surface="both"``,
k = 3: a blind test of either kind of mark). ``carriers="pair-0.4"`` is 0.4.0's detector
(``combined.detect_either``, w = 1/2, ``carriers_tested = 2``): a 0.4.0 mark on a mesh of
whitened gap >= 0.14 is read by its interval part alone under ``"auto"`` (its plain surface
part is not tested there), so a 0.4.0 record selects ``"pair-0.4"``
(``carriers_of_record``). ``carriers="intervals"`` tests the interval carrier alone, as 0.3
did. An interval mark in the affine frame (``Params(frame="affine")``) is read by 0.4.0's
detector under ``"auto"`` and ``"all"``, as before (the whitened pair's detector reads the
interval part in its own frame).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.analysis import Analysis
from ..core.errors import MarkNotTakenError, MeshmarkError
from ..core.keys import Key, LabelledIntervals
from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..core.score import decide
from ..detection.detect import Detection, DetectionBatch
from ..detection.detect import detect as detect_intervals
from ..detection.detect import detect_many as detect_many_intervals
from ..detection.search import search_mode
from .combined import combine_p_values, detect_either, one_test_z, shared_inputs
from .pair_affine import detect_pair_affine, detect_pair_affine_many
from .records import carriers_of_record
from .surface_cells import SurfaceCells, surface_labels_many
from .surface_search import score_candidates, surface_candidates

__all__ = [
    "DETECT_CARRIERS",
    "EMBED_CARRIERS",
    "PairAffinePart",
    "SurfacePart",
    "carriers_of_record",
    "detect",
    "detect_many",
    "embed",
    "embed_report",
    "one_test_z",
    "scan",
    "self_check",
]

#: ``embed``'s ``carriers``: the whitened pair where its surface mark takes (default), the
#: interval mark alone, the whitened pair always, 0.4.0's pair or a crop mode (by name).
EMBED_CARRIERS = ("auto", "intervals", "pair", "pair-0.4", "crop", "crop-0.5", "crop-chain")
#: ``detect``'s ``carriers``: the whitened pair's parts by the suspect's gap (default), the
#: interval carrier alone, 0.4.0's detector (by name), every part (both surface variants), or
#: the crop mode's (the whitened pair's parts and the local part, ``crop``).
DETECT_CARRIERS = ("auto", "intervals", "pair-0.4", "all", "crop", "crop-0.5", "crop-chain")
#: the crop modes (``crop.CROP_MODES``: today's local settings, 0.5.0's, and today's with the
#: smooth part, ``crop.CROP_SMOOTH_MODES``)
CROP = ("crop", "crop-0.5", "crop-chain")
#: ``detect_many``'s ``method`` values (``detection.detect.detect_many``'s).
DETECT_MANY_METHODS = ("auto", "sorted", "vmap")
#: the intervals' share w of alpha in the combined test (``combined.combine_p_values``).
WEIGHT = 0.5


def _check_choice(carriers: str, allowed: tuple) -> None:
    if carriers not in allowed:
        raise MeshmarkError(f"unknown carriers {carriers!r} (one of {', '.join(allowed)})")


def embed_report(
    mesh: Mesh,
    key: Key | str | bytes | int,
    params: Params | None = None,
    *,
    method: str = "rule",
    carriers: str = "auto",
    config=None,
    progress: Callable | None = None,
    check: bool = True,
    refine: bool = False,
):
    """``embed`` with what it did: the marked mesh, the interval part's reach, the MRMS
    (``None`` for the interval mark alone), the surface part's z and the marks carried
    (``pair_affine_embed.PairAffineEmbedding`` for ``"auto"`` / ``"pair"``, with the
    whitened gap; ``pair_embed.PairEmbedding`` for ``"intervals"`` / ``"pair-0.4"``; the
    CLI writes ``carriers`` into the mark record)."""
    from ..embedding.embed import embed as embed_intervals  # not on the detection path
    from .pair_affine_embed import choose_pair_affine
    from .pair_embed import PAIR_MIN_SURFACE_Z, PairEmbedding, choose_pair

    _check_choice(carriers, EMBED_CARRIERS)
    key = Key.from_secret(key)
    options = {"method": method, "config": config, "progress": progress}
    if carriers == "intervals":
        if refine:
            raise MeshmarkError("refine applies to the surface mark: not with carriers='intervals'")
        marked = embed_intervals(mesh, key, params, check=check, **options)
        return PairEmbedding(marked, (params or Params()).reach, None, None, ("intervals",))
    if carriers in CROP:
        from .crop import crop_mode
        from .crop_embed import choose_crop

        if refine:
            raise MeshmarkError(f"refine is not offered with carriers={carriers!r}")
        local, smooth = crop_mode(carriers)
        return choose_crop(mesh, key, local, smooth=smooth, params=params, check=check, **options)
    forced = carriers == "pair"
    choose = choose_pair if carriers == "pair-0.4" else choose_pair_affine
    chosen = choose(
        mesh,
        key,
        params=params,
        min_surface_z=None if forced else PAIR_MIN_SURFACE_Z,
        refine=refine,
        check=check,
        **options,
    )
    # a pair kept by the self-check reads surface z >= PAIR_MIN_SURFACE_Z (p far below any
    # alpha), so only a forced pair needs the detector's word
    if check and forced:
        self_check(chosen.mesh, key, params, carriers=chosen.carriers)
    return chosen


def embed(
    mesh: Mesh,
    key: Key | str | bytes | int,
    params: Params | None = None,
    *,
    method: str = "rule",
    carriers: str = "auto",
    config=None,
    progress: Callable | None = None,
    check: bool = True,
    refine: bool = False,
) -> Mesh:
    """Embed the key's watermark; returns a new ``Mesh`` (same vertex order and faces, unless
    ``refine`` refined it).

    Args:
        mesh: the mesh to protect (not modified).
        key: the owner's key or secret.
        params: the interval mark's settings (``Params()``); the pair lowers its ``reach``.
        method: the interval mark's ``"rule"`` (G1/G2, default) or ``"optimized"``.
        carriers: ``"auto"`` (default: the interval mark and the whitened surface mark
            where the surface mark takes, module docstring), ``"intervals"`` (the interval
            mark alone, as 0.3), ``"pair"`` (the whitened pair always) or ``"pair-0.4"``
            (0.4.0's pair: the plain surface mark).
        config, progress, check: as for ``embedding.embed.embed``; ``check`` also runs the
            default detector on a pair.
        refine: where the surface mark does not take on the mesh as given and its faces are
            uneven (an adaptive mesh whose mean edge is fine: ``pair_embed.refinable``),
            split its faces that are large as seen from the centre and mark that
            (``pair_embed.pair_ladder``): the same surface, more vertices (dilo: +15 %,
            whitened surface z 13.7, re-meshed 11.3; 0.4.0's plain pair about 16), and then
            the surface mark survives re-meshing and re-scanning there too. Off by default,
            since the result then has other vertices and faces than the input.

    Raises:
        MeshGeometryError: the mesh cannot carry the interval mark.
        MarkNotTakenError: ``check`` and the detector does not find the mark.
    """
    return embed_report(
        mesh,
        key,
        params,
        method=method,
        carriers=carriers,
        config=config,
        progress=progress,
        check=check,
        refine=refine,
    ).mesh


def _combined(det: Detection, p: float, carrier: str, z_surface: float, alpha: float):
    """The interval part's ``Detection`` with the combined p-value ``p`` and the part that
    gave it (``detect_either``'s; module docstring)."""
    return det._replace(
        z=float(one_test_z(p, det.z, z_surface, carrier)),
        p_value=p,
        watermarked=bool(p <= alpha),
        carrier=carrier,
        carriers_tested=2,
        surface_z=float(z_surface),
    )


def _surface(carriers: str) -> str:
    """``detect_pair_affine``'s ``surface`` for ``carriers``: all three parts for ``"all"``."""
    return "both" if carriers == "all" else "auto"


def _reads_0_4(carriers: str, params: Params) -> bool:
    """Whether ``carriers`` is read by 0.4.0's detector (``combined.detect_either``): by name
    (``"pair-0.4"``), or an interval mark in the affine frame (``Params(frame="affine")``),
    which the whitened pair's detector does not read."""
    return carriers == "pair-0.4" or params.frame == "affine"


def detect(
    mesh: Mesh | Analysis,
    key: Key | str | bytes | int,
    params: Params | None = None,
    *,
    search: str | bool = "robust",
    carriers: str = "auto",
) -> Detection:
    """Detect one key's watermark in a suspect mesh (blind: no original needed).

    Args:
        mesh: the suspect mesh (an ``Analysis`` is the interval carrier's alone).
        key: the owner's key (or a secret for ``Key.from_secret``).
        params: the interval carrier's settings (``detection.detect.detect``).
        search: which frames and candidate surfaces every part tests (``"robust"``).
        carriers: ``"auto"`` (default: the whitened pair's parts, chosen by the suspect's
            whitened gap, combined exactly), ``"all"`` (the intervals and both surface
            variants always), ``"pair-0.4"`` (0.4.0's detector: the intervals and the plain
            surface part) or ``"intervals"`` (module docstring).

    Returns:
        ``Detection`` (module docstring for the fields of the combined test).
    """
    _check_choice(carriers, DETECT_CARRIERS)
    params = params or Params()
    if carriers == "intervals" or isinstance(mesh, Analysis):
        return detect_intervals(mesh, key, params, search=search)
    if _reads_0_4(carriers, params):
        both = detect_either(mesh, key, params, weight=WEIGHT, search=search)
        return _combined(both.intervals, both.p_value, both.carrier, both.surface.z, params.alpha)
    if carriers in CROP:  # the local carrier holds its embedder: not imported by default
        from .crop import crop_mode, detect_crop

        local, smooth = crop_mode(carriers)
        found = detect_crop(mesh, key, params, local, smooth=smooth, search=search, early=True)
        return found.detection
    return detect_pair_affine(mesh, key, params, search=search, surface=_surface(carriers))


def detect_many(
    mesh: Mesh | Analysis,
    keys,
    params: Params | None = None,
    *,
    chunk: int | None = None,
    method: str = "auto",
    search: str | bool = "robust",
    pad: bool = True,
    carriers: str = "auto",
) -> DetectionBatch:
    """``detect`` for many keys at once: the interval carrier's ``detect_many`` and each
    surface part's evidence once, one product for all keys (``pair_affine.
    detect_pair_affine_many``; ``"pair-0.4"``: the plain surface carrier's, ``SurfacePart``),
    combined per key as in ``detect``. ``keys`` as stacked ``LabelledIntervals``, or an
    ``Analysis``, test the interval carrier alone (the surface carrier needs the keys and
    the mesh). ``method`` and ``pad`` choose the interval part's implementation."""
    _check_choice(carriers, DETECT_CARRIERS)
    params = params or Params()
    options = {"chunk": chunk, "method": method, "search": search, "pad": pad}
    alone = isinstance(keys, LabelledIntervals) or isinstance(mesh, Analysis)
    if carriers == "intervals" or alone:
        return detect_many_intervals(mesh, keys, params, **options)
    keys = [Key.from_secret(k) for k in keys]
    if not keys:
        raise MeshmarkError("detect_many needs at least one key")
    if not _reads_0_4(carriers, params):
        if method not in DETECT_MANY_METHODS:  # refused as the interval carrier refuses it
            raise MeshmarkError(f"unknown detect_many method {method!r} (auto, sorted, vmap)")
        if carriers in CROP:
            from .crop import crop_mode, detect_crop_many

            local, smooth = crop_mode(carriers)
            return detect_crop_many(mesh, keys, params, local, smooth=smooth, **options)
        surface = _surface(carriers)
        return detect_pair_affine_many(mesh, keys, params, surface=surface, **options)
    shared = None
    if search_mode(search) != "off" and params.frame != "affine":  # candidates found once
        analyses, shared = shared_inputs(mesh, params)
        options["analyses"] = analyses
    base = detect_many_intervals(mesh, keys, params, **options)
    return SurfacePart(keys, params.alpha)(mesh, base, search, shared)


class SurfacePart:
    """The surface carrier's half of ``detect_many`` for fixed keys: ``part(mesh, batch,
    search)`` turns the interval carrier's ``DetectionBatch`` of those keys into the
    combined one (module docstring). The keys' labels are drawn once, so a scan
    (``detection.scan``, its ``finish``) sends them to its workers with the intervals;
    picklable.
    """

    def __init__(self, keys, alpha: float, settings: SurfaceCells | None = None):
        self.settings = settings or SurfaceCells()
        self.labels = surface_labels_many([Key.from_secret(k) for k in keys], self.settings)
        self.alpha = float(alpha)

    def __call__(
        self, mesh: Mesh, base: DetectionBatch, search="robust", shared=None
    ) -> DetectionBatch:
        """``shared``: ``combined.shared_inputs``'s surface part for ``mesh`` (the mesh
        validated and its candidates found there), or None."""
        if shared is None:
            validate_mesh(mesh)
        found = surface_candidates(mesh, self.settings, search, shared=shared)
        hit = score_candidates(found, self.labels)
        p, carrier = combine_p_values(base.p_value, hit.p_value, WEIGHT)  # all keys at once
        return base._replace(
            z=one_test_z(p, base.z, hit.z, carrier),
            p_value=p,
            watermarked=decide(p, np.maximum(base.n_intervals, hit.n_cells), self.alpha),
            carrier=carrier,
            carriers_tested=2,
            surface_z=np.asarray(hit.z, np.float64),
        )


class PairAffinePart:
    """The whitened pair's detector for fixed keys as ``detection.scan``'s ``finish``:
    ``part(mesh, None, search)`` is ``detect_pair_affine_many(mesh, keys, params,
    search=search, surface=surface)``. ``whole``: it computes the interval part itself (on
    the candidates it shares with the surface parts), so ``scan_file`` does not run the
    interval carrier's ``detect_many`` first; picklable (the keys, not their schedules, are
    sent to the workers).
    """

    whole = True

    def __init__(self, keys, params: Params | None = None, surface: str = "auto"):
        self.keys = [Key.from_secret(k) for k in keys]
        self.params = params or Params()
        self.surface = surface

    def __call__(self, mesh: Mesh, base=None, search="robust") -> DetectionBatch:
        return detect_pair_affine_many(
            mesh, self.keys, self.params, search=search, surface=self.surface
        )


def scan(paths, keys, params: Params | None = None, *, carriers: str = "auto", **options):
    """``detection.scan.scan`` with the default detector for every key: the whitened pair's
    (``carriers="auto"``, default, or ``"all"``: ``PairAffinePart``), 0.4.0's
    (``"pair-0.4"``: ``SurfacePart``) or the intervals alone. ``options``: ``scan``'s
    (``workers``, ``scheduler``, ``progress``, ``search``)."""
    from ..detection.scan import NamedKey
    from ..detection.scan import scan as scan_intervals

    _check_choice(carriers, DETECT_CARRIERS)
    params = params or Params()
    keys = list(keys)
    finish = None
    if carriers != "intervals" and keys:
        bare = [k.key if isinstance(k, NamedKey) else k for k in keys]
        if _reads_0_4(carriers, params):
            finish = SurfacePart(bare, params.alpha)
        elif carriers in CROP:
            from .crop import CropPart, crop_mode

            finish = CropPart(bare, params, *crop_mode(carriers))
        else:
            finish = PairAffinePart(bare, params, _surface(carriers))
    return scan_intervals(paths, keys, params, finish=finish, **options)


def self_check(
    marked: Mesh, key: Key | str | bytes | int, params: Params | None = None, *, carriers="auto"
) -> Detection:
    """``embedding.embed.self_check`` for the marks ``carriers`` names (``embed_report``'s
    ``carriers`` tuple, or one of ``DETECT_CARRIERS``): the interval mark alone is checked as
    0.3 checked it, a pair with the detector its record selects (``carriers_of_record``: the
    whitened pair's for ``("intervals", "surface-affine")``, 0.4.0's for ``("intervals",
    "surface")``), in the frame it was made in (``search="off"``).

    Raises:
        MarkNotTakenError: not detected (the exception carries the ``Detection``).
    """
    from ..embedding.embed import self_check as check_intervals

    if not isinstance(carriers, str):
        carriers = carriers_of_record({"carriers": carriers})
    if carriers == "intervals":
        return check_intervals(marked, key, params)
    det = detect(marked, key, params, search="off", carriers=carriers)
    if not det.watermarked:
        raise MarkNotTakenError(
            f"the pair of marks did not take (self-check: combined z = {det.z:.2f}, the "
            f"surface part's z = {det.surface_z:.2f})",
            det,
        )
    return det
