"""Issue 20, first part: does the mark survive the same surface sampled anew?

Three parts, each writing ``benchmarks/results/resampling_study-PART[-TAG].json``:

* ``table``: embed (``mm.embed``, rule or optimized), then ``mm.detect`` z (default search)
  after isotropic re-meshing at the mean edge length and twice it, a re-scan (2N samples,
  screened Poisson depth 9), signed-distance extraction at 256^3 and 128^3, 50 % quadric
  simplification; wrong-key z as a null; MRMS of the embedding; the time of each attack.
* ``invariance``: one marked surface, five re-samplings at different densities (isotropic
  re-meshing at 0.7-2.8 times the mean edge length; SDF extraction at 64-256 cells): the
  spread of z. Run for several settings (``--configs``).
* ``diagnose``: where z goes. For each re-sampling, z of the re-sampled marked surface
  computed five ways (a NumPy prototype of the detector, not the library's):

  - ``nn``: every new vertex takes theta and d_r of its nearest marked vertex (only the
    vertex density changes);
  - ``bary``: d_r of the marked mesh interpolated at each new vertex's closest surface
    point, theta of the new vertex in the marked mesh's frame (the d_r field, re-sampled);
  - ``frame_fixed``: d_r recomputed with H on the new mesh, theta in the marked mesh's frame;
  - ``actual``: the detector's own frame (equals ``mm.detect(search="off")``);
  - ``area``: as ``actual`` with each vertex weighted by its area share in the counts.

  With the per-interval decomposition z = sqrt(M) * mean_j(-w_j h_j) / rms_j(h_j),
  h_j = (p_r,j - p_l,j) / 2: the signal mean(-w h), the spread rms(h) and M. Then the
  levers (operator H and its radius, interval width, area weights), each embedded with its
  own settings and measured unattacked, after the re-samplings and after 50 % quadric
  simplification.

Run: ``nice -n 10 python benchmarks/resampling_study.py table --meshes bunny horse``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks as A
from meshmark_jax.core.keys import Key, labelled_intervals
from meshmark_jax.core.mesh import vertex_areas
from meshmark_jax.core.operator import build_neighbourhood, residual
from meshmark_jax.embedding.attack_maps import correspondence
from meshmark_jax.metrics.report import distortion_report

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"
RESULTS = ROOT / "benchmarks" / "results"
MESHES = {
    "bunny": "stanford-bunny.obj",
    "horse": "horse.ply",
    "igea": "igea.ply",
    "dilo": "dilo.off",
    "fish": "fish.off",
}
KEY = "issue-20 resampling study"
WRONG_KEYS = [f"issue-20 wrong key {i}" for i in range(4)]

#: Lever settings of the diagnosis: name -> Params changes.
CONFIGS = {
    "default": {},
    "area": {"operator": "area"},
    "ball-0.01": {"operator": "ball", "radius": 0.01},
    "ball-0.02": {"operator": "ball", "radius": 0.02},
    "ball-0.04": {"operator": "ball", "radius": 0.04},
    "t1.4": {"t_deg": 1.4, "eps_deg": 0.7},
    "t2.8": {"t_deg": 2.8, "eps_deg": 1.4},
    "ball-0.02-t1.4": {"operator": "ball", "radius": 0.02, "t_deg": 1.4, "eps_deg": 0.7},
}


def resamplings(sdf: tuple[int, ...] = (256, 128)) -> list[tuple[str, object]]:
    """The re-sampling attacks of the study, as ``(name, Mesh -> Mesh)``."""
    out = [
        ("remesh-1x", lambda m: A.remesh_isotropic(m, 1.0)),
        ("remesh-2x", lambda m: A.remesh_isotropic(m, 2.0)),
        ("rescan-2N-d9", lambda m: A.rescan(m, depth=9)),
    ]
    out += [(f"sdf-{r}", lambda m, r=r: A.sdf_extract(m, r)) for r in sdf]
    return out


def timed(fn, *args):
    start = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - start


# ------------------------------------------------------------------------------------------
# A NumPy prototype of the detector (weights, a given frame)


def theta_in_frame(vertices: np.ndarray, frame) -> np.ndarray:
    """Polar angles of ``vertices`` about a frame given in the mesh's units."""
    p = np.asarray(vertices, np.float64) - np.asarray(frame.center, np.float64)
    r = np.linalg.norm(p, axis=1)
    cos = p @ np.asarray(frame.axis, np.float64) / np.maximum(r, 1e-300)
    return np.arccos(np.clip(cos, -1.0, 1.0)), r


