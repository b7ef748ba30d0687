"""Why the surface mark hardly registers on dilo, and the refinement that makes it take
(issue 20, session 12; benchmarks/RESULTS-resampling.md, "Session 12, dilo").

Parts:

* ``diagnose`` (the oracle): each mesh marked by ``embed_surface`` (key 30000), and both the
  unmarked and the marked surface read in the *unmarked* mesh's frame (same cells, same
  quadrature settings), so the per-cell change of the psi-coefficient, ds_j / (a D), and of
  the evidence, dx_j, are the mark's alone. Against them, per cell: vertices and quadrature
  points in the cell, the points' cover, mean |n . r_hat|, the radius spread over the mean,
  sigma_j / (a D), |s_j| / (a D) unmarked, the share of psi that the background columns
  absorb over the cell's points, log10 of the Gram matrix's condition number; Spearman's rho
  of each with ds and dx. The same for an *ideal* mark (the quadrature points' radii moved by
  exactly a D l_j psi): ds = a D.
* ``sweep``: ``surface_refine.refine_for_surface`` at several ``max_edge_deg`` (0: none),
  the surface mark alone, keys 30000-30001: vertices, z (plain mesh), the null of 200 wrong
  keys on the refined unmarked mesh, MRMS against the input.
* ``attacks``: for ``--keys`` keys (30000..) the surface mark alone, on the input ("plain")
  and on the refined mesh ("refined", ``--max-edge-deg``), read by ``detect_surface`` (frame
  search on) unattacked and after re-mesh 1x / 2x (gpytoolbox's Botsch-Kobbelt, edge length
  the larger of the input's and the marked mesh's mean edge, times 1 or 2), re-scan (2 N
  samples of the *input's* N, Poisson depth 9) and SDF extraction at 256^3
  (``attacks.resample``), or ``OTHER_ATTACKS``; ``--caps c ...``: each copy also read with
  ``SurfaceCells(evidence_cap=c)``; MRMS against the input (``metrics.mrms``).
  ``--variants pair-refined``: the default pair (``pair_embed.choose_pair`` with its MRMS
  ladder and self-check) on the refined mesh, read by ``combined.detect_either``.
* ``null``: ``--wrong`` wrong keys (10,000,000..) by ``detect_surface_many`` (the many-key
  path: x does not depend on the key) on the refined unmarked and refined marked mesh; with
  ``--variants pair-refined`` also the default detector's many-key path (``mm.detect_many``,
  both parts) on the refined unmarked mesh and the refined pair.
* ``timing``: warm, one process, alternating (session 8's ``timed_rounds``):
  ``detect_surface`` and ``mm.detect`` on the refined marked mesh and on the input.

Run: ``nice -n 19 python benchmarks/dilo_surface_study.py attacks --meshes dilo --keys 5``;
writes ``benchmarks/results/dilo_surface_study-<part>-<tag>.json``. ``--smoke``: the bundled
spot, one key, every part (no SDF, no re-scan), 50 wrong keys, one file.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

import meshmark_jax as mm
from meshmark_jax import attacks as A
from meshmark_jax.attacks.resample import mean_edge_length
from meshmark_jax.carriers.surface import detect_surface, detect_surface_many, embed_surface
from meshmark_jax.carriers.surface_cells import (
    SurfaceCells,
    bump,
    cell_grid,
    locate,
    surface_labels,
)
from meshmark_jax.carriers.surface_quadrature import quadrature_rows
from meshmark_jax.carriers.surface_refine import DEFAULT_MAX_EDGE_DEG, refine_for_surface
from meshmark_jax.carriers.surface_regression import regress_cells
from meshmark_jax.carriers.surface_stats import (
    _normalised_frame,
    row_geometry,
    spherical_coordinates,
    unit_mesh,
)
from meshmark_jax.core.score import z_from_p
from meshmark_jax.metrics.distortion import mrms

sys.path.insert(0, str(Path(__file__).resolve().parent))
from surface_carrier_session8 import timed_rounds  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "meshes"
RESULTS = Path(__file__).resolve().parent / "results"
MESHES = {
    "dilo": "dilo.off",
    "fish": "fish.off",
    "horse": "horse.ply",
    "bunny": "stanford-bunny.obj",
}
ATTACKS = ("none", "remesh-1x", "remesh-2x", "rescan-2N-d9", "sdf-256")
#: also accepted by ``--attacks``: quadric simplification to 50 %, noise 0.1 % (seeded by the key)
OTHER_ATTACKS = ("simplify-50", "noise-0.1")
SMOKE_ATTACKS = ("none", "remesh-1x")


def load(name: str) -> mm.Mesh:
    if name == "spot":
        return mm.load_mesh(mm.bundled_mesh_path())
    if name in MESHES:
        return mm.load_mesh(SHARED / MESHES[name])
    return mm.load_mesh(name)


def _reader(mesh: mm.Mesh, settings: SurfaceCells):
    """A function reading any surface in ``mesh``'s own frame and normalisation: the
    quadrature's radii, directions, weights and |n . r_hat| (host arrays)."""
    unit, norm = unit_mesh(mesh)
    frame = _normalised_frame(unit.vertices, unit.faces)

    def read(other: mm.Mesh):
        v = (np.asarray(other.vertices, np.float64) - norm.offset) / norm.scale
        points, normals, area = quadrature_rows(
            mm.Mesh(v, np.asarray(other.faces, np.int64)), settings.samples, frame.centre
        )
        r, theta, phi, weight = row_geometry(points, normals, area, frame)
        rays = points - frame.centre[:, None]
        cosine = np.abs(np.sum(normals * rays, axis=0)) / np.maximum(r, 1e-300)
        return r, theta, phi, weight, cosine

    diagonal = float(np.linalg.norm(np.ptp(unit.vertices, axis=0)))
    return read, frame, unit, diagonal


