"""The crop-chain mode's smooth mark, its offsets chosen by optax (session 18; issue 22).

The smooth mark (``crop.CROP_SMOOTH``, key ``crop.smooth_key``) was written by the paper's
G1/G2 rule (``local.embed_local``: 2 passes, each vertex moved along its normal,
``local_smooth.smooth_move``). Within the crop-chain mode's budget it read z 4-6 unattacked
and 2.4-3.5 after the chain (crop 10 % + 50 % quadric + similarity), where the detector needs
about 3.3 (p <= 0.02 over 4 factors and 2 masks), so the chain was found on 11 of 30
held-out trials. Here the same per-vertex normal offsets delta start at the rule's and are
then moved by Adam to raise a soft minimum (``optimize.soft_minimum``, temperature
``TEMPERATURE``) of the soft detector's z (``detection.soft.soft_ratio``, tau annealed
``TAU_START`` -> ``TAU_END``) of the smooth samples on the marked mesh and on an attacked copy
of it (``train_attacks``: a 50 % quadric simplification), tied back to the input's vertices
(``smooth_linear``) and rebuilt every ``REFRESH`` steps; after each step the offsets are
scaled back to the rule's area-weighted RMS (a first-order MRMS for normal moves), and at the
end to the rule's real MRMS (``metrics``). So the optimised mark costs the budget what the
rule's did (``crop_embed`` then checks the three marks' MRMS as before).

The detector is unchanged (the same units, residual, statistic and null): given the mesh
the labels are fair coins whatever the offsets, so the false-alarm bound holds as before,
and marks written by the rule (0.8.0) read as before.

Measured (benchmarks/smooth_optimize_study.py, benchmarks/RESULTS-smooth-optimize.md; the
bunny, keys 20-21, the smooth mark alone, rule reach 3, MRMS 0.009 %): z unattacked 6.8 / 6.6
-> 8.1 / 8.0, after 50 % quadric 4.4 / 3.7 -> 7.8 / 7.4, after the key's two chains 4.6, 4.4 /
3.1, 3.8 -> 7.1, 7.4 / 6.6, 6.9; training on the chains' crops as well (at other ends than
those measured) gave the same (7.2, 7.5 / 7.0, 6.8), so the loop holds the simplification
alone, at about half the time. In the crop-chain mode's layout the chain was then found on
every tuning trial (bunny and horse, 12 of 12) and on fish's 10 of 10 held out
(benchmarks/RESULTS-crop-chain.md, session 18).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..core.keys import LabelledIntervals
from ..core.mesh import Mesh, vertex_areas
from ..core.params import Params
from ..core.progress import Progress
from ..core.score import detection_arrays
from ..core.statistics import Thresholds
from ..detection.soft import soft_ratio
from ..embedding.optimize import soft_minimum
from .local_units import LocalUnits, local_params
from .smooth_linear import evidence, samples

__all__ = ["STEPS", "optimise_offsets", "optimised_smooth_mark", "train_attacks"]

#: Adam's steps, the steps between refreshes of the attacked copies, its learning rate (in
#: units of the rule's RMS offset), the soft z's tau (annealed over the refreshes) and the
#: soft minimum's temperature (in z): the study's settings, chosen on the bunny and the horse.
STEPS, REFRESH, LEARNING_RATE = 120, 30, 0.05
TAU_START, TAU_END, TEMPERATURE = 0.2, 0.05, 0.5


def train_attacks() -> list:
    """The attacked copies the optimiser raises z on, beside the marked mesh itself: a 50 %
    quadric simplification (crops in the loop changed nothing measured: module docstring)."""
    from .. import attacks

    return [("simplify50", lambda m: attacks.simplify(m, 0.5))]


def _best_reading(ev, delta, intervals, thresholds):
    """``(best z, (factor, mask))`` of the hard detector over ``ev``'s factors and masks."""
    best, pick = -np.inf, (0, 0)
    for f in range(ev.thetas.shape[0]):
        for k in range(ev.d_ref.shape[0]):
            z = float(detection_arrays(samples(ev, delta, f, k), intervals, thresholds).z)
            best, pick = (z, (f, k)) if z > best else (best, pick)
    return best, pick


def _proxy(delta, areas):
    """The area-weighted RMS offset (a first-order MRMS of normal moves, up to the diagonal)."""
    return jnp.sqrt(jnp.sum(areas * delta * delta) / jnp.sum(areas))


