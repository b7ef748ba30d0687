"""Session 18: enough crops of one fraction to show a TPR target at 95 % (issue 22).

Issue 22 asks for TPR >= 0.99 at p 1e-6 after a crop of 10 % from either end of each axis. The
crop study of session 17 ran 84 such trials with no miss, which shows only TPR >= 0.96
(Wilson, 95 %): a one-sided Clopper-Pearson bound of 0.99 at 95 % needs 299 trials without a
miss (0.05 ** (1 / 299) = 0.990). This script runs the call a user makes, end to end, at all
six ends for every mesh and key: ``mm.embed(mesh, key, carriers="crop")`` (cached under
``--marked-dir`` as ``{stem}-{key}.npz``, the cache ``cut_band_study`` and ``crop_mode_study``
share), the crop (``attacks.crop``, ``--fraction`` of the extent at one end of one axis), and
``mm.detect(attacked, key, carriers="crop")``: its p, decision at 1e-6, winning part and time.

Each finished trial is written to ``--out`` at once, and a rerun with the same ``--out`` skips
the trials that file already holds, so a long run can be resumed.

Usage: ``python benchmarks/crop_tpr_study.py --meshes fish.off,dilo.off --keys 20-44
--fraction 0.1 --marked-dir /tmp/marked --out benchmarks/results/crop_tpr_study-s18.json``;
``--summarize FILE...`` prints the table of results files; ``--smoke``: the bundled spot, one
key, two ends.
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

from cut_band_study import load, marked_mesh  # noqa: E402
from local_triple_study import _plain  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "crop_tpr_study.json"
LEVEL = 1e-6
ENDS = tuple((axis, side) for axis in range(3) for side in ("low", "high"))


def parse_keys(text: str) -> list:
    """``"20-24,30"`` -> [20, 21, 22, 23, 24, 30]."""
    keys = []
    for item in text.split(","):
        lo, _, hi = item.partition("-")
        keys += list(range(int(lo), int(hi or lo) + 1))
    return keys


def clopper_pearson_lower(hits: int, trials: int, confidence: float = 0.95) -> float:
    """The one-sided Clopper-Pearson lower bound on a rate with ``hits`` of ``trials``."""
    from scipy.stats import beta

    return 0.0 if hits == 0 else float(beta.ppf(1.0 - confidence, hits, trials - hits + 1))


def wilson(hits: int, trials: int, z: float = 1.959964) -> tuple:
    """The two-sided Wilson 95 % interval on a rate."""
    p, n = hits / trials, trials
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(centre - half), float(centre + half)


def trial(marked, key, fraction, axis, side) -> dict:
    """One crop of ``marked`` and the crop mode's detection of it, as a user calls it."""
    attacked = attacks.crop(marked, fraction, axis=axis, side=side)
    t0 = time.perf_counter()
    det = mm.detect(attacked, key, carriers="crop")
    return {
        "attack": f"crop{round(fraction * 100)}-{'xyz'[axis]}-{side}",
        "vertices": int(attacked.n_vertices),
        "p": float(det.p_value),
        "z": float(det.z),
        "carrier": str(det.carrier),
        "watermarked": bool(det.p_value <= LEVEL),
        "detect_s": time.perf_counter() - t0,
    }


def summarize(rows) -> str:
    """Markdown: per mesh and pooled, the detections at 1e-6, the Clopper-Pearson one-sided
    95 % lower bound, the Wilson 95 % interval, the largest p and the winning parts."""
    lines = [
        "| mesh | trials | detected at 1e-6 | TPR | one-sided 95 % lower (Clopper-Pearson) "
        "| Wilson 95 % | largest p | winning part |",
        "|---|---|---|---|---|---|---|---|",
    ]
    meshes = sorted({r["mesh"] for r in rows})
    for name in [*meshes, "pooled"]:
        sel = [r for r in rows if name in ("pooled", r["mesh"])]
        hits, n = sum(r["watermarked"] for r in sel), len(sel)
        lo, hi = wilson(hits, n)
        names = sorted({r["carrier"] for r in sel})
        won = ", ".join(f"{c} {sum(r['carrier'] == c for r in sel)}" for c in names)
        lines.append(
            f"| {name} | {n} | {hits} | {hits / n:.4f} | {clopper_pearson_lower(hits, n):.4f} "
            f"| {lo:.4f}-{hi:.4f} | {max(r['p'] for r in sel):.2e} | {won} |"
        )
    return "\n".join(lines)


def _parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="fish.off,dilo.off", help="comma-separated meshes")
    ap.add_argument("--keys", default="20-24", help="keys, e.g. 20-44,50")
    ap.add_argument("--fraction", type=float, default=0.1, help="the crop's share of the extent")
    ap.add_argument("--marked-dir", default=None, help="the crop-marked meshes' cache")
    ap.add_argument("--smoke", action="store_true", help="spot, one key, two ends")
    ap.add_argument("--summarize", nargs="+", help="print the table of these results files")
    ap.add_argument("--out", default=str(OUT))
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.summarize:
        rows = [r for path in args.summarize for r in json.loads(Path(path).read_text())["rows"]]
        print(summarize(rows))
        return 0
    if args.smoke:
        args.meshes, args.keys = "spot.obj", "20"
    out = Path(args.out)
    result = json.loads(out.read_text()) if out.exists() else {"rows": []}
    result["argv"] = sys.argv
    done = {(r["mesh"], r["key"], r["attack"]) for r in result["rows"]}
    out.parent.mkdir(parents=True, exist_ok=True)
    ends = ENDS[:2] if args.smoke else ENDS
    for name in args.meshes.split(","):
        mesh = load(name)
        print(f"{name}: {mesh.n_vertices} vertices", flush=True)
        for key in parse_keys(args.keys):
            marked = None
            for axis, side in ends:
                attack = f"crop{round(args.fraction * 100)}-{'xyz'[axis]}-{side}"
                if (name, key, attack) in done:
                    continue
                if marked is None:
                    marked, seconds = marked_mesh(name, mesh, key, args.marked_dir)
                row = dict(mesh=name, key=key, embed_s=seconds)
                row.update(trial(marked, key, args.fraction, axis, side))
                seconds = None  # the embedding's time goes with its first trial
                result["rows"].append(_plain(row))
                out.write_text(json.dumps(result, indent=1))
                print(
                    f"  key {key} {attack}: p {row['p']:.2e} {row['carrier']} "
                    f"({row['detect_s']:.1f} s)",
                    flush=True,
                )
    print(summarize(result["rows"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
