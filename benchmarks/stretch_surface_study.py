"""Issue 21, session 11: a stretch-robust surface mark (``carriers/surface_affine.py``).

Parts (``--part``):

- ``diagnose``: after a stretch (alone, and with simplification 50 % + noise 0.1 % and no
  rotation, so the suspect stays in the marked mesh's coordinates), the plain surface mark's
  z in the suspect's own frame, in the *oracle* frame (the marked mesh's frame mapped through
  the stretch: centre A c, axes A u1, A u2 orthonormalised), and unstretched: what the frame
  costs and what the cells' geometry costs.
- ``cells``: lever (b), larger cells (``SurfaceCells(cell_deg=...)``), surface mark alone.
- ``chain``: the default pair's surface mark (plain frame) against the whitened surface mark
  (same interval part, same reach), unattacked z, MRMS, and the chain (stretch 1.05 / 1.10 /
  shear 0.05 along random axes, then rotation + 50 % simplification + 0.1 % noise).
- ``resample``: the issue-20 re-sampling attacks and 50 % simplification on both.
- ``null``: wrong keys on one mesh (``detect_surface_affine_many``: x once, one product).
- ``time``: ``detect_surface_affine`` and the pair's combined detection against ``mm.detect``.

``--smoke``: spot, one key, one attack, seconds. Results JSON: benchmarks/results/.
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

import meshmark_jax as mm  # noqa: E402
from meshmark_jax import attacks  # noqa: E402
from meshmark_jax.carriers import surface_stats  # noqa: E402
from meshmark_jax.carriers.pair_embed import PAIR_MAX_MRMS_PCT, PAIR_REACHES, pair_params  # noqa: E402
from meshmark_jax.carriers.surface import (  # noqa: E402
    detect_surface,
    embed_surface,
    score_surface,
    surface_displacement,
)
from meshmark_jax.carriers.surface_affine import (  # noqa: E402
    detect_surface_affine,
    detect_surface_affine_many,
    surface_affine_displacement,
    whitened_gaps,
)
from meshmark_jax.carriers.surface_cells import SurfaceCells, surface_labels_many  # noqa: E402
from meshmark_jax.core.mesh import Mesh  # noqa: E402
from meshmark_jax.core.score import z_from_p  # noqa: E402
from meshmark_jax.embedding.embed import embed as embed_intervals  # noqa: E402
from meshmark_jax.metrics.distortion import mrms  # noqa: E402

MESHES = Path(__file__).resolve().parents[1] / ".." / "shared" / "meshes"
OUT = Path(__file__).resolve().parent / "results"
DEFAULT_CELLS = SurfaceCells()


def load(name: str) -> Mesh:
    """A shared mesh by file name; ``spot-subdivided``: spot midpoint-subdivided once."""
    if name == "spot-bundled":
        return mm.load_mesh(Path(mm.__file__).parent / "data" / "spot.obj")
    if name != "spot-subdivided":
        return mm.load_mesh(MESHES / name)
    import trimesh

    spot = mm.load_mesh(MESHES / "spot.obj")
    return mm.make_mesh(*trimesh.remesh.subdivide(spot.vertices, spot.faces))


def attack_grid(rng, smoke):
    grid = [
        ("scale 1.05", A.stretch_matrix(1.05, A.unit(rng))),
        ("scale 1.10", A.stretch_matrix(1.10, A.unit(rng))),
        ("shear 0.05", A.shear_matrix(0.05, A.unit(rng), A.unit(rng))),
    ]
    return grid[1:2] if smoke else grid


def no_rotation_chain(mesh, seed):
    return attacks.noise(attacks.simplify(mesh, 0.5), 0.1, seed=seed)


# ----------------------------------------------------------------------------- diagnose


def oracle_z(suspect: Mesh, frame, labels, settings) -> float:
    """The surface z of ``suspect`` read in a given frame (mesh units) instead of its own."""
    unit, norm = surface_stats.unit_mesh(suspect)
    given = frame._replace(
        centre=(frame.centre - norm.offset) / norm.scale,
        eigenvalues=frame.eigenvalues / norm.scale**2,
    )
    own = surface_stats._normalised_frame
    surface_stats._normalised_frame = lambda *a, **k: given  # the study's oracle only
    try:
        found = surface_stats.unit_evidence(unit.vertices, unit.faces, norm, settings)
    finally:
        surface_stats._normalised_frame = own
    return float(score_surface(found, labels[None, :]).z[0])


def mapped_frame(frame, L, centre):
    """``frame`` mapped through ``x -> L (x - centre) + centre``."""
    u1 = L @ frame.axes[0]
    u1 /= np.linalg.norm(u1)
    u2 = L @ frame.axes[1]
    u2 -= (u2 @ u1) * u1
    u2 /= np.linalg.norm(u2)
    axes = np.stack([u1, u2, np.cross(u1, u2)])
    return frame._replace(centre=L @ (frame.centre - centre) + centre, axes=axes)


def part_diagnose(name, keys, smoke, settings=DEFAULT_CELLS) -> list:
    m, rows = load(name), []
    for key in keys:
        marked = embed_surface(m, key, settings)
        labels = surface_labels_many([key], settings)[0].astype(np.float64)
        frame = surface_stats.surface_frame(marked)
        z0 = float(detect_surface(marked, key, settings, search="off").z)
        rng = np.random.default_rng(100 + key)
        for label, L in attack_grid(rng, smoke):
            centre = marked.vertices.mean(axis=0)
            lin = A.linear(marked, L)
            for chained in (False, True):
                s = no_rotation_chain(lin, 10 + key) if chained else lin
                own = float(detect_surface(s, key, settings, search="off").z)
                oracle = oracle_z(s, mapped_frame(frame, L, centre), labels, settings)
                back = Mesh((s.vertices - centre) @ np.linalg.inv(L).T + centre, s.faces)
                undone = float(detect_surface(back, key, settings, search="off").z)
                sf = surface_stats.surface_frame(s)
                turn = A.turn_deg(sf.axes[0], mapped_frame(frame, L, centre).axes[0])
                rows.append(
                    dict(
                        mesh=name,
                        key=key,
                        attack=label,
                        chain=chained,
                        unattacked=z0,
                        own=own,
                        oracle_frame=oracle,
                        stretch_undone=undone,
                        axis_turn_deg=turn,
                    )
                )
                print(rows[-1], flush=True)
    return rows


def part_frame(name, keys, smoke, settings=DEFAULT_CELLS) -> list:
    """The whitened surface frame's stability: axes u1, u2 of the suspect's whitened mesh
    against the marked mesh's mapped by ``Q = W_s L W_x^-1`` (no rotation in the chain, so
    the suspect stays in the marked mesh's coordinates), degrees."""
    from meshmark_jax.detection.affine import whiten

    m, rows = load(name), []
    for key in keys:
        marked = Mesh(
            m.vertices + surface_affine_displacement(m, key, settings, min_gap=None), m.faces
        )
        wx, fx = whiten(marked)
        ax = surface_stats.surface_frame(wx).axes
        rng = np.random.default_rng(100 + key)
        for label, L in [("none", np.eye(3))] + attack_grid(rng, smoke):
            s = no_rotation_chain(A.linear(marked, L), 10 + key)
            ws, fs = whiten(s)
            q = fs.matrix @ L @ np.linalg.inv(fx.matrix)
            u, _, vt = np.linalg.svd(q)
            q = u @ vt  # the nearest rotation
            a_s = surface_stats.surface_frame(ws).axes
            turns = [A.turn_deg(a_s[k], q @ ax[k]) for k in range(2)]
            rows.append(
                dict(
                    mesh=name,
                    key=key,
                    attack=label + " + simplify + noise",
                    u1_turn_deg=turns[0],
                    u2_turn_deg=turns[1],
                )
            )
            print(rows[-1], flush=True)
    return rows


