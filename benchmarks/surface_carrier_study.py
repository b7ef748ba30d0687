"""Issue 20, second part: a surface-bound carrier (a prototype, not the library's scheme).

The library's mark lives at the vertex scale (benchmarks/RESULTS-resampling.md): the rule moves
single tail vertices, so re-meshing at twice the edge length, re-scanning and SDF extraction
average it away. This script prototypes a carrier that is a property of the *surface*:

* **Frame.** Surface moments in float64 (the library's formulas): centre c, principal axis
  u1 (largest eigenvalue), second axis u2 (middle eigenvalue), each signed by the third
  moment along it; u3 = u1 x u2. Spherical angles of a point x: theta = angle(x - c, u1),
  phi = atan2((x - c).u3, (x - c).u2).
* **Cells.** Bands of theta of width w (degrees); band k is cut in phi into
  n_k = floor(2 pi sin(theta_k) / w) cells of width 2 pi / n_k (about w wide on the sphere);
  bands with n_k < 4 (the polar caps, where phi is ill-defined) are not used. A cell's local
  coordinates are u, v in [-1/2, 1/2).
* **Carrier.** psi(u, v) = g(u) g(v) with g(u) = cos(2 pi u) + cos(4 pi u): g vanishes with
  its derivative at u = +-1/2 (so the field is C1 across cells), has zero mean, and g(u) g(v)
  is orthogonal (uniform measure) to every polynomial of total degree <= 3 in (u, v): the
  cell's mean radius, its tilt and its curvature (the shape) do not project onto it.
  rms(psi) = 1, peak 4.
* **Embedding.** Every vertex moves radially, x' = c + (r + delta(theta, phi)) r_hat, with
  delta = c_j psi_j(u, v) in the cell j it falls in: a continuous function of the direction,
  so any re-sampling of the marked surface inherits it (for a star-shaped part, the new
  surface's r at a direction is the old one plus delta). c_j = a l_j - kappa s_j(host)
  (kappa = 0: additive; kappa > 0: partial host cancellation, "ISS").
* **Statistic.** Per cell, the weighted least-squares coefficient s_j of psi_j in
  r ~ [1, u, v, u^2, uv, v^2, psi_j] over the cell's vertices, each weighted by the solid
  angle it subtends (a third of each adjacent face's A |n . r_hat| / r^2): a surface
  integral, not a vertex count, so density cancels. Radial embedding adds exactly c_j to
  s_j. Cells with fewer than ``MIN_SAMPLES`` vertices or under half their solid angle
  covered are not used (a function of the mesh only).
* **Score.** z = sum_j l_j x_j / sqrt(sum_j x_j^2), x_j a function of the mesh alone
  (``plain``: s_j; ``t``: s_j / sigma_j with sigma_j the cell's residual rms; ``huber``:
  s_j clipped at 2.5 x its median |s|; ``sign``). Labels l_j are fair coins from a
  SHAKE-256 stream of the key with its own domain, so given the mesh, sum l_j x_j is a
  Rademacher sum: p <= min(exp(-z^2/2), PINELIS_C (1 - Phi(z))) (score.py), exactly, and
  z <= sqrt(M) by Cauchy-Schwarz with M the cells used.

Parts (each writes ``benchmarks/results/surface_carrier_study-PART[-TAG].json``):

* ``probe``: frame stability (eigen-gaps, axis tilts under re-meshing), edge length in
  degrees, host statistics of the unmarked mesh per cell width: M, rms of s_j (the host
  interference, in % of the bbox diagonal), MRMS per unit amplitude.
* ``tune``: on the tuning mesh, cell widths x score variants x amplitudes -> MRMS, z
  unattacked and after the re-samplings.
* ``table``: the chosen design on the report mesh: MRMS, z unattacked and after each attack,
  wrong-key z (``--wrong`` keys) on the marked and every attacked mesh, the density row
  (re-mesh at 0.7-2.8 x edge), several amplitudes (the Pareto).
* ``pool``: rule embedding (``mm.embed``) then the surface carrier on top: both z and the
  pooled z after each attack.

Run: ``nice -n 10 python benchmarks/surface_carrier_study.py probe --meshes dilo bunny``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

import meshmark_jax as mm
from meshmark_jax import attacks as A
from meshmark_jax.core.keys import Key
from meshmark_jax.core.score import p_value_from_z, z_threshold
from meshmark_jax.metrics.report import distortion_report

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"
RESULTS = ROOT / "benchmarks" / "results"
MESHES = {
    "bunny": "stanford-bunny.obj",
    "horse": "horse.ply",
    "dilo": "dilo.off",
    "fish": "fish.off",
    "igea": "igea.ply",
}
KEY = "issue-20 surface carrier"
LABEL_DOMAIN = b"meshmark-jax/surface-carrier/labels/v0"
MIN_SAMPLES = 12
N_SAMPLES = 250_000
MIN_COVER = 0.5
VARIANTS = ("plain", "t", "huber", "sign")
Z_ALPHA = z_threshold(1e-6)
#: two frames tested (u2 and -u2): Bonferroni, alpha / 2 each
Z_ALPHA_SEARCH = z_threshold(0.5e-6)


# ------------------------------------------------------------------------------------------
# Frame


def _cubic_sum(f):
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    return a**3 + b**3 + c**3 + a * a * (b + c) + b * b * (a + c) + c * c * (a + b) + a * b * c


def frame3(mesh) -> dict:
    """Surface-moment frame in float64: centre, axes u1 u2 u3 (rows), eigenvalues (desc),
    eigen-gaps, the skewness along u1 and u2."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces)
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    s = tri.sum(axis=1)
    centre = (area[:, None] * s).sum(0) / (3 * total)
    outer = np.einsum("fki,fkj->fij", tri, tri) + np.einsum("fi,fj->fij", s, s)
    second = np.einsum("f,fij->ij", area, outer) / (12 * total)
    cov = second - np.outer(centre, centre)
    evals, evecs = np.linalg.eigh(cov)
    evals, evecs = evals[::-1], evecs[:, ::-1]
    axes, skew = [], []
    for k in range(2):
        ax = evecs[:, k]
        proj = (tri - centre) @ ax
        m3 = float((area * _cubic_sum(proj)).sum() / (10 * total))
        axes.append(ax if m3 >= 0 else -ax)
        skew.append(abs(m3) / evals[k] ** 1.5)
    u3 = np.cross(axes[0], axes[1])
    return {
        "centre": centre,
        "axes": np.stack([axes[0], axes[1], u3]),
        "evals": evals,
        "gap12": float((evals[0] - evals[1]) / evals[0]),
        "gap23": float((evals[1] - evals[2]) / evals[1]),
        "skew": skew,
    }


