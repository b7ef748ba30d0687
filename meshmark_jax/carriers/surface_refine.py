"""Refinement before the surface mark: faces fine enough, seen from the frame's centre, to
carry the bump (session 12, experimental; benchmarks/RESULTS-resampling.md, "Session 12, dilo").

The surface mark (``surface.embed_surface``) moves *vertices*; between them the marked surface
is the flat triangles' linear interpolation of those moves. The bump psi has structure at a
quarter of a cell (``cos 4 pi u``: a period of half a cell), so a cell rendered by a handful
of vertices cannot carry it: the linear interpolant of psi at 1-4 points is nearly a plane,
which the cell's quadratic background absorbs. On an adaptive mesh (dilo: 27k vertices
crowded into a few regions, 1 % of its edges spanning 7.6-23 degrees as seen from the centre)
half the 10-degree cells hold 4 vertices or fewer, and the mark changes the median cell's
psi-coefficient by 3 % of its amplitude (horse, 48k vertices, 40 a cell: 62 %; moving the
quadrature points themselves: 100 % on every mesh).

Here the faces that are large *as seen from the frame's centre* are split before the mark:
every edge whose two ends' directions differ by more than ``max_edge_deg`` is cut at its
midpoint, and each face is replaced by the conforming pattern of its cut edges (one cut: two
triangles, two cuts: three, three cuts: the four of the midpoint rule), until no edge is longer
than that. The new vertices lie on the old triangles, so the refined surface *is* the input
surface (only rounding differs) and the mark's distortion is the bump's alone. Everything is a
function of the mesh (the frame of ``surface_stats``, the edges' angles), so the detector needs
no change: it reads the surface, whatever its vertices (``surface_quadrature``).

Measured (5 keys, ``DEFAULT_MAX_EDGE_DEG``): dilo's surface mark reads z 16.2 instead of 8.1,
and after re-mesh 1x / 2x, re-scan and SDF 256^3 15.6 / 10.3 / 7.1 / 15.1 instead of
7.0 / 3.6 / 3.3 / 7.0, at MRMS 0.0107 % (27,174 -> 31,209 vertices); fish gains 0.4-0.8, the
horse (20 vertices added) and the bunny (none) are unchanged.

The price: the output has more vertices and faces than the input, so a marked file can no
longer be written by rewriting the input's own rows. The faces keep their orientation (each new
triangle's corners turn as its parent's do). A mesh that is coarse everywhere (the bundled
spot) takes the mark once refined but loses it to a re-meshing at its own density
(``mean_edge_deg``).
"""

from __future__ import annotations

import numpy as np

from ..core.errors import MeshmarkError
from ..core.mesh import Mesh, validate_mesh
from .surface import embed_surface
from .surface_cells import SurfaceCells
from .surface_stats import _normalised_frame, unit_mesh

__all__ = [
    "DEFAULT_MAX_EDGE_DEG",
    "MAX_ROUNDS",
    "edge_angles",
    "embed_surface_refined",
    "mean_edge_deg",
    "refine_for_surface",
    "split_edges",
]

#: Default angular edge bound, degrees: half the default 10-degree cell. Chosen on dilo and
#: fish (benchmarks/dilo_surface_study.py sweep): dilo reads z 8.7 / 12.9 / 15.1 / 16.2 / 16.5
#: unmarked-to-marked with no bound / 8 / 6 / 5 / 4 degrees (+0 / 4 / 9 / 15 / 26 % vertices),
#: and finer bounds read less (3: 16.4, 2: 15.6, at MRMS up to 0.0134 %); fish 16.1 -> 16.6.
DEFAULT_MAX_EDGE_DEG = 5.0
#: At most this many rounds of splitting (each halves the longest edges; 23 degrees to 2 takes 4).
MAX_ROUNDS = 12


def _unique_edges(faces: np.ndarray):
    """The mesh's undirected edges ``(E, 2)`` and each face's three edges ``(f, 3)`` (edge k of
    a face joins its corners k and k + 1)."""
    directed = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)
    edges, inverse = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True)
    return edges, inverse.reshape(-1, 3)


