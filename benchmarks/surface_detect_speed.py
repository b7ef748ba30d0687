"""Sessions 9-10: the surface detector's speed (``detect_surface``, search="robust"), and its z;
session 10: the pair's detector ``detect_either`` against ``mm.detect``.

Two modes:

* ``--zdump OUT.npz``: z (and every frame's z, every candidate's p) of a few keys on marked
  and attacked copies of each mesh, so that the z of two versions of the code can be compared
  (``--compare A.npz B.npz``: the largest |dz|).
* default: warm timings, ``mm.detect`` and ``detect_surface`` alternating in one process
  (``--rounds`` rounds), on each mesh, written as JSON to ``--out``.

Session 10:

* ``--either``: warm timings of ``mm.detect``, ``detect_either`` (shared, the default),
  ``detect_either(shared=False)`` (the two detectors run as they are) and
  ``detect_either(early=True)``, interleaved, on the ``embed_pair`` mark and the unmarked
  mesh, a ``Key`` object and a passphrase; ``--cold`` adds fresh processes (import + first
  call), the two functions' order alternated.
* ``--either-zdump OUT.npz``: z and p of both parts and the combined p, per key, on marked,
  attacked and unmarked copies (``--cache DIR`` keeps the copies, so that another version
  of the package reads the same meshes); ``--compare`` as above.

Session 11 (``--s11``): the default detector against the interval detector alone, the goal
within 2x: ``mm.detect(mesh, key)`` and ``mm.detect(mesh, key, carriers="intervals")``, a
``Key`` object, interleaved, on the pair's mark (``embed_pair``, which is ``mm.embed``'s
output where the pair takes: benchmarks/default_switch.py) and the unmarked mesh, wall and
process CPU time; ``mm.detect_many`` with ``--keys`` keys against its intervals-only call;
with ``--cold``, fresh processes (import + first call), the two calls' order alternated.
(The session-11 runs also timed ``detect_either(concurrent=True)``, the surface part in a
second thread; it was never faster here and was removed.)

Session 12: ``--s11`` again (with ``--baseline``) for the timings; ``--merge AREA FRAME`` sets
``surface_search.surface_candidates``' merge tolerances for every caller (``0 0``: every
candidate tested, sessions 9-11; with ``--either-zdump``, the exact levers' |dz| against
main); ``--merge-study OUT.json``: z and p with and without the merge on ``mm.embed`` marks
under ``added_geometry.py``'s attacks (``--seeds``), and the unmarked mesh.

``--smoke``: one small mesh (spot), one round. Run from the repository root with ``nice`` and
``PYTHONPATH=.`` (else the editable install's package is imported, not the checkout's).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

import meshmark_jax as mm
from meshmark_jax.attacks.cut import add_mesh, add_triangles
from meshmark_jax.attacks.geometry import noise
from meshmark_jax.attacks.remesh import simplify
from meshmark_jax.carriers.surface import detect_surface, detect_surface_many, embed_surface
from meshmark_jax.core.keys import Key
from meshmark_jax.io.read import load_mesh

MESHES = Path(__file__).resolve().parents[1] / ".." / "shared" / "meshes"


def _mesh(name: str):
    path = Path(name)
    return load_mesh(path if path.exists() else MESHES / name)


def _copies(mesh, key):
    """The marked mesh and attacked copies (noise, simplification, added triangles)."""
    marked = embed_surface(mesh, key)
    return {
        "marked": marked,
        "noise": noise(marked, 0.1, seed=1),
        "simplify50": simplify(marked, 0.5),
        "add3": add_triangles(marked, 3, seed=2),
        "add30small": add_triangles(marked, 30, edge_fraction=0.05, seed=3),
        "unmarked": mesh,
    }


def zdump(names, out: str) -> None:
    keys = [Key.from_passphrase(f"speed-{i}".encode()) for i in range(3)]
    table = {}
    for name in names:
        mesh = _mesh(name)
        for what, copy in _copies(mesh, keys[0]).items():
            hit = detect_surface_many(copy, keys)
            table[f"{name}/{what}/z"] = hit.z
            table[f"{name}/{what}/z_frames"] = hit.z_frames
            table[f"{name}/{what}/p"] = hit.p_value
            print(name, what, np.round(hit.z, 4), hit.candidate_names, flush=True)
    np.savez(out, **table)


def compare(a: str, b: str, out: str | None = None) -> float:
    """The largest |dz| of each table entry of two ``--zdump`` / ``--either-zdump`` files (and
    the largest relative change of p); written as JSON to ``out`` if given."""
    one, two = np.load(a), np.load(b)
    worst, rows = 0.0, {}
    for k in one.files:
        if k.endswith("/p"):
            change = np.abs(one[k] - two[k]) / np.maximum(np.abs(one[k]), 1e-300)
            rows[k] = {"max_rel_dp": float(np.max(change))}
            continue
        d = float(np.max(np.abs(one[k] - two[k])))
        worst = max(worst, d)
        rows[k] = {"max_abs_dz": d}
        print(k, f"max |dz| {d:.2e}")
    print(f"largest |dz| {worst:.2e}")
    if out:
        record = {"a": a, "b": b, "max_abs_dz": worst, "rows": rows}
        Path(out).write_text(json.dumps(record, indent=1))
    return worst


def timings(names, rounds: int) -> dict:
    key = Key.from_passphrase(b"time-key")
    rows = {}
    for name in names:
        marked = embed_surface(_mesh(name), key)
        times = {"mm": [], "surf": []}
        for _ in range(rounds):
            for f in ("mm", "surf"):
                t = time.perf_counter()
                mm.detect(marked, key) if f == "mm" else detect_surface(marked, key)
                times[f].append(time.perf_counter() - t)
        mm_t, surf_t = (
            np.median(times["mm"][1:] or times["mm"]),
            np.median(times["surf"][1:] or times["surf"]),
        )
        rows[name] = {
            "n_vertices": marked.n_vertices,
            "mm_detect_s": times["mm"],
            "detect_surface_s": times["surf"],
            "median_mm_s": float(mm_t),
            "median_surface_s": float(surf_t),
            "ratio": float(surf_t / mm_t),
        }
        print(
            name,
            {k: np.round(v, 3) for k, v in times.items()},
            f"ratio {surf_t / mm_t:.2f}",
            flush=True,
        )
    return rows


_COLD = """
import sys, time
t0 = time.perf_counter()
import meshmark_jax as mm
from meshmark_jax.carriers.pair_embed import embed_pair  # noqa: F401 (the package's imports)
from meshmark_jax.carriers.surface import detect_surface
from meshmark_jax.core.keys import Key
from meshmark_jax.io.read import load_mesh
marked = load_mesh(sys.argv[1])
key = Key.from_secret(bytes.fromhex(sys.argv[3]))
t1 = time.perf_counter()
(mm.detect(marked, key) if sys.argv[2] == "mm" else detect_surface(marked, key))
t2 = time.perf_counter()
print(t2 - t1, t2 - t0)
"""


def cold(names) -> dict:
    """The first call of ``mm.detect`` and of ``detect_surface`` in a fresh process each
    (the marked mesh written once, so that the child only loads it)."""
    key = Key.from_passphrase(b"time-key")
    rows = {}
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            path = Path(folder) / "marked.ply"
            trimesh.Trimesh(*embed_surface(_mesh(name), key), process=False).export(path)
            row = {}
            for f in ("mm", "surf"):
                out = subprocess.run(
                    [sys.executable, "-c", _COLD, str(path), f, key.material.hex()],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                first, total = map(float, out.stdout.split())
                row[f"{f}_first_call_s"], row[f"{f}_process_s"] = first, total
            rows[name] = row
            print(name, {k: round(v, 3) for k, v in row.items()}, flush=True)
    return rows


def alone(names, repeats: int = 6) -> dict:
    """``detect_surface`` alone, ``repeats`` calls a mesh (best and median): for an A/B of two
    versions of the package run one after the other (``PYTHONPATH``) under the same load."""
    key = Key.from_passphrase(b"time-key")
    rows = {}
    for name in names:
        marked = embed_surface(_mesh(name), key)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            detect_surface(marked, key)
            times.append(time.perf_counter() - t)
        rows[name] = {"best_s": min(times), "median_s": float(np.median(times)), "times": times}
        print(name, f"best {min(times):.3f} median {np.median(times):.3f}", flush=True)
    return rows


#: The passphrase of the session-10 copies' mark (the cache holds them under this key only).
OWNER = "either-0"


def _cached(cache, name: str, what: str, make):
    """``make()``, kept as ``cache/name-what.npz`` when ``cache`` is a folder."""
    if cache is None:
        return make()
    path = Path(cache) / f"{Path(name).stem}-{what}.npz"
    if path.exists():
        with np.load(path) as data:
            return mm.Mesh(data["vertices"], data["faces"])
    out = make()
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, vertices=out.vertices, faces=out.faces)
    return out


def _either_copies(name: str, key, cache, attacks: bool = True) -> dict:
    """The pair's mark on ``name`` and attacked copies, and the unmarked mesh."""
    from meshmark_jax.attacks.resample import remesh_isotropic
    from meshmark_jax.carriers.pair_embed import embed_pair

    mesh = _mesh(name)
    marked = _cached(cache, name, "pair", lambda: embed_pair(mesh, key))
    copies = {"marked": marked, "unmarked": mesh}
    if attacks:
        other = mm.load_mesh(mm.bundled_mesh_path())
        makers = {
            "remesh": lambda: remesh_isotropic(marked, 1.0),
            "simplify50": lambda: simplify(marked, 0.5),
            "add3": lambda: add_triangles(marked, 3, seed=2),
            "addmesh": lambda: add_mesh(marked, other),
            "unmarked-add3": lambda: add_triangles(mesh, 3, seed=2),
        }
        copies.update({what: _cached(cache, name, what, make) for what, make in makers.items()})
    return copies