def angles(points: np.ndarray, fr: dict):
    p = np.asarray(points, np.float64) - fr["centre"]
    r = np.linalg.norm(p, axis=1)
    q = p @ fr["axes"].T
    theta = np.arccos(np.clip(q[:, 0] / np.maximum(r, 1e-300), -1, 1))
    phi = np.arctan2(q[:, 2], q[:, 1]) % (2 * np.pi)
    return r, theta, phi, p / np.maximum(r, 1e-300)[:, None]


def solid_angle_weights(mesh, centre) -> np.ndarray:
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces)
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # 2 A n
    x = tri.mean(axis=1) - centre
    rx = np.linalg.norm(x, axis=1)
    omega = 0.5 * np.abs(np.sum(cross * x, axis=1)) / np.maximum(rx, 1e-300) ** 3
    w = np.zeros(len(v))
    for k in range(3):
        w += np.bincount(f[:, k], weights=omega / 3, minlength=len(v))
    return w


# ------------------------------------------------------------------------------------------
# Cells, carrier, labels


class Grid:
    """theta bands of width ``w_deg``, each cut into about-square cells in phi."""

    def __init__(self, w_deg: float):
        self.w = math.radians(w_deg)
        nb = int(math.floor(math.pi / self.w))
        self.band_w = math.pi / nb
        centres = (np.arange(nb) + 0.5) * self.band_w
        n_phi = np.floor(2 * np.pi * np.sin(centres) / self.band_w).astype(int)
        n_phi[n_phi < 4] = 0
        self.n_phi = n_phi
        self.offset = np.concatenate([[0], np.cumsum(n_phi)])
        self.M = int(self.offset[-1])
        # the solid angle of each cell
        band_omega = (
            2 * np.pi * (np.cos(centres - self.band_w / 2) - np.cos(centres + self.band_w / 2))
        )
        self.cell_omega = np.concatenate(
            [np.full(n, band_omega[k] / n) for k, n in enumerate(n_phi) if n]
        )

    def locate(self, theta, phi):
        """Cell index (M = none) and local (u, v) in [-1/2, 1/2)."""
        kb = np.clip((theta / self.band_w).astype(int), 0, len(self.n_phi) - 1)
        u = theta / self.band_w - kb - 0.5
        n = self.n_phi[kb]
        x = phi / (2 * np.pi) * np.maximum(n, 1)
        ip = np.minimum(x.astype(int), np.maximum(n - 1, 0))
        v = x - ip - 0.5
        cell = np.where(n > 0, self.offset[kb] + ip, self.M)
        return cell, u, v


