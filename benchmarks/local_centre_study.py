"""Issue 22, session 10: the local carrier's residual about local centres (``LocalUnits.depth``).

Two parts, on the local mark alone (``embed_local``, or ``--both`` for the default mark and
the local one by ``embed_with_local``) and its own detector (``detect_local``):

* ``tune``: for each depth (0 = the global centre, sessions 7-9), each key: the local z
  unattacked and after the six crops (x, y, z; low, high) of 30 % and 50 %, with the
  descriptor at the unattacked mesh's rho (an oracle scale, as in session 9's band and
  centre-oracle runs, so that the tuning meshes' uneven edges do not hide the residual).
* ``chain``: crop 10 % (y high) + simplification 50 % + similarity, and simplification 50 %
  alone: local z with the attacked mesh's own rho and with the unattacked mesh's (the most a
  scale that simplification does not move could give, lever 2).
* ``repeat``: on the unmarked mesh, the share of vertices whose statistic residual (high-pass,
  rim) is unchanged, within 0.1 of its spread, after each attack.

Usage: ``python benchmarks/local_centre_study.py --meshes dilo.off,spot-loop --depths 0,2,8
--keys 2 --parts tune``; ``--smoke``: spot, one key, depths 0 and 2, one crop.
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

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers.local import detect_local, embed_local, embed_with_local  # noqa: E402
from meshmark_jax.carriers.local_units import LocalUnits, descriptor_radius  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "local_centre_study.json"


def _crops(fractions):
    for f in fractions:
        for axis in range(3):
            for side in ("low", "high"):
                name = f"crop{int(round(f * 100))}-{'xyz'[axis]}-{side}"
                yield name, f, (lambda m, f=f, a=axis, s=side: attacks.crop(m, f, axis=a, side=s))


def _at_rho(attacked, key, settings, rho):
    """Local z of ``attacked`` with the descriptor (and the centres) at ``rho``."""
    g = rho / descriptor_radius(attacked, settings)
    s = LocalUnits(**{**settings.__dict__, "search_factors": (float(g),)})
    return float(detect_local(attacked, key, s).z)


def _mark(mesh, key, settings, both):
    if both:
        return embed_with_local(mesh, key, settings, method="rule")
    return embed_local(mesh, key, settings)


def part_tune(mesh, depths, keys, fractions, both=False, base=None, only=None):
    """Rows of (depth, key, attack, z); ``base``: LocalUnits fields besides ``depth``;
    ``only``: a subset of the crop names."""
    rows = []
    for depth in depths:
        settings = LocalUnits(**{**(base or {}), "depth": float(depth)})
        rho = descriptor_radius(mesh, settings)
        for key in keys:
            t0 = time.perf_counter()
            marked = _mark(mesh, key, settings, both)
            embed_s = time.perf_counter() - t0
            mrms = mm.metrics.mrms(mesh, marked)
            cuts = [c for c in _crops(fractions) if only is None or c[0] in only]
            named = [("none", 0.0, lambda m: m)] + cuts
            for name, f, fn in named:
                z = _at_rho(fn(marked), key, settings, rho)
                rows.append(
                    {
                        "depth": depth,
                        "key": key,
                        "attack": name,
                        "fraction": f,
                        "z": z,
                        "mrms_pct": mrms,
                        "embed_s": embed_s,
                    }
                )
            mine = [r for r in rows if r["depth"] == depth and r["key"] == key]
            print(f"  depth {depth} key {key}: " + " ".join(f"{r['z']:.2f}" for r in mine))
            sys.stdout.flush()
    return rows


def part_chain(mesh, depths, keys, both=False, base=None):
    """The chain and simplification alone, at the attacked rho and at the unattacked one."""

    def chained(m):
        m = attacks.crop(m, 0.1, axis=1, side="high")
        m = attacks.simplify(m, 0.5)
        return attacks.similarity(m, ROTATION, scale=0.37, translation=(3.0, -1.0, 2.0))

    rows = []
    for depth in depths:
        settings = LocalUnits(**{**(base or {}), "depth": float(depth)})
        rho = descriptor_radius(mesh, settings)
        for key in keys:
            marked = _mark(mesh, key, settings, both)
            for name, fn, s in (
                ("crop10+simp50+sim", chained, 0.37),
                ("simplify50", lambda m: attacks.simplify(m, 0.5), 1.0),
            ):
                attacked = fn(marked)
                row = {"depth": depth, "key": key, "attack": name}
                row["z_own_rho"] = float(detect_local(attacked, key, settings).z)
                row["z_true_rho"] = _at_rho(attacked, key, settings, s * rho)
                rows.append(row)
                print(f"  chain {row}", flush=True)
    return rows


def _statistic_residual(mesh, settings, rho=None):
    """The residual the statistics read (high-pass, rim), in the mesh's units, and validity,
    at the radius ``rho`` (the mesh's own ``descriptor_radius`` if omitted)."""
    from meshmark_jax.carriers.local import (
        _centred,
        _coordinate_and_centres,
        _rim,
        _samples,
        _smoother,
    )
    from meshmark_jax.carriers.local_units import local_params
    from meshmark_jax.core.analysis import analyse, connectivity, neighbourhood_operator

    lp = local_params(settings)
    conn = connectivity(mesh, lp)
    an = analyse(mesh, lp, conn, pad=True)
    rho = descriptor_radius(mesh, settings) if rho is None else rho
    theta, centres = _coordinate_and_centres(mesh, settings, rho)
    if centres is not None:
        op = neighbourhood_operator(mesh, lp, conn)
        an = _centred(an, np.asarray(mesh.vertices, np.float64), op, centres)
    sm = _samples(an, theta, _smoother(mesh, settings, rho), _rim(mesh, settings, rho))
    n = mesh.n_vertices
    return np.asarray(sm.d, np.float64)[:n] * an.norm.scale, np.asarray(sm.valid)[:n]


def part_repeat(mesh, depths, tolerance=0.1):
    """Residual repeatability: the share of vertices valid before and after an attack whose
    statistic residual (``_statistic_residual``, each mesh at its own rho) lies within
    ``tolerance`` x its standard deviation of the original's at the nearest original
    vertex (positions carried back through the similarity). No mark: the mesh as it is."""
    from scipy.spatial import cKDTree

    named = [(n, fn) for n, _, fn in _crops([0.1, 0.3, 0.5]) if n.endswith(("x-low", "y-low"))]
    named += [
        ("simplify50", lambda m: attacks.simplify(m, 0.5)),
        ("noise0.1", lambda m: attacks.noise(m, 0.1, seed=1)),
        ("similarity", lambda m: attacks.similarity(m, ROTATION, scale=2.7, translation=(1, 2, 3))),
    ]
    tree = cKDTree(np.asarray(mesh.vertices))
    rows = []
    for depth in depths:
        settings = LocalUnits(depth=float(depth))
        d0, ok0 = _statistic_residual(mesh, settings)
        sd = np.std(d0[ok0])
        for name, fn in named:
            attacked = fn(mesh)
            d1, ok1 = _statistic_residual(attacked, settings)
            v = np.asarray(attacked.vertices, np.float64)
            if name == "similarity":
                v, d1 = ((v - np.array([1.0, 2.0, 3.0])) / 2.7) @ ROTATION, d1 / 2.7
            idx = tree.query(v)[1]
            both = ok1 & ok0[idx]
            share = float(np.mean(np.abs(d1 - d0[idx])[both] < tolerance * sd))
            rows.append({"depth": depth, "attack": name, "share": share, "n": int(both.sum())})
            print(f"  repeat depth {depth} {name}: {share:.3f} of {both.sum()}", flush=True)
    return rows


def summarize(rows):
    """Median / min z per depth and crop fraction."""
    out = {}
    for depth in sorted({r["depth"] for r in rows}):
        mine = [r for r in rows if r["depth"] == depth]
        cell = {}
        for f in sorted({r["fraction"] for r in mine}):
            z = [r["z"] for r in mine if r["fraction"] == f]
            cell[str(f)] = {"median": float(np.median(z)), "min": float(np.min(z)), "n": len(z)}
        cell["mrms_pct"] = float(np.median([r["mrms_pct"] for r in mine]))
        out[str(depth)] = cell
    return out


def compare(new_path: Path, old_path: Path) -> str:
    """Rates at 1e-6 / 1e-3 (combined p) and the median paired change of the local z, per
    mesh and crop fraction, of two ``local_carrier_study.py --parts tpr`` results."""
    new, old = (json.loads(Path(p).read_text())["meshes"] for p in (new_path, old_path))
    lines = [
        "| mesh | attack | trials | at 1e-6 new / old | at 1e-3 new / old | median z local "
        "new / old | paired change (higher in) |",
        "|---|---|---|---|---|---|---|",
    ]
    for mesh in new:
        a = {(r["key"], r["attack"]): r for r in new[mesh]["tpr"]}
        b = {(r["key"], r["attack"]): r for r in old.get(mesh, {}).get("tpr", [])}
        groups = sorted({k[1].split("-")[0] for k in a})
        for g in groups:
            keys = [k for k in a if k[1].split("-")[0] == g]
            pair = [k for k in keys if k in b]
            rate = [
                np.mean([d[k]["p_combined"] <= t for k in keys if k in d]) if d else np.nan
                for t in (1e-6, 1e-3)
                for d in (a, b if pair else {})
            ]
            zn = np.median([a[k]["z_local"] for k in keys])
            zo = np.median([b[k]["z_local"] for k in pair]) if pair else np.nan
            diff = [a[k]["z_local"] - b[k]["z_local"] for k in pair]
            change = (
                f"{np.median(diff):+.2f} ({sum(x > 0 for x in diff)} of {len(diff)})"
                if diff
                else "-"
            )
            lines.append(
                f"| {mesh} | {g} | {len(keys)} | {rate[0]:.2f} / {rate[1]:.2f} | "
                f"{rate[2]:.2f} / {rate[3]:.2f} | {zn:.2f} / {zo:.2f} | {change} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="dilo.off,spot-loop")
    ap.add_argument("--depths", default="0,2,8")
    ap.add_argument("--keys", type=int, default=2)
    ap.add_argument("--first-key", type=int, default=7)
    ap.add_argument("--fractions", default="0.3,0.5")
    ap.add_argument("--parts", default="tune")
    ap.add_argument("--both", action="store_true", help="both marks (embed_with_local, rule)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--smoke", action="store_true", help="spot, one key, depths 0 and 2")
    ap.add_argument("--compare", nargs=2, type=Path, help="NEW OLD tpr results: a table")
    args = ap.parse_args(argv)
    if args.compare:
        print(compare(*args.compare))
        return 0
    meshes, depths = args.meshes.split(","), [float(d) for d in args.depths.split(",")]
    keys = [args.first_key + k for k in range(args.keys)]
    fractions = [float(f) for f in args.fractions.split(",")]
    parts = args.parts.split(",")
    if args.smoke:
        meshes, depths, keys, fractions, parts = ["spot.obj"], [0.0, 2.0], [7], [0.3], ["tune"]
    result = {"depths": depths, "keys": keys, "meshes": {}}
    for name in meshes:
        print(name, flush=True)
        mesh, entry = load(name), {}
        if "tune" in parts:
            only = {"crop30-x-low"} if args.smoke else None
            rows = part_tune(mesh, depths, keys, fractions, args.both, only=only)
            entry["tune"], entry["summary"] = rows, summarize(rows)
        if "repeat" in parts:
            entry["repeat"] = part_repeat(mesh, depths)
        if "chain" in parts:
            entry["chain"] = part_chain(mesh, depths, keys, args.both)
        result["meshes"][name] = entry
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
