"""Session 17: a detection-side band at the cut for the crop mode's local part.

``LocalUnits.cut_band`` = w and ``cut_loop`` = L (``carriers/local_cut.py``): the detector
leaves out of the local part's statistics (and of the residual's local mean) the vertices
within w x rho_i of a boundary loop at least L x median(rho) long. The embedding is
``crop.CROP_LOCAL``'s, unchanged; only the detection's settings vary. Parts (``--parts``):

* ``mark``: each mesh and key marked by the crop mode (``embed_report(..., carriers="crop")``;
  cached under ``--marked-dir`` as ``crop_mode_study`` saves them, ``{stem}-{key}.npz``),
  then the unattacked copy and crops of 10/30/50 % at the six axis ends shared out over keys
  (``crop_mode_study.key_attacks``), with ``--chains`` C the C chains a key of that function
  (crop 10 % + 50 % quadric + a similarity; none by default), and with ``--table`` the 50 %
  quadric and the 0.1 % noise rows. For each trial the pair is read once
  (``detect_pair_affine``) and the local part once per setting of ``--settings`` (the first
  is the baseline), each combined by the crop mode's own rule (``crop._combine``): the
  combined p and each local z.
  The key-independent passes (analysis, descriptor, centres, smoother) are shared by the
  settings of one trial (``SharedPasses``); ``--check`` recomputes the first crop's local z
  without that sharing and stops if they differ by more than 1e-4.
* ``null``: ``--null-keys`` wrong keys 10^7 + i, ``local.detect_local_many`` at each setting
  on the mesh unmarked and crop-marked (key 20), each cropped 30 % at x low: the rate of the
  local part's p <= 1e-2, 1e-3, 1e-4 (the band depends on the mesh alone, so the rates should
  sit at or under nominal).

A mesh named ``NAME@CROP`` (e.g. ``horse.ply@crop10-x-high``) is that shared mesh cropped
so before it is marked: a mesh with a long boundary of its own, as a scan's open rim, which
the band then also takes, unattacked.

Usage: ``python benchmarks/cut_band_study.py --meshes stanford-bunny.obj --keys 20,21,22
--settings 0:4,1:6 --marked-dir /tmp/marked``; ``--smoke``: the bundled spot, one key, the
unattacked copy and two crops, 20 wrong keys.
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

from crop_mode_study import key_attacks  # noqa: E402
from local_carrier_study import crops  # noqa: E402
from local_triple_study import ATTACKS, _plain  # noqa: E402
from local_triple_study import load as load_shared  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers import crop, local  # noqa: E402
from meshmark_jax.carriers.default import embed_report  # noqa: E402
from meshmark_jax.carriers.pair_affine import detect_pair_affine  # noqa: E402
from meshmark_jax.core.params import Params  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "cut_band_study.json"
LEVELS = (1e-2, 1e-3, 1e-4)
NULL_BASE = 10**7
#: the local module's key-independent passes that every setting of one trial shares
SHARED = ("analyse", "connectivity", "frames_at", "_smoother", "descriptor_radius", "_rim")


class SharedPasses:
    """Within ``with SharedPasses(mesh):``, the functions ``SHARED`` of ``carriers.local``
    return, for ``mesh`` itself, what their first call returned: none of them reads
    ``cut_band`` or ``cut_loop``, the only settings that differ between the study's rows."""

    def __init__(self, mesh):
        self.mesh, self.saved, self.memo = mesh, {}, {}

    def _wrap(self, name, fn):
        def shared(*args, **kwargs):
            if not args or args[0] is not self.mesh:
                return fn(*args, **kwargs)
            if name not in self.memo:
                self.memo[name] = fn(*args, **kwargs)
            return self.memo[name]

        return shared

    def __enter__(self):
        for name in SHARED:
            self.saved[name] = getattr(local, name)
            setattr(local, name, self._wrap(name, self.saved[name]))
        return self

    def __exit__(self, *exc):
        for name, fn in self.saved.items():
            setattr(local, name, fn)


