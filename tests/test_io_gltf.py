"""glTF/GLB written back field for field: only POSITION data and its bounds change.

Files come from trimesh's exporter and are then edited by hand to carry what modellers write
(copyright, extras, extensions, node names and order, a node hierarchy with transforms).
"""

import base64
import json

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.cli import main
from meshmark_jax.io.gltf import split_glb


def bumpy(subdivisions: int = 3, seed: int = 0, scale=(1.0, 0.6, 0.4)) -> trimesh.Trimesh:
    sphere = trimesh.creation.icosphere(subdivisions)
    rng = np.random.default_rng(seed)
    v = sphere.vertices * scale * (1.0 + 0.02 * rng.standard_normal((len(sphere.vertices), 1)))
    return trimesh.Trimesh(v, sphere.faces, process=False)


def two_mesh_scene() -> trimesh.Scene:
    scene = trimesh.Scene()
    tf = trimesh.transformations
    turn = tf.rotation_matrix(0.4, [0, 0, 1]) @ tf.scale_matrix(1.5)
    spot = mm.load_mesh(mm.bundled_mesh_path())  # a real model as the scene's main mesh
    body = trimesh.Trimesh(spot.vertices, spot.faces, process=False)
    scene.add_geometry(body, node_name="body", geom_name="body", transform=turn)
    scene.add_geometry(
        bumpy(2, 1, (0.3, 0.2, 0.2)),
        node_name="ear",
        geom_name="ear",
        transform=tf.translation_matrix([0.9, 0.3, 0.1]),
    )
    return scene


def decorate(doc: dict) -> dict:
    """What exporters add and the writer must keep; a parent node with TRS over the meshes."""
    doc["asset"]["copyright"] = "(c) 2026 a modeller"
    doc["asset"]["extras"] = {"tool": "hand"}
    doc["extras"] = {"licence": "CC-BY", "n": [1, 2.5]}
    doc["extensionsUsed"] = ["EXT_example"]
    doc["extensions"] = {"EXT_example": {"keep": True}}
    roots = doc["scenes"][0]["nodes"]
    doc["nodes"].append(
        {
            "name": "root",
            "children": roots,
            "translation": [0.1, -0.2, 0.3],
            "rotation": [0.0, 0.38268343, 0.0, 0.92387953],
            "scale": [2, 2, 2],
        }
    )
    doc["scenes"][0]["nodes"] = [len(doc["nodes"]) - 1]
    doc["nodes"][0]["extras"] = {"keep": "me"}
    return doc


def embed_like(mesh: mm.Mesh) -> mm.Mesh:
    shift = np.zeros_like(mesh.vertices)
    shift[::3] = 1e-3 * (mesh.vertices.max() - mesh.vertices.min())
    return mm.Mesh(mesh.vertices + shift, mesh.faces)


def strip_positions(doc: dict) -> dict:
    """The document without what a rewrite may change: POSITION bounds and buffer uris."""
    doc = json.loads(json.dumps(doc))
    for mesh in doc["meshes"]:
        for prim in mesh["primitives"]:
            acc = doc["accessors"][prim["attributes"]["POSITION"]]
            acc.pop("min", None), acc.pop("max", None)
    for buf in doc.get("buffers", []):
        buf.pop("uri", None)
    return doc


def corners(mesh: mm.Mesh) -> np.ndarray:
    return mesh.vertices[mesh.faces]


