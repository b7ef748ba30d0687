"""glTF 2.0 (``.glb``, ``.gltf``): the default scene read as one mesh in world coordinates.

Reading goes through trimesh, which walks the default scene's node tree and applies each
node's transform (``matrix``, then translation, rotation, scale) to its meshes' primitives;
the detector sees the union of those world-space triangles. Writing keeps the file: the JSON
is read, only the float ``POSITION`` accessors' data and their ``min``/``max`` change, and every
other field (asset, copyright, extras, extensions, node order, materials, other attributes) is
written back as it was. A ``.glb`` keeps its binary chunk's layout. A ``.gltf`` with external
``.bin`` buffers gets new buffers beside the output (``out.bin``, or ``out_0.bin``, ... for
several); the input's own files are never written. Embedded (data URI) buffers stay embedded.

A scene's objects (``read_objects``) are its nodes that draw a mesh, each with the world
positions of its triangle primitives' vertices: ``meshmark_jax.parts`` marks and tests each
object in its own frame, so that one node pulled out of the file or moved still holds a mark.

A mesh drawn by two or more nodes (instancing) is refused: the file holds one copy of its
vertices, so its instances cannot carry the different displacements the scene-as-one-mesh
mark gives them, and a written file would not read back as the marked mesh. Writing the
scene to another format (``.ply``, ``.obj``) flattens it into one marked mesh.
"""

from __future__ import annotations

import base64
import json
import os
import struct
from pathlib import Path
from urllib.parse import quote, unquote

import numpy as np

from ..core.errors import MeshFormatError, OutputExistsError
from .rows import PositionMap, Written
from .sniff import trimesh_arrays

__all__ = [
    "check_template",
    "check_uncompressed",
    "companion_names",
    "drawn_meshes",
    "drawn_nodes",
    "join_glb",
    "read",
    "read_objects",
    "rewrite",
    "split_glb",
]

_JSON, _BIN = 0x4E4F534A, 0x004E4942
_FLOAT, _TRIANGLES = 5126, 4


def read(path: Path, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (m, 3), faces (f, 3))`` of the default scene, node transforms applied.

    Raises:
        MeshFormatError: the geometry is compressed (Draco, meshopt), which trimesh does not
            decode: it would read every position as the origin.
    """
    check_uncompressed(path, raw)
    return trimesh_arrays(path, raw, text=False)


#: Geometry compression extensions (the reader decodes neither) and their common names.
_COMPRESSION = {
    "KHR_draco_mesh_compression": "Draco",
    "EXT_meshopt_compression": "meshopt",
    "KHR_meshopt_compression": "meshopt",
}


def check_uncompressed(path: Path, raw: bytes) -> None:
    """Raise ``MeshFormatError`` if the file requires, or its primitives or buffer views use,
    a geometry compression extension. A document that does not parse is left to trimesh."""
    try:
        doc = _document(raw, path)[0]
    except (MeshFormatError, ValueError):
        return
    if not isinstance(doc, dict):
        return
    found = set(doc.get("extensionsRequired") or ())
    for mesh in doc.get("meshes") or ():
        for prim in mesh.get("primitives") or ():
            found |= set(prim.get("extensions") or ())
    for view in doc.get("bufferViews") or ():
        found |= set(view.get("extensions") or ())
    used = sorted(found & set(_COMPRESSION))
    if used:
        raise MeshFormatError(
            f"{path}: {_COMPRESSION[used[0]]}-compressed geometry ({used[0]}) cannot be read; "
            "export it again without mesh compression (e.g. from Blender, compression off)"
        )


def split_glb(raw: bytes) -> tuple[dict, bytes | None]:
    """``(JSON document, BIN chunk or None)`` of a GLB file."""
    if len(raw) < 20 or raw[:4] != b"glTF":
        raise MeshFormatError("template GLB has no glTF header")
    offset, doc, binary = 12, None, None
    while offset + 8 <= len(raw):
        length, kind = struct.unpack_from("<II", raw, offset)
        chunk = raw[offset + 8 : offset + 8 + length]
        if kind == _JSON and doc is None:
            doc = json.loads(chunk.decode("utf-8"))
        elif kind == _BIN and binary is None:
            binary = bytes(chunk)
        offset += 8 + length
    if doc is None:
        raise MeshFormatError("template GLB has no JSON chunk")
    return doc, binary


def join_glb(doc: dict, binary: bytes | None) -> bytes:
    """A GLB file of ``doc`` and its BIN chunk (JSON padded with spaces, BIN with zeros)."""
    text = json.dumps(doc, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * (-len(text) % 4)
    chunks = struct.pack("<II", len(text), _JSON) + text
    if binary is not None:
        binary += bytes(-len(binary) % 4)
        chunks += struct.pack("<II", len(binary), _BIN) + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def _document(raw: bytes, template: Path) -> tuple[dict, bytes | None]:
    if template.suffix.lower() == ".glb":
        return split_glb(raw)
    try:
        return json.loads(raw.decode("utf-8")), None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MeshFormatError(f"template glTF is not JSON ({exc})") from None


def _node_matrix(node: dict) -> np.ndarray:
    """The node's local transform, composed as trimesh does: matrix, then T, R, S."""
    import trimesh

    m = np.eye(4)
    if "matrix" in node:
        m = np.array(node["matrix"], np.float64).reshape(4, 4).T
    if "translation" in node:
        m = m @ trimesh.transformations.translation_matrix(node["translation"])
    if "rotation" in node:
        m = m @ trimesh.transformations.quaternion_matrix(
            np.reshape(node["rotation"], 4)[[3, 0, 1, 2]]
        )
    if "scale" in node:
        m = m @ np.diag([*node["scale"], 1.0])
    return m


