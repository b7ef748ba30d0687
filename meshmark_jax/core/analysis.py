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
from .layout import interval_coordinate
from .mesh import Mesh, validate_mesh
from .operator import (
    BallCandidates,
    Neighbourhood,
    ball_candidates,
    build_neighbourhood,
    residual,
)
from .padding import padded_size
from .params import Params
from .statistics import Samples

__all__ = [
    "analyse",
    "analyse_arrays",
    "Analysis",
    "bucket_size",
    "Connectivity",
    "connectivity",
    "distinct_faces",
    "neighbourhood_operator",
    "padded_inputs",
]
#: Smallest padded length of the vertex, face and edge arrays.
MIN_PADDED = 256


class Analysis(NamedTuple):
    """What the scheme sees of a mesh (normalised coordinates, float32).

    Attributes:
        frame: the canonical ``Frame``.
        r: ``(n,)`` radii; theta: ``(n,)`` polar angles (with ``Params(layout="area")``
            their area quantile, ``layout.py``: what the intervals are laid on);
            d: ``(n,)`` residuals d_r (eq 3).
        valid: ``(n,) bool`` vertices with neighbours and r > 0.
        norm: the host ``Normalisation`` (not a jit argument).
    """

    frame: Frame
    r: jax.Array
    theta: jax.Array
    d: jax.Array
    valid: jax.Array
    norm: Normalisation

    @property
    def samples(self) -> Samples:
        """theta, d_r and validity: what the interval statistics read (a pytree)."""
        return Samples(self.theta, self.d, self.valid)


@partial(jax.jit, static_argnames=("moments", "layout"))
def analyse_arrays(
    vertices: jax.Array, faces: jax.Array, op: Neighbourhood, moments: str, layout: str = "angle"
):
    """Frame, r, theta, d_r and validity for normalised ``vertices (n, 3) float32``.

    With ``layout="area"`` the returned theta is the coordinate the intervals are laid on
    (``layout.area_quantile``), not the polar angle.
    """
    frame = principal_frame(vertices, faces, moments=moments)
    r, theta = spherical(vertices, frame)
    theta = interval_coordinate(theta, vertices, faces, layout)
    d = residual(op, r)
    valid = op.valid & (r > 1e-9)
    return frame, r, theta, jnp.where(valid, d, 0.0), valid


class Connectivity(NamedTuple):
    """Host-side structures built once per mesh and reused by the embedding passes.

    Attributes:
        faces: ``(g, 3) int32`` distinct faces (duplicates removed), for the frame.
        op: the operator H to apply as is: built here when it depends on connectivity alone
            (``"umbrella"``), else None (``"area"`` and ``"ball"`` weights follow the geometry
            and are rebuilt by ``analyse``). A caller that analyses exactly the geometry an
            operator was built on may put it here (``conn._replace(op=...)``).
        ball: ``"ball"`` with ``for_moves`` only, else None: the candidate neighbour pairs
            (``operator.ball_candidates``, in normalised coordinates) searched once on this
            geometry, so that analysing moved copies weighs them instead of searching
            again. The operator is still a fresh build's (``operator.candidate_neighbours``
            checks how far vertices moved and searches around those that moved far), and
            its number of edges stays fixed, so every pass reuses one compilation.
    """

    faces: jax.Array
    op: Neighbourhood | None
    ball: BallCandidates | None = None


def connectivity(
    mesh: Mesh, params: Params | None = None, *, for_moves: bool = False
) -> Connectivity:
    """Build the ``Connectivity`` of a mesh for ``params`` (host, NumPy).

    Args:
        mesh: the mesh.
        params: settings (``operator``, ``radius``).
        for_moves: also search the ball operator's candidate pairs (1.25 times its radius),
            for a caller that will analyse moved copies of this mesh (the embedding passes).
            Detection leaves it off: a single analysis searches exactly the radius.
    """
    params = params or Params()
    faces = jax.device_put(distinct_faces(mesh.faces).astype(np.int32))
    op = build_neighbourhood(mesh, "umbrella") if params.operator == "umbrella" else None
    ball = None
    if for_moves and params.operator == "ball":
        ball = ball_candidates(_normalised_mesh(mesh), params.radius)
    return Connectivity(faces, op, ball)


def neighbourhood_operator(
    mesh: Mesh, params: Params | None = None, conn: Connectivity | None = None
) -> Neighbourhood:
    """The operator H that ``analyse(mesh, params, conn)`` applies (host build).

    ``conn.op`` when it is set; else built on the normalised mesh with ``params.operator``
    and ``params.radius`` (weighing ``conn.ball``'s candidates when there are some).
    """
    params = params or Params()
    if conn is not None and conn.op is not None:
        return conn.op
    ball = conn.ball if conn is not None else None
    return build_neighbourhood(_normalised_mesh(mesh), params.operator, params.radius, ball)