def edge_angles(directions: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The angle, degrees, between the unit directions ``(n, 3)`` of each edge's two ends."""
    cosine = np.sum(directions[edges[:, 0]] * directions[edges[:, 1]], axis=1)
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


def split_edges(vertices: np.ndarray, faces: np.ndarray, cut: np.ndarray, face_edges, edges):
    """One round of conforming splits: each edge of ``cut (E,) bool`` gets its midpoint and each
    face the pattern of its cut edges (module docstring). Returns ``(vertices, faces)``."""
    new_index = np.full(len(edges), -1, np.int64)
    new_index[cut] = len(vertices) + np.arange(int(cut.sum()))
    midpoints = 0.5 * (vertices[edges[cut, 0]] + vertices[edges[cut, 1]])
    mid = new_index[face_edges]  # (f, 3): the midpoint of edge k, or -1
    marks = mid >= 0
    count = marks.sum(axis=1)
    out = [faces[count == 0]]
    for k in range(3):  # turn each face so that its first cut edge (of one or two) is edge 0
        a, b, c = faces[:, k], faces[:, (k + 1) % 3], faces[:, (k + 2) % 3]
        mab, mbc = mid[:, k], mid[:, (k + 1) % 3]
        one = (count == 1) & marks[:, k]
        out += [np.stack([a, mab, c], 1)[one], np.stack([mab, b, c], 1)[one]]
        two = (count == 2) & marks[:, k] & marks[:, (k + 1) % 3]
        out += [np.stack([mab, b, mbc], 1)[two], np.stack([a, mab, mbc], 1)[two]]
        out.append(np.stack([a, mbc, c], 1)[two])
    three = count == 3
    m0, m1, m2 = mid[three, 0], mid[three, 1], mid[three, 2]
    f3 = faces[three]
    out += [
        np.stack([f3[:, 0], m0, m2], 1),
        np.stack([f3[:, 1], m1, m0], 1),
        np.stack([f3[:, 2], m2, m1], 1),
        np.stack([m0, m1, m2], 1),
    ]
    return np.concatenate([vertices, midpoints]), np.concatenate(out).astype(np.int64)


def refine_for_surface(mesh: Mesh, max_edge_deg: float = DEFAULT_MAX_EDGE_DEG) -> Mesh:
    """Split the faces of ``mesh`` until no edge spans more than ``max_edge_deg`` degrees seen
    from the surface frame's centre (module docstring); the same surface, more vertices.

    Args:
        mesh: a valid mesh (validated; not modified).
        max_edge_deg: the angular bound, degrees, in [0.2, 10].

    Returns:
        A new ``Mesh`` (float64): the input's vertices first, in their order, then the
        midpoints; the input itself (a copy) where no edge exceeds the bound.

    Raises:
        MeshmarkError: ``max_edge_deg`` out of range.
        MeshGeometryError, NotAMeshError: an unusable mesh.
    """
    if not 0.2 <= float(max_edge_deg) <= 10.0:
        raise MeshmarkError(f"max_edge_deg must lie in [0.2, 10] degrees, got {max_edge_deg!r}")
    validate_mesh(mesh)
    unit, norm = unit_mesh(mesh)
    centre = _normalised_frame(unit.vertices, unit.faces).centre
    vertices, faces = unit.vertices, unit.faces
    for _ in range(MAX_ROUNDS):
        rays = vertices - centre
        rays /= np.maximum(np.linalg.norm(rays, axis=1), 1e-300)[:, None]
        edges, face_edges = _unique_edges(faces)
        cut = edge_angles(rays, edges) > max_edge_deg
        if not cut.any():
            break
        vertices, faces = split_edges(vertices, faces, cut, face_edges, edges)
    original = np.asarray(mesh.vertices, np.float64)
    out = vertices * norm.scale + norm.offset
    out[: len(original)] = original  # the input's own positions, exactly
    return Mesh(out, faces)


def embed_surface_refined(
    mesh: Mesh,
    key,
    settings: SurfaceCells | None = None,
    max_edge_deg: float = DEFAULT_MAX_EDGE_DEG,
) -> Mesh:
    """The surface mark on ``refine_for_surface(mesh, max_edge_deg)`` (``surface.embed_surface``
    with ``settings``); read it with ``surface.detect_surface``, unchanged.

    Returns:
        ``Mesh``: the refined, marked mesh (more vertices and faces than ``mesh`` where an edge
        exceeded the bound).
    """
    return embed_surface(refine_for_surface(mesh, max_edge_deg), key, settings)


def mean_edge_deg(mesh: Mesh) -> float:
    """The input's mean edge length over its median vertex radius from the surface frame's
    centre, degrees: the angular scale of a re-meshing at the input's own mean edge. The bump
    needs edges within ``DEFAULT_MAX_EDGE_DEG``, so refinement can only pay after a re-mesh at
    2x where this is at most half of that (dilo 0.89, fish 1.55, horse 1.02, bunny 1.35; the
    bundled spot 3.78, whose refined mark does not survive a re-mesh at its own density:
    benchmarks/RESULTS-resampling.md, session 12)."""
    validate_mesh(mesh)
    unit, _ = unit_mesh(mesh)
    centre = _normalised_frame(unit.vertices, unit.faces).centre
    edges, _ = _unique_edges(unit.faces)
    length = np.linalg.norm(unit.vertices[edges[:, 0]] - unit.vertices[edges[:, 1]], axis=1)
    radius = np.linalg.norm(unit.vertices - centre, axis=1)
    return float(np.degrees(np.mean(length) / np.median(radius)))
