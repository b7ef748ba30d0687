"""A candidate frame made of whole connected components, analysed on its own sub-mesh.

``candidates.robust_analyses`` analyses every candidate at the whole mesh's padded size (a
0/1 weight per face), so a scene of N vertices with k part candidates costs k analyses of N
vertices: 2.1-3x the plain detection on scenes of 2-10 models (benchmarks/RESULTS-scenes.md).
A candidate that keeps whole components (a part, a group of parts, the largest or the main
components) is instead analysed as the mesh of its own faces and vertices: the parts
together then cost about one more analysis of the scene. For the ``"umbrella"`` and
``"area"`` operators this changes no number beyond float32 rounding: H of a vertex reads its
own 1-ring, which lies in its component, and the frame reads the candidate's faces only.
(The ``"ball"`` operator searches neighbours in a ball scaled to the whole surface, which can
reach into other components, so its candidates stay at the scene's size.) The sub-mesh's H is
the scene's rows over its vertices (``slice_operator``), not a fresh build: with the scene's
validation and operator reused, a part costs its normalisation, one transfer and one compiled
call (session 8; ``benchmarks/RESULTS-scenes.md``).
"""

from __future__ import annotations

import numpy as np

from ..core.analysis import Analysis, analyse, analyse_arrays, padded_inputs
from ..core.errors import MeshmarkError
from ..core.frame import normalise
from ..core.mesh import Mesh
from ..core.operator import Neighbourhood
from ..core.params import Params

__all__ = [
    "MAX_SUBMESH_SHARE",
    "MIN_SUBMESH_VERTICES",
    "SUBMESH_OPERATORS",
    "WHOLE_COMPONENT_NAMES",
    "slice_operator",
    "submesh_analysis",
    "uses_submesh",
]

#: Smaller candidates stay at the whole mesh's size (their analysis costs little there).
MIN_SUBMESH_VERTICES = 64
#: Larger candidates stay at the whole mesh's size too (little to save, a host build to pay).
MAX_SUBMESH_SHARE = 0.5
#: Operators whose H is unchanged on a sub-mesh of whole components.
SUBMESH_OPERATORS = ("umbrella", "area")
#: Name prefixes of the candidates made of whole components (``candidates.robust_candidates``).
WHOLE_COMPONENT_NAMES = ("component ", "group of ", "largest", "main")


def uses_submesh(name: str, params: Params) -> bool:
    """Whether the candidate ``name`` is analysed on its own sub-mesh."""
    return (
        params.operator in SUBMESH_OPERATORS
        and name.startswith(WHOLE_COMPONENT_NAMES)
        and "trimmed" not in name
    )


def submesh_analysis(
    mesh: Mesh, faces: np.ndarray, candidate, params: Params, scene_norm, op=None
) -> Analysis | None:
    """The candidate's ``Analysis`` on the mesh of its faces (padded to its own bucket).

    Args:
        mesh: the whole mesh (original coordinates).
        faces: ``(g, 3)`` the distinct faces the candidate's weights refer to.
        candidate: a ``candidates.FrameCandidate`` (name, ``(g,)`` 0/1 face weights).
        params: settings.
        scene_norm: the whole mesh's ``Normalisation``: the frame's centre is given back in
            the whole mesh's normalised coordinates (as every candidate's), so that the
            search's axis turn and centre shift compare like with like.
        op: the whole mesh's operator H (``Neighbourhood``, unpadded), or None. Given, the
            sub-mesh's H is its rows (``slice_operator``) and nothing is rebuilt nor
            validated again (the whole mesh was); None: ``analyse`` builds it afresh.

    Returns:
        None when the candidate is not analysed this way (``uses_submesh``, a sub-mesh of
        fewer than ``MIN_SUBMESH_VERTICES`` vertices or more than ``MAX_SUBMESH_SHARE`` of
        the mesh's, or one the analysis refuses); else an
        ``Analysis`` whose samples are the candidate's vertices only (its own order) and
        whose ``norm`` is ``scene_norm``; r and d_r are in the sub-mesh's normalised units
        (the score reads ratios and signs only).
    """
    if not uses_submesh(candidate.name, params):
        return None
    kept = np.asarray(faces)[np.asarray(candidate.face_weights) > 0]
    inside = np.zeros(mesh.n_vertices, bool)
    inside[kept.reshape(-1)] = True
    used = np.flatnonzero(inside)
    if used.size < MIN_SUBMESH_VERTICES or used.size > MAX_SUBMESH_SHARE * mesh.n_vertices:
        return None
    local = np.cumsum(inside) - 1  # the sub-mesh index of each used vertex
    sub = Mesh(np.asarray(mesh.vertices, np.float64)[used], local[kept])
    try:
        if op is None:
            an = analyse(sub, params, pad=True)
        else:
            v32, norm = normalise(sub.vertices)
            arrays = padded_inputs(v32, sub.faces, slice_operator(op, inside, local))
            an = Analysis(*analyse_arrays(*arrays, params.moments, params.layout), norm)
    except MeshmarkError:
        return None
    center = np.asarray(an.frame.center, np.float64) * an.norm.scale + an.norm.offset
    center = ((center - scene_norm.offset) / scene_norm.scale).astype(np.float32)
    return an._replace(frame=an.frame._replace(center=center), norm=scene_norm)


def slice_operator(op: Neighbourhood, inside: np.ndarray, local: np.ndarray) -> Neighbourhood:
    """The rows of H over the vertices ``inside`` (whole components), renumbered ``local``.

    An ``"umbrella"`` or ``"area"`` row reads the vertex's 1-ring, which lies in its
    component, and its weights are ratios (of counts, of areas): the rows are the ones a
    build on the sub-mesh gives (up to the order of the sums and float rounding), on the host.
    """
    senders, receivers = np.asarray(op.senders), np.asarray(op.receivers)
    rows = inside[receivers]
    return Neighbourhood(
        local[senders[rows]].astype(np.int32),
        local[receivers[rows]].astype(np.int32),
        np.asarray(op.weights)[rows],
        np.asarray(op.valid)[inside],
    )
