"""Pareto study: distortion (MRMS) vs detection z for the G1/G2 rule and the optimiser.

    python benchmarks/pareto.py [--meshes fish.off,...] [--keys 3] [--quick]

For each mesh and key: the G1/G2 rule at several strengths (Params.target / Params.reach) and
the robust optimiser (``embed(..., method="optimized", robust=True)``) at several lambdas;
for each result the MRMS (% of the bounding-box diagonal, ``metrics.mrms``), the detection z
unattacked and after 50 % quadric simplification (``attacks.simplify(m, 0.5)``). Also the
soft-ratio error table (tau -> 0) and the timing of both embedders on the 35k-vertex bunny
(compile apart, median of repeats, both in the same process).

Writes benchmarks/results/pareto.json, docs/pareto.png and benchmarks/RESULTS-optimize.md.
Results are cached per run in the JSON, so an interrupted study resumes.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks, metrics  # noqa: E402
from meshmark_jax.analysis import analyse  # noqa: E402
from meshmark_jax.keys import labelled_intervals  # noqa: E402
from meshmark_jax.optimize import embed_optimized  # noqa: E402
from meshmark_jax.score import detection_arrays  # noqa: E402
from meshmark_jax.soft import soft_ratio_jit  # noqa: E402
from meshmark_jax.statistics import Thresholds  # noqa: E402

MESHES = ROOT.parent / "shared" / "meshes"
OUT_JSON = ROOT / "benchmarks" / "results" / "pareto.json"
OUT_PNG = ROOT / "docs" / "pareto.png"
OUT_MD = ROOT / "benchmarks" / "RESULTS-optimize.md"

RULE_STRENGTHS = [  # (target, reach): weakest first
    (0.9, 1.5), (0.8, 2.0), (0.6, 3.0), (0.5, math.inf), (0.2, math.inf),
]  # fmt: skip
LAMBDAS = [0.25, 0.5, 1.0, 2.0, 4.0]
TAUS = [1.0, 0.3, 0.1, 0.03, 0.01]


def load_cache() -> dict:
    if OUT_JSON.exists():
        return json.loads(OUT_JSON.read_text())
    return {}


def save_cache(data: dict) -> None:
    OUT_JSON.parent.mkdir(parents=True, exist_ok=True)
    OUT_JSON.write_text(json.dumps(data, indent=1, default=float))


def evaluate(mesh, marked, key, params) -> dict:
    z = mm.detect(marked, key, params).z
    simplified = attacks.simplify(marked, 0.5)
    z50 = mm.detect(simplified, key, params).z
    return {"mrms_pct": metrics.mrms(mesh, marked), "z": z, "z_simplify50": z50}


def run_pareto(names, keys, params, data) -> None:
    runs = data.setdefault("runs", {})
    for name in names:
        mesh = mm.load_mesh(MESHES / name)
        for key in keys:
            for target, reach in RULE_STRENGTHS:
                tag = f"{name}|rule|{target}|{reach}|{key}"
                if tag in runs:
                    continue
                p = params.replace(target=target, reach=reach)
                t0 = time.perf_counter()
                marked = mm.embed(mesh, key, p, check=False)
                row = {"mesh": name, "method": "rule", "target": target, "reach": reach,
                       "key": key, "embed_s": time.perf_counter() - t0}
                row.update(evaluate(mesh, marked, key, params))
                runs[tag] = row
                print(tag, {k: round(v, 4) for k, v in row.items() if isinstance(v, float)},
                      flush=True)
                save_cache(data)
            for lam in LAMBDAS:
                tag = f"{name}|optimized|{lam}|{key}"
                if tag in runs:
                    continue
                t0 = time.perf_counter()
                marked, info = mm.embed(mesh, key, params, method="optimized", lam=lam,
                                        robust=True, progress=False, return_info=True)
                row = {"mesh": name, "method": "optimized", "lam": lam, "key": key,
                       "embed_s": time.perf_counter() - t0, "steps": info["steps"],
                       "soft_z": info["soft_z"]}
                row.update(evaluate(mesh, marked, key, params))
                runs[tag] = row
                print(tag, {k: round(v, 4) for k, v in row.items() if isinstance(v, float)},
                      flush=True)
                save_cache(data)


def soft_table(names, params) -> dict:
    """max |soft - hard| of D_w and z over meshes (unmarked and marked) and three keys."""
    err = {str(t): [0.0, 0.0] for t in TAUS}
    for name in names:
        mesh = mm.load_mesh(MESHES / name)
        for m in (mesh, mm.embed(mesh, 7, params, check=False)):
            an = analyse(m, params)
            for key in (7, 8, 9):
                iv = labelled_intervals(mm.Key.from_secret(key), params)
                hard = detection_arrays(an.samples, iv, Thresholds.of(params))
                for t in TAUS:
                    soft = soft_ratio_jit(an.samples, iv, Thresholds.of(params), t)
                    e = err[str(t)]
                    e[0] = max(e[0], abs(float(soft.ratio - hard.ratio)))
                    e[1] = max(e[1], abs(float(soft.z - hard.z)))
    return err


def timing(params, repeats: int = 3) -> dict:
    mesh = mm.load_mesh(MESHES / "stanford-bunny.obj")
    out = {"mesh": "stanford-bunny.obj", "vertices": mesh.n_vertices}

    def timed(fn):
        t0 = time.perf_counter()
        fn()
        return time.perf_counter() - t0

    def opt():
        return embed_optimized(mesh, 5, params, robust=True, progress=False)

    def opt_plain():
        return embed_optimized(mesh, 5, params, robust=False, progress=False)

    def rule():
        return mm.embed(mesh, 5, params, check=False)

    import jax

    for label, fn in (("rule", rule), ("optimized_robust", opt), ("optimized_plain", opt_plain)):
        jax.clear_caches()  # the first call then includes every compilation it needs
        first = timed(fn)
        runs = [timed(fn) for _ in range(repeats)]
        out[label] = {"first_call_s": first, "median_s": statistics.median(runs), "runs_s": runs,
                      "compile_s_estimate": first - statistics.median(runs)}
    return out


def summarise(data) -> dict:
    """Per mesh and setting: means over keys; then the domination measures."""
    groups: dict = {}
    for row in data["runs"].values():
        if row["method"] == "rule":
            setting = f"rule t={row['target']} reach={row['reach']}"
        else:
            setting = f"optimized lam={row['lam']}"
        groups.setdefault(row["mesh"], {}).setdefault(setting, []).append(row)
    summary = {}
    for name, settings in groups.items():
        rows = {}
        for setting, items in settings.items():
            rows[setting] = {
                "method": items[0]["method"], "n_keys": len(items),
                **{k: float(np.mean([it[k] for it in items]))
                   for k in ("mrms_pct", "z", "z_simplify50", "embed_s")},
            }  # fmt: skip
        rule = sorted((v for v in rows.values() if v["method"] == "rule"),
                      key=lambda v: v["mrms_pct"])
        dom = []
        for setting, v in rows.items():
            if v["method"] != "optimized":
                continue
            entry = {"setting": setting, "mrms_pct": v["mrms_pct"], "z50": v["z_simplify50"]}
            xm = [r["mrms_pct"] for r in rule]
            z50 = [r["z_simplify50"] for r in rule]
            if xm[0] <= v["mrms_pct"] <= xm[-1]:
                entry["rule_z50_at_equal_mrms"] = float(np.interp(v["mrms_pct"], xm, z50))
                if entry["rule_z50_at_equal_mrms"] > 0.5:  # a ratio to ~0 means nothing
                    entry["z50_gain"] = v["z_simplify50"] / entry["rule_z50_at_equal_mrms"]
            # rule's MRMS needed for the same z50 (rule z50 grows with its MRMS; take the
            # cheapest rule setting reaching it, linear between settings)
            order = np.argsort(z50)
            zs, ms = np.array(z50)[order], np.array(xm)[order]
            if zs[0] <= v["z_simplify50"] <= zs[-1]:
                entry["rule_mrms_at_equal_z50"] = float(np.interp(v["z_simplify50"], zs, ms))
                entry["mrms_ratio"] = v["mrms_pct"] / entry["rule_mrms_at_equal_z50"]
            elif v["z_simplify50"] > zs[-1]:
                entry["rule_mrms_at_equal_z50"] = None
                entry["note"] = "z50 above every rule setting"
            dom.append(entry)
        summary[name] = {"settings": rows, "domination": dom}
    return summary


def plot(summary, data) -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary)
    fig, axes = plt.subplots(2, len(names), figsize=(4.2 * len(names), 7), squeeze=False)
    for col, name in enumerate(names):
        rows = summary[name]["settings"]
        for row_i, (field, title) in enumerate((("z", "no attack"),
                                                ("z_simplify50", "after 50 % simplification"))):
            ax = axes[row_i][col]
            for method, style in (("rule", "o-"), ("optimized", "s-")):
                pts = sorted((v["mrms_pct"], v[field]) for v in rows.values()
                             if v["method"] == method)
                if pts:
                    x, y = zip(*pts, strict=True)
                    label = "G1/G2 rule" if method == "rule" else "optimised (robust)"
                    ax.plot(x, y, style, label=label)
            ax.axhline(math.sqrt(2 * math.log(1 / data["params"]["alpha"])), color="grey",
                       lw=0.8, ls="--", label="decision z (alpha)")
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel("MRMS, % of bbox diagonal")
            ax.set_ylabel("detection z")
            ax.set_title(f"{name}: {title}", fontsize=10)
            ax.grid(alpha=0.3)
            if row_i == 0 and col == 0:
                ax.legend(fontsize=8)
    fig.suptitle(f"mean over {data['n_keys']} keys; t_deg={data['params']['t_deg']}")
    fig.tight_layout()
    OUT_PNG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT_PNG, dpi=110)


def write_md(summary, data) -> None:
    lines = ["# Optimised embedding: measured results", ""]
    p = data["params"]
    lines += [f"Produced by `python benchmarks/pareto.py` (raw numbers: "
              f"benchmarks/results/pareto.json, figure: docs/pareto.png). Params: "
              f"t_deg={p['t_deg']}, b={p['b']}, moments={p['moments']}, "
              f"operator={p['operator']}; keys {data['keys']}; attack: "
              f"`attacks.simplify(m, 0.5)` (quadric). Optimiser: robust=True, Adam(0.05), "
              f"200 steps, tau=0.15, defaults of `embed_optimized`.", ""]
    lines += ["## Soft ratio vs hard ratio (tau -> 0)", "",
              f"max |soft - hard| over {', '.join(data['soft_meshes'])} (unmarked and "
              "G1/G2-marked) and keys 7, 8, 9:", "",
              "| tau | D_w error | z error |", "|---|---|---|"]
    for t, (er, ez) in data["soft_table"].items():
        lines.append(f"| {t} | {er:.4f} | {ez:.3f} |")
    lines += ["", "## Pareto points (mean over keys)", "",
              "| mesh | setting | MRMS % | z | z after 50 % simplification | embed s |",
              "|---|---|---|---|---|---|"]
    for name, s in summary.items():
        for setting, v in sorted(s["settings"].items(), key=lambda kv: (kv[1]["method"],
                                                                        kv[1]["mrms_pct"])):
            lines.append(f"| {name} | {setting} | {v['mrms_pct']:.4f} | {v['z']:.2f} | "
                         f"{v['z_simplify50']:.2f} | {v['embed_s']:.1f} |")
    lines += ["", "## Domination (target: >= 1.5x z50 at equal MRMS, or <= 0.5x MRMS at "
              "equal z50)", "",
              "Rule curve interpolated linearly between its settings; blank: outside its range.",
              "", "| mesh | optimiser | MRMS % | z50 | rule z50 at equal MRMS | gain | "
              "rule MRMS at equal z50 | MRMS ratio |", "|---|---|---|---|---|---|---|---|"]
    for name, s in summary.items():
        for e in s["domination"]:
            def f(k, fmt, e=e):
                v = e.get(k)
                return format(v, fmt) if isinstance(v, float) else (e.get("note", "") if
                                                                   k == "mrms_ratio" else "")
            lines.append(f"| {name} | {e['setting']} | {e['mrms_pct']:.4f} | {e['z50']:.2f} | "
                         f"{f('rule_z50_at_equal_mrms', '.2f')} | {f('z50_gain', '.2f')} | "
                         f"{f('rule_mrms_at_equal_z50', '.4f')} | {f('mrms_ratio', '.2f')} |")
    lines += ["", "Verdict per mesh (optimiser settings inside the rule's range):", ""]
    for name, s in summary.items():
        gains = [e["z50_gain"] for e in s["domination"] if "z50_gain" in e]
        ratios = [e["mrms_ratio"] for e in s["domination"] if "mrms_ratio" in e]
        best_rule = max(v["z_simplify50"] for v in s["settings"].values()
                        if v["method"] == "rule")
        best_opt = max(v["z_simplify50"] for v in s["settings"].values()
                       if v["method"] == "optimized")
        text = f"- {name}: "
        text += (f"z50 gain at equal MRMS {min(gains):.2f}-{max(gains):.2f}x; " if gains
                 else "rule z50 <= 0.5 wherever the MRMS ranges overlap; ")
        text += (f"MRMS ratio at equal z50 {min(ratios):.2f}-{max(ratios):.2f}; " if ratios
                 else "")
        text += f"best z50: optimiser {best_opt:.2f}, rule {best_rule:.2f}."
        lines.append(text)
    if "timing" in data:
        t = data["timing"]
        lines += ["", f"## Speed ({t['mesh']}, {t['vertices']} vertices, this 2-core CPU, "
                  "shared with other jobs: medians of 3, same process)", "",
                  "| embedder | first call s (after jax.clear_caches) | median after compile s | "
                  "compile s (estimate) |", "|---|---|---|---|"]
        for label in ("rule", "optimized_plain", "optimized_robust"):
            v = t[label]
            lines.append(f"| {label} | {v['first_call_s']:.2f} | {v['median_s']:.2f} | "
                         f"{v['compile_s_estimate']:.2f} |")
    OUT_MD.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--meshes", default="fish.off,stanford-bunny.obj,dilo.off")
    ap.add_argument("--keys", type=int, default=3)
    ap.add_argument("--skip-timing", action="store_true")
    ap.add_argument("--report-only", action="store_true", help="re-plot from the JSON")
    args = ap.parse_args(argv)
    params = mm.Params()  # read at run time: the lead may retune the defaults
    names = args.meshes.split(",")
    keys = [101 + 100 * i for i in range(args.keys)]
    data = load_cache()
    pdict = {k: getattr(params, k) for k in ("t_deg", "eps_deg", "b", "min_vertices",
                                             "moments", "operator", "alpha")}
    if data.get("params") != pdict:
        data = {"params": pdict}  # other defaults: start over
    data.update(keys=keys, n_keys=len(keys), meshes=names)
    if not args.report_only:
        run_pareto(names, keys, params, data)
        if "soft_table" not in data:
            data["soft_meshes"] = names[:2]
            data["soft_table"] = soft_table(names[:2], params)
            save_cache(data)
        if not args.skip_timing:
            data["timing"] = timing(params)
            save_cache(data)
    summary = summarise(data)
    data["summary"] = summary
    save_cache(data)
    plot(summary, data)
    write_md(summary, data)
    print(OUT_MD.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