# ----------------------------------------------------------------------------- marks


def pair_marks(m: Mesh, key, settings=DEFAULT_CELLS, move="least", scale="plain") -> dict:
    """The default pair's interval part (its reach: the first of ``PAIR_REACHES`` that keeps
    the default pair within its MRMS budget), with the plain surface mark (= ``mm.embed``'s
    pair) and with the whitened surface mark; MRMS of each (% of the diagonal)."""
    for reach in PAIR_REACHES:
        inter = embed_intervals(m, key, pair_params(None, reach=reach), check=False)
        plain = Mesh(inter.vertices + surface_displacement(inter, key, settings), inter.faces)
        if mrms(m, plain) <= PAIR_MAX_MRMS_PCT:
            break
    white = surface_affine_displacement(inter, key, settings, move=move, scale=scale, min_gap=None)
    affine = Mesh(inter.vertices + white, inter.faces)
    return dict(
        reach=reach,
        intervals=inter,
        plain=plain,
        affine=affine,
        mrms_plain=mrms(m, plain),
        mrms_affine=mrms(m, affine),
    )


def pair_z(mesh: Mesh, key, settings=DEFAULT_CELLS) -> dict:
    """The interval part's, the plain surface part's and the whitened surface part's z and p
    on one suspect, and the combined z of the default pair (w = 1/2 each) and of a
    three-part pair (w = 1/3 each: intervals, plain surface, whitened surface)."""
    d_int = mm.detect(mesh, key, carriers="intervals")
    d_pl = detect_surface(mesh, key, settings)
    try:
        d_af = detect_surface_affine(mesh, key, settings)
        z_af, p_af = float(d_af.z), float(d_af.p_value)
    except mm.MeshmarkError:
        z_af, p_af = float("nan"), 1.0
    p = [float(d_int.p_value), float(d_pl.p_value), p_af]
    return dict(
        z_int=float(d_int.z),
        z_plain=float(d_pl.z),
        z_affine=z_af,
        z_pair_default=float(z_from_p(min(1.0, 2 * min(p[0], p[1])))),
        z_pair_affine=float(z_from_p(min(1.0, 2 * min(p[0], p[2])))),
        z_pair_three=float(z_from_p(min(1.0, 3 * min(p)))),
    )