def _normalised_mesh(mesh: Mesh) -> Mesh:
    """The mesh in the float32 normalised coordinates the analysis sees, as float64."""
    v32, _ = normalise(mesh.vertices)
    return Mesh(v32.astype(np.float64), mesh.faces)


def analyse(
    mesh: Mesh,
    params: Params | None = None,
    conn: Connectivity | None = None,
    *,
    pad: bool = False,
) -> Analysis:
    """Analyse a mesh: normalise on the host, build H, then the jit-compiled stage.

    Args:
        mesh: the mesh; validated unless ``conn`` is given (callers that pass ``conn``, such
            as the embedding passes, validated it once already).
        params: settings (``moments``, ``operator``, ``radius``).
        conn: prebuilt ``connectivity(mesh, params)`` for the same faces (the embedding
            passes build it once on the unmoved mesh, with ``for_moves=True``).
        pad: pad vertices, faces and edges to bucketed sizes (``padding.padded_size``) so
            meshes of similar size share one compilation. Padding never changes what the detector
            sees: extra vertices sit at the vertex centroid in no face and no edge (so they
            are not ``valid``), extra faces are the zero-area triangle (0, 0, 0) and extra
            edges have weight 0; the frame is unchanged (vertex moments only rescale). The
            returned ``(N,)`` arrays are then longer than ``n``, the extra entries invalid.
    """
    params = params or Params()
    if conn is None:
        validate_mesh(mesh)
        conn = connectivity(mesh, params)
    v32, norm = normalise(mesh.vertices)
    op = conn.op
    if op is None:
        op = build_neighbourhood(
            Mesh(v32.astype(np.float64), mesh.faces), params.operator, params.radius, conn.ball
        )
    if pad:
        vertices, faces, op = padded_inputs(v32, np.asarray(conn.faces), op)
    else:
        vertices, faces = jax.device_put(v32), conn.faces
    frame, r, theta, d, valid = analyse_arrays(vertices, faces, op, params.moments, params.layout)
    return Analysis(frame, r, theta, d, valid, norm)


def bucket_size(n: int, minimum: int = MIN_PADDED) -> int:
    """The padded length of ``n`` array rows: ``padding.padded_size`` (the one rule)."""
    return padded_size(n, minimum)


def padded_inputs(
    v32: np.ndarray, faces: np.ndarray, op: Neighbourhood, min_edges: int = 0
) -> tuple[jax.Array, jax.Array, Neighbourhood]:
    """Vertices ``(N, 3)``, faces ``(F, 3)`` and operator (``E`` edges) padded to
    ``padded_size`` buckets (see ``analyse(pad=True)``), on the device.

    ``min_edges``: pad the edges to the bucket of at least this many (an operator of a
    subset of the faces then shares the full operator's shape).
    """
    n, f, e = v32.shape[0], faces.shape[0], int(op.senders.shape[0])
    n_pad, f_pad = (padded_size(x, MIN_PADDED) for x in (n, f))
    e_pad = padded_size(max(e, min_edges), MIN_PADDED)
    vertices = np.empty((n_pad, 3), np.float32)
    vertices[:n] = v32
    vertices[n:] = v32.astype(np.float64).mean(axis=0).astype(np.float32)
    faces_pad = np.zeros((f_pad, 3), np.int32)
    faces_pad[:f] = faces
    extra = e_pad - e
    # padded on the host and sent in one transfer (eager jnp ops would compile per shape)
    op_pad = Neighbourhood(
        np.concatenate([np.asarray(op.senders), np.zeros(extra, np.int32)]),
        np.concatenate([np.asarray(op.receivers), np.zeros(extra, np.int32)]),
        np.concatenate([np.asarray(op.weights), np.zeros(extra, np.float32)]),
        np.concatenate([np.asarray(op.valid), np.zeros(n_pad - n, bool)]),
    )
    return jax.device_put((vertices, faces_pad, op_pad))


_padded = padded_inputs  # the name attack_maps imports


def distinct_faces(faces: np.ndarray) -> np.ndarray:
    """Faces with repeated copies (the same three vertices in any order) removed, ``(g, 3)``.

    A duplicated triangle is not more surface: without this, the surface moments of a mesh
    that gained duplicate faces would shift its frame. First occurrences keep their order.
    """
    faces = np.asarray(faces, np.int64)
    if faces.shape[0] == 0:
        return faces.reshape(0, 3)
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    lo, hi = np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)
    mid = a + b + c - lo - hi
    base = int(hi.max()) + 1
    if base < 2_000_000:
        code = (lo * base + mid) * base + hi  # exact while base**3 < 2**63
        order = np.argsort(code, kind="stable")  # sort-based: numpy 2's hashed unique is slower
        sc = code[order]
        new_run = np.concatenate([[True], sc[1:] != sc[:-1]])
    else:
        order = np.lexsort((hi, mid, lo))
        s = np.stack([lo, mid, hi], axis=1)[order]
        new_run = np.concatenate([[True], np.any(s[1:] != s[:-1], axis=1)])
    return faces[np.sort(order[new_run])]
