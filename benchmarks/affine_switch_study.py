"""Can the affine frame become the default? Session 10's measurements (issue 21).

    python benchmarks/affine_switch_study.py --part size|gap|levers|either|many|manytime|readme|why
        [--meshes fish.off,spot.obj] [--keys 1,2,3] [--null-keys 10000] [--smoke]

The candidate default is ``Params(frame="affine", layout="area")`` ("affine+area"); today's
default is ``Params()`` ("similarity"). Parts:

- ``size``: unattacked z (search off), intervals counted and MRMS of rule marks in the
  default, the affine frame (angle layout) and the affine frame with the area layout, with
  the mesh's vertex count and triangle-area spread, so that a size rule can be read off
  (a mesh the affine frame refuses is recorded with its error).
- ``gap``: the surface frame's eigen gap, plain and in the whitened mesh.
- ``levers``: the chain (stretch 1.05 / 1.10 along random axes, shear 0.05, each then
  rotation + 50 % simplification + 0.1 % noise; the draws of ``affine_layout_study.py``)
  on rule marks made with ``affine+area`` and the ``Params`` overrides of ``--levers``
  (``name:field=value,...;...``), default detector; MRMS of each mark.
- ``either``: ``detection.either_frame.detect_either_frame`` against the one-frame detectors, on
  default marks and on affine+area marks, unattacked and after the unstretched chain; its
  time against ``mm.detect`` (warm, median, interleaved); false alarms of
  ``detect_many_either_frame`` over ``--null-keys`` wrong keys.
- ``many``: ``detect_many`` of 100 keys (the mark's key among them) in the affine+area
  setting against ``detect`` key by key (equality of z), and its time (warm, median of 7)
  against the default's.
- ``why``: what 50 % simplification does to the d_r of the vertices it keeps in place,
  against the rule mark's change of d_r (``part_why``).
- ``manytime``: the same ``detect_many`` timing with the settings interleaved (median of 9).
- ``readme``: the README robustness table's attacks (``README_ATTACKS``) on the marks of
  the ``--compare`` settings (default: the default and affine+area).

Writes ``benchmarks/results/affine_switch_study-<part><tag>.json``. ``--smoke``: spot, key 1,
one setting or attack each, 20 wrong keys, every part in seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import affine_frame_study as A  # noqa: E402
import affine_layout_study as L  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.core.mesh import triangle_areas  # noqa: E402
from meshmark_jax.detection.either_frame import (  # noqa: E402
    NEW,
    OLD,
    detect_either_frame,
    detect_many_either_frame,
)

RESULTS = Path(__file__).resolve().parent / "results"
SETTINGS = L.SETTINGS | {
    # the chain's levers (part levers): embedding fields only, the detector is affine+area's
    "affine+area target=0": mm.Params(frame="affine", layout="area", target=0.0),
    "affine+area target=0 passes=2": mm.Params(frame="affine", layout="area", target=0.0, passes=2),
}


def _mrms(m, y) -> float:
    return round(float(mm.metrics.mrms(m, y)), 5)


def part_size(m, name, args) -> list:
    area = triangle_areas(np.asarray(m.vertices, np.float64), np.asarray(m.faces))
    base = dict(mesh=name, n_vertices=m.n_vertices, n_faces=int(m.faces.shape[0]))
    base["area_cv"] = round(float(area.std() / area.mean()), 3)
    rows = []
    names = ["affine+area"] if args.smoke else list(L.SETTINGS)
    for key in args.keys:
        for s in names:
            row = base | dict(key=key, setting=s)
            try:
                y = mm.embed(m, key, SETTINGS[s], carriers="intervals")
                d = mm.detect(y, key, SETTINGS[s], search="off", carriers="intervals")
                row |= dict(z=round(d.z, 3), n_intervals=d.n_intervals, mrms_pct=_mrms(m, y))
            except Exception as e:  # noqa: BLE001  (a refusal is a result here)
                row |= dict(error=f"{type(e).__name__}: {e}"[:200])
            rows.append(row)
            print(row, flush=True)
    return rows


def part_gap(m, name, args) -> list:
    """The eigen gap (l1 - l2) / l1 of the surface frame, plain and whitened (a measure of
    the mesh alone: a small whitened gap leaves the affine frame's axis ill-conditioned)."""
    from meshmark_jax.core.analysis import analyse
    from meshmark_jax.core.frame import eigen_gap
    from meshmark_jax.detection.affine import whiten

    row = dict(mesh=name, n_vertices=m.n_vertices)
    row["gap_plain"] = round(float(eigen_gap(analyse(m, mm.Params()).frame)), 4)
    try:
        white, frame = whiten(m)
        row["gap_whitened"] = round(float(eigen_gap(analyse(white, mm.Params()).frame)), 4)
        row["volume_eigs"] = [
            round(float(e), 4) for e in frame.eigenvalues / frame.eigenvalues.max()
        ]
    except Exception as e:  # noqa: BLE001
        row["error"] = f"{type(e).__name__}: {e}"[:200]
    print(row, flush=True)
    return [row]


def parse_levers(text: str) -> dict:
    """``"a:passes=8,reach=2;b:target=0.7"`` -> ``{"a": {"passes": 8, "reach": 2.0}, ...}``."""
    out = {}
    for item in filter(None, text.split(";")):
        label, _, fields = item.partition(":")
        changes = {}
        for pair in filter(None, fields.split(",")):
            k, _, v = pair.partition("=")
            changes[k] = int(v) if k in ("passes", "min_vertices") else float(v)
        out[label] = changes
    return out


def part_levers(m, name, args) -> list:
    rows = []
    base = SETTINGS["affine+area"]
    for label, changes in parse_levers(args.levers).items():
        p = base.replace(**changes)
        for key in args.keys:
            y = mm.embed(m, key, p, carriers="intervals")
            d0 = mm.detect(y, key, base, search="off", carriers="intervals")
            rng = np.random.default_rng(100 + key)
            for i, (attack, lin) in enumerate(L.chain_grid(rng, args.smoke)):
                suspect = A.chain(A.linear(y, lin), 1000 * key + 10 * i)
                d = mm.detect(suspect, key, base, carriers="intervals")
                rows.append(
                    dict(mesh=name, lever=label, changes=changes, key=key, attack=attack)
                    | dict(z=round(d.z, 3), detected=bool(d.watermarked), z0=round(d0.z, 3))
                    | dict(mrms_pct=_mrms(m, y))
                )
                print(rows[-1], flush=True)
    return rows


def _either_row(name, key, made, attack, suspect) -> dict:
    e = detect_either_frame(suspect, key)
    row = dict(mesh=name, key=key, made=made, attack=attack, z_either=round(e.z, 3))
    row |= dict(frame_either=e.frame, frames_tested=e.frames_tested)
    for s, p in (("similarity", OLD), ("affine+area", NEW)):
        row[f"z_{s}"] = round(mm.detect(suspect, key, p, carriers="intervals").z, 3)
    return row


def part_either(m, name, args) -> list:
    rows = []
    for key in args.keys:
        for s in ("similarity", "affine+area"):
            y = mm.embed(m, key, SETTINGS[s], carriers="intervals")
            rows.append(_either_row(name, key, s, "none", y))
            print(rows[-1], flush=True)
            if not args.smoke:
                rows.append(_either_row(name, key, s, "chain", A.chain(y, 1000 * key)))
                print(rows[-1], flush=True)
    y = mm.embed(m, args.keys[0], OLD, carriers="intervals")
    secs = {"detect": [], "detect_either_frame": []}
    mm.detect(y, 1, OLD, carriers="intervals"), detect_either_frame(y, 1)  # compile
    for _ in range(2 if args.smoke else 9):
        for label, fn in (
            ("detect", lambda: mm.detect(y, 1, carriers="intervals")),
            ("detect_either_frame", lambda: detect_either_frame(y, 1)),
        ):
            t = time.perf_counter()
            fn()
            secs[label].append(time.perf_counter() - t)
    rows.append(dict(mesh=name, timing={k: round(float(np.median(v)), 3) for k, v in secs.items()}))
    print(rows[-1], flush=True)
    new = mm.embed(m, args.keys[0], NEW, carriers="intervals")
    for suspect_name, suspect in (("default mark", y), ("affine+area mark", new), ("original", m)):
        batch = detect_many_either_frame(suspect, range(10**6, 10**6 + args.null_keys))
        pv, z = np.asarray(batch.p_value), np.asarray(batch.z)
        rows.append(
            dict(
                mesh=name, suspect=suspect_name, keys=args.null_keys, max_z=round(float(z.max()), 3)
            )
            | dict(mean_z=round(float(z.mean()), 3), sd_z=round(float(z.std()), 3))
            | {f"p<={x:g}": int(np.sum(pv <= x)) for x in (1e-2, 1e-3, 1e-4)}
            | dict(frames_tested=batch.frames_tested)
        )
        print(rows[-1], flush=True)
    return rows


def part_many(m, name, args) -> list:
    rows = []
    keys = list(range(1, 101 if not args.smoke else 5))
    for s in ("similarity", "affine+area"):
        p = SETTINGS[s]
        y = mm.embed(m, args.keys[0], p, carriers="intervals")
        batch = mm.detect_many(y, keys, p, carriers="intervals")  # compile
        secs = []
        for _ in range(2 if args.smoke else 7):
            t = time.perf_counter()
            mm.detect_many(y, keys, p, carriers="intervals")
            secs.append(time.perf_counter() - t)
        many_s = float(np.median(secs))
        t = time.perf_counter()
        ones = [mm.detect(y, k, p, carriers="intervals") for k in keys]
        one_s = time.perf_counter() - t
        diff = np.abs(np.asarray(batch.z) - np.array([d.z for d in ones]))
        same = [bool(a) == d.watermarked for a, d in zip(batch.watermarked, ones, strict=True)]
        rows.append(
            dict(mesh=name, setting=s, keys=len(keys), detect_many_s=round(many_s, 3))
            | dict(detect_loop_s=round(one_s, 3), max_abs_dz=float(diff.max()))
            | dict(mark_z=round(float(batch.z[args.keys[0] - 1]), 3), same_decisions=all(same))
            | dict(frames_tested=batch.frames_tested, called_marked=int(np.sum(batch.watermarked)))
        )
        print(rows[-1], flush=True)
    return rows


def part_why(m, name, args) -> list:
    """Why 50 % simplification erases a rule mark: for the vertices the simplification keeps
    in place, the mark's change of d_r (marked minus original, analysed with the original's
    connectivity) against the change the new connectivity makes (simplified minus marked),
    both in units of the marked mesh's RMS d_r; the shares kept in place, of all vertices
    and of those the rule moved."""
    from scipy.spatial import cKDTree

    from meshmark_jax.core.analysis import analyse
    from meshmark_jax.detection.affine import whiten

    rows = []
    for key in args.keys:
        for s in ("similarity", "affine+area"):
            p = SETTINGS[s]
            y = mm.embed(m, key, p, carriers="intervals")
            simp = attacks.simplify(y, 0.5)
            diag = float(np.linalg.norm(np.ptp(np.asarray(y.vertices), axis=0)))
            dist, idx = cKDTree(np.asarray(y.vertices)).query(np.asarray(simp.vertices))
            kept = dist < 1e-7 * diag
            white = {"similarity": lambda x: x}.get(s, lambda x: whiten(x)[0])
            da, dy, ds = (
                np.asarray(analyse(white(x), mm.Params()).d, np.float64) for x in (m, y, simp)
            )
            shift = np.linalg.norm(np.asarray(y.vertices) - np.asarray(m.vertices), axis=1)
            moved = shift > 1e-9 * diag
            rms = float(np.sqrt(np.mean(dy**2)))
            mark = dy[idx[kept]] - da[idx[kept]]
            change = ds[kept] - dy[idx[kept]]
            mk = moved[idx[kept]]
            d = mm.detect(simp, key, p, search="off", carriers="intervals")
            rows.append(
                dict(mesh=name, key=key, setting=s, z_simplified=round(d.z, 3))
                | dict(kept_share=round(float(kept.mean()), 3))
                | dict(moved_share=round(float(moved.mean()), 3))
                | dict(moved_kept_share=round(float(mk.sum() / max(moved.sum(), 1)), 3))
                | dict(mark_rms=round(float(np.sqrt(np.mean(mark[mk] ** 2))) / rms, 3))
                | dict(change_rms=round(float(np.sqrt(np.mean(change**2))) / rms, 3))
                | dict(corr_d=round(float(np.corrcoef(dy[idx[kept]], ds[kept])[0, 1]), 3))
            )
            print(rows[-1], flush=True)
    return rows


def part_manytime(m, name, args) -> list:
    """``detect_many`` of 100 keys in both settings, warm, the settings interleaved round by
    round (median of 9), so that the box's load falls on both alike."""
    keys = list(range(1, 101 if not args.smoke else 5))
    names = ("similarity", "affine+area")
    marks = {s: mm.embed(m, args.keys[0], SETTINGS[s], carriers="intervals") for s in names}
    secs = {s: [] for s in names}
    for s in names:
        mm.detect_many(marks[s], keys, SETTINGS[s], carriers="intervals")  # compile
    for _ in range(2 if args.smoke else 9):
        for s in names:
            t = time.perf_counter()
            mm.detect_many(marks[s], keys, SETTINGS[s], carriers="intervals")
            secs[s].append(time.perf_counter() - t)
    row = dict(mesh=name, keys=len(keys))
    row |= {f"{s}_s": round(float(np.median(v)), 3) for s, v in secs.items()}
    print(row, flush=True)
    return [row]


#: The README robustness table's attacks (its rows; one level or two of each).
README_ATTACKS = (
    ("similarity", lambda m, k: attacks.similarity(m, seed=k)),
    ("noise 0.1 %", lambda m, k: attacks.noise(m, 0.1, seed=k)),
    ("noise 0.3 %", lambda m, k: attacks.noise(m, 0.3, seed=k)),
    ("smoothing 10", lambda m, k: attacks.smooth(m, 10)),
    ("smoothing 30", lambda m, k: attacks.smooth(m, 30)),
    ("quantisation 9", lambda m, k: attacks.quantize(m, 9)),
    ("quantisation 8", lambda m, k: attacks.quantize(m, 8)),
    ("simplification 30 %", lambda m, k: attacks.simplify(m, 0.3)),
    ("simplification 50 %", lambda m, k: attacks.simplify(m, 0.5)),
    ("simplification 70 %", lambda m, k: attacks.simplify(m, 0.7)),
    ("subdivision midpoint", lambda m, k: attacks.subdivide(m, "midpoint")),
    ("subdivision Loop", lambda m, k: attacks.subdivide(m, "loop")),
)


def part_readme(m, name, args) -> list:
    rows = []
    for key in args.keys:
        for s in args.compare.split(","):
            y = mm.embed(m, key, SETTINGS[s], carriers="intervals")
            for label, fn in README_ATTACKS[: 1 if args.smoke else None]:
                d = mm.detect(fn(y, key), key, SETTINGS[s], carriers="intervals")
                rows.append(dict(mesh=name, key=key, setting=s, attack=label, z=round(d.z, 3)))
                rows[-1]["detected"] = bool(d.watermarked)
                print(rows[-1], flush=True)
    return rows


def load(name: str):
    """A shared mesh by file name; ``spot-subdivided``: spot midpoint-subdivided once
    (11.7k vertices, the tests' ``spot11k``)."""
    if name != "spot-subdivided":
        return mm.load_mesh(A.MESHES / name)
    import trimesh

    spot = mm.load_mesh(A.MESHES / "spot.obj")
    return mm.make_mesh(*trimesh.remesh.subdivide(spot.vertices, spot.faces))


PARTS = dict(
    gap=part_gap,
    why=part_why,
    size=part_size,
    levers=part_levers,
    either=part_either,
    many=part_many,
    manytime=part_manytime,
    readme=part_readme,
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=sorted(PARTS), default="size")
    ap.add_argument("--meshes", default="fish.off,spot.obj")
    ap.add_argument("--keys", default="1,2,3")
    ap.add_argument("--levers", default="base:", help="part levers: name:field=value,...;...")
    ap.add_argument("--compare", default="similarity,affine+area", help="settings of readme")
    ap.add_argument("--null-keys", type=int, default=10000)
    ap.add_argument("--tag", default="")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", type=Path, default=None, help="JSON path (default: per part)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    args.keys = [int(k) for k in args.keys.split(",")]
    if args.smoke:
        meshes = [("spot (bundled)", mm.load_mesh(mm.bundled_mesh_path()))]
        args.keys, args.null_keys = args.keys[:1], 20
    else:
        meshes = [(n, load(n)) for n in args.meshes.split(",")]
    result = {"settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}}
    for part in sorted(PARTS) if args.smoke else [args.part]:
        result[part] = [r for name, m in meshes for r in PARTS[part](m, name, args)]
    out = args.out or RESULTS / f"affine_switch_study-{args.part}{args.tag}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
