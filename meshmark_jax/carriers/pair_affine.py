"""The pair with the whitened surface mark: the interval mark and, where the mesh's whitened
frame is well determined, the surface mark in that frame (experimental, by name only; issue
21, benchmarks/RESULTS-stretch.md, session 12). This module is the
detector, with the same kind of result as ``default.detect``; the embedding is
``pair_affine_embed``.

**Detection** (``detect_pair_affine``). Parts tested, decided from the suspect alone (its
whitened gap g, 0 where it has no solid; never from the key):

- g >= ``GAP_AFFINE_ONLY`` (0.14): intervals and the whitened surface part;
- g < ``GAP_PLAIN_ONLY`` (0.07), or no solid to whiten: intervals and the plain surface part;
- in between (the embedding's threshold 0.1 +- the gap's own noise): all three;
- a suspect whose candidate surfaces include a part of it (its largest component, its main
  part, a component or a group of them: added geometry, a second model, a scene;
  ``detection.candidates``): all three, since the model was marked by its own gap, not the
  whole suspect's (session 13: a foot scan, which takes the plain variant, read z 6.4
  instead of 13.1 inside scenes of 5 and 10 models without this);
- ``surface="both"``: all three always (a blind test of either variant, e.g. 0.4.0's marks).

The p-values of the k parts are combined by the weighted Bonferroni rule with weights 1/k
(``detection.candidates.combine_p``). Each part's p is a bound on its false-alarm probability
given the suspect, and which parts are tested is a function of the suspect only, so
``P(p <= alpha) <= sum_k P(p_k <= alpha / k) <= alpha``: exact, as ``combined.detect_either``.
The candidate surfaces and the face table are found once for all parts
(``combined.shared_inputs``). The result is the interval part's ``Detection`` with the
combined p, its one-test z, ``carrier`` the part that gave p (``"intervals"``,
``"surface-affine"`` or ``"surface"``), ``carriers_tested`` k and ``surface_z`` the best
surface part's z, as ``default.detect`` reports.

**Many keys** (``detect_pair_affine_many``): the interval carrier's ``detect_many`` and each
surface part's evidence once, one product for all keys (``surface.many_detection``).

**Speed** (session 13, benchmarks/RESULTS-stretch.md; the results unchanged bit for bit): the
gap is read off the plain candidate's whitened covariance before any regression
(``affine_evidence``), so a suspect under ``GAP_PLAIN_ONLY`` never computes the whitened
evidence; each whitening finds its boundary loops once, from one edge sort shared with the
orientation check (``affine.closed_whitening``), and lets its face table go before the
regression.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import MeshmarkError
from ..core.keys import Key, stack_intervals
from ..core.mesh import Mesh
from ..core.params import Params
from ..core.score import decide
from ..detection.candidates import combine_p
from ..detection.detect import Detection, DetectionBatch, searched_detection
from ..detection.detect import detect as detect_intervals
from ..detection.detect import detect_many as detect_many_intervals
from ..detection.search import search_frames, search_mode
from .affine_evidence import whitened_surface
from .combined import one_test_z, shared_inputs
from .surface import decision_level, many_detection, surface_detection, surface_settings
from .surface_affine import affine_candidates, whitened_settings
from .surface_cells import SurfaceCells
from .surface_search import surface_candidates

__all__ = [
    "GAP_AFFINE_ONLY",
    "GAP_PLAIN_ONLY",
    "SURFACE_PARTS",
    "detect_pair_affine",
    "detect_pair_affine_many",
]

#: At or above this whitened gap of the suspect the plain surface part is not tested.
GAP_AFFINE_ONLY = 0.14
#: Below this (or where the suspect cannot be whitened) the whitened part is not tested.
GAP_PLAIN_ONLY = 0.07
#: ``detect_pair_affine``'s ``surface``: by the suspect's gap (default), or all three parts.
SURFACE_PARTS = ("auto", "both")


def _one_test_z(p, own):
    """``combined.one_test_z`` with the winning part's own z."""
    return one_test_z(p, own, own, "intervals")


def _holds_parts(shared) -> bool:
    """Whether the suspect's candidate surfaces (``combined.shared_inputs``' surface part)
    hold more than the whole mesh and its trimmed surface: its largest component, its main
    part, its sizeable components or groups of them (``detection.candidates``), that is a
    model with other geometry beside it, or a scene."""
    if shared is None:
        return False
    return any(c.name not in ("plain", "trimmed") for c in shared[1])


def _surface_parts(mesh: Mesh, settings, search, shared, surface: str) -> dict:
    """``{part name: SurfaceCandidates}`` of the surface parts to test (module docstring).
    The gap is read off the plain mesh's whitened frame before any regression, so a suspect
    below ``GAP_PLAIN_ONLY`` never computes the whitened evidence (session 13). A suspect
    whose candidates include a part of it (added geometry, a scene) is tested for
    both variants: its model's own gap, not the whole suspect's, decided how it was marked."""
    if _holds_parts(shared):  # other geometry beside the model: either variant may be there
        surface = "both"
    first = whitened_surface(mesh, axes=whitened_settings(settings).axes)
    gap = 0.0 if first is None else first.gap  # no solid: no evidence, eigenvalues 1
    parts = {}
    if surface == "both" or gap >= GAP_PLAIN_ONLY:
        parts["surface-affine"] = affine_candidates(
            mesh, settings, search, shared=shared, first=first
        )
    del first  # a face table not read is not held through the rest
    if surface == "both" or gap < GAP_AFFINE_ONLY:
        parts["surface"] = surface_candidates(mesh, settings, search, shared=shared)
    return parts


