"""Issue 22, session 14: the crop mode's order of marks (benchmarks/RESULTS-crop-local.md).

For each mesh and key, at local reach inf and 3: the local mark alone, the local mark then the
surface mark (session 13's order, on the input's units) and the surface mark then the local
mark (on the surface-marked mesh's units, the order ``crop_embed`` uses since). Rows hold each
one's MRMS, local z, surface z and the local z after a 30 % crop (x low).

Usage: ``python benchmarks/crop_mark_order.py --meshes stanford-bunny.obj --keys 7``;
``--smoke``: the bundled spot subdivided once by Loop, key 7, reach inf only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers.crop import CROP_LOCAL, detect_crop  # noqa: E402
from meshmark_jax.carriers.crop_embed import CROP_SURFACE  # noqa: E402
from meshmark_jax.carriers.local import embed_local, local_frame  # noqa: E402
from meshmark_jax.carriers.pair_affine_embed import surface_mark  # noqa: E402
from meshmark_jax.core.params import Params  # noqa: E402
from meshmark_jax.metrics.report import distortion_report  # noqa: E402

MESHES = ROOT.parent / "shared" / "meshes"


def _local(mesh, key, reach, frame):
    inner = dataclasses.replace(Params(), reach=reach)
    return embed_local(mesh, key, CROP_LOCAL, inner, coordinate=frame[0], centres=frame[1])


def orders(name: str, mesh, key: int, reaches) -> list[dict]:
    """The three layouts of the module docstring at each reach, one row each."""
    mark, _ = surface_mark(mesh)
    rows = []
    for reach in reaches:
        alone = _local(mesh, key, reach, local_frame(mesh, CROP_LOCAL))
        surfaced = mark.mark(mesh, key, CROP_SURFACE)
        layouts = {
            "local alone": alone,
            "local then surface": mark.mark(alone, key, CROP_SURFACE),
            "surface then local": _local(surfaced, key, reach, local_frame(surfaced, CROP_LOCAL)),
        }
        for layout, marked in layouts.items():
            found = detect_crop(marked, key)
            cropped = detect_crop(attacks.crop(marked, 0.3, axis=0, side="low"), key)
            rows.append(
                {
                    "mesh": name,
                    "key": key,
                    "reach": None if math.isinf(reach) else reach,
                    "layout": layout,
                    "mrms_pct": float(distortion_report(mesh, marked)["mrms_pct"]),
                    "local_z": float(found.local.z),
                    "surface_z": float(found.detection.surface_z),
                    "crop30_local_z": float(cropped.local.z),
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj", help="comma-separated")
    ap.add_argument("--keys", default="7", help="comma-separated keys")
    ap.add_argument("--smoke", action="store_true", help="spot-loop, key 7, reach inf")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "crop_mark_order.json"))
    args = ap.parse_args(argv)
    rows = []
    if args.smoke:
        spot = attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")
        rows = orders("spot-loop", spot, 7, (math.inf,))
    else:
        for name in args.meshes.split(","):
            mesh = mm.load_mesh(MESHES / name)
            for key in (int(k) for k in args.keys.split(",")):
                rows += orders(name, mesh, key, (math.inf, 3.0))
    Path(args.out).write_text(json.dumps({"rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