def part_chain(name, keys, smoke, settings=DEFAULT_CELLS, move="least", scale="plain") -> list:
    m, rows = load(name), []
    gaps = whitened_gaps(m)
    for key in keys:
        made = pair_marks(m, key, settings, move, scale)
        base = dict(
            mesh=name,
            key=key,
            reach=made["reach"],
            gap=gaps.tolist(),
            mrms_plain=made["mrms_plain"],
            mrms_affine=made["mrms_affine"],
        )
        for mark in ("plain", "affine"):
            rows.append(dict(base, mark=mark, attack="none", **pair_z(made[mark], key, settings)))
            print(rows[-1], flush=True)
        rng = np.random.default_rng(100 + key)
        for label, L in attack_grid(rng, smoke):
            for mark in ("plain", "affine"):
                s = A.chain(A.linear(made[mark], L), 10 + key)
                rows.append(
                    dict(base, mark=mark, attack=label + " + chain", **pair_z(s, key, settings))
                )
                print(rows[-1], flush=True)
    return rows


def resamplings(smoke):
    out = [("simplify-50", lambda x: attacks.simplify(x, 0.5))]
    if smoke:
        return out
    return out + [
        ("remesh-1x", lambda x: attacks.remesh_isotropic(x, 1.0)),
        ("remesh-2x", lambda x: attacks.remesh_isotropic(x, 2.0)),
        ("rescan-2N-d9", lambda x: attacks.rescan(x, depth=9)),
        ("sdf-256", lambda x: attacks.sdf_extract(x, 256)),
    ]


def part_resample(name, keys, smoke, settings=DEFAULT_CELLS, move="least", scale="plain") -> list:
    m, rows = load(name), []
    for key in keys:
        made = pair_marks(m, key, settings, move, scale)
        for label, fn in resamplings(smoke):
            for mark in ("plain", "affine"):
                t = time.perf_counter()
                s = fn(made[mark])
                rows.append(
                    dict(
                        mesh=name,
                        key=key,
                        mark=mark,
                        attack=label,
                        attack_s=time.perf_counter() - t,
                        **pair_z(s, key, settings),
                    )
                )
                print(rows[-1], flush=True)
    return rows