def g(u):
    return np.cos(2 * np.pi * u) + np.cos(4 * np.pi * u)


def psi(u, v):
    return g(u) * g(v)


def labels_of(key, m: int) -> np.ndarray:
    material = Key.from_secret(key).material
    raw = np.frombuffer(hashlib.shake_256(LABEL_DOMAIN + material).digest((m + 7) // 8), np.uint8)
    bits = np.unpackbits(raw)[:m]
    return 2.0 * bits - 1.0


def wrong_keys(n: int) -> list:
    return [Key.from_secret(10_000 + i) for i in range(n)]


# ------------------------------------------------------------------------------------------
# Statistic


def surface_samples(mesh, n: int, seed: int = 0):
    """``n`` area-uniform points on the surface and their faces' unit normals (seeded)."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces)
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    rng = np.random.default_rng(seed)
    face = rng.choice(len(f), size=n, p=area / area.sum())
    a, b = rng.random(n), rng.random(n)
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = tri[face]
    pts = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    normal = cross[face] / np.maximum(2 * area[face], 1e-300)[:, None]
    return pts, normal, float(area.sum())


def flipped(fr: dict) -> dict:
    """The frame with u2 (and so u3) negated: phi -> phi + pi."""
    return {**fr, "axes": fr["axes"] * np.array([[1.0], [-1.0], [-1.0]])}


def cell_stats(
    mesh, grid: Grid, fr: dict | None = None, order: int = 2, n_samples: int | None = None
) -> dict:
    """Per cell: s_j (coefficient of psi_j), sigma_j (residual rms), samples, cover.

    ``n_samples``: the surface's area-uniform points (default ``N_SAMPLES``; 0: the
    vertices, weighted by their share of the faces' solid angles)."""
    fr = fr or frame3(mesh)
    n_samples = N_SAMPLES if n_samples is None else n_samples
    if n_samples:
        pts, normal, area = surface_samples(mesh, n_samples)
        r, theta, phi, rhat = angles(pts, fr)
        w = (area / n_samples) * np.abs(np.sum(normal * rhat, axis=1)) / np.maximum(r, 1e-300) ** 2
    else:
        r, theta, phi, _ = angles(mesh.vertices, fr)
        w = solid_angle_weights(mesh, fr["centre"])
    cell, u, v = grid.locate(theta, phi)
    cols = [np.ones_like(u)]
    if order >= 1:
        cols += [u, v]
    if order >= 2:
        cols += [u * u, u * v, v * v]
    cols.append(psi(u, v))
    X = np.stack(cols, axis=1)
    p = X.shape[1]
    M = grid.M
    ok = cell < M
    c, X, r, w = cell[ok], X[ok], r[ok], w[ok]
    XtX = np.zeros((M, p, p))
    Xty = np.zeros((M, p))
    for a in range(p):
        Xty[:, a] = np.bincount(c, weights=w * X[:, a] * r, minlength=M)
        for b in range(a, p):
            XtX[:, a, b] = XtX[:, b, a] = np.bincount(c, weights=w * X[:, a] * X[:, b], minlength=M)
    count = np.bincount(c, minlength=M)
    wsum = XtX[:, 0, 0]
    cover = wsum / grid.cell_omega
    use = (count >= MIN_SAMPLES) & (cover >= MIN_COVER)
    reg = 1e-12 * np.eye(p) * np.maximum(wsum, 1e-300)[:, None, None]
    beta = np.zeros((M, p))
    beta[use] = np.linalg.solve(XtX[use] + reg[use], Xty[use][..., None])[..., 0]
    resid = r - np.sum(X * beta[c], axis=1)
    rss = np.bincount(c, weights=w * resid * resid, minlength=M)
    sigma = np.sqrt(rss / np.maximum(wsum, 1e-300))
    return {"s": beta[:, -1], "sigma": sigma, "use": use, "count": count, "cover": cover}


def both_signs(mesh, grid: Grid, **kw) -> list[dict]:
    """``cell_stats`` in the frame and with u2 negated (the detector tests both)."""
    fr = frame3(mesh)
    return [cell_stats(mesh, grid, fr, **kw), cell_stats(mesh, grid, flipped(fr), **kw)]


def per_cell_x(stats: dict, variant: str) -> np.ndarray:
    s, use = stats["s"], stats["use"]
    x = np.where(use, s, 0.0)
    if variant == "t":
        sig = stats["sigma"]
        floor = np.median(sig[use]) * 0.1 if use.any() else 1.0
        x = np.where(use, s / np.maximum(sig, floor), 0.0)
    elif variant == "huber":
        k = 2.5 * np.median(np.abs(s[use])) if use.any() else 1.0
        x = np.where(use, np.clip(s, -k, k), 0.0)
    elif variant == "sign":
        x = np.where(use, np.sign(s), 0.0)
    return x


def z_score(x: np.ndarray, labels: np.ndarray) -> float:
    den = math.sqrt(float(np.sum(x * x)))
    return float(np.sum(labels * x) / den) if den > 0 else 0.0


def scores(stats, labels: np.ndarray, variants=VARIANTS) -> dict:
    """z of each variant; ``stats`` a list (the frame search): the largest z of the list."""
    stats = stats if isinstance(stats, list) else [stats]
    return {v: max(z_score(per_cell_x(st, v), labels) for st in stats) for v in variants}


def wrong_z(stats, keys, variant: str) -> dict:
    stats = stats if isinstance(stats, list) else [stats]
    xs = [per_cell_x(st, variant) for st in stats]
    zs = np.array([max(z_score(x, labels_of(k, len(x))) for x in xs) for k in keys])
    return {
        "max": float(zs.max()),
        "min": float(zs.min()),
        "mean": float(zs.mean()),
        "sd": float(zs.std()),
        "n": len(zs),
        "above_alpha": int((zs >= Z_ALPHA_SEARCH).sum()),
    }


# ------------------------------------------------------------------------------------------
# Embedding


def embed(mesh, key, grid: Grid, amplitude: float, kappa: float = 0.0, order: int = 2):
    """Radial displacement c_j psi_j; ``amplitude`` in units of the bbox diagonal."""
    fr = frame3(mesh)
    diag = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    labels = labels_of(key, grid.M)
    c = amplitude * diag * labels
    if kappa:
        host = cell_stats(mesh, grid, fr, order)
        c = c - kappa * np.where(host["use"], host["s"], 0.0)
    r, theta, phi, rhat = angles(mesh.vertices, fr)
    cell, u, v = grid.locate(theta, phi)
    delta = np.where(cell < grid.M, np.append(c, 0.0)[cell] * psi(u, v), 0.0)
    out = fr["centre"] + (r + delta)[:, None] * rhat
    return mm.Mesh(out, np.asarray(mesh.faces).copy()), labels


def load(name: str):
    return mm.load_mesh(SHARED / MESHES[name])


def diag_of(mesh) -> float:
    return float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))


