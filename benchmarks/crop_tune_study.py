"""Issue 22, session 14: more local units at the same bin width for the crop mode.

The crop mode's local z is about sqrt(units) x a per-unit effect, and a 30 % crop keeps about
sqrt(0.7) of it (benchmarks/RESULTS-crop-local.md, session 13, sections 3 and 5). Today's
local schedule (``crop.CROP_LOCAL``: t 1.5 degrees, eps 0.75, interleave k = 4) cuts the
coordinate into bins t / k = 0.375 degree wide, the width that sets the units' sensitivity to
rho. This study tries schedules that keep (or narrow) that bin width with more intervals, and
then the coordinate's spread h0, passes and target, each through the crop mode's own
embedding and detector:

* ``mark``: for each mesh, key and config, ``crop_embed.choose_crop(mesh, key, local=...)``
  (its reach ladder keeps MRMS <= 0.02 %: the reach, the MRMS and the surface z are kept),
  then ``crop.detect_crop(attacked, key, local=...)`` after each attack (crops of
  ``local_triple_study.ATTACKS``, 0.1 % noise, 50 % quadric simplification): the local part's
  z, p and usable units, the pair's p and surface z, and the combined p.
* ``null``: wrong keys 10^7 + i on the unmarked mesh (``--null-suspects``: also cropped
  30 %, x low): ``crop.detect_crop_many`` (the combined p) and ``local.detect_local_many``
  (the local part alone, the one part a config changes), the rates of p <= 1e-2, 1e-3,
  1e-4 and the largest local z.

A config is named by its settings, ``t0.75-e0.375-k2`` (t_deg, eps_deg, interleave), with
optional ``-h0.03`` (h0), ``-p3`` (passes), ``-g0.6`` (target); every other setting is
``CROP_LOCAL``'s. ``today`` is ``CROP_LOCAL`` itself.

Usage: ``python benchmarks/crop_tune_study.py --meshes stanford-bunny.obj --keys 7,8,9
--configs today,t0.75-e0.375-k2``; ``--summarize FILES`` prints the tables; ``--smoke`` runs
the bundled spot with one key, two configs, two attacks and 20 wrong keys.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from local_triple_study import ATTACKS, load  # noqa: E402

from meshmark_jax.carriers.crop import CROP_LOCAL, detect_crop, detect_crop_many  # noqa: E402
from meshmark_jax.carriers.crop_embed import choose_crop  # noqa: E402
from meshmark_jax.carriers.local import detect_local_many  # noqa: E402
from meshmark_jax.carriers.local_units import LocalUnits  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "crop_tune-study.json"
LEVELS = (1e-2, 1e-3, 1e-4)
ALPHA = 1e-6
DEFAULT_ATTACKS = (
    "none",
    "crop30-x-low",
    "crop30-y-low",
    "crop30-z-high",
    "crop50-x-low",
    "crop50-z-high",
    "noise0.1",
    "simplify50",
)
#: the smoke run's two schedules, by name, so that it reads the same whatever ``CROP_LOCAL`` is
SMOKE_CONFIGS = ("t1.5-e0.75-k4-h0.05", "t0.75-e0.375-k2-h0.05")
#: the config's name field -> the LocalUnits field it sets
FIELDS = {"t": "t_deg", "e": "eps_deg", "k": "interleave", "h": "h0", "p": "passes", "g": "target"}


def settings_of(name: str) -> LocalUnits:
    """The ``LocalUnits`` a config name sets (module docstring); ``today``: ``CROP_LOCAL``."""
    if name == "today":
        return CROP_LOCAL
    changes = {}
    for token in name.split("-"):
        field = FIELDS.get(token[:1])
        if field is None:
            raise ValueError(f"config {name!r}: unknown field {token!r} (known: {sorted(FIELDS)})")
        value = token[1:]
        changes[field] = int(value) if field in ("interleave", "passes") else float(value)
    return dataclasses.replace(CROP_LOCAL, **changes)


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    return value


def detect_row(attacked, key, local) -> dict:
    """One ``detect_crop`` call's figures."""
    t0 = time.perf_counter()
    got = detect_crop(attacked, key, local=local)
    return {
        "z_local": float(got.local.z),
        "p_local": float(got.local.p_value),
        "units_local": int(got.local.n_intervals),
        "factor_local": float(got.local.factor),
        "p_pair": float(got.pair.p_value),
        "z_pair": float(got.pair.z),
        "z_surface": None if got.pair.surface_z is None else float(got.pair.surface_z),
        "p": float(got.detection.p_value),
        "detected": bool(got.detection.p_value <= ALPHA),
        "carrier": got.detection.carrier,
        "detect_s": time.perf_counter() - t0,
    }