# ----------------------------------------------------------------------------- null, time


def part_null(name, keys, smoke, settings=DEFAULT_CELLS, n_wrong=10_000) -> list:
    m = load(name)
    n_wrong = 200 if smoke else n_wrong
    made = pair_marks(m, keys[0], settings)
    wrong = [1_000_000 + i for i in range(n_wrong)]  # integer keys: no KDF
    rows = []
    suspects = [("affine mark", made["affine"]), ("unmarked", m)]
    if not smoke:
        rng = np.random.default_rng(7)
        L = A.stretch_matrix(1.10, A.unit(rng))
        suspects.append(
            ("affine mark, scale 1.10 + chain", A.chain(A.linear(made["affine"], L), 7))
        )
    for label, s in suspects:
        t = time.perf_counter()
        b = detect_surface_affine_many(s, wrong, settings)
        p = np.asarray(b.p_value)
        rows.append(
            dict(
                mesh=name,
                suspect=label,
                n=n_wrong,
                seconds=time.perf_counter() - t,
                max_z=float(np.max(b.z)),
                mean_z=float(np.mean(b.z)),
                sd_z=float(np.std(b.z)),
                p_le_1e2=int(np.sum(p <= 1e-2)),
                p_le_1e3=int(np.sum(p <= 1e-3)),
                p_le_1e4=int(np.sum(p <= 1e-4)),
                candidates=list(b.candidate_names),
            )
        )
        print(rows[-1], flush=True)
    return rows


def part_time(name, keys, smoke, settings=DEFAULT_CELLS, repeats=7) -> list:
    m = load(name)
    made = pair_marks(m, keys[0], settings)
    key, s = keys[0], made["affine"]
    fns = dict(
        mm_detect=lambda: mm.detect(s, key),
        surface_plain=lambda: detect_surface(s, key, settings),
        surface_affine=lambda: detect_surface_affine(s, key, settings),
    )
    for fn in fns.values():
        fn()  # warm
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
        ratio_three_part=(med["mm_detect"] + med["surface_affine"]) / med["mm_detect"],
    )
    print(row, flush=True)
    return [row]


PARTS = dict(
    diagnose=part_diagnose,
    frame=part_frame,
    chain=part_chain,
    resample=part_resample,
    null=part_null,
    time=part_time,
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=sorted(PARTS) + ["cells"], default="chain")
    ap.add_argument("--mesh", default="fish.off")
    ap.add_argument("--keys", default="1,2,3,4,5")
    ap.add_argument("--cell-deg", type=float, default=10.0)
    ap.add_argument("--move", choices=("least", "ray"), default="least")
    ap.add_argument("--scale", choices=("plain", "whitened"), default="plain")
    ap.add_argument("--smoke", action="store_true", help="spot, one key, one attack (seconds)")
    ap.add_argument("--out", default=None, help="JSON path (default under benchmarks/results)")
    args = ap.parse_args(argv)
    keys = [int(k) for k in args.keys.split(",")]
    mesh = "spot-bundled" if args.smoke else args.mesh
    keys = keys[:1] if args.smoke else keys
    settings = SurfaceCells(cell_deg=args.cell_deg)
    part = "diagnose" if args.part == "cells" else args.part
    kw = dict(settings=settings)
    if part in ("chain", "resample"):
        kw["move"], kw["scale"] = args.move, args.scale
    rows = PARTS[part](mesh, keys, args.smoke, **kw)
    tag = f"{args.part}-{Path(mesh).stem}-c{args.cell_deg:g}-{args.move}-{args.scale}"
    out = Path(args.out) if args.out else OUT / f"stretch_surface_study-{tag}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(part=args.part, mesh=mesh, rows=rows), indent=1, default=float))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
