"""Issue 21, session 12: the pair with the whitened surface mark, measured as one call
(``carriers/pair_affine.py``: ``embed_pair_affine``, ``detect_pair_affine``,
``detect_pair_affine_many``) against the 0.4.0 default pair (``mm.embed`` / ``mm.detect``).

Parts (``--part``):

- ``chain``: keys; unattacked z, MRMS and the surface variant written; then stretch 1.05 /
  1.10 / shear 0.05 along random axes (seed ``100 + key``), rotation + 50 % simplification +
  0.1 % noise (``affine_frame_study.chain``, seed ``10 + key``): both pairs' combined z and
  decision at 1e-6, and the suspect's whitened gap (the detector's part choice).
- ``resample``: 50 % simplification, isotropic re-mesh 1x / 2x, re-scan, SDF 256^3
  (``attacks.resample``) on both pairs.
- ``null``: ``detect_pair_affine_many`` with 10,000 wrong keys on the marked mesh, the
  unmarked mesh and a stretched + chained copy.
- ``time``: ``detect_pair_affine`` against ``mm.detect(carriers="intervals")`` and
  ``mm.detect`` (warm, interleaved, median), on the pair-affine-marked mesh.

``--smoke``: the bundled spot, one key, one attack (seconds). Results JSON: benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import affine_frame_study as A  # noqa: E402  (stretch_matrix, shear_matrix, unit, linear, chain)
from stretch_surface_study import attack_grid, load, resamplings  # noqa: E402

import meshmark_jax as mm  # noqa: E402
from meshmark_jax.carriers.pair_affine import (  # noqa: E402
    detect_pair_affine,
    detect_pair_affine_many,
)
from meshmark_jax.carriers.pair_affine_embed import choose_pair_affine  # noqa: E402
from meshmark_jax.carriers.surface_affine import whitened_gaps  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
ALPHA = 1e-6


def gap_of(mesh) -> float:
    try:
        return float(whitened_gaps(mesh)[0])
    except mm.MeshmarkError:
        return 0.0


def marks(m, key) -> dict:
    """Both pairs of one key: the 0.4.0 default (``mm.embed_report``) and the pair with the
    whitened surface mark (``choose_pair_affine``), with their MRMS."""
    from meshmark_jax.carriers.default import embed_report
    from meshmark_jax.metrics.distortion import mrms

    t = time.perf_counter()
    default = embed_report(m, key)
    t_default = time.perf_counter() - t
    t = time.perf_counter()
    affine = choose_pair_affine(m, key)
    t_affine = time.perf_counter() - t
    return dict(
        default=default.mesh,
        affine=affine.mesh,
        info=dict(
            carriers_default=list(default.carriers),
            carriers_affine=list(affine.carriers),
            reach_default=default.reach,
            reach_affine=affine.reach,
            mrms_default=mrms(m, default.mesh),
            mrms_affine=mrms(m, affine.mesh),
            gap=affine.gap,
            embed_s_default=t_default,
            embed_s_affine=t_affine,
        ),
    )


def read(mesh, key) -> dict:
    """Both detectors on one suspect: combined z, decision, the part that gave p."""
    d = mm.detect(mesh, key)
    a = detect_pair_affine(mesh, key)
    return dict(
        z_default=float(d.z),
        det_default=bool(d.watermarked),
        carrier_default=d.carrier,
        surface_z_default=float(d.surface_z) if d.surface_z is not None else None,
        z_affine=float(a.z),
        det_affine=bool(a.watermarked),
        carrier_affine=a.carrier,
        parts_affine=int(a.carriers_tested),
        surface_z_affine=float(a.surface_z),
        suspect_gap=gap_of(mesh),
    )


def part_chain(name, keys, smoke) -> list:
    m, rows = load(name), []
    for key in keys:
        made = marks(m, key)
        base = dict(mesh=name, key=key, **made["info"])
        for mark in ("default", "affine"):
            rows.append(dict(base, mark=mark, attack="none", **read(made[mark], key)))
            print(rows[-1], flush=True)
        rng = np.random.default_rng(100 + key)
        for label, L in attack_grid(rng, smoke):
            for mark in ("default", "affine"):
                s = A.chain(A.linear(made[mark], L), 10 + key)
                rows.append(dict(base, mark=mark, attack=label + " + chain", **read(s, key)))
                print(rows[-1], flush=True)
    return rows


def part_resample(name, keys, smoke) -> list:
    m, rows = load(name), []
    for key in keys:
        made = marks(m, key)
        for label, fn in resamplings(smoke):
            for mark in ("default", "affine"):
                t = time.perf_counter()
                s = fn(made[mark])
                rows.append(
                    dict(
                        mesh=name,
                        key=key,
                        mark=mark,
                        attack=label,
                        attack_s=time.perf_counter() - t,
                        **read(s, key),
                    )
                )
                print(rows[-1], flush=True)
    return rows


def part_null(name, keys, smoke, n_wrong=10_000) -> list:
    m = load(name)
    n_wrong = 100 if smoke else n_wrong
    made = marks(m, keys[0])
    wrong = [1_000_000 + i for i in range(n_wrong)]  # integer keys: no KDF
    suspects = [("pair-affine mark", made["affine"]), ("unmarked", m)]
    if not smoke:
        L = A.stretch_matrix(1.10, A.unit(np.random.default_rng(7)))
        suspects.append(
            ("pair-affine mark, scale 1.10 + chain", A.chain(A.linear(made["affine"], L), 7))
        )
    rows = []
    for label, s in suspects:
        t = time.perf_counter()
        b = detect_pair_affine_many(s, wrong)
        p = np.asarray(b.p_value)
        rows.append(
            dict(
                mesh=name,
                suspect=label,
                n=n_wrong,
                seconds=time.perf_counter() - t,
                parts=int(b.carriers_tested),
                max_z=float(np.max(b.z)),
                false_alarms_at_alpha=int(np.sum(p <= ALPHA)),
                p_le_1e2=int(np.sum(p <= 1e-2)),
                p_le_1e3=int(np.sum(p <= 1e-3)),
                p_le_1e4=int(np.sum(p <= 1e-4)),
                carriers=sorted(set(np.asarray(b.carrier).tolist())),
            )
        )
        print(rows[-1], flush=True)
    return rows


def part_time(name, keys, smoke, repeats=9) -> list:
    m = load(name)
    key = keys[0]
    s = choose_pair_affine(m, key).mesh
    fns = dict(
        intervals=lambda: mm.detect(s, key, carriers="intervals"),
        mm_detect=lambda: mm.detect(s, key),
        pair_affine=lambda: detect_pair_affine(s, key),
        pair_affine_both=lambda: detect_pair_affine(s, key, surface="both"),
    )
    for fn in fns.values():
        fn()  # warm (compilations)
    times = {k: [] for k in fns}
    for _ in range(2 if smoke else repeats):  # interleaved
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in times.items()}
    row = dict(
        mesh=name,
        n_vertices=m.n_vertices,
        median_s=med,
        over_intervals={k: v / med["intervals"] for k, v in med.items()},
        over_mm_detect={k: v / med["mm_detect"] for k, v in med.items()},
    )
    print(row, flush=True)
    return [row]


PARTS = dict(chain=part_chain, resample=part_resample, null=part_null, time=part_time)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=sorted(PARTS), default="chain")
    ap.add_argument("--mesh", default="fish.off")
    ap.add_argument("--keys", default="1,2,3,4,5")
    ap.add_argument("--smoke", action="store_true", help="bundled spot, one key (seconds)")
    ap.add_argument("--out", default=None, help="JSON path (default under benchmarks/results)")
    args = ap.parse_args(argv)
    keys = [int(k) for k in args.keys.split(",")]
    mesh = "spot-bundled" if args.smoke else args.mesh
    keys = keys[:1] if args.smoke else keys
    rows = PARTS[args.part](mesh, keys, args.smoke)
    tag = f"{args.part}-{Path(mesh).stem}"
    out = Path(args.out) if args.out else OUT / f"pair_affine_study-{tag}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(part=args.part, mesh=mesh, rows=rows), indent=1, default=float))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
