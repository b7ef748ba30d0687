"""Issue 22, session 13: can a local mark join the default pair within MRMS 0.02 %?

Parts:

* ``mark``: for each mesh and key, three embeddings of the same key: the default pair
  (``pair_embed.choose_pair``: interval mark at the ladder's reach, surface mark), the triple
  (``triple_embed.choose_triple``: interval, local and surface marks on one ladder) and the
  local pair (``parts=LOCAL_PAIR_PARTS``: local and surface marks, no interval mark). Each
  is attacked (crops of 10/30/50 %, 50 % quadric simplification, 0.1 % noise, 10 smoothing
  steps, 8-bit quantisation, isotropic re-meshing at 1x and 2x the mean edge) and tested
  with its own detector: the pair by ``combined.detect_either`` (w = 1/2, today's
  ``mm.detect``), the other two by ``triple.detect_triple``. Rows hold each part's p and z,
  the combined p, the MRMS and the ladder's rung.
* ``oracle``: where a crop's local z goes (local pair, one factor). For each crop, the local
  z of the cropped mesh; with the uncropped mesh's rho; with the uncropped mesh's units
  (nearest vertex) and the cropped residual; with both uncropped, over the kept vertices.
  Also the share of kept vertices whose coordinate is unchanged (1e-4 rad) and the median
  edge's ratio (rho = 16 median edges moves with it).
* ``null``: wrong keys 10^7 + i through ``triple.detect_triple_many`` on the unmarked mesh
  and on the triple-marked one (key 7), each whole and cropped 30 % (x low): the rate of
  p <= 1e-2, 1e-3, 1e-4.

Usage: ``python benchmarks/local_triple_study.py --meshes stanford-bunny.obj --keys 7,8``;
``--smoke`` runs the bundled spot with one key, two attacks and 20 wrong keys.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers.combined import detect_either  # noqa: E402
from meshmark_jax.carriers.local_units import LocalUnits  # noqa: E402
from meshmark_jax.carriers.pair_embed import choose_pair  # noqa: E402
from meshmark_jax.carriers.triple import (  # noqa: E402
    LOCAL_PAIR_PARTS,
    TRIPLE_PARTS,
    detect_triple,
    detect_triple_many,
)
from meshmark_jax.carriers.triple_embed import choose_triple  # noqa: E402

MESHES = ROOT.parent / "shared" / "meshes"
OUT = ROOT / "benchmarks" / "results" / "local_triple_study.json"
LEVELS = (1e-2, 1e-3, 1e-4)


def load(name: str) -> mm.Mesh:
    """A shared mesh by file name; ``spot.obj`` is the bundled one, ``spot-loop`` that mesh
    after one Loop subdivision."""
    if name == "spot.obj":
        return mm.load_mesh(mm.bundled_mesh_path())
    if name == "spot-loop":
        return attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")
    return mm.load_mesh(MESHES / name)


def _crop(fraction, axis, side):
    return lambda m: attacks.crop(m, fraction, axis=axis, side=side)


ATTACKS = {
    "none": lambda m: m,
    "crop10-x-low": _crop(0.1, 0, "low"),
    "crop10-y-high": _crop(0.1, 1, "high"),
    "crop30-x-low": _crop(0.3, 0, "low"),
    "crop30-y-low": _crop(0.3, 1, "low"),
    "crop30-z-high": _crop(0.3, 2, "high"),
    "crop50-x-low": _crop(0.5, 0, "low"),
    "crop50-z-high": _crop(0.5, 2, "high"),
    "simplify50": lambda m: attacks.simplify(m, 0.5),
    "noise0.1": lambda m: attacks.noise(m, 0.1),
    "smooth10": lambda m: attacks.smooth(m, 10),
    "quant8": lambda m: attacks.quantize(m, 8),
    "remesh1x": lambda m: attacks.remesh_isotropic(m, 1.0),
    "remesh2x": lambda m: attacks.remesh_isotropic(m, 2.0),
    "rescan": lambda m: attacks.rescan(m),
    "sdf256": lambda m: attacks.sdf_extract(m, 256),
}
#: the default attack list (re-scan and SDF by name: they take a minute each)
DEFAULT_ATTACKS = [name for name in ATTACKS if name not in ("rescan", "sdf256")]


def local_settings(args) -> LocalUnits:
    factors = tuple(float(g) for g in args.factors.split(","))
    return LocalUnits(depth=args.depth, interleave=args.interleave, search_factors=factors)


def surface_settings(args):
    """``SurfaceCells`` with ``--surface-amplitude`` (None: the default's)."""
    if args.surface_amplitude is None:
        return None
    from meshmark_jax.carriers.surface_cells import SurfaceCells

    return SurfaceCells(amplitude=args.surface_amplitude)


def embeddings(mesh, key, local, configs, surface=None):
    """``{config: (marked, info)}`` for the configs asked for (``surface``: the surface
    carrier's settings of the triple and the local pair; the pair keeps the default's)."""
    out = {}
    for config in configs:
        t0 = time.perf_counter()
        if config == "pair":
            chosen = choose_pair(mesh, key, min_surface_z=None)
            info = {"mrms_pct": chosen.mrms_pct, "reach_intervals": chosen.reach}
        else:
            parts = TRIPLE_PARTS if config == "triple" else LOCAL_PAIR_PARTS
            chosen = choose_triple(mesh, key, local, surface, parts=parts)
            info = {
                "mrms_pct": chosen.mrms_pct,
                "reach_intervals": chosen.reach_intervals,
                "reach_local": chosen.reach_local,
                "rung": chosen.rung,
                "fits": chosen.fits,
            }
        info["embed_s"] = time.perf_counter() - t0
        print(f"  key {key} {config}: {info}", flush=True)
        out[config] = (chosen.mesh, info)
    return out


def detect_row(config, attacked, key, local, surface=None):
    if config == "pair":
        got = detect_either(attacked, key)
        return {
            "parts": ["intervals", "surface"],
            "p": got.p_value,
            "p_parts": [got.intervals.p_value, got.surface.p_value],
            "z_parts": [got.intervals.z, got.surface.z],
        }
    parts = TRIPLE_PARTS if config == "triple" else LOCAL_PAIR_PARTS
    got = detect_triple(attacked, key, local=local, settings=surface, parts=parts)
    return {
        "parts": list(parts),
        "p": got.p_value,
        "p_parts": [float(p) for p in got.p_parts],
        "z_parts": [float(z) for z in got.z_parts],
    }


def part_mark(mesh_name, mesh, keys, local, configs, names, save, surface=None):
    rows = []
    for key in keys:
        marked = embeddings(mesh, key, local, configs, surface)
        for name in names:
            for config, (m, info) in marked.items():
                attacked = ATTACKS[name](m)
                t0 = time.perf_counter()
                row = detect_row(config, attacked, key, local, surface)
                row.update(info, mesh=mesh_name, key=key, attack=name, config=config)
                row["detect_s"] = time.perf_counter() - t0
                rows.append(_plain(row))
                pairs = zip(row["parts"], row["z_parts"], strict=True)
                zs = " ".join(f"{p[0]}={z:.2f}" for p, z in pairs)
                print(f"  key {key} {name} {config}: p {row['p']:.2e} {zs}", flush=True)
                save(rows)
    return rows


def part_null(mesh_name, mesh, n_keys, local, configs, save, chunk, surface=None):
    rows = []
    keys = [10**7 + i for i in range(n_keys)]
    for config in [c for c in configs if c != "pair"]:
        parts = TRIPLE_PARTS if config == "triple" else LOCAL_PAIR_PARTS
        marked = choose_triple(mesh, 7, local, surface, parts=parts).mesh  # 7: never tested
        suspects = {
            "unmarked": mesh,
            "unmarked-crop30": attacks.crop(mesh, 0.3, axis=0, side="low"),
            "marked": marked,
            "marked-crop30": attacks.crop(marked, 0.3, axis=0, side="low"),
        }
        for suspect, m in suspects.items():
            t0 = time.perf_counter()
            got = detect_triple_many(
                m, keys, local=local, settings=surface, parts=parts, chunk=chunk
            )
            p = np.asarray(got.p_value)
            row = {
                "mesh": mesh_name,
                "config": config,
                "suspect": suspect,
                "trials": len(keys),
                "rates": {str(a): float(np.mean(p <= a)) for a in LEVELS},
                "part_rates": {
                    name: {str(a): float(np.mean(got.p_parts[:, i] <= a)) for a in LEVELS}
                    for i, name in enumerate(parts)
                },
                "max_z_parts": [float(v) for v in np.max(got.z_parts, axis=0)],
                "local_pair_rates": _local_pair_rates(got) if config == "triple" else None,
                "seconds": time.perf_counter() - t0,
            }
            rows.append(row)
            print(f"  null {config} {suspect}: {row['rates']} max z {row['max_z_parts']}")
            save(rows)
    return rows


def _oracle_samples(mesh, settings, rho=None):
    """The local detector's samples (theta, d, valid), as ``local.local_evidence`` builds
    them for ``depth`` > 0 and one factor, at ``rho`` (the mesh's own if None)."""
    from meshmark_jax.carriers.local import (
        _centred,
        _coordinate_and_centres,
        _rim,
        _samples,
        _smoother,
    )
    from meshmark_jax.carriers.local_units import descriptor_radius, local_params
    from meshmark_jax.core.analysis import analyse, connectivity, neighbourhood_operator

    lp = local_params(settings)
    conn = connectivity(mesh, lp)
    an = analyse(mesh, lp, conn, pad=True)
    rho = descriptor_radius(mesh, settings) if rho is None else rho
    theta, centres = _coordinate_and_centres(mesh, settings, rho)
    op = neighbourhood_operator(mesh, lp, conn)
    an = _centred(an, np.asarray(mesh.vertices, np.float64), op, centres)
    got = _samples(an, theta, _smoother(mesh, settings, rho), _rim(mesh, settings, rho))
    return [np.array(a) for a in got]


def _oracle_z(samples, key, settings) -> float:
    import jax.numpy as jnp

    from meshmark_jax.carriers.local import _intervals
    from meshmark_jax.carriers.local_units import local_params
    from meshmark_jax.core.statistics import Thresholds
    from meshmark_jax.detection.batched import detect_sorted, sorted_mesh

    lp = local_params(settings)
    sm = sorted_mesh(*[jnp.asarray(a) for a in samples])
    out = detect_sorted(sm, _intervals([key], lp), Thresholds.of(lp), params=lp)
    return float(np.asarray(out.z)[0])


def part_oracle(mesh_name, mesh, keys, local, names, save):
    from scipy.spatial import cKDTree

    from meshmark_jax.carriers.local_units import descriptor_radius, median_edge_length

    rows = []
    for key in keys:
        marked = choose_triple(mesh, key, local, parts=LOCAL_PAIR_PARTS).mesh
        full = _oracle_samples(marked, local)
        rho = descriptor_radius(marked, local)
        for name in names:
            cut = ATTACKS[name](marked)
            n = cut.n_vertices
            _, idx = cKDTree(np.asarray(marked.vertices)).query(np.asarray(cut.vertices))
            own, fixed = _oracle_samples(cut, local), _oracle_samples(cut, local, rho)
            units, both = [a.copy() for a in own], [a.copy() for a in own]
            units[0][:n] = full[0][idx]
            both[0][:n], both[1][:n] = full[0][idx], full[1][idx]
            row = {
                "mesh": mesh_name,
                "key": key,
                "attack": name,
                "z_unattacked": _oracle_z(full, key, local),
                "z_cropped": _oracle_z(own, key, local),
                "z_uncropped_rho": _oracle_z(fixed, key, local),
                "z_uncropped_units": _oracle_z(units, key, local),
                "z_both_uncropped": _oracle_z(both, key, local),
                "units_kept": float(np.mean(np.abs(own[0][:n] - full[0][idx]) < 1e-4)),
                "edge_ratio": median_edge_length(cut) / median_edge_length(marked),
            }
            rows.append(row)
            print(f"  oracle key {key} {name}: {row}", flush=True)
            save(rows)
    return rows


def _local_pair_rates(got):
    """The local pair's rates read off the triple's parts: min(1, 2 min(p_L, p_S)) (the same
    wrong keys on the same suspect)."""
    p = np.minimum(1.0, 2.0 * np.min(got.p_parts[:, 1:], axis=1))
    return {str(a): float(np.mean(p <= a)) for a in LEVELS}


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def summarize(paths) -> str:
    """Markdown rows: mesh, attack, then for each config the count detected at 1e-6 (and at
    1e-3) over the keys, and the median z of each part."""
    rows = [r for path in paths for r in json.loads(Path(path).read_text())["mark"]]
    configs = list(dict.fromkeys(r["config"] for r in rows))
    lines = []
    for mesh in dict.fromkeys(r["mesh"] for r in rows):
        for attack in dict.fromkeys(r["attack"] for r in rows if r["mesh"] == mesh):
            cells = []
            for config in configs:
                got = [
                    r
                    for r in rows
                    if (r["mesh"], r["attack"], r["config"]) == (mesh, attack, config)
                ]
                if not got:
                    cells.append("-")
                    continue
                hits = sum(r["p"] <= 1e-6 for r in got), sum(r["p"] <= 1e-3 for r in got)
                z = np.median([r["z_parts"] for r in got], axis=0)
                zs = " / ".join(f"{v:.2f}" for v in z)
                cells.append(f"{hits[0]}/{len(got)} ({hits[1]}), z {zs}")
            lines.append(f"| {mesh.split('.')[0]} | {attack} | " + " | ".join(cells) + " |")
    mrms = {}
    for r in rows:
        if r["attack"] == "none":
            mrms.setdefault((r["mesh"].split(".")[0], r["config"]), []).append(r["mrms_pct"])
    for (mesh, config), values in mrms.items():
        lines.append(f"MRMS {mesh} {config}: {min(values):.4f}-{max(values):.4f} %")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj")
    ap.add_argument("--keys", default="7", help="comma-separated keys")
    ap.add_argument("--parts", default="mark", help="mark, null, oracle (comma-separated)")
    ap.add_argument("--configs", default="pair,triple,local-pair")
    ap.add_argument("--attacks", default=",".join(DEFAULT_ATTACKS), help="comma-separated names")
    ap.add_argument("--depth", type=float, default=8.0, help="LocalUnits.depth (session 10)")
    ap.add_argument("--interleave", type=int, default=0, help="LocalUnits.interleave")
    ap.add_argument(
        "--factors", default="1", help="LocalUnits.search_factors, comma-separated, 1 first"
    )
    ap.add_argument(
        "--surface-amplitude",
        type=float,
        default=None,
        help="SurfaceCells.amplitude of the triple and the local pair (default 2.2e-4)",
    )
    ap.add_argument("--null-keys", type=int, default=2500)
    ap.add_argument("--chunk", type=int, default=500)
    ap.add_argument("--smoke", action="store_true", help="spot, one key, two attacks, 20 nulls")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--summarize", nargs="+", help="print the tables of these results files")
    args = ap.parse_args(argv)
    if args.summarize:
        print(summarize(args.summarize))
        return 0
    if args.smoke:
        args.meshes, args.keys, args.attacks = "spot.obj", "7", "none,crop10-x-low"
        args.null_keys, args.parts, args.chunk = 20, "mark,null", 10
    local = local_settings(args)
    configs = args.configs.split(",")
    result = {"args": vars(args), "mark": [], "null": [], "oracle": []}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save(section):
        def write(rows):
            result[section] = done[section] + rows
            out.write_text(json.dumps(result, indent=1))

        return write

    done = {"mark": [], "null": [], "oracle": []}
    for name in args.meshes.split(","):
        mesh = load(name)
        print(f"{name}: {mesh.n_vertices} vertices", flush=True)
        if "mark" in args.parts:
            keys = [int(k) for k in args.keys.split(",")]
            names = args.attacks.split(",")
            done["mark"] += part_mark(
                name, mesh, keys, local, configs, names, save("mark"), surface_settings(args)
            )
        if "oracle" in args.parts:
            keys = [int(k) for k in args.keys.split(",")]
            names = args.attacks.split(",")
            done["oracle"] += part_oracle(name, mesh, keys, local, names, save("oracle"))
        if "null" in args.parts:
            done["null"] += part_null(
                name,
                mesh,
                args.null_keys,
                local,
                configs,
                save("null"),
                args.chunk,
                surface_settings(args),
            )
    out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