def _absorbed(u, v, w, cell, used, m: int):
    """Per cell: the share of psi's weighted norm in the span of the background columns, and
    log10 of the condition number of the 7-column weighted Gram matrix."""
    order = np.argsort(cell, kind="stable")
    starts = np.searchsorted(cell[order], np.arange(m + 1))
    share, condition = np.full(m, np.nan), np.full(m, np.nan)
    for j in np.flatnonzero(used):
        idx = order[starts[j] : starts[j + 1]]
        uu, vv, sw = u[idx], v[idx], np.sqrt(w[idx])
        basis = np.stack([np.ones_like(uu), uu, vv, uu * uu, uu * vv, vv * vv], 1) * sw[:, None]
        psi = bump(uu, vv) * sw
        coef, *_ = np.linalg.lstsq(basis, psi, rcond=None)
        share[j] = float(np.sum((basis @ coef) ** 2) / max(psi @ psi, 1e-300))
        both = np.column_stack([basis, psi])
        condition[j] = np.log10(np.linalg.cond(both.T @ both))
    return share, condition


def _cell_means(cell, weight, values, m: int):
    total = np.bincount(cell, weights=weight, minlength=m)
    return np.bincount(cell, weights=weight * values, minlength=m) / np.maximum(total, 1e-300)


def diagnose(name: str, mesh: mm.Mesh, settings: SurfaceCells, key: int = 30000) -> dict:
    """The oracle of one mesh (module docstring)."""
    grid, m = cell_grid(settings), cell_grid(settings).n_cells
    read, frame, unit, diagonal = _reader(mesh, settings)
    a_d = settings.amplitude * diagonal
    labels = surface_labels(key, settings).astype(np.float64)
    r, theta, phi, w, cosine = read(mesh)
    marked = read(embed_surface(mesh, key, settings))
    cell, u, v = locate(grid, theta, phi)
    ideal_r = r + a_d * np.append(labels, 0.0)[cell] * bump(u, v) * (cell < m)
    before = regress_cells(r, theta, phi, w, grid, settings)
    after = regress_cells(*marked[:4], grid, settings)
    ideal = regress_cells(ideal_r, theta, phi, w, grid, settings)
    used = before.used & after.used
    ds = (after.coefficient - before.coefficient) * labels / a_d
    dx = (after.evidence - before.evidence) * labels
    keep = cell < m
    c, ww = cell[keep], w[keep]
    mean_r = _cell_means(c, ww, r[keep], m)
    spread = np.sqrt(np.maximum(_cell_means(c, ww, r[keep] ** 2, m) - mean_r**2, 0.0)) / mean_r
    _, vt, vp, _ = spherical_coordinates(unit.vertices, frame)
    vertex_cell = locate(grid, vt, vp)[0]
    share, condition = _absorbed(u[keep], v[keep], ww, c, used, m)
    props = {
        "vertices": np.bincount(vertex_cell, minlength=m + 1)[:m].astype(float),
        "points": before.count.astype(float),
        "cover": before.cover,
        "mean |n.r|": _cell_means(c, ww, cosine[keep], m),
        "radius spread": spread,
        "sigma / aD": before.spread / a_d,
        "|s| / aD unmarked": np.abs(before.coefficient) / a_d,
        "psi absorbed": share,
        "log10 cond": condition,
    }
    rows = {}
    for label, value in props.items():
        val = value[used]
        rows[label] = {
            "q10": float(np.quantile(val, 0.1)),
            "median": float(np.median(val)),
            "q90": float(np.quantile(val, 0.9)),
            "rho_ds": float(spearmanr(val, ds[used]).statistic),
            "rho_dx": float(spearmanr(val, dx[used]).statistic),
        }
    few = props["vertices"][used] <= 10
    x1 = after.evidence
    out = {
        "mesh": name,
        "n_vertices": mesh.n_vertices,
        "cells_used": int(used.sum()),
        "ds_median": float(np.median(ds[used])),
        "ds_quartiles": [float(q) for q in np.quantile(ds[used], [0.25, 0.75])],
        "ds_ideal_median": float(
            np.median(((ideal.coefficient - before.coefficient) * labels)[used] / a_d)
        ),
        "dx_median": float(np.median(dx[used])),
        "x_unmarked_median_abs": float(np.median(np.abs(before.evidence[used]))),
        "cells_with_le10_vertices": float(np.mean(few)),
        "ds_median_le10_vertices": float(np.median(ds[used][few])) if few.any() else None,
        "ds_median_gt10_vertices": float(np.median(ds[used][~few])) if (~few).any() else None,
        "z_same_frame": float(labels @ x1 / np.sqrt(x1 @ x1)),
        "properties": rows,
    }
    print(json.dumps({k: v for k, v in out.items() if k != "properties"}), flush=True)
    for label, row in rows.items():
        print(f"  {label:18s} " + " ".join(f"{k} {x:+.3g}" for k, x in row.items()), flush=True)
    return out


