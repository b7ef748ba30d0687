"""Why cropping defeats the scheme: how far the canonical frame moves when part is cut away.

    python benchmarks/crop_frame.py

Prints, per mesh and crop fraction, the centroid shift (fraction of the largest extent,
along and across the original principal axis) and the tilt of the principal axis (degrees).
Results: benchmarks/results/crop_frame.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="also write the table to this Markdown file")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh",
    )
    args = ap.parse_args(argv)
    names = ["fish.off", "stanford-bunny.obj", "dilo.off", "horse.ply"]
    if args.smoke:
        names = [str(mm.bundled_mesh_path())]
    lines = [
        "| mesh | crop | centroid shift along axis | across | axis tilt (deg) |",
        "|---|---|---|---|---|",
    ]
    print("\n".join(lines))
    for name in names:
        mesh = mm.load_mesh(MESHES / name)
        f0 = mm.canonical_frame(mesh)
        extent = np.ptp(mesh.vertices, axis=0).max()
        for frac in (0.1, 0.3, 0.5):
            f1 = mm.canonical_frame(attacks.crop(mesh, frac))
            dc = (f1.center - f0.center) / extent
            along = float(dc @ f0.axis)
            across = float(np.linalg.norm(dc - along * f0.axis))
            tilt = float(np.degrees(np.arccos(min(1.0, abs(float(f1.axis @ f0.axis))))))
            lines.append(
                f"| {Path(name).name} | {frac:.0%} | {along:+.4f} | {across:.4f} | {tilt:.2f} |"
            )
            print(lines[-1])
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
