"""Pareto study: distortion (MRMS) vs z after 50 % and 70 % simplification, three embedders.

    python benchmarks/pareto_real.py --meshes fish.off stanford-bunny.obj dilo.off --keys 1

For each mesh and key: the G1/G2 rule at several strengths (``Params.target``/``reach``),
the previous robust optimiser (``robust=True`` at several ``lam``, run from the tree of
commit 0a729cc, see ``optimize_real.py``) and the optimiser against the real attacks at
several MRMS budgets. Each point: MRMS (``metrics.mrms``, % of the diagonal), z unattacked,
after quadric 50 / 70 % and VTK 50 %. Writes benchmarks/results/pareto_real.json (resumable)
and docs/pareto_real.png.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.embedding.optimize import OptimizeConfig, optimize  # noqa: E402
from meshmark_jax.metrics import distortion as metrics  # noqa: E402

# MESHMARK_MESHES: the folder of test meshes (default: ../shared/meshes beside the checkout)
MESHES = Path(
    os.environ.get("MESHMARK_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes")
)
OUT_JSON = ROOT / "benchmarks" / "results" / "pareto_real.json"
OUT_PNG = ROOT / "docs" / "pareto_real.png"
RULE = [(0.9, 1.5), (0.8, 2.0), (0.6, 3.0), (0.5, math.inf), (0.2, math.inf)]
LAMBDAS = [0.5, 1.0, 2.0, 4.0]
BUDGETS = [0.005, 0.01, 0.02]
ATTACKS = {
    "z": None,
    "z_q50": partial(attacks.simplify, ratio=0.5),
    "z_q70": partial(attacks.simplify, ratio=0.7),
    "z_vtk50": partial(attacks.simplify, ratio=0.5, method="vtk"),
}
OLD = """
import sys, numpy as np
import meshmark_jax as mm
m = mm.load_mesh(sys.argv[1])
out = mm.embed(m, int(sys.argv[3]), method="optimized", robust=True, lam=float(sys.argv[4]),
               progress=False)
np.save(sys.argv[2], out.vertices)
"""


def point(mesh, marked, key, params) -> dict:
    row = {"mrms": metrics.mrms(mesh, marked)}
    for name, attack in ATTACKS.items():
        row[name] = float(mm.detect(marked if attack is None else attack(marked), key, params).z)
    return row


def old_mark(path: Path, key: int, lam: float, tree: Path) -> mm.Mesh:
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = f"{tmp}/v.npy"
        env = dict(os.environ, PYTHONPATH=str(tree))
        subprocess.run(
            [sys.executable, "-c", OLD, str(path), out, str(key), str(lam)],
            check=True,
            env=env,
            cwd=tree,
        )
        return mm.Mesh(np.load(out), mm.load_mesh(path).faces)


def run(args, data: dict, rules=RULE, out_json: Path = OUT_JSON) -> None:
    params = mm.Params()
    for name in args.meshes:
        path = MESHES / name
        mesh = mm.load_mesh(path)
        for key in range(4000, 4000 + args.keys):
            jobs = [("rule", f"t{t}-r{r}") for t, r in rules]
            jobs += [("old robust", f"lam{lam}") for lam in LAMBDAS]
            jobs += [("optimized", f"mrms{b}") for b in args.budgets]
            jobs = [j for j in jobs if j[0] in args.methods.split(",")]
            for method, setting in jobs:
                tag = f"{name}|{method}|{setting}|{key}"
                if tag in data:
                    continue
                if method == "rule":
                    t, r = RULE[[f"t{a}-r{b}" for a, b in RULE].index(setting)]
                    marked = mm.embed(mesh, key, params.replace(target=t, reach=r), check=False)
                elif method == "old robust":
                    marked = old_mark(path, key, float(setting[3:]), args.old_tree)
                else:
                    config = OptimizeConfig(max_mrms=float(setting[4:]))
                    marked = optimize(mesh, key, params, config).mesh
                data[tag] = {
                    "mesh": name,
                    "method": method,
                    "setting": setting,
                    "key": key,
                    **point(mesh, marked, key, params),
                }
                print(
                    tag,
                    {k: round(v, 4) for k, v in data[tag].items() if isinstance(v, float)},
                    flush=True,
                )
                out_json.parent.mkdir(parents=True, exist_ok=True)
                out_json.write_text(json.dumps(data, indent=1))


def plot(data: dict, out_png: Path = OUT_PNG) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({r["mesh"] for r in data.values()})
    rows = ("z_q50", "z_q70")
    fig, axes = plt.subplots(len(rows), len(names), figsize=(4.2 * len(names), 7), squeeze=False)
    styles = {"rule": ("o-", "C0"), "old robust": ("s--", "C1"), "optimized": ("^-", "C2")}
    for j, name in enumerate(names):
        for i, field in enumerate(rows):
            ax = axes[i][j]
            for method, (style, colour) in styles.items():
                pts = {}
                for r in data.values():
                    if r["mesh"] == name and r["method"] == method:
                        pts.setdefault(r["setting"], []).append((r["mrms"], r[field]))
                xy = sorted(
                    (np.mean([p[0] for p in v]), np.mean([p[1] for p in v])) for v in pts.values()
                )
                if xy:
                    ax.plot(*zip(*xy, strict=True), style, color=colour, label=method)
            ax.axvline(0.01, color="grey", lw=0.8, ls=":")
            ax.set_title(f"{name}: {field[2:]} % quadric")
            ax.set_xlabel("MRMS % of diagonal")
            ax.set_ylabel("z")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", nargs="+", default=["fish.off", "stanford-bunny.obj", "dilo.off"])
    ap.add_argument("--keys", type=int, default=1)
    ap.add_argument("--budgets", type=float, nargs="+", default=BUDGETS)
    ap.add_argument("--old-tree", type=Path, default=Path("/tmp/meshmark-old"))
    ap.add_argument("--plot-only", action="store_true")
    ap.add_argument("--methods", default="rule,old robust,optimized")
    ap.add_argument("--out", type=Path, default=OUT_JSON, help="the JSON file (resumable)")
    ap.add_argument("--png", type=Path, default=OUT_PNG)
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh, one "
        "strength of the rule; the figure beside --out",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    rules = RULE
    if args.smoke:
        args.meshes, args.keys, args.methods = [str(mm.bundled_mesh_path())], 1, "rule"
        rules, args.png = RULE[:1], args.out.with_suffix(".png")
    data = json.loads(args.out.read_text()) if args.out.exists() else {}
    if not args.plot_only:
        run(args, data, rules, args.out)
    plot(data, args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
