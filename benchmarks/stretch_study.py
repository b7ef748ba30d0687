"""Stretch study (issue 21): non-uniform scale and shear against the similarity frame.

Prototype only (the library is untouched). Two routes are measured:

* **Route 1, an affine-normalised carrier** ("affine"): whiten the mesh by its *volume*
  covariance (signed tetrahedra from the centroid: exactly affine-covariant, unlike the surface
  measure, whose area element changes with the normal under a stretch), then run today's
  scheme unchanged (surface-moment frame, polar intervals, detector) in the whitened
  coordinates. W(A X) = Q W(X) with Q orthogonal, so the whitened suspect is a rotation of the
  whitened original and today's frame (similarity-invariant) finds the mark. Embedding:
  ``Y = W^-1 embed(W X)``; detection: ``detect(W(Y'))`` with W from the suspect alone, one
  frame, so the p-value is as exact as today's.
* **Route 2, stretch corrections of today's carrier** ("theta" subcommand): how much of the
  polar-angle error a correction along the suspect's own principal axes can remove (an oracle
  over a grid of such corrections, the best one for each suspect), for random stretch axes.

Subcommands: ``tune`` (fish: whitening variants, eigen gaps, frame stability),
``theta`` (route 2 oracle), ``table`` (today vs route 1 over the attack grid), ``false``
(wrong keys), ``time``.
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

warnings.filterwarnings("ignore")
MESHES = Path("/work/shared/meshes")
OUT = Path(__file__).parent / "results"
T_HALF = np.radians(0.35)  # half an interval


# ----------------------------------------------------------------------------- attacks
def unit(rng):
    a = rng.standard_normal(3)
    return a / np.linalg.norm(a)


def stretch_matrix(s, a):
    return np.eye(3) + (s - 1.0) * np.outer(a, a)


def shear_matrix(g, n, d):
    d = d - (d @ n) * n
    d /= np.linalg.norm(d)
    return np.eye(3) + g * np.outer(d, n)  # v' = v + g (n.v) d


def linear(mesh, L):
    c = mesh.vertices.mean(axis=0)
    return Mesh((mesh.vertices - c) @ L.T + c, mesh.faces.copy())


def chain_attack(mesh, seed):
    m = attacks.similarity(mesh, seed=seed)
    m = attacks.simplify(m, 0.5)
    return attacks.noise(m, 0.1, seed=seed)


def attack_grid(n_axes, seed=0):
    """(name, L) pairs: scale 1.02/1.05/1.10 and shear 0.02/0.05 along random axes."""
    rng = np.random.default_rng(seed)
    out = []
    for s in (1.02, 1.05, 1.10):
        for i in range(n_axes):
            out.append((f"scale {s:.2f}", i, stretch_matrix(s, unit(rng))))
    for g in (0.02, 0.05):
        for i in range(n_axes):
            out.append((f"shear {g:.2f}", i, shear_matrix(g, unit(rng), unit(rng))))
    return out


# ----------------------------------------------------------------------------- route 1
def volume_moments(v, f, apex=None):
    """Volume, centroid and covariance of the solid bounded by the mesh (float64).

    Signed tetrahedra from ``apex`` (default: the vertex mean, itself affine-covariant);
    for a closed mesh the apex does not matter; for an open one (bunny) it closes the holes
    by cones, still affine-covariant.
    """
    v = np.asarray(v, np.float64)
    p = v.mean(axis=0) if apex is None else apex
    t = v[f] - p  # (F, 3, 3)
    det = np.einsum("fi,fi->f", t[:, 0], np.cross(t[:, 1], t[:, 2]))
    vol = det / 6.0
    total = vol.sum()
    s = t.sum(axis=1)  # apex is the origin of t
    centroid = (vol[:, None] * s).sum(0) / 4.0 / total
    outer = np.einsum("fki,fkj->fij", t, t) + np.einsum("fi,fj->fij", s, s)
    second = np.einsum("f,fij->ij", vol, outer) / 20.0 / total
    cov = second - np.outer(centroid, centroid)
    return total, centroid + p, cov


def surface_cov(v, f):
    v = np.asarray(v, np.float64)
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    s = tri.sum(1)
    c = (area[:, None] * s).sum(0) / (3 * area.sum())
    outer = np.einsum("fki,fkj->fij", tri, tri) + np.einsum("fi,fj->fij", s, s)
    second = np.einsum("f,fij->ij", area, outer) / (12 * area.sum())
    return c, second - np.outer(c, c)


def whitening(mesh, measure="volume"):
    """(W, c): x_white = W (x - c), W = C^-1/2 scaled to keep the size."""
    if measure == "volume":
        _, c, cov = volume_moments(mesh.vertices, mesh.faces)
    else:
        c, cov = surface_cov(mesh.vertices, mesh.faces)
    ev, U = np.linalg.eigh(cov)
    W = U @ np.diag(ev**-0.5) @ U.T * np.sqrt(ev.mean())
    return W, c


def to_white(mesh, measure="volume"):
    W, c = whitening(mesh, measure)
    return Mesh((mesh.vertices - c) @ W.T, mesh.faces.copy()), W, c


def embed_affine(mesh, key, measure="volume"):
    mw, W, c = to_white(mesh, measure)
    ew = mm.embed(mw, key)
    return Mesh(ew.vertices @ np.linalg.inv(W).T + c, mesh.faces.copy())


def detect_affine(mesh, key, measure="volume", search="robust"):
    mw, _, _ = to_white(mesh, measure)
    return mm.detect(mw, key, search=search)


def gap_of(mesh):
    ev = np.linalg.eigvalsh(surface_cov(mesh.vertices, mesh.faces)[1])
    return float((ev[2] - ev[1]) / ev[2])


# ----------------------------------------------------------------------------- helpers
def load(name):
    return mm.load_mesh(MESHES / name)


def dump(name, obj):
    OUT.mkdir(exist_ok=True)
    (OUT / name).write_text(json.dumps(obj, indent=1))
    print("wrote", OUT / name, flush=True)


def z_of(det):
    return round(float(det.z), 2)


# ----------------------------------------------------------------------------- tune
def cmd_tune(args):
    """Fish: eigen gap of the whitened frame, its stability, unattacked / attacked z."""
    m = load(args.mesh)
    rows = []
    for measure in ("volume", "surface"):
        mw, W, c = to_white(m, measure)
        row = dict(measure=measure, gap_plain=round(gap_of(m), 3), gap_white=round(gap_of(mw), 3))
        # frame stability: axis of the whitened suspect vs the whitened original (rotation-
        # corrected by the map itself: both in the original's whitened coordinates)
        fr0 = mm.canonical_frame(mw)
        for att in ("simplify", "noise", "chain"):
            if att == "simplify":
                a = attacks.simplify(m, 0.5)
            elif att == "noise":
                a = attacks.noise(m, 0.1, seed=1)
            else:
                a = attacks.noise(
                    attacks.simplify(
                        linear(m, stretch_matrix(1.1, unit(np.random.default_rng(3)))), 0.5
                    ),
                    0.1,
                    seed=1,
                )
                a_lin = stretch_matrix(1.1, unit(np.random.default_rng(3)))
            aw, W2, c2 = to_white(a, measure)
            fr1 = mm.canonical_frame(aw)
            # map the suspect's whitened axis back to the original's whitened coordinates
            if att == "chain":
                Q = W2 @ a_lin @ np.linalg.inv(W)  # whitened original -> whitened suspect
            else:
                Q = W2 @ np.linalg.inv(W)
            ax = np.linalg.solve(Q, fr1.axis)
            ax /= np.linalg.norm(ax)
            row[f"turn_{att}_deg"] = round(
                float(np.degrees(np.arccos(min(1, abs(ax @ fr0.axis))))), 3
            )
            q = Q / np.cbrt(np.linalg.det(Q))
            row[f"Q_nonortho_{att}"] = round(float(np.abs(q @ q.T - np.eye(3)).max()), 5)
        fr_today = mm.canonical_frame(m)
        a = attacks.simplify(m, 0.5)
        ax = mm.canonical_frame(a).axis
        row["turn_simplify_today_deg"] = round(
            float(np.degrees(np.arccos(min(1, abs(ax @ fr_today.axis))))), 3
        )
        print(row, flush=True)
        rows.append(row)
    # z: today vs affine, unattacked and stretched (1 key)
    zs = []
    for measure in ("volume", "surface"):
        w = embed_affine(m, 1, measure)
        z0 = z_of(detect_affine(w, 1, measure))
        zz = {"measure": measure, "unattacked": z0}
        for nm, i, L in attack_grid(2, seed=7):
            if i:
                continue
            s = linear(w, L)
            zz[nm] = z_of(detect_affine(s, 1, measure))
            zz[nm + " +chain"] = z_of(detect_affine(chain_attack(s, 5), 1, measure))
        print(zz, flush=True)
        zs.append(zz)
    dump(f"stretch_study-tune-{Path(args.mesh).stem}.json", dict(frames=rows, z=zs))


# ----------------------------------------------------------------------------- route 2 oracle
def frame_np(v, f):
    c, cov = surface_cov(v, f)
    ev, U = np.linalg.eigh(cov)
    return c, U, ev


def thetas(v, c, axis):
    x = v - c
    return np.arccos(np.clip(x @ axis / np.linalg.norm(x, axis=1), -1, 1))


def cmd_theta(args):
    """Polar-angle error of today's frame under a stretch, and after the best correction
    along the suspect's principal axes (oracle over a grid): the share of vertices that stay
    within half an interval (0.35 deg) of their original theta."""
    m = load(args.mesh)
    v0, f = m.vertices, m.faces
    c0, U0, _ = frame_np(v0, f)
    th0 = thetas(v0, c0, U0[:, 2])
    rng = np.random.default_rng(11)
    grid = np.arange(-0.12, 0.1201, args.step)
    rows = []
    for s in (1.02, 1.05, 1.10):
        for _ in range(args.axes):
            a = unit(rng)
            L = stretch_matrix(s, a)
            v = v0 @ L.T
            c, U, ev = frame_np(v, f)

            def err(th):
                d = np.abs(th - th0)
                d = np.minimum(d, np.abs(np.pi - th - th0))  # axis sign
                return float(np.mean(d < T_HALF)), float(np.degrees(np.sqrt(np.mean(d**2))))

            plain = err(thetas(v, c, U[:, 2]))
            best = (-1, None, None)
            for eu in grid:  # correction diag(1+eu, 1+ev, 1) in the suspect's principal frame
                for evv in grid:
                    M = U @ np.diag([1.0, 1 + evv, 1 + eu]) @ U.T
                    vc = v @ M.T
                    cc, Uc, _ = frame_np(vc, f)
                    e = err(thetas(vc, cc, Uc[:, 2]))
                    if e[0] > best[0]:
                        best = (e[0], e[1], (round(eu, 3), round(evv, 3)))
            # decomposition of the true correction in the suspect's principal frame
            Linv_s = U.T @ np.linalg.inv(L) @ U
            Linv_s /= np.cbrt(np.linalg.det(Linv_s))
            off = float(np.abs(Linv_s - np.diag(np.diag(Linv_s))).max())
            # the same oracle restricted to the axis alone (1 parameter)
            best1 = (-1, None)
            for eu in grid:
                M = U @ np.diag([1.0, 1.0, 1 + eu]) @ U.T
                vc = v @ M.T
                cc, Uc, _ = frame_np(vc, f)
                e = err(thetas(vc, cc, Uc[:, 2]))
                if e[0] > best1[0]:
                    best1 = e
            ang = float(np.degrees(np.arccos(abs(a @ U0[:, 2]))))
            row = dict(
                s=s,
                axis_to_principal_deg=round(ang, 1),
                in_tol_plain=round(plain[0], 3),
                rms_plain_deg=round(plain[1], 3),
                in_tol_best_axis=round(best1[0], 3),
                in_tol_best_diag=round(best[0], 3),
                rms_best_diag_deg=round(best[1], 3),
                best_diag=best[2],
                true_offdiag=round(off, 4),
            )
            print(row, flush=True)
            rows.append(row)
    dump(f"stretch_study-theta-{Path(args.mesh).stem}.json", rows)


# ----------------------------------------------------------------------------- table
def cmd_table(args):
    m = load(args.mesh)
    keys = [int(k) for k in args.keys.split(",")]
    grid = attack_grid(args.axes, seed=args.seed)
    rows = []
    for key in keys:
        marked = {"today": mm.embed(m, key), "affine": embed_affine(m, key)}
        det = {"today": lambda x, k: mm.detect(x, k), "affine": lambda x, k: detect_affine(x, k)}
        for route in ("today", "affine"):
            w = marked[route]
            dist = mm.metrics.mrms(m, w)
            rows.append(
                dict(
                    key=key,
                    route=route,
                    attack="none",
                    axis=-1,
                    chained=False,
                    z=z_of(det[route](w, key)),
                    mrms_pct=round(dist, 4),
                )
            )
            rows.append(
                dict(
                    key=key,
                    route=route,
                    attack="none",
                    axis=-1,
                    chained=True,
                    z=z_of(det[route](chain_attack(w, key), key)),
                )
            )
            for nm, i, L in grid:
                s = linear(w, L)
                rows.append(
                    dict(
                        key=key,
                        route=route,
                        attack=nm,
                        axis=i,
                        chained=False,
                        z=z_of(det[route](s, key)),
                    )
                )
                if i < args.chain_axes:
                    rows.append(
                        dict(
                            key=key,
                            route=route,
                            attack=nm,
                            axis=i,
                            chained=True,
                            z=z_of(det[route](chain_attack(s, 100 * key + i), key)),
                        )
                    )
            print(
                key,
                route,
                [r["z"] for r in rows if r["route"] == route and r["key"] == key],
                flush=True,
            )
        dump(f"stretch_study-table-{Path(args.mesh).stem}.json", rows)


# ----------------------------------------------------------------------------- false alarms
def cmd_false(args):
    """Wrong-key z of the affine carrier (one frame, plus today's robust candidates)."""
    m = load(args.mesh)
    w = embed_affine(m, 1)
    rng = np.random.default_rng(5)
    suspects = {
        "unattacked": w,
        "scale1.10+chain": chain_attack(linear(w, stretch_matrix(1.1, unit(rng))), 9),
        "original (unmarked)": m,
    }
    out = {}
    for nm, s in suspects.items():
        sw, _, _ = to_white(s)
        keys = list(range(1000, 1000 + args.n))
        b = mm.detect_many(sw, keys)
        z = np.asarray(b.z)
        out[nm] = dict(
            n=len(keys),
            max_z=round(float(z.max()), 2),
            mean_z=round(float(z.mean()), 3),
            sd_z=round(float(z.std()), 3),
            over_5_05=int((z > 5.05).sum()),
            frames_tested=int(b.frames_tested),
        )
        print(nm, out[nm], flush=True)
    dump(f"stretch_study-false-{Path(args.mesh).stem}.json", out)


def cmd_time(args):
    m = load(args.mesh)
    w0, w1 = mm.embed(m, 1), embed_affine(m, 1)
    out = {}
    for nm, fn in (("today", lambda: mm.detect(w0, 1)), ("affine", lambda: detect_affine(w1, 1))):
        fn()
        ts = []
        for _ in range(args.reps):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        out[nm] = round(float(np.median(ts)), 4)
    t = time.perf_counter()
    for _ in range(args.reps):
        to_white(w1)
    out["whitening_only"] = round((time.perf_counter() - t) / args.reps, 4)
    print(out)
    dump(f"stretch_study-time-{Path(args.mesh).stem}.json", out)


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("cmd", choices=["tune", "theta", "table", "false", "time"])
    p.add_argument("--mesh", default="fish.off")
    p.add_argument("--keys", default="1,2,3")
    p.add_argument("--axes", type=int, default=3)
    p.add_argument("--chain-axes", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n", type=int, default=200)
    p.add_argument("--reps", type=int, default=10)
    p.add_argument("--step", type=float, default=0.02)
    args = p.parse_args(argv)
    globals()[f"cmd_{args.cmd}"](args)


if __name__ == "__main__":
    sys.exit(main())
