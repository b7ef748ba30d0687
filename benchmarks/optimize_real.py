"""The optimiser against the real attacks, beside the G1/G2 rule and the previous optimiser.

For each mesh and key, up to four embeddings (``--methods``; the default runs the first,
second and fourth):

- ``rule``: the G1/G2 rule with the default ``Params`` (its own MRMS, about 0.02 %);
- ``rule@budget``: the same offsets scaled down onto the MRMS budget (the rule at the same
  distortion as the optimisers);
- ``old robust``: the optimiser before the real attacks were put in its loop
  (``method="optimized", robust=True, lam=1`` at commit 0a729cc, run from that commit's tree:
  ``--old-tree``, made with ``git archive 0a729cc meshmark_jax | tar -x -C DIR``);
- ``optimized``: ``method="optimized"`` with ``OptimizeConfig(max_mrms=BUDGET)``.

Each marked mesh is attacked (quadric and VTK 50/70 %, noise 0.3 %, smoothing 30, 8-bit
quantisation, Loop subdivision), the right key's z measured, and ``--wrong`` wrong keys are
detected on the first key's attacked meshes (``detect_many``) for the null. Per attack: the
share of right keys detected at p <= 1e-6, mean z and the Gaussian-fit EER and TPR at 1e-6
(``gaussian_fit_metrics``). Raw rows go to ``--out`` (JSON, written after every mesh).

    python benchmarks/optimize_real.py --meshes fish.off --keys 3 --wrong 200
    python benchmarks/optimize_real.py --meshes dilo.off --save-marks DIR --false-alarm 10000
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.embedding.optimize import OptimizeConfig, optimize  # noqa: E402
from meshmark_jax.metrics.distortion import mrms  # noqa: E402

try:  # the study helpers move to evaluation/ (issue 11)
    from meshmark_jax.evaluation.roc import gaussian_fit_metrics  # noqa: E402
except ImportError:
    from meshmark_jax.evaluation import gaussian_fit_metrics  # noqa: E402

# MESHMARK_MESHES: the folder of test meshes (default: ../shared/meshes beside the checkout)
MESHES = Path(
    os.environ.get("MESHMARK_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes")
)
ATTACKS = [
    ("none", None),
    ("quadric 50", partial(attacks.simplify, ratio=0.5)),
    ("quadric 70", partial(attacks.simplify, ratio=0.7)),
    ("vtk 50", partial(attacks.simplify, ratio=0.5, method="vtk")),
    ("vtk 70", partial(attacks.simplify, ratio=0.7, method="vtk")),
    ("noise 0.3", partial(attacks.noise, amplitude_pct=0.3, seed=1)),
    ("smooth 30", partial(attacks.smooth, iterations=30, lam=0.03)),
    ("quantize 8", partial(attacks.quantize, bits=8)),
    ("loop", partial(attacks.subdivide, scheme="loop")),
]
OLD = """
import sys, numpy as np
import meshmark_jax as mm
m = mm.load_mesh(sys.argv[1])
for k in sys.argv[3].split(","):
    out = mm.embed(m, int(k), method="optimized", robust=True, lam=1.0, progress=False)
    np.save(f"{sys.argv[2]}/{k}.npy", out.vertices)
"""


def _round(d: dict) -> dict:
    return {k: round(float(v), 2) for k, v in d.items()}


def old_robust(path: Path, keys: list[int], tree: Path) -> dict[int, mm.Mesh]:
    """Marks from the previous optimiser, run from its own source tree in a subprocess."""
    faces = mm.load_mesh(path).faces
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, PYTHONPATH=str(tree))
        subprocess.run(
            [sys.executable, "-c", OLD, str(path), tmp, ",".join(map(str, keys))],
            check=True,
            env=env,
            cwd=tree,
        )
        return {k: mm.Mesh(np.load(f"{tmp}/{k}.npy"), faces) for k in keys}


def scaled_rule(mesh: mm.Mesh, marked: mm.Mesh, budget: float, measured: float) -> mm.Mesh:
    """The rule's displacement scaled onto the budget (radial moves stay radial)."""
    s = min(1.0, 0.995 * budget / measured)
    return mm.Mesh(mesh.vertices + s * (marked.vertices - mesh.vertices), mesh.faces)


