"""Added geometry against the default detector: detection rate, z and false alarms.

    python benchmarks/added_geometry.py [--keys 3] [--seeds 4] [--null-keys 400]

For each mesh (fish, dilo, stanford-bunny, horse; default embedding, keys 7, 8, ...):
attacks that add geometry to the marked mesh (one large triangle beside it, 50 random large
triangles, 50 triangles joining random vertices, a second mesh of 30 % of the vertex count
placed beside it), detected with the plain frame alone (``search="off"``, the detector before
the frame search) and with the default (``search="robust"``). Then false alarms with the
default: ``--null-keys`` wrong keys (the many-key path) on the unmarked and the marked mesh,
each untouched and under every attack. Prints progress; writes
benchmarks/results/added_geometry.json.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.detection.detect import IllConditionedAxisWarning

# the shared meshes sit beside the checkout (../shared/meshes), whatever its depth
MESHES = next(
    (
        p / "shared" / "meshes"
        for p in Path(__file__).resolve().parents
        if (p / "shared" / "meshes").is_dir()
    ),
    Path("shared/meshes"),
)
OUT = Path(__file__).resolve().parent / "results" / "added_geometry.json"
NAMES = ["fish.off", "dilo.off", "stanford-bunny.obj", "horse.ply"]
# the second mesh: another shared model, simplified to 30 % of the suspect's vertex count
OTHER = {
    "fish.off": "horse.ply",
    "dilo.off": "stanford-bunny.obj",
    "stanford-bunny.obj": "dilo.off",
    "horse.ply": "fish.off",
}


def attack_set(mesh: mm.Mesh, other: mm.Mesh, seed: int):
    return {
        "1 triangle": attacks.add_triangles(mesh, 1, 0.3, seed=seed),
        "50 triangles": attacks.add_triangles(mesh, 50, 0.3, seed=seed),
        "50 joined triangles": attacks.add_triangles(mesh, 50, 0.3, seed=seed, connected=True),
        "second mesh 30 %": attacks.add_mesh(mesh, other, offset=(0.6 + 0.1 * seed, 0.2, 0.0)),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--keys", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--null-keys", type=int, default=400)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: the bundled spot mesh "
        "(beside a copy of itself), one key, one seed, 4 null keys",
    )
    args = ap.parse_args()
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    warnings.simplefilter("ignore", IllConditionedAxisWarning)
    names, other_of = NAMES, {n: MESHES / o for n, o in OTHER.items()}
    if args.smoke:
        spot = str(mm.bundled_mesh_path())
        names, other_of = [spot], {spot: spot}
        args.keys, args.seeds, args.null_keys = 1, 1, 4
    rows, nulls = [], []
    for name in names:
        mesh = mm.load_mesh(MESHES / name)
        source = mm.load_mesh(other_of[name])
        keep = 0.3 * mesh.n_vertices / source.n_vertices
        other = attacks.simplify(source, 1.0 - keep) if keep < 1 else source
        for k in range(args.keys):
            key = 7 + k
            marked = mm.embed(mesh, key)
            t0 = time.perf_counter()
            base_off = mm.detect(marked, key, search="off")
            t1 = time.perf_counter()
            base_on = mm.detect(marked, key)
            t2 = time.perf_counter()
            rows.append(
                dict(
                    mesh=name,
                    key=key,
                    attack="none",
                    seed=0,
                    z_off=base_off.z,
                    z_on=base_on.z,
                    p_on=base_on.p_value,
                    frame=base_on.frame,
                    frames=base_on.frames_tested,
                    t_off=t1 - t0,
                    t_on=t2 - t1,
                )
            )
            for seed in range(args.seeds):
                for label, attacked in attack_set(marked, other, seed).items():
                    t0 = time.perf_counter()
                    off = mm.detect(attacked, key, search="off")
                    t1 = time.perf_counter()
                    on = mm.detect(attacked, key)
                    t2 = time.perf_counter()
                    rows.append(
                        dict(
                            mesh=name,
                            key=key,
                            attack=label,
                            seed=seed,
                            z_off=off.z,
                            z_on=on.z,
                            p_on=on.p_value,
                            frame=on.frame,
                            frames=on.frames_tested,
                            t_off=t1 - t0,
                            t_on=t2 - t1,
                        )
                    )
                    print(
                        f"{name} key {key} seed {seed} {label}: z plain {off.z:.2f} "
                        f"default {on.z:.2f} ({on.frame}, {on.frames_tested} frames)",
                        flush=True,
                    )
            if k == 0:
                wrong = range(10**6 + 1000 * len(nulls), 10**6 + 1000 * len(nulls) + args.null_keys)
                for origin, base in (("unmarked", mesh), ("marked", marked)):
                    cases = {"none": base, **attack_set(base, other, 0)}
                    for label, suspect in cases.items():
                        batch = mm.detect_many(suspect, wrong)
                        nulls.append(
                            dict(
                                mesh=name,
                                origin=origin,
                                attack=label,
                                p=batch.p_value.tolist(),
                                frames=batch.frames_tested,
                            )
                        )
                        print(
                            f"{name} null {origin} {label}: min p {batch.p_value.min():.3g}",
                            flush=True,
                        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(rows=rows, nulls=nulls), indent=1))
    summarise(rows, nulls, names)


def summarise(rows, nulls, names=NAMES) -> None:
    from meshmark_jax.detection.detect import z_threshold

    thr = z_threshold(1e-6)
    print(
        "\n| attack | mesh | trials | rate plain (1e-6) | rate default | mean z plain | "
        "mean z default | min z default |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for attack in dict.fromkeys(r["attack"] for r in rows):
        for name in names:
            sel = [r for r in rows if r["attack"] == attack and r["mesh"] == name]
            if not sel:
                continue
            zo = np.array([r["z_off"] for r in sel])
            zn = np.array([r["z_on"] for r in sel])
            print(
                f"| {attack} | {name} | {len(sel)} | {np.mean(zo >= thr):.2f} | "
                f"{np.mean(zn >= thr):.2f} | {zo.mean():.2f} | {zn.mean():.2f} | "
                f"{zn.min():.2f} |"
            )
    p = np.concatenate([np.asarray(n["p"]) for n in nulls])
    print(f"\nnull trials: {p.size}")
    for alpha in (1e-2, 1e-3, 1e-4):
        print(f"  alpha {alpha:g}: measured {np.mean(p <= alpha):.2e}")


if __name__ == "__main__":
    main()
