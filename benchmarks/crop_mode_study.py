"""Issue 22, session 14: the opt-in crop mode (``carriers="crop"``, or with ``--mode``
session 16's ``"crop-chain"``) measured as shipped.

The mode is session 13's best layout (benchmarks/RESULTS-crop-local.md, section 5) behind
``embed_report(..., carriers="crop")`` / ``mm.detect(..., carriers="crop")``, with the
0.5.0 default's whitened surface mark. Parts (``--parts``, comma-separated):

* ``mark``: each mesh and key, marked by the crop mode; then the unattacked mesh, crops of
  10, 30 and 50 % (``--per-key`` a fraction and key, at the six ends of the axes shared out
  over keys: slot s of key index i at fraction index j takes end (per_key i + s + 2 j) mod 6),
  the chain (crop 10 % at key i's first end + 50 % quadric simplification + a similarity),
  with ``--chains`` C (session 16) C chains a key, the c-th cropped at end (per_key i + 3 c)
  mod 6, and on the first ``--table-keys`` keys the default table's rows (50 % quadric, noise 0.1 %,
  10 smoothing steps, 8 bits, re-mesh 1x). Each row: the combined p and z, each part's p and
  z (the whitened pair's, with its surface z, the local part's and, where read, the smooth
  part's: ``--smooth-reaches`` and ``--weights`` rebind ``crop_embed.CROP_SMOOTH_REACHES`` and
  ``crop.CROP_WEIGHTS`` in this process, for a study), the MRMS, the ladder's
  reach, the carriers written. The same key is also marked by the default (``mm.embed``)
  and read unattacked (``mm.detect``), for the "unattacked loses at most a factor 2 in p"
  target.
* ``default``: the default's unattacked rows alone (``mark`` without the crop mode).
* ``null``: wrong keys 10^7 + i through ``mm.detect_many(..., carriers="crop")`` on the
  unmarked mesh and on the crop-marked one (key 20), each whole and cropped 30 % (x low):
  the rate of p <= 1e-2, 1e-3, 1e-4.
* ``time``: warm ``mm.detect(carriers="crop")`` on the marked mesh and on it cropped 30 %
  (x low), beside warm ``mm.detect`` (the default) in one process, alternating, median of
  ``--reps``; ``detect_many`` of 100 keys; one cold
  ``meshmark detect --carriers crop`` (a fresh process) per mesh.
* ``repeat``: unit repeatability of ``crop.CROP_LOCAL`` on the unmarked mesh
  (``local_carrier_study.part_repeat``: the share of vertices whose coordinate lies within
  t/4 of the nearest original vertex's, at the best factor), crops at every end, 50 %
  simplification, noise, similarity, and here re-mesh 1x.

The attack table and the loader are ``local_triple_study``'s, the crops and the similarity's
rotation ``local_carrier_study``'s. Usage: ``python benchmarks/crop_mode_study.py --meshes
fish.off --keys 20,21``; ``--smoke``: the bundled spot, one key, three attacks, 20 wrong keys.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from local_carrier_study import ROTATION, crops, part_repeat  # noqa: E402
from local_triple_study import ATTACKS, _plain, load  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers.default import embed_report  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "crop_mode_study.json"
LEVELS = (1e-2, 1e-3, 1e-4)
FRACTIONS = (0.1, 0.3, 0.5)
TABLE = ("simplify50", "noise0.1", "smooth10", "quant8", "remesh1x")
SIM = dict(scale=0.37, translation=(3.0, -1.0, 2.0))
NULL_BASE = 10**7
#: the crop mode measured (``--mode``): ``"crop"`` or ``"crop-chain"`` (session 16)
MODE = ["crop"]


def crop_local():
    """``crop.CROP_LOCAL``, the mode's local units."""
    from meshmark_jax.carriers.crop import CROP_LOCAL

    return CROP_LOCAL


def end_crop(fraction: float, end: int):
    """(name, attack) of the crop of ``fraction`` at end ``end`` (0-5: x low, x high, ...)."""
    return next(crops([fraction], sides={end % 6}))


def chain_attack(end: int):
    """Crop 10 % at ``end``, then 50 % quadric simplification, then a similarity."""
    name, cut = end_crop(0.1, end)

    def chained(m):
        return attacks.similarity(attacks.simplify(cut(m), 0.5), ROTATION, **SIM)

    return f"chain-{name}", chained


