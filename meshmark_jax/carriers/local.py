"""The local carrier (experimental, opt-in): units that a crop keeps for vertices away from it.

Units are the key's intervals of a local shape coordinate (``local_units``) instead of the
polar angle of one global frame. The residual each vertex carries is the default scheme's
d_r = r - H r (``analysis``), whose value a crop changes only through the small shift of the
centre, less its local mean, d = d_r - S d_r (``local_units.residual_smoother``, radius
``highpass`` x rho): the descriptor is a curvature, and so is the mean of d_r, so without
this every unit's residuals lean to one side and its tails cannot be emptied (on spot
subdivided, t = 3 degrees: z 2.6 without, 4.7 with, at a sixth of the MRMS). With
``LocalUnits.depth`` > 0 (session 10, experimental) d_r is taken about each vertex's own
centre instead (``local_centre``), which a crop does not move, and the rule moves vertices
along their rays from those centres.

Everything after the units and the residual is the default scheme's: the statistics of
eqs 6-7 and 9-10 (``statistics``), D_w, its conditional null and the p-value bound
(``score``), the G1/G2 rule (``rule``), and the many-key path (``batched``).

**Null.** Given the mesh, the coordinate and the residual are fixed, and the key (through
``local_units.local_key``, its own SHA-256 domain) draws interval positions and fair labels
independent of them, so z is a weighted Rademacher sum at each factor g of rho and
``score.p_value_from_z`` bounds its tail. The detector tries the ``S`` factors of
``LocalUnits.search_factors`` and reports

.. math::

    p_{local} = \\min(1, S \\min_g p_1(z_g))

(Bonferroni over the factors, valid whatever their dependence).

**Combined** (``detect_with_local``): the global detector's p-value p_g (``detect.detect``,
its own frame search included) and p_local, combined by weighted Bonferroni,

.. math::

    p = \\min(1, \\min(p_g / w_g, p_{local} / w_l)), \\qquad w_g + w_l = 1,

so with w = 1/2 each an unattacked mesh pays at most a factor 2 on its better p-value.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np

from ..core.analysis import analyse, connectivity, neighbourhood_operator
from ..core.errors import MeshGeometryError, MeshmarkError
from ..core.keys import LabelledIntervals, stack_intervals
from ..core.mesh import Mesh, validate_mesh
from ..core.padding import padded_size
from ..core.params import Params
from ..core.score import decide, p_value_from_z, z_from_p
from ..core.statistics import Thresholds
from ..detection.batched import MIN_BUCKET, detect_sorted, sorted_mesh
from ..detection.candidates import combine_p
from ..embedding.rule import radial_move, rule_offsets, usable_count
from .local_centre import centre_move, frames_at
from .local_cut import detection_masks
from .local_samples import _centred, _residual, _rim, _samples, _smooth_ops, _smoother
from .local_smooth import smooth_analysis, smooth_move
from .local_units import (
    LocalUnits,
    descriptor_radius,
    local_coordinates,
    local_key,
    local_params,
)

__all__ = [
    "CombinedDetection",
    "LocalDetection",
    "combine_p_values",
    "detect_local",
    "detect_local_many",
    "detect_with_local",
    "embed_local",
    "embed_with_local",
    "local_evidence",
    "local_frame",
]


class LocalDetection(NamedTuple):
    """Result of ``detect_local_many`` (``(K,)`` arrays) or ``detect_local`` (scalars).

    Attributes:
        z: the best z over the factors of rho.
        p_value: min(1, S M p_1(z)), S = factors tried, M masks each (``local_evidence``).
        watermarked: ``p_value <= alpha`` with a usable interval.
        n_intervals: usable intervals at the best factor.
        factor: the factor g of rho that gave ``z``.
        z_factors: ``(..., S M)`` z at every factor (and mask, factor-major).
        alpha: the decision level.
    """

    z: np.ndarray
    p_value: np.ndarray
    watermarked: np.ndarray
    n_intervals: np.ndarray
    factor: np.ndarray
    z_factors: np.ndarray
    alpha: float


class CombinedDetection(NamedTuple):
    """Result of ``detect_with_local``: both carriers' evidence and their exact combination.

    Attributes:
        p_value: min(1, p_global / w_global, p_local / w_local).
        z: ``score.z_from_p(p_value)``, the one-test z of the combined p-value.
        watermarked: ``p_value <= alpha``.
        global_detection: the default detector's ``Detection``.
        local_detection: ``LocalDetection`` (scalars).
        weights: ``(w_global, w_local)``.
        alpha: the decision level.
    """

    p_value: float
    z: float
    watermarked: bool
    global_detection: object
    local_detection: LocalDetection
    weights: tuple
    alpha: float


def _settings(settings) -> LocalUnits:
    if settings is None:
        return LocalUnits()
    if not isinstance(settings, LocalUnits):
        raise MeshmarkError(f"settings must be a LocalUnits, got {type(settings).__name__}")
    return settings


def _intervals(keys, params: Params) -> LabelledIntervals:
    return stack_intervals([local_key(k) for k in keys], params)


def _coordinate_and_centres(mesh: Mesh, settings: LocalUnits, rho=None):
    """theta at rho ``(n,)`` and, with ``settings.depth`` > 0, the residual's centres
    ``(n, 3)`` (``local_centre``) from the same pass of the kernel; else centres None."""
    rho = descriptor_radius(mesh, settings) if rho is None else rho
    if settings.depth == 0:
        return local_coordinates(mesh, settings, [1.0], rho=rho)[0], None
    thetas, centres = frames_at(mesh, settings, [rho])  # one rho, or a rho per vertex
    return thetas[0], centres


def local_frame(mesh: Mesh, settings: LocalUnits | None = None):
    """``(theta (n,), centres (n, 3) or None)``: the units and residual centres that
    ``embed_local`` takes as ``coordinate`` and ``centres`` (one kernel pass)."""
    return _coordinate_and_centres(mesh, _settings(settings))


def embed_local(
    mesh: Mesh,
    key,
    settings: LocalUnits | None = None,
    params: Params | None = None,
    *,
    coordinate=None,
    centres=None,
) -> Mesh:
    """Mark ``mesh`` with the local carrier: ``settings.passes`` G1/G2 passes (eq 5) on the
    local units, each on the previous pass's output; a new mesh, same faces.

    The coordinate is computed once, on the input (the passes move vertices by far less
    than rho), unless ``coordinate`` (``(n,)``, from ``local_coordinate``) is given; so are
    the residual's centres with ``settings.depth`` > 0 (``centres``, ``(n, 3)``), and the
    vertices then move along their rays from them (``local_centre.centre_move``).
    ``params`` gives b, min_vertices and the operator H (``Params()``).

    Raises:
        MeshGeometryError: no usable unit for this key.
    """
    settings = _settings(settings)
    validate_mesh(mesh)
    lp = local_params(settings, params)
    iv = LabelledIntervals(*(a[0] for a in _intervals([key], lp)))
    if coordinate is None or (settings.depth > 0 and centres is None):
        theta, centres = _coordinate_and_centres(mesh, settings)
        theta = theta if coordinate is None else coordinate
    else:
        theta = coordinate
    smoother, rim = _smoother(mesh, settings), _rim(mesh, settings)
    ops = _smooth_ops(mesh, settings, descriptor_radius(mesh, settings))
    conn = connectivity(mesh, lp, for_moves=True)
    thresholds = Thresholds.of(lp)
    vertices = np.array(mesh.vertices, np.float64, copy=True)
    for i in range(settings.passes):
        moved = Mesh(vertices, mesh.faces)
        an = analyse(moved, lp, conn, pad=True)
        if ops is not None:
            an = smooth_analysis(an, vertices, ops)
        elif centres is not None:
            an = _centred(an, vertices, neighbourhood_operator(moved, lp, conn), centres)
        samples = _samples(an, theta, smoother, rim)
        if i == 0 and int(usable_count(samples, iv, thresholds)) == 0:
            raise MeshGeometryError("no usable local unit for this key: nothing to embed")
        delta = rule_offsets(samples, iv, thresholds, lp.target, lp.reach)
        delta = np.asarray(delta, np.float64)[: mesh.n_vertices] * an.norm.scale
        if ops is not None or centres is not None:
            move = smooth_move if ops is not None else centre_move
            vertices = move(vertices, ops if ops is not None else centres, delta)
            continue
        centre = np.asarray(an.frame.center, np.float64) * an.norm.scale + an.norm.offset
        vertices = radial_move(vertices, centre, delta)
    return Mesh(vertices, np.array(mesh.faces, copy=True))


def embed_with_local(
    mesh: Mesh,
    key,
    settings: LocalUnits | None = None,
    params: Params | None = None,
    method: str = "optimized",
) -> Mesh:
    """Both marks with one key. ``method="optimized"`` (the default since session 9 part 2):
    the optimiser's default mark (``embed.embed(..., method="optimized")``, its MRMS
    budget), then ``settings.passes`` local rule passes. Over 5 keys on the bunny and the
    horse this beat the rule's alternation at every crop fraction and in MRMS
    (benchmarks/RESULTS-crop-local.md, session 9 part 2). ``method="rule"``: passes of the
    default rule (``embed.embed``, one pass each) and of the local rule, alternated,
    ``settings.passes`` of each (sessions 7-9).

    The two carriers move the same residuals' tails with independent labels (the local
    labels come from ``local_units.local_key``), so a vertex one carrier pulls out of a tail
    also leaves the other carrier's statistics: the alternation gives each carrier's rule
    the last word on the tails it labels, not a mark as strong as either alone
    (benchmarks/RESULTS-crop-local.md measures both z).
    """
    from ..embedding.embed import embed

    settings = _settings(settings)
    params = params or Params()
    if method not in ("rule", "optimized"):
        raise MeshmarkError(f"method must be 'rule' or 'optimized', got {method!r}")
    theta, centres = _coordinate_and_centres(mesh, settings)
    if method == "optimized":
        marked = embed(mesh, key, params, method="optimized")
        return embed_local(marked, key, settings, params, coordinate=theta, centres=centres)
    one_global = params.__class__(**{**params.__dict__, "passes": 1})
    one_local = LocalUnits(**{**settings.__dict__, "passes": 1})
    out = mesh
    for _ in range(settings.passes):
        out = embed(out, key, one_global, check=False)
        out = embed_local(out, key, one_local, params, coordinate=theta, centres=centres)
    return out


def local_evidence(
    mesh: Mesh, settings: LocalUnits | None = None, params: Params | None = None, *, method="dense"
):
    """The key-independent part of the detection: one ``SortedMesh`` per factor of rho.

    ``method``: with ``settings.depth`` > 0 (the crop mode), how theta at the factors of rho
    and the residual's centres are computed (``local_centre.frames_at``: ``"dense"``, one
    exact pass, session 15; ``"knots"``, sessions 10-14's two passes; checked there).

    Returns:
        a list of S x M ``batched.SortedMesh``, factor-major in the order of
        ``settings.search_factors``, M masks each (``local_cut.detection_masks``: 1, or 2
        with ``cut_either`` where the mesh has a cut).
    """
    settings = _settings(settings)
    validate_mesh(mesh)
    lp = local_params(settings, params)
    conn = connectivity(mesh, lp)  # its operator serves the analysis and the local residual
    an = analyse(mesh, lp, conn, pad=True)
    rho = descriptor_radius(mesh, settings)  # once: the median edge costs 0.4 s on igea
    radii = [rho * float(g) for g in settings.search_factors]
    plain = settings.smooth or settings.depth == 0  # theta from local_coordinates
    # the smoother's pairs (numpy and scipy, on the host) are built in a thread beside the
    # descriptor passes, whose kernels run in XLA's own threads (session 18)
    with ThreadPoolExecutor(max_workers=1) as pool:
        building = pool.submit(_smoother, mesh, settings, rho)
        masks = detection_masks(mesh, settings, rho, _rim(mesh, settings, rho))  # detection
        thetas = local_coordinates(mesh, settings, rho=rho) if plain else None
        if not plain:  # the residual about local centres: theta at every factor and the
            # centres from one pass (local_centre.frames_at, session 15)
            thetas, centres = frames_at(mesh, settings, radii, method)
        smoother = building.result()
    if settings.smooth:  # the band of the surface's smoothings (local_smooth), its kernel at
        # highpass x rho built once (the smoother's)
        known = None if smoother is None else (settings.highpass * rho, smoother)
        ops = _smooth_ops(mesh, settings, radii[0], known)
        an = smooth_analysis(an, np.asarray(mesh.vertices, np.float64), ops)
    elif settings.depth > 0:
        op = neighbourhood_operator(mesh, lp, conn)
        an = _centred(an, np.asarray(mesh.vertices, np.float64), op, centres)
    n = mesh.n_vertices  # the residual once per mask: it does not depend on theta
    residuals = [_residual(an, n, smoother, rim) for rim in masks]
    samples = [
        _samples(an, theta, smoother, rim, residual)
        for theta in thetas
        for rim, residual in zip(masks, residuals, strict=True)
    ]
    # one padded size for every mask (session 18): the band's readings take the plain
    # reading's bucket, so they share its compiled statistics (igea cropped 30 %: two
    # programs fewer to trace and load a part in a cold process; the counts are the same,
    # the padding ranking above every vertex)
    size = max(padded_size(int(np.count_nonzero(s.valid)), MIN_BUCKET) for s in samples)
    return [sorted_mesh(s.theta, s.d, s.valid, size=size) for s in samples]


def detect_local_many(
    mesh: Mesh,
    keys,
    settings: LocalUnits | None = None,
    params: Params | None = None,
    alpha: float | None = None,
    evidence=None,
) -> LocalDetection:
    """``detect_local`` for K keys: the coordinate and the sorted structures once per factor,
    then ``batched.detect_sorted`` (the default many-key path) for all keys.

    Args:
        mesh: the suspect mesh.
        keys: a sequence of K keys.
        settings, params: those of the embedding.
        alpha: the decision level (``Params().alpha``, 1e-6, if omitted).
        evidence: ``local_evidence(mesh, settings, params)`` if already computed.
    """
    settings = _settings(settings)
    lp = local_params(settings, params)
    alpha = lp.alpha if alpha is None else float(alpha)
    keys = list(keys)
    if not keys:
        raise MeshmarkError("detect_local_many needs at least one key")
    evidence = evidence if evidence is not None else local_evidence(mesh, settings, params)
    iv = _intervals(keys, lp)
    outs = [detect_sorted(sm, iv, Thresholds.of(lp), params=lp) for sm in evidence]
    z_factors = np.stack([np.asarray(o.z, np.float64) for o in outs], axis=1)  # (K, S)
    counts = np.stack([np.asarray(o.n_intervals) for o in outs], axis=1)
    best = np.argmax(z_factors, axis=1)
    rows = np.arange(len(keys))
    z = z_factors[rows, best]
    p = np.minimum(1.0, len(evidence) * p_value_from_z(z))  # Bonferroni over factors x masks
    n = counts[rows, best]
    masks = len(evidence) // len(settings.search_factors)  # factor-major (local_evidence)
    factor = np.asarray(settings.search_factors, np.float64)[best // masks]
    return LocalDetection(z, p, decide(p, n, alpha), n, factor, z_factors, alpha)


def detect_local(
    mesh: Mesh,
    key,
    settings: LocalUnits | None = None,
    params: Params | None = None,
    alpha: float | None = None,
) -> LocalDetection:
    """Test ``mesh`` for ``key``'s local mark (module docstring); scalar fields."""
    many = detect_local_many(mesh, [key], settings, params, alpha)
    return LocalDetection(
        float(many.z[0]),
        float(many.p_value[0]),
        bool(many.watermarked[0]),
        int(many.n_intervals[0]),
        float(many.factor[0]),
        many.z_factors[0],
        many.alpha,
    )