def part_mark(mesh_name, mesh, keys, configs, names, save) -> list:
    rows = []
    for key in keys:
        for config in configs:
            local = settings_of(config)
            t0 = time.perf_counter()
            chosen = choose_crop(mesh, key, local=local)
            info = {
                "reach": chosen.reach,
                "mrms_pct": chosen.mrms_pct,
                "surface_z_embed": chosen.surface_z,
                "carriers": list(chosen.carriers),
                "embed_s": time.perf_counter() - t0,
            }
            print(f"  {mesh_name} key {key} {config}: {info}", flush=True)
            for name in names:
                row = detect_row(ATTACKS[name](chosen.mesh), key, local)
                row.update(info, mesh=mesh_name, key=key, config=config, attack=name)
                rows.append(_plain(row))
                print(
                    f"    {name}: local z {row['z_local']:.2f} ({row['units_local']} units) "
                    f"surface z {row['z_surface']} p {row['p']:.2e}",
                    flush=True,
                )
                save(rows)
    return rows


#: the null's suspects: the unmarked mesh, whole or cropped (``ATTACKS``' names)
NULL_SUSPECTS = ("none", "crop30-x-low")


def part_null(mesh_name, mesh, n_keys, configs, chunk, save, suspects=("none",)) -> list:
    rows = []
    keys = [10**7 + i for i in range(n_keys)]
    for config, suspect in [(c, s) for c in configs for s in suspects]:
        local = settings_of(config)
        t0 = time.perf_counter()
        unmarked = ATTACKS[suspect](mesh)
        combined = np.asarray(detect_crop_many(unmarked, keys, local=local, chunk=chunk).p_value)
        alone = detect_local_many(unmarked, keys, local)
        row = {
            "mesh": mesh_name,
            "config": config,
            "suspect": "unmarked" if suspect == "none" else f"unmarked-{suspect}",
            "trials": n_keys,
            "rates": {str(a): float(np.mean(combined <= a)) for a in LEVELS},
            "local_rates": {str(a): float(np.mean(alone.p_value <= a)) for a in LEVELS},
            "max_z_local": float(np.max(alone.z)),
            "median_units_local": float(np.median(alone.n_intervals)),
            "seconds": time.perf_counter() - t0,
        }
        rows.append(row)
        print(f"  null {config}: {row}", flush=True)
        save(rows)
    return rows


def _groups(rows):
    """``{(mesh, config): {(key, attack): row}}``."""
    out = {}
    for r in rows:
        out.setdefault((r["mesh"], r["config"]), {})[(r["key"], r["attack"])] = r
    return out


def _fmt(values, digits=2) -> str:
    return ", ".join(f"{v:.{digits}f}" for v in values) if values else "-"


def summarize(paths, baseline: str = "today") -> str:
    """Markdown tables of the ``mark`` rows of these files (module docstring): per mesh and
    config the budget, the unattacked figures and the detections at 1e-6 per crop level;
    then the paired change of the local z against ``baseline`` (same mesh, key, attack)."""
    rows = [r for p in paths for r in json.loads(Path(p).read_text())["mark"]]
    groups = _groups(rows)
    lines = [
        "| mesh | config | MRMS % (reach) | local z unattacked (keys) | units | surface z"
        " | crop 30 % det. | crop 50 % det. | local z crop 30 % (median) | crop 50 % | noise"
        " 0.1 % | simplify 50 % |",
        "|---" * 12 + "|",
    ]
    for (mesh, config), cells in groups.items():
        none = [cells[k] for k in sorted(cells) if k[1] == "none"]
        mrms = [r["mrms_pct"] for r in none if r["mrms_pct"] is not None]
        reach = sorted({str(r["reach"]) for r in none})
        level = {}
        for frac in ("crop30", "crop50", "noise0.1", "simplify50"):
            got = [r for k, r in cells.items() if k[1].startswith(frac)]
            level[frac] = (sum(r["detected"] for r in got), len(got), [r["z_local"] for r in got])
        med = {f: (np.median(v[2]) if v[2] else float("nan")) for f, v in level.items()}
        lines.append(
            f"| {mesh.split('.')[0]} | {config} | "
            f"{_fmt([min(mrms), max(mrms)] if mrms else [], 4)} ({'/'.join(reach)}) | "
            f"{_fmt([r['z_local'] for r in none])} | {_fmt([r['units_local'] for r in none], 0)} | "
            f"{_fmt([r['z_surface'] for r in none if r['z_surface'] is not None])} | "
            f"{level['crop30'][0]}/{level['crop30'][1]} | "
            f"{level['crop50'][0]}/{level['crop50'][1]} | "
            f"{med['crop30']:.2f} | {med['crop50']:.2f} | {med['noise0.1']:.2f} | "
            f"{med['simplify50']:.2f} |"
        )
    lines += ["", _paired(groups, baseline)]
    return "\n".join(lines)


