"""Session 18: the smooth mark before the local mark's reach in ``"crop-chain"``'s budget.

``crop_embed``'s budget rule gives the local mark (the crops) the reach it has without the
smooth mark (the chain), and the smooth mark only what is left: at each rung of the local
mark's ladder, the smooth mark at reach 4, else 3, else none. So a mesh whose two other marks
take the budget (fish, 0.0192-0.0199 %; the bunny's key 22) gets no smooth mark, and loses the
chain. This study asks whether the opposite priority would carry the chain there: with
``--variant prio`` the rule goes on down the local mark's ladder (reaches inf, 3, 2, 1.5) until
the smooth mark fits beside it, and only at the last rung goes on without it
(``prio_fitting``, patched over ``crop_embed._fitting`` in this process only). ``--variant
base`` is the shipped rule.

Each mesh and key is marked by ``embed_report(..., carriers="crop-chain")`` (cached under
``--marked-dir`` as ``{variant}-{stem}-{key}.npz``), then read unattacked, after two chains
(crop 10 % + 50 % quadric + similarity, ends i and i + 3 with i = 2 (key - 20)) and after two
crops of 30 % (ends i and i + 1), each by the crop-chain detector with every part read
(``crop_mode_study.crop_row``).

Usage: ``python benchmarks/smooth_priority_study.py --variant prio --meshes
stanford-bunny.obj --keys 22 --marked-dir /tmp/prio``; ``--smoke``: the bundled spot, one key,
the unattacked copy and one chain.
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
from crop_mode_study import chain_attack, crop_row, end_crop  # noqa: E402
from local_triple_study import _plain, load  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax.carriers import crop_embed  # noqa: E402
from meshmark_jax.carriers.default import embed_report  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "smooth_priority_study.json"


def prio_fitting(rungs, key, local, params, reach, fits):
    """``crop_embed._fitting`` with the smooth mark first (module docstring): the local mark at
    ``reach`` on the first smooth rung whose result ``fits``; where none fits and ``reach`` is
    not the ladder's last, the last smooth rung's result, over the budget, so that the ladder
    steps the local mark down; at the last rung, the local mark without the smooth mark."""
    last = reach == crop_embed.CROP_REACHES[-1]
    tried = None
    for smooth_reach, under, frame in rungs:
        if smooth_reach is None:  # the rung without the smooth mark
            if last or tried is None:
                return crop_embed._local_mark(under, key, local, params, reach, frame), None
            return tried
        tried = (crop_embed._local_mark(under, key, local, params, reach, frame), smooth_reach)
        if fits(tried[0]):
            return tried
    return tried


def marked_mesh(variant, name, mesh, key, marked_dir):
    """``(marked, embedding fields)``, the mark cached in ``marked_dir``."""
    path = Path(marked_dir) / f"{variant}-{Path(name).stem}-{key}.npz" if marked_dir else None
    if path is not None and path.exists():
        data = np.load(path, allow_pickle=False)
        return mm.Mesh(data["v"], data["f"]), json.loads(str(data["info"]))
    t0 = time.perf_counter()
    chosen = embed_report(mesh, key, carriers="crop-chain")
    info = {
        "embed_s": time.perf_counter() - t0,
        "local_reach": chosen.reach,
        "mrms_pct": chosen.mrms_pct,
        "carriers": list(chosen.carriers),
        "smooth_reach": getattr(chosen, "smooth_reach", None),
    }
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        v, f = np.asarray(chosen.mesh.vertices), np.asarray(chosen.mesh.faces)
        np.savez(path, v=v, f=f, info=json.dumps(_plain(info)))
    return chosen.mesh, info


def trials(key: int, smoke: bool) -> list:
    """The (name, attack) list of one key (module docstring)."""
    i = 2 * (key - 20)
    out = [("none", lambda m: m), *(chain_attack(i + 3 * c) for c in range(2))]
    out += [end_crop(0.3, i + s) for s in range(2)]
    return out[:2] if smoke else out


def _parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variant", default="prio", choices=("prio", "base"))
    ap.add_argument("--meshes", default="stanford-bunny.obj", help="comma-separated meshes")
    ap.add_argument("--keys", default="22", help="comma-separated keys")
    ap.add_argument("--marked-dir", default=None, help="the marked meshes' cache")
    ap.add_argument("--smoke", action="store_true", help="spot, one key, two rows")
    ap.add_argument("--out", default=str(OUT))
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.smoke:
        args.meshes, args.keys = "spot.obj", "20"
    if args.variant == "prio":
        crop_embed._fitting = prio_fitting
    crop_mode_study.MODE[0] = "crop-chain"
    rows, out = [], Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for name in args.meshes.split(","):
        mesh = load(name)
        for key in [int(k) for k in args.keys.split(",")]:
            marked, info = marked_mesh(args.variant, name, mesh, key, args.marked_dir)
            print(f"{name} key {key}: {info}", flush=True)
            for attack, fn in trials(key, args.smoke):
                row = dict(crop_row(fn(marked), key), mesh=name, key=key, attack=attack, **info)
                rows.append(_plain(row))
                smooth = row["smooth_z"]
                print(
                    f"  {attack}: p {row['p']:.2e} ({row['carrier']}), local z "
                    f"{row['local_z']:.2f}, smooth z {'-' if smooth is None else f'{smooth:.2f}'}",
                    flush=True,
                )
                out.write_text(json.dumps({"argv": sys.argv, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