def residual_on(mesh, r: np.ndarray, params) -> tuple[np.ndarray, np.ndarray]:
    """d_r = r - H r with the operator of ``params`` built on ``mesh`` (normalised units)."""
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    norm = mm.Mesh(np.asarray(mesh.vertices) / extent, mesh.faces)
    op = build_neighbourhood(norm, params.operator, params.radius)
    d = np.asarray(residual(op, np.asarray(r / extent, np.float32)), np.float64)
    return d, np.asarray(op.valid)


def interval_terms(theta, d, valid, intervals, params, weights=None) -> dict:
    """Per usable interval h_j = (p_r - p_l) / 2 and -w_j h_j, and z (score.py's formula)."""
    starts, ends, labels = (np.asarray(x) for x in intervals)
    m = len(starts)
    j = np.searchsorted(starts, theta, side="right") - 1
    jc = np.clip(j, 0, m - 1)
    idx = np.where((j >= 0) & (theta < ends[jc]) & valid, jc, m)
    w = np.ones_like(d) if weights is None else np.asarray(weights, np.float64)

    def seg(x):
        return np.bincount(idx, weights=x, minlength=m + 1)[:m]

    neg, pos = d < 0, d > 0
    count, n_neg, n_pos = seg(np.ones_like(d)), seg(neg * 1.0), seg(pos * 1.0)
    # weighted eqs 6-7: the weighted mean square of one side, with the count's n/(n-1)
    wn, wp = seg(w * neg), seg(w * pos)
    sig_l = np.sqrt(
        seg(w * neg * d * d) / np.maximum(wn, 1e-300) * n_neg / np.maximum(n_neg - 1, 1)
    )
    sig_r = np.sqrt(
        seg(w * pos * d * d) / np.maximum(wp, 1e-300) * n_pos / np.maximum(n_pos - 1, 1)
    )
    sl, sr = np.append(sig_l, 0)[idx], np.append(sig_r, 0)[idx]
    wall = np.maximum(seg(w), 1e-300)
    p_r = seg(w * (d > params.b * sl)) / wall
    p_l = seg(w * (d < -params.b * sr)) / wall
    use = (labels != 0) & (count >= params.min_vertices) & (n_neg >= 2) & (n_pos >= 2)
    h = 0.5 * (p_r - p_l)[use]
    signal = -labels[use] * h
    z = float(signal.sum() / math.sqrt(max(float((h * h).sum()), 1e-300)))
    return {
        "z": z,
        "M": int(use.sum()),
        "signal": float(signal.mean()),
        "rms_h": float(np.sqrt((h * h).mean())),
        "_signal_j": signal,
        "_use": use,
    }


def area_weights(mesh) -> np.ndarray:
    a = vertex_areas(mesh)
    return a / a.mean()


def public(terms: dict) -> dict:
    return {k: v for k, v in terms.items() if not k.startswith("_")}


