"""Session 18: would an optimiser-written smooth mark carry the crop chain? (issue 22)

The crop-chain mode's smooth mark (``crop.CROP_SMOOTH``, key ``crop.smooth_key``) is written by
the G1/G2 rule (``local.embed_local``: 2 passes, each vertex moved along its normal,
``local_smooth.smooth_move``). Here the same per-vertex normal offsets delta are chosen instead
by optax Adam on a soft minimum (``optimize.soft_minimum``) of the soft detector's z
(``detection.soft.soft_ratio``) of the smooth samples, on the marked mesh and on attacked
copies of it (re-run every ``--refresh`` steps and tied back to the input's vertices by
``attack_maps.correspondence``: ``meshmark_jax.carriers.smooth_linear``, the study's
``benchmarks/smooth_linear.py`` moved into the package), under the rule's MRMS: the offsets
start at the rule's, and after each step are scaled down to the rule's area-weighted RMS offset (a
first-order MRMS for normal moves); the result is then scaled to the rule's real MRMS
(``metrics.distortion_report``). Operators, normals and units are held fixed between
refreshes, as the rule holds them; each refresh rebuilds them on the marked and attacked
meshes.

The attacks in the loop (``--train``): ``none`` (the marked mesh), ``simplify50`` (50 %
quadric), and with ``other`` the key's two chains' crop + simplification at the *opposite*
ends of those measured (the embedder does not know where the crop falls), with ``same`` at the
ends measured (an upper bound). ``--budget-scale`` s < 1 scales the rule's offsets by s first
(``rule-xs``, the baseline) and the optimiser keeps that smaller budget: z per MRMS below the
rule's reaches, where the crop mode's budget leaves less room. The similarity of the chain is
left out of the loop (the smooth residual is similarity-equivariant; it is in every
measurement).

Measured, each mesh and key: the rule at reach 3 and 4 (``--reaches``) and the optimiser
started from each, with the real hard detector (``local.detect_local(mesh, smooth_key(key),
CROP_SMOOTH, Params(), 1e-6)``) unattacked, after 50 % quadric and after the key's two chains
(``crop_mode_study.chain_attack``, ends (2 i + 3 c) mod 6 for key index i), and MRMS (% of the
diagonal). The check of the soft z (``--check``): on the final marked mesh, the soft z at
tau in ``TAUS`` against the hard detector's z at every factor and mask.

Usage: ``python benchmarks/smooth_optimize_study.py --meshes stanford-bunny.obj --keys 20``;
``--smoke``: the bundled spot, one key, reach 3, few steps.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import optax  # noqa: E402
from crop_mode_study import chain_attack, end_crop  # noqa: E402
from local_triple_study import _plain, load  # noqa: E402

from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers.crop import CROP_SMOOTH, smooth_key  # noqa: E402
from meshmark_jax.carriers.local import _intervals, detect_local, embed_local  # noqa: E402
from meshmark_jax.carriers.local_samples import _smooth_ops  # noqa: E402
from meshmark_jax.carriers.local_units import descriptor_radius, local_params  # noqa: E402
from meshmark_jax.carriers.smooth_linear import evidence, residual  # noqa: E402
from meshmark_jax.core.keys import LabelledIntervals  # noqa: E402
from meshmark_jax.core.mesh import Mesh, vertex_areas  # noqa: E402
from meshmark_jax.core.params import Params  # noqa: E402
from meshmark_jax.core.score import detection_arrays  # noqa: E402
from meshmark_jax.core.statistics import Samples, Thresholds  # noqa: E402
from meshmark_jax.detection.soft import soft_ratio  # noqa: E402
from meshmark_jax.embedding.optimize import soft_minimum  # noqa: E402
from meshmark_jax.metrics.report import distortion_report  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "smooth_optimize_study.json"
TAUS = (0.05, 0.01, 0.002)
SETTINGS = CROP_SMOOTH


def key_setup(skey):
    """``(intervals, thresholds)`` of the smooth part's key ``skey`` (``smooth_key`` of the
    mark's key), as ``local.detect_local_many`` draws them."""
    lp = local_params(SETTINGS, Params())
    iv = LabelledIntervals(*(a[0] for a in _intervals([skey], lp)))
    return iv, Thresholds.of(lp)