def combine_p_values(p_global, p_local, weights=(0.5, 0.5)):
    """Weighted Bonferroni: min(1, p_global / w_g, p_local / w_l), elementwise."""
    w_g, w_l = (float(w) for w in weights)
    if not (w_g > 0 and w_l > 0 and abs(w_g + w_l - 1.0) < 1e-12):
        raise MeshmarkError(f"weights must be two positive numbers summing to 1, got {weights}")
    both = np.broadcast_arrays(np.asarray(p_global, np.float64), np.asarray(p_local, np.float64))
    return combine_p(np.stack(both), np.array([w_g, w_l]))[0]


def detect_with_local(
    mesh: Mesh,
    key,
    settings: LocalUnits | None = None,
    params: Params | None = None,
    weights=(0.5, 0.5),
    search="robust",
) -> CombinedDetection:
    """The default detector and the local one on ``mesh``, combined exactly (module docstring).

    Args:
        mesh: the suspect mesh.
        key: the key.
        settings: the local carrier's settings; params: the default scheme's.
        weights: (w_global, w_local), positive, summing to 1.
        search: the default detector's frame search (``detect.detect``'s ``search``).
    """
    from ..detection.detect import detect

    params = params or Params()
    found = detect(mesh, key, params, search=search)
    local = detect_local(mesh, key, settings, params, params.alpha)
    p = float(combine_p_values(found.p_value, local.p_value, weights))
    usable = max(int(found.n_intervals), int(local.n_intervals))
    return CombinedDetection(
        p,
        float(z_from_p(p)),
        decide(p, usable, params.alpha),
        found,
        local,
        tuple(weights),
        params.alpha,
    )
