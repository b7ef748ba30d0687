"""Where the chain's z goes on horse: frame noise or the mark's own loss (issue 21, session 8).

    python benchmarks/chain_frame_oracle.py [--meshes horse.ply,stanford-bunny.obj] [--keys 1,2,3,4]

The chain of ``RESULTS-stretch.md`` (simplification 50 %, noise 0.1 %; the rotation is left
out: both frames undo it exactly, and leaving it out keeps the suspect in the marked mesh's
coordinates, so that the marked mesh's own frame can be put on the suspect as an oracle).
For each default mark (``frame="similarity"``) and affine mark (``Params(frame="affine")``),
unstretched, stretched 1.10 and sheared 0.05 (random axes), the suspect is scored with the
default intervals in the similarity pipeline's coordinates (the whitened ones for the affine
frame), search off (one frame, so that the z values compare):

- ``z_own``: the suspect's own frame (the affine frame: its own whitening too), what the
  detector sees;
- ``z_oracle_w`` (affine only): whitened by the marked mesh's whitening (the stretch undone
  first), then its own similarity frame: the whitening's noise removed;
- ``z_oracle_axis`` / ``z_oracle_center``: the marked mesh's axis (or centre) and the suspect's
  own centre (or axis);
- ``z_oracle``: the marked mesh's frame: the frame's noise removed, what is left is the mark's
  own loss under the chain.

Also the axis turn (degrees) and centre shift (fraction of the largest extent) of the
suspect's own frame from the marked one's, in those coordinates. The intervals are 0.7
degrees wide. Writes ``benchmarks/results/chain_frame_oracle.json``; ``--smoke``: spot, key
1, the unstretched default mark.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import affine_frame_study as A  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.core.frame import Frame, canonical_frame, normalise, spherical  # noqa: E402
from meshmark_jax.core.keys import Key, labelled_intervals  # noqa: E402
from meshmark_jax.core.mesh import Mesh  # noqa: E402
from meshmark_jax.core.operator import build_neighbourhood, residual  # noqa: E402
from meshmark_jax.core.score import score_one  # noqa: E402
from meshmark_jax.core.statistics import Samples, Thresholds  # noqa: E402
from meshmark_jax.detection.affine import whiten  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "chain_frame_oracle.json"
MESHES = A.MESHES
SIM, AFF = mm.Params(), mm.Params(frame="affine")


def z_in_frame(mesh: Mesh, key: int, center: np.ndarray, axis: np.ndarray) -> float:
    """z of one key with the frame (centre, axis in ``mesh``'s units), default intervals."""
    v32, norm = normalise(mesh.vertices)
    op = build_neighbourhood(mesh, SIM.operator, SIM.radius)
    c = ((np.asarray(center, np.float64) - norm.offset) / norm.scale).astype(np.float32)
    a = np.asarray(axis, np.float32) / np.linalg.norm(axis)
    frame = Frame(c, a, np.zeros(3, np.float32), np.float32(0.0))
    r, theta = spherical(v32, frame)
    d = residual(op, r)
    valid = op.valid & (r > 1e-9)
    iv = labelled_intervals(Key.from_secret(key), SIM)
    samples = Samples(theta, np.where(valid, d, 0.0), valid)
    return float(score_one(samples, iv, Thresholds.of(SIM)).z)


def frames_of(mesh: Mesh):
    f = canonical_frame(mesh)
    return np.asarray(f.center, np.float64), np.asarray(f.axis, np.float64)


def compare(suspect: Mesh, ref: Mesh, key: int) -> dict:
    """The suspect scored in its own frame and in ``ref``'s (same coordinates)."""
    (c1, a1), (c0, a0) = frames_of(suspect), frames_of(ref)
    size = float(np.ptp(ref.vertices, axis=0).max())
    return dict(
        z_own=round(z_in_frame(suspect, key, c1, a1), 3),
        z_oracle_axis=round(z_in_frame(suspect, key, c1, a0), 3),
        z_oracle_center=round(z_in_frame(suspect, key, c0, a1), 3),
        z_oracle=round(z_in_frame(suspect, key, c0, a0), 3),
        axis_turn_deg=round(A.turn_deg(a1, a0), 4),
        center_shift=float(f"{np.linalg.norm(c1 - c0) / size:.3g}"),
    )


def chained(mesh: Mesh, seed: int) -> Mesh:
    return attacks.noise(attacks.simplify(mesh, 0.5), 0.1, seed=seed)


def undo(suspect: Mesh, marked: Mesh, L: np.ndarray) -> Mesh:
    """``A.linear``'s stretch about the marked mesh's vertex mean, inverted."""
    c = marked.vertices.mean(axis=0)
    v = (suspect.vertices - c) @ np.linalg.inv(L).T + c
    return Mesh(v, suspect.faces.copy())


def rows_for(m: Mesh, key: int, attacks_list, affine: bool) -> list[dict]:
    out = []
    marked = mm.embed(m, key, AFF if affine else SIM)
    if affine:
        white_m, fx = whiten(marked)
        ref = white_m
    else:
        ref = marked
    out.append(dict(key=key, frame="affine" if affine else "similarity", attack="unattacked"))
    out[-1] |= {"z_own": round(z_in_frame(ref, key, *frames_of(ref)), 3)}
    for i, (name, L) in enumerate(attacks_list):
        s = chained(A.linear(marked, L), 100 * key + i)
        row = dict(key=key, frame=out[0]["frame"], attack=f"{name} + chain")
        if affine:
            own = whiten(s)[0]
            oracle = Mesh(fx.apply(undo(s, marked, L).vertices), s.faces.copy())
            row["z_own"] = round(z_in_frame(own, key, *frames_of(own)), 3)
            cmp = compare(oracle, ref, key)
            row["z_oracle_w"] = cmp.pop("z_own")
            row |= cmp
        else:
            row |= compare(s, ref, key)
        out.append(row)
        print(row, flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default="horse.ply,stanford-bunny.obj")
    ap.add_argument("--keys", default="1,2,3,4")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    rng = np.random.default_rng(args.seed)
    grid = [
        ("none", np.eye(3)),
        ("scale 1.10", A.stretch_matrix(1.10, A.unit(rng))),
        ("shear 0.05", A.shear_matrix(0.05, A.unit(rng), A.unit(rng))),
    ]
    if args.smoke:
        names, keys = ["spot"], [1]
    else:
        names, keys = args.meshes.split(","), [int(k) for k in args.keys.split(",")]
    result: dict = {"settings": vars(args) | {"out": str(args.out)}}
    for name in names:
        m = mm.load_mesh(mm.bundled_mesh_path()) if name == "spot" else mm.load_mesh(MESHES / name)
        rows = []
        for key in keys:
            rows += rows_for(m, key, grid[:1], affine=False)
            if not args.smoke:
                rows += rows_for(m, key, grid, affine=True)
        result[name] = rows
    args.out.parent.mkdir(exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