def either_zdump(names, out: str, cache) -> None:
    """z and p of both parts and the combined p of 3 keys (the first the owner's)."""
    from meshmark_jax.carriers.combined import detect_either

    keys = [Key.from_passphrase(f"either-{i}".encode()) for i in range(3)]  # keys[0]: OWNER
    table = {}
    for name in names:
        for what, copy in _either_copies(name, keys[0], cache).items():
            hits = [detect_either(copy, k) for k in keys]
            tag = f"{name}/{what}"
            table[f"{tag}/z"] = np.array([[h.intervals.z, h.surface.z] for h in hits])
            table[f"{tag}/p"] = np.array(
                [[h.intervals.p_value, h.surface.p_value, h.p_value] for h in hits]
            )
            print(tag, np.round(table[f"{tag}/z"], 4).tolist(), flush=True)
    np.savez(out, **table)


def _either_call(f: str, mesh, key):
    from meshmark_jax.carriers.combined import detect_either

    if f == "mm":
        return mm.detect(mesh, key)
    if f == "either":
        return detect_either(mesh, key)
    if f == "unshared":
        return detect_either(mesh, key, shared=False)
    return detect_either(mesh, key, early=True)


def either_timings(names, rounds: int, cache) -> dict:
    """Warm: each function once a round, interleaved; medians over the rounds after the
    first (which compiles). A ``Key`` object, then its passphrase (scrypt every call)."""
    passphrase = OWNER  # the copies' mark (``_either_copies``, cached under its key)
    key = Key.from_passphrase(passphrase.encode())
    rows = {}
    for name in names:
        row = {}
        for what, mesh in _either_copies(name, key, cache, attacks=False).items():
            for label, k, funcs in (
                ("key", key, ("mm", "either", "unshared", "early")),
                ("passphrase", passphrase, ("mm", "either", "unshared")),
            ):
                times, cpu, hits = {f: [] for f in funcs}, {f: [] for f in funcs}, {}
                for _ in range(rounds + 1):
                    for f in funcs:
                        t, c = time.perf_counter(), time.process_time()
                        hits[f] = _either_call(f, mesh, k)
                        times[f].append(time.perf_counter() - t)
                        cpu[f].append(time.process_time() - c)
                med = {f: float(np.median(v[1:])) for f, v in times.items()}
                ratio = {f: med[f] / med["mm"] for f in funcs if f != "mm"}
                cpu_med = {f: float(np.median(v[1:])) for f, v in cpu.items()}
                row[f"{what}/{label}"] = {
                    "times_s": times,
                    "median_s": med,
                    "ratio": ratio,
                    "cpu_s": cpu,  # process CPU time (every thread): less moved by the load
                    "cpu_ratio": {f: cpu_med[f] / cpu_med["mm"] for f in funcs if f != "mm"},
                }
                if "early" in funcs:  # the early bound is never below the full p
                    row[f"{what}/{label}"]["p"] = {f: hits[f].p_value for f in funcs[1:]}
                    row[f"{what}/{label}"]["early_stopped"] = hits["early"].surface is None
                print(name, what, label, {f: round(v, 3) for f, v in med.items()},
                      {f: round(v, 2) for f, v in ratio.items()}, "cpu",
                      {f: round(v, 2) for f, v in row[f"{what}/{label}"]["cpu_ratio"].items()},
                      os.getloadavg()[0], flush=True)  # fmt: skip
        rows[name] = {"n_vertices": int(_mesh(name).n_vertices), **row}
    return rows


