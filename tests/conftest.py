import os
from pathlib import Path

import numpy as np
import pytest

import meshmark_jax as mm

# CLI tests run in-process: keep them off the user's compilation cache (compile_cache.py)
os.environ["MESHMARK_JAX_CACHE"] = "off"

SHARED_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def shared_mesh_path(name: str) -> Path:
    path = SHARED_MESHES / name
    if not path.exists():
        pytest.skip(f"{path} not available (../shared/meshes is absent)")
    return path


@pytest.fixture(scope="session")
def spot_path() -> Path:
    return mm.bundled_mesh_path()


@pytest.fixture(scope="session")
def spot(spot_path) -> mm.Mesh:
    return mm.load_mesh(spot_path)


@pytest.fixture(scope="session")
def spot_marked(spot) -> mm.Mesh:
    return mm.embed(spot, 1234)


@pytest.fixture(scope="session")
def spot11k(spot_path) -> mm.Mesh:
    """The bundled spot, midpoint-subdivided once (same surface, 11.7k vertices): at 2.9k
    vertices (~7 a surface cell) the vertices under-sample the surface carrier's bump (z
    about 4.5), at 11.7k it takes the mark (z about 13)."""
    import trimesh

    spot = mm.load_mesh(spot_path)
    v, f = trimesh.remesh.subdivide(spot.vertices, spot.faces)
    return mm.make_mesh(v, f)


def rotation(axis, angle_deg: float) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.radians(angle_deg)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)