def drawn_nodes(doc: dict) -> list[tuple[int, int, np.ndarray]]:
    """``[(node index, mesh index, world transform (4, 4))]`` for each node of the default
    scene that draws a mesh, in the order of a depth-first walk (the nodes trimesh reads)."""
    scenes = doc.get("scenes") or []
    if not scenes:
        return []
    nodes = doc.get("nodes", [])
    stack = [(root, np.eye(4)) for root in scenes[doc.get("scene", 0)].get("nodes", [])]
    out, seen = [], set()
    while stack:
        index, parent = stack.pop()
        if index in seen:
            continue
        seen.add(index)
        node = nodes[index]
        world = parent @ _node_matrix(node)
        if "camera" in node:  # trimesh drops camera nodes from the graph
            continue
        if "mesh" in node:
            out.append((index, node["mesh"], world))
        stack.extend((child, world) for child in node.get("children", []))
    return out


def drawn_meshes(doc: dict) -> list[tuple[int, np.ndarray]]:
    """``[(mesh index, world transform (4, 4))]`` of ``drawn_nodes``."""
    return [(mesh, world) for _, mesh, world in drawn_nodes(doc)]


def _node_name(doc: dict, node: int, mesh: int) -> str:
    """A node's name, else its mesh's, else ``node N``."""
    name = doc["nodes"][node].get("name") or doc["meshes"][mesh].get("name")
    return str(name) if name else f"node {node}"


def read_objects(path: Path, raw: bytes) -> list[tuple[str, np.ndarray]]:
    """The scene's objects: ``[(name, world positions (m, 3) float64)]``, one per node that
    draws a mesh (all its triangle primitives' POSITION rows, node transforms applied).

    Names are the nodes' (else their meshes', else ``node N``). Empty when the file cannot be
    read this way (compressed, quantised or sparse positions, a missing buffer): the file is
    then one object, as before.
    """
    try:
        doc, binary = _document(raw, path)
        buffers = _load_buffers(doc, binary, path)
        out: list[tuple[str, np.ndarray]] = []
        for node, mesh_index, world in drawn_nodes(doc):
            rows = []
            for prim in doc["meshes"][mesh_index].get("primitives", []):
                triangles = prim.get("mode", _TRIANGLES) == _TRIANGLES
                if not triangles or "POSITION" not in prim.get("attributes", {}):
                    continue
                _check_positions(doc, prim)
                local = _positions(doc, buffers, prim["attributes"]["POSITION"])[1]
                rows.append(_apply(world, local.astype(np.float64)))
            if rows:
                out.append((_node_name(doc, node, mesh_index), np.concatenate(rows)))
    except (MeshFormatError, ValueError, KeyError, IndexError, TypeError):
        return []
    return out