_EITHER_COLD = """
import sys, time
t0 = time.perf_counter()
import meshmark_jax as mm
from meshmark_jax.carriers.combined import detect_either
from meshmark_jax.core.keys import Key
from meshmark_jax.io.read import load_mesh
marked = load_mesh(sys.argv[1])
key = Key.from_secret(bytes.fromhex(sys.argv[3]))
t1 = time.perf_counter()
(mm.detect(marked, key) if sys.argv[2] == "mm" else detect_either(marked, key))
t2 = time.perf_counter()
print(t2 - t1, t2 - t0)
"""


def either_cold(names, repeats: int, cache) -> dict:
    """Fresh processes (import + first call), ``mm`` and ``either`` alternating which runs
    first; the end-to-end time of each (``process_s``) and of its call alone."""
    key = Key.from_passphrase(OWNER.encode())
    rows = {}
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            path = Path(folder) / "marked.ply"
            marked = _either_copies(name, key, cache, attacks=False)["marked"]
            trimesh.Trimesh(*marked, process=False).export(path)
            row = {"mm": [], "either": []}
            for rep in range(repeats):
                for f in ("mm", "either") if rep % 2 == 0 else ("either", "mm"):
                    out = subprocess.run(
                        [sys.executable, "-c", _EITHER_COLD, str(path), f, key.material.hex()],
                        capture_output=True,
                        text=True,
                        check=True,
                    )
                    row[f].append(list(map(float, out.stdout.split())))
            med = {f: float(np.median([t[1] for t in v])) for f, v in row.items()}
            rows[name] = {"runs": row, "median_process_s": med, "ratio": med["either"] / med["mm"]}
            print(name, "cold", med, round(med["either"] / med["mm"], 2), flush=True)
    return rows


