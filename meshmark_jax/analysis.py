"""The per-mesh half of the pipeline: canonical frame -> spherical coordinates -> d_r.

``analyse`` does the host-side build (normalisation, sparse operator) once, then one
jit-compiled function computes the frame, r, theta and d_r. Embedding and detection both
start here; detection of many keys reuses one ``Analysis``.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .frame import Frame, Normalisation, normalise, principal_frame, spherical
from .mesh import Mesh, validate_mesh
from .operator import Neighbourhood, build_neighbourhood, residual
from .params import Params


class Analysis(NamedTuple):
    """What the scheme sees of a mesh (normalised coordinates, float32).

    Attributes:
        frame: the canonical ``Frame``.
        r: ``(n,)`` radii; theta: ``(n,)`` polar angles; d: ``(n,)`` residuals d_r (eq 3).
        valid: ``(n,) bool`` vertices with neighbours and r > 0.
        norm: the host ``Normalisation`` (not a jit argument).
    """

    frame: Frame
    r: jax.Array
    theta: jax.Array
    d: jax.Array
    valid: jax.Array
    norm: Normalisation


@partial(jax.jit, static_argnames=("moments",))
def analyse_arrays(vertices: jax.Array, faces: jax.Array, op: Neighbourhood, moments: str):
    """Frame, r, theta, d_r and validity for normalised ``vertices (n, 3) float32``."""
    frame = principal_frame(vertices, faces, moments=moments)
    r, theta = spherical(vertices, frame)
    d = residual(op, r)
    valid = op.valid & (r > 1e-9)
    return frame, r, theta, jnp.where(valid, d, 0.0), valid


def analyse(mesh: Mesh, params: Params | None = None) -> Analysis:
    """Analyse a mesh: normalise on the host, build H, then the jit-compiled stage."""
    params = params or Params()
    validate_mesh(mesh)
    v32, norm = normalise(mesh.vertices)
    op = build_neighbourhood(
        Mesh(v32.astype(np.float64), mesh.faces), params.operator, params.radius
    )
    frame, r, theta, d, valid = analyse_arrays(
        jnp.asarray(v32), jnp.asarray(distinct_faces(mesh.faces), jnp.int32), op, params.moments
    )
    return Analysis(frame, r, theta, d, valid, norm)


def distinct_faces(faces: np.ndarray) -> np.ndarray:
    """Faces with repeated copies (the same three vertices in any order) removed, ``(g, 3)``.

    A duplicated triangle is not more surface: without this, the surface moments of a mesh
    that gained duplicate faces would shift its frame.
    """
    faces = np.asarray(faces)
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    return faces[np.sort(first)]
