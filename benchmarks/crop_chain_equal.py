"""Every p and z of the crop-chain detection (``crop.detect_crop(..., smooth=CROP_SMOOTH)``,
every part read) of a few suspects, written to JSON, so that two trees' figures can be
compared (session 18: the detection made faster without changing its results). Run it once
under each tree (``PYTHONPATH``) and compare with ``--compare A B``:

    PYTHONPATH=OLD python benchmarks/crop_chain_equal.py --out /tmp/old.json
    PYTHONPATH=. python benchmarks/crop_chain_equal.py --out /tmp/new.json
    python benchmarks/crop_chain_equal.py --compare /tmp/old.json /tmp/new.json

Suspects: each mesh whole and cropped 30 % (x low), unmarked (``--marked-dir``: also the
crop-chain mark of ``--key`` cropped 30 %, ``crop_mode_study``'s saved marks). ``--devices 2``:
the host's cores as two JAX devices (``core.host_devices``, as the ``meshmark`` command has
them since session 18).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT.parent / "shared" / "meshes"
OUT = ROOT / "benchmarks" / "results" / "crop_chain_equal.json"


def _numbers(part) -> dict:
    """The float fields of a detection (``Detection`` or ``LocalDetection``), as lists."""
    if part is None:
        return {}
    out = {}
    for name, value in part._asdict().items():
        arr = np.asarray(value)
        if arr.dtype.kind in "fiub" and arr.size:
            out[name] = np.asarray(arr, np.float64).ravel().tolist()
    return out


def figures(mesh, key: int) -> dict:
    """Every part's numbers of the crop-chain detection of ``mesh`` under ``key``."""
    import meshmark_jax  # noqa: F401  (the tree PYTHONPATH names)
    from meshmark_jax.carriers.crop import CROP_LOCAL, CROP_SMOOTH, detect_crop

    det = detect_crop(mesh, key, None, CROP_LOCAL, smooth=CROP_SMOOTH)
    return {part: _numbers(getattr(det, part)) for part in ("detection", "pair", "local", "smooth")}


def suspects(names, key: int, marked_dir):
    import meshmark_jax as mm
    from meshmark_jax import attacks

    for name in names:
        mesh = mm.load_mesh(MESHES / name)
        yield f"{name} whole", mesh
        yield f"{name} crop30", attacks.crop(mesh, 0.3, axis=0, side="low")
        if marked_dir:
            sys.path.insert(0, str(ROOT / "benchmarks"))
            from crop_mode_study import marked_mesh

            marked = marked_mesh(name, mesh, key, marked_dir)
            yield f"{name} marked crop30", attacks.crop(marked, 0.3, axis=0, side="low")


def compare(a_path: str, b_path: str) -> int:
    """The largest relative change of every number between two runs; 1 if any is over 1e-9."""
    a, b = json.loads(Path(a_path).read_text()), json.loads(Path(b_path).read_text())
    worst = 0.0
    for suspect, parts in a.items():
        for part, fields in parts.items():
            for name, values in fields.items():
                x, y = np.asarray(values), np.asarray(b[suspect][part][name])
                scale = np.maximum(np.abs(x), 1e-300)
                rel = np.where(x == y, 0.0, np.abs(x - y) / scale)
                move = float(np.max(rel)) if rel.size else 0.0
                worst = max(worst, move)
                if move > 0:
                    print(f"{suspect} {part}.{name}: largest relative change {move:.3g}")
    print(f"largest relative change of any p or z: {worst:.3g}")
    return int(worst > 1e-9)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj,igea.ply")
    ap.add_argument("--key", type=int, default=20)
    ap.add_argument("--marked-dir", default=None, help="crop_mode_study's saved marks")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two runs' JSON")
    ap.add_argument(
        "--devices", type=int, default=1, help="CPU devices (core.host_devices; trees with it)"
    )
    args = ap.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    if args.devices > 1:  # before JAX starts
        from meshmark_jax.core import host_devices

        host_devices.enable(args.devices)
    rows = {}
    for label, mesh in suspects(args.meshes.split(","), args.key, args.marked_dir):
        rows[label] = figures(mesh, args.key)
        print(label, json.dumps(rows[label]["detection"]), flush=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