def evaluate(
    marked: dict[int, mm.Mesh], wrong: list[int], params: mm.Params, only: list[str] | None = None
) -> dict:
    """Right-key z per attack and key, wrong-key z on the first key's attacked meshes."""
    rows = {}
    first = min(marked)
    for name, attack in ATTACKS:
        if only and name not in only:
            continue
        zs, null = [], []
        for k, m in marked.items():
            a = m if attack is None else attack(m)
            zs.append(float(mm.detect(a, k, params).z))
            if k == first and wrong:
                null = mm.detect_many(a, wrong, params).z.astype(float).tolist()
        rows[name] = {"right": zs, "wrong": null}
    return rows


def summarise(rows: dict) -> dict:
    out = {}
    for name, r in rows.items():
        right = np.asarray(r["right"])
        fit = gaussian_fit_metrics(right, np.asarray(r["wrong"]), fars=(1e-6,))
        out[name] = {
            "det": float(np.mean(right >= 4.7534)),
            "z": float(right.mean()),
            "sd": float(right.std(ddof=1)) if right.size > 1 else 0.0,
            "log10_eer": fit.log10_eer,
            "tpr": fit.tpr.get(1e-6),
        }
    return out


def false_alarm(args) -> int:
    """Wrong keys on saved optimised marks: the null must not depend on how it was made."""
    from meshmark_jax.detection.detect import z_threshold

    params = mm.Params()
    wrong = [10**7 + i for i in range(args.false_alarm)]
    out = {}
    for name in args.meshes:
        faces = mm.load_mesh(MESHES / name).faces
        for f in sorted(args.save_marks.glob(f"{name}-optimized-*.npy"))[:1]:
            t0 = time.perf_counter()
            z = mm.detect_many(mm.Mesh(np.load(f), faces), wrong, params).z.astype(float)
            row = {
                "keys": len(wrong),
                "mean": float(z.mean()),
                "sd": float(z.std()),
                "above_1e-3": int(np.sum(z > z_threshold(1e-3))),
                "above_1e-6": int(np.sum(z > z_threshold(1e-6))),
                "max": float(z.max()),
                "seconds": time.perf_counter() - t0,
            }
            out[f.name] = row
            print(f.name, row, flush=True)
    path = args.out.with_name("false_alarm_optimized.json")
    path.write_text(json.dumps(out, indent=1))
    return 0


