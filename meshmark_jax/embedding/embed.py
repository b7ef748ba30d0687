"""Embedding (sec. 3.2): the G1/G2 rule of eq 5 (``rule``), or the optimiser (``optimize``).

Moving r_i changes the residual of its neighbours (d_j = r_j - H r_j), and moving vertices
shifts the frame slightly, so the rule runs ``params.passes`` times, each pass recomputing the
frame, d_r and the statistics on the current output: the detector's statistics on the output
mesh are what count.

This is the interval mark's embedding. Since 0.4.0 the package's ``mm.embed`` is
``carriers.default.embed``, which adds the surface mark where the mesh takes it
(``carriers="intervals"`` there is this function alone).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.analysis import Connectivity, analyse, connectivity
from ..core.carrier import INTERVALS, Carrier, one_plan
from ..core.errors import MarkNotTakenError, MeshGeometryError, MeshmarkError
from ..core.keys import Key
from ..core.mesh import Mesh, validate_mesh
from ..core.params import Params
from ..core.progress import Progress
from ..core.statistics import Thresholds
from .rule import carrier_offsets, carrier_usable, radial_move

__all__ = ["embed", "embed_with"]


def embed(
    mesh: Mesh,
    key: Key | str | bytes | int,
    params: Params | None = None,
    *,
    method: str = "rule",
    config=None,
    progress: Callable | None = None,
    check: bool = True,
) -> Mesh:
    """Embed the key's watermark; returns a new ``Mesh`` (same vertices order and faces).

    Args:
        mesh: the mesh to protect (not modified).
        key: the owner's key or secret.
        params: scheme settings; ``Params()`` if omitted (``frame="affine"``: embedded in
            the whitened mesh, ``affine_embed.whitened_embedding``).
        method: ``"rule"`` (G1/G2, default) or ``"optimized"`` (optax against the real
            attacks under an MRMS budget, see ``optimize``).
        config: ``optimize.OptimizeConfig`` for ``method="optimized"`` (default
            ``OptimizeConfig()``); rejected with ``method="rule"``.
        progress: optional callable receiving progress events (None: silent): a
            ``progress.Progress`` per rule pass, an ``optimize.OptimizeCheck`` per optimiser check.
        check: run the detector on the result (``self_check``) and raise
            ``MarkNotTakenError`` if it does not find the mark; False returns the mesh
            whatever the detector says.

    Raises:
        MeshGeometryError: the mesh is unusable (``validate_mesh``) or no labelled interval of
            this key holds ``params.min_vertices`` vertices with residuals of both signs, so
            there is nothing to embed (a mesh this small or regular cannot carry the mark).
        MarkNotTakenError: ``check`` and the detector does not find the mark in the result.
    """
    params = params or Params()
    validate_mesh(mesh)
    key = Key.from_secret(key)
    if config is not None and method != "optimized":
        raise TypeError("config is an optimiser setting: only with method='optimized'")
    if params.frame == "affine":
        return _embed_affine(mesh, key, params, method, config, progress, check)
    if method == "optimized":
        from .optimize import optimize

        out = optimize(mesh, key, params, config, progress).mesh
        if check:
            self_check(out, key, params)
        return out
    if method != "rule":
        raise MeshmarkError(f"unknown embedding method {method!r} (rule, optimized)")
    marked = _embed_rule(mesh, key, params, progress)
    if check:
        self_check(marked, key, params)
    return marked


def _embed_affine(mesh, key, params, method, config, progress, check) -> Mesh:
    """``frame="affine"``: the embedding in the whitened mesh, mapped back (``affine.py``)."""
    from .affine_embed import whitened_embedding

    def run(white, similarity, inner, move):
        if method == "rule":  # the rule's moves: those the whitening asks for (``move``)
            return _embed_rule(white, key, similarity, None, move=move)
        return embed(
            white, key, similarity, method=method, config=inner, progress=progress, check=False
        )

    marked = whitened_embedding(mesh, params, run, method=method, config=config, progress=progress)
    if check:
        self_check(marked, key, params)
    return marked


def self_check(marked: Mesh, key: Key | str | bytes | int, params: Params | None = None):
    """Detect ``key`` in ``marked`` as a suspect would be tested; raise if it is not found.

    Returns:
        The ``Detection`` when the mark is found (``watermarked``).

    Raises:
        MarkNotTakenError: not detected; the message says what may work instead and the
            exception carries the ``Detection``.
    """
    from ..detection.detect import detect

    params = params or Params()
    det = detect(marked, key, params, search="off")  # the frame it was made in
    if not det.watermarked:
        raise MarkNotTakenError(
            f"the mark did not take (self-check z = {det.z:.2f}, p <= {det.p_value:.2g} > "
            f"alpha {params.alpha:g}, {det.n_intervals} usable intervals). " + _advice(params),
            det,
        )
    return det


def _advice(params: Params) -> str:
    wider = round(min(2 * params.t_deg, 5.0), 2)
    return (
        f"What may work: wider intervals, which hold more vertices each (CLI --t-deg {wider}, "
        f"library Params(t_deg={wider}); detection must use the same setting, which the CLI's "
        "mark record keeps); the optimiser, which chooses which vertices to move (CLI --method "
        "optimized, then a larger budget such as --max-mrms 0.02 if the mark still does not "
        "take; library method='optimized', config=OptimizeConfig(max_mrms=0.02)); in the "
        "library only, more rule passes (Params(passes=8)) or check=False, which returns the "
        "mesh anyway"
    )


def embed_with(
    mesh: Mesh,
    key,
    carrier: Carrier,
    params: Params | None = None,
    *,
    progress: Callable | None = None,
    check: bool = True,
) -> Mesh:
    """Embed with the paper's rule over the units of any carrier (``core.carrier``).

    The rule (eq 5, ``rule.unit_offsets``) runs ``params.passes`` times on the carrier's
    units, each vertex moving along its ray from the frame's centre; ``embed`` is this with
    the paper's carrier. ``check`` tests the result with ``detection.units.detect_units``
    (the plain frame) and raises ``MarkNotTakenError`` if the mark is not found.
    """
    params = params or Params()
    validate_mesh(mesh)
    key = Key.from_secret(key)
    marked = _embed_rule(mesh, key, params, progress, carrier)
    if check:
        from ..detection.units import detect_units

        det = detect_units(marked, key, carrier, params)
        if not det.watermarked:
            raise MarkNotTakenError(
                f"the mark did not take (self-check z = {det.z:.2f}, carrier {carrier.name})", det
            )
    return marked


def _embed_rule(
    mesh: Mesh, key: Key, params: Params, progress, carrier=INTERVALS, move=radial_move
) -> Mesh:
    plan = one_plan(carrier, key, params)
    vertices = np.array(mesh.vertices, np.float64, copy=True)
    conn = connectivity(mesh, params, for_moves=True)  # the ball's pair search: once
    first = analyse(mesh, params, conn, pad=True)  # the detector's shapes: one compilation
    usable = int(carrier_usable(carrier, first.samples, plan, Thresholds.of(params)))
    if usable == 0:
        raise MeshGeometryError(
            f"no usable interval for this key ({mesh.n_vertices} vertices; each interval "
            f"needs >= {params.min_vertices} vertices with residuals of both signs): "
            "nothing to embed"
        )
    for i in range(params.passes):
        an = first if i == 0 else None
        vertices = _rule_pass(Mesh(vertices, mesh.faces), carrier, plan, params, conn, an, move)
        if progress is not None:
            progress(Progress("embed", i + 1, params.passes))
    return Mesh(vertices, np.array(mesh.faces, copy=True))


def _rule_pass(
    mesh: Mesh,
    carrier: Carrier,
    plan,
    params: Params,
    conn: Connectivity,
    an=None,
    move=radial_move,
) -> np.ndarray:
    an = an if an is not None else analyse(mesh, params, conn, pad=True)
    delta = carrier_offsets(
        carrier, an.samples, plan, Thresholds.of(params), params.target, params.reach
    )
    center = np.asarray(an.frame.center, np.float64) * an.norm.scale + an.norm.offset
    delta = np.asarray(delta, np.float64)[: mesh.n_vertices]  # padding vertices: no move
    return move(mesh.vertices, center, delta * an.norm.scale)
