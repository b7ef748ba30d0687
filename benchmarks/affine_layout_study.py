"""Intervals laid on the area quantile of the polar angle in the affine frame (issue 21).

    python benchmarks/affine_layout_study.py --part edges|zcost|chain|null|switch|time
        [--meshes fish.off,spot.obj] [--keys 1,2,3] [--null-keys 10000]

``Params(frame="affine")`` whitens the mesh, which makes it round: the equal-angle intervals
near the poles hold fewer than ``min_vertices`` vertices and are not counted (session 8:
187-193 intervals on horse against 202). ``Params(frame="affine", layout="area")`` lays the
key's intervals on ``u = pi A(theta) / A`` instead (``core/layout.py``). Parts:

- ``edges``: how far the quantile edges move under 50 % quadric simplification and 0.1 %
  uniform noise, for the library's area quantile (each face's area spread over its polar
  angles), the area lumped at the vertices, and the vertex count (the alternatives), each
  suspect in its own whitened frame: the edges ``theta_k`` of the 256
  quantiles (degrees of theta) and ``pi |F_suspect(theta_k) - F_original(theta_k)|``
  (degrees of ``u``: the label shift a vertex at the edge sees; an interval is 0.7); and
  the same with the suspect put in the original's whitening and frame ("fixed frame": the
  quantile's own error, without the frame's noise).
- ``zcost``: unattacked z (search off), intervals counted and MRMS of rule marks for the
  similarity frame, the affine frame, and the affine frame with the area layout.
- ``chain``: stretch 1.05 / 1.10 along random axes and shear 0.05, each then rotation +
  50 % simplification + 0.1 % noise (``affine_frame_study.chain``), rule marks, default
  detector (search ``"robust"``); ``--method optimized`` for the optimised embedding
  (``max_mrms`` = the rule mark's MRMS, as ``affine_optimized_chain.py``).
- ``null``: ``--null-keys`` wrong keys (``detect_many``, default search) on a marked mesh
  (key 1), on it after stretch 1.10 + chain, and on the unmarked original.
- ``alone``: the chain's simplification and noise one at a time (search off).
- ``switch``: 50 % simplification, noise 0.1 %, quantisation 10 bits, no stretch:
  default (similarity) marks against affine + area marks.
- ``time``: ``detect`` (warm, median of 9, the settings interleaved) in each setting.

Writes ``benchmarks/results/affine_layout_study-<part>.json``. ``--smoke``: spot, key 1,
one attack, 20 wrong keys, every part in seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import affine_frame_study as A  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.core.analysis import analyse  # noqa: E402
from meshmark_jax.core.layout import area_quantile  # noqa: E402
from meshmark_jax.core.mesh import triangle_areas  # noqa: E402
from meshmark_jax.detection.affine import whiten  # noqa: E402
from meshmark_jax.embedding.optimize_config import OptimizeConfig  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
SETTINGS = {
    "similarity": mm.Params(),
    "affine": mm.Params(frame="affine"),
    "affine+area": mm.Params(frame="affine", layout="area"),
}
QUANTILES = np.arange(1, 256) / 256


def polar_weights(mesh, ref=None):
    """theta (rad), ``u / pi`` (the library's ``area_quantile``) and lumped vertex area of a
    mesh in its whitened frame, and that frame (``ref``: use another mesh's whitening and
    frame instead, the same coordinates)."""
    aff, center, axis = ref if ref is not None else (None, None, None)
    if aff is None:
        w, aff = whiten(mesh)
        an = analyse(w, mm.Params())
        center = np.asarray(an.frame.center, np.float64) * an.norm.scale + an.norm.offset
        axis = np.asarray(an.frame.axis, np.float64)
    x = aff.apply(mesh.vertices) - center
    theta = np.arccos(np.clip(x @ axis / np.linalg.norm(x, axis=1), -1.0, 1.0))
    f = np.asarray(mesh.faces)
    u = area_quantile(jnp.asarray(theta, jnp.float32), jnp.asarray(x, jnp.float32), f)
    areas = triangle_areas(x, f) / 3.0
    lumped = np.bincount(f.reshape(-1), np.repeat(areas, 3), len(x))
    return theta, np.asarray(u, np.float64) / np.pi, lumped, (aff, center, axis)


def vertex_cdf(theta, weights):
    order = np.argsort(theta)
    c = np.cumsum(weights[order])
    return theta[order], (c - 0.5 * weights[order]) / c[-1]


CDFS = {
    "area": lambda t, u, lumped: (np.sort(t), np.sort(u)),  # the library's
    "lumped area": lambda t, u, lumped: vertex_cdf(t, lumped),
    "count": lambda t, u, lumped: vertex_cdf(t, np.ones_like(t)),
}


def edge_shift(orig, suspect, prefix="") -> dict:
    out = {}
    for name, cdf in CDFS.items():
        to, co = cdf(*orig[:3])
        ts, cs = cdf(*suspect[:3])
        e_o, e_s = np.interp(QUANTILES, co, to), np.interp(QUANTILES, cs, ts)
        du = np.pi * np.abs(np.interp(e_o, ts, cs) - QUANTILES)
        dth = np.degrees(np.abs(e_s - e_o))
        out[prefix + name] = dict(
            theta_rms_deg=round(float(np.sqrt(np.mean(dth**2))), 4),
            theta_max_deg=round(float(dth.max()), 4),
            u_rms_deg=round(float(np.degrees(np.sqrt(np.mean(du**2)))), 4),
            u_max_deg=round(float(np.degrees(du.max())), 4),
        )
    return out


def part_edges(m, name, args) -> list:
    orig = polar_weights(m)
    rows = []
    for attack, fn in (
        ("simplify 50 %", lambda x: attacks.simplify(x, 0.5)),
        ("noise 0.1 %", lambda x: attacks.noise(x, 0.1, seed=3)),
        ("simplify 50 % + noise 0.1 %", lambda x: attacks.noise(attacks.simplify(x, 0.5), 0.1)),
    ):
        suspect = fn(m)
        own = edge_shift(orig, polar_weights(suspect))
        fixed = edge_shift(orig, polar_weights(suspect, orig[3]), "fixed frame, ")
        rows.append(dict(mesh=name, attack=attack) | own | fixed)
        print(rows[-1], flush=True)
    return rows


def rule_marks(m, key, names=SETTINGS):
    return {s: mm.embed(m, key, SETTINGS[s]) for s in names}


def part_zcost(m, name, args) -> list:
    rows = []
    for key in args.keys:
        for s, y in rule_marks(m, key).items():
            d = mm.detect(y, key, SETTINGS[s], search="off")
            rows.append(
                dict(mesh=name, key=key, setting=s, z=round(d.z, 3), n_intervals=d.n_intervals)
                | dict(mrms_pct=round(float(mm.metrics.mrms(m, y)), 5))
            )
            print(rows[-1], flush=True)
    return rows


def chain_grid(rng, smoke):
    grid = [
        ("scale 1.05", A.stretch_matrix(1.05, A.unit(rng))),
        ("scale 1.10", A.stretch_matrix(1.10, A.unit(rng))),
        ("shear 0.05", A.shear_matrix(0.05, A.unit(rng), A.unit(rng))),
    ]
    return grid[1:2] if smoke else grid


def optimized_marks(m, key, names, steps):
    out = {}
    for s in names:
        rule = mm.embed(m, key, SETTINGS[s])
        cfg = OptimizeConfig(max_mrms=float(mm.metrics.mrms(m, rule)), steps=steps)
        out[s] = mm.embed(m, key, SETTINGS[s], method="optimized", config=cfg, check=False)
    return out


def part_chain(m, name, args) -> list:
    rows, names = [], tuple(args.compare.split(","))
    for key in args.keys:
        rng = np.random.default_rng(100 + key)
        if args.method == "optimized":
            made = optimized_marks(m, key, names, args.steps)
        else:
            made = rule_marks(m, key, names)
        for i, (attack, L) in enumerate(chain_grid(rng, args.smoke)):
            for s, y in made.items():
                suspect = A.chain(A.linear(y, L), 1000 * key + 10 * i)
                d = mm.detect(suspect, key, SETTINGS[s])
                rows.append(
                    dict(mesh=name, key=key, method=args.method, setting=s, attack=attack)
                    | dict(z=round(d.z, 3), detected=bool(d.watermarked))
                )
                print(rows[-1], flush=True)
    return rows


def part_null(m, name, args) -> list:
    p = SETTINGS[args.setting]
    marked = mm.embed(m, 1, p)
    rng = np.random.default_rng(7)
    stretched = A.chain(A.linear(marked, A.stretch_matrix(1.10, A.unit(rng))), 11)
    rows = []
    for suspect_name, suspect in (
        ("marked (key 1)", marked),
        ("marked, scale 1.10 + chain", stretched),
        ("unmarked original", m),
    ):
        wrong = range(10**6, 10**6 + args.null_keys)
        batch = mm.detect_many(suspect, wrong, p)
        pv, z = np.asarray(batch.p_value), np.asarray(batch.z)
        rows.append(
            dict(mesh=name, setting=args.setting, suspect=suspect_name, keys=args.null_keys)
            | dict(frames_tested=batch.frames_tested, max_z=round(float(z.max()), 3))
            | dict(mean_z=round(float(z.mean()), 3), sd_z=round(float(z.std()), 3))
            | {f"p<={x:g}": int(np.sum(pv <= x)) for x in (1e-2, 1e-3, 1e-4)}
        )
        print(rows[-1], flush=True)
    return rows


SWITCH_ATTACKS = (
    ("simplify 50 %", lambda x, s: attacks.simplify(x, 0.5)),
    ("noise 0.1 %", lambda x, s: attacks.noise(x, 0.1, seed=s)),
    ("quantize 10 bits", lambda x, s: attacks.quantize(x, 10)),
)


def part_switch(m, name, args) -> list:
    rows = []
    for key in args.keys:
        for s, y in rule_marks(m, key, ("similarity", "affine+area")).items():
            for attack, fn in SWITCH_ATTACKS[: 1 if args.smoke else None]:
                d = mm.detect(fn(y, key), key, SETTINGS[s])
                rows.append(dict(mesh=name, key=key, setting=s, attack=attack, z=round(d.z, 3)))
                print(rows[-1], flush=True)
    return rows


def part_alone(m, name, args) -> list:
    """The chain's attacks one at a time (no stretch, no rotation, search off)."""
    rows = []
    attacks_alone = (
        ("simplify 50 %", lambda x, k: attacks.simplify(x, 0.5)),
        ("noise 0.1 %", lambda x, k: attacks.noise(x, 0.1, seed=k)),
        ("both", lambda x, k: attacks.noise(attacks.simplify(x, 0.5), 0.1, seed=k)),
    )
    for key in args.keys:
        for s, y in rule_marks(m, key).items():
            for attack, fn in attacks_alone[: 1 if args.smoke else None]:
                d = mm.detect(fn(y, key), key, SETTINGS[s], search="off")
                rows.append(dict(mesh=name, key=key, setting=s, attack=attack, z=round(d.z, 3)))
                print(rows[-1], flush=True)
    return rows


def part_time(m, name, args) -> list:
    """``detect`` (default search) of each setting's mark, warm; the settings interleaved
    round by round so that the box's load falls on all of them alike; median."""
    marks = {s: mm.embed(m, 1, p) for s, p in SETTINGS.items()}
    secs = {s: [] for s in SETTINGS}
    for s, y in marks.items():
        mm.detect(y, 1, SETTINGS[s])  # compile
    for _ in range(2 if args.smoke else 9):
        for s, y in marks.items():
            t = time.perf_counter()
            mm.detect(y, 1, SETTINGS[s])
            secs[s].append(time.perf_counter() - t)
    rows = []
    for s, v in secs.items():
        rows.append(dict(mesh=name, setting=s, detect_s=round(float(np.median(v)), 3)))
        rows[-1]["min_s"] = round(float(np.min(v)), 3)
        print(rows[-1], flush=True)
    return rows


PARTS = dict(
    alone=part_alone,
    edges=part_edges,
    zcost=part_zcost,
    chain=part_chain,
    null=part_null,
    switch=part_switch,
    time=part_time,
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=sorted(PARTS), default="zcost")
    ap.add_argument("--meshes", default="fish.off,spot.obj")
    ap.add_argument("--keys", default="1,2,3")
    ap.add_argument("--method", choices=("rule", "optimized"), default="rule")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--setting", choices=sorted(SETTINGS), default="affine+area")
    ap.add_argument("--compare", default="affine,affine+area", help="settings of --part chain")
    ap.add_argument("--null-keys", type=int, default=10000)
    ap.add_argument("--tag", default="")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", type=Path, default=None, help="JSON path (default: per part)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    args.keys = [int(k) for k in args.keys.split(",")]
    if args.smoke:
        meshes = [("spot (bundled)", mm.load_mesh(mm.bundled_mesh_path()))]
        args.keys, args.null_keys, args.steps = args.keys[:1], 20, 4
    else:
        meshes = [(n, mm.load_mesh(A.MESHES / n)) for n in args.meshes.split(",")]
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    result = {"settings": settings}
    for part in sorted(PARTS) if args.smoke else [args.part]:
        result[part] = [r for name, m in meshes for r in PARTS[part](m, name, args)]
    out = args.out or RESULTS / f"affine_layout_study-{args.part}{args.tag}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