def mean_edge(mesh) -> float:
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())


def resamplings(sdf: int = 256):
    return [
        ("remesh-1x", lambda m: A.remesh_isotropic(m, 1.0)),
        ("remesh-2x", lambda m: A.remesh_isotropic(m, 2.0)),
        ("rescan-2N-d9", lambda m: A.rescan(m, n_samples=2 * m.n_vertices, depth=9)),
        (f"sdf-{sdf}", lambda m: A.sdf_extract(m, sdf)),
    ]


def other_attacks():
    return [
        ("simplify-50", lambda m: A.simplify(m, 0.5)),
        ("noise-0.3", lambda m: A.noise(m, 0.3, seed=1)),
        ("noise-0.5", lambda m: A.noise(m, 0.5, seed=1)),
    ]


def tilt(a, b) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)))))


def frame_change(fr0: dict, fr1: dict) -> dict:
    return {
        "tilt_u1_deg": tilt(fr0["axes"][0], fr1["axes"][0]),
        "tilt_u2_deg": tilt(fr0["axes"][1], fr1["axes"][1]),
        "u2_sign_flip": bool(fr0["axes"][1] @ fr1["axes"][1] < 0),
        "u1_sign_flip": bool(fr0["axes"][0] @ fr1["axes"][0] < 0),
    }


