"""Reproduce the ROC/EER study of issue 3 with one command.

    python benchmarks/run_experiment.py                      # everything (long)
    python benchmarks/run_experiment.py --study paper --keys 100 --meshes fish
    python benchmarks/run_experiment.py --report-only        # rebuild RESULTS-experiment.md

Studies:
  paper      the paper's experiment (Fig. 3): simplification by quadric edge collapse and by
             Schroeder decimation (VTK) at 0/15/30/40/50/70 %, for Params.paper() and Params().
  benchmark  the benchmark's attack set (attacks.standard_attack_set) with Params().
  timing     the 1000-key paper experiment (quadric, 0/15/30/40/50 %) with Params(), timed.

Outputs: benchmarks/results/experiment-<study>-<mesh>-<params>/{results.json, summary.csv,
keys.csv.gz}, docs/roc-<mesh>-<params|benchmark>.png and benchmarks/RESULTS-experiment.md.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MESH_DIR = ROOT.parent / "shared" / "meshes"
MESH_FILES = {
    "fish": "fish.off",
    "dilo": "dilo.off",
    "stanford-bunny": "stanford-bunny.obj",
    "foot_vhacd": "foot_vhacd.off",
}
RESULTS = ROOT / "benchmarks" / "results"
DOCS = ROOT / "docs"
REPORT = ROOT / "benchmarks" / "RESULTS-experiment.md"
PAPER_LEVELS = (0, 15, 30, 40, 50, 70)


def _params(name):
    from meshmark_jax import Params

    return Params.paper() if name == "paper" else Params()


def _save(result, folder: Path, png: Path | None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    result.write(folder, plot=False)
    keys = folder / "keys.csv"
    with gzip.open(folder / "keys.csv.gz", "wt", compresslevel=9) as fh:
        fh.write(keys.read_text())
    keys.unlink()
    if png is not None:
        from meshmark_jax.evaluation.plots import roc_figure

        roc_figure(result, png)


def run_one(
    study: str,
    mesh_name: str,
    params_name: str,
    keys: int,
    workers: int,
    seed: int,
    results: Path = RESULTS,
    docs: Path = DOCS,
    mesh_path: Path | None = None,
):
    from meshmark_jax import load_mesh
    from meshmark_jax.evaluation import paper_attacks, run_experiment

    mesh = load_mesh(mesh_path or MESH_DIR / MESH_FILES[mesh_name])
    if study == "paper":
        attacks = paper_attacks(("quadric", "vtk"), PAPER_LEVELS)
        png = f"roc-{mesh_name}-{params_name}"
    elif study == "timing":
        attacks, png = "paper", None
    else:
        attacks, png = "benchmark", f"roc-{mesh_name}-benchmark"
    print(
        f"== {study}: {mesh_name} ({mesh.n_vertices} vertices), Params {params_name}, "
        f"{keys} keys, {workers} workers",
        flush=True,
    )
    result = run_experiment(
        mesh,
        n_keys=keys,
        attacks=attacks,
        params=_params(params_name),
        seed=seed,
        workers=workers,
        mesh_name=mesh_name,
        mrms_every=50 if study != "benchmark" else 25,
    )
    result.config.update(study=study, params_preset=params_name, machine=_machine())
    if study == "paper":
        result.config["attacks"] = "paper (quadric + vtk, 0/15/30/40/50/70 %)"
    folder = results / f"experiment-{study}-{mesh_name}-{params_name}"
    _save(result, folder, docs / f"{png}.png" if png else None)
    print(result.table(), flush=True)
    return result


def _machine() -> dict:
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "load_avg_at_end": [round(x, 2) for x in load] if load else None,
    }


# ----------------------------------------------------------------------------------------------
# The report


def _f(x, digits=3, fmt="f"):
    if x is None:
        return "-"
    return f"{x:.{digits}{fmt}}"


def _eer(s, prefix=""):
    lg = s.get(prefix + "log10_eer_gauss")
    return "-" if lg is None else f"1e{lg:.1f}"


def write_report(results: Path = RESULTS, report: Path = REPORT) -> Path:
    runs = []
    for path in sorted(results.glob("experiment-*/results.json")):
        run = json.loads(path.read_text())
        if "study" in run.get("config", {}):  # optimized_experiment.py's runs report elsewhere
            runs.append(run)
    lines = [
        "# The paper's experiment and the benchmark's attacks: measured",
        "",
        "Produced by `python benchmarks/run_experiment.py` (issue 3); each run's JSON/CSV is in",
        "`benchmarks/results/experiment-<study>-<mesh>-<params>/`, ROC curves in `docs/roc-*.png`.",
        "For each key k: embed with k, attack, detect with k (right) and with a wrong key.",
        "Columns: *det* = fraction of right keys called watermarked at the library's decision",
        "level (`Params.alpha`), *FA* = the same for wrong keys, *z* = mean +- sd of the",
        "calibrated z of the right key (wrong keys have z ~ N(0, 1) by construction), *EER G* =",
        "equal error rate from Gaussian fits of the right- and wrong-key z (*EER G D_w*: of D_w,",
        "the paper's statistic), *EER emp* = empirical EER (0 means the samples did not overlap:",
        "< 1 / keys), *TPR@1e-6 G* = Gaussian-fit true-positive rate at false-alarm 1e-6,",
        "*drift* = mean angle (deg) between the principal axes of the marked and attacked mesh,",
        "*MRMS* = embedding distortion, % of the bbox diagonal (mean over every 50th/25th key).",
        "",
        "Paper (Foot, 25,845 vertices, 1000 keys, Params.paper): EER ~1e-20 unattacked, ~1e-3",
        "after 50 % Schroeder decimation; principal-axis drift ~0.7 deg at 40 % simplification.",
        "",
    ]
    lines += _findings()
    lines += _targets(runs)
    for run in runs:
        c = run["config"]
        p = c["params"]
        lines += [
            f"## {c.get('study', '?')}: {c['mesh']} ({c['n_vertices']} vertices), "
            f"Params {c.get('params_preset', '?')}, {c['n_keys']} keys",
            "",
            f"Params: moments={p.get('moments')}, operator={p.get('operator')}, "
            f"t_deg={p.get('t_deg')}, b={p.get('b')}, alpha={p.get('alpha')}. "
            f"Wall {c['wall_s']:.0f} s on {c['workers']} workers "
            f"(machine: {c.get('machine', {})}).",
            "",
            "| attack | det | FA | z right | EER G | EER G D_w | EER emp | TPR@1e-6 G "
            "| TPR@1e-3 emp | drift deg | vertices | MRMS % |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for s in run["summary"]:
            lines.append(
                f"| {s['label']} | {_f(s['detection_rate'])} | {_f(s['false_alarm_rate'])} "
                f"| {_f(s['z_right_mean'], 1)} +- {_f(s['z_right_sd'], 1)} | {_eer(s)} "
                f"| {_eer(s, 'dw_')} | {_f(s['eer_empirical'], 4)} "
                f"| {_f(s['tpr_at_1e-6_gauss'])} | {_f(s['tpr_at_1e-3_empirical'])} "
                f"| {_f(s['axis_drift_deg_mean'], 3)} | {_f(s['vertices_mean'], 0)} "
                f"| {_f(s['embed_mrms_pct_mean'], 4)} |"
            )
        if run.get("errors"):
            lines.append(
                f"\n{len(run['errors'])} attacked meshes failed, e.g. `{run['errors'][0]}`."
            )
        lines.append("")
    lines += _benchmark_comparison()
    report.write_text("\n".join(lines) + "\n")
    return report


def _findings() -> list[str]:
    """What the committed runs (2026-12-14, 2-core machine shared with other jobs) showed."""
    return [
        "## Findings (committed runs; key counts were cut by machine time, see each table)",
        "",
        "- **The paper's scheme as written (`Params.paper()`: vertex moments, t = 1.4 deg) does",
        "  not reproduce the paper on these meshes.** Unattacked it is fine (fish: z = 8.9,",
        "  EER 1e-15.7; dilo 1e-13.9; bunny 1e-15.7), but vertex-moment axes drift by 0.45-2.9",
        "  deg (fish), 1.2-9 deg (dilo) and 0.8-3.9 deg (bunny) already at 15-50 %",
        "  simplification, more than t/2 = 0.7 deg, and the",
        "  mark is gone: EER 1e-1.1 (quadric) / 1e-2.1 (VTK) at 15 % on fish, 0.3-0.5 from 30 %.",
        "  The paper reports 0.7 deg at 40 % on its Foot.",
        "- **The library default (surface moments, t = 0.7, eps = 0.35 deg, umbrella H)",
        "  reproduces and, on fish and the bunny, beats the paper's 1e-3 at 50 %:** fish",
        "  EER 1e-6.5 (quadric, 50 keys; 1e-5.7 with 200 keys) / 1e-6.4 (VTK), bunny 1e-4.7 /",
        "  1e-7.8, all right keys detected",
        "  at the 1e-6 decision level except 1 of 20 (bunny, quadric 50 %). Surface-moment axes",
        "  drift only 0.002-0.05 deg. **dilo fails with quadric simplification** (EER 1e-0.9 at",
        "  50 %, z 2.3) although its axis drifts 0.003 deg: the loss there is in the residuals",
        "  d_r = r - H r of the 1-ring operator after re-meshing, not in the frame; with VTK",
        "  decimation dilo keeps EER 1e-4.3 at 50 %.",
        "- **70 % simplification is not survived** except bunny/VTK (TPR@1e-6 0.99): fish",
        "  TPR@1e-6 0.32 / 0.25, bunny quadric 0.35, dilo 0.",
        "- **Benchmark attacks (default Params):** on fish every key is detected after noise up",
        "  to 0.5 %, smoothing up to 50 iterations, quantisation down to 8 bits (7 bits: 46 %),",
        "  midpoint and Loop subdivision, similarity and reordering. The bunny holds noise 0.5 %,",
        "  quantisation 8 bits and both subdivisions, but smoothing 30 only for 42 % of keys.",
        "  dilo is fragile: noise 0.3 %, smoothing 30 and quantisation 9-8 bits remove the mark",
        "  (Loop 42 %, midpoint 83 %). **Cropping (10/30/50 %) defeats it on every mesh** (z ~ 0):",
        "  the principal axis turns by 15-90 deg, so the scheme's frame is lost.",
        "- **Embedding MRMS is 0.024 % (fish, bunny) to 0.038-0.045 % (dilo), above the 0.01 %",
        "  target** (the benchmark's best published: 0.008-0.012 %): the G1/G2 rule at b = 0.6,",
        "  target 0.5 moves every tail vertex. Not met.",
        "- The 'drift' of the similarity attack (74 deg) is the rotation itself: drift compares",
        "  axes in input coordinates and is meaningful only for attacks that do not rotate.",
        "- Gaussian-fit EERs far below 1 / keys are extrapolations of the fitted tails (the",
        "  paper's 1e-20 is one too); the empirical EER is 0 wherever the samples did not overlap.",
        "",
        "## Time (issue 5)",
        "",
        "Timing study (`--study timing`): fish, Params(), quadric 0/15/30/40/50 %, 2 workers,",
        "MRMS on every 50th key. Latest run (2026-12-14 21:23 UTC, machine otherwise quiet,",
        "after the host-side speedups of the analysis and simplification wrappers): **1000 keys",
        "in 279 s wall** against the <= 5 min target: **met**. CPU time per key: median 0.38 s,",
        "mean 0.46 s (embedding 0.074 s; per quadric level: fast-simplification itself ~38 ms,",
        "trimesh's wrapper, validation and our re-indexing ~26 ms, padded analysis ~20 ms,",
        "detection of the right and wrong key ~6 ms); ~20 s of the wall is compilation (one per",
        "size bucket and worker). Before those speedups the same run took 345 s; a 200-key run",
        "at load 3-3.5 took 130 s; at load 8-15 runs were 3-10x slower.",
        "",
        "The 200-key run also shows how much the Gaussian-fit EER depends on the sample: fish",
        "quadric 50 % gives 1e-5.7 with 200 keys against 1e-6.5 with 50 keys (the wrong-key sd",
        "is better estimated), so the EER <= 1e-6 target at 50 % is *not* robustly met on fish.",
        "",
    ]


def _find(run, attack, level):
    for s in run["summary"]:
        if s["attack"] == attack and str(s["level"]) == str(level):
            return s
    return None


def _of_study(runs, study: str):
    """``(run, its config)`` for the runs of one study (``"paper"`` or ``"benchmark"``)."""
    return [(run, run["config"]) for run in runs if run["config"].get("study") == study]


def _targets(runs) -> list[str]:
    """Issue 3's targets, one line per run."""
    out = [
        "## Against the targets of issue 3",
        "",
        "Simplification (paper study): EER from Gaussian fits of z (of D_w in brackets), "
        "TPR at false-alarm 1e-6 (Gaussian fit / empirical detection rate at the library's "
        "decision level), axis drift at 40 %.",
        "",
        "| mesh | Params | keys | EER 50 % quadric | EER 50 % vtk | TPR@1e-6 70 % quadric "
        "| TPR@1e-6 70 % vtk | drift 40 % q / vtk (deg) | MRMS % |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for run, c in _of_study(runs, "paper"):
        q50, v50 = _find(run, "quadric", 50), _find(run, "vtk", 50)
        q70, v70 = _find(run, "quadric", 70), _find(run, "vtk", 70)
        q40, v40 = _find(run, "quadric", 40), _find(run, "vtk", 40)

        def e(s):
            return "-" if s is None else f"{_eer(s)} ({_eer(s, 'dw_')})"

        def t(s):
            return "-" if s is None else f"{_f(s['tpr_at_1e-6_gauss'])} / {_f(s['detection_rate'])}"

        drift = (
            f"{_f(q40 and q40['axis_drift_deg_mean'], 3)} / "
            f"{_f(v40 and v40['axis_drift_deg_mean'], 3)}"
        )
        out.append(
            f"| {c['mesh']} | {c.get('params_preset')} | {c['n_keys']} | {e(q50)} "
            f"| {e(v50)} | {t(q70)} | {t(v70)} | {drift} "
            f"| {_f(run['summary'][0]['embed_mrms_pct_mean'], 4)} |"
        )
    out += [
        "",
        "Benchmark attacks (Params default): detection rate at the library's decision "
        "level / TPR@1e-6 from the Gaussian fit.",
        "",
        "| mesh | keys | noise 0.3 % | smoothing 30 | quantisation 8 bits | Loop "
        "| midpoint | crop 10 % | simplification 70 % | MRMS % |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run, c in _of_study(runs, "benchmark"):
        cells = []
        for attack, level in (
            ("noise", 0.3),
            ("smoothing", 30),
            ("quantization", 8),
            ("subdivision", "loop"),
            ("subdivision", "midpoint"),
            ("crop", 10),
            ("simplification", 70),
        ):
            s = _find(run, attack, level)
            cells.append(
                "-"
                if s is None
                else f"{_f(s['detection_rate'], 2)} / {_f(s['tpr_at_1e-6_gauss'], 2)}"
            )
        out.append(
            f"| {c['mesh']} | {c['n_keys']} | "
            + " | ".join(cells)
            + f" | {_f(run['summary'][0]['embed_mrms_pct_mean'], 4)} |"
        )
    out.append("")
    return out


def _benchmark_comparison() -> list[str]:
    return [
        "## Beside the benchmark's published figures (Wang et al., SMI 2010)",
        "",
        "Wang et al. (SMI 2010), Venus model, 64-bit payload, bit error rate (0 = perfect) for",
        "Cho et al. 2007 and Wang et al., perceptual (P) / geometric (G) protocols, at MRMS",
        "0.008 / 0.069 / 0.012 / 0.018 %. Our scheme is a one-bit detector (is this key's mark",
        "present?), not a 64-bit payload; the comparable figure is our detection rate at a",
        "stated false-alarm probability (above), at the embedding MRMS stated above.",
        "",
        "| attack | Cho (P) | Wang (P) | Cho (G) | Wang (G) |",
        "|---|---|---|---|---|",
        "| noise 0.05 / 0.10 / 0.30 / 0.50 % | .01/.03/.13/.28 | 0/.01/.08/.16 | 0/.01/.10/.24 "
        "| .02/.15/.29/.40 |",
        "| smoothing 5 / 10 / 30 / 50 | .10/.23/.38/.45 | 0/.01/.07/.14 | .06/.16/.34/.42 "
        "| .06/.18/.39/.51 |",
        "| quantisation 11 / 10 / 9 / 8 / 7 | 0/.04/.14/.26/.46 | 0/.01/.01/.05/.17 "
        "| 0/.02/.06/.18/.41 | .01/.17/.27/.39/.53 |",
        "| subdivision midpoint / sqrt3 / Loop | .04/.14/.16 | 0/0/0 | .02/.09/.09 | 0/.01/.01 |",
        "",
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", choices=["all", "paper", "benchmark", "timing"], default="all")
    ap.add_argument("--meshes", default="fish,dilo,stanford-bunny")
    ap.add_argument("--params", choices=["both", "paper", "default"], default="both")
    ap.add_argument("--keys", type=int, default=1000, help="keys of the paper study")
    ap.add_argument("--bench-keys", type=int, default=100, help="keys of the benchmark study")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument(
        "--out",
        type=Path,
        help="one folder for the results, the ROC figures and "
        "the report (default: benchmarks/results, docs, benchmarks)",
    )
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a quick check that the script runs: the timing study (the paper's "
        "attacks) on the bundled spot mesh, 2 keys, one worker",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    out = {}
    if args.out:
        out = {"results": args.out, "docs": args.out}
    mesh_path = None
    if args.smoke:
        from meshmark_jax import bundled_mesh_path

        args.study, args.meshes, args.keys, args.workers = "timing", "spot", 2, 1
        mesh_path = bundled_mesh_path()
    if not args.report_only:
        meshes = [m for m in args.meshes.split(",") if m]
        plist = ["paper", "default"] if args.params == "both" else [args.params]
        t0 = time.perf_counter()
        if args.study in ("all", "paper"):
            for mesh in meshes:
                for pname in plist:
                    run_one("paper", mesh, pname, args.keys, args.workers, args.seed, **out)
        if args.study in ("all", "benchmark"):
            for mesh in meshes:
                run_one(
                    "benchmark", mesh, "default", args.bench_keys, args.workers, args.seed, **out
                )
        if args.study in ("all", "timing"):
            run_one(
                "timing",
                meshes[0],
                "default",
                args.keys,
                args.workers,
                args.seed,
                mesh_path=mesh_path,
                **out,
            )
        print(f"total {time.perf_counter() - t0:.0f} s")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        print(f"wrote {write_report(args.out, args.out / REPORT.name)}")
    else:
        print(f"wrote {write_report()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