def sweep(name: str, mesh: mm.Mesh, settings: SurfaceCells, bounds, wrong: int) -> list:
    rows = []
    for bound in bounds:
        t0 = time.perf_counter()
        refined = refine_for_surface(mesh, bound) if bound > 0 else mesh
        seconds = time.perf_counter() - t0
        zs, marked = [], None
        for key in (30000, 30001):
            marked = embed_surface(refined, key, settings)
            zs.append(float(detect_surface(marked, key, settings, search="off").z))
        null = detect_surface_many(refined, range(10_000_000, 10_000_000 + wrong), settings)
        row = {
            "mesh": name,
            "max_edge_deg": bound,
            "n_vertices": refined.n_vertices,
            "refine_s": seconds,
            "z": zs,
            "null_mean": float(null.z.mean()),
            "null_sd": float(null.z.std()),
            "mrms_pct": float(mrms(mesh, marked)),
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def attacked(name: str, marked: mm.Mesh, mesh: mm.Mesh, key: int) -> mm.Mesh:
    edge = max(mean_edge_length(mesh), mean_edge_length(marked))
    if name == "none":
        return marked
    if name.startswith("remesh-"):
        return A.remesh_isotropic(marked, edge_length=float(name[7]) * edge)
    if name == "rescan-2N-d9":
        return A.rescan(marked, n_samples=2 * mesh.n_vertices, depth=9, seed=key)
    if name == "simplify-50":
        return A.simplify(marked, 0.5)
    if name == "noise-0.1":
        return A.noise(marked, 0.1, seed=key)
    return A.sdf_extract(marked, 256)


def attacks(name, mesh, settings, keys, bound, names, variants, caps=()) -> list:
    refined = refine_for_surface(mesh, bound)
    rows = []
    for key in keys:
        marks = {}
        if "plain" in variants:
            marks["plain"] = embed_surface(mesh, key, settings)
        if "refined" in variants:
            marks["refined"] = embed_surface(refined, key, settings)
        if "pair-refined" in variants:
            from meshmark_jax.carriers.pair_embed import choose_pair

            chosen = choose_pair(refined, key, settings)
            marks["pair-refined"] = chosen.mesh
            choice = {"reach": chosen.reach, "carriers": list(chosen.carriers)}
        for variant, marked in marks.items():
            row = {"mesh": name, "key": key, "variant": variant, "n_vertices": marked.n_vertices}
            row["mrms_pct"] = float(mrms(mesh, marked))
            if variant.startswith("pair"):
                row.update(choice)
            for attack in names:
                t0 = time.perf_counter()
                try:
                    copy = attacked(attack, marked, mesh, key)
                except ValueError as error:
                    row[attack] = {"refused": str(error)}
                    continue
                if variant.startswith("pair"):
                    from meshmark_jax.carriers.combined import detect_either

                    hit = detect_either(copy, key)
                    row[attack] = {
                        "z": float(z_from_p(min(1.0, hit.p_value))),
                        "p": float(hit.p_value),
                        "z_intervals": float(hit.intervals.z),
                        "z_surface": float(hit.surface.z),
                        "detected": bool(hit.watermarked),
                    }
                else:
                    hit = detect_surface(copy, key, settings)
                    row[attack] = {"z": float(hit.z), "detected": bool(hit.watermarked)}
                    for cap in caps:  # the same copy read with SurfaceCells.evidence_cap
                        capped = dataclasses.replace(settings, evidence_cap=cap)
                        row[attack][f"z_cap{cap:g}"] = float(detect_surface(copy, key, capped).z)
                row[attack]["seconds"] = time.perf_counter() - t0
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


def null(name, mesh, settings, bound, wrong: int, pair: bool) -> list:
    refined = refine_for_surface(mesh, bound)
    wrong_keys = range(10_000_000, 10_000_000 + wrong)
    rows = []
    targets = [("unmarked", refined), ("marked", embed_surface(refined, 30000, settings))]
    if pair:  # the default detector (both parts, many-key path) on the refined pair
        from meshmark_jax.carriers.pair_embed import choose_pair

        targets += [("unmarked, mm.detect_many", refined)]
        targets += [("pair-marked, mm.detect_many", choose_pair(refined, 30000, settings).mesh)]
    for label, target in targets:
        if label.endswith("mm.detect_many"):
            batch = mm.detect_many(target, wrong_keys)
            z, p = np.asarray(batch.z), np.asarray(batch.p_value)
        else:
            batch = detect_surface_many(target, wrong_keys, settings)
            z, p = batch.z, batch.p_value
        row = {
            "mesh": name,
            "target": label,
            "n": int(len(z)),
            "mean": float(z.mean()),
            "sd": float(z.std()),
            "max_z": float(z.max()),
            **{f"p<={a:g}": int(np.sum(p <= a)) for a in (1e-2, 1e-3, 1e-4, 1e-6)},
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def timing(name, mesh, settings, bound, repeats: int) -> dict:
    marked = embed_surface(refine_for_surface(mesh, bound), 30000, settings)
    plain = embed_surface(mesh, 30000, settings)
    functions = {
        "surface_refined": lambda: detect_surface(marked, 30000, settings),
        "surface_plain": lambda: detect_surface(plain, 30000, settings),
        "mm_detect_refined": lambda: mm.detect(marked, 30000),
        "mm_detect": lambda: mm.detect(plain, 30000),
    }
    out = {"mesh": name, **timed_rounds(functions, repeats)}
    print(json.dumps(out), flush=True)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "part",
        nargs="?",
        default="all",
        choices=("diagnose", "sweep", "attacks", "null", "timing", "all"),
    )
    parser.add_argument("--meshes", nargs="+", default=["dilo"])
    parser.add_argument("--keys", type=int, default=5)
    parser.add_argument("--max-edge-deg", type=float, default=DEFAULT_MAX_EDGE_DEG)
    parser.add_argument("--bounds", type=float, nargs="+", default=[0, 8, 6, 5, 4, 3, 2])
    parser.add_argument("--attacks", nargs="+", default=list(ATTACKS))
    parser.add_argument(
        "--variants",
        nargs="+",
        default=["plain", "refined"],
        choices=("plain", "refined", "pair-refined"),
        help="pair-refined: choose_pair on the refined mesh, read by detect_either",
    )
    parser.add_argument("--wrong", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--amplitude", type=float, default=None, help="SurfaceCells.amplitude (2.2e-4)"
    )
    parser.add_argument(
        "--evidence-cap", type=float, default=None, help="SurfaceCells.evidence_cap (None)"
    )
    parser.add_argument(
        "--caps", type=float, nargs="*", default=[], help="also read with these evidence caps"
    )
    parser.add_argument("--tag", default="s12")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--smoke", action="store_true", help="spot, tiny, seconds")
    args = parser.parse_args(argv)
    settings = SurfaceCells(evidence_cap=args.evidence_cap)
    if args.amplitude is not None:
        settings = dataclasses.replace(settings, amplitude=args.amplitude)
    if args.smoke:
        args.part, args.meshes, args.keys, args.wrong, args.repeats = "all", ["spot"], 1, 50, 1
        args.bounds, args.attacks = [0, 4], list(SMOKE_ATTACKS)
    parts = (
        ("diagnose", "sweep", "attacks", "null", "timing") if args.part == "all" else (args.part,)
    )
    keys = [30000 + k for k in range(args.keys)]
    doc = {"settings": {k: v for k, v in vars(args).items() if k != "out"}}
    doc["settings"]["out"] = None
    for part in parts:
        doc[part] = []
        for name in args.meshes:
            mesh = load(name)
            if part == "diagnose":
                doc[part].append(diagnose(name, mesh, settings))
            elif part == "sweep":
                doc[part] += sweep(name, mesh, settings, args.bounds, min(args.wrong, 200))
            elif part == "attacks":
                doc[part] += attacks(
                    name,
                    mesh,
                    settings,
                    keys,
                    args.max_edge_deg,
                    args.attacks,
                    args.variants,
                    args.caps,
                )
            elif part == "null":
                pair = "pair-refined" in args.variants
                doc[part] += null(name, mesh, settings, args.max_edge_deg, args.wrong, pair)
            else:
                doc[part].append(timing(name, mesh, settings, args.max_edge_deg, args.repeats))
    tag = "smoke" if args.smoke else f"{args.part}-{args.tag}"
    out = args.out or RESULTS / f"dilo_surface_study-{tag}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1, default=str))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
