"""Prototype: the affine frame with an axial re-stretch (issue 21, target "unattacked z").

    python benchmarks/affine_axial_prototype.py [--mesh horse.ply] [--keys 1,2] [--stretch 1,2]

The affine frame's unattacked z is 0.35-0.94 below the similarity frame's. Measured here:
the whitened mesh (volume covariance = identity) is round, so the polar intervals near the
poles hold fewer than ``min_vertices`` vertices: the detector counts 187-193 intervals
against 202-203 in the plain frame (horse, bunny), and z scales about as the square root of
the count. Prototype: after the whitening ``w``, stretch by a fixed ``s`` along the whitened
mesh's own principal axis ``a`` (surface moments): ``T = I + (s - 1) a a^T``. ``T`` is a
function of the whitened mesh alone, so ``T w`` is still affine-invariant up to a rotation;
``s = 1`` is the library's frame. Embedding ``Y = (T w)^-1 embed(T w X)`` (one map, the
original's: session 7's "prototype" embedding, not the library's re-whitened least move, so
compare the ``s`` values with each other, not with the library); detection
``detect(T_S w_S (S))`` with ``T_S w_S`` from the suspect alone (default search).

Suspects: unattacked, and rotation + simplification 50 % + noise 0.1 % after no stretch or a
stretch 1.10 along a random axis (seed 5). Writes
``benchmarks/results/affine_axial_prototype.json``; ``--smoke``: spot, key 1, unattacked.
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
from meshmark_jax.core.frame import canonical_frame  # noqa: E402
from meshmark_jax.core.mesh import Mesh  # noqa: E402
from meshmark_jax.detection.affine import whiten  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "affine_axial_prototype.json"


def axial_map(mesh: Mesh, s: float):
    """``(forward, inverse)`` of ``T w`` for this mesh (host, float64)."""
    white, fx = whiten(mesh)
    a = np.asarray(canonical_frame(white).axis, np.float64)
    a /= np.linalg.norm(a)
    t = np.eye(3) + (s - 1.0) * np.outer(a, a)
    t_inv = np.eye(3) + (1.0 / s - 1.0) * np.outer(a, a)

    def forward(v):
        return fx.apply(v) @ t.T

    def inverse(v):
        return fx.invert(np.asarray(v, np.float64) @ t_inv.T)

    return forward, inverse


def embed_axial(m: Mesh, key: int, s: float) -> Mesh:
    fwd, inv = axial_map(m, s)
    marked = mm.embed(Mesh(fwd(m.vertices), m.faces.copy()), key, check=False)
    return Mesh(inv(marked.vertices), m.faces.copy())


def detect_axial(suspect: Mesh, key: int, s: float):
    fwd, _ = axial_map(suspect, s)
    return mm.detect(Mesh(fwd(suspect.vertices), suspect.faces.copy()), key)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mesh", default="horse.ply")
    ap.add_argument("--keys", default="1,2")
    ap.add_argument("--stretch", default="1,2")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    rng = np.random.default_rng(5)
    grid = [("none", np.eye(3)), ("scale 1.10", A.stretch_matrix(1.10, A.unit(rng)))]
    if args.smoke:
        m, keys, grid = mm.load_mesh(mm.bundled_mesh_path()), [1], []
    else:
        m, keys = mm.load_mesh(A.MESHES / args.mesh), [int(k) for k in args.keys.split(",")]
    rows = []
    for key in keys:
        for s in (float(x) for x in args.stretch.split(",")):
            marked = embed_axial(m, key, s)
            det = detect_axial(marked, key, s)
            row = dict(
                key=key,
                s=s,
                mrms_pct=round(float(mm.metrics.mrms(m, marked)), 5),
                z_unattacked=round(float(det.z), 3),
                n_intervals=int(det.n_intervals),
            )
            for i, (name, L) in enumerate(grid):
                suspect = A.chain(A.linear(marked, L), 1000 * key + i)
                row[f"z {name} + chain"] = round(float(detect_axial(suspect, key, s).z), 3)
            rows.append(row)
            print(row, flush=True)
    args.out.parent.mkdir(exist_ok=True)
    args.out.write_text(json.dumps(dict(settings=vars(args) | {"out": str(args.out)}, rows=rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
