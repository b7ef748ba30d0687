"""Issue 22, session 17: the band at a cut (``LocalUnits.cut_band``, ``cut_loop``,
``cut_either``; ``carriers/local_cut.py``) for the smooth part of ``carriers="crop-chain"``.

The crop mode's local part reads a second time with the vertices near a long boundary loop
left out (RESULTS-cut-band.md). The chain (crop 10 % + 50 % quadric + a similarity) also
leaves a cut, and the smooth part (``crop.CROP_SMOOTH``) that reads it has a truncated ball
there too, so this study asks whether the same band helps that part. For each mesh and key,
the crop-chain-marked mesh (``--marked-dir``, as ``crop_mode_study --mode crop-chain`` saves
it) goes through ``--chains`` chains (``crop_mode_study.chain_attack``, the same ends), and
each row holds the pair's and the local part's p (read once) and the smooth part's p at each
setting of ``--settings`` (``w:L[:e]``, each ``CROP_SMOOTH`` with that band; the first is the
baseline), combined as ``mm.detect(carriers="crop-chain")`` combines them (``crop._combine``,
``crop.CROP_WEIGHTS``). The band is the mesh's alone, so every setting keeps the exact bound.

Usage: ``python benchmarks/smooth_band_study.py --meshes stanford-bunny.obj,horse.ply --keys
20,21,22 --marked-dir /tmp/s16/marked-final --settings 0:2,0.5:2:e``; ``--smoke``: the bundled
spot, one key, one chain.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import crop_mode_study as cms  # noqa: E402
from cut_band_study import parse_settings  # noqa: E402
from local_triple_study import load  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax.carriers import crop  # noqa: E402
from meshmark_jax.carriers.local import detect_local  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "smooth_band_study.json"


def trial(attacked, key, settings) -> dict:
    """The pair and the local part once, the smooth part at each setting, each combined."""
    params = mm.Params()
    got = crop.detect_crop(attacked, key, local=crop.CROP_LOCAL, smooth=None)
    row = {"pair_p": float(got.pair.p_value), "local_p": float(np.asarray(got.local.p_value))}
    parts = [got.pair, got.local]
    for label, units in settings:
        smooth = detect_local(attacked, crop.smooth_key(key), units, params, params.alpha)
        p = crop._combine([*parts, smooth], crop.CROP_WEIGHTS, params.alpha)[0]
        row[label] = {"p": float(p), "smooth_p": float(smooth.p_value), "smooth_z": float(smooth.z)}
    return row


def run(meshes, keys, settings, chains, marked_dir) -> list[dict]:
    rows = []
    for name in meshes:
        mesh = load(name)
        cms.MODE[0] = "crop-chain"
        for index, key in enumerate(keys):
            marked = cms.marked_mesh(name, mesh, key, marked_dir)
            for c in range(chains):
                attack, chained = cms.chain_attack(2 * index + 3 * c)
                row = {"mesh": name, "key": key, "attack": attack}
                row.update(trial(chained(marked), key, settings))
                rows.append(row)
                zs = " ".join(f"{label} {row[label]['smooth_z']:.2f}" for label, _ in settings)
                print(f"  {name} key {key} {attack}: smooth z {zs}", flush=True)
    return rows


def summarize(rows, settings, level: float = 0.1) -> str:
    """Detected at ``level`` per setting, and the median paired change of the smooth z."""
    base = settings[0][0]
    lines = ["| setting | detected at 10 % | smooth z median | paired change (up / trials) |"]
    lines.append("|---|---|---|---|")
    for label, _ in settings:
        found = sum(r[label]["p"] <= level for r in rows)
        z = np.array([r[label]["smooth_z"] for r in rows])
        d = z - np.array([r[base]["smooth_z"] for r in rows])
        lines.append(
            f"| {label} | {found}/{len(rows)} | {np.median(z):.2f} | "
            f"{np.median(d):+.2f} ({int(np.sum(d > 0))}/{len(rows)}) |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj,horse.ply")
    ap.add_argument("--keys", default="20,21,22")
    ap.add_argument("--settings", default="0:2,0.5:2:e", help="w:L[:e],... (first: baseline)")
    ap.add_argument("--chains", type=int, default=2)
    ap.add_argument("--marked-dir", help="crop-chain-marked meshes (crop_mode_study's cache)")
    ap.add_argument("--smoke", action="store_true", help="spot, one key, one chain")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    settings = parse_settings(args.settings, crop.CROP_SMOOTH)
    if args.smoke:
        meshes, keys, chains, marked_dir = ["spot.obj"], [20], 1, None
    else:
        meshes, keys = args.meshes.split(","), [int(k) for k in args.keys.split(",")]
        chains, marked_dir = args.chains, args.marked_dir
    rows = run(meshes, keys, settings, chains, marked_dir)
    Path(args.out).write_text(json.dumps({"argv": sys.argv[1:], "rows": rows}, indent=1))
    print(summarize(rows, settings))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
