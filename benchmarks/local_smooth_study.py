"""Issue 22, session 11: a local residual at a scale simplification keeps (``local_smooth``).

Parts:

* ``repeat``: on the unmarked mesh, the residual d of each setting (inner, outer fractions
  of rho; ``ring`` = session 10's 1-ring residual about local centres, depth 8) before and
  after each attack, every mesh at the unattacked mesh's rho (times the similarity's
  scale: an oracle scale): Pearson correlation with the original's at the nearest original
  vertex, and the share within 0.1 of its spread (session 10's measure).
* ``mark``: the local mark alone (``embed_local``) with the smooth residual; local z
  unattacked, after simplification 50 %, after the chain (crop 10 % + simplification 50 %
  + similarity) and after crops, each with the units and residual at the true rho, and
  (``oracle``) with the unattacked mesh's coordinate carried to the attacked vertices.

Usage: ``python benchmarks/local_smooth_study.py --meshes dilo.off,spot-loop --parts repeat``;
``--smoke``: spot, one setting, simplification only.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from local_carrier_study import ROTATION, load  # noqa: E402
from local_centre_study import _statistic_residual  # noqa: E402

from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers.local_smooth import smooth_operators, smooth_residual  # noqa: E402
from meshmark_jax.carriers.local_units import LocalUnits, descriptor_radius  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "local_smooth_study.json"
SIM = dict(scale=0.37, translation=(3.0, -1.0, 2.0))


def chained(m):
    m = attacks.crop(m, 0.1, axis=1, side="high")
    m = attacks.simplify(m, 0.5)
    return attacks.similarity(m, ROTATION, **SIM)


def attack_set(smoke=False):
    """(name, function, similarity scale) of the attacks."""
    out = [("simplify50", lambda m: attacks.simplify(m, 0.5), 1.0)]
    if smoke:
        return out
    return out + [
        ("simplify75", lambda m: attacks.simplify(m, 0.75), 1.0),
        ("crop10+simp50+sim", chained, SIM["scale"]),
        ("crop30-x-low", lambda m: attacks.crop(m, 0.3, axis=0, side="low"), 1.0),
        ("noise0.1", lambda m: attacks.noise(m, 0.1, seed=1), 1.0),
    ]


def back(attacked, name):
    """The attacked vertices in the original's frame (the similarity undone)."""
    v = np.asarray(attacked.vertices, np.float64)
    if "+sim" in name:
        v = ((v - np.array(SIM["translation"])) / SIM["scale"]) @ ROTATION
    return v


def residual(mesh, setting, rho):
    """(d, valid) of ``setting`` ("ring" or (inner, outer)) at ``rho``, in the mesh's units."""
    if setting == "ring":
        return _statistic_residual(mesh, LocalUnits(depth=8.0), rho)
    inner, outer = setting
    ops = smooth_operators(mesh, rho, inner, outer)
    return smooth_residual(mesh.vertices, ops), np.ones(mesh.n_vertices, bool)


def part_repeat(mesh, settings_list, smoke=False):
    from scipy.spatial import cKDTree

    rho = descriptor_radius(mesh, LocalUnits())
    tree = cKDTree(np.asarray(mesh.vertices))
    attacked = [(name, fn(mesh), s) for name, fn, s in attack_set(smoke)]
    rows = []
    for setting in settings_list:
        d0, ok0 = residual(mesh, setting, rho)
        sd = np.std(d0[ok0])
        for name, am, s in attacked:
            d1, ok1 = residual(am, setting, s * rho)
            idx = tree.query(back(am, name))[1]
            both = ok1 & ok0[idx]
            a, b = d1[both] / s, d0[idx][both]
            corr = float(np.corrcoef(a, b)[0, 1])
            share = float(np.mean(np.abs(a - b) < 0.1 * sd))
            label = setting if setting == "ring" else f"{setting[0]}/{setting[1]}"
            rows.append({"setting": label, "attack": name, "corr": corr, "share": share})
            print(f"  repeat {label} {name}: corr {corr:.3f} share {share:.3f}", flush=True)
    return rows


