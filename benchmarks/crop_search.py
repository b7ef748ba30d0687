"""Cropping against the frame search: how far the frame moves, and what the search recovers.

    python benchmarks/crop_search.py [--meshes fish.off,dilo.off,...] [--no-search]

For each mesh (default embedding, key 7) and each crop (10 % and 30 % of the vertices, each
side along each bounding-box axis): z of the plain detector (``search="off"``), of the
default (``search="robust"``) and of the crop search (``search="crop"``, with its time), and
where the original frame lies as seen from the cropped mesh: the angle between the original
axis and the nearest of the suspect's six signed principal directions, the centre shift
along and across the original axis (fractions of the largest extent), and the z of the
right key in the original frame with the suspect's residuals (the mark that is still there).
The same for dilo after VTK decimate_pro at 70 %. Writes benchmarks/results/crop_search.json.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.core.frame import normalise, principal_frame
from meshmark_jax.core.keys import labelled_intervals
from meshmark_jax.core.score import detection_arrays
from meshmark_jax.core.statistics import Samples, Thresholds
from meshmark_jax.detection.crop import (
    CROP_SHIFT,
    CROP_TILT_DEG,
    CROP_TILT_STEP_DEG,
    polar_angles,
    principal_directions,
)
from meshmark_jax.detection.detect import IllConditionedAxisWarning

# the shared meshes sit beside the checkout (../shared/meshes), whatever its depth
MESHES = next(
    (
        p / "shared" / "meshes"
        for p in Path(__file__).resolve().parents
        if (p / "shared" / "meshes").is_dir()
    ),
    Path("shared/meshes"),
)
OUT = Path(__file__).resolve().parent / "results" / "crop_search.json"
KEY = 7


def original_frame_seen_from(marked: mm.Mesh, suspect: mm.Mesh, key: int) -> dict:
    """Where the marked mesh's frame lies in the suspect's normalised coordinates."""
    v0, n0 = normalise(marked.vertices)
    f0 = principal_frame(jnp.asarray(v0), jnp.asarray(marked.faces, jnp.int32))
    v1, n1 = normalise(suspect.vertices)
    faces = jnp.asarray(suspect.faces, jnp.int32)
    an = mm.analyse(suspect)
    center0 = (np.asarray(f0.center, np.float64) * n0.scale + n0.offset - n1.offset) / n1.scale
    axis0 = np.asarray(f0.axis, np.float64)
    dirs = principal_directions(jnp.asarray(v1), faces, "surface")
    angle = float(np.degrees(np.arccos(np.clip(np.abs(dirs.T @ axis0).max(), 0, 1))))
    shift = center0 - np.asarray(an.frame.center, np.float64)
    along = float(shift @ axis0)
    across = float(np.linalg.norm(shift - along * axis0))
    theta = polar_angles(
        jnp.asarray(v1), jnp.asarray(axis0, jnp.float32), jnp.asarray(center0, jnp.float32)
    )
    iv = labelled_intervals(mm.Key.from_secret(key))
    z_true = float(detection_arrays(Samples(theta, an.d, an.valid), iv, Thresholds(0.6, 10)).z)
    reach = (
        angle <= CROP_TILT_DEG + CROP_TILT_STEP_DEG and abs(along) <= CROP_SHIFT and across <= 0.005
    )
    return dict(
        angle_to_nearest_direction=angle,
        shift_along=along,
        shift_across=across,
        z_original_frame=z_true,
        within_reach=bool(reach),
    )


def run_case(marked, suspect, label, name, do_search) -> dict:
    row = dict(mesh=name, attack=label, n_vertices=suspect.n_vertices)
    row.update(original_frame_seen_from(marked, suspect, KEY))
    t0 = time.perf_counter()
    row["z_plain"] = mm.detect(suspect, KEY, search="off").z
    t1 = time.perf_counter()
    row["z_default"] = mm.detect(suspect, KEY).z
    row["t_plain"] = t1 - t0
    if do_search:
        t2 = time.perf_counter()
        found = mm.detect(suspect, KEY, search="crop")
        row.update(
            z_search=found.z,
            p_search=found.p_value,
            frame=found.frame,
            t_search=time.perf_counter() - t2,
            turn=found.axis_turn_deg,
            centre_shift=found.center_shift,
        )
    print(json.dumps(row), flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--meshes", default="fish.off,dilo.off,stanford-bunny.obj,horse.ply")
    ap.add_argument("--no-search", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh, "
        "unattacked and one 10 %% crop, without the crop search",
    )
    args = ap.parse_args()
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    warnings.simplefilter("ignore", IllConditionedAxisWarning)
    fracs, axes, sides = (0.1, 0.3), range(3), ("low", "high")
    if args.smoke:
        args.meshes, args.no_search = str(mm.bundled_mesh_path()), True
        fracs, axes, sides = (0.1,), range(1), ("low",)
    rows = []
    for name in args.meshes.split(","):
        mesh = mm.load_mesh(MESHES / name)
        marked = mm.embed(mesh, KEY)
        rows.append(run_case(marked, marked, "none", name, not args.no_search))
        for frac in fracs:
            for axis in axes:
                for side in sides:
                    cropped = attacks.crop(marked, frac, axis=axis, side=side)
                    label = f"crop {frac:.0%} {'xyz'[axis]} {side}"
                    rows.append(run_case(marked, cropped, label, name, not args.no_search))
        if name == "dilo.off":
            simplified = attacks.simplify(marked, 0.7, method="vtk")
            rows.append(
                run_case(marked, simplified, "vtk decimate_pro 70 %", name, not args.no_search)
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
