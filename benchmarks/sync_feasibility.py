"""Would a wide-interval synchronisation mark let a blind search find a cropped mesh's frame?

    python benchmarks/sync_feasibility.py [--meshes fish.off,dilo.off] [--keys 2]

The lever that issue 13 names after the blind search: a coarse mark of wide intervals,
found first because it tolerates degrees of tilt. Its limits follow from the score itself.
z = sum_j |a_j| / sqrt(sum_j a_j^2) for a perfect mark (``score.py``), so z <= sqrt(M) for M
usable intervals; wide intervals mean few of them. A search over N frames must lift the
right frame above the largest of N null scores, about sqrt(2 ln N). The frame tolerance
grows with the interval width w, and N shrinks as w^-5 (two tilt and three centre
coordinates).

For each interval width (``Params.t_deg``, gaps ``eps_deg = t_deg / 2``) this measures, on the
mesh embedded with that width alone (the sync mark's best case: no second mark sharing the
residuals): the embedding's MRMS, the unattacked z, z after a 10 % crop (x low) in the
original frame, the tolerance (z at tilts and centre shifts of the original frame, on the
cropped mesh), and the largest z over 2,000 random frames of that mesh (the noise a search
has to beat). Writes benchmarks/results/sync_feasibility.json; the table is in
RESULTS-search.md. Meshes: fish (where the crop study set its steps) and dilo.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.core.frame import normalise, principal_frame
from meshmark_jax.core.keys import labelled_intervals
from meshmark_jax.core.score import detection_arrays
from meshmark_jax.core.statistics import Samples, Thresholds
from meshmark_jax.detection.crop import _orthonormal, frame_scores, polar_angles
from meshmark_jax.metrics.report import distortion_report

MESHES = next(
    (
        p / "shared" / "meshes"
        for p in Path(__file__).resolve().parents
        if (p / "shared" / "meshes").is_dir()
    ),
    Path("shared/meshes"),
)
OUT = Path(__file__).resolve().parent / "results" / "sync_feasibility.json"
WIDTHS = (0.7, 1.4, 2.8, 5.6)
TILTS = (0.5, 1.0, 2.0, 4.0)
SHIFTS = (0.005, 0.01, 0.02, 0.04)


def z_in(v1, an, axis, center, iv, th) -> float:
    """z of one key in the frame (axis, center) of the suspect's normalised vertices."""
    axis, center = jnp.asarray(axis, jnp.float32), jnp.asarray(center, jnp.float32)
    theta = polar_angles(v1, axis, center)
    return float(detection_arrays(Samples(theta, an.d, an.valid), iv, th).z)


def original_frame(marked: mm.Mesh, suspect: mm.Mesh):
    """The marked mesh's axis and centre in the suspect's normalised coordinates."""
    v0, n0 = normalise(marked.vertices)
    f0 = principal_frame(jnp.asarray(v0), jnp.asarray(marked.faces, jnp.int32))
    _, n1 = normalise(suspect.vertices)
    center0 = (np.asarray(f0.center, np.float64) * n0.scale + n0.offset - n1.offset) / n1.scale
    return np.asarray(f0.axis, np.float64), center0


def random_frames(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Uniform random axes and centres within 0.1 of the origin (normalised units)."""
    a = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return a, rng.uniform(-0.1, 0.1, size=(n, 3))


def run(mesh_name: str, width: float, key: int, rng, n_random: int = 2000) -> dict:
    mesh = mm.load_mesh(MESHES / mesh_name)
    params = mm.Params(t_deg=width, eps_deg=width / 2)
    t0 = time.perf_counter()
    marked = mm.embed(mesh, key, params, check=False)
    t_embed = time.perf_counter() - t0
    mrms = distortion_report(mesh, marked)["mrms_pct"]
    iv = labelled_intervals(mm.Key.from_secret(key), params)
    th = Thresholds.of(params)
    z0 = float(mm.detect(marked, key, params, search="off").z)
    suspect = attacks.crop(marked, 0.1, axis=0, side="low")
    an = mm.analyse(suspect, params)
    v1 = jnp.asarray(normalise(suspect.vertices)[0])
    axis0, center0 = original_frame(marked, suspect)
    u, w = _orthonormal(axis0)
    usable = int(mm.detect(marked, key, params, search="off").n_intervals)
    row = {
        "mesh": mesh_name,
        "width_deg": width,
        "key": key,
        "mrms_percent": mrms,
        "embed_s": t_embed,
        "usable": usable,
        "z_unattacked": z0,
        "z_crop_original_frame": z_in(v1, an, axis0, center0, iv, th),
    }

    def tilted(t):
        return np.cos(np.radians(t)) * axis0 + np.sin(np.radians(t)) * u

    row["z_tilt"] = {str(t): z_in(v1, an, tilted(t), center0, iv, th) for t in TILTS}
    row["z_shift_along"] = {
        str(s): z_in(v1, an, axis0, center0 + s * axis0, iv, th) for s in SHIFTS
    }
    row["z_shift_across"] = {str(s): z_in(v1, an, axis0, center0 + s * w, iv, th) for s in SHIFTS}
    axes, centres = random_frames(n_random, rng)
    scores = np.asarray(
        frame_scores(
            v1,
            an.d,
            an.valid,
            jnp.asarray(axes, jnp.float32),
            jnp.asarray(centres, jnp.float32),
            iv,
            th,
        )
    )
    row["null_max_2000"] = float(np.max(scores))
    row["null_sd_2000"] = float(np.std(scores))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="fish.off,dilo.off")
    ap.add_argument("--keys", type=int, default=2)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh, one "
        "width, one key, 50 random frames (the key fields keep their names)",
    )
    args = ap.parse_args()
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    rng = np.random.default_rng(0)
    names, widths, n_random = args.meshes.split(","), WIDTHS, 2000
    if args.smoke:
        names, widths, n_random, args.keys = [str(mm.bundled_mesh_path())], WIDTHS[1:2], 50, 1
    rows = []
    for name in names:
        for width in widths:
            for key in range(7, 7 + args.keys):
                row = run(name, width, key, rng, n_random)
                rows.append(row)
                print(json.dumps(row), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