# ------------------------------------------------------------------------------------------
# Parts


def part_probe(names, widths) -> list[dict]:
    rows = []
    for name in names:
        mesh = load(name)
        fr = frame3(mesh)
        diag = diag_of(mesh)
        r = np.linalg.norm(mesh.vertices - fr["centre"], axis=1)
        edge = mean_edge(mesh)
        row = {
            "mesh": name,
            "n_vertices": mesh.n_vertices,
            "gap12": fr["gap12"],
            "gap23": fr["gap23"],
            "skew": fr["skew"],
            "edge_deg": math.degrees(edge / float(np.median(r))),
            "edge_pct_diag": 100 * edge / diag,
        }
        t0 = time.perf_counter()
        re2 = A.remesh_isotropic(mesh, 2.0)
        row["remesh2x_frame"] = frame_change(fr, frame3(re2))
        row["remesh2x_s"] = round(time.perf_counter() - t0, 1)
        print(
            name,
            {k: row[k] for k in ("gap12", "gap23", "skew", "edge_deg")},
            row["remesh2x_frame"],
            flush=True,
        )
        row["widths"] = {}
        for w in widths:
            grid = Grid(w)
            st = cell_stats(mesh, grid, fr)
            st2 = cell_stats(re2, grid, frame3(re2))
            use = st["use"]
            both = use & st2["use"]
            marked, _ = embed(mesh, KEY, grid, 1e-3)
            dr = distortion_report(mesh, marked)
            item = {
                "M_grid": grid.M,
                "M_used": int(use.sum()),
                "host_rms_s_pct": 100 * float(np.sqrt(np.mean(st["s"][use] ** 2))) / diag,
                "host_median_abs_s_pct": 100 * float(np.median(np.abs(st["s"][use]))) / diag,
                "host_corr_remesh2x": float(np.corrcoef(st["s"][both], st2["s"][both])[0, 1]),
                "host_change_remesh2x_rms_pct": 100
                * float(np.sqrt(np.mean((st["s"][both] - st2["s"][both]) ** 2)))
                / diag,
                "mrms_pct_per_0.1pct_amplitude": dr["mrms_pct"],
                "median_samples": float(np.median(st["count"][use])),
            }
            row["widths"][str(w)] = item
            print(name, w, item, flush=True)
        rows.append(row)
    return rows