def _paired(groups, baseline: str) -> str:
    """The paired change of the local z against ``baseline``: median over keys per attack,
    and over all crop rows the count that rose."""
    attacks = list(dict.fromkeys(a for cells in groups.values() for _, a in cells))
    lines = [
        f"| mesh | config (against {baseline}) | " + " | ".join(attacks) + " | crops rising |",
        "|---" * (len(attacks) + 3) + "|",
    ]
    for (mesh, config), cells in groups.items():
        base = groups.get((mesh, baseline))
        if config == baseline or base is None:
            continue
        pairs = {k: cells[k]["z_local"] - base[k]["z_local"] for k in cells if k in base}
        meds = []
        for attack in attacks:
            d = [v for k, v in pairs.items() if k[1] == attack]
            meds.append(f"{np.median(d):+.2f} ({sum(x > 0 for x in d)}/{len(d)})" if d else "-")
        crops = [v for k, v in pairs.items() if k[1].startswith("crop")]
        lines.append(
            f"| {mesh.split('.')[0]} | {config} | "
            + " | ".join(meds)
            + f" | {sum(x > 0 for x in crops)}/{len(crops)} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj,horse.ply")
    ap.add_argument("--keys", default="7,8,9", help="comma-separated keys")
    ap.add_argument("--parts", default="mark", help="mark, null (comma-separated)")
    ap.add_argument("--configs", default="today", help="config names (module docstring)")
    ap.add_argument("--attacks", default=",".join(DEFAULT_ATTACKS), help="local_triple_study's")
    ap.add_argument("--null-keys", type=int, default=2000)
    ap.add_argument(
        "--null-suspects", default="none", help=f"unmarked mesh after these ({NULL_SUSPECTS})"
    )
    ap.add_argument("--chunk", type=int, default=500)
    ap.add_argument("--baseline", default="today", help="the config --summarize pairs against")
    ap.add_argument("--smoke", action="store_true", help="spot, one key, two configs, 20 nulls")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--summarize", nargs="+", help="print the tables of these results files")
    args = ap.parse_args(argv)
    if args.summarize:
        print(summarize(args.summarize, args.baseline))
        return 0
    if args.smoke:
        args.meshes, args.keys, args.configs = "spot.obj", "7", ",".join(SMOKE_CONFIGS)
        args.attacks, args.parts, args.null_keys, args.chunk = (
            "none,crop30-x-low",
            "mark,null",
            20,
            10,
        )
    configs = args.configs.split(",")
    for config in configs:
        settings_of(config)  # fail before any work on a bad name
    result = {"args": vars(args), "mark": [], "null": []}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = {"mark": [], "null": []}

    def save(section):
        def write(rows):
            result[section] = done[section] + rows
            out.write_text(json.dumps(result, indent=1))

        return write

    for name in args.meshes.split(","):
        mesh = load(name)
        print(f"{name}: {mesh.n_vertices} vertices", flush=True)
        if "mark" in args.parts:
            keys = [int(k) for k in args.keys.split(",")]
            names = args.attacks.split(",")
            done["mark"] += part_mark(name, mesh, keys, configs, names, save("mark"))
        if "null" in args.parts:
            suspects = args.null_suspects.split(",")
            done["null"] += part_null(
                name, mesh, args.null_keys, configs, args.chunk, save("null"), suspects
            )
    out.write_text(json.dumps(result, indent=1))
    if done["mark"]:
        print(summarize([out], configs[0]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
