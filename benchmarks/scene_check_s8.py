"""Scenes after the session-8 candidate change (parts under 1,000 vertices untested).

    python benchmarks/scene_check_s8.py [--keys 2] [--null-keys 2000]

``candidates.MIN_PART_VERTICES`` went from 500 to 1,000: the models that change are the
``X+k`` ones of ``scene_study.py`` (a model with k balls of 642 vertices inside its box),
whose balls were parts of their own. Re-run here with ``scene_study``'s own scenes and seeds:

- **Detection**: ``scene_study.trials`` for ``spot.obj+1``, ``bob.obj+2`` and
  ``rocker-arm.obj+1`` (``--keys`` keys each, 2, 5 and 10 models, both layouts): z, the named
  part and the frames tested, against the model's unattacked z alone.
- **False alarms**: ``scene_study.null_trials`` (``--null-keys`` wrong keys on each of its 6
  unmarked scenes) and the same on unmarked scenes holding ``bob.obj+2`` or ``spot.obj+1``
  (their balls, once parts, now untested), default ``mm.detect_many``.

Writes ``benchmarks/results/scene_check_s8.json``; ``--smoke``: one model, one key, 2-model
scenes, 100 null keys on each of its two scenes.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scene_study as S  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "scene_check_s8.json"
MULTI = ["spot.obj+1", "bob.obj+2", "rocker-arm.obj+1"]
LEVELS = S.NULL_LEVELS


def null_rows(models, names, sizes, keys: int, seed: int) -> list[dict]:
    """Wrong keys on unmarked scenes holding each of ``names`` (as ``null_trials`` builds)."""

    rows = []
    for a, name in enumerate(names):
        pool = [models[n] for n in S.FILLERS if n != name.split("+")[0]]
        for i, size in enumerate(sizes):
            for j, layout in enumerate(S.LAYOUTS):
                rng = np.random.default_rng([seed, 98, a, size, j])
                scene, _ = S.build_scene(models[name], pool, size, layout, rng)
                first = 5 * 10**7 + 10**6 * (3 * a + i) + 10**5 * j
                rows.append(S.null_row(scene, first, keys, size=size, layout=layout, model=name))
                print(f"null {name} {size} {layout}: {rows[-1]}", flush=True)
    return rows


def totals(rows: list[dict]) -> dict:
    out = {"trials": int(sum(r["keys"] for r in rows))}
    out |= {f"p<={x:g}": int(sum(r[f"p<={x:g}"] for r in rows)) for x in LEVELS}
    out["min_p"] = float(min(r["min_p"] for r in rows))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--keys", type=int, default=2)
    ap.add_argument("--null-keys", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    import meshmark_jax as mm

    warnings.simplefilter("ignore")
    models = {n: mm.load_mesh(S.MESHES / n) for n in S.FILLERS}
    for name in MULTI:
        base, count = name.split("+")
        models[name] = S.with_balls(models[base], int(count))
    if args.smoke:
        S.SIZES = (2,)
        marked, keys, null_keys = MULTI[1:2], 1, 100
    else:
        marked, keys, null_keys = MULTI, args.keys, args.null_keys
    rows, alone = S.trials(models, marked, keys, args.seed, None)
    for row in rows:
        row["z_drop"] = row["z_alone"] - row["z"]
    nulls = [] if args.smoke else S.null_trials(models, null_keys, args.seed)
    nulls += null_rows(models, ["bob.obj+2", "spot.obj+1"][: 1 if args.smoke else 2],
                       S.SIZES, null_keys, args.seed)  # fmt: skip
    result = dict(
        settings=vars(args) | {"out": str(args.out), "sizes": list(S.SIZES)},
        detection=dict(
            trials=len(rows),
            detected=int(sum(r["watermarked"] for r in rows)),
            named=int(sum(r["named"] for r in rows)),
            max_z_drop=float(max(r["z_drop"] for r in rows)),
            min_z=float(min(r["z"] for r in rows)),
        ),
        null_totals=totals(nulls),
        trials=rows,
        z_alone=alone,
        null=nulls,
    )
    args.out.parent.mkdir(exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, default=str))
    print(json.dumps(result["detection"]), json.dumps(result["null_totals"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
