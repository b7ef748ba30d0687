"""Session 18: the optimised smooth mark inside the crop-chain mode's embedding (issue 22).

``smooth_optimize_study`` compares the rule and the optimiser for the smooth mark alone on the
unmarked mesh. Here the whole ``carriers="crop-chain"`` embedding runs as shipped
(``default.embed_report``: the surface mark, the smooth mark at the first of
``crop_embed.CROP_SMOOTH_REACHES`` whose result fits MRMS 0.02 %, then the local mark), once
as it is (``rule``) and once with each smooth rung's rule offsets handed to
``smooth_optimize_study.optimise`` (``optimised``: ``crop_embed.embed_local`` rebound in this
process for the smooth settings only, for a study, as ``crop_mode_study`` rebinds the
reaches). The optimiser keeps the rung's area-weighted RMS offset; the ladder's own budget
check then decides, on the real MRMS, whether the rung fits. Each marked mesh is read by the
crop-chain detector (``crop_mode_study.crop_row``: the combined p and every part's z)
unattacked and after the key's two chains (ends (2 i + 3 c) mod 6 for key index i).

Usage: ``python benchmarks/smooth_optimize_crop.py --meshes stanford-bunny.obj --keys 20``
(``--train``, ``--steps`` ... as ``smooth_optimize_study``); ``--smoke``: spot, key 20.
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

import crop_mode_study  # noqa: E402
from crop_mode_study import chain_attack, crop_row, embed_info  # noqa: E402
from local_triple_study import _plain, load  # noqa: E402
from smooth_optimize_study import SETTINGS, optimise, train_attacks  # noqa: E402

from meshmark_jax.carriers import crop_embed  # noqa: E402
from meshmark_jax.carriers.default import embed_report  # noqa: E402
from meshmark_jax.carriers.local_samples import _smooth_ops  # noqa: E402
from meshmark_jax.carriers.local_units import descriptor_radius  # noqa: E402
from meshmark_jax.core.mesh import Mesh  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "smooth_optimize_crop.json"
PLAIN_EMBED_LOCAL = crop_embed.embed_local


def optimised_embed_local(index: int, args, log: list):
    """``local.embed_local`` with the smooth mark's rule offsets then optimised (module
    docstring); any other settings pass through. ``log`` collects each rung's chunks."""

    def embed_local(mesh, key, settings=None, params=None, **options):
        out = PLAIN_EMBED_LOCAL(mesh, key, settings, params, **options)
        if settings != SETTINGS:
            return out
        normals = _smooth_ops(mesh, SETTINGS, descriptor_radius(mesh, SETTINGS)).normals
        v = np.asarray(mesh.vertices, np.float64)
        delta0 = np.sum((np.asarray(out.vertices) - v) * normals, axis=1)
        delta, chunks = optimise(mesh, key, delta0, normals, train_attacks(index, args.train), args)
        log.append({"reach": float(params.reach), "chunks": chunks})
        return Mesh(v + normals * delta[:, None], np.array(mesh.faces, copy=True))

    return embed_local


def run_key(name, mesh, key, index, args) -> list:
    rows = []
    for method in ("rule", "optimised"):
        log = []
        crop_embed.embed_local = (
            optimised_embed_local(index, args, log) if method == "optimised" else PLAIN_EMBED_LOCAL
        )
        t0 = time.perf_counter()
        shipped, crop_embed.CROP_SMOOTH_METHOD = crop_embed.CROP_SMOOTH_METHOD, "rule"
        try:  # the package's own optimiser (0.9.0) off: this study's stands in for it
            chosen = embed_report(mesh, key, carriers="crop-chain")
        finally:
            crop_embed.embed_local = PLAIN_EMBED_LOCAL
            crop_embed.CROP_SMOOTH_METHOD = shipped
        info = embed_info(chosen, time.perf_counter() - t0)
        cases = [("none", lambda m: m)] + [chain_attack(2 * index + 3 * c) for c in range(2)]
        for attack, fn in cases:
            row = crop_row(fn(chosen.mesh), key)
            row.update(info, mesh=name, key=key, attack=attack, method=method)
            if attack == "none":
                row["optimiser_log"] = log
            rows.append(_plain(row))
            print(
                f"  {name} key {key} {method} {attack}: p {row['p']:.2e} smooth z "
                f"{row['smooth_z']:.2f} local z {row['local_z']:.2f} pair z {row['pair_z']:.2f}"
                f" MRMS {info['embed_mrms_pct']} smooth reach {info['embed_smooth_reach']}",
                flush=True,
            )
    return rows


def summarize(paths) -> str:
    """A markdown table of the rows in ``paths`` (JSON of this script)."""
    lines = [
        "| mesh | key | method | MRMS % | smooth reach | attack | p | smooth z | local z "
        "| pair z |",
        "|" + "---|" * 10,
    ]
    for path in paths:
        for r in json.loads(Path(path).read_text())["rows"]:
            lines.append(
                f"| {r['mesh']} | {r['key']} | {r['method']} | {r['embed_mrms_pct']:.4f} | "
                f"{r['embed_smooth_reach']} | {r['attack']} | {r['p']:.1e} | "
                f"{r['smooth_z']:.2f} | {r['local_z']:.2f} | {r['pair_z']:.2f} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj,horse.ply")
    ap.add_argument("--keys", default="20,21,22")
    ap.add_argument("--train", default="other", choices=("none", "other", "same"))
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--refresh", type=int, default=30, help="steps between refreshes")
    ap.add_argument("--lr", type=float, default=0.05, help="Adam's, in rule-offset RMS units")
    ap.add_argument("--tau-start", type=float, default=0.2)
    ap.add_argument("--tau-end", type=float, default=0.05)
    ap.add_argument("--temperature", type=float, default=0.5, help="soft minimum's T (z)")
    ap.add_argument("--smoke", action="store_true", help="spot, key 20, 20 steps")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--summarize", nargs="+", help="print the table of these JSON files")
    args = ap.parse_args(argv)
    if args.summarize:
        print(summarize(args.summarize))
        return 0
    if args.smoke:
        args.meshes, args.keys, args.steps, args.refresh = "spot.obj", "20", 20, 10
    crop_mode_study.MODE[0] = "crop-chain"
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for name in args.meshes.split(","):
        mesh = load(name)
        for index, key in enumerate(int(k) for k in args.keys.split(",")):
            rows += run_key(name, mesh, key, index, args)
            out.write_text(json.dumps(_plain({"args": vars(args), "rows": rows}), indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