def key_attacks(index: int, per_key: int, table: bool, smoke: bool = False, chains: int = 1):
    """The (name, attack) list of the key with this index (module docstring)."""
    out = [("none", ATTACKS["none"])]
    for j, fraction in enumerate(FRACTIONS[:1] if smoke else FRACTIONS):
        out += [end_crop(fraction, per_key * index + s + 2 * j) for s in range(per_key)]
    if smoke:
        return out + [("simplify50", ATTACKS["simplify50"])]
    out += [chain_attack(per_key * index + 3 * c) for c in range(chains)]
    return out + ([(name, ATTACKS[name]) for name in TABLE] if table else [])


def crop_row(attacked, key) -> dict:
    """The crop mode's detection and each part's own p and z."""
    from meshmark_jax.carriers.crop import crop_mode, detect_crop

    local, smooth = crop_mode(MODE[0])
    got = detect_crop(attacked, key, local=local, smooth=smooth)
    det, pair, local = got.detection, got.pair, got.local
    return {
        "p": float(det.p_value),
        "z": float(det.z),
        "carrier": str(det.carrier),
        "watermarked": bool(det.watermarked),
        "pair_p": float(pair.p_value),
        "pair_z": float(pair.z),
        "pair_carrier": str(pair.carrier),
        "surface_z": None if pair.surface_z is None else float(pair.surface_z),
        "local_p": float(np.asarray(local.p_value)),
        "local_z": float(np.asarray(local.z)),
        "local_factor": float(np.asarray(getattr(local, "factor", np.nan))),
        "smooth_p": None if got.smooth is None else float(got.smooth.p_value),
        "smooth_z": None if got.smooth is None else float(got.smooth.z),
        "smooth_factor": None if got.smooth is None else float(got.smooth.factor),
    }


def embed_info(chosen, seconds: float) -> dict:
    """The embedding's fields, ``embed_`` before each name (a detection row has its own
    ``surface_z``)."""
    info = {"embed_s": seconds}
    for field in ("reach", "mrms_pct", "surface_z", "carriers", "gap", "smooth_reach"):
        value = getattr(chosen, field, None)
        info[f"embed_{field}"] = list(value) if isinstance(value, tuple) else value
    return _plain(info)


def default_unattacked(mesh, key) -> dict:
    """The default (``mm.embed_report``, ``mm.detect``) at this key, unattacked."""
    t0 = time.perf_counter()
    chosen = embed_report(mesh, key)
    info = embed_info(chosen, time.perf_counter() - t0)
    det = mm.detect(chosen.mesh, key)
    z_s = det.surface_z
    info.update(p=float(det.p_value), z=float(det.z), carrier=str(det.carrier))
    info["surface_z_detect"] = None if z_s is None else float(z_s)
    return info


def part_default(name, mesh, keys, save, names=()):
    """The default's unattacked row at each key and, for ``names`` (``ATTACKS``' keys), its
    detection (``mm.detect``) after each of those attacks."""
    rows = []
    for key in keys:
        t0 = time.perf_counter()
        chosen = embed_report(mesh, key)
        info = embed_info(chosen, time.perf_counter() - t0)
        for attack in ("none", *names):
            det = mm.detect(ATTACKS[attack](chosen.mesh), key)
            row = dict(info, p=float(det.p_value), z=float(det.z), carrier=str(det.carrier))
            row["surface_z_detect"] = None if det.surface_z is None else float(det.surface_z)
            print(f"  key {key} default {attack}: {row}", flush=True)
            rows.append(dict(mesh=name, key=key, attack=attack, config="default", **row))
            save(rows)
    return rows


def part_mark(name, mesh, keys, args, save, marked_dir=None):
    rows = []
    for index, key in enumerate(keys):
        t0 = time.perf_counter()
        chosen = embed_report(mesh, key, carriers=MODE[0])
        info = embed_info(chosen, time.perf_counter() - t0)
        print(f"  key {key} crop embed: {info}", flush=True)
        if marked_dir is not None:
            np.savez(
                Path(marked_dir) / f"{Path(name).stem}-{key}.npz",
                v=np.asarray(chosen.mesh.vertices),
                f=np.asarray(chosen.mesh.faces),
            )
        if not args.no_default:
            base = default_unattacked(mesh, key)
            print(f"  key {key} default: {base}", flush=True)
            rows.append(dict(mesh=name, key=key, attack="none", config="default", **base))
            save(rows)
        table = index < args.table_keys
        for attack, fn in key_attacks(index, args.per_key, table, args.smoke, args.chains):
            t0 = time.perf_counter()
            row = crop_row(fn(chosen.mesh), key)
            row.update(info, mesh=name, key=key, attack=attack, config="crop")
            row["detect_s"] = time.perf_counter() - t0
            rows.append(_plain(row))
            print(
                f"  key {key} {attack}: p {row['p']:.2e} pair z {row['pair_z']:.2f} "
                f"(surface {row['surface_z']}) local z {row['local_z']:.2f} "
                f"smooth z {row['smooth_z']} [{row['detect_s']:.1f} s]",
                flush=True,
            )
            save(rows)
    return rows