def parse_settings(text: str, base=None):
    """``"w:L[:e],..."`` -> [(label, LocalUnits)], each ``base`` (``crop.CROP_LOCAL`` if None)
    with cut_band w, cut_loop L, and ``cut_either`` where ``:e`` follows (else the band
    alone)."""
    base = crop.CROP_LOCAL if base is None else base
    out = []
    for item in text.split(","):
        w, loop, *either = item.split(":")
        w, loop, both = float(w), float(loop), either == ["e"]
        label = f"w{w:g}-L{loop:g}" + ("-either" if both else "")
        units = dataclasses.replace(base, cut_band=w, cut_loop=loop, cut_either=both)
        out.append((label, units))
    return out


def load(name: str) -> mm.Mesh:
    """A shared mesh by file name, or ``NAME@CROP`` cropped first (module docstring)."""
    base, _, cut = name.partition("@")
    mesh = load_shared(base)
    return dict(crops([0.1, 0.3, 0.5]))[cut](mesh) if cut else mesh


def stem(name: str) -> str:
    """The cache's file stem of a mesh name: ``horse`` or ``horse@crop10-x-high``."""
    base, at, cut = name.partition("@")
    return Path(base).stem + at + cut


def marked_mesh(name, mesh, key, marked_dir):
    """The crop-marked mesh of ``key`` (cached as ``{stem}-{key}.npz`` in ``marked_dir``)."""
    path = Path(marked_dir) / f"{stem(name)}-{key}.npz" if marked_dir else None
    if path is not None and path.exists():
        data = np.load(path)
        return mm.Mesh(data["v"], data["f"]), None
    t0 = time.perf_counter()
    chosen = embed_report(mesh, key, carriers="crop")
    seconds = time.perf_counter() - t0
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, v=np.asarray(chosen.mesh.vertices), f=np.asarray(chosen.mesh.faces))
    return chosen.mesh, seconds


def trial_row(attacked, key, settings, params) -> dict:
    """The pair once, then each setting's local part and the combined p (module docstring)."""
    key = mm.Key.from_secret(key)
    t0 = time.perf_counter()
    pair = detect_pair_affine(attacked, key, params, search="robust")
    row = {"pair_p": float(pair.p_value), "pair_z": float(pair.z), "detect_s": {}}
    weights = crop._weights(None)
    with SharedPasses(attacked):
        for label, units in settings:
            got = local.detect_local(attacked, key, units, params, params.alpha)
            p, carrier, z, watermarked = crop._combine([pair, got], weights, params.alpha)
            row[label] = {
                "p": float(p),
                "z": float(z),
                "carrier": str(carrier),
                "watermarked": bool(watermarked),
                "local_p": float(got.p_value),
                "local_z": float(got.z),
                "local_units": int(got.n_intervals),
            }
    row["detect_s"] = time.perf_counter() - t0
    return row


def check_sharing(attacked, key, settings, params, row) -> None:
    """Stop if a setting's local z, read without ``SharedPasses``, differs from ``row``'s."""
    for label, units in settings:
        z = float(local.detect_local(attacked, key, units, params, params.alpha).z)
        if abs(z - row[label]["local_z"]) > 1e-4:
            raise SystemExit(f"sharing changed {label}'s local z: {row[label]['local_z']} vs {z}")
        print(f"  check {label}: local z {z:.4f} without sharing (same)", flush=True)


def part_mark(name, mesh, keys, settings, args, save):
    rows, params, checked = [], Params(), not args.check
    for index, key in enumerate(keys):
        marked, seconds = marked_mesh(name, mesh, key, args.marked_dir)
        trials = key_attacks(index, args.per_key, False, args.smoke, args.chains)
        if args.smoke:
            trials = trials[:3]
        trials += [(t, ATTACKS[t]) for t in ("simplify50", "noise0.1")] if args.table else []
        for attack, fn in trials:
            attacked = fn(marked)
            row = trial_row(attacked, key, settings, params)
            if not checked and attack.startswith("crop"):  # a trial with a cut
                check_sharing(attacked, key, settings, params, row)
                checked = True
            row.update(mesh=name, key=key, attack=attack, embed_s=seconds)
            rows.append(_plain(row))
            zs = " ".join(f"{label} {row[label]['local_z']:.2f}" for label, _ in settings)
            print(f"  key {key} {attack}: pair z {row['pair_z']:.2f} local z {zs}", flush=True)
            save(rows)
    return rows