def evaluate(mesh, marked, labels, grid, attacks, variants, keys=(), wrong_variant=None) -> dict:
    """z (each variant) unattacked and after each attack; wrong-key z of one variant."""
    fr0 = frame3(marked)
    st = both_signs(marked, grid)
    out = {"unattacked": {"z": scores(st, labels, variants), "M": int(st[0]["use"].sum())}}
    if keys:
        out["unattacked"]["wrong"] = wrong_z(st, keys, wrong_variant)
    for name, fn in attacks:
        t0 = time.perf_counter()
        att = fn(marked)
        sec = time.perf_counter() - t0
        fr1 = frame3(att)
        st1 = both_signs(att, grid)
        item = {
            "z": scores(st1, labels, variants),
            "M": int(st1[0]["use"].sum()),
            "n_vertices": att.n_vertices,
            "attack_s": round(sec, 1),
            **frame_change(fr0, fr1),
        }
        if keys:
            item["wrong"] = wrong_z(st1, keys, wrong_variant)
        out[name] = item
        print(
            "   ",
            name,
            {k: round(v, 2) for k, v in item["z"].items()},
            f"M={item['M']}",
            f"tilt u1 {item['tilt_u1_deg']:.3f} u2 {item['tilt_u2_deg']:.3f}",
            f"wrong max {item['wrong']['max']:.2f}" if keys else "",
            f"{sec:.0f}s",
            flush=True,
        )
    return out


def part_tune(name, widths, amplitudes, kappa, sdf) -> list[dict]:
    mesh = load(name)
    rows = []
    for w in widths:
        grid = Grid(w)
        for a in amplitudes:
            marked, labels = embed(mesh, KEY, grid, a, kappa)
            dr = distortion_report(mesh, marked)
            print(
                name, f"w={w} a={a} kappa={kappa} M={grid.M} mrms={dr['mrms_pct']:.4f}", flush=True
            )
            row = {
                "mesh": name,
                "w_deg": w,
                "amplitude": a,
                "kappa": kappa,
                "M_grid": grid.M,
                "mrms_pct": dr["mrms_pct"],
                "hausdorff_pct": dr["hausdorff_pct"],
            }
            row.update(evaluate(mesh, marked, labels, grid, resamplings(sdf), VARIANTS))
            rows.append(row)
    return rows


def part_table(name, w, amplitudes, kappa, variant, sdf, n_wrong, density) -> list[dict]:
    mesh = load(name)
    grid = Grid(w)
    keys = wrong_keys(n_wrong)
    rows = []
    unmarked = both_signs(mesh, grid)
    base = {
        "unmarked_true_key_z": scores(unmarked, labels_of(KEY, grid.M)),
        "unmarked_wrong": wrong_z(unmarked, keys, variant),
    }
    print(name, "unmarked", base, flush=True)
    for i, a in enumerate(amplitudes):
        marked, labels = embed(mesh, KEY, grid, a, kappa)
        dr = distortion_report(mesh, marked)
        print(name, f"w={w} a={a} kappa={kappa} M={grid.M} mrms={dr['mrms_pct']:.4f}", flush=True)
        row = {
            "mesh": name,
            "n_vertices": mesh.n_vertices,
            "w_deg": w,
            "amplitude": a,
            "kappa": kappa,
            "variant": variant,
            "M_grid": grid.M,
            "mrms_pct": dr["mrms_pct"],
            "hausdorff_pct": dr["hausdorff_pct"],
            **base,
        }
        row.update(
            evaluate(
                mesh,
                marked,
                labels,
                grid,
                resamplings(sdf) + other_attacks(),
                VARIANTS,
                keys,
                variant,
            )
        )
        if density and i == 0:
            zs, counts = {v: [] for v in VARIANTS}, []
            for scale in (0.7, 1.0, 1.4, 2.0, 2.8):
                att = A.remesh_isotropic(marked, scale)
                sc = scores(both_signs(att, grid), labels)
                for v in VARIANTS:
                    zs[v].append(sc[v])
                counts.append(att.n_vertices)
                print(
                    "    density",
                    scale,
                    att.n_vertices,
                    {k: round(x, 2) for k, x in sc.items()},
                    flush=True,
                )
            row["density"] = {
                "scales": [0.7, 1.0, 1.4, 2.0, 2.8],
                "n_vertices": counts,
                "z": zs,
                "spread": {v: max(zs[v]) - min(zs[v]) for v in VARIANTS},
                "sd": {v: float(np.std(zs[v])) for v in VARIANTS},
            }
        rows.append(row)
    return rows