def _baseline(root: str):
    """Another checkout's package (``root/meshmark_jax``, e.g. main's), copied to a temporary
    folder as ``meshmark_base`` and imported, so that its detector runs in this process
    beside this one's, interleaved under the same load (its imports are all relative)."""
    import importlib
    import shutil

    folder = Path(tempfile.mkdtemp(prefix="s11-baseline-"))
    shutil.copytree(Path(root) / "meshmark_jax", folder / "meshmark_base")
    sys.path.insert(0, str(folder))
    return importlib.import_module("meshmark_base")


def _ratio(med: dict, over: str) -> dict:
    return {f: med[f] / med[over] for f in med if f != over and not f.startswith("base")}


def _timed(funcs: dict, rounds: int) -> dict:
    """Each function once a round, interleaved (the first round dropped): medians of wall and
    process CPU time (every thread) and their ratios to ``"intervals"`` (a baseline's
    ``"base_default"`` to its ``"base_intervals"``)."""
    wall, cpu = {f: [] for f in funcs}, {f: [] for f in funcs}
    for _ in range(rounds + 1):
        for f, call in funcs.items():
            t, c = time.perf_counter(), time.process_time()
            call()
            wall[f].append(time.perf_counter() - t)
            cpu[f].append(time.process_time() - c)
    med = {f: float(np.median(v[1:])) for f, v in wall.items()}
    cpu_med = {f: float(np.median(v[1:])) for f, v in cpu.items()}
    out = {
        "wall_s": wall,
        "cpu_s": cpu,
        "median_s": med,
        "median_cpu_s": cpu_med,
        "ratio": _ratio(med, "intervals"),
        "cpu_ratio": _ratio(cpu_med, "intervals"),
        "load": os.getloadavg()[0],
    }
    if "base_default" in funcs:
        out["ratio"]["base"] = med["base_default"] / med["base_intervals"]
        out["cpu_ratio"]["base"] = cpu_med["base_default"] / cpu_med["base_intervals"]
        out["ratio"]["default_over_base"] = med["default"] / med["base_default"]
    return out


