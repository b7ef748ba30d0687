"""A detection-side band at a cut for the local carrier (session 17, experimental).

A vertex within rho_i of a cut has a truncated descriptor ball: its coordinate theta and
its residual's centre move, so it lands in a random unit and only adds noise to the
statistics. ``LocalUnits.rim`` leaves out the boundary vertices themselves; with
``LocalUnits.cut_band`` = w > 0 the detector (``local.local_evidence``, not the embedding,
so marks already written stay readable) also leaves out every vertex i within
Euclidean distance w x rho_i of a boundary loop long enough to be a cut: one whose length
is at least ``LocalUnits.cut_loop`` = L x the median of rho. A mesh's own small holes (the
bunny's 223 boundary vertices, session 9 part 2, where a band around every boundary cost
0.4 z unattacked) keep their vertices.

The band is decided by the mesh alone (its faces, its vertices and rho), never by the key,
so under the null each unit's labels are still fair coins given the mesh: the bound of the
score stays exact, as with ``rim`` (checked by wrong keys, benchmarks/cut_band_study.py).

**Either mask** (``LocalUnits.cut_either``, the crop mode's choice). A blind detector cannot
tell a cut from a rim the mesh had when it was marked (a scan's open edge), and there the
band takes vertices that carry the mark: on the tuning meshes cropped 10 % before marking it
cost 0.6-0.7 local z unattacked and up to 2.7 after a crop. With ``cut_either`` the detector
reads the local part with the band and without it and takes the better, at twice the p
(``detection_masks``: Bonferroni over the two masks, as over the factors of rho; both masks
are the mesh's alone, so the bound stays exact). Where no loop is long enough the two masks
are one, and the mesh is read once at no cost: which case applies is decided by the mesh
alone too. On the tuning rows no trial then loses more than 0.13 z, against 2.7 for the band
alone, and it keeps about half of the band's median gain at 10 % and 0.7-0.8 of it at 30 and
50 % (benchmarks/RESULTS-cut-band.md).
"""

from __future__ import annotations

import numpy as np

from ..core.mesh import Mesh
from .local_units import LocalUnits, _edge_codes, _unique_counts

__all__ = ["boundary_loops", "cut_band", "detection_masks", "detection_rim"]


def boundary_loops(mesh: Mesh):
    """The mesh's boundary loops: ``(labels (n,) int, lengths (c,) float64)``, where
    ``labels[i]`` is the loop of boundary vertex i (-1 off the boundary) and ``lengths`` the
    summed length of each loop's edges (an edge that one triangle has), in the mesh's units.

    Loops are the connected components of the boundary edges (two loops that touch at a
    vertex count as one)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = mesh.n_vertices
    code, count = _unique_counts(_edge_codes(mesh.faces, n))
    once = code[count == 1]
    a, b = once // n, once % n
    labels = np.full(n, -1, np.int64)
    if len(once) == 0:
        return labels, np.zeros(0, np.float64)
    on = np.unique(np.concatenate([a, b]))
    local = np.full(n, -1, np.int64)
    local[on] = np.arange(len(on))
    graph = sp.coo_matrix((np.ones(len(a)), (local[a], local[b])), shape=(len(on),) * 2)
    count_loops, component = connected_components(graph, directed=False)
    labels[on] = component
    v = np.asarray(mesh.vertices, np.float64)
    edge_length = np.linalg.norm(v[a] - v[b], axis=1)
    lengths = np.bincount(component[local[a]], edge_length, minlength=count_loops)
    return labels, lengths


def cut_band(mesh: Mesh, rho, width: float, loop: float) -> np.ndarray:
    """``(n,) bool``: the vertices i within distance ``width`` x rho_i of a vertex of a
    boundary loop (``boundary_loops``) whose length is at least ``loop`` x median(rho);
    those loops' own vertices included. ``rho``: a float or a radius per vertex ``(n,)``.
    All False where ``width`` is 0 or no loop is that long."""
    from scipy.spatial import cKDTree

    n = mesh.n_vertices
    labels, lengths = boundary_loops(mesh)
    long = np.flatnonzero(lengths >= loop * float(np.median(rho)))
    cut = np.isin(labels, long) & (labels >= 0)
    if width <= 0 or not cut.any():
        return np.zeros(n, bool)
    v = np.asarray(mesh.vertices, np.float64)
    reach = width * np.broadcast_to(np.asarray(rho, np.float64), (n,))
    distance, _ = cKDTree(v[cut]).query(v, distance_upper_bound=float(np.max(reach)))
    return cut | (distance < reach)


def detection_rim(mesh: Mesh, settings: LocalUnits, rho, rim):
    """The vertices the detector leaves out: ``rim`` (``local_samples._rim``'s mask or None) and,
    with ``settings.cut_band`` > 0, the band at the cuts (``cut_band``); ``rim`` itself
    where ``cut_band`` is 0."""
    if settings.cut_band <= 0:
        return rim
    band = cut_band(mesh, rho, settings.cut_band, settings.cut_loop)
    return band if rim is None else rim | band


def detection_masks(mesh: Mesh, settings: LocalUnits, rho, rim) -> list:
    """The masks the detector reads the local part with (``local.local_evidence``; each a
    ``(n,) bool`` of vertices left out, or None): ``[detection_rim]``; with
    ``settings.cut_either`` and a cut on the mesh, ``[rim, detection_rim]`` (module
    docstring), whose two tests ``local.detect_local_many`` pays for by Bonferroni."""
    banded = detection_rim(mesh, settings, rho, rim)
    if not settings.cut_either or banded is rim:
        return [banded]
    plain = np.zeros(mesh.n_vertices, bool) if rim is None else rim
    return [banded] if np.array_equal(plain, banded) else [rim, banded]
