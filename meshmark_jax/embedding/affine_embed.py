"""Embedding in the affine frame: ``Y = w^-1(embed(w(X)))`` (``affine.py``).

What the owner's distortion is measured on is ``Y`` against ``X`` in the original space
(MRMS in % of the original's bounding-box diagonal), so the moves are chosen there:

- **The rule** (eq 5) runs its ``params.passes`` passes each in the whitening of the pass's
  own input (as the frame is recomputed each pass: the detector whitens the marked mesh,
  not the original; on the small spot mesh a whitening fixed at the original's left key 1
  at z 4.85, re-whitened 7.97). Each pass asks for a change ``delta`` of the whitened radius
  ``r_w = |W (x - c)|``. Moved along the whitened ray (the similarity frame's move,
  ``rule.radial_move``), that is ``delta |W^-1 u|`` in the original space, ``u`` the unit
  whitened ray; the least original displacement with the same first-order change of
  ``r_w`` runs along its gradient ``W u`` and has the length ``delta / |W u|``
  (``least_move``; Cauchy-Schwarz: ``1 = u . u <= |W^-1 u| |W u|``). On fish (where it was
  chosen) the MRMS fell from 0.0276 to 0.0249 % (similarity frame 0.0247 %) and the
  unattacked z rose from 13.41 to 13.65 (13.76); benchmarks/RESULTS-stretch.md, session 7.
- **The optimiser**'s budget (``OptimizeConfig.max_mrms``) is converted to whitened units
  with the largest stretch ``||W^-1||`` (a bound on what a whitened displacement becomes),
  then the real MRMS of the result is measured: if the bound left over 15 % of the budget
  unused, the optimiser runs once more with the whitened budget scaled by the measured
  ratio (spot, budget 0.05 %: 0.032 % used at the bound); a result still over the budget is
  scaled onto it. The self-check then says whether the mark took (``MarkNotTakenError``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ..core.mesh import Mesh
from ..core.params import Params
from ..core.progress import Progress
from ..detection.affine import AffineFrame, whiten

__all__ = ["least_move", "whitened_budget", "whitened_embedding"]


def _diagonal(vertices: np.ndarray) -> float:
    v = np.asarray(vertices, np.float64)
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def least_move(matrix: np.ndarray) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """The rule's move in whitened coordinates: least displacement in the original space.

    Args:
        matrix: the whitening ``W (3, 3)`` (symmetric).

    Returns:
        ``move(vertices (n, 3), center (3,), delta (n,)) -> (n, 3)``, like
        ``rule.radial_move``: whitened vertex ``y`` goes to
        ``y + delta W^2 u / |W u|^2``, ``u = (y - center) / |y - center|`` (the image under
        ``W`` of the original displacement ``delta W u / |W u|^2``).
    """
    w = np.asarray(matrix, np.float64)
    w2 = w @ w

    def move(vertices, center, delta):
        y = np.asarray(vertices, np.float64)
        x = y - np.asarray(center, np.float64)
        r = np.linalg.norm(x, axis=1, keepdims=True)
        u = np.divide(x, r, out=np.zeros_like(x), where=r > 0)
        step = u @ w2.T / np.maximum(np.sum((u @ w.T) ** 2, axis=1, keepdims=True), 1e-30)
        return y + np.asarray(delta, np.float64)[:, None] * step

    return move


def whitened_budget(max_mrms: float, mesh: Mesh, white: Mesh, frame: AffineFrame) -> float:
    """The whitened space's MRMS budget (% of its diagonal) for ``max_mrms`` in the original.

    ``|d_original| <= ||W^-1|| |d_whitened|``, so a whitened RMS of
    ``max_mrms diag(X) / ||W^-1||`` stays within the budget in the original space.
    """
    stretch = float(np.linalg.norm(np.linalg.inv(frame.matrix), 2))
    return max_mrms * _diagonal(mesh.vertices) / (stretch * _diagonal(white.vertices))


def whitened_embedding(
    mesh: Mesh,
    params: Params,
    run: Callable[[Mesh, Params, object, Callable], Mesh],
    *,
    method: str = "rule",
    config=None,
    progress: Callable | None = None,
) -> Mesh:
    """``w^-1(run(w(X)))``: embed in the whitened mesh and map the result back.

    Args:
        mesh: the mesh to protect (not modified).
        params: settings with ``frame="affine"``.
        run: the similarity-frame embedding ``(whitened mesh, params, config, move) ->
            marked whitened mesh`` (same vertex order and faces); ``move`` is the rule's
            move (``least_move``).
        method: ``"rule"`` or ``"optimized"`` (the budget is converted, see the module).
        config: the ``OptimizeConfig`` of ``method="optimized"`` (None: the default).
        progress: called with a ``progress.Progress`` after each rule pass (None: silent).
    """
    similarity = params.replace(frame="similarity")
    if method != "optimized":  # each pass in the whitening of its own input, as detected
        out = mesh
        for i in range(params.passes):
            white, frame = whiten(out)
            marked = run(white, similarity.replace(passes=1), config, least_move(frame.matrix))
            out = Mesh(frame.invert(marked.vertices), np.array(mesh.faces, copy=True))
            if progress is not None:
                progress(Progress("embed", i + 1, params.passes))
        return out
    return _optimized(mesh, similarity, run, config)


#: The optimiser's budget is rescaled once when the bound left more than this share unused.
RETRY_BELOW = 0.85


def _optimized(mesh: Mesh, similarity: Params, run, config) -> Mesh:
    """The optimiser in the whitened mesh, its budget met in the original space.

    First run at the bound ``whitened_budget``; if the result's real MRMS uses less than
    ``RETRY_BELOW`` of the budget, one more run with the whitened budget scaled by the
    measured ratio; a result over the budget is scaled onto it.
    """
    from ..metrics.distortion import mrms
    from .optimize import OptimizeConfig

    config = config or OptimizeConfig()
    white, frame = whiten(mesh)
    v0 = np.asarray(mesh.vertices, np.float64)
    budget = whitened_budget(config.max_mrms, mesh, white, frame)
    for attempt in range(2):
        marked = run(white, similarity, dataclasses.replace(config, max_mrms=budget), None)
        v = frame.invert(marked.vertices)
        measured = mrms(mesh, Mesh(v, mesh.faces))
        if attempt or measured >= RETRY_BELOW * config.max_mrms or measured <= 0:
            break
        budget *= 0.98 * config.max_mrms / measured
    if measured > config.max_mrms:  # over the budget: scale the displacement onto it
        v = v0 + (v - v0) * (0.995 * config.max_mrms / measured)
    return Mesh(v, np.array(mesh.faces, copy=True))
