"""Which shared meshes take the pair of carriers (issue 20, session 9): ``choose_pair``'s
self-check on every mesh of ``../shared/meshes``.

For each mesh and key: the reach ``choose_pair`` chose, the marks it kept (``carriers``:
both, or the default interval mark alone where the surface part reads z below
``PAIR_MIN_SURFACE_Z`` on the unattacked pair), the surface part's z, the result's MRMS, and
``detect_either``'s z of each part; beside it the interval mark's MRMS (``mm.embed(...,
carriers="intervals")``, the default of 0.3). The threshold
(10) was set from the meshes of session 8 and 9's studies (the bundled spot about 4, the rocker
arm 0.6-1.7; bunny, horse, igea, the subdivided spot 13-16), so every other mesh here is
reported, not tuned on.

``--remark``: re-marking instead. The owner marks with ``embed_pair`` (keys 40000..), a pirate
marks the result again 1, 2, 3 times with another key (``pirate 1..3``), by the default
``mm.embed`` or by ``embed_pair``; the owner's ``detect_either`` after each round (both parts'
z and the combined p) and the pirate's own.

Run: ``nice -n 19 python benchmarks/pair_selfcheck.py --keys 2``; writes
``benchmarks/results/pair_selfcheck.json`` (``--remark --meshes stanford-bunny.obj horse.ply``:
``pair_selfcheck-remark.json``). ``--smoke``: the bundled spot, one key.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from pathlib import Path

import meshmark_jax as mm
from meshmark_jax.carriers.combined import detect_either
from meshmark_jax.carriers.pair_embed import PAIR_MIN_SURFACE_Z, choose_pair
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.keys import Key
from meshmark_jax.metrics.report import distortion_report

ROOT = Path(__file__).resolve().parent
SHARED = ROOT.parent.parent / "shared" / "meshes"
SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")


def one(mesh: mm.Mesh, key: Key) -> dict:
    """The self-check's row for one mesh and key (module docstring)."""
    t0 = time.perf_counter()
    chosen = choose_pair(mesh, key, check=False)
    seconds = time.perf_counter() - t0
    hit = detect_either(chosen.mesh, key)
    default = mm.embed(mesh, key, carriers="intervals", check=False)
    return {
        "carriers": list(chosen.carriers),
        "reach": chosen.reach if math.isfinite(chosen.reach) else "inf",
        "surface_z_embed": chosen.surface_z,
        "mrms_pct": (
            chosen.mrms_pct
            if chosen.mrms_pct is not None  # a fallback's is not measured by choose_pair
            else float(distortion_report(mesh, chosen.mesh)["mrms_pct"])
        ),
        "default_mrms_pct": float(distortion_report(mesh, default)["mrms_pct"]),
        "z_intervals": float(hit.intervals.z),
        "z_surface": float(hit.surface.z),
        "p": float(hit.p_value),
        "detected": bool(hit.watermarked),
        "embed_s": seconds,
    }


def remark(mesh: mm.Mesh, owner: Key, how: str, rounds: int = 3) -> list[dict]:
    """The owner's and the pirate's detection after each of ``rounds`` re-markings."""
    marked = choose_pair(mesh, owner, check=False)
    rows, current = [], marked.mesh
    for i in range(1, rounds + 1):
        pirate = Key.from_secret(f"pirate {i}")
        if how == "default":
            current = mm.embed(current, pirate, carriers="intervals", check=False)
        else:
            current = choose_pair(current, pirate, check=False).mesh
        hit = detect_either(current, owner)
        theirs = detect_either(current, pirate)
        rows.append(
            {
                "how": how,
                "round": i,
                "owner_carriers": list(marked.carriers),
                "owner_z_intervals": float(hit.intervals.z),
                "owner_z_surface": float(hit.surface.z),
                "owner_p": float(hit.p_value),
                "owner_detected": bool(hit.watermarked),
                "pirate_p": float(theirs.p_value),
                "mrms_pct": float(distortion_report(mesh, current)["mrms_pct"]),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keys", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "pair_selfcheck.json"))
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--remark", action="store_true", help="re-marking (module docstring)")
    ap.add_argument("--meshes", nargs="+", default=None, help="file names in shared/meshes")
    args = ap.parse_args(argv)
    if args.smoke:
        paths = [Path(mm.bundled_mesh_path())]
        args.keys = 1
    elif args.meshes:
        paths = [SHARED / name for name in args.meshes]
    else:
        paths = sorted(p for p in SHARED.iterdir() if p.suffix.lower() in SUFFIXES)
    warnings.simplefilter("ignore")
    if args.remark:
        rows = [
            {"mesh": path.name, "key": 40000 + k, **row}
            for path in paths
            for k in range(args.keys)
            for how in ("default", "pair")
            for row in remark(mm.load_mesh(path), Key.from_secret(40000 + k), how)
        ]
        out = args.out.replace("pair_selfcheck.json", "pair_selfcheck-remark.json")
        Path(out).write_text(json.dumps({"part": "remark", "rows": rows}, indent=1))
        return
    rows = []
    for path in paths:
        try:
            mesh = mm.load_mesh(path)
        except MeshmarkError as err:
            rows.append({"mesh": path.name, "refused": str(err)})
            continue
        for k in range(args.keys):
            row = {"mesh": path.name, "vertices": int(mesh.n_vertices), "key": 40000 + k}
            try:
                row.update(one(mesh, Key.from_secret(40000 + k)))
            except MeshmarkError as err:
                row["refused"] = str(err)
            rows.append(row)
            print(json.dumps(row), flush=True)
    result = {"threshold": PAIR_MIN_SURFACE_Z, "smoke": args.smoke, "rows": rows}
    Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