def marked_mesh(name, mesh, key, marked_dir):
    """The crop-marked mesh of ``key``: saved by ``part_mark`` if there, else embedded."""
    path = Path(marked_dir) / f"{Path(name).stem}-{key}.npz" if marked_dir else None
    if path is not None and path.exists():
        got = np.load(path)
        return mm.Mesh(got["v"], got["f"])
    return embed_report(mesh, key, carriers=MODE[0]).mesh


def part_null(name, mesh, args, save):
    rows = []
    marked = marked_mesh(name, mesh, args.null_mark_key, args.marked_dir)
    suspects = {"unmarked": mesh, "marked": marked}
    for crop in (False, True):
        for suspect, m in suspects.items():
            m = attacks.crop(m, 0.3, axis=0, side="low") if crop else m
            label = suspect + ("-crop30-x-low" if crop else "")
            for start in range(0, args.null_keys, args.null_block):
                count = min(args.null_block, args.null_keys - start)
                keys = [NULL_BASE + start + i for i in range(count)]
                t0 = time.perf_counter()
                got = mm.detect_many(m, keys, carriers=MODE[0], chunk=args.chunk)
                p, z = np.asarray(got.p_value), np.asarray(got.z)
                row = {
                    "mesh": name,
                    "suspect": label,
                    "first_key": keys[0],
                    "trials": count,
                    "hits": {str(a): int(np.sum(p <= a)) for a in LEVELS},
                    "min_p": float(p.min()),
                    "max_z": float(z.max()),
                    "carriers": _counts(got.carrier),
                    "seconds": time.perf_counter() - t0,
                }
                rows.append(row)
                print(f"  null {label} from {keys[0]}: {row}", flush=True)
                save(rows)
    return rows


def _counts(values) -> dict:
    """How often each value occurs (``{}`` for None)."""
    if values is None:
        return {}
    names, counts = np.unique(np.asarray(values).astype(str), return_counts=True)
    return {str(n): int(c) for n, c in zip(names, counts, strict=True)}


def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def cold_cli(mesh, secret: str) -> dict:
    """One fresh ``meshmark detect --carriers crop`` on ``mesh`` marked with ``secret``."""
    marked = embed_report(mesh, secret, carriers=MODE[0]).mesh
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "marked.ply"
        mm.save_mesh(marked, path)
        cmd = [sys.executable, "-m", "meshmark_jax.cli", "detect", str(path)]
        cmd += ["--key", secret, "--carriers", "crop"]
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
        seconds = time.perf_counter() - t0
    tail = (proc.stdout + proc.stderr).strip().splitlines()[-3:]
    return {"cold_cli_s": seconds, "cli_rc": proc.returncode, "cli_tail": tail}


def part_time(name, mesh, key, args):
    marked = marked_mesh(name, mesh, key, args.marked_dir)
    cut = attacks.crop(marked, 0.3, axis=0, side="low")
    fns = {
        "crop": lambda: mm.detect(marked, key, carriers=MODE[0]),
        "crop-on-crop30": lambda: mm.detect(cut, key, carriers=MODE[0]),  # both parts read
        "default": lambda: mm.detect(marked, key),
    }
    warm = {label: _timed(fn) for label, fn in fns.items()}  # compilation, first reads
    times = {label: [] for label in fns}
    for _ in range(args.reps):
        for label, fn in fns.items():
            times[label].append(_timed(fn))
    keys = [NULL_BASE + i for i in range(100)]
    many = lambda: mm.detect_many(marked, keys, carriers=MODE[0], chunk=args.chunk)  # noqa: E731
    many_first = _timed(many)
    row = {
        "mesh": name,
        "key": key,
        "vertices": mesh.n_vertices,
        "first_s": warm,
        "times_s": times,
        "median_s": {k: float(np.median(v)) for k, v in times.items()},
        "many100_first_s": many_first,
        "many100_s": _timed(many),
    }
    if not args.no_cli:
        row.update(cold_cli(mesh, f"crop-mode-study-{key}"))
    print(f"  time {row}", flush=True)
    return row


def part_repeat_crop(name, mesh, smoke=False):
    extra = [] if smoke else [("remesh1x", ATTACKS["remesh1x"])]
    fractions = (0.1,) if smoke else FRACTIONS
    rows = part_repeat(mesh, crop_local(), fractions, extra=extra)
    return [dict(row, mesh=name) for row in rows]