_INSTANCED = (
    "is drawn {count} times (instancing): one stored copy of its vertices cannot carry the "
    "scene's mark at every instance; write the output as .ply or .obj to get the scene as one "
    "marked mesh"
)


def _check_positions(doc: dict, prim: dict) -> None:
    index = prim["attributes"]["POSITION"]
    acc = doc["accessors"][index]
    used = sorted(set(prim.get("extensions", ())) & set(_COMPRESSION))
    if used:
        raise MeshFormatError(
            f"{_COMPRESSION[used[0]]}-compressed glTF geometry ({used[0]}) "
            "cannot be rewritten in place"
        )
    plain = acc.get("componentType") == _FLOAT and acc.get("type") == "VEC3"
    if not plain or "sparse" in acc or "bufferView" not in acc:
        raise MeshFormatError(
            f"POSITION accessor {index} is not plain float VEC3 data (quantised, sparse or "
            "empty positions cannot be rewritten in place)"
        )


def _position_accessors(doc: dict) -> list[tuple[int, np.ndarray]]:
    """``[(accessor index, world transform)]`` of every drawn triangle primitive's POSITION.

    Raises:
        MeshFormatError: a mesh or POSITION accessor is drawn more than once (instancing), or
            a POSITION accessor is not plain float32 VEC3 data in a buffer view.
    """
    drawn = drawn_meshes(doc)
    for mesh_index in {m for m, _ in drawn}:
        count = sum(m == mesh_index for m, _ in drawn)
        if count > 1:
            raise MeshFormatError(f"mesh {mesh_index} " + _INSTANCED.format(count=count))
    out = []
    for mesh_index, world in drawn:
        for prim in doc["meshes"][mesh_index].get("primitives", []):
            if prim.get("mode", _TRIANGLES) != _TRIANGLES:
                continue
            if "POSITION" not in prim.get("attributes", {}):
                continue
            _check_positions(doc, prim)
            out.append((prim["attributes"]["POSITION"], world))
    shared = [i for i in {i for i, _ in out} if sum(j == i for j, _ in out) > 1]
    if shared:
        count = sum(j == shared[0] for j, _ in out)
        raise MeshFormatError(f"POSITION accessor {shared[0]} " + _INSTANCED.format(count=count))
    return out


def _load_buffers(doc: dict, binary: bytes | None, template: Path) -> list[bytearray]:
    out = []
    for i, buf in enumerate(doc.get("buffers", [])):
        uri = buf.get("uri")
        if uri is None:
            if binary is None:
                raise MeshFormatError(f"template glTF buffer {i} has no uri and no BIN chunk")
            data = binary
        elif uri.startswith("data:"):
            data = base64.b64decode(uri.split(",", 1)[1])
        else:
            try:
                data = (template.parent / unquote(uri)).read_bytes()
            except OSError as exc:
                raise MeshFormatError(f"template glTF buffer {uri!r}: {exc.strerror}") from None
        out.append(bytearray(data))
    return out