def s11_timings(names, rounds: int, n_keys: int, cache, base=None) -> dict:
    """Session 11's warm table: ``mm.detect`` and ``mm.detect_many`` against their
    intervals-only calls, marked and unmarked (module docstring); ``base``: a baseline
    package (``_baseline``) timed beside them."""

    key = Key.from_passphrase(OWNER.encode())  # the cached copies' mark
    many = [key] + [Key.from_passphrase(f"s11-{i}".encode()) for i in range(n_keys - 1)]
    if base is not None:  # the baseline's own Key objects, of the same secrets
        bkey = base.Key.from_secret(key.material)
        bmany = [base.Key.from_secret(k.material) for k in many]
    rows = {}
    for name in names:
        row = {}
        for what, mesh in _either_copies(name, key, cache, attacks=False).items():
            one = {
                "intervals": lambda m=mesh: mm.detect(m, key, carriers="intervals"),
                "default": lambda m=mesh: mm.detect(m, key),
            }
            batch = {
                "intervals": lambda m=mesh: mm.detect_many(m, many, carriers="intervals"),
                "default": lambda m=mesh: mm.detect_many(m, many),
            }
            if base is not None:
                other = base.Mesh(mesh.vertices, mesh.faces)  # the baseline's own Mesh
                one["base_intervals"] = lambda m=other: base.detect(m, bkey, carriers="intervals")
                one["base_default"] = lambda m=other: base.detect(m, bkey)
                batch["base_intervals"] = lambda m=other: base.detect_many(
                    m, bmany, carriers="intervals"
                )
                batch["base_default"] = lambda m=other: base.detect_many(m, bmany)
            for label, funcs in (("detect", one), (f"detect_many{n_keys}", batch)):
                row[f"{what}/{label}"] = out = _timed(funcs, rounds)
                print(name, what, label, {f: round(v, 3) for f, v in out["median_s"].items()},
                      "wall", {f: round(v, 2) for f, v in out["ratio"].items()},
                      "cpu", {f: round(v, 2) for f, v in out["cpu_ratio"].items()},
                      f"load {out['load']:.1f}", flush=True)  # fmt: skip
        rows[name] = {"n_vertices": int(_mesh(name).n_vertices), **row}
    return rows


_S11_COLD = """
import sys, time
t0 = time.perf_counter()
import meshmark_jax as mm
from meshmark_jax.core.keys import Key
from meshmark_jax.io.read import load_mesh
marked = load_mesh(sys.argv[1])
key = Key.from_secret(bytes.fromhex(sys.argv[3]))
t1 = time.perf_counter()
mm.detect(marked, key, **({"carriers": "intervals"} if sys.argv[2] == "intervals" else {}))
t2 = time.perf_counter()
print(t2 - t1, t2 - t0)
"""


