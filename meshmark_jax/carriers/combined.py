"""Both carriers of one key, marked and tested together (the default mark of 0.4.0 is built on
this module: ``carriers.default``).

``detect_either`` runs the interval detector (``detection.detect.detect``: the polar-angle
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

A mesh marked by both (``pair_embed.embed_pair``: the interval mark weakened, then the
surface mark, each with the key) is then detected when either mark survives: the interval
carrier where vertices are kept (simplification subsets, cropping with the frame search), the
surface carrier where the surface is re-sampled (re-meshing, re-scanning, SDF extraction).
Both detectors test the default detector's candidate frames against added geometry
(``search``; ``surface_search`` for the surface carrier); ``detect_either`` resolves the key,
validates the mesh and finds those candidate surfaces once for both (``shared``), and with
``early=True`` stops after the intervals where they decide alone (benchmarks/
RESULTS-resampling.md, session 10, detection speed). This module is the detection half only:
it imports no embedder (the pair's embedding is ``pair_embed``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.analysis import connectivity
from ..core.errors import MeshmarkError
from ..core.keys import Key, stack_intervals
from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..core.score import z_from_p
from ..detection.candidates import combine_p, robust_analyses, robust_candidates
from ..detection.detect import Detection, detect, searched_detection
from ..detection.search import search_frames, search_mode
from .surface import SurfaceDetection, _settings, detect_surface, surface_detection
from .surface_cells import SurfaceCells
from .surface_search import surface_candidates

__all__ = ["EitherDetection", "combine_p_values", "detect_either", "one_test_z"]


class EitherDetection(NamedTuple):
    """Result of ``detect_either``.

    Attributes:
        p_value: the weighted Bonferroni bound (module docstring).
        watermarked: ``p_value <= alpha``.
        carrier: which part gave ``p_value``: ``"intervals"`` or ``"surface"``.
        weight: w, the intervals' share of alpha.
        alpha: the decision level.
        intervals: the interval detector's ``Detection``.
        surface: the surface carrier's ``SurfaceDetection`` (None where ``early`` stopped
            before it).
    """

    p_value: float
    watermarked: bool
    carrier: str
    weight: float
    alpha: float
    intervals: Detection
    surface: SurfaceDetection | None


def combine_p_values(p_intervals, p_surface, weight: float = 0.5) -> tuple:
    """``(p, carrier)``: min(1, min(p_I / w, p_S / (1 - w))) and the part that gave it;
    elementwise for arrays of K keys (``(K,)`` p-values and carrier names), a float and a
    name for scalars."""
    if not 0.0 < weight < 1.0:
        raise MeshmarkError(f"weight must lie in (0, 1), got {weight!r}")
    p, best = combine_p(np.array([p_intervals, p_surface], np.float64), [weight, 1.0 - weight])
    carrier = np.array(("intervals", "surface"))[best]
    if np.ndim(p) == 0:
        return float(p), str(carrier)
    return p, carrier


def detect_either(
    mesh: Mesh,
    key,
    params: Params | None = None,
    settings: SurfaceCells | None = None,
    *,
    weight: float = 0.5,
    search: str | bool = "robust",
    shared: bool = True,
    early: bool = False,
) -> EitherDetection:
    """Test ``mesh`` for ``key``'s mark on either carrier (module docstring).

    Args:
        mesh: the suspect mesh.
        key: the key.
        params: the interval detector's settings (``Params()``); its ``alpha`` is the level.
        settings: the surface carrier's (``SurfaceCells()``).
        weight: the intervals' share w of alpha, in (0, 1).
        search: the frame search of both (``detect``'s argument; the surface carrier reads
            ``"crop"`` as ``"robust"``: it has no crop search).
        shared: with a frame search, build what the two detectors both need once (the
            mesh's validation, its distinct faces, the candidate surfaces
            ``robust_candidates``: ``_shared_parts``); False runs ``detect`` and
            ``detect_surface`` as they are (the same result to rounding; a check).
        early: a sequential test: the intervals first, and where they decide alone
            (p_I <= w alpha) the surface carrier is not run, ``surface`` is None and
            ``p_value`` is the bound min(1, p_I / w), never below the full combination's
            p (a valid p-value, coarser; an unmarked mesh never stops early).

    Returns:
        ``EitherDetection``.
    """
    params = params or Params()
    if not 0.0 < weight < 1.0:
        raise MeshmarkError(f"weight must lie in (0, 1), got {weight!r}")
    key = Key.from_secret(key)  # a passphrase is stretched once, not once a carrier
    if shared and search_mode(search) != "off" and params.frame != "affine":
        interval_part, surface_part = _shared_parts(mesh, key, params, settings, search)
    else:

        def interval_part():
            return detect(mesh, key, params, search=search)

        def surface_part():
            return detect_surface(mesh, key, settings, alpha=params.alpha, search=search)

    if early:
        intervals = interval_part()
        if intervals.p_value <= weight * params.alpha:
            p_value = min(1.0, intervals.p_value / weight)
            return EitherDetection(
                p_value, True, "intervals", float(weight), params.alpha, intervals, None
            )
        surface = surface_part()
    else:  # the surface first: its host work overlaps the analyses JAX computes
        surface = surface_part()
        intervals = interval_part()
    p_value, carrier = combine_p_values(intervals.p_value, surface.p_value, weight)
    return EitherDetection(
        p_value, p_value <= params.alpha, carrier, float(weight), params.alpha, intervals, surface
    )


def shared_inputs(mesh: Mesh, params: Params):
    """What both carriers' frame searches need of ``mesh``, built once: the mesh validated,
    the candidate surfaces (``robust_candidates`` on the distinct faces of ``connectivity``)
    and the interval carrier's analyses of them (``robust_analyses``). Returns
    ``(analyses, surface)``: ``analyses`` for ``search_frames(..., analyses=)`` and
    ``surface = (faces, candidates, norm)`` for ``surface_candidates(..., shared=)``.

    The analyses are dispatched here: JAX computes them asynchronously, so the surface
    carrier's host work (NumPy), called next, overlaps them.
    """
    validate_mesh(mesh)
    conn = connectivity(mesh, params)
    faces = np.asarray(conn.faces, np.int64)
    cands = robust_candidates(mesh.vertices, faces)
    analyses = robust_analyses(mesh, params, conn=conn, candidates=cands)
    norm = analyses.analyses[0].norm  # ``frame.normalise``'s, as ``unit_mesh``'s
    return analyses, (faces, cands, norm)


def _shared_parts(mesh: Mesh, key: Key, params: Params, settings, search):
    """Two calls: ``detect(mesh, key, params, search=search)`` and ``detect_surface(mesh,
    key, settings, params.alpha, search=search)`` on one ``shared_inputs``."""
    settings = _settings(settings)
    analyses, surface = shared_inputs(mesh, params)

    def interval_part():
        iv = stack_intervals([key], params)
        return searched_detection(search_frames(mesh, iv, params, search, None, analyses), params)

    def surface_part():
        evidence = surface_candidates(mesh, settings, search, shared=surface)
        return surface_detection(evidence, key, settings, params.alpha)

    return interval_part, surface_part


#: The pair's embedding, moved to ``carriers.pair_embed`` in session 11 so that detection
#: imports no embedder; reading one of these names here fails with a message naming the new
#: home (as ``_compat`` does for the 0.2 module paths).
_MOVED = frozenset(
    (
        "PAIR_MAX_MRMS_PCT",
        "PAIR_MIN_SURFACE_Z",
        "PAIR_REACH",
        "PAIR_REACHES",
        "PairEmbedding",
        "choose_pair",
        "embed_pair",
        "pair_params",
    )
)


def __getattr__(name: str):
    if name in _MOVED:
        raise AttributeError(
            f"{__name__}.{name} moved to meshmark_jax.carriers.pair_embed.{name} (the "
            "detection half, this module, imports no embedder)"
        )
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def one_test_z(p, z_intervals, z_surface, carrier):
    """The z reported for a combined p (elementwise): the z whose one-test bound is p, or,
    where p = 1 (no evidence for either part), the winning part's own z if negative (0
    otherwise), as for a scene (``parts.detect_scene``). ``default.detect`` and
    ``pair_affine.detect_pair_affine`` report it. Any carrier but ``"intervals"``
    (``"surface"``, ``"surface-affine"``) is a surface part: ``z_surface``."""
    own = np.where(np.asarray(carrier) != "intervals", z_surface, z_intervals)
    return np.where(np.asarray(p) < 1.0, z_from_p(p), np.minimum(own, 0.0))
