"""Scenes in files (issue 21 A): a multi-object GLB or OBJ marked object by object, then
each object pulled out alone and the scene with one node moved, detected.

    nice -n 10 python benchmarks/scene_files_study.py [--keys 4]

Scenes of 2, 3 and 5 shared meshes (>= 5k vertices each), each under its own node transform
(random rotation, uniform scale, translation: laid out along x without overlap), written as
GLB with ``trimesh.Scene.export``, and one OBJ of 3 meshes as ``o`` objects. Each key: the
CLI default (``meshmark embed scene.glb out.glb --key-file K``, in process, so compilations
are shared), then

- **pulled out**: each node exported alone (trimesh: its geometry under its world transform)
  to a GLB of its own (OBJ: ``parts.part_mesh`` of the marked file, written as PLY), tested
  with ``mm.detect`` (the default, ``search="robust"``);
- **node moved**: one node's transform composed with a rotation of 1 rad about a random axis
  and a shift of up to 1 (a JSON edit of the marked GLB; OBJ: its ``v`` rows moved), tested
  with ``meshmark detect``'s test (``parts.detect_scene``: the file's z, and the moved
  object's own z and whether it carries the mark at the corrected level) and, for
  reference, ``mm.detect`` on the file read as one mesh;
- **alone**: the object's unmarked geometry marked by ``mm.embed`` alone and tested, beside
  its own z in the marked file (the CLI's per-object self-check).

False alarms: the same tests with another key on the marked files (``--null-keys`` per key).
Writes benchmarks/results/scene_files_study.json (or ``--out``). Since 0.4.0 the CLI default
is the two-mark default: objects that take the surface mark carry both.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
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
OUT = Path(__file__).resolve().parent / "results" / "scene_files_study.json"
SCENES = {
    "glb-2": ["bob.obj", "fandisk.obj"],
    "glb-3": ["bob.obj", "rocker-arm.obj", "foot_vhacd.off"],
    "glb-5": ["bob.obj", "fandisk.obj", "foot_vhacd.off", "rocker-arm.obj", "fish.off"],
    "obj-3": ["fandisk.obj", "rocker-arm.obj", "foot_vhacd.off"],
}


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def layout(meshes, rng) -> list[np.ndarray]:
    """A 4x4 node transform per mesh: rotation, scale to a box diagonal of 0.7-1.4, placed
    along x with gaps of 0.3 diagonals."""
    out, x = [], 0.0
    for mesh in meshes:
        v = np.asarray(mesh.vertices)
        rot = random_rotation(rng)
        scale = rng.uniform(0.7, 1.4) / np.linalg.norm(np.ptp(v, axis=0))
        w = v @ (scale * rot).T
        lo, hi = w.min(axis=0), w.max(axis=0)
        m = np.eye(4)
        m[:3, :3] = scale * rot
        m[:3, 3] = [x - lo[0], -0.5 * (lo[1] + hi[1]), -0.5 * (lo[2] + hi[2])]
        out.append(m)
        x += (hi[0] - lo[0]) + 0.3
    return out


def write_glb(path: Path, names, meshes, transforms) -> None:
    import trimesh

    scene = trimesh.Scene()
    for name, mesh, m in zip(names, meshes, transforms, strict=True):
        geometry = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
        scene.add_geometry(geometry, node_name=name, geom_name=name, transform=m)
    path.write_bytes(scene.export(file_type="glb"))


def write_obj(path: Path, names, meshes, transforms) -> None:
    rows, base = [], 0
    for name, mesh, m in zip(names, meshes, transforms, strict=True):
        w = np.asarray(mesh.vertices) @ m[:3, :3].T + m[:3, 3]
        rows.append(f"o {name}")
        rows += [f"v {a!r} {b!r} {c!r}" for a, b, c in w.tolist()]
        rows += [f"f {a} {b} {c}" for a, b, c in (np.asarray(mesh.faces) + base + 1).tolist()]
        base += w.shape[0]
    path.write_text("\n".join(rows) + "\n")


def cli(argv) -> dict:
    from meshmark_jax.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(argv)
    if rc != 0:
        raise RuntimeError(f"meshmark {' '.join(argv)}: exit {rc}")
    return json.loads(out.getvalue())


def pulled_out(marked: Path, folder: Path) -> dict:
    """Each object of a marked file alone, as ``Mesh`` (GLB: a file per node, read back)."""
    import trimesh

    import meshmark_jax as mm
    from meshmark_jax.parts import load_scene, part_mesh

    if marked.suffix == ".obj":
        scene = load_scene(marked)
        return {p.name: part_mesh(scene.mesh, p) for p in scene.parts}
    loaded, out = trimesh.load(str(marked), process=False), {}
    for node in loaded.graph.nodes_geometry:
        transform, name = loaded.graph[node]
        geometry = loaded.geometry[name].copy()
        geometry.apply_transform(transform)
        path = folder / f"alone-{node}.glb"
        path.write_bytes(geometry.export(file_type="glb"))
        out[node] = mm.load_mesh(path)
    return out


def move_one(marked: Path, dst: Path, name: str, rng) -> None:
    """One object rigidly moved: the GLB node's matrix, or the OBJ object's ``v`` rows."""
    from meshmark_jax.io.gltf import join_glb, split_glb

    turn = np.eye(4)
    axis = rng.normal(size=3)
    angle = 1.0
    k = np.cross(np.eye(3), axis / np.linalg.norm(axis))
    turn[:3, :3] = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    turn[:3, 3] = rng.uniform(-1.0, 1.0, 3)
    if marked.suffix == ".glb":
        doc, binary = split_glb(marked.read_bytes())
        node = next(n for n in doc["nodes"] if n.get("name") == name)
        local = np.array(node.pop("matrix", np.eye(4).reshape(-1)), float).reshape(4, 4).T
        node["matrix"] = (turn @ local).T.reshape(-1).tolist()
        dst.write_bytes(join_glb(doc, binary))
        return
    lines, current = marked.read_text().splitlines(), None
    for i, line in enumerate(lines):
        if line.startswith("o "):
            current = line[2:].strip()
        elif line.startswith("v ") and current == name:
            p = np.array([float(t) for t in line.split()[1:4]])
            q = turn[:3, :3] @ p + turn[:3, 3]
            lines[i] = "v " + " ".join(repr(float(c)) for c in q)
    dst.write_text("\n".join(lines) + "\n")


def one_trial(label, names, meshes, transforms, key_index, folder, null_keys) -> dict:
    import meshmark_jax as mm
    from meshmark_jax.parts import detect_scene, load_scene

    suffix = ".obj" if label.startswith("obj") else ".glb"
    src, out = folder / f"{label}{suffix}", folder / f"{label}-k{key_index}{suffix}"
    (write_obj if suffix == ".obj" else write_glb)(src, names, meshes, transforms)
    key_file = folder / f"k{key_index}.key"
    key = mm.Key.from_secret(f"scene-files-study-{key_index}")
    if not key_file.exists():
        key.save(key_file)
    t0 = time.perf_counter()
    report = cli(["embed", str(src), str(out), "--key-file", str(key_file), "--json", "--force"])
    seconds = time.perf_counter() - t0
    in_file = {o["name"]: o for o in report.get("objects", [])}
    alone = pulled_out(out, folder)
    unmarked = pulled_out(src, folder / "src") if suffix == ".obj" else None
    rows = []
    for i, name in enumerate(names):
        det = mm.detect(alone[name], key)
        base = unmarked[name] if unmarked is not None else _world(meshes[i], transforms[i])
        own = mm.detect(mm.embed(base, key), key, search="off")
        nulls = [
            mm.detect(alone[name], mm.Key.from_secret(f"null-{key_index}-{j}"))
            for j in range(null_keys)
        ]
        rows.append(
            {
                "object": name,
                "vertices": alone[name].n_vertices,
                "z_in_file": in_file.get(name, {}).get("z"),
                "z_pulled_out": det.z,
                "detected_pulled_out": det.watermarked,
                "z_marked_alone": own.z,
                "null_z_max": max((d.z for d in nulls), default=None),
                "null_false_alarms": sum(d.watermarked for d in nulls),
            }
        )
    moved_name = names[key_index % len(names)]
    moved = folder / f"{label}-k{key_index}-moved{suffix}"
    move_one(out, moved, moved_name, np.random.default_rng(100 + key_index))
    scene_found = detect_scene(load_scene(moved), key)
    found = scene_found.detection
    own = next(o for o in scene_found.objects if o.name == moved_name)
    as_one = mm.detect(mm.load_mesh(moved), key)
    null_moved = [
        detect_scene(load_scene(moved), mm.Key.from_secret(f"null-m-{key_index}-{j}")).detection
        for j in range(null_keys)
    ]
    return {
        "scene": label,
        "key": key_index,
        "embed_seconds": seconds,
        "file_z": report["z"],
        "objects": rows,
        "moved": {
            "object": moved_name,
            "z": found.z,
            "detected": found.watermarked,
            "frame": found.frame,
            "frames_tested": found.frames_tested,
            "moved_object_z": own.z,
            "moved_object_carries_mark": own.carries_mark,
            "z_as_one_mesh": as_one.z,
            "detected_as_one_mesh": as_one.watermarked,
            "null_false_alarms": sum(d.watermarked for d in null_moved),
        },
    }


def _world(mesh, m):
    import meshmark_jax as mm

    return mm.Mesh(np.asarray(mesh.vertices) @ m[:3, :3].T + m[:3, 3], mesh.faces)


def summarise(trials) -> dict:
    objs = [r for t in trials for r in t["objects"] if r["vertices"] >= 5000]
    moved = [t["moved"] for t in trials]
    ratio = [r["z_in_file"] / r["z_marked_alone"] for r in objs if r["z_in_file"]]
    return {
        "pulled_out_trials": len(objs),
        "pulled_out_tpr": float(np.mean([r["detected_pulled_out"] for r in objs])),
        "pulled_out_z_min": float(min(r["z_pulled_out"] for r in objs)),
        "pulled_out_z_median": float(np.median([r["z_pulled_out"] for r in objs])),
        "moved_trials": len(moved),
        "moved_tpr": float(np.mean([m["detected"] for m in moved])),
        "moved_z_min": float(min(m["z"] for m in moved)),
        "moved_object_carries_mark": float(
            np.mean([m["moved_object_carries_mark"] for m in moved])
        ),
        "moved_object_z_min": float(min(m["moved_object_z"] for m in moved)),
        "moved_as_one_mesh_tpr": float(np.mean([m["detected_as_one_mesh"] for m in moved])),
        "z_in_file_over_alone_median": float(np.median(ratio)),
        "z_in_file_over_alone_min": float(min(ratio)),
        "false_alarms": int(
            sum(r["null_false_alarms"] for r in objs) + sum(m["null_false_alarms"] for m in moved)
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--keys", type=int, default=4)
    parser.add_argument("--null-keys", type=int, default=2)
    parser.add_argument("--out", type=Path, default=OUT, help="where the JSON goes")
    args = parser.parse_args()
    import meshmark_jax as mm

    loaded = {}
    trials = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "src").mkdir()
        for label, files in SCENES.items():
            meshes = [loaded.setdefault(f, mm.load_mesh(MESHES / f)) for f in files]
            names = [Path(f).stem for f in files]
            for k in range(args.keys):
                transforms = layout(meshes, np.random.default_rng(1000 * k + len(files)))
                trial = one_trial(label, names, meshes, transforms, k, folder, args.null_keys)
                trials.append(trial)
                print(
                    label,
                    k,
                    f"file z {trial['file_z']:.2f}",
                    "pulled out z",
                    [round(r["z_pulled_out"], 2) for r in trial["objects"]],
                    "moved z",
                    round(trial["moved"]["z"], 2),
                    trial["moved"]["frame"],
                    flush=True,
                )
    summary = summarise(trials)
    n_null = sum(len(t["objects"]) + 1 for t in trials) * args.null_keys
    summary["null_tests"] = n_null
    args.out.parent.mkdir(exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "keys": args.keys,
                "null_keys": args.null_keys,
                "scenes": SCENES,
                "summary": summary,
                "trials": trials,
                "seconds": time.perf_counter() - t0,
            },
            indent=2,
        )
        + "\n"
    )
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
