"""The affine frame in the library (issue 21, session 7): ``Params(frame="affine")``.

Measured on meshes the frame was not tuned on (tuned on fish: the cone caps, the least
move of ``affine_embed.least_move``); default meshes stanford-bunny (open: holes in the base)
and horse (closed, elongated). Parts (``--parts``, comma-separated):

* ``stability``: the whitened frame's axis turn and centre shift under 25 % and 50 %
  simplification, noise 0.1 %, and stretch 1.10 + 50 % simplification + noise, mapped back
  to the whitened original (``Q = W_S L W_X^-1``), with the similarity frame's turn beside;
* ``mrms``: distortion and unattacked z of the similarity frame, the affine frame with the
  whitened-ray move (the prototype's) and with the least original move (the library's);
* ``table``: z after scale 1.02/1.05/1.10 and shear 0.02/0.05 along random axes, alone and
  chained with a random similarity, 50 % quadric simplification and noise 0.1 %, for marks
  made with ``frame="affine"``; beside each, the blind default detection and the two-frame
  Bonferroni candidate (similarity and affine, weights 1/2 each); and the same candidate's
  cost on similarity marks;
* ``false``: wrong keys with the affine frame (``detect_many``), counts at 1e-2/1e-3/1e-4;
* ``time``: ``detect`` warm, similarity vs affine, and the whitening alone;
* ``optimized`` (not in the default parts): ``method="optimized"`` in both frames at one
  MRMS budget (``--max-mrms``, ``--steps``).

``--smoke``: the bundled spot mesh, one key, one attack, 64 wrong keys (seconds).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.core.mesh import Mesh
from meshmark_jax.core.score import z_from_p
from meshmark_jax.detection.affine import whiten
from meshmark_jax.embedding.affine_embed import whitened_embedding

warnings.filterwarnings("ignore")
MESHES = Path("/work/shared/meshes")
OUT = Path(__file__).parent / "results"
SIM, AFF = mm.Params(), mm.Params(frame="affine")


def unit(rng):
    a = rng.standard_normal(3)
    return a / np.linalg.norm(a)


def stretch_matrix(s, a):
    return np.eye(3) + (s - 1.0) * np.outer(a, a)


def shear_matrix(g, n, d):
    d = d - (d @ n) * n
    return np.eye(3) + g * np.outer(d / np.linalg.norm(d), n)  # v' = v + g (n.v) d


def linear(mesh, L):
    c = mesh.vertices.mean(axis=0)
    return Mesh((mesh.vertices - c) @ L.T + c, mesh.faces.copy())


def chain(mesh, seed):
    m = attacks.similarity(mesh, seed=seed)
    return attacks.noise(attacks.simplify(m, 0.5), 0.1, seed=seed)


def attack_grid(n_axes, seed):
    rng = np.random.default_rng(seed)
    out = [
        (f"scale {s:.2f}", stretch_matrix(s, unit(rng)))
        for s in (1.02, 1.05, 1.10)
        for _ in range(n_axes)
    ]
    out += [
        (f"shear {g:.2f}", shear_matrix(g, unit(rng), unit(rng)))
        for g in (0.02, 0.05)
        for _ in range(n_axes)
    ]
    return out


def turn_deg(a, b):
    a, b = np.asarray(a) / np.linalg.norm(a), np.asarray(b) / np.linalg.norm(b)
    return float(np.degrees(np.arccos(min(1.0, abs(a @ b)))))


# ----------------------------------------------------------------------------- parts
def part_stability(m, args):
    white, fx = whiten(m)
    f0 = mm.canonical_frame(white)
    today0 = mm.canonical_frame(m)
    size = float(np.ptp(white.vertices, axis=0).max())
    L = stretch_matrix(1.10, unit(np.random.default_rng(3)))
    suspects = {
        "simplify 25%": (attacks.simplify(m, 0.25), np.eye(3)),
        "simplify 50%": (attacks.simplify(m, 0.5), np.eye(3)),
        "noise 0.1%": (attacks.noise(m, 0.1, seed=1), np.eye(3)),
        "scale 1.10 + simplify 50% + noise 0.1%": (
            attacks.noise(attacks.simplify(linear(m, L), 0.5), 0.1, seed=1),
            L,
        ),
    }
    rows = {
        "whitened_eigen_gap": round(float(mm.core.frame.eigen_gap(f0)), 4),
        "plain_eigen_gap": round(float(mm.core.frame.eigen_gap(today0)), 4),
    }
    for name, (s, lin) in suspects.items():
        ws, fs = whiten(s)
        # whitened original -> whitened suspect (the stretch is about the vertex mean)
        c = m.vertices.mean(axis=0)
        Q = fs.matrix @ lin @ np.linalg.inv(fx.matrix)
        q = Q / np.cbrt(np.linalg.det(Q))
        f1 = mm.canonical_frame(ws)
        back_axis = np.linalg.solve(Q, np.asarray(f1.axis))
        c_img = fs.apply((fx.invert(np.asarray(f0.center)[None]) - c) @ lin.T + c)[0]
        today1 = mm.canonical_frame(s)
        rows[name] = dict(
            axis_turn_deg=round(turn_deg(back_axis, f0.axis), 4),
            center_shift=round(float(np.linalg.norm(np.asarray(f1.center) - c_img)) / size, 6),
            q_off_orthogonal=float(f"{np.abs(q @ q.T - np.eye(3)).max():.2g}"),
            similarity_axis_turn_deg=round(
                turn_deg(np.linalg.solve(lin, np.asarray(today1.axis)), today0.axis), 4
            ),
        )
        print(name, rows[name], flush=True)
    return rows


def radial_affine(m, key):
    """The library's passes (each re-whitened) with the rule's moves along the whitened rays."""
    return whitened_embedding(m, AFF, lambda w, p, c, move: mm.embed(w, key, p, check=False))


def prototype_affine(m, key):
    """The stretch study's embedding: one whitening (the original's), whitened-ray moves."""
    white, frame = whiten(m)
    return Mesh(frame.invert(mm.embed(white, key, check=False).vertices), m.faces.copy())


def part_mrms(m, args):
    rows = []
    for key in args.keys:
        for name, fn, p in (
            ("similarity", lambda k: mm.embed(m, k), SIM),
            ("affine prototype: fixed W, ray move", lambda k: prototype_affine(m, k), AFF),
            ("affine, re-whitened, ray move", lambda k: radial_affine(m, k), AFF),
            ("affine, re-whitened, least move (library)", lambda k: mm.embed(m, k, AFF), AFF),
        ):
            e = fn(key)
            rows.append(
                dict(
                    key=key,
                    embedding=name,
                    z=round(mm.detect(e, key, p).z, 2),
                    mrms_pct=round(mm.metrics.mrms(m, e), 5),
                )
            )
            print(rows[-1], flush=True)
    return rows


def combined(d_sim, d_aff):
    """The two-frame candidate: weighted Bonferroni, weights 1/2 and 1/2 (exact)."""
    p = min(1.0, 2.0 * min(d_sim.p_value, d_aff.p_value))
    return float(z_from_p(p)), bool(p <= SIM.alpha and max(d_sim.n_intervals, d_aff.n_intervals))


def trial(s, key, **extra):
    d_aff, d_sim = mm.detect(s, key, AFF), mm.detect(s, key)
    zc, dc = combined(d_sim, d_aff)
    return dict(
        key=key,
        **extra,
        z_affine=round(d_aff.z, 2),
        det_affine=bool(d_aff.watermarked),
        z_blind_default=round(d_sim.z, 2),
        z_two_frame=round(zc, 2),
        det_two_frame=dc,
    )


def part_table(m, args):
    rows, cost = [], []
    grid = attack_grid(args.axes, args.seed)[: 1 if args.smoke else None]
    for key in args.keys:
        w = mm.embed(m, key, AFF)
        rows.append(trial(w, key, attack="none", chained=False))
        rows.append(trial(chain(w, key), key, attack="none", chained=True))
        for i, (name, L) in enumerate(grid):
            s = linear(w, L)
            rows.append(trial(s, key, attack=name, chained=False))
            rows.append(trial(chain(s, 100 * key + i), key, attack=name, chained=True))
        print(
            key,
            [(r["attack"], r["chained"], r["z_affine"]) for r in rows if r["key"] == key],
            flush=True,
        )
        # the candidate's cost on today's (similarity) marks
        ws = mm.embed(m, key)
        for chained in (False, True):
            s = chain(ws, key) if chained else ws
            d_sim, d_aff = mm.detect(s, key), mm.detect(s, key, AFF)
            cost.append(
                dict(
                    key=key,
                    chained=chained,
                    z_similarity=round(d_sim.z, 2),
                    z_two_frame=round(combined(d_sim, d_aff)[0], 2),
                )
            )
            print(cost[-1], flush=True)
    return dict(rows=rows, similarity_marks=cost, summary=summarise(rows))


def summarise(rows):
    out = {}
    for r in rows:
        k = f"{r['attack']}{' +chain' if r['chained'] else ''}"
        out.setdefault(k, []).append(r)
    table = {}
    for k, rs in out.items():
        z = np.array([r["z_affine"] for r in rs])
        table[k] = dict(
            n=len(rs),
            z_mean=round(float(z.mean()), 2),
            z_min=round(float(z.min()), 2),
            detected=sum(r["det_affine"] for r in rs),
            blind_default_mean=round(float(np.mean([r["z_blind_default"] for r in rs])), 2),
            two_frame_mean=round(float(np.mean([r["z_two_frame"] for r in rs])), 2),
            two_frame_detected=sum(r["det_two_frame"] for r in rs),
        )
    return table


def part_false(m, args):
    rng = np.random.default_rng(5)
    w = mm.embed(m, 1, AFF)
    suspects = {
        "affine mark (key 1), unattacked": w,
        "affine mark, scale 1.10 + chain": chain(linear(w, stretch_matrix(1.1, unit(rng))), 9),
        "unmarked original": m,
    }
    keys = list(range(10_000, 10_000 + args.n_keys))
    out = {}
    for name, s in suspects.items():
        t = time.perf_counter()
        b = mm.detect_many(s, keys, AFF)
        p = np.asarray(b.p_value)
        out[name] = dict(
            n=len(keys),
            seconds=round(time.perf_counter() - t, 2),
            max_z=round(float(np.max(b.z)), 2),
            mean_z=round(float(np.mean(b.z)), 3),
            sd_z=round(float(np.std(b.z)), 3),
            frames_tested=int(b.frames_tested),
            **{f"p<={a:g}": int(np.sum(p <= a)) for a in (1e-2, 1e-3, 1e-4)},
        )
        print(name, out[name], flush=True)
    return out


def part_time(m, args):
    e0, e1 = mm.embed(m, 1), mm.embed(m, 1, AFF)
    out = {}
    for name, fn in (
        ("similarity", lambda: mm.detect(e0, 1)),
        ("affine", lambda: mm.detect(e1, 1, AFF)),
        ("whitening only", lambda: whiten(e1)),
    ):
        fn()
        ts = []
        for _ in range(args.reps):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        out[name] = round(float(np.median(ts)), 4)
    out["ratio"] = round(out["affine"] / out["similarity"], 3)
    print(out, flush=True)
    return out


def part_optimized(m, args):
    """``method="optimized"`` in both frames at one budget (MRMS in the original space)."""
    from meshmark_jax.embedding.optimize import OptimizeConfig

    config = OptimizeConfig(max_mrms=args.max_mrms, steps=args.steps)
    out = []
    for name, p in (("similarity", SIM), ("affine", AFF)):
        t = time.perf_counter()
        try:
            e = mm.embed(m, 1, p, method="optimized", config=config)
            row = dict(
                frame=name,
                z=round(mm.detect(e, 1, p).z, 2),
                mrms_pct=round(mm.metrics.mrms(m, e), 5),
            )
        except mm.MeshmarkError as exc:  # the self-check refused: say so
            row = dict(frame=name, refused=str(exc)[:200])
        row.update(budget=args.max_mrms, steps=args.steps, seconds=round(time.perf_counter() - t))
        print(row, flush=True)
        out.append(row)
    return out


PARTS = {
    "stability": part_stability,
    "mrms": part_mrms,
    "table": part_table,
    "false": part_false,
    "time": part_time,
    "optimized": part_optimized,
}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--meshes", default="stanford-bunny.obj,horse.ply")
    p.add_argument("--parts", default="stability,mrms,table,false,time")
    p.add_argument("--max-mrms", type=float, default=0.02, help="optimized: the budget")
    p.add_argument("--steps", type=int, default=40, help="optimized: optax steps")
    p.add_argument("--keys", default="1,2,3")
    p.add_argument("--axes", type=int, default=2, help="random axes per attack and key")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-keys", type=int, default=10_000)
    p.add_argument("--reps", type=int, default=7)
    p.add_argument("--smoke", action="store_true")
    p.add_argument("--out", type=Path, help="one JSON for the whole run")
    args = p.parse_args(argv)
    args.keys = [int(k) for k in args.keys.split(",")]
    parts = args.parts.split(",")
    meshes = args.meshes.split(",")
    if args.smoke:
        meshes, parts, args.keys, args.axes, args.n_keys, args.reps = (
            ["spot"],
            ["mrms", "table", "false"],
            [1],
            1,
            64,
            1,
        )
    result = {}
    for name in meshes:
        m = mm.load_mesh(MESHES / name if name != "spot" else mm.bundled_mesh_path())
        result[name] = {}
        for part in parts:
            t = time.perf_counter()
            result[name][part] = PARTS[part](m, args)
            print(f"{name} {part}: {time.perf_counter() - t:.0f} s", flush=True)
            if args.out is None:
                OUT.mkdir(exist_ok=True)
                path = OUT / f"affine_frame_study-{part}-{Path(name).stem}.json"
                path.write_text(json.dumps(result[name][part], indent=1))
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
