"""Scenes in files (issue 21 A): each object of a multi-object file carries the mark alone.

A GLB of spot, a bumpy ellipsoid and a tiny icosphere under node transforms is marked with the
CLI default; then one object pulled out into a file of its own, and the scene with one node
moved, are still detected, and the tiny object is named as too small to carry a mark. Files
of one object (every single-mesh file) behave as before: no parts, the same detection.
"""

import contextlib
import io
import json

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.cli import main
from meshmark_jax.io.gltf import join_glb, split_glb
from meshmark_jax.parts import (
    MIN_OBJECT_VERTICES,
    Scene,
    detect_scene,
    load_scene,
    part_mesh,
)

KEY_SECRET = 2105
TF = trimesh.transformations


def bumpy(subdivisions: int, seed: int, scale) -> trimesh.Trimesh:
    sphere = trimesh.creation.icosphere(subdivisions)
    rng = np.random.default_rng(seed)
    v = sphere.vertices * scale * (1.0 + 0.01 * rng.standard_normal((len(sphere.vertices), 1)))
    return trimesh.Trimesh(v, sphere.faces, process=False)


def scene_glb(path) -> dict[str, np.ndarray]:
    """Write the three-object GLB; returns each node's world transform."""
    spot = mm.load_mesh(mm.bundled_mesh_path())
    nodes = {
        "spot": (
            trimesh.Trimesh(spot.vertices, spot.faces, process=False),
            TF.rotation_matrix(0.5, [0, 1, 0]) @ TF.scale_matrix(1.3),
        ),
        "ell": (bumpy(4, 0, (1.0, 0.6, 0.4)), TF.translation_matrix([2.5, 0.2, -0.3])),
        "tiny": (bumpy(1, 1, (0.2, 0.15, 0.1)), TF.translation_matrix([-1.5, 1.0, 0.0])),
    }
    scene = trimesh.Scene()
    for name, (geometry, transform) in nodes.items():
        scene.add_geometry(geometry, node_name=name, geom_name=name, transform=transform)
    path.write_bytes(scene.export(file_type="glb"))
    return {name: transform for name, (_, transform) in nodes.items()}


def run_cli(argv) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(argv)
    return rc, out.getvalue()


@pytest.fixture(scope="module")
def marked_scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scene")
    src, out, key = folder / "scene.glb", folder / "scene-marked.glb", folder / "owner.key"
    scene_glb(src)
    mm.Key.from_secret(KEY_SECRET).save(key)
    rc, report = run_cli(["embed", str(src), str(out), "--key-file", str(key)])
    assert rc == 0
    return {"src": src, "out": out, "key": key, "report": report, "folder": folder}


def pull_out(marked, node: str, path) -> mm.Mesh:
    """The node's mesh in world coordinates, exported to a file of its own and read back."""
    loaded = trimesh.load(str(marked), process=False)
    transform, name = loaded.graph[node]
    geometry = loaded.geometry[name].copy()
    geometry.apply_transform(transform)
    path.write_bytes(geometry.export(file_type="glb"))
    return mm.load_mesh(path)


def test_the_objects_of_a_glb_are_its_nodes_in_world_coordinates(tmp_path):
    transforms = scene_glb(tmp_path / "s.glb")
    scene = load_scene(tmp_path / "s.glb")
    mesh = mm.load_mesh(tmp_path / "s.glb")
    np.testing.assert_array_equal(scene.mesh.vertices, mesh.vertices)
    np.testing.assert_array_equal(scene.mesh.faces, mesh.faces)
    assert [p.name for p in scene.parts] == ["spot", "ell", "tiny"]  # the largest first
    assert [p.vertices.size for p in scene.parts] == [2930, 2562, 42]
    assert sum(p.faces.size for p in scene.parts) == mesh.n_faces  # every face, once
    ell = part_mesh(scene.mesh, scene.parts[1])
    local = bumpy(4, 0, (1.0, 0.6, 0.4)).vertices
    world = local @ transforms["ell"][:3, :3].T + transforms["ell"][:3, 3]
    np.testing.assert_allclose(np.sort(ell.vertices, axis=0), np.sort(world, axis=0), atol=1e-5)