def _z(attacked, key, settings, rho, theta=None):
    """Local z of ``attacked`` with the units and residual at ``rho``; with ``theta`` (the
    unattacked mesh's coordinate carried to these vertices), those units instead."""
    from meshmark_jax.carriers.local import (
        _intervals,
        _rim,
        _samples,
        _smooth_ops,
        _smoother,
        detect_local,
    )
    from meshmark_jax.carriers.local_smooth import smooth_analysis
    from meshmark_jax.carriers.local_units import local_params
    from meshmark_jax.core.analysis import analyse, connectivity
    from meshmark_jax.core.statistics import Thresholds
    from meshmark_jax.detection.batched import detect_sorted, sorted_mesh

    if theta is None:
        g = rho / descriptor_radius(attacked, settings)
        s = LocalUnits(**{**settings.__dict__, "search_factors": (float(g),)})
        return float(detect_local(attacked, key, s).z)
    lp = local_params(settings)
    an = analyse(attacked, lp, connectivity(attacked, lp), pad=True)
    an = smooth_analysis(
        an, np.asarray(attacked.vertices, np.float64), _smooth_ops(attacked, settings, rho)
    )
    smoother = _smoother(attacked, settings, rho)
    sm = _samples(an, theta, smoother, _rim(attacked, settings, rho))
    out = detect_sorted(sorted_mesh(*sm), _intervals([key], lp), Thresholds.of(lp), params=lp)
    return float(np.asarray(out.z)[0])


def part_mark(mesh, smooths, keys, smoke=False, base=None):
    """Rows of (setting, key, attack, z at the true rho, z with the true units)."""
    from scipy.spatial import cKDTree

    import meshmark_jax as mm
    from meshmark_jax.carriers.local import embed_local
    from meshmark_jax.carriers.local_units import local_coordinate

    named = [("none", lambda m: m, 1.0)] + attack_set(smoke)
    rows = []
    for sm in smooths:
        settings = LocalUnits(**(base or {}), highpass=sm[3], smooth=tuple(sm[:3]))
        rho = descriptor_radius(mesh, settings)
        for key in keys:
            t0 = time.perf_counter()
            marked = embed_local(mesh, key, settings)
            embed_s = time.perf_counter() - t0
            mrms = float(mm.metrics.mrms(mesh, marked))
            theta0 = local_coordinate(marked, settings)
            tree = cKDTree(np.asarray(marked.vertices))
            for name, fn, s in named:
                am = fn(marked)
                carried = theta0[tree.query(back(am, name))[1]]
                row = {"setting": "/".join(f"{x:g}" for x in sm), "key": key, "attack": name}
                row["z"] = _z(am, key, settings, s * rho)
                row["z_true_units"] = _z(am, key, settings, s * rho, carried)
                row["mrms_pct"], row["embed_s"] = mrms, embed_s
                rows.append(row)
                print(f"  mark {row}", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="dilo.off,spot-loop")
    ap.add_argument("--parts", default="repeat")
    ap.add_argument(
        "--settings",
        default="ring,0/0.25,0/0.5,0.125/0.5,0.25/0.5,0.25/1",
        help="comma-separated: ring or inner/outer (fractions of rho)",
    )
    ap.add_argument(
        "--smooths",
        default="0/0.25/0/0.25,0/0.25/0.06/0.25,0/0.25/0.125/0.25",
        help="inner/outer/spread/highpass settings of part mark",
    )
    ap.add_argument("--keys", default="7,8")
    ap.add_argument("--edge-scale", type=float, default=16.0)
    ap.add_argument("--h0", type=float, default=0.05)
    ap.add_argument("--t-deg", type=float, default=1.5, help="interval width (eps: half)")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    if args.smoke:
        args.meshes, args.settings, args.parts = "spot.obj", "0/0.5", "repeat,mark"
        args.smooths = "0/0.25/0.06/0.25"
    settings_list = [
        s if s == "ring" else tuple(float(x) for x in s.split("/"))
        for s in args.settings.split(",")
    ]
    result = {"args": {k: str(v) for k, v in vars(args).items()}, "meshes": {}}
    for name in args.meshes.split(","):
        mesh = load(name)
        print(f"{name}: {mesh.n_vertices} vertices", flush=True)
        entry = {}
        t0 = time.perf_counter()
        if "repeat" in args.parts:
            entry["repeat"] = part_repeat(mesh, settings_list, args.smoke)
        if "mark" in args.parts:
            smooths = [tuple(float(x) for x in t.split("/")) for t in args.smooths.split(",")]
            keys = [int(k) for k in args.keys.split(",")]
            base = {"edge_scale": args.edge_scale, "h0": args.h0, "t_deg": args.t_deg}
            base["eps_deg"] = args.t_deg / 2
            ks = keys[:1] if args.smoke else keys
            entry["mark"] = part_mark(mesh, smooths, ks, args.smoke, base)
        entry["seconds"] = time.perf_counter() - t0
        result["meshes"][name] = entry
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