def s11_cold(names, repeats: int, cache) -> dict:
    """Fresh processes: ``mm.detect`` (both carriers) and its intervals-only call, the order
    alternated; the process time (import, load, first call) and the first call alone."""
    key = Key.from_passphrase(OWNER.encode())
    rows = {}
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            path = Path(folder) / "marked.ply"
            marked = _either_copies(name, key, cache, attacks=False)["marked"]
            trimesh.Trimesh(*marked, process=False).export(path)
            runs = {"default": [], "intervals": []}
            for rep in range(repeats):
                order = ("default", "intervals") if rep % 2 == 0 else ("intervals", "default")
                for f in order:
                    out = subprocess.run(
                        [sys.executable, "-c", _S11_COLD, str(path), f, key.material.hex()],
                        capture_output=True,
                        text=True,
                        check=True,
                    )
                    runs[f].append(list(map(float, out.stdout.split())))
            process = {f: float(np.median([t[1] for t in v])) for f, v in runs.items()}
            call = {f: float(np.median([t[0] for t in v])) for f, v in runs.items()}
            rows[name] = {
                "runs": runs,
                "median_process_s": process,
                "median_first_call_s": call,
                "ratio": process["default"] / process["intervals"],
                "first_call_ratio": call["default"] / call["intervals"],
                "load": os.getloadavg()[0],
            }
            print(name, "cold", process, round(rows[name]["ratio"], 2),
                  "first call", round(rows[name]["first_call_ratio"], 2), flush=True)  # fmt: skip
    return rows


