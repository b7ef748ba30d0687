"""Attacks that change the connectivity: simplification (quadric collapse, VTK decimate_pro)
and one step of midpoint or Loop subdivision.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import MeshGeometryError, MeshmarkError, MissingExtraError
from ..core.mesh import Mesh, merge_duplicate_positions
from ._checks import _check_mesh, _check_range, _compact

__all__ = ["simplify", "subdivide"]


def _simplify_vtk(vertices: np.ndarray, faces: np.ndarray, ratio: float):
    try:
        import vtk
        from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray, vtk_to_numpy
    except ImportError:
        raise MissingExtraError(
            "simplify(method='vtk') needs VTK: pip install 'meshmark-jax[vtk]'"
        ) from None
    points = vtk.vtkPoints()
    points.SetData(numpy_to_vtk(np.ascontiguousarray(vertices, np.float64), deep=True))
    cells = vtk.vtkCellArray()
    offsets = np.arange(0, 3 * faces.shape[0] + 1, 3, dtype=np.int64)
    cells.SetData(
        numpy_to_vtkIdTypeArray(offsets, deep=True),
        numpy_to_vtkIdTypeArray(np.ascontiguousarray(faces, np.int64).ravel(), deep=True),
    )
    poly = vtk.vtkPolyData()
    poly.SetPoints(points)
    poly.SetPolys(cells)
    decimate = vtk.vtkDecimatePro()
    decimate.SetInputData(poly)
    decimate.SetTargetReduction(ratio)
    decimate.PreserveTopologyOn()
    decimate.SplittingOff()  # splitting would tear the mesh into duplicated vertices
    decimate.BoundaryVertexDeletionOn()
    decimate.Update()
    out = decimate.GetOutput()
    out_vertices = vtk_to_numpy(out.GetPoints().GetData()).astype(np.float64)
    conn = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).astype(np.int64)
    return out_vertices, conn.reshape(-1, 3)


def simplify(mesh: Mesh, ratio: float, method: str = "quadric") -> Mesh:
    """Remove a fraction ``ratio`` of the faces (0.5 keeps half of them).

    Args:
        mesh: input mesh.
        ratio: fraction of faces removed, in [0, 1).
        method: ``"quadric"``: quadric-error edge collapse (Garland-Heckbert, through
            ``fast-simplification`` via ``trimesh``), asked for the exact target face count;
            ``"vtk"``: VTK's ``vtkDecimatePro`` (Schroeder vertex decimation) with
            PreserveTopology on and splitting off, target reduction = ``ratio``. With topology
            preserved VTK may stop short of the target on meshes with many boundary or
            non-manifold vertices; on closed manifold meshes (spot, fish, the Stanford bunny)
            it reaches the target to within a face.

    Returns:
        A new ``Mesh`` with duplicate positions merged, collapsed faces and unreferenced
        vertices removed.

    Raises:
        MissingExtraError: ``method="vtk"`` and VTK is not installed.
        MeshmarkError: bad ``ratio`` or ``method``.
    """
    _check_mesh(mesh)
    _check_range("ratio", float(ratio), 0.0, 1.0, high_open=True)
    if ratio == 0:
        return Mesh(mesh.vertices.copy(), mesh.faces.copy())
    if method == "quadric":
        import trimesh

        target = max(1, int(round((1.0 - ratio) * mesh.n_faces)))
        source = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces.copy(), process=False)
        result = source.simplify_quadric_decimation(face_count=target)
        vertices, faces = np.asarray(result.vertices), np.asarray(result.faces)
    elif method == "vtk":
        vertices, faces = _simplify_vtk(mesh.vertices, mesh.faces, float(ratio))
    else:
        raise MeshmarkError(f"method must be 'quadric' or 'vtk', got {method!r}")
    out = _compact(vertices, faces)
    if out.n_faces == 0:
        raise MeshGeometryError(f"simplify(ratio={ratio}) left no faces")
    return out


def subdivide(mesh: Mesh, scheme: str = "midpoint") -> Mesh:
    """One iteration of subdivision: every face becomes four.

    Args:
        mesh: input mesh.
        scheme: ``"midpoint"`` (new vertices at edge midpoints, old ones kept in place and
            first, in their order) or ``"loop"`` (Loop's scheme, which also moves the old ones).
    """
    _check_mesh(mesh)
    from trimesh import remesh

    if scheme == "midpoint":
        vertices, faces = remesh.subdivide(mesh.vertices.copy(), mesh.faces.copy())
    elif scheme == "loop":
        vertices, faces = remesh.subdivide_loop(
            mesh.vertices.copy(), mesh.faces.copy(), iterations=1
        )
    else:
        raise MeshmarkError(f"scheme must be 'midpoint' or 'loop', got {scheme!r}")
    merged = merge_duplicate_positions(
        np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    )
    return Mesh(merged.vertices.copy(), merged.faces.copy())