def decompose(marked, attacked, params, intervals) -> dict:
    """z of the re-sampled marked surface in the five ways of the module docstring."""
    frame_w = mm.canonical_frame(marked, params)
    frame_a = mm.canonical_frame(attacked, params)
    theta_w, r_w = theta_in_frame(marked.vertices, frame_w)
    d_w, valid_w = residual_on(marked, r_w, params)
    base = interval_terms(theta_w, d_w, valid_w, intervals, params)
    theta_af, r_af = theta_in_frame(attacked.vertices, frame_w)
    from scipy.spatial import cKDTree

    near = cKDTree(marked.vertices).query(attacked.vertices)[1]
    out = {
        "marked": base,
        "nn": interval_terms(theta_w[near], d_w[near], valid_w[near], intervals, params),
    }
    tri, bary, _ = correspondence(attacked.vertices, marked)
    d_bary = np.sum(bary * d_w[marked.faces[tri]], axis=1)
    out["bary"] = interval_terms(theta_af, d_bary, np.ones(len(d_bary), bool), intervals, params)
    d_af, valid_a = residual_on(attacked, r_af, params)
    out["frame_fixed"] = interval_terms(theta_af, d_af, valid_a, intervals, params)
    theta_a, r_a = theta_in_frame(attacked.vertices, frame_a)
    d_a, valid_a = residual_on(attacked, r_a, params)
    out["actual"] = interval_terms(theta_a, d_a, valid_a, intervals, params)
    out["area"] = interval_terms(theta_a, d_a, valid_a, intervals, params, area_weights(attacked))
    axis_w, axis_a = np.asarray(frame_w.axis), np.asarray(frame_a.axis)
    tilt = math.degrees(math.acos(min(1.0, abs(float(axis_w @ axis_a)))))
    result = {name: public(t) for name, t in out.items()}
    both = base["_use"] & out["actual"]["_use"]
    sig_w = np.zeros(len(both))
    sig_w[base["_use"]] = base["_signal_j"]
    sig_a = np.zeros(len(both))
    sig_a[out["actual"]["_use"]] = out["actual"]["_signal_j"]
    corr = float(np.corrcoef(sig_w[both], sig_a[both])[0, 1]) if both.sum() > 2 else None
    result["frame"] = {
        "axis_tilt_deg": tilt,
        "per_interval_signal_corr": corr,
        "n_vertices": attacked.n_vertices,
    }
    return result


# ------------------------------------------------------------------------------------------
# The parts


def load(name: str):
    return mm.load_mesh(SHARED / MESHES[name])


def embed_timed(mesh, params, method: str) -> tuple[object, dict]:
    marked, seconds = timed(lambda: mm.embed(mesh, KEY, params, method=method, check=False))
    report = distortion_report(mesh, marked)
    return marked, {
        "method": method,
        "embed_s": round(seconds, 1),
        "mrms_pct": report["mrms_pct"],
        "hausdorff_pct": report["hausdorff_pct"],
    }


def detect_row(mesh, params, wrong: bool = True) -> dict:
    det = mm.detect(mesh, KEY, params)
    row = {"z": det.z, "M": det.n_intervals, "frame": det.frame, "n_vertices": mesh.n_vertices}
    if wrong:
        zs = [mm.detect(mesh, k, params).z for k in WRONG_KEYS]
        row["wrong_z_max"], row["wrong_z"] = max(zs), zs
    return row


def part_table(names, methods, sdf) -> list[dict]:
    rows = []
    params = mm.Params()
    for name in names:
        mesh = load(name)
        for method in methods:
            marked, row = embed_timed(mesh, params, method)
            row.update(mesh=name, n_vertices=mesh.n_vertices, unattacked=detect_row(marked, params))
            row["unmarked_true_key_z"] = mm.detect(mesh, KEY, params).z
            attacks = resamplings(sdf) + [("simplify-50", lambda m: A.simplify(m, 0.5))]
            for attack, fn in attacks:
                out, seconds = timed(fn, marked)
                row[attack] = {**detect_row(out, params), "attack_s": round(seconds, 1)}
                print(
                    name,
                    method,
                    attack,
                    f"z={row[attack]['z']:.2f}",
                    f"wrong max {row[attack]['wrong_z_max']:.2f}",
                    f"{seconds:.1f}s",
                    flush=True,
                )
            rows.append(row)
    return rows


