"""Loader fuzzing: mutate real mesh files for a bounded time and count crashes.

Seeds are the bundled spot.obj, small meshes from ../shared/meshes and a small bumpy
ellipsoid written in every supported format (PLY ascii / binary little and big endian with
colours, OFF, STL ascii and binary, GLB, glTF with an embedded buffer, OBJ, and an OBJ whose
faces follow their own ``v`` rows with relative indices). Each case applies one to three mutations
(bit flips, truncation, byte insertion, chunk duplication, line shuffles, number
replacement with nan/inf/huge values), writes the result and calls ``load_mesh``; some cases
also run the command line (``meshmark detect --json`` and ``meshmark embed``) in process.

A *crash* is anything but a clean success or a ``MeshmarkError``: another exception type, a
CLI exit status other than 0/2, a traceback or a multi-line error on stderr, or an output
(or temporary) file left behind by a failed ``embed``. A *false alarm* is a mutated file of an
unmarked seed that ``detect`` calls watermarked. Target for both: 0.

    python benchmarks/fuzz_loader.py --seconds 120
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import meshmark_jax as mm  # noqa: E402
from meshmark_jax.cli import main as cli_main  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"
NUMBERS = [
    b"nan",
    b"inf",
    b"-inf",
    b"1e308",
    b"-1e308",
    b"1e-320",
    b"0",
    b"-0",
    b"999999999999",
    b"4294967295",
    b"-1",
    b"1e30",
    b"3.4e38",
]


def seed_files(folder: Path) -> dict[str, bytes]:
    """Name -> bytes of every seed file (generated ones and real ones)."""
    import trimesh

    seeds = {"spot.obj": mm.bundled_mesh_path().read_bytes()}
    for name in ("cow.obj", "spot_vf.ply"):
        if (SHARED / name).exists():
            seeds[name] = (SHARED / name).read_bytes()
    sphere = trimesh.creation.icosphere(2)
    rng = np.random.default_rng(0)
    v = sphere.vertices * [1.0, 0.6, 0.4] * (1 + 0.02 * rng.standard_normal((162, 1)))
    tm = trimesh.Trimesh(v, sphere.faces, process=False)
    tm.visual.vertex_colors = rng.integers(0, 256, (len(v), 4)).astype(np.uint8)
    for name, kw in [
        ("e_ascii.ply", dict(file_type="ply", encoding="ascii")),
        ("e_le.ply", dict(file_type="ply", encoding="binary")),
        ("e.off", dict(file_type="off")),
        ("e.obj", dict(file_type="obj")),
        ("e_bin.stl", dict(file_type="stl")),
        ("e_ascii.stl", dict(file_type="stl_ascii")),
        ("e.glb", dict(file_type="glb")),
    ]:
        data = tm.export(**kw)
        seeds[name] = data if isinstance(data, bytes) else data.encode()
    seeds["e_interleaved.obj"] = interleaved_obj(tm)
    scene = trimesh.Scene(tm).export(file_type="gltf", embed_buffers=True)
    seeds["e.gltf"] = scene["model.gltf"]
    le = seeds["e_le.ply"]
    cut = le.index(b"end_header\n") + len(b"end_header\n")
    # Big-endian twin: same header with the byte order swapped in every fixed-size field.
    head = le[:cut].replace(b"binary_little_endian", b"binary_big_endian")
    vdt = np.dtype([("xyz", "<f4", (3,)), ("rgba", "u1", (4,))])
    if b"property uchar alpha" in le[:cut] and b"red" in le[:cut]:
        verts = np.frombuffer(le, vdt, 162, cut)
        fdt = np.dtype([("k", "u1"), ("i", "<i4", (3,))])
        faces = np.frombuffer(le, fdt, len(sphere.faces), cut + 162 * vdt.itemsize)
        seeds["e_be.ply"] = (
            head
            + verts.astype(vdt.newbyteorder(">")).tobytes()
            + faces.astype(fdt.newbyteorder(">")).tobytes()
        )
    return seeds


def interleaved_obj(tm) -> bytes:
    """Each face after its own ``v`` rows, indexed relatively (``v v v f -3 -2 -1``)."""
    rows = []
    for face in tm.faces:
        rows += ["v " + " ".join(repr(float(c)) for c in tm.vertices[v]) for v in face]
        rows.append("f -3 -2 -1")
    return ("\n".join(rows) + "\n").encode()


def mutate(data: bytes, rng: random.Random) -> tuple[bytes, list[str]]:
    ops = []
    buf = bytearray(data)
    for _ in range(rng.randint(1, 3)):
        op = rng.choice(["flip", "truncate", "insert", "duplicate", "shuffle", "number", "delete"])
        ops.append(op)
        if not buf:
            break
        if op == "flip":
            for _ in range(rng.randint(1, 20)):
                i = rng.randrange(len(buf))
                buf[i] ^= 1 << rng.randrange(8)
        elif op == "truncate":
            del buf[rng.randrange(len(buf)) :]
        elif op == "insert":
            i = rng.randrange(len(buf) + 1)
            junk = bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
            buf[i:i] = rng.choice([junk, b"\n", b" -", b"e99", b"\x00", b"f 1 2\n", b"v 1\n"])
        elif op == "duplicate":
            i = rng.randrange(len(buf))
            j = min(len(buf), i + rng.randint(1, 4096))
            buf[j:j] = buf[i:j]
        elif op == "delete":
            i = rng.randrange(len(buf))
            del buf[i : i + rng.randint(1, 4096)]
        elif op == "shuffle":
            lines = bytes(buf).split(b"\n")
            if len(lines) > 2:
                idx = rng.sample(range(len(lines)), min(len(lines), rng.randint(2, 50)))
                picked = [lines[i] for i in idx]
                rng.shuffle(picked)
                for i, ln in zip(idx, picked, strict=True):
                    lines[i] = ln
                buf = bytearray(b"\n".join(lines))
        elif op == "number":
            tokens = bytes(buf).split(b" ")
            for _ in range(rng.randint(1, 10)):
                k = rng.randrange(len(tokens))
                tail = b"\n" if tokens[k].endswith(b"\n") else b""
                tokens[k] = rng.choice(NUMBERS) + tail
            buf = bytearray(b" ".join(tokens))
    return bytes(buf), ops


def run_cli(argv) -> tuple[int | None, str, str, str | None]:
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli_main([str(a) for a in argv])
        return rc, out.getvalue(), err.getvalue(), None
    except SystemExit as exc:  # argparse only; cannot happen with these arguments
        return int(exc.code or 0), out.getvalue(), err.getvalue(), None
    except Exception as exc:  # noqa: BLE001 - the point is to catch everything
        return None, out.getvalue(), err.getvalue(), f"{type(exc).__name__}: {exc}"


def cli_problem(rc, stderr) -> str | None:
    if rc not in (0, 1, 2):
        return f"exit status {rc}"
    errors = [ln for ln in stderr.splitlines() if not ln.startswith("meshmark: warning:")]
    if "Traceback" in stderr or len(errors) > 1:
        return f"stderr not one line: {stderr[:300]!r}"
    if rc == 2 and not (errors and errors[0].startswith("meshmark: error:")):
        return f"status 2 without an error line: {stderr[:300]!r}"
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--cli-every",
        type=int,
        default=8,
        help="run the CLI on every n-th case (compiles per vertex count)",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/fuzz_loader.json")
    ap.add_argument("--cases", type=int, help="stop after this many cases (default: no limit)")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="a few seconds' check that the script runs: 6 cases (the first one "
        "through the CLI's detect and embed)",
    )
    args = ap.parse_args(argv)
    if args.smoke and args.out == ap.get_default("out"):
        ap.error("--smoke needs --out (a scratch path, never the committed results)")
    if args.smoke:
        args.cases = 6
    rng = random.Random(args.seed)
    outcomes, crashes, alarms = Counter(), [], []
    per_seed = Counter()
    slowest = (0.0, "")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        seeds = seed_files(tmp)
        key_file = tmp / "fuzz.key"
        mm.Key.from_secret(2024).save(key_file)
        start = time.perf_counter()
        case = 0
        while time.perf_counter() - start < args.seconds and (
            args.cases is None or case < args.cases
        ):
            name = rng.choice(sorted(seeds))
            data, ops = mutate(seeds[name], rng)
            path = tmp / f"case{case}{Path(name).suffix}"
            path.write_bytes(data)
            per_seed[name] += 1
            where = {"case": case, "seed_file": name, "mutations": ops, "size": len(data)}
            t = time.perf_counter()
            try:
                mesh = mm.load_mesh(path)
                outcomes["load_ok"] += 1
            except mm.MeshmarkError as exc:
                outcomes[f"load_{type(exc).__name__}"] += 1
                mesh = None
            except Exception as exc:  # noqa: BLE001
                outcomes["load_crash"] += 1
                crashes.append(
                    {
                        **where,
                        "stage": "load_mesh",
                        "error": f"{type(exc).__name__}: {exc}"[:500],
                        "traceback": traceback.format_exc()[-1500:],
                    }
                )
                mesh = None
            if case % args.cli_every == 0:
                rc, stdout, stderr, exc = run_cli(
                    ["detect", path, "--key-file", key_file, "--json"]
                )
                problem = exc or cli_problem(rc, stderr)
                outcomes[f"cli_detect_rc{rc}"] += 1
                if problem:
                    crashes.append({**where, "stage": "cli detect", "error": problem[:500]})
                elif rc == 0 and json.loads(stdout)["watermarked"]:
                    alarms.append(where)
                if mesh is not None and case % (4 * args.cli_every) == 0:
                    out = tmp / f"marked{case}{Path(name).suffix}"
                    rc, _, stderr, exc = run_cli(["embed", path, out, "--key-file", key_file])
                    problem = exc or cli_problem(rc, stderr)
                    outcomes[f"cli_embed_rc{rc}"] += 1
                    left = [p.name for p in tmp.iterdir() if p.name.endswith(".tmp")]
                    if rc != 0 and out.exists():
                        problem = problem or "output file left after a failed embed"
                    if left:
                        problem = problem or f"temporary files left: {left}"
                    if problem:
                        crashes.append({**where, "stage": "cli embed", "error": problem[:500]})
                    out.unlink(missing_ok=True)
            elapsed = time.perf_counter() - t
            if elapsed > slowest[0]:
                slowest = (elapsed, f"case {case} from {name} ({ops})")
            path.unlink()
            case += 1
        seconds = time.perf_counter() - start
    result = {
        "seconds": seconds,
        "cases": case,
        "crashes": len(crashes),
        "false_alarms_on_unmarked_seeds": len(alarms),
        "outcomes": dict(sorted(outcomes.items())),
        "cases_per_seed_file": dict(sorted(per_seed.items())),
        "slowest_case_seconds": slowest[0],
        "slowest_case": slowest[1],
        "crash_details": crashes[:50],
        "false_alarm_details": alarms[:50],
        "rng_seed": args.seed,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(
        f"{case} cases in {seconds:.0f} s: {len(crashes)} crashes, {len(alarms)} false "
        f"alarms; outcomes {dict(outcomes)}"
    )
    for c in crashes[:10]:
        print(" ", c["stage"], c["seed_file"], c["mutations"], c["error"][:200])
    return 1 if crashes or alarms else 0


if __name__ == "__main__":
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    sys.exit(main())