def _positions(doc: dict, buffers: list[bytearray], index: int) -> tuple[int, np.ndarray]:
    """``(buffer index, writable (count, 3) float32 view)`` of POSITION accessor ``index``."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    stride = view.get("byteStride") or 12
    offset = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    count = int(acc["count"])
    buf = buffers[view["buffer"]]
    if count and offset + stride * (count - 1) + 12 > len(buf):
        raise MeshFormatError(f"POSITION accessor {index} runs past the end of its buffer")
    rows = np.ndarray((count, 3), "<f4", buffer=buf, offset=offset, strides=(stride, 4))
    return view["buffer"], rows


def _apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def _move_positions(doc: dict, buffers: list[bytearray], pmap: PositionMap) -> set[int]:
    """Write the new positions into ``buffers`` (in place); return the buffers changed."""
    views = [(*_positions(doc, buffers, i), i, world) for i, world in _position_accessors(doc)]
    if not views:
        raise MeshFormatError("template glTF draws no triangle mesh")
    world_rows = np.concatenate([_apply(w, rows.astype(np.float64)) for _, rows, _, w in views])
    new_world, moved = pmap(world_rows)
    changed, start = set(), 0
    for buffer, rows, index, world in views:
        stop = start + rows.shape[0]
        here = moved[start:stop]
        if here.any():
            try:
                inverse = np.linalg.inv(world)
            except np.linalg.LinAlgError:
                raise MeshFormatError("a node transform is singular") from None
            rows[here] = _apply(inverse, new_world[start:stop][here]).astype(np.float32)
            acc = doc["accessors"][index]
            if "min" in acc:
                acc["min"] = [float(x) for x in rows.min(axis=0)]
            if "max" in acc:
                acc["max"] = [float(x) for x in rows.max(axis=0)]
            changed.add(buffer)
        start = stop
    return changed


def _relocate(uri: str, template: Path, out: Path) -> str:
    """A relative uri of the template, re-pointed from the output's folder."""
    if uri.startswith("data:") or "://" in uri or template.parent.resolve() == out.parent.resolve():
        return uri
    target = (template.parent / unquote(uri)).resolve()
    return quote(os.path.relpath(target, out.parent.resolve()).replace(os.sep, "/"))


def companion_names(doc: dict, out: Path) -> list[str]:
    """Names of the new ``.bin`` files a rewrite writes beside ``out`` (one per file buffer)."""
    files = [b for b in doc.get("buffers", []) if b.get("uri") and not b["uri"].startswith("data:")]
    if len(files) == 1:
        return [f"{out.stem}.bin"]
    return [f"{out.stem}_{k}.bin" for k in range(len(files))]


def rewrite(raw: bytes, pmap: PositionMap, template: Path, out: Path) -> Written:
    """The template with new POSITION data; every other JSON field and byte kept."""
    doc, binary = _document(raw, template)
    buffers = _load_buffers(doc, binary, template)
    changed = _move_positions(doc, buffers, pmap)
    names = iter(companion_names(doc, out))
    companions = []
    for i, buf in enumerate(doc.get("buffers", [])):
        uri = buf.get("uri")
        if uri is None:
            binary = bytes(buffers[i])
        elif uri.startswith("data:"):
            if i in changed:
                buf["uri"] = uri.split(",", 1)[0] + "," + base64.b64encode(buffers[i]).decode()
        else:
            name = next(names)  # every file buffer is written anew, so none is shared
            companions.append((out.parent / name, bytes(buffers[i])))
            buf["uri"] = quote(name)
    for image in doc.get("images", []):
        if "uri" in image:
            image["uri"] = _relocate(image["uri"], template, out)
    if template.suffix.lower() == ".glb":
        return Written(join_glb(doc, binary), tuple(companions))
    return Written(
        json.dumps(doc, indent=2, ensure_ascii=False).encode("utf-8") + b"\n", tuple(companions)
    )


def check_template(template: Path, raw: bytes, out: Path, force: bool) -> None:
    """Raise before any work if the template cannot be rewritten (instancing, quantised or
    compressed positions) or its new ``.bin`` files would replace the input's or, unforced,
    any existing file."""
    doc = _document(raw, template)[0]
    _position_accessors(doc)
    inputs = [
        template.parent / unquote(b["uri"])
        for b in doc.get("buffers", [])
        if b.get("uri") and not b["uri"].startswith("data:")
    ]
    for name in companion_names(doc, out):
        path = out.parent / name
        if any(p.exists() and path.exists() and os.path.samefile(p, path) for p in inputs):
            raise OutputExistsError(f"{path}: refusing to overwrite the input's buffer")
        if path.exists() and not force:
            raise OutputExistsError(f"{path}: exists (pass force=True / --force to replace it)")