@partial(jax.jit, static_argnames=("picks", "thresholds", "optimizer"))
def _step(x, state, evs, intervals, picks, thresholds, optimizer, tau, scale, budget, areas):
    """One Adam step on -soft_minimum(soft z of each copy at its picked factor and mask)."""

    def loss(x):
        delta = x * scale
        z = jnp.stack(
            [
                soft_ratio(samples(ev, delta, f, k), intervals, thresholds, tau).z
                for ev, (f, k) in zip(evs, picks, strict=True)
            ]
        )
        return -soft_minimum(z, TEMPERATURE)

    grad = jax.grad(loss)(x)
    updates, state = optimizer.update(grad, state, x)
    x = optax.apply_updates(x, updates)
    return x * jnp.minimum(1.0, budget / _proxy(x * scale, areas)), state  # the MRMS cap


def _refresh(mesh, delta, normals, attacked, settings, intervals, thresholds):
    """The marked mesh at ``delta`` and each attacked copy as ``Evidence``, with the factor
    and mask where each reads best (the detector's own choice)."""
    marked = Mesh(np.asarray(mesh.vertices) + normals * np.asarray(delta)[:, None], mesh.faces)
    evs, picks = [], []
    for _, attack in [("none", lambda m: m), *attacked]:
        ev = evidence(attack(marked), marked, normals, delta, settings)
        evs.append(ev)
        picks.append(_best_reading(ev, jnp.asarray(delta, jnp.float32), intervals, thresholds)[1])
    return tuple(evs), tuple(picks)


def optimise_offsets(
    mesh: Mesh, skey, settings: LocalUnits, delta0, normals, steps=STEPS, progress=None
):
    """Adam from the rule's offsets ``delta0`` (``(n,)`` along ``normals``) for the smooth
    key ``skey`` (module docstring): the optimised offsets, at the rule's RMS offset.
    ``progress``: a callable given ``Progress("smooth mark", refreshes done, refreshes)``."""
    from .local import _intervals

    lp = local_params(settings, Params())
    intervals = LabelledIntervals(*(a[0] for a in _intervals([skey], lp)))  # one key's
    thresholds = Thresholds.of(lp)
    areas = jnp.asarray(vertex_areas(mesh), jnp.float32)
    scale = float(np.sqrt(np.mean(np.square(delta0)))) or 1.0
    budget = _proxy(jnp.asarray(delta0, jnp.float32), areas)
    optimizer = optax.adam(LEARNING_RATE)
    x = jnp.asarray(delta0 / scale, jnp.float32)
    state = optimizer.init(x)
    attacked, chunks = train_attacks(), max(1, steps // REFRESH)
    for c in range(chunks):
        tau = TAU_START * (TAU_END / TAU_START) ** (c / max(chunks - 1, 1))
        delta = np.asarray(x, np.float64) * scale
        evs, picks = _refresh(mesh, delta, normals, attacked, settings, intervals, thresholds)
        for _ in range(REFRESH):
            x, state = _step(
                x, state, evs, intervals, picks, thresholds, optimizer, tau, scale, budget, areas
            )
        if progress is not None:
            progress(Progress("smooth mark", c + 1, chunks))
    return np.asarray(x, np.float64) * scale


def _at_mrms(mesh: Mesh, normals, delta, target: float) -> Mesh:
    """``mesh`` moved by ``delta`` along ``normals``, scaled to MRMS ``target`` (% of the
    diagonal; twice, since MRMS is nearly proportional to a small offset)."""
    from ..metrics.report import distortion_report  # not on the detection path

    for _ in range(2):
        marked = Mesh(np.asarray(mesh.vertices) + normals * delta[:, None], mesh.faces)
        mrms = float(distortion_report(mesh, marked)["mrms_pct"])
        if mrms <= 0 or abs(mrms - target) <= 0.002 * target:
            return marked
        delta = delta * (target / mrms)
    return Mesh(np.asarray(mesh.vertices) + normals * delta[:, None], mesh.faces)


def optimised_smooth_mark(
    mesh: Mesh, rule_marked: Mesh, skey, settings: LocalUnits, steps: int = STEPS, progress=None
) -> Mesh:
    """The smooth mark of ``skey`` on ``mesh`` with the optimiser's offsets (``steps`` Adam
    steps), at the MRMS of ``rule_marked`` (the rule's mark of the same key on ``mesh``,
    ``local.embed_local``), whose normal offsets it starts from (module docstring);
    ``progress`` as for ``optimise_offsets``."""
    from ..metrics.report import distortion_report  # not on the detection path
    from .local_samples import _smooth_ops
    from .local_units import descriptor_radius

    normals = _smooth_ops(mesh, settings, descriptor_radius(mesh, settings)).normals
    moved = np.asarray(rule_marked.vertices, np.float64) - np.asarray(mesh.vertices, np.float64)
    delta0 = np.sum(moved * normals, axis=1)
    delta = optimise_offsets(mesh, skey, settings, delta0, normals, steps, progress)
    target = float(distortion_report(mesh, rule_marked)["mrms_pct"])
    return _at_mrms(mesh, normals, delta, target)
