"""Issue 21, session 13: the whitened pair over session 9's attack list, at session 9's keys.

The whitened pair (``carriers/pair_affine_embed.choose_pair_affine`` with its self-check, as
the default embedding calls it, and ``carriers/pair_affine.detect_pair_affine``, as the
default detector calls it) is measured on the attacks of session 9's pair table
(``surface_pair_session9.ALL_ATTACKS``: 50 % quadric simplification, 0.1 % noise, smoothing,
quantisation, re-mesh 1x / 2x, re-scan, SDF 256^3, the four kinds of added geometry,
similarity, crop 10 %) with the same keys (30000 + k) and the same attacked-copy recipes, so
each row sits beside the 0.4.0 pair's row of benchmarks/RESULTS-resampling.md ("The pair over
keys"). With ``--plain`` the 0.4.0 pair (``pair_embed.choose_pair`` + ``detect_either``) is
measured in the same run, on the same copies' recipes.

Run: ``nice -n 19 python benchmarks/default_affine_study.py --meshes bunny horse --keys 5``;
``--smoke``: the bundled spot, one key, three attacks (seconds). Results JSON:
benchmarks/results/default_affine_study-<tag>.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from surface_pair_session9 import (  # noqa: E402
    ALL_ATTACKS,
    SMOKE_ATTACKS,
    attacked_copies,
    load,
    other_mesh,
)

from meshmark_jax.carriers.combined import detect_either  # noqa: E402
from meshmark_jax.carriers.pair_affine import detect_pair_affine  # noqa: E402
from meshmark_jax.carriers.pair_affine_embed import choose_pair_affine  # noqa: E402
from meshmark_jax.carriers.pair_embed import choose_pair  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
ALPHA = 1e-6


def marks(mesh, key, plain: bool) -> dict:
    """``{name: (marked mesh, detector, embedding facts)}`` of the pairs measured."""
    out = {}
    t0 = time.perf_counter()
    chosen = choose_pair_affine(mesh, key)
    facts = dict(embed_s=time.perf_counter() - t0, reach=chosen.reach, gap=chosen.gap)
    facts.update(mrms_pct=chosen.mrms_pct, carriers=list(chosen.carriers))
    out["affine"] = (chosen.mesh, detect_pair_affine, facts)
    if plain:
        t0 = time.perf_counter()
        old = choose_pair(mesh, key)
        facts = dict(embed_s=time.perf_counter() - t0, reach=old.reach, mrms_pct=old.mrms_pct)
        facts["carriers"] = list(old.carriers)
        out["plain"] = (old.mesh, detect_either, facts)
    return out


def read(detector, copy, key) -> dict:
    t0 = time.perf_counter()
    hit = detector(copy, key)
    seconds = time.perf_counter() - t0
    if detector is detect_either:
        return dict(p=float(hit.p_value), z_surface=float(hit.surface.z), carrier=hit.carrier,
                    z_intervals=float(hit.intervals.z), seconds=seconds)  # fmt: skip
    return dict(p=float(hit.p_value), z=float(hit.z), z_surface=float(hit.surface_z),
                carrier=hit.carrier, parts=int(hit.carriers_tested), seconds=seconds)  # fmt: skip


def run(args) -> dict:
    names = SMOKE_ATTACKS[:3] if args.smoke else ALL_ATTACKS
    doc = {"args": vars(args), "alpha": ALPHA, "rows": []}
    for name in args.meshes:
        mesh = load(name)
        other = other_mesh(name, mesh)
        for k in range(args.keys):
            key = 30_000 + k
            for pair, (marked, detector, facts) in marks(mesh, key, args.plain).items():
                row = dict(mesh=name, key=key, pair=pair, **facts, attacks={})
                for label, copy in attacked_copies(marked, other, key, names):
                    if copy is not None:
                        row["attacks"][label] = read(detector, copy, key)
                        a = row["attacks"][label]
                        print(name, key, pair, label, f"S {a['z_surface']:.2f}",
                              f"p {a['p']:.1e}", a["carrier"], flush=True)  # fmt: skip
                doc["rows"].append(row)
                write(args, doc)
    return doc


def write(args, doc) -> None:
    path = Path(args.out) if args.out else RESULTS / f"default_affine_study-{args.tag}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1, default=_plain) + "\n")


def _plain(value):
    return value.tolist() if isinstance(value, np.ndarray | np.generic) else str(value)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", nargs="+", default=["bunny", "horse"])
    ap.add_argument("--keys", type=int, default=5)
    ap.add_argument("--plain", action="store_true", help="the 0.4.0 pair in the same run")
    ap.add_argument("--tag", default="run")
    ap.add_argument("--out", default=None)
    ap.add_argument("--smoke", action="store_true", help="spot, one key, three attacks")
    args = ap.parse_args(argv)
    if args.smoke:
        args.meshes, args.keys = ["spot-raw"], 1
    return run(args)


if __name__ == "__main__":
    main()