def part_invariance(names, configs) -> list[dict]:
    rows = []
    for name in names:
        mesh = load(name)
        for config in configs:
            params = mm.Params().replace(**CONFIGS[config])
            marked, row = embed_timed(mesh, params, "rule")
            row.update(mesh=name, config=config, unattacked=detect_row(marked, params, False))
            weights = area_weights(marked)
            for family, levels in (
                ("remesh", (0.7, 1.0, 1.4, 2.0, 2.8)),
                ("sdf", (64, 96, 128, 192, 256)),
            ):
                zs, za, counts = [], [], []
                for level in levels:
                    out = (
                        A.remesh_isotropic(marked, level)
                        if family == "remesh"
                        else A.sdf_extract(marked, level)
                    )
                    zs.append(mm.detect(out, KEY, params).z)
                    ana = mm.analyse(out, params)
                    iv = labelled_intervals(Key.from_secret(KEY), params)
                    za.append(
                        interval_terms(
                            np.asarray(ana.theta),
                            np.asarray(ana.d),
                            np.asarray(ana.valid),
                            iv,
                            params,
                            area_weights(out),
                        )["z"]
                    )
                    counts.append(out.n_vertices)
                row[family] = {
                    "levels": list(levels),
                    "n_vertices": counts,
                    "z": zs,
                    "z_area": za,
                    "spread": max(zs) - min(zs),
                    "sd": float(np.std(zs)),
                    "mean": float(np.mean(zs)),
                }
                print(name, config, family, [round(z, 2) for z in zs], flush=True)
            del weights
            rows.append(row)
    return rows


def part_diagnose(names, configs, sdf) -> list[dict]:
    rows = []
    for name in names:
        mesh = load(name)
        for config in configs:
            params = mm.Params().replace(**CONFIGS[config])
            intervals = labelled_intervals(Key.from_secret(KEY), params)
            marked, row = embed_timed(mesh, params, "rule")
            row.update(mesh=name, config=config, unattacked=detect_row(marked, params))
            ana = mm.analyse(marked, params)
            row["unattacked"]["z_area"] = interval_terms(
                np.asarray(ana.theta),
                np.asarray(ana.d),
                np.asarray(ana.valid),
                intervals,
                params,
                area_weights(marked),
            )["z"]
            attacks = resamplings(sdf) + [("simplify-50", lambda m: A.simplify(m, 0.5))]
            for attack, fn in attacks:
                out, seconds = timed(fn, marked)
                parts = decompose(marked, out, params, intervals)
                parts["detect_z"] = mm.detect(out, KEY, params).z
                parts["detect_off_z"] = mm.detect(out, KEY, params, search="off").z
                parts["attack_s"] = round(seconds, 1)
                row[attack] = parts
                print(
                    name,
                    config,
                    attack,
                    {
                        k: round(v["z"], 2)
                        for k, v in parts.items()
                        if isinstance(v, dict) and "z" in v
                    },
                    flush=True,
                )
            rows.append(row)
    return rows


ATTACK_COLUMNS = ("remesh-1x", "remesh-2x", "rescan-2N-d9", "sdf-256", "sdf-128", "simplify-50")
WAYS = ("nn", "bary", "frame_fixed", "actual", "area")


