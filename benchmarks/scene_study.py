"""Scenes in one mesh: a marked model among 1, 4 or 9 unmarked ones, default embed and detect.

    python benchmarks/scene_study.py [--keys 3] [--null-keys 5000] [--baseline-ref REF]

Each scene holds 2, 5 or 10 models from ../shared/meshes, each under its own random
similarity (rotation, uniform scale, translation), laid out on a plate without overlap. The
marked model (``mm.embed(model, key)`` with the defaults, before it is placed) is never the
first in the vertex order nor the largest: at least one other model has more vertices and a
larger box. Two layouts: ``spaced`` (boxes 0.3-0.6 of the largest diagonal apart) and
``packed`` (0.02 apart: neighbouring models fall in one group of components). Detection is
the default ``mm.detect`` (``search="robust"``).

Settings (``candidates.MIN_PART_VERTICES``, ``GROUP_GAP``) were chosen on spot and cow (the
``dev`` models); the ``report`` models are bob, fandisk, rocker-arm and foot_vhacd. Per trial:
z, p, whether the named part is the marked model, against the model's unattacked z (alone).
False alarms: ``--null-keys`` keys (``mm.detect_many``) on each unmarked scene (the marked
model replaced by its original), two layouts per size. The baseline (``--baseline-ref``, the
detector before the scene candidates) runs in a subprocess on the same saved meshes, for the
unattacked z and the detection times (warm median of 5, the first call apart). Writes
benchmarks/results/scene_study.json (or ``--out``). Since 0.4.0 ``mm.embed`` / ``mm.detect`` are
the two-mark default: models that take the surface mark carry both.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

MESHES = next(
    (
        p / "shared" / "meshes"
        for p in Path(__file__).resolve().parents
        if (p / "shared" / "meshes").is_dir()
    ),
    Path("shared/meshes"),
)
OUT = Path(__file__).resolve().parent / "results" / "scene_study.json"
DEV = ["spot.obj", "cow.obj", "spot.obj+1"]
REPORT = [
    "bob.obj",
    "fandisk.obj",
    "rocker-arm.obj",
    "foot_vhacd.off",
    "bob.obj+2",
    "rocker-arm.obj+1",
]
FILLERS = [
    "spot.obj",
    "cow.obj",
    "bob.obj",
    "fandisk.obj",
    "rocker-arm.obj",
    "foot_vhacd.off",
    "fish.off",
    "dilo.off",
    "stanford-bunny.obj",
    "horse.ply",
]
SIZES = (2, 5, 10)
TIMED = ("spot.obj", "rocker-arm.obj", "bob.obj+2")  # detection times: alone and in scenes
LAYOUTS = {"spaced": (0.3, 0.6), "packed": (0.02, 0.02)}  # box gaps, in largest diagonals


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def placed(v: np.ndarray, diag: float, rng: np.random.Generator) -> np.ndarray:
    """``v`` under a random rotation, scaled to box diagonal ``diag``, box centred at 0."""
    w = v @ random_rotation(rng).T
    w = w / np.linalg.norm(np.ptp(w, axis=0)) * diag
    return w - 0.5 * (w.min(axis=0) + w.max(axis=0))


def with_balls(mesh, count: int):
    """``mesh`` and ``count`` small balls (642 vertices each) inside its box: one model of
    ``count + 1`` components (the ``"name+count"`` models)."""
    import trimesh

    import meshmark_jax as mm

    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    sphere = trimesh.creation.icosphere(subdivisions=3)
    vs, fs, start = [mesh.vertices], [mesh.faces], mesh.n_vertices
    for k in range(count):
        where = lo + (hi - lo) * np.array([0.3 + 0.4 * k, 0.7, 0.6])
        vs.append(np.asarray(sphere.vertices) * 0.1 * float(np.linalg.norm(hi - lo)) + where)
        fs.append(np.asarray(sphere.faces) + start)
        start += sphere.vertices.shape[0]
    return mm.Mesh(np.concatenate(vs), np.concatenate(fs).astype(np.int64))


def layout_offsets(parts: list[np.ndarray], layout: str, rng) -> list[np.ndarray]:
    """Offsets placing the boxes (centred at 0) without overlap, in the given order.

    ``spaced``: a square grid of cells 1.3-1.6 times the largest box side, one model per
    random cell. ``packed``: a row along x, each box 0.02 of the smaller diagonal beside the
    previous one (below ``GROUP_GAP``: neighbours form one group of components).
    """
    sides = [np.ptp(p, axis=0) for p in parts]
    if layout == "spaced":
        side = int(np.ceil(np.sqrt(len(parts))))
        cell = max(float(np.max(s)) for s in sides) * rng.uniform(1.3, 1.6)
        cells = rng.permutation(side * side)[: len(parts)]
        return [np.array([c % side, c // side, 0.0]) * cell for c in cells]
    out, x = [np.zeros(3)], 0.5 * sides[0][0]
    for prev, cur in zip(sides[:-1], sides[1:], strict=True):
        gap = 0.02 * min(np.linalg.norm(prev), np.linalg.norm(cur))
        out.append(np.array([x + gap + 0.5 * cur[0], 0.0, 0.0]))
        x += gap + cur[0]
    return out


def build_scene(marked, models, n_models: int, layout: str, rng):
    """``(Mesh, the marked model's box centre in the scene)``.

    The marked model keeps its size; the others are scaled to 0.7-2.0 times its diagonal,
    one of them (with more vertices) to 1.3-2.0 times.
    """
    import meshmark_jax as mm

    m_diag = float(np.linalg.norm(np.ptp(marked.vertices, axis=0)))
    bigger = [m for m in models if m.n_vertices > marked.n_vertices]
    others = [bigger[rng.integers(len(bigger))]]
    others += [models[i] for i in rng.integers(len(models), size=n_models - 2)]
    diags = [m_diag] + [
        rng.uniform(1.3 if k == 0 else 0.7, 2.0) * m_diag for k in range(len(others))
    ]
    meshes = [marked, *others]
    parts = [placed(m.vertices, d, rng) for m, d in zip(meshes, diags, strict=True)]
    order = [int(i) for i in rng.permutation(np.arange(1, n_models))]
    order.insert(int(rng.integers(1, n_models)), 0)  # never first in the vertex order
    offsets = layout_offsets([parts[k] for k in order], layout, rng)
    vs, fs, start, centre = [], [], 0, None
    for k, offset in zip(order, offsets, strict=True):
        v = parts[k] + offset
        if k == 0:
            centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
        vs.append(v)
        fs.append(meshes[k].faces + start)
        start += v.shape[0]
    return mm.Mesh(np.concatenate(vs), np.concatenate(fs).astype(np.int64)), centre


def named_part(frame: str, n_vertices: int, centre: np.ndarray, extent: float) -> bool:
    """Whether a detection's ``frame`` names the marked model itself (its count and centre)."""
    if f" {n_vertices:,} vertices about (" not in frame:
        return False
    where = np.array(frame.rsplit("(", 1)[1].rstrip(")").split(","), float)
    return bool(np.linalg.norm(where - centre) <= 1e-3 * extent)


def detect_saved(folder: Path, runs: int = 3) -> list[dict]:
    """Detect every ``*.npz`` of ``folder`` (its key inside): z, p, frame, times (s).

    The first call (compilation for the mesh's padded sizes) apart; then ``runs`` warm ones.
    """
    import meshmark_jax as mm

    out = []
    for path in sorted(folder.glob("*.npz")):
        data = np.load(path)
        mesh, key = mm.Mesh(data["vertices"], data["faces"]), int(data["key"])
        t0 = time.perf_counter()
        det = mm.detect(mesh, key)
        first = time.perf_counter() - t0
        warm = []
        for _ in range(runs):
            t0 = time.perf_counter()
            mm.detect(mesh, key)
            warm.append(time.perf_counter() - t0)
        out.append(
            dict(
                name=path.stem,
                n_vertices=mesh.n_vertices,
                z=det.z,
                p=det.p_value,
                watermarked=det.watermarked,
                frame=det.frame,
                frames_tested=det.frames_tested,
                first_s=first,
                warm_s=warm,
            )
        )
    return out


def timed_versions(ref: str | None, folder: Path, rounds: int = 2) -> dict:
    """``detect_saved`` in subprocesses, this package (``after``) and, with ``ref``, this
    package with ``candidates.py`` of git ``ref`` (``before``: the candidates before the
    scene parts), taking turns ``rounds`` times so that both see the same machine load."""
    import shutil

    import meshmark_jax as mm

    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        paths = {"after": str(Path(mm.__file__).parent.parent)}
        if ref:
            show = ["git", "-C", str(repo), "show", f"{ref}:meshmark_jax/candidates.py"]
            old = subprocess.run(show, check=True, capture_output=True, text=True).stdout
            package = Path(tmp) / "meshmark_jax"
            shutil.copytree(Path(mm.__file__).parent, package)
            (package / "candidates.py").write_text(old)
            paths["before"] = tmp
        out: dict = {}
        for _ in range(rounds):
            for version, path in paths.items():
                env = {**os.environ, "PYTHONPATH": path}
                command = [sys.executable, __file__, "--detect-saved", str(folder)]
                done = subprocess.run(command, env=env, check=True, capture_output=True, text=True)
                rows = json.loads(done.stdout.strip().splitlines()[-1])
                for row in rows:
                    slot = out.setdefault(version, {}).setdefault(row["name"], row | {"warm_s": []})
                    slot["warm_s"] += row["warm_s"]
    for rows in out.values():
        for row in rows.values():
            row["warm_median_s"] = float(np.median(row["warm_s"]))
    return out


def trials(models: dict, marked_names, keys: int, seed: int, save: Path | None):
    """One row per (marked model, key, scene size, layout)."""
    import meshmark_jax as mm

    rows, alone = [], {}
    for name in marked_names:
        pool = [models[n] for n in FILLERS if n != name.split("+")[0]]
        for k in range(keys):
            key = 7000 + 100 * k + len(name)
            marked = mm.embed(models[name], key)
            z_alone = mm.detect(marked, key).z
            alone[f"{name}/{key}"] = z_alone
            if save is not None and k == 0 and name in TIMED:
                np.savez(
                    save / f"alone-{name}.npz",
                    vertices=marked.vertices,
                    faces=marked.faces,
                    key=key,
                )
            for size in SIZES:
                for layout in LAYOUTS:
                    rng = np.random.default_rng([seed, k, size, len(layout), len(name)])
                    scene, centre = build_scene(marked, pool, size, layout, rng)
                    t0 = time.perf_counter()
                    det = mm.detect(scene, key)
                    extent = float(np.max(np.ptp(scene.vertices, axis=0)))
                    rows.append(
                        dict(
                            model=name,
                            key=key,
                            size=size,
                            layout=layout,
                            n_vertices=scene.n_vertices,
                            z=det.z,
                            p=det.p_value,
                            watermarked=det.watermarked,
                            z_alone=z_alone,
                            frame=det.frame,
                            frames_tested=det.frames_tested,
                            named=named_part(det.frame, marked.n_vertices, centre, extent),
                            seconds=time.perf_counter() - t0,
                        )
                    )
                    print(
                        f"{name} key {key} {size} {layout}: z {det.z:.2f} (alone "
                        f"{z_alone:.2f}) {det.frame} / {det.frames_tested}",
                        flush=True,
                    )
                    if save is not None and k == 0 and layout == "spaced" and name in TIMED:
                        np.savez(
                            save / f"scene{size:02d}-{name}.npz",
                            vertices=scene.vertices,
                            faces=scene.faces,
                            key=key,
                        )
    return rows, alone


def null_trials(models: dict, null_keys: int, seed: int) -> list[dict]:
    """Wrong keys on unmarked scenes: per size and layout, ``null_keys`` keys."""

    rows = []
    for i, size in enumerate(SIZES):
        for j, layout in enumerate(LAYOUTS):
            name = REPORT[(i + j) % len(REPORT)]
            pool = [models[n] for n in FILLERS if n != name.split("+")[0]]
            rng = np.random.default_rng([seed, 99, size, j])
            scene, _ = build_scene(models[name], pool, size, layout, rng)
            first = 10**6 * (1 + i) + 10**5 * j
            rows.append(null_row(scene, first, null_keys, size=size, layout=layout, model=name))
            print(f"null {size} {layout}: {rows[-1]}", flush=True)
    return rows


#: The false-alarm levels counted in a null row.
NULL_LEVELS = (1e-1, 1e-2, 1e-3, 1e-4, 1e-6)


def null_row(scene, first: int, keys: int, **labels) -> dict:
    """Wrong keys ``first .. first + keys - 1`` on one unmarked scene: the counts of p-values
    at or below each of ``NULL_LEVELS``, the smallest p, the frames tested and the seconds."""
    import meshmark_jax as mm

    t0 = time.perf_counter()
    batch = mm.detect_many(scene, range(first, first + keys))
    p = np.asarray(batch.p_value)
    return dict(
        **labels,
        keys=keys,
        frames_tested=batch.frames_tested,
        min_p=float(p.min()),
        **{f"p<={a:g}": int(np.sum(p <= a)) for a in NULL_LEVELS},
        seconds=time.perf_counter() - t0,
    )


def summary(rows: list[dict]) -> dict:
    out = {}
    for group, names in (("dev", DEV), ("report", REPORT)):
        for size in SIZES:
            sel = [r for r in rows if r["model"] in names and r["size"] == size]
            if not sel:
                continue
            dz = np.array([r["z_alone"] - r["z"] for r in sel])
            out[f"{group} {size}"] = dict(
                trials=len(sel),
                tpr=float(np.mean([r["watermarked"] for r in sel])),
                named=float(np.mean([r["named"] for r in sel])),
                z_loss_median=float(np.median(dz)),
                z_loss_max=float(dz.max()),
                frames_tested_max=max(r["frames_tested"] for r in sel),
            )
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--keys", type=int, default=3)
    ap.add_argument("--null-keys", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--baseline-ref", default=None, help="git ref of the detector before")
    ap.add_argument("--detect-saved", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=OUT, help="where the JSON goes")
    args = ap.parse_args()
    import meshmark_jax as mm
    from meshmark_jax.detection.detect import IllConditionedAxisWarning

    warnings.simplefilter("ignore", IllConditionedAxisWarning)
    if args.detect_saved is not None:
        print(json.dumps(detect_saved(args.detect_saved)))
        return
    models = {n: mm.load_mesh(MESHES / n) for n in FILLERS}
    for name in DEV + REPORT:
        if "+" in name:
            base, count = name.split("+")
            models[name] = with_balls(models[base], int(count))
    with tempfile.TemporaryDirectory() as tmp:
        saved = Path(tmp)
        rows, alone = trials(models, DEV + REPORT, args.keys, args.seed, saved)
        timing = timed_versions(args.baseline_ref, saved)
    nulls = null_trials(models, args.null_keys, args.seed)
    settings = vars(args) | {
        "detect_saved": None,
        "out": str(args.out),
        "package": str(Path(mm.__file__).parent),
    }
    result = dict(
        settings=settings,
        summary=summary(rows),
        trials=rows,
        z_alone=alone,
        null=nulls,
        timing=timing,
    )
    args.out.write_text(json.dumps(result, indent=1, default=str))
    print(json.dumps(result["summary"], indent=1))


if __name__ == "__main__":
    main()