def merge_study(names, keys: int, seeds: int, out: str | None) -> dict:
    """Session 12: what merging near-duplicate candidates (``surface_search.merged_candidates``)
    changes. ``mm.embed`` marks (keys 7, 8, ...), ``added_geometry.py``'s attacks (``seeds``
    seeds), and the unmarked mesh: the surface part's z, p and candidates, and the combined
    p, with every candidate tested (``merge=(0, 0)``) and with the default merge."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from added_geometry import OTHER, attack_set

    from meshmark_jax import attacks
    from meshmark_jax.carriers import surface_search
    from meshmark_jax.carriers.combined import detect_either

    defaults = surface_search.surface_candidates.__kwdefaults__
    rows = []
    for name in names:
        mesh = _mesh(name)
        source = _mesh(OTHER.get(name, "fish.off"))
        keep = 0.3 * mesh.n_vertices / source.n_vertices
        other = attacks.simplify(source, 1.0 - keep) if keep < 1 else source
        for k in range(keys):
            key = Key.from_secret(7 + k)
            marked = mm.embed(mesh, key)
            cases = {("none", 0): marked, ("unmarked", 0): mesh}
            for seed in range(seeds):
                for label, copy in attack_set(marked, other, seed).items():
                    cases[label, seed] = copy
            for (label, seed), copy in cases.items():
                row = {"mesh": name, "key": 7 + k, "attack": label, "seed": seed}
                for tag, merge in (("every", (0.0, 0.0)), ("merged", None)):
                    defaults["merge"] = merge or (
                        surface_search.MERGE_AREA,
                        surface_search.MERGE_FRAME,
                    )
                    hit = detect_either(copy, key)
                    row[tag] = {
                        "surface_z": float(hit.surface.z),
                        "surface_p": float(hit.surface.p_value),
                        "p": float(hit.p_value),
                        "candidate": hit.surface.candidate,
                        "candidates": int(hit.surface.candidates_tested),
                    }
                rows.append(row)
                a, b = row["every"], row["merged"]
                print(name, 7 + k, label, seed, f"surface z {a['surface_z']:.3f} -> "
                      f"{b['surface_z']:.3f} ({a['candidates']} -> {b['candidates']} "
                      f"candidates, {b['candidate'][:20]}), p {a['p']:.3g} -> {b['p']:.3g}",
                      flush=True)  # fmt: skip
    defaults["merge"] = (surface_search.MERGE_AREA, surface_search.MERGE_FRAME)
    _write(out, rows)
    return rows


def _write(out, rows) -> None:
    if out:
        record = {
            "machine": platform.processor() or platform.machine(),
            "load": list(os.getloadavg()),
            "rows": rows,
        }
        Path(out).write_text(json.dumps(record, indent=1))


def names_of(args) -> list:
    return ["spot.obj"] if args.smoke else args.meshes


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="spot, one round")
    parser.add_argument(
        "--meshes", nargs="*", default=["stanford-bunny.obj", "horse.ply", "igea.ply"]
    )
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--zdump", help="write the z table to this .npz")
    parser.add_argument("--compare", nargs=2, help="two z tables: print the largest |dz|")
    parser.add_argument("--out", help="timings JSON")
    parser.add_argument("--cold", action="store_true", help="also a fresh process per call")
    parser.add_argument("--alone", action="store_true", help="detect_surface alone (an A/B)")
    parser.add_argument("--either", action="store_true", help="detect_either vs mm.detect")
    parser.add_argument("--either-zdump", help="write detect_either's z table to this .npz")
    parser.add_argument("--cache", help="folder keeping the marked and attacked copies")
    parser.add_argument("--s11", action="store_true", help="session 11: vs intervals alone")
    parser.add_argument("--keys", type=int, default=100, help="--s11: detect_many's keys")
    parser.add_argument("--baseline", help="--s11: another checkout's root, timed beside")
    parser.add_argument(
        "--merge",
        nargs=2,
        type=float,
        help="session 12: surface_candidates' merge tolerances (area, frame); 0 0 tests "
        "every candidate (sessions 9-11)",
    )
    parser.add_argument(
        "--merge-study", help="session 12: z and p with and without the merge, to this JSON"
    )
    parser.add_argument("--seeds", type=int, default=2, help="--merge-study: attack seeds")
    args = parser.parse_args(argv)
    if args.merge_study:
        keys, seeds = (1, 1) if args.smoke else (2, args.seeds)
        merge_study(names_of(args), keys, seeds, args.merge_study)
        return
    if args.merge is not None:  # the default of every caller (mm.detect, detect_many, ...)
        from meshmark_jax.carriers import surface_search

        surface_search.surface_candidates.__kwdefaults__["merge"] = tuple(args.merge)
    if args.compare:
        compare(*args.compare, out=args.out)
        return
    names = names_of(args)
    if args.either_zdump:
        either_zdump(names, args.either_zdump, args.cache)
        return
    if args.s11:
        base = _baseline(args.baseline) if args.baseline else None
        rounds = 1 if args.smoke else args.rounds
        rows = s11_timings(names, rounds, args.keys, args.cache, base)
        if args.cold:
            for name, row in s11_cold(names, 1 if args.smoke else 4, args.cache).items():
                rows[name]["cold"] = row
        _write(args.out, rows)
        return
    if args.either:
        rows = either_timings(names, 1 if args.smoke else args.rounds, args.cache)
        if args.cold:
            for name, row in either_cold(names, 1 if args.smoke else 2, args.cache).items():
                rows[name]["cold"] = row
        _write(args.out, rows)
        return
    if args.zdump:
        zdump(names, args.zdump)
        return
    if args.alone:
        rows = alone(names, 2 if args.smoke else 6)
        if args.out:
            Path(args.out).write_text(json.dumps({"load": list(os.getloadavg()), "rows": rows}))
        return
    rows = timings(names, 1 if args.smoke else args.rounds)
    if args.cold:
        for name, row in cold(names).items():
            rows[name]["cold"] = row
    if args.out:
        record = {
            "machine": platform.processor() or platform.machine(),
            "load": list(os.getloadavg()),
            "rows": rows,
        }
        Path(args.out).write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
