"""Checks and mesh clean-up shared by the attacks."""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import MeshGeometryError, MeshmarkError
from ..core.mesh import Mesh, merge_duplicate_positions, validate_mesh


def _check_mesh(mesh: Mesh) -> None:
    if not isinstance(mesh, Mesh):
        raise MeshGeometryError(f"expected a meshmark_jax.mesh.Mesh, got {type(mesh)!r}")
    validate_mesh(mesh)


def _check_range(name: str, value: float, low: float, high: float, *, high_open: bool = False):
    ok = low <= value < high if high_open else low <= value <= high
    if not (ok and math.isfinite(value)):
        bracket = ")" if high_open else "]"
        raise MeshmarkError(f"{name} must lie in [{low}, {high}{bracket}, got {value!r}")


def _compact(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """Merge duplicate positions, drop collapsed faces and unreferenced vertices."""
    merged = merge_duplicate_positions(
        np.asarray(vertices, np.float64), np.asarray(faces, np.int64).reshape(-1, 3)
    )
    f = merged.faces
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    f = f[keep]
    used = np.zeros(merged.vertices.shape[0], dtype=bool)
    used[f.ravel()] = True
    new_index = np.cumsum(used) - 1
    return Mesh(merged.vertices[used].copy(), new_index[f].astype(np.int64))


def _mean_distance_to_centroid(vertices: np.ndarray) -> float:
    return float(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1).mean())
