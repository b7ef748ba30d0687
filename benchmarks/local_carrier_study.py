"""Issue 22: the experimental local carrier (meshmark_jax/carriers/local*.py) against crops.

Four parts, each a function of (mesh, keys):

* ``repeat``: unit repeatability. For each attack, the share of the attacked mesh's vertices
  whose local coordinate (``local_units.local_coordinates``, best factor of rho) lies within
  t/4 of the coordinate of the nearest vertex of the original (the original positions
  carried through the similarity where there is one).
* ``tpr``: marked with the default scheme and then the local carrier (``embed_with_local``),
  each key cropped 10/30/50 % from either end of each axis (6 crops a fraction), and the
  chain crop 30 % + simplification 50 % + similarity; global z (``detect``, its robust frame
  search), local z and p (the factor search), and the combined p (weights 1/2, 1/2).
* ``time``: wall and CPU seconds of one local detection (the 11-factor evidence and one
  key) and of the default detector, twice (the first includes compilation).
* ``null``: wrong keys on the unmarked and on the marked mesh, uncropped and cropped 30 %,
  through ``detect_local_many`` (the many-key path): the rate of p <= 1e-2, 1e-3, 1e-4.
* ``scale``: the median edge length and sqrt(area) after each attack over before (the two
  lengths rho can be taken from; session 9).
* ``amplitude``: combined MRMS and z for weaker local marks (session 9).

Session 9's settings: ``--largest 1 --edge-scale 16 --rim`` (one factor of rho, rho = 16
median edges, the rim left out); without them, sessions 7-8's.

Usage: ``python benchmarks/local_carrier_study.py --meshes dilo.off --keys 2 --parts tpr``;
``--smoke`` runs spot with one key, one crop and 100 wrong keys.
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

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers.local import (  # noqa: E402
    combine_p_values,
    detect_local_many,
    embed_with_local,
    local_evidence,
)
from meshmark_jax.carriers.local_units import LocalUnits, local_coordinates  # noqa: E402

MESHES = ROOT.parent / "shared" / "meshes"
OUT = ROOT / "benchmarks" / "results" / "local_carrier_study.json"
ROTATION = attacks.random_rotation_matrix(11)


def load(name: str) -> mm.Mesh:
    """A shared mesh by file name; ``spot.obj`` is the bundled one, ``spot-loop`` that mesh
    after one Loop subdivision (11,702 vertices, the tests' mesh)."""
    if name == "spot.obj":
        return mm.load_mesh(mm.bundled_mesh_path())
    if name == "spot-loop":
        return attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")
    return mm.load_mesh(MESHES / name)


def crops(fractions, only=None, sides=None):
    """The crops of each fraction from either end of each axis (``only``: a subset of
    names such as ``crop10-x-low``; ``sides``: a subset of the six (axis, side) indices)."""
    for f in fractions:
        for axis in range(3):
            for k, side in enumerate(("low", "high")):
                name = f"crop{int(round(f * 100))}-{'xyz'[axis]}-{side}"
                if sides is not None and 2 * axis + k not in sides:
                    continue
                if only is None or name in only:
                    yield name, (lambda m, f=f, a=axis, s=side: attacks.crop(m, f, axis=a, side=s))


def chain(m: mm.Mesh, fraction: float = 0.3) -> mm.Mesh:
    m = attacks.crop(m, fraction, axis=1, side="high")
    m = attacks.simplify(m, 0.5)
    return attacks.similarity(m, ROTATION, scale=0.37, translation=(3.0, -1.0, 2.0))


def part_repeat(mesh, settings, fractions, only=None, extra=()):
    """Unit repeatability (module docstring); ``extra``: more (name, attack) pairs, run
    after the built-in ones (no similarity to undo)."""
    from scipy.spatial import cKDTree

    base = local_coordinates(mesh, settings, [1.0])[0]
    tree = cKDTree(np.asarray(mesh.vertices))
    tol = np.radians(settings.t_deg) / 4
    named = list(crops(fractions, only)) + [
        ("simplify50", lambda m: attacks.simplify(m, 0.5)),
        ("noise0.1", lambda m: attacks.noise(m, 0.1, seed=1)),
        (
            "similarity",
            lambda m: attacks.similarity(m, ROTATION, scale=2.7, translation=(1.0, 2.0, 3.0)),
        ),
        *extra,
    ]
    rows = []
    for name, fn in named:
        attacked = fn(mesh)
        v = np.asarray(attacked.vertices, np.float64)
        if name == "similarity":
            v = ((v - np.array([1.0, 2.0, 3.0])) / 2.7) @ ROTATION
        _, idx = tree.query(v)
        theta = local_coordinates(attacked, settings)
        share = np.mean(np.abs(theta - base[idx]) < tol, axis=1)
        best = int(np.argmax(share))
        rows.append(
            {
                "attack": name,
                "share_within_t4": float(share[best]),
                "share_g1": float(share[0]),
                "factor": float(settings.search_factors[best]),
            }
        )
        print(
            f"  repeat {name}: {share[best]:.3f} (g {settings.search_factors[best]:.3f}; "
            f"g=1: {share[0]:.3f})",
            flush=True,
        )
    return rows


def part_scale(mesh, fractions):
    """The two lengths rho can be taken from, after each attack over before: the median
    edge length (``edge_scale`` > 0) and sqrt(area) (sessions 7-8)."""
    from meshmark_jax.carriers.local_units import median_edge_length
    from meshmark_jax.core.mesh import triangle_areas

    def lengths(m):
        area = triangle_areas(np.asarray(m.vertices, np.float64), m.faces).sum()
        return median_edge_length(m), float(np.sqrt(area))

    edge0, root0 = lengths(mesh)
    named = list(crops(fractions)) + [
        ("simplify50", lambda m: attacks.simplify(m, 0.5)),
        ("similarity", lambda m: attacks.similarity(m, ROTATION, scale=2.7)),
    ]
    rows = []
    for name, fn in named:
        edge, root = lengths(fn(mesh))
        s = 2.7 if name == "similarity" else 1.0
        rows.append({"attack": name, "edge": edge / edge0 / s, "sqrt_area": root / root0 / s})
        print(f"  scale {name}: edge {rows[-1]['edge']:.4f} sqrt(A) {rows[-1]['sqrt_area']:.4f}")
    return rows


def part_tpr(
    mesh,
    settings,
    keys,
    fractions,
    only=None,
    chained=True,
    per_key=6,
    save=None,
    simplify=True,
    chain_crop=0.3,
    method="rule",
):
    """Each key: embed, then every attack; ``per_key`` < 6 takes that many of the six crop
    directions for each key, in turn (key k: directions per_key k, ..., mod 6), so that
    the keys share out the directions. ``save(rows)`` is called after every attack."""
    rows = []
    for index, key in enumerate(keys):
        sides = None if per_key >= 6 else {(per_key * index + i) % 6 for i in range(per_key)}
        named = [("none", lambda m: m)] + list(crops(fractions, only, sides))
        if chained:
            named += [
                (
                    f"crop{int(round(chain_crop * 100))}+simp50+sim",
                    lambda m: chain(m, chain_crop),
                )
            ]
        if chained and simplify:
            named += [("simplify50", lambda m: attacks.simplify(m, 0.5))]
        t0 = time.perf_counter()
        marked = embed_with_local(mesh, key, settings, method=method)
        embed_s = time.perf_counter() - t0
        mrms = mm.metrics.mrms(mesh, marked)
        for name, fn in named:
            attacked = fn(marked)
            t0 = time.perf_counter()
            glob = mm.detect(attacked, key, carriers="intervals")
            global_s = time.perf_counter() - t0
            loc = detect_local_many(attacked, [key], settings)
            local_s = time.perf_counter() - t0 - global_s
            p = float(combine_p_values(glob.p_value, loc.p_value[0]))
            rows.append(
                {
                    "key": key,
                    "attack": name,
                    "z_global": float(glob.z),
                    "p_global": float(glob.p_value),
                    "z_local": float(loc.z[0]),
                    "p_local": float(loc.p_value[0]),
                    "factor": float(loc.factor[0]),
                    "p_combined": p,
                    "mrms_pct": mrms,
                    "embed_s": embed_s,
                    "detect_s": time.perf_counter() - t0,
                    "global_s": global_s,
                    "local_s": local_s,
                }
            )
            if save is not None:
                save(rows)
            print(
                f"  key {key} {name}: z_global {glob.z:.2f} z_local {loc.z[0]:.2f} "
                f"p_comb {p:.2e} (g {loc.factor[0]:.2f})",
                flush=True,
            )
    return rows


def parse_variants(text):
    """``"passes=1;passes=2,target=0.8"`` -> [("passes=1", {"passes": 1}), ...]."""
    out = []
    for item in filter(None, text.split(";")):
        kw = {
            k: (int(v) if k == "passes" else float(v))
            for k, v in (pair.split("=") for pair in item.split(","))
        }
        out.append((item, kw))
    return out


def part_amplitude(mesh, settings, key=7, variants=None, method="rule"):
    """Combined MRMS and z for weaker local marks (the rule's target 0.8, 2 passes, or
    ``variants`` from ``parse_variants``) beside ``settings``: unattacked (both carriers)
    and after three crops (local)."""
    from dataclasses import replace

    from meshmark_jax.carriers.local import detect_local, embed_local

    alone = mm.metrics.mrms(mesh, mm.embed(mesh, key, carriers="intervals"))
    rows = [{"variant": "default mark alone", "mrms_combined": alone}]
    cut = {
        "crop10-x-low": (0.1, 0, "low"),
        "crop30-x-low": (0.3, 0, "low"),
        "crop50-z-high": (0.5, 2, "high"),
    }
    if variants is None:
        variants = [("target 0.8", {"target": 0.8}), ("passes 2", {"passes": 2})]
    for name, kw in [("as set", {})] + list(variants):
        s = replace(settings, **kw)
        marked = embed_with_local(mesh, key, s, method=method)
        row = {"variant": name, "mrms_combined": mm.metrics.mrms(mesh, marked)}
        row["mrms_local_alone"] = mm.metrics.mrms(mesh, embed_local(mesh, key, s))
        row["z_global/none"] = float(mm.detect(marked, key, carriers="intervals").z)
        row["z_local/none"] = float(detect_local(marked, key, s).z)
        for label, (f, axis, side) in cut.items():
            attacked = attacks.crop(marked, f, axis=axis, side=side)
            row[f"z_local/{label}"] = float(detect_local(attacked, key, s).z)
        rows.append(row)
        print(f"  amplitude {row}", flush=True)
    return rows


def part_band(mesh, settings, keys, fractions, widths=(0.0, 0.25, 0.5, 1.0), oracle=False):
    """Local z of each key's mark after each crop, with the vertices within w x rho of the
    boundary left out at detection (``LocalUnits.band``) for each w of ``widths``; the
    descriptor is computed once per attacked mesh, at the unattacked mesh's rho (an oracle
    scale, so that the tuning meshes' uneven edges, up to 35 % off after a crop, do not
    hide the band's effect). The marks are embedded with ``settings``: on a closed mesh
    the band changes nothing in the embedding. ``oracle``: also the z with the unmarked
    crop's residual replaced by the uncropped mesh's d_r (about the uncropped global centre,
    nearest vertex), the most that a residual a crop does not move could give (lever 1)."""
    from dataclasses import replace

    from meshmark_jax.carriers.local import _intervals, _rim, _samples, _smoother
    from meshmark_jax.carriers.local_units import (
        descriptor_radius,
        local_coordinate,
        local_params,
    )
    from meshmark_jax.core.analysis import analyse
    from meshmark_jax.core.statistics import Thresholds
    from meshmark_jax.detection.batched import detect_sorted, sorted_mesh

    lp = local_params(settings)
    rows = []
    for key in keys:
        marked = embed_with_local(mesh, key, settings, method="rule")
        iv = _intervals([key], lp)
        an0 = analyse(marked, lp, pad=True)
        d0 = np.asarray(an0.d, np.float64)[: mesh.n_vertices] * an0.norm.scale
        for name, fn in [("none", lambda m: m)] + list(crops(fractions)):
            attacked = fn(marked)
            an = analyse(attacked, lp, pad=True)
            ans = {"": an}
            if oracle:
                from scipy.spatial import cKDTree

                _, idx = cKDTree(np.asarray(marked.vertices)).query(attacked.vertices)
                d = np.zeros(an.d.shape[0], np.float32)
                d[: attacked.n_vertices] = d0[idx] / an.norm.scale
                ans["_truecentre"] = an._replace(d=d)
            g = descriptor_radius(mesh, settings) / descriptor_radius(attacked, settings)
            theta = local_coordinate(attacked, settings, g)
            row = {"key": key, "attack": name}
            for w in widths:
                s = replace(settings, band=float(w))
                for tag, a in ans.items():
                    sm = _samples(a, theta, _smoother(attacked, s), _rim(attacked, s))
                    sorted_ = sorted_mesh(sm.theta, sm.d, sm.valid)
                    out = detect_sorted(sorted_, iv, Thresholds.of(lp))
                    row[f"z_w{w:g}{tag}"] = float(np.asarray(out.z)[0])
            rows.append(row)
            print(f"  band key {key} {name}: {row}", flush=True)
    return rows


def part_null(mesh, settings, n_keys, which=("unmarked", "marked"), method="rule"):
    """Wrong keys on the unmarked mesh and on the one marked with key 7 (``which``; the
    default mark by ``method``)."""
    wrong = list(range(10**7, 10**7 + n_keys))
    suspects = {}
    if "unmarked" in which:
        suspects["unmarked"] = mesh
    if "marked" in which:
        suspects["marked"] = embed_with_local(mesh, 7, settings, method=method)
    out = {}
    for label, m in list(suspects.items()):
        for crop_name, fn in (
            ("none", lambda x: x),
            ("crop30-x-low", lambda x: attacks.crop(x, 0.3, 0, side="low")),
        ):
            suspect = fn(m)
            ev = local_evidence(suspect, settings)
            det = detect_local_many(suspect, wrong, settings, evidence=ev)
            rates = {str(a): float(np.mean(det.p_value <= a)) for a in (1e-2, 1e-3, 1e-4)}
            out[f"{label}/{crop_name}"] = {
                "n": n_keys,
                "rates": rates,
                "z_mean": float(det.z.mean()),
                "z_max": float(det.z.max()),
            }
            print(f"  null {label}/{crop_name}: {rates} z max {det.z.max():.2f}", flush=True)
    return out


def part_time(mesh, settings, reps=2):
    """Wall and CPU (user + system) seconds of the local detection (``local_evidence`` and
    one key) and of ``mm.detect`` on the unmarked mesh; the first rep includes compilation."""
    import os

    def timed(fn):
        t, c = time.perf_counter(), os.times()
        fn()
        c2 = os.times()
        return time.perf_counter() - t, c2.user + c2.system - c.user - c.system

    rows = []
    for rep in range(reps):
        lw, lc = timed(lambda: detect_local_many(mesh, [7], settings))
        gw, gc = timed(
            lambda: mm.detect(mm.Mesh(mesh.vertices.copy(), mesh.faces), 7, carriers="intervals")
        )
        rows.append(
            {"rep": rep, "local_wall": lw, "local_cpu": lc, "global_wall": gw, "global_cpu": gc}
        )
        print(f"  time rep {rep}: local {lw:.1f} s ({lc:.1f} CPU), global {gw:.1f} s", flush=True)
    return rows


def group(attack: str) -> str:
    """crop10-x-low -> crop10; other attacks as they are."""
    return attack.split("-")[0] if attack.startswith("crop") and "+" not in attack else attack


def summarize(result) -> str:
    """Markdown rows per mesh and attack group: trials, TPR of the local and combined
    p-values at 1e-6 / 1e-3 / 1e-2, median z, mean detection times (seconds)."""
    lines = []
    for name, entry in result["meshes"].items():
        rows = entry.get("tpr", [])
        for g in dict.fromkeys(group(r["attack"]) for r in rows):
            sel = [r for r in rows if group(r["attack"]) == g]
            pl = np.array([r["p_local"] for r in sel])
            pc = np.array([r["p_combined"] for r in sel])
            rates = " | ".join(
                f"{np.mean(pl <= a):.2f} / {np.mean(pc <= a):.2f}" for a in (1e-6, 1e-3, 1e-2)
            )
            zl = np.median([r["z_local"] for r in sel])
            zg = np.median([r["z_global"] for r in sel])
            ts = np.mean([r["local_s"] for r in sel]), np.mean([r["global_s"] for r in sel])
            lines.append(
                f"| {name} | {g} | {len(sel)} | {rates} | {zl:.2f} | {zg:.2f} "
                f"| {ts[0]:.0f} / {ts[1]:.0f} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="dilo.off")
    ap.add_argument("--keys", type=int, default=2)
    ap.add_argument("--parts", default="repeat,tpr,null")
    ap.add_argument("--fractions", default="0.1,0.3,0.5")
    ap.add_argument("--null-keys", type=int, default=2500)
    ap.add_argument("--crops", default=None, help="comma-separated crop names (default: all)")
    ap.add_argument("--step", type=float, default=1.04, help="factor grid step of rho")
    ap.add_argument("--largest", type=float, default=1.5, help="largest factor of rho")
    ap.add_argument(
        "--edge-scale",
        type=float,
        default=0.0,
        help="rho in median edge lengths (0: rho = 0.1 sqrt(area), sessions 7-8)",
    )
    ap.add_argument("--rim", action="store_true", help="leave out boundary vertices (s9)")
    ap.add_argument("--variants", default=None, help='--parts amplitude: "passes=1;..."')
    ap.add_argument("--global-method", default="rule", help="the default mark: rule or optimized")
    ap.add_argument("--oracle", action="store_true", help="--parts band: true-centre d_r too")
    ap.add_argument("--band", type=float, default=0.0, help="with --rim: w x rho band too")
    ap.add_argument("--passes", type=int, default=4, help="alternations of the two rules")
    ap.add_argument("--depth", type=float, default=0.0, help="local centres, x rho deep (s10)")
    ap.add_argument("--smooth", default=None, help="inner/outer/spread: the smooth residual (s11)")
    ap.add_argument("--highpass", type=float, default=0.25, help="the residual's high-pass")
    ap.add_argument("--scale", type=float, default=0.1, help="rho / sqrt(area), edge-scale 0")
    ap.add_argument("--h0", type=float, default=0.05, help="the coordinate's h0")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--null-of", default="unmarked,marked")
    ap.add_argument("--first-key", type=int, default=7)
    ap.add_argument("--no-simplify", action="store_true", help="skip simplify50 alone")
    ap.add_argument("--summarize", action="store_true", help="print --out's TPR tables")
    ap.add_argument("--chain-crop", type=float, default=0.3, help="the chain's crop fraction")
    ap.add_argument(
        "--per-key", type=int, default=6, help="crop directions per key (6: all, each key)"
    )
    ap.add_argument("--smoke", action="store_true", help="spot, one key, one crop, 100 nulls")
    args = ap.parse_args(argv)
    if args.summarize:
        print(summarize(json.loads(args.out.read_text())))
        return 0
    scale = {"edge_scale": args.edge_scale, "rim": args.rim, "passes": args.passes}
    scale["band"], scale["depth"] = args.band, args.depth
    scale["highpass"], scale["scale"], scale["h0"] = args.highpass, args.scale, args.h0
    if args.smooth:
        scale["smooth"] = tuple(float(x) for x in args.smooth.split("/"))
    settings = LocalUnits.study(step=args.step, largest=args.largest, **scale)
    only = None if args.crops is None else set(args.crops.split(","))
    null_of = args.null_of.split(",")
    fractions = [float(f) for f in args.fractions.split(",")]
    meshes, n_keys, n_null = args.meshes.split(","), args.keys, args.null_keys
    if args.smoke:
        meshes, n_keys, n_null, fractions = ["spot.obj"], 1, 100, [0.1]
        only, null_of = {"crop10-x-low"}, ["unmarked"]
        settings = LocalUnits.study(step=1.1, largest=1.25, **scale)
    parts = ["tpr", "null"] if args.smoke else args.parts.split(",")
    result = {
        "settings": settings.__dict__ | {"search_factors": list(settings.search_factors)},
        "meshes": {},
    }
    for name in meshes:
        print(name, flush=True)
        mesh, entry = load(name), {}
        if "scale" in parts:
            entry["scale"] = part_scale(mesh, fractions)
        if "repeat" in parts:
            entry["repeat"] = part_repeat(mesh, settings, fractions, only)
        if "tpr" in parts:
            keys = [args.first_key + k for k in range(n_keys)]

            def save(rows, entry=entry, name=name):
                entry["tpr"] = rows
                result["meshes"][name] = entry
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps(result, indent=1))

            entry["tpr"] = part_tpr(
                mesh,
                settings,
                keys,
                fractions,
                only,
                not args.smoke,
                args.per_key,
                save,
                not args.no_simplify,
                args.chain_crop,
                args.global_method,
            )
        if "band" in parts:
            keys = [args.first_key + k for k in range(n_keys)]
            entry["band"] = part_band(mesh, settings, keys, fractions, oracle=args.oracle)
        if "amplitude" in parts:
            variants = parse_variants(args.variants) if args.variants else None
            entry["amplitude"] = part_amplitude(
                mesh, settings, variants=variants, method=args.global_method
            )
        if "time" in parts:
            entry["time"] = part_time(mesh, settings)
        if "null" in parts:
            entry["null"] = part_null(mesh, settings, n_null, null_of, args.global_method)
        result["meshes"][name] = entry
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
