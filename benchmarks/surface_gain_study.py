"""Issue 21, session 12: why the whitened surface mark read lower unattacked, and the gains
that fixed it (``carriers/surface_gain.py``).

For each mark (``--marks``), surface mark alone, its own detector (``search="off"``):

- ``plain``: ``surface.surface_displacement`` (the 0.4.0 pair's surface mark);
- ``s11``: the session-11 whitened mark (least move, vertex rms of the plain mark, one
  amplitude);
- ``ray-normal``: the ray move scaled to the plain mark's area-weighted normal rms;
- ``sigma-0.5``: per-cell gains (sigma_j / median)^0.5 of the unmarked whitened mesh's
  residual spreads (clipped to [1/4, 4]), normal rms (a lever tried, not kept);
- ``evidence``: the default since session 12 (``gain="evidence"``).

Per mark: z, MRMS, and the decomposition of z = sqrt(M) mean(c) / rms(x) over the cells
(c_j = l_j x_j of the marked mesh in the detector's best frame, x the evidence): mean c, the
coefficient of variation of c, the unmarked mesh's rms x (the background b), the median
residual spread sigma_j of the unmarked mesh over the amplitude a (mesh units, the plain
mark's a D), and the realised coefficient change over a (mean and sd over the cells).

``--smoke``: the bundled spot, one key, two marks. Results JSON: benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from stretch_surface_study import load  # noqa: E402

from meshmark_jax.carriers import surface_stats as S  # noqa: E402
from meshmark_jax.carriers.surface import detect_surface, surface_displacement  # noqa: E402
from meshmark_jax.carriers.surface_affine import (  # noqa: E402
    _map_back,
    closed_whitened,
    detect_surface_affine,
    surface_affine_displacement,
)
from meshmark_jax.carriers.surface_cells import (  # noqa: E402
    SurfaceCells,
    cell_grid,
    surface_labels_many,
)
from meshmark_jax.carriers.surface_gain import normal_rms, normal_weights, vertex_cells  # noqa: E402
from meshmark_jax.carriers.surface_quadrature import quadrature_rows  # noqa: E402
from meshmark_jax.carriers.surface_regression import regress_flipped  # noqa: E402
from meshmark_jax.core.mesh import Mesh  # noqa: E402
from meshmark_jax.metrics.distortion import mrms  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
#: session 12's settings: the whitened frame's axes from the surface covariance, as the study
#: decomposes them (``cell_stats``); since session 13 the whitened carrier's default axes are
#: the solid's fourth moments (``surface_affine.WHITENED_AXES``)
CELLS = SurfaceCells(axes="surface")
MARKS = ("plain", "s11", "ray-normal", "sigma-0.5", "evidence")


def cell_stats(mesh: Mesh):
    """Both frames' ``CellStatistics`` (u2, -u2) of ``mesh`` (the detector's quadrature)."""
    frame = S.surface_frame(mesh)
    points, normals, area = quadrature_rows(mesh, CELLS.samples, frame.centre)
    r, theta, phi, weight = S.row_geometry(points, normals, area, frame)
    return regress_flipped(r, theta, phi, weight, cell_grid(CELLS), CELLS), frame


def displacement(m: Mesh, key, mark: str) -> np.ndarray:
    if mark == "plain":
        return surface_displacement(m, key, CELLS)
    if mark == "s11":
        return surface_affine_displacement(m, key, CELLS, scale="vertex", gain="uniform")
    if mark == "ray-normal":
        return surface_affine_displacement(m, key, CELLS, move="ray", gain="uniform")
    if mark == "evidence":
        return surface_affine_displacement(m, key, CELLS)
    white, frame = closed_whitened(m)  # sigma-0.5
    stats, wframe = cell_stats(white)
    sigma = np.where(stats[0].used, stats[0].spread, np.nan)
    gain = np.clip(np.nan_to_num(sigma / np.nanmedian(sigma), nan=1.0), 0.25, 4.0) ** 0.5
    cell = vertex_cells(white.vertices[: m.n_vertices], wframe, cell_grid(CELLS))
    d_w = surface_displacement(white, key, CELLS)[: m.n_vertices]
    d = _map_back(d_w * np.append(gain, 0.0)[cell][:, None], frame, "ray")
    weights = normal_weights(m)
    return d * (normal_rms(surface_displacement(m, key, CELLS), weights) / normal_rms(d, weights))


def decomposition(unmarked: Mesh, marked: Mesh, labels: np.ndarray, a: float) -> dict:
    su, _ = cell_stats(unmarked)
    sm, _ = cell_stats(marked)
    zf = [labels @ s.evidence / np.sqrt(s.evidence @ s.evidence) for s in sm]
    f = int(np.argmax(zf))
    # the unmarked frame that matches the marked one's best (the mark may flip u2's sign)
    g = int(np.argmax([np.mean(labels * (sm[f].coefficient - s.coefficient)) for s in su]))
    used = sm[f].used & su[g].used
    c = (labels * sm[f].evidence)[used]
    ds = (labels * (sm[f].coefficient - su[g].coefficient))[used] / a
    return dict(
        z_cells=float(zf[f]),
        mean_c=float(c.mean()),
        cv_c=float(c.std() / c.mean()),
        background_rms=float(np.sqrt(np.mean(su[g].evidence[used] ** 2))),
        median_sigma_over_a=float(np.median(su[g].spread[used]) / a),
        mean_ds_over_a=float(ds.mean()),
        sd_ds_over_a=float(ds.std()),
        cells_marked=int(np.sum(np.abs(c) > 1e-9)),
    )


def run(name: str, keys, marks) -> list:
    m, rows = load(name), []
    white = closed_whitened(m)[0]
    for key in keys:
        labels = surface_labels_many([key], CELLS)[0].astype(np.float64)
        for mark in marks:
            d = displacement(m, key, mark)
            marked = Mesh(m.vertices + d, m.faces)
            if mark == "plain":
                z = detect_surface(marked, key, CELLS, search="off").z
                unmarked, reread = m, marked
                a = CELLS.amplitude * float(np.linalg.norm(np.ptp(m.vertices, axis=0)))
            else:
                z = detect_surface_affine(marked, key, CELLS, search="off").z
                unmarked, reread = white, closed_whitened(marked)[0]
                a = CELLS.amplitude * float(np.linalg.norm(np.ptp(white.vertices, axis=0)))
            rows.append(
                dict(
                    mesh=name,
                    key=key,
                    mark=mark,
                    z=float(z),
                    mrms_pct=float(mrms(m, marked)),
                    **decomposition(unmarked, reread, labels, a),
                )
            )
            print(rows[-1], flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mesh", default="fish.off")
    ap.add_argument("--keys", default="1,2,3")
    ap.add_argument("--marks", default=",".join(MARKS))
    ap.add_argument("--smoke", action="store_true", help="bundled spot, one key, two marks")
    ap.add_argument("--out", default=None, help="JSON path (default under benchmarks/results)")
    args = ap.parse_args(argv)
    keys = [int(k) for k in args.keys.split(",")]
    marks = args.marks.split(",")
    mesh = "spot-bundled" if args.smoke else args.mesh
    if args.smoke:
        keys, marks = keys[:1], ["plain", "evidence"]
    rows = run(mesh, keys, marks)
    out = Path(args.out) if args.out else OUT / f"surface_gain_study-{Path(mesh).stem}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(mesh=mesh, rows=rows), indent=1, default=float))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