def _inputs(mesh, params, settings, search, surface):
    if surface not in SURFACE_PARTS:
        raise MeshmarkError(f"surface must be one of {SURFACE_PARTS}, got {surface!r}")
    params = params or Params()
    if params.frame == "affine":
        raise MeshmarkError("detect_pair_affine reads the interval mark in its own frame")
    analyses, shared = None, None
    if search_mode(search) != "off":
        analyses, shared = shared_inputs(mesh, params)  # validates the mesh
    else:
        from ..core.mesh import validate_mesh

        validate_mesh(mesh)
    return params, surface_settings(settings), analyses, shared


def detect_pair_affine(
    mesh: Mesh,
    key,
    params: Params | None = None,
    settings: SurfaceCells | None = None,
    *,
    search: str | bool = "robust",
    surface: str = "auto",
) -> Detection:
    """Test ``mesh`` for ``key``'s pair (module docstring); a ``Detection``.

    Args:
        mesh: the suspect mesh.
        key: the key.
        params: the interval detector's settings (``Params()``); its ``alpha`` is the level.
        settings: the surface carrier's (``SurfaceCells()``).
        search: the frame search of every part (``detect``'s argument).
        surface: ``"auto"`` (the parts by the suspect's whitened gap) or ``"both"``.
    """
    params, settings, analyses, shared = _inputs(mesh, params, settings, search, surface)
    key = Key.from_secret(key)
    alpha = decision_level(params.alpha)
    found = _surface_parts(mesh, settings, search, shared, surface)
    hits = {name: surface_detection(c, key, settings, alpha) for name, c in found.items()}
    iv = stack_intervals([key], params)
    if search_mode(search) == "off":  # the plain frame alone, as ``detect(search="off")``
        det = detect_intervals(mesh, key, params, search="off")
    else:
        det = searched_detection(search_frames(mesh, iv, params, search, None, analyses), params)
    names = ["intervals", *hits]
    p_parts = np.array([det.p_value] + [h.p_value for h in hits.values()])
    p, best = combine_p(p_parts, np.full(len(names), 1.0 / len(names)))
    p, carrier = float(p), names[int(best)]
    best_surface = min(hits.values(), key=lambda h: h.p_value)
    own = det.z if carrier == "intervals" else hits[carrier].z  # the winning part's z
    return det._replace(
        z=float(_one_test_z(p, own)),
        p_value=p,
        watermarked=bool(
            decide(p, det.n_intervals if own is det.z else hits[carrier].n_cells, alpha)
        ),
        carrier=carrier,
        carriers_tested=len(names),
        surface_z=float(best_surface.z),
    )


def detect_pair_affine_many(
    mesh: Mesh,
    keys,
    params: Params | None = None,
    settings: SurfaceCells | None = None,
    *,
    search: str | bool = "robust",
    surface: str = "auto",
    chunk: int | None = None,
    method: str = "auto",
    pad: bool = True,
) -> DetectionBatch:
    """``detect_pair_affine`` for K keys: the interval carrier's ``detect_many`` (on the shared
    candidates' analyses; ``chunk``, ``method`` and ``pad`` are its) and one product a surface
    part (``surface.many_detection``)."""
    params, settings, analyses, shared = _inputs(mesh, params, settings, search, surface)
    keys = [Key.from_secret(k) for k in keys]
    if not keys:
        raise MeshmarkError("detect_pair_affine_many needs at least one key")
    alpha = decision_level(params.alpha)
    found = _surface_parts(mesh, settings, search, shared, surface)
    hits = {name: many_detection(c, keys, settings, alpha) for name, c in found.items()}
    options = {"chunk": chunk, "search": search, "method": method, "pad": pad}
    if analyses is not None:
        options["analyses"] = analyses
    base = detect_many_intervals(mesh, keys, params, **options)
    names = np.array(["intervals", *hits])
    p_parts = np.stack([np.asarray(base.p_value)] + [h.p_value for h in hits.values()])
    p, best = combine_p(p_parts, np.full(len(names), 1.0 / len(names)))
    z_parts = np.stack([np.asarray(base.z, np.float64)] + [h.z for h in hits.values()])
    rows = np.arange(len(keys))
    surface_best = 1 + np.argmin(p_parts[1:], axis=0)
    n_units = np.stack([np.asarray(base.n_intervals)] + [h.n_cells for h in hits.values()])
    return base._replace(
        z=_one_test_z(p, z_parts[best, rows]),
        p_value=p,
        watermarked=decide(p, n_units[best, rows], alpha),
        carrier=names[best],
        carriers_tested=len(names),
        surface_z=z_parts[surface_best, rows],
    )
