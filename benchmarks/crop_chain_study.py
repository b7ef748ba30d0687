"""Issue 22, session 16: a third mark for the crop mode's chain (crop 10 % + 50 % quadric
simplification + a similarity), measured before anything is built into the library.

The crop mode (``carriers="crop"``) writes a surface mark and a local mark whose rho is set
per vertex by the edges around it (``crop.CROP_LOCAL``). A crop keeps that rho away from the
cut; a 50 % simplification lengthens the edges by 1.4-1.5 and so moves every unit, and the
chain is lost (0 of 12 held-out trials, benchmarks/RESULTS-local-rho.md). Session 11's
smooth local mode (``LocalUnits(smooth=(0, 0.25, 0))``: each vertex's height above the
surface's own smoothing, rho set by the area, 4 factors 1.02^k up to 1.07) read the chain at
the 10 % level in 20 of 20 trials on the bunny and the horse, and lost 30 % crops
(benchmarks/RESULTS-crop-local.md, session 11). This study asks whether the two local marks
can sit on one mesh beside the surface mark, within the MRMS budget, each still read by its
own detector.

Layouts (``--layouts``, comma-separated), each on the unmarked mesh and key k:

* ``crop``: ``mm.embed(mesh, k, carriers="crop")`` as shipped (the baseline).
* ``smooth-first``: the smooth mark (key k + ``CHAIN_KEY_OFFSET``, so that its labels are
  independent of the crop-local mark's), then ``crop_embed.choose_crop`` on that mesh at its
  first reach (no MRMS ladder: the budget is measured against the unmarked mesh here).
* ``smooth-last``: ``choose_crop`` as shipped, then the smooth mark.
* suffixes, each after a ``-``: ``sNNN`` (e.g. ``smooth-first-s120``), the crop mode's
  surface mark at amplitude NNN x 1e-6 of the diagonal instead of
  ``crop_embed.CROP_SURFACE``'s 180, to make room; ``rX``, the smooth mark's reach
  (``Params.reach`` of its rule; inf otherwise); ``pN``, its passes (``SMOOTH``'s 2
  otherwise).

Per layout: MRMS (% of the diagonal, against the unmarked mesh), then per attack (none,
crops of 10 % and 30 % at one end each, 50 % simplification, the chain at two ends) each
part's p and z: the pair (surface and interval parts, ``crop.detect_crop``'s ``pair``), the
crop-local part (its ``local``) and the smooth part (``local.detect_local`` with ``SMOOTH``),
and the three-part weighted Bonferroni p = min(1, 3 min_k p_k) (valid whatever the parts'
dependence, as the crop mode's own two-part rule).

Usage: ``python benchmarks/crop_chain_study.py --meshes stanford-bunny.obj --keys 20
--layouts crop,smooth-first``. ``--smoke``: the bundled spot, one key, two attacks.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from crop_mode_study import chain_attack, end_crop  # noqa: E402
from local_triple_study import load  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers import crop_embed  # noqa: E402
from meshmark_jax.carriers.crop import CROP_SMOOTH, detect_crop  # noqa: E402
from meshmark_jax.carriers.local import detect_local, embed_local  # noqa: E402
from meshmark_jax.carriers.surface_cells import SurfaceCells  # noqa: E402
from meshmark_jax.core.params import Params  # noqa: E402
from meshmark_jax.metrics.report import distortion_report  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "crop_chain_study.json"
#: session 11's smooth local mode as its study shipped it (RESULTS-crop-local.md, section 1),
#: the settings ``crop.CROP_SMOOTH`` now gives ``carriers="crop-chain"``
SMOOTH = CROP_SMOOTH
#: this study's smooth mark is written with key k + this offset (``crop.smooth_key`` came later)
CHAIN_KEY_OFFSET = 1000


def attack_list(smoke: bool):
    """(name, attack): none, crops of 10 % (x low) and 30 % (z high), 50 % simplification,
    the chain at x low and y high (``crop_mode_study``'s attacks)."""
    out = [("none", lambda m: m), end_crop(0.1, 0)]
    if smoke:
        return out
    return out + [
        end_crop(0.3, 5),
        ("simplify50", lambda m: attacks.simplify(m, 0.5)),
        chain_attack(0),
        chain_attack(3),
    ]


def embed_layout(mesh, key, layout: str):
    """The marked mesh of ``layout`` (module docstring)."""
    words = layout.split("-")
    size = 1 if words[0] == "crop" else 2
    base, options = "-".join(words[:size]), {w[0]: w[1:] for w in words[size:]}
    if base == "crop" and not options:
        return mm.embed(mesh, key, carriers="crop")
    amp = options.get("s")
    surface = SurfaceCells(amplitude=int(amp) * 1e-6) if amp else None
    smooth = dataclasses.replace(SMOOTH, passes=int(options.get("p", SMOOTH.passes)))
    reach = Params(reach=float(options.get("r", "inf")))

    def crop_part(m):
        return crop_embed.choose_crop(m, key, settings=surface, max_mrms_pct=None).mesh

    def smooth_part(m):
        return embed_local(m, key + CHAIN_KEY_OFFSET, smooth, reach)

    if base == "crop":
        return crop_part(mesh)
    if base == "smooth-first":
        return crop_part(smooth_part(mesh))
    if base == "smooth-last":
        return smooth_part(crop_part(mesh))
    raise SystemExit(f"unknown layout {layout!r}")


def detect_row(attacked, key) -> dict:
    """Each part's p and z, and the three-part p."""
    got = detect_crop(attacked, key)
    smooth = detect_local(attacked, key + CHAIN_KEY_OFFSET, SMOOTH)
    parts = {
        "pair": (float(got.pair.p_value), float(got.pair.z)),
        "local": (float(np.asarray(got.local.p_value)), float(np.asarray(got.local.z))),
        "smooth": (float(smooth.p_value), float(smooth.z)),
    }
    row = {f"{k}_{f}": v[i] for k, v in parts.items() for i, f in enumerate(("p", "z"))}
    row["p3"] = min(1.0, 3.0 * min(v[0] for v in parts.values()))
    row["p2"] = float(got.detection.p_value)  # the crop mode's own two parts
    return row


def run(mesh_name, keys, layouts, smoke, save):
    mesh = load(mesh_name)
    rows = []
    for key in keys:
        for layout in layouts:
            t0 = time.perf_counter()
            marked = embed_layout(mesh, key, layout)
            info = {
                "mesh": mesh_name,
                "key": key,
                "layout": layout,
                "embed_s": time.perf_counter() - t0,
                "mrms_pct": float(distortion_report(mesh, marked)["mrms_pct"]),
            }
            print(f"{mesh_name} key {key} {layout}: {info}", flush=True)
            for attack, fn in attack_list(smoke):
                row = dict(info, attack=attack, **detect_row(fn(marked), key))
                rows.append(row)
                print(
                    f"  {attack}: p3 {row['p3']:.1e} p2 {row['p2']:.1e} | pair z "
                    f"{row['pair_z']:.2f} local z {row['local_z']:.2f} smooth z "
                    f"{row['smooth_z']:.2f}",
                    flush=True,
                )
                save(rows)
    return rows


def summarize(path) -> str:
    rows = json.loads(Path(path).read_text())["rows"]
    lines = ["| mesh | key | layout | MRMS % | attack | pair z | local z | smooth z | p2 | p3 |"]
    lines.append("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        lines.append(
            f"| {r['mesh'].split('.')[0]} | {r['key']} | {r['layout']} | {r['mrms_pct']:.4f} | "
            f"{r['attack']} | {r['pair_z']:.2f} | {r['local_z']:.2f} | {r['smooth_z']:.2f} | "
            f"{r['p2']:.1e} | {r['p3']:.1e} |"
        )
    return "\n".join(lines)


def _parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj", help="comma-separated meshes")
    ap.add_argument("--keys", default="20", help="comma-separated keys")
    ap.add_argument("--layouts", default="crop,smooth-first,smooth-last", help="layouts")
    ap.add_argument("--smoke", action="store_true", help="spot, one key, two attacks")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--summarize", help="print the table of this results file")
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.summarize:
        print(summarize(args.summarize))
        return 0
    meshes = ["spot.obj"] if args.smoke else args.meshes.split(",")
    keys = [int(k) for k in args.keys.split(",")][:1] if args.smoke else None
    keys = keys or [int(k) for k in args.keys.split(",")]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"args": vars(args), "smooth": dataclasses.asdict(SMOOTH), "rows": []}
    done = []

    def save(rows):
        doc["rows"] = done + rows
        out.write_text(json.dumps(doc, indent=1))

    for name in meshes:
        done += run(name, keys, args.layouts.split(","), args.smoke, save)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
