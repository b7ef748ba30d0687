"""glTF 2.0 (``.glb`` and ``.gltf``): the scene read as one mesh in world coordinates."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .rows import PositionMap
from .sniff import trimesh_arrays


def read(path: Path, raw: bytes) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (m, 3), faces (f, 3))`` of the whole scene, node transforms applied."""
    return trimesh_arrays(path, raw, text=False)


def rewrite(raw: bytes, pmap: PositionMap, template: Path) -> bytes:
    """The scene re-exported by trimesh with the moved vertices replaced."""
    import trimesh

    scene = trimesh.load(str(template), force="scene", process=False)
    done = set()
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        if name in done:
            continue
        geom = scene.geometry[name]
        local = np.asarray(geom.vertices, np.float64)
        world = trimesh.transformations.transform_points(local, transform)
        new_world, moved = pmap(world)
        new_local = trimesh.transformations.transform_points(new_world, np.linalg.inv(transform))
        verts = local.copy()
        verts[moved] = new_local[moved]
        geom.vertices = verts
        done.add(name)
    data = scene.export(file_type=template.suffix.lower().lstrip("."))
    return data if isinstance(data, bytes) else data.encode()