def _fmt(x, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def report(paths) -> str:
    """Markdown tables of result files (``table``, ``diagnose`` and ``invariance`` parts)."""
    lines = []
    for path in paths:
        doc = json.loads(Path(path).read_text())
        rows, part = doc["rows"], doc["part"]
        lines += [f"### {Path(path).name}", ""]
        if part == "table":
            cols = [c for c in ATTACK_COLUMNS if c in rows[0]]
            lines.append(
                "| mesh | N | embedding | MRMS % | z | " + " | ".join(cols) + " | wrong-key z max |"
            )
            lines.append("|---" * (6 + len(cols)) + "|")
            for r in rows:
                wrong = max([r["unattacked"]["wrong_z_max"]] + [r[c]["wrong_z_max"] for c in cols])
                lines.append(
                    f"| {r['mesh']} | {r['n_vertices']} | {r['method']} | "
                    f"{r['mrms_pct']:.4f} | {r['unattacked']['z']:.1f} | "
                    + " | ".join(f"{r[c]['z']:.1f}" for c in cols)
                    + f" | {wrong:.1f} |"
                )
            lines.append("")
            lines.append(
                "attack time (s) and vertex count: "
                + "; ".join(
                    f"{r['mesh']} "
                    + ", ".join(f"{c} {r[c]['attack_s']} s / {r[c]['n_vertices']}" for c in cols)
                    for r in rows
                )
            )
        elif part == "diagnose":
            cols = [c for c in ATTACK_COLUMNS if c in rows[0]]
            lines.append(
                "| mesh | config | MRMS % | z (area) | "
                + " | ".join(f"{c}: detect / " + " / ".join(WAYS) for c in cols)
                + " |"
            )
            lines.append("|---" * (4 + len(cols)) + "|")
            for r in rows:
                cells = [
                    f"{r[c]['detect_z']:.1f} / " + " / ".join(f"{r[c][w]['z']:.1f}" for w in WAYS)
                    for c in cols
                ]
                lines.append(
                    f"| {r['mesh']} | {r['config']} | {r['mrms_pct']:.4f} | "
                    f"{r['unattacked']['z']:.1f} ({r['unattacked']['z_area']:.1f}) | "
                    + " | ".join(cells)
                    + " |"
                )
            lines += ["", "signal mean(-w h) / rms(h) / M, marked -> actual:", ""]
            for r in rows:
                m = r[cols[0]]["marked"]
                lines.append(
                    f"- {r['mesh']} {r['config']}: marked {m['signal']:.3f} / "
                    f"{m['rms_h']:.3f} / {m['M']}; "
                    + "; ".join(
                        f"{c} {r[c]['actual']['signal']:.3f} / "
                        f"{r[c]['actual']['rms_h']:.3f}"
                        f" / {r[c]['actual']['M']} (bary {r[c]['bary']['signal']:.3f},"
                        f" tilt {r[c]['frame']['axis_tilt_deg']:.3f} deg)"
                        for c in cols
                    )
                )
        else:
            lines.append(
                "| mesh | config | MRMS % | z | family | levels | vertices | z | "
                "z (area) | spread | sd |"
            )
            lines.append("|---" * 11 + "|")
            for r in rows:
                for fam in ("remesh", "sdf"):
                    f = r[fam]
                    lines.append(
                        f"| {r['mesh']} | {r['config']} | {r['mrms_pct']:.4f} | "
                        f"{r['unattacked']['z']:.1f} | {fam} | {f['levels']} | {f['n_vertices']} | "
                        + ", ".join(_fmt(z) for z in f["z"])
                        + " | "
                        + ", ".join(_fmt(z) for z in f["z_area"])
                        + f" | {f['spread']:.1f} | {f['sd']:.2f} |"
                    )
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", choices=("table", "invariance", "diagnose", "report"))
    parser.add_argument("files", nargs="*", help="report: the result files to render")
    parser.add_argument("--meshes", nargs="+", default=["bunny"], choices=sorted(MESHES))
    parser.add_argument("--methods", nargs="+", default=["rule"], choices=("rule", "optimized"))
    parser.add_argument("--configs", nargs="+", default=["default"], choices=sorted(CONFIGS))
    parser.add_argument("--sdf", nargs="*", type=int, default=[256, 128])
    parser.add_argument("--tag", default="")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    if args.part == "report":
        print(report(args.files))
        return
    if args.part == "table":
        rows = part_table(args.meshes, args.methods, tuple(args.sdf))
    elif args.part == "invariance":
        rows = part_invariance(args.meshes, args.configs)
    else:
        rows = part_diagnose(args.meshes, args.configs, tuple(args.sdf))
    RESULTS.mkdir(parents=True, exist_ok=True)
    tag = f"-{args.tag}" if args.tag else ""
    path = RESULTS / f"resampling_study-{args.part}{tag}.json"
    doc = {
        "part": args.part,
        "args": vars(args),
        "key": KEY,
        "wrong_keys": WRONG_KEYS,
        "seconds": round(time.perf_counter() - start, 1),
        "rows": rows,
    }
    path.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    print("wrote", path)


if __name__ == "__main__":
    main()