def part_null(name, mesh, settings, args):
    """Wrong keys at each setting on the mesh unmarked and marked (key 20), cropped 30 %."""
    marked, _ = marked_mesh(name, mesh, 20, args.marked_dir)
    keys = [NULL_BASE + i for i in range(args.null_keys)]
    rows = []
    for suspect, m in (("unmarked", mesh), ("marked", marked)):
        cut = attacks.crop(m, 0.3, axis=0, side="low")
        with SharedPasses(cut):
            for label, units in settings:
                p = np.asarray(local.detect_local_many(cut, keys, units).p_value, np.float64)
                rates = {f"{level:g}": float(np.mean(p <= level)) for level in LEVELS}
                row = dict(mesh=name, suspect=suspect, setting=label, keys=len(keys), **rates)
                row["min_p"] = float(p.min())
                print(f"  null {suspect} {label}: {row}", flush=True)
                rows.append(row)
    return rows


def summarize(rows, settings) -> str:
    """Markdown: per attack class, the detections at 1e-6 and the median paired local z gain
    (each setting minus the baseline, the first setting)."""
    base = settings[0][0]
    lines = ["| attack | trials | " + " | ".join(s for s, _ in settings) + " |"]
    lines.append("|---" * (len(settings) + 2) + "|")
    classes = sorted({r["attack"].split("-")[0] for r in rows}, key=lambda c: (len(c), c))
    for c in classes:
        sel = [r for r in rows if r["attack"].split("-")[0] == c]
        cells = []
        for label, _ in settings:
            hits = sum(r[label]["p"] <= 1e-6 for r in sel)
            gain = np.median([r[label]["local_z"] - r[base]["local_z"] for r in sel])
            z = np.median([r[label]["local_z"] for r in sel])
            cells.append(f"{hits}/{len(sel)}, z {z:.2f} ({gain:+.2f})")
        lines.append(f"| {c} | {len(sel)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="stanford-bunny.obj", help="comma-separated meshes")
    ap.add_argument("--keys", default="20,21,22", help="comma-separated keys")
    ap.add_argument("--parts", default="mark", help="mark, null")
    ap.add_argument(
        "--settings",
        default="0:4,0.5:6,1:6,1.5:6",
        help="w:L[:e],... (first: baseline; :e reads both masks, cut_either)",
    )
    ap.add_argument("--per-key", type=int, default=2, help="crops a fraction and key")
    ap.add_argument("--table", action="store_true", help="mark: 50 %% quadric and noise rows")
    ap.add_argument("--chains", type=int, default=0, help="mark: chains a key (crop_mode_study)")
    ap.add_argument("--check", action="store_true", help="mark: check the sharing once")
    ap.add_argument("--null-keys", type=int, default=2000, help="null: wrong keys a suspect")
    ap.add_argument("--marked-dir", default=None, help="the crop-marked meshes' cache")
    ap.add_argument("--smoke", action="store_true", help="spot, one key, three rows, 20 nulls")
    ap.add_argument("--out", default=str(OUT))
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.smoke:
        args.meshes, args.keys, args.null_keys = "spot.obj", "20", 20
    settings = parse_settings(args.settings)
    keys = [int(k) for k in args.keys.split(",")]
    parts = args.parts.split(",")
    result = {"settings": [[s, dataclasses.asdict(u)] for s, u in settings], "argv": sys.argv}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save(section):
        def write(rows):
            result[section] = rows
            out.write_text(json.dumps(_plain(result), indent=1))

        return write

    mark, null = [], []
    for name in args.meshes.split(","):
        mesh = load(name)
        print(f"{name}: {mesh.n_vertices} vertices", flush=True)
        if "mark" in parts:
            before = list(mark)
            mark += part_mark(
                name, mesh, keys, settings, args, lambda r, b=before: save("mark")(b + r)
            )
        if "null" in parts:
            null += part_null(name, mesh, settings, args)
            save("null")(null)
    if mark:
        save("mark")(mark)
        print(summarize(mark, settings))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
