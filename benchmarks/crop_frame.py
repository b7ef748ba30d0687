"""Why cropping defeats the scheme: how far the canonical frame moves when part is cut away.

    python benchmarks/crop_frame.py

Prints, per mesh and crop fraction, the centroid shift (fraction of the largest extent,
along and across the original principal axis) and the tilt of the principal axis (degrees).
Results: benchmarks/results/crop_frame.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def main() -> None:
    print("| mesh | crop | centroid shift along axis | across | axis tilt (deg) |")
    print("|---|---|---|---|---|")
    for name in ["fish.off", "stanford-bunny.obj", "dilo.off", "horse.ply"]:
        mesh = mm.load_mesh(MESHES / name)
        f0 = mm.canonical_frame(mesh)
        extent = np.ptp(mesh.vertices, axis=0).max()
        for frac in (0.1, 0.3, 0.5):
            f1 = mm.canonical_frame(attacks.crop(mesh, frac))
            dc = (f1.center - f0.center) / extent
            along = float(dc @ f0.axis)
            across = float(np.linalg.norm(dc - along * f0.axis))
            tilt = float(np.degrees(np.arccos(min(1.0, abs(float(f1.axis @ f0.axis))))))
            print(f"| {name} | {frac:.0%} | {along:+.4f} | {across:.4f} | {tilt:.2f} |")


if __name__ == "__main__":
    main()