def samples(ev, delta, f: int, k: int) -> Samples:
    return Samples(ev.thetas[f], residual(ev, delta, k), ev.valid[k])


def hard_zs(ev, delta, iv, thresholds) -> np.ndarray:
    """``(S M,)`` the hard z (``score.detection_arrays``) at every factor and mask of ``ev``,
    factor-major as ``local.detect_local``'s ``z_factors``."""
    masks = ev.d_ref.shape[0]
    return np.array(
        [
            float(detection_arrays(samples(ev, delta, f, k), iv, thresholds).z)
            for f in range(ev.thetas.shape[0])
            for k in range(masks)
        ]
    )


def soft_zs(ev, delta, iv, thresholds, tau) -> np.ndarray:
    masks = ev.d_ref.shape[0]
    return np.array(
        [
            float(soft_ratio(samples(ev, delta, f, k), iv, thresholds, tau).z)
            for f in range(ev.thetas.shape[0])
            for k in range(masks)
        ]
    )


def train_attacks(index: int, mode: str):
    """The (name, attack) list of the loop (module docstring); no similarity."""
    out = [("none", lambda m: m), ("simplify50", lambda m: attacks.simplify(m, 0.5))]
    if mode == "none":
        return out
    for c in range(2):
        end = (2 * index + 3 * c) % 6
        name, cut = end_crop(0.1, end if mode == "same" else end ^ 1)
        out.append((f"{name}+simplify50", lambda m, cut=cut: attacks.simplify(cut(m), 0.5)))
    return out


def proxy(delta, areas):
    """Area-weighted RMS offset (first-order MRMS of normal moves, up to the diagonal)."""
    return jnp.sqrt(jnp.sum(areas * delta * delta) / jnp.sum(areas))


@partial(jax.jit, static_argnames=("picks", "thresholds", "optimizer"))
def _step(x, state, evs, iv, picks, thresholds, optimizer, tau, temp, scale, budget, areas):
    def loss(x):
        delta = x * scale
        z = jnp.stack(
            [
                soft_ratio(samples(ev, delta, f, k), iv, thresholds, tau).z
                for ev, (f, k) in zip(evs, picks, strict=True)
            ]
        )
        return -soft_minimum(z, temp), z

    (value, z), grad = jax.value_and_grad(loss, has_aux=True)(x)
    updates, state = optimizer.update(grad, state, x)
    x = optax.apply_updates(x, updates)
    x = x * jnp.minimum(1.0, budget / proxy(x * scale, areas))  # the MRMS constraint
    return x, state, z