def obj_text(kind: str, names: list[str]) -> str:
    """Two tetrahedra, each under ``kind`` (``o`` or ``g``) rows named ``names``."""
    rows = []
    for k, name in enumerate(names):
        base = 4 * k
        rows.append(f"{kind} {name}")
        rows += [
            f"v {x + 3 * k} {y} {z}" for x, y, z in [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
        ]
        rows += [
            f"f {base + a} {base + b} {base + c}"
            for a, b, c in [(1, 2, 3), (1, 2, 4), (1, 3, 4), (2, 3, 4)]
        ]
    return "\n".join(rows) + "\n"


def test_obj_objects_are_o_rows_else_g_groups(tmp_path):
    path = tmp_path / "o.obj"
    path.write_text(obj_text("o", ["left", "right"]))
    scene = load_scene(path)
    assert [(p.name, p.vertices.size) for p in scene.parts] == [("left", 4), ("right", 4)]
    assert part_mesh(scene.mesh, scene.parts[1]).vertices[:, 0].min() == 3.0
    path.write_text(obj_text("g", ["head tail", "body"]))  # the whole g row names a group
    assert [p.name for p in load_scene(path).parts] == ["head tail", "body"]
    path.write_text("o only\n" + obj_text("g", ["a", "b"]).replace("g ", "s "))
    assert load_scene(path).parts == ()  # one object: the file is one mesh, as before
    # relative indices count back from the rows seen so far
    path.write_text(obj_text("o", ["a", "b"]).replace("f 5 6 7", "f -4 -3 -2"))
    assert [p.vertices.size for p in load_scene(path).parts] == [4, 4]


def test_a_single_mesh_file_has_no_parts_and_detects_as_before(spot_path, spot_marked):
    scene = load_scene(spot_path)
    assert scene.parts == ()
    key = mm.Key.from_secret(1234)
    found = detect_scene(Scene(spot_marked), key)
    plain = mm.detect(spot_marked, key)
    assert found.objects == () and found.to_dict().keys() == plain.to_dict().keys()
    assert found.detection.frame == plain.frame
    assert found.detection.frames_tested == plain.frames_tested
    assert found.detection.z == pytest.approx(plain.z, abs=1e-6)


def test_embed_report_and_record_name_each_object(marked_scene):
    report = marked_scene["report"]
    assert "objects: 2 of 3 marked, each in its own frame" in report
    assert "tiny (42 vertices): too small to carry a mark" in report
    record = json.loads((marked_scene["folder"] / "scene-marked.glb.mark.json").read_text())
    objects = {o["name"]: o for o in record["objects"]}
    assert objects["spot"]["carries_mark"] and objects["ell"]["carries_mark"]
    assert objects["spot"]["z"] > 5.0 and objects["ell"]["z"] > 5.0
    assert not objects["tiny"]["tested"] and not objects["tiny"]["carries_mark"]
    assert str(MIN_OBJECT_VERTICES) in objects["tiny"]["note"]
    # the record names what the objects got, not what the mode writes where every mark takes:
    # both objects here are too small for the surface mark, so the file carries intervals only
    assert objects["tiny"]["carriers"] == []
    assert all("intervals" in objects[n]["carriers"] for n in ("spot", "ell"))
    union = sorted({c for o in record["objects"] for c in o["carriers"]})
    assert record["carriers"] == union


@pytest.mark.parametrize("node", ["spot", "ell"])
def test_each_object_pulled_out_alone_is_detected(marked_scene, node, tmp_path):
    alone = pull_out(marked_scene["out"], node, tmp_path / f"{node}.glb")
    det = mm.detect(alone, KEY_SECRET)
    assert det.watermarked and det.z > 5.0
    assert not mm.detect(alone, KEY_SECRET + 1).watermarked  # another key


def move_node(src, dst, node: str, matrix: np.ndarray) -> None:
    """Copy a GLB with ``node``'s local transform composed with ``matrix`` (JSON edit)."""
    doc, binary = split_glb(src.read_bytes())
    entry = next(n for n in doc["nodes"] if n.get("name") == node)
    local = np.array(entry.pop("matrix", np.eye(4).reshape(-1)), float).reshape(4, 4).T
    for field in ("translation", "rotation", "scale"):
        assert field not in entry  # trimesh writes a matrix
    entry["matrix"] = (matrix @ local).T.reshape(-1).tolist()
    dst.write_bytes(join_glb(doc, binary))


def test_the_scene_with_one_node_moved_is_detected_and_names_the_object(marked_scene, tmp_path):
    moved = tmp_path / "moved.glb"
    turn = TF.translation_matrix([0.4, -0.7, 1.1]) @ TF.rotation_matrix(1.0, [1, 1, 0])
    move_node(marked_scene["out"], moved, "spot", turn)
    scene = load_scene(moved)
    found = detect_scene(scene, KEY_SECRET)
    det = found.detection
    assert det.watermarked and det.frame.startswith("object ")
    tested = [o for o in found.objects if o.tested]
    assert [o.name for o in tested] == ["spot", "ell"]
    assert all(o.carries_mark for o in tested)
    # the exact Bonferroni bound over the whole and the objects tested
    assert det.frames_tested > len(tested)
    assert det.p_value >= (len(tested) + 1) * min(o.p_value for o in tested) * (1 - 1e-9)
    rc, text = run_cli(["detect", str(moved), "--key-file", str(marked_scene["key"])])
    assert rc == 0 and "WATERMARKED" in text and "spot (2,930 vertices): z =" in text
    assert "too small to carry a mark" in text


def test_an_unmarked_scene_is_not_detected(marked_scene):
    found = detect_scene(load_scene(marked_scene["src"]), KEY_SECRET)
    assert not found.detection.watermarked
    assert not any(o.carries_mark for o in found.objects)


def test_whole_scene_flag_marks_one_mesh_in_one_frame(marked_scene, tmp_path):
    out = tmp_path / "whole.glb"
    rc, report = run_cli(
        [
            "embed",
            str(marked_scene["src"]),
            str(out),
            "--key-file",
            str(marked_scene["key"]),
            "--whole-scene",
            "--json",
        ]
    )
    assert rc == 0
    result = json.loads(report)
    assert "objects" not in result and result["watermarked"]
    # one frame for the whole file: the ellipsoid pulled out alone is not detected
    ell = pull_out(out, "ell", tmp_path / "ell.glb")
    assert not mm.detect(ell, KEY_SECRET).watermarked
