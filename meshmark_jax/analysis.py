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
        jnp.asarray(v32), jnp.asarray(mesh.faces, jnp.int32), op, params.moments
    )
    return Analysis(frame, r, theta, d, valid, norm)