def test_glb_keeps_every_json_field_and_non_position_byte(tmp_path):
    doc, binary = split_glb(two_mesh_scene().export(file_type="glb"))
    src, out = tmp_path / "in.glb", tmp_path / "out.glb"
    src.write_bytes(mm.io.gltf.join_glb(decorate(doc), binary))
    mesh = mm.load_mesh(src)
    moved = embed_like(mesh)
    back = mm.io.write_verified(moved, out, template=src, original=mesh)
    np.testing.assert_allclose(corners(back), corners(moved), rtol=0, atol=1e-6)
    doc_in, bin_in = split_glb(src.read_bytes())
    doc_out, bin_out = split_glb(out.read_bytes())
    assert strip_positions(doc_out) == strip_positions(doc_in)
    assert list(doc_out) == list(doc_in)  # top-level order too
    assert [n.get("name") for n in doc_out["nodes"]] == [n.get("name") for n in doc_in["nodes"]]
    assert len(bin_in) == len(bin_out)
    position_bytes = np.zeros(len(bin_in), bool)
    for mesh_json in doc_in["meshes"]:
        acc = doc_in["accessors"][mesh_json["primitives"][0]["attributes"]["POSITION"]]
        view = doc_in["bufferViews"][acc["bufferView"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        position_bytes[start : start + 12 * acc["count"]] = True
    a, b = np.frombuffer(bin_in, np.uint8), np.frombuffer(bin_out, np.uint8)
    np.testing.assert_array_equal(a[~position_bytes], b[~position_bytes])
    assert np.any(a[position_bytes] != b[position_bytes])
    for m in doc_out["meshes"]:  # bounds follow the new data
        acc = doc_out["accessors"][m["primitives"][0]["attributes"]["POSITION"]]
        view = doc_out["bufferViews"][acc["bufferView"]]
        rows = np.frombuffer(bin_out, "<f4", 3 * acc["count"], view.get("byteOffset", 0))
        assert acc["max"] == rows.reshape(-1, 3).max(axis=0).tolist()
        assert acc["min"] == rows.reshape(-1, 3).min(axis=0).tolist()


def test_gltf_with_external_buffers_through_the_cli(tmp_path, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    files = two_mesh_scene().export(file_type="gltf")
    files["model.gltf"] = json.dumps(decorate(json.loads(files["model.gltf"]))).encode()
    for name, data in files.items():
        (folder / name).write_bytes(data)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    key = tmp_path / "k.key"
    mm.Key.from_secret(99).save(key)
    out = tmp_path / "out" / "marked.gltf"
    out.parent.mkdir()
    assert main(["embed", str(folder / "model.gltf"), str(out), "--key-file", str(key)]) == 0
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # input untouched
    doc_in, doc_out = json.loads(files["model.gltf"]), json.loads(out.read_text())
    assert strip_positions(doc_out) == strip_positions(doc_in)
    assert [b["uri"] for b in doc_out["buffers"]] == [
        f"marked_{k}.bin" for k in range(len(doc_in["buffers"]))
    ]
    assert all((out.parent / b["uri"]).exists() for b in doc_out["buffers"])
    assert mm.detect(mm.load_mesh(out), 99).watermarked
    assert "z =" in capsys.readouterr().out


def test_gltf_with_data_uris_stays_embedded(tmp_path):
    data = two_mesh_scene().export(file_type="gltf", embed_buffers=True)["model.gltf"]
    src, out = tmp_path / "in.gltf", tmp_path / "out.gltf"
    src.write_bytes(data)
    mesh = mm.load_mesh(src)
    moved = embed_like(mesh)
    back = mm.io.write_verified(moved, out, template=src, original=mesh)
    np.testing.assert_allclose(corners(back), corners(moved), rtol=0, atol=1e-6)
    doc = json.loads(out.read_text())
    assert all(b["uri"].startswith("data:application/octet-stream;base64,") for b in doc["buffers"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.gltf", "out.gltf"]
    doc_in = json.loads(data)
    assert strip_positions(doc) == strip_positions(doc_in)
    new = [base64.b64decode(b["uri"].split(",", 1)[1]) for b in doc["buffers"]]
    old = [base64.b64decode(b["uri"].split(",", 1)[1]) for b in doc_in["buffers"]]
    assert [len(b) for b in new] == [len(b) for b in old]
    assert 0 < sum(a != b for a, b in zip(new, old, strict=True)) < len(old)  # positions only


def instanced_glb(path) -> None:
    scene = trimesh.Scene()
    part = bumpy(3)
    scene.add_geometry(part, node_name="left", geom_name="part")
    scene.add_geometry(
        part,
        node_name="right",
        geom_name="part",
        transform=trimesh.transformations.translation_matrix([3.0, 0, 0]),
    )
    path.write_bytes(scene.export(file_type="glb"))


def test_instanced_glb_is_refused_before_the_work_and_converts(tmp_path, capsys):
    src = tmp_path / "inst.glb"
    instanced_glb(src)
    mesh = mm.load_mesh(src)
    assert mesh.n_vertices == 2 * len(bumpy(3).vertices)  # both instances are analysed
    with pytest.raises(mm.MeshFormatError, match="instancing"):
        mm.save_mesh(embed_like(mesh), tmp_path / "a.glb", template=src, original=mesh)
    key = tmp_path / "k.key"
    mm.Key.from_secret(5).save(key)
    rc = main(["embed", str(src), str(tmp_path / "b.glb"), "--key-file", str(key)])
    err = capsys.readouterr().err
    assert rc == 2 and "instancing" in err and ".ply" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inst.glb", "k.key"]
    rc = main(["embed", str(src), str(tmp_path / "flat.ply"), "--key-file", str(key)])
    assert rc == 0 and "plain PLY" in capsys.readouterr().err
    assert mm.detect(mm.load_mesh(tmp_path / "flat.ply"), 5).watermarked


def test_new_buffers_never_replace_the_inputs_and_need_force_over_others(tmp_path):
    files = two_mesh_scene().export(file_type="gltf")
    doc = json.loads(files.pop("model.gltf"))
    renamed = {}
    for k, buf in enumerate(doc["buffers"]):  # the input's buffers carry the output's names
        renamed[f"marked_{k}.bin"] = files[buf["uri"]]
        buf["uri"] = f"marked_{k}.bin"
    for name, data in renamed.items():
        (tmp_path / name).write_bytes(data)
    src = tmp_path / "model.gltf"
    src.write_text(json.dumps(doc))
    mesh = mm.load_mesh(src)
    for force in (False, True):
        with pytest.raises(mm.OutputExistsError, match="input's buffer"):
            mm.save_mesh(
                embed_like(mesh), tmp_path / "marked.gltf", template=src, original=mesh, force=force
            )
    assert {n: (tmp_path / n).read_bytes() for n in renamed} == renamed
    other = tmp_path / "other"
    other.mkdir()
    (other / "marked_0.bin").write_bytes(b"keep")
    with pytest.raises(mm.OutputExistsError, match="exists"):
        mm.save_mesh(embed_like(mesh), other / "marked.gltf", template=src, original=mesh)
    assert (other / "marked_0.bin").read_bytes() == b"keep"
    mm.save_mesh(embed_like(mesh), other / "marked.gltf", template=src, original=mesh, force=True)
    assert (other / "marked_0.bin").read_bytes() != b"keep"