def part_pool(name, w, amplitude, kappa, variant, sdf) -> list[dict]:
    """Rule embedding first (mm.embed, default Params), then the surface carrier on top."""
    mesh = load(name)
    grid = Grid(w)
    params = mm.Params()
    rule = mm.embed(mesh, KEY, params, check=False)
    both, labels = embed(rule, KEY, grid, amplitude, kappa)
    row = {
        "mesh": name,
        "w_deg": w,
        "amplitude": amplitude,
        "kappa": kappa,
        "variant": variant,
        "mrms_rule_pct": distortion_report(mesh, rule)["mrms_pct"],
        "mrms_both_pct": distortion_report(mesh, both)["mrms_pct"],
    }
    print(name, row, flush=True)
    for attack, fn in [("unattacked", lambda m: m)] + resamplings(sdf) + other_attacks()[:1]:
        att = fn(both)
        det = mm.detect(att, KEY, params, search="off")
        z_rule = float(det.z)
        z_surf = scores(both_signs(att, grid), labels, (variant,))[variant]
        # pooled with equal weights on the two normalised sums (mesh-only weights): exact null
        z_pool = (z_rule + z_surf) / math.sqrt(2.0)
        row[attack] = {
            "z_rule": z_rule,
            "z_surface": z_surf,
            "z_pooled": z_pool,
            "p_pooled": float(p_value_from_z(z_pool)),
        }
        print(
            "   ",
            attack,
            {k: round(v, 2) for k, v in row[attack].items() if k != "p_pooled"},
            flush=True,
        )
    return [row]


def part_keys(name, w, amplitude, kappa, variant, n_keys) -> list[dict]:
    """TPR proxy: ``n_keys`` true keys, each embedded and attacked (re-mesh 2x, re-scan)."""
    mesh = load(name)
    grid = Grid(w)
    rows = []
    for i in range(n_keys):
        key = Key.from_secret(20_000 + i)
        marked, labels = embed(mesh, key, grid, amplitude, kappa)
        row = {
            "key": 20_000 + i,
            "unattacked": scores(both_signs(marked, grid), labels, (variant,))[variant],
        }
        for attack, fn in resamplings()[1:]:
            row[attack] = scores(both_signs(fn(marked), grid), labels, (variant,))[variant]
        print(row, flush=True)
        rows.append(row)
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", choices=("probe", "tune", "table", "pool", "keys"))
    parser.add_argument("--meshes", nargs="+", default=["dilo"], choices=sorted(MESHES))
    parser.add_argument("--widths", nargs="+", type=float, default=[6.0, 8.0, 10.0])
    parser.add_argument("--amplitudes", nargs="+", type=float, default=[2.5e-4])
    parser.add_argument("--kappa", type=float, default=0.0)
    parser.add_argument("--variant", default="plain", choices=VARIANTS)
    parser.add_argument("--sdf", type=int, default=256)
    parser.add_argument("--wrong", type=int, default=200)
    parser.add_argument("--density", action="store_true")
    parser.add_argument("--tag", default="")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    if args.part == "probe":
        rows = part_probe(args.meshes, args.widths)
    elif args.part == "tune":
        rows = part_tune(args.meshes[0], args.widths, args.amplitudes, args.kappa, args.sdf)
    elif args.part == "table":
        rows = part_table(
            args.meshes[0],
            args.widths[0],
            args.amplitudes,
            args.kappa,
            args.variant,
            args.sdf,
            args.wrong,
            args.density,
        )
    elif args.part == "keys":
        rows = part_keys(
            args.meshes[0], args.widths[0], args.amplitudes[0], args.kappa, args.variant, args.wrong
        )
    else:
        rows = part_pool(
            args.meshes[0], args.widths[0], args.amplitudes[0], args.kappa, args.variant, args.sdf
        )
    RESULTS.mkdir(parents=True, exist_ok=True)
    tag = f"-{args.tag}" if args.tag else ""
    path = RESULTS / f"surface_carrier_study-{args.part}{tag}.json"
    doc = {
        "part": args.part,
        "args": vars(args),
        "key": KEY,
        "z_alpha_1e-6": Z_ALPHA,
        "seconds": round(time.perf_counter() - start, 1),
        "rows": rows,
    }
    path.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    print("wrote", path)


if __name__ == "__main__":
    main()