def wilson(hits: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    rate, z2 = hits / n, z * z
    centre = (rate + z2 / (2 * n)) / (1 + z2 / n)
    half = z * np.sqrt(rate * (1 - rate) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def attack_class(attack: str) -> str:
    """``crop10`` for ``crop10-x-low``, ``chain`` for the chain, else the attack's name."""
    return attack.split("-")[0]


def _rows(paths, section):
    return [r for path in paths for r in json.loads(Path(path).read_text())[section]]


def summarize_mark(paths, level: float = 1e-6) -> str:
    """Markdown: per mesh and attack class, detected at ``level`` (and at 1e-3) over the
    trials, the median (lowest) local z and surface z; then the pooled TPR with Wilson
    intervals; then the unattacked p against the default's at the same keys."""
    rows = _rows(paths, "mark")
    crop = [r for r in rows if r["config"] == "crop"]
    if not crop:
        return ""
    head = "| mesh | attack | at 1e-6 | at 1e-3 | local z: median (lowest) | surface z: median"
    lines = [head + " (lowest) |", "|---|---|---|---|---|---|"]
    for mesh in dict.fromkeys(r["mesh"] for r in crop):
        mine = [r for r in crop if r["mesh"] == mesh]
        for cls in dict.fromkeys(attack_class(r["attack"]) for r in mine):
            got = [r for r in mine if attack_class(r["attack"]) == cls]
            hit = sum(r["p"] <= level for r in got), sum(r["p"] <= 1e-3 for r in got)
            lz, sz = [r["local_z"] for r in got], [r["surface_z"] or 0.0 for r in got]
            lines.append(
                f"| {mesh.split('.')[0]} | {cls} | {hit[0]}/{len(got)} | {hit[1]}/{len(got)} | "
                f"{np.median(lz):.2f} ({min(lz):.2f}) | {np.median(sz):.2f} ({min(sz):.2f}) |"
            )
    lines.append("")
    for cls in dict.fromkeys(attack_class(r["attack"]) for r in crop):
        got = [r for r in crop if attack_class(r["attack"]) == cls]
        hit = sum(r["p"] <= level for r in got)
        lo, hi = wilson(hit, len(got))
        lines.append(f"pooled {cls}: {hit}/{len(got)} = {hit / len(got):.2f} [{lo:.2f}, {hi:.2f}]")
    lines.append("")
    default = {(r["mesh"], r["key"]): r for r in rows if r["config"] == "default"}
    for r in crop:
        if r["attack"] != "none":
            continue
        d = default.get((r["mesh"], r["key"]))
        ratio = "-" if d is None else f"{np.log10(max(r['p'], 1e-300) / max(d['p'], 1e-300)):+.1f}"
        dz = "-" if d is None else f"{d['z']:.2f} (p {d['p']:.1e}, {'+'.join(d['embed_carriers'])})"
        lines.append(
            f"{r['mesh'].split('.')[0]} key {r['key']}: {'+'.join(r['embed_carriers'])}, "
            f"reach {r['embed_reach']}, MRMS {r['embed_mrms_pct']}, z {r['z']:.2f} "
            f"(p {r['p']:.1e}; pair z {r['pair_z']:.2f}, local z {r['local_z']:.2f}); "
            f"default z {dz}; log10 p ratio {ratio}"
        )
    return "\n".join(lines)


def summarize_null(paths) -> str:
    rows = _rows(paths, "null")
    lines = []
    for mesh in dict.fromkeys(r["mesh"] for r in rows):
        for suspect in dict.fromkeys(r["suspect"] for r in rows if r["mesh"] == mesh):
            got = [r for r in rows if (r["mesh"], r["suspect"]) == (mesh, suspect)]
            n = sum(r["trials"] for r in got)
            hits = {a: sum(r["hits"][a] for r in got) for a in got[0]["hits"]}
            rates = ", ".join(f"{h / n:.4f} ({h})" for h in hits.values())
            lines.append(
                f"| {mesh.split('.')[0]} | {suspect} | {n} | {rates} | "
                f"{max(r['max_z'] for r in got):.2f} | {sum(r['seconds'] for r in got):.0f} |"
            )
    return "\n".join(lines)


def summarize_repeat(paths) -> str:
    """Markdown: per attack (crops: the six ends of each fraction pooled, median and lowest)
    and mesh, the share within t/4 at the best factor (at g = 1 in brackets)."""
    rows = _rows(paths, "repeat")
    if not rows:
        return ""
    meshes = list(dict.fromkeys(r["mesh"] for r in rows))
    lines = ["| attack | " + " | ".join(m.split(".")[0] for m in meshes) + " |"]
    lines.append("|---|" + "---|" * len(meshes))
    for cls in dict.fromkeys(attack_class(r["attack"]) for r in rows):
        cells = []
        for mesh in meshes:
            got = [r for r in rows if r["mesh"] == mesh and attack_class(r["attack"]) == cls]
            best, one = [r["share_within_t4"] for r in got], [r["share_g1"] for r in got]
            if len(got) == 1:
                cells.append(f"{best[0]:.3f} ({one[0]:.3f})")
            else:
                cells.append(
                    f"{np.median(best):.3f}, lowest {min(best):.3f} ({np.median(one):.3f})"
                )
        lines.append(f"| {cls} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="fish.off", help="comma-separated shared mesh names")
    ap.add_argument("--keys", default="20,21,22", help="comma-separated keys")
    ap.add_argument("--parts", default="mark", help="mark, default, null, time, repeat")
    ap.add_argument("--per-key", type=int, default=2, help="crops a fraction and key")
    ap.add_argument("--table-keys", type=int, default=2, help="keys with the default table's rows")
    ap.add_argument("--no-default", action="store_true", help="mark: skip the default's z")
    ap.add_argument("--default-attacks", default="", help="default: attacks (ATTACKS' names)")
    ap.add_argument("--null-keys", type=int, default=5000, help="wrong keys a suspect")
    ap.add_argument("--null-block", type=int, default=2500, help="wrong keys a checkpoint")
    ap.add_argument("--null-mark-key", type=int, default=20)
    ap.add_argument("--chunk", type=int, default=500)
    ap.add_argument("--reps", type=int, default=3, help="time: alternating repetitions")
    ap.add_argument("--no-cli", action="store_true", help="time: skip the cold CLI run")
    ap.add_argument("--marked-dir", default=None, help="mark saves, null/time reuse, meshes")
    ap.add_argument("--smoke", action="store_true", help="spot, one key, three attacks, 20 nulls")
    ap.add_argument("--chains", type=int, default=1, help="mark: chains a key (ends i, i + 3)")
    ap.add_argument("--mode", default="crop", help="the crop mode: crop or crop-chain")
    ap.add_argument("--smooth-reaches", help="the smooth mark's reaches, e.g. 4,3 (a study)")
    ap.add_argument("--weights", help="the three parts' shares of alpha, e.g. 0.4,0.4,0.2")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--summarize", nargs="+", help="print the tables of these results files")
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.summarize:
        print(summarize_mark(args.summarize))
        print(summarize_null(args.summarize))
        print(summarize_repeat(args.summarize))
        return 0
    if args.smoke:
        args.meshes, args.keys, args.parts = "spot.obj", "20", "mark,null,repeat"
        args.null_keys, args.null_block, args.chunk, args.table_keys = 20, 10, 10, 0
        args.per_key = 1
    if args.marked_dir:
        Path(args.marked_dir).mkdir(parents=True, exist_ok=True)
    MODE[0] = args.mode
    if args.smooth_reaches or args.weights:  # settings under study, in this process
        from meshmark_jax.carriers import crop, crop_embed

        if args.smooth_reaches:
            crop_embed.CROP_SMOOTH_REACHES = tuple(map(float, args.smooth_reaches.split(",")))
        if args.weights:
            crop.CROP_WEIGHTS = tuple(float(w) for w in args.weights.split(","))
    parts = args.parts.split(",")
    sections = ("mark", "null", "time", "repeat")
    result = {"args": vars(args), **{s: [] for s in sections}}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = {s: [] for s in sections}

    def save(section):
        def write(rows):
            result[section] = done[section] + rows
            out.write_text(json.dumps(result, indent=1))

        return write

    keys = [int(k) for k in args.keys.split(",")]
    for name in args.meshes.split(","):
        mesh = load(name)
        print(f"{name}: {mesh.n_vertices} vertices", flush=True)
        if "repeat" in parts:
            done["repeat"] += part_repeat_crop(name, mesh, args.smoke)
            save("repeat")([])
        if "default" in parts:
            names = [n for n in args.default_attacks.split(",") if n]
            done["mark"] += part_default(name, mesh, keys, save("mark"), names)
        if "mark" in parts:
            done["mark"] += part_mark(name, mesh, keys, args, save("mark"), args.marked_dir)
        if "null" in parts:
            done["null"] += part_null(name, mesh, args, save("null"))
        if "time" in parts:
            done["time"].append(part_time(name, mesh, keys[0], args))
            save("time")([])
    out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