def refresh(mesh, delta, normals, train, iv, thresholds):
    """Evidence of the marked mesh and each attacked copy at ``delta``, the (factor, mask) of
    each's best hard z, and a log row."""
    marked = Mesh(np.asarray(mesh.vertices) + normals * np.asarray(delta)[:, None], mesh.faces)
    evs, picks, log = [], [], {}
    for name, attack in train:
        ev = evidence(attack(marked), marked, normals, delta, SETTINGS)
        z = hard_zs(ev, jnp.asarray(delta, jnp.float32), iv, thresholds)
        best = int(np.argmax(z))
        masks = ev.d_ref.shape[0]
        evs.append(ev)
        picks.append((best // masks, best % masks))
        log[name] = {"hard_z": float(z[best]), "check": ev.check}
    return tuple(evs), tuple(picks), log


def optimise(mesh, skey, delta0, normals, train, args):
    """Adam from the rule's offsets ``delta0`` (module docstring) for the smooth part's key
    ``skey``: ``(delta, log)``."""
    iv, thresholds = key_setup(skey)
    areas = jnp.asarray(vertex_areas(mesh), jnp.float32)
    scale = float(np.sqrt(np.mean(delta0**2))) or 1.0
    budget = proxy(jnp.asarray(delta0, jnp.float32), areas)
    optimizer = optax.adam(args.lr)
    x = jnp.asarray(delta0 / scale, jnp.float32)
    state = optimizer.init(x)
    log = []
    chunks = max(1, args.steps // args.refresh)
    for c in range(chunks):
        tau = args.tau_start * (args.tau_end / args.tau_start) ** (c / max(chunks - 1, 1))
        evs, picks, row = refresh(mesh, np.asarray(x) * scale, normals, train, iv, thresholds)
        for _ in range(args.refresh):
            x, state, z = _step(
                x, state, evs, iv, picks, thresholds, optimizer, tau, args.temperature,
                scale, budget, areas,
            )  # fmt: skip
        row.update(chunk=c, tau=tau, soft_z_end=[float(v) for v in z])
        print(f"    chunk {c}: {row}", flush=True)
        log.append(row)
    return np.asarray(x, np.float64) * scale, log


def measure(mesh, marked, key, index, chains: int = 2) -> dict:
    """The hard smooth z unattacked, after 50 % quadric and after the key's chains; MRMS."""
    got = {"mrms_pct": float(distortion_report(mesh, marked)["mrms_pct"])}
    cases = [("none", lambda m: m), ("simplify50", lambda m: attacks.simplify(m, 0.5))]
    cases += [chain_attack(2 * index + 3 * c) for c in range(chains)]
    for name, attack in cases:
        det = detect_local(attack(marked), smooth_key(key), SETTINGS, Params(), 1e-6)
        got[f"z_{name}"] = float(det.z)
        got[f"p_{name}"] = float(det.p_value)
    return got


def soft_check(mesh, marked, key, normals, delta) -> dict:
    """The soft z at each of ``TAUS`` against the hard detector's z (``detect_local``'s
    ``z_factors``), every factor and mask, on ``marked`` and on it simplified 50 %."""
    iv, thresholds = key_setup(smooth_key(key))
    out = {}
    for name, attack in (("none", lambda m: m), ("simplify50", lambda m: attacks.simplify(m, 0.5))):
        suspect = attack(marked)
        found = detect_local(suspect, smooth_key(key), SETTINGS, Params(), 1e-6)
        hard = np.asarray(found.z_factors)
        ev = evidence(suspect, marked, normals, delta, SETTINGS)
        d = jnp.asarray(delta, jnp.float32)
        row = {"hard": hard.tolist(), "mine_hard": hard_zs(ev, d, iv, thresholds).tolist()}
        for tau in TAUS:
            soft = soft_zs(ev, d, iv, thresholds, tau)
            row[f"soft_{tau}"] = soft.tolist()
            row[f"max_err_{tau}"] = float(np.max(np.abs(soft - hard)))
        out[name] = row
    return out


def rescaled(mesh, normals, delta, target: float):
    """``(marked, delta, mrms)`` with delta scaled to the rule's real MRMS ``target`` (twice:
    MRMS is nearly proportional to a small offset)."""
    for _ in range(2):
        marked = Mesh(np.asarray(mesh.vertices) + normals * delta[:, None], mesh.faces)
        mrms = float(distortion_report(mesh, marked)["mrms_pct"])
        if abs(mrms - target) <= 0.002 * target:
            return marked, delta, mrms
        delta = delta * (target / mrms)
    marked = Mesh(np.asarray(mesh.vertices) + normals * delta[:, None], mesh.faces)
    return marked, delta, float(distortion_report(mesh, marked)["mrms_pct"])


def run_key(name, mesh, key, index, args) -> list:
    normals = _smooth_ops(mesh, SETTINGS, descriptor_radius(mesh, SETTINGS)).normals
    rows = []
    for reach in args.reaches:
        t0 = time.perf_counter()
        inner = dataclasses.replace(Params(), reach=reach)
        rule = embed_local(mesh, smooth_key(key), SETTINGS, inner)
        moved = np.asarray(rule.vertices) - np.asarray(mesh.vertices)
        delta0 = np.sum(moved * normals, axis=1)
        off = float(np.max(np.abs(moved - normals * delta0[:, None])))
        row = dict(mesh=name, key=key, reach=reach, method="rule", off_normal=off)
        if args.budget_scale != 1.0:  # the rule's offsets scaled: a smaller budget
            delta0 = delta0 * args.budget_scale
            rule = Mesh(np.asarray(mesh.vertices) + normals * delta0[:, None], mesh.faces)
            row.update(method=f"rule-x{args.budget_scale}")
        row.update(measure(mesh, rule, key, index), seconds=time.perf_counter() - t0)
        print(f"  {name} key {key} rule r{reach}: {row}", flush=True)
        rows.append(row)
        t0 = time.perf_counter()
        train = train_attacks(index, args.train)
        delta, log = optimise(mesh, smooth_key(key), delta0, normals, train, args)
        marked, delta, mrms = rescaled(mesh, normals, delta, row["mrms_pct"])
        opt = dict(mesh=name, key=key, reach=reach, method=f"optimised-{args.train}")
        opt["method"] += "" if args.budget_scale == 1.0 else f"-x{args.budget_scale}"
        opt.update(measure(mesh, marked, key, index), log=log)
        if args.check and reach == args.reaches[0]:
            opt["soft_check"] = soft_check(mesh, marked, key, normals, delta)
        opt["seconds"] = time.perf_counter() - t0
        brief = {k: v for k, v in opt.items() if k not in ("log", "soft_check")}
        print(f"  {name} key {key} opt r{reach}: {brief}", flush=True)
        rows.append(opt)
    return rows


def summarize(paths) -> str:
    """A markdown table of the rows in ``paths`` (JSON of this script): z, MRMS and the mean
    chain z per 0.01 % of MRMS, with each optimised row's gain over its rule row."""
    head = "| mesh | key | reach | method | MRMS % | z none | z simplify50 | z chains | "
    lines = [head + "chain z / 0.01 % | gain in chain z |", "|" + "---|" * 10]
    rule = {}
    for path in paths:
        for r in json.loads(Path(path).read_text())["rows"]:
            chains = [v for k, v in r.items() if k.startswith("z_chain")]
            mean = float(np.mean(chains))
            ident = (r["mesh"], r["key"], r["reach"])
            if r["method"].startswith("rule"):
                rule[ident] = mean
            base = rule.get(ident, np.nan)
            gain = "" if r["method"].startswith("rule") else f"{mean - base:+.2f}"
            lines.append(
                f"| {r['mesh']} | {r['key']} | {r['reach']:g} | {r['method']} | "
                f"{r['mrms_pct']:.4f} | {r['z_none']:.2f} | {r['z_simplify50']:.2f} | "
                f"{' / '.join(f'{c:.2f}' for c in chains)} | {0.01 * mean / r['mrms_pct']:.1f} | "
                f"{gain} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj,horse.ply")
    ap.add_argument("--keys", default="20,21,22")
    ap.add_argument("--reaches", default="3,4", help="the rule's reaches (Params.reach)")
    ap.add_argument("--train", default="other", choices=("none", "other", "same"))
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--refresh", type=int, default=30, help="steps between refreshes")
    ap.add_argument("--lr", type=float, default=0.05, help="Adam's, in rule-offset RMS units")
    ap.add_argument("--tau-start", type=float, default=0.2)
    ap.add_argument("--tau-end", type=float, default=0.05)
    ap.add_argument("--temperature", type=float, default=0.5, help="soft minimum's T (z)")
    ap.add_argument(
        "--budget-scale", type=float, default=1.0, help="the rule's offsets scaled by this first"
    )
    ap.add_argument("--check", action="store_true", help="the soft-z check (module docstring)")
    ap.add_argument("--smoke", action="store_true", help="spot, key 20, reach 3, 20 steps")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--summarize", nargs="+", help="print the table of these JSON files")
    args = ap.parse_args(argv)
    if args.summarize:
        print(summarize(args.summarize))
        return 0
    if args.smoke:
        args.meshes, args.keys, args.reaches = "spot.obj", "20", "3"
        args.steps, args.refresh, args.check = 20, 10, True
    args.reaches = [float(r) for r in str(args.reaches).split(",")]
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for name in args.meshes.split(","):
        mesh = load(name)
        for index, key in enumerate(int(k) for k in args.keys.split(",")):
            rows += run_key(name, mesh, key, index, args)
            out.write_text(json.dumps(_plain({"args": vars(args), "rows": rows}), indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