def report(results: dict) -> str:
    """Markdown: one table per mesh, attack rows x embedder columns."""
    lines = []
    for name, entry in results.items():
        methods = [m for m in ("rule", "rule@budget", "old robust", "optimized") if m in entry]
        if not methods:
            continue
        head = " | ".join(f"{m} ({entry[m]['keys']} keys): det, z, log10 EER" for m in methods)
        lines += [
            f"**{name}** ({entry['n_vertices']} vertices)",
            "",
            f"| attack | {head} |",
            "|---|" + "---|" * len(methods),
        ]
        for attack in entry[methods[0]]["summary"]:
            cells = []
            for m in methods:
                v = entry[m]["summary"][attack]
                eer = v["log10_eer"]
                eer_s = "" if eer is None or not np.isfinite(eer) else f", {eer:.1f}"
                cells.append(f"{v['det']:.2f}, {v['z']:.1f} ± {v['sd']:.1f}{eer_s}")
            lines.append(f"| {attack} | " + " | ".join(cells) + " |")
        mr = ", ".join(f"{m} {np.mean(entry[m]['mrms']):.4f}" for m in methods)
        lines += [
            "",
            f"MRMS % (mean of the first two keys): {mr}. Load average at the "
            f"start: {entry[methods[0]]['load']:.1f}.",
            "",
        ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", nargs="+", default=["fish.off"])
    ap.add_argument("--keys", type=int, default=3)
    ap.add_argument("--wrong", type=int, default=200)
    ap.add_argument("--first-key", type=int, default=9000, help="keys FIRST, FIRST + 1, ...")
    ap.add_argument("--attacks", help="comma-separated attack names to run (default: all)")
    ap.add_argument("--max-mrms", type=float, default=0.01)
    ap.add_argument("--methods", default="rule,rule@budget,optimized")
    ap.add_argument("--old-tree", type=Path, default=Path("/tmp/meshmark-old"))
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "optimize_real.json"
    )
    ap.add_argument("--report", action="store_true", help="print the tables from --out")
    ap.add_argument("--save-marks", type=Path, help="folder for the marked vertices (.npy)")
    ap.add_argument(
        "--false-alarm",
        type=int,
        default=0,
        metavar="N",
        help="with --save-marks: N wrong keys on each saved optimised mark",
    )
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a quick check that the script runs: the bundled spot mesh, one key, "
        "4 wrong keys, attacks none and quadric 50, the optimiser (if in "
        "--methods) for 2 steps",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    steps = {}
    if args.smoke:
        args.meshes, args.keys, args.wrong = [str(mm.bundled_mesh_path())], 1, 4
        args.attacks, steps = "none,quadric 50", {"steps": 2, "refresh_every": 1}
    if args.report:
        print(report(json.loads(args.out.read_text())))
        return 0
    if args.false_alarm:
        return false_alarm(args)
    params = mm.Params()
    methods = args.methods.split(",")
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    keys = [args.first_key + i for i in range(args.keys)]
    only = args.attacks.split(",") if args.attacks else None
    wrong = [50_000 + i for i in range(args.wrong)]
    config = OptimizeConfig(max_mrms=args.max_mrms, **steps)  # the defaults otherwise
    for name in args.meshes:
        path = MESHES / name
        mesh = mm.load_mesh(path)
        entry = results.setdefault(name, {"n_vertices": mesh.n_vertices})
        load = os.getloadavg()[0]
        for method in methods:
            if method in entry:  # resumable: delete the entry to measure it again
                continue
            t0 = time.perf_counter()
            info: dict = {"keys": len(keys)}
            if method in ("rule", "rule@budget"):
                marked = {k: mm.embed(mesh, k, params) for k in keys}
                if method == "rule@budget":
                    for k in keys:
                        marked[k] = scaled_rule(
                            mesh, marked[k], args.max_mrms, mrms(mesh, marked[k])
                        )
            elif method == "old robust":
                marked = old_robust(path, keys, args.old_tree)
            else:
                res = {}
                for k in keys:
                    res[k] = optimize(mesh, k, params, config)
                    print(
                        f"  {name} key {k}: {res[k].seconds:.0f} s, load "
                        f"{os.getloadavg()[0]:.1f}, hard {_round(res[k].hard_z)}, soft "
                        f"{_round(res[k].soft_z)}",
                        flush=True,
                    )
                marked = {k: r.mesh for k, r in res.items()}
                info["embed_s"] = [r.seconds for r in res.values()]
                info["best_step"] = [r.best_step for r in res.values()]
                info["hard_z"] = [r.hard_z for r in res.values()]
                info["soft_z"] = [r.soft_z for r in res.values()]
            info["seconds"] = time.perf_counter() - t0
            if args.save_marks:
                args.save_marks.mkdir(parents=True, exist_ok=True)
                for k, m in marked.items():
                    np.save(args.save_marks / f"{name}-{method}-{k}.npy", m.vertices)
            info["mrms"] = [mrms(mesh, marked[k]) for k in keys[:2]]
            info["rows"] = evaluate(marked, wrong, params, only)
            info["summary"] = summarise(info["rows"])
            info["load"] = load
            entry[method] = info
            s = info["summary"]
            print(
                f"{name} {method}: MRMS {np.mean(info['mrms']):.4f} "
                + " ".join(f"{a} {v['z']:.1f}" for a, v in s.items()),
                flush=True,
            )
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
