"""Attacks that change the coordinates or the file, not the shape: similarity, rotation,
flip, row reordering. All keep vertex correspondence except ``reorder`` (it permutes it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..core.errors import MeshmarkError
from ..core.mesh import Mesh
from ._checks import _check_mesh

__all__ = ["flip", "random_rotation_matrix", "reorder", "rotate", "similarity"]


def random_rotation_matrix(seed: int) -> np.ndarray:
    """A rotation drawn uniformly from SO(3) (QR of a Gaussian matrix, signs fixed).

    Returns:
        ``(3, 3) float`` orthogonal matrix with determinant +1.
    """
    rng = np.random.default_rng(seed)
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))  # makes the distribution uniform (Mezzadri 2007)
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _axis_vector(axis) -> np.ndarray:
    if isinstance(axis, str):
        names = {"x": 0, "y": 1, "z": 2}
        if axis.lower() not in names:
            raise MeshmarkError(f"axis must be 'x', 'y', 'z' or a 3-vector, got {axis!r}")
        out = np.zeros(3)
        out[names[axis.lower()]] = 1.0
        return out
    vec = np.asarray(axis, dtype=np.float64)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)) or np.linalg.norm(vec) == 0:
        raise MeshmarkError(f"axis must be 'x', 'y', 'z' or a non-zero 3-vector, got {axis!r}")
    return vec / np.linalg.norm(vec)


def _rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues' formula: rotation by ``angle_rad`` about the unit vector ``axis``."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle_rad) * k + (1 - math.cos(angle_rad)) * (k @ k)


def similarity(
    mesh: Mesh,
    rotation: np.ndarray | None = None,
    scale: float = 1.0,
    translation: Sequence[float] = (0.0, 0.0, 0.0),
    seed: int = 0,
) -> Mesh:
    """Rotate, scale uniformly and translate: ``v' = scale * R v + t``.

    Args:
        mesh: input mesh (``(n, 3)`` vertices).
        rotation: ``(3, 3)`` rotation matrix, or None for ``random_rotation_matrix(seed)``.
        scale: uniform scale factor, > 0.
        translation: ``(3,)`` translation.
        seed: seed of the random rotation (used only when ``rotation`` is None).

    Raises:
        MeshmarkError: ``rotation`` is not a proper rotation, ``scale`` <= 0, bad translation.
    """
    _check_mesh(mesh)
    r = random_rotation_matrix(seed) if rotation is None else np.asarray(rotation, np.float64)
    if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-8):
        raise MeshmarkError(f"rotation must be an orthogonal (3, 3) matrix, got {r!r}")
    if np.linalg.det(r) < 0:
        raise MeshmarkError(
            "rotation has determinant -1 (a reflection, which flips face orientation); "
            "pass a proper rotation"
        )
    scale = float(scale)
    if not (scale > 0 and math.isfinite(scale)):
        raise MeshmarkError(f"scale must be a finite number > 0, got {scale!r}")
    t = np.asarray(translation, np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise MeshmarkError(f"translation must be 3 finite numbers, got {translation!r}")
    return Mesh(scale * mesh.vertices @ r.T + t, mesh.faces.copy())


def rotate(mesh: Mesh, axis, angle_deg: float, center: Sequence[float] | None = None) -> Mesh:
    """Rotate by ``angle_deg`` degrees about an axis through ``center`` (default the origin).

    Args:
        mesh: input mesh.
        axis: ``'x'``, ``'y'``, ``'z'`` or a ``(3,)`` direction (normalised here).
        angle_deg: angle in degrees, right-handed about ``axis``.
        center: ``(3,)`` point on the rotation axis; None for the origin.
    """
    _check_mesh(mesh)
    r = _rotation_about(_axis_vector(axis), math.radians(float(angle_deg)))
    c = np.zeros(3) if center is None else np.asarray(center, np.float64)
    if c.shape != (3,):
        raise MeshmarkError(f"center must be a 3-vector, got {center!r}")
    return Mesh((mesh.vertices - c) @ r.T + c, mesh.faces.copy())


def flip(mesh: Mesh, axis=None) -> Mesh:
    """Turn the mesh 180 degrees about its centroid so that its principal axis reverses.

    A proper rotation (orientation is kept), which tests a frame's sign rule.

    Args:
        mesh: input mesh.
        axis: axis of the half-turn; None for the direction of least vertex variance, which
            is perpendicular to the principal (largest-variance) axis of the vertices.
    """
    _check_mesh(mesh)
    centroid = mesh.vertices.mean(axis=0)
    if axis is None:
        centred = mesh.vertices - centroid
        _, eigvecs = np.linalg.eigh(centred.T @ centred)
        turn_axis = eigvecs[:, 0]
    else:
        turn_axis = _axis_vector(axis)
    return rotate(mesh, turn_axis, 180.0, center=centroid)


def reorder(mesh: Mesh, seed: int = 0) -> Mesh:
    """Randomly permute vertices and faces, and rotate each face's indices cyclically.

    Geometry and face orientation are unchanged; only the order of the rows changes.

    Args:
        mesh: input mesh.
        seed: seed of the permutations.
    """
    _check_mesh(mesh)
    rng = np.random.default_rng(seed)
    n, f = mesh.n_vertices, mesh.n_faces
    order = rng.permutation(n)  # new row i holds old vertex order[i]
    new_index = np.empty(n, dtype=np.int64)
    new_index[order] = np.arange(n)
    faces = new_index[mesh.faces]
    shift = rng.integers(0, 3, size=f)
    cols = (np.arange(3)[None, :] + shift[:, None]) % 3  # cyclic: orientation is kept
    faces = np.take_along_axis(faces, cols, axis=1)
    faces = faces[rng.permutation(f)]
    return Mesh(mesh.vertices[order].copy(), faces.astype(np.int64))
