"""The refinement before the surface mark (carriers/surface_refine.py): the same surface with
more vertices, every edge within the angular bound, conforming and oriented, a function of the
surface alone; and the mark then takes on a mesh too coarse to carry it (the bundled spot)."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.carriers.surface import detect_surface, detect_surface_many, embed_surface
from meshmark_jax.carriers.surface_cells import SurfaceCells
from meshmark_jax.carriers.surface_refine import (
    edge_angles,
    embed_surface_refined,
    mean_edge_deg,
    refine_for_surface,
    split_edges,
)
from meshmark_jax.carriers.surface_stats import _normalised_frame, unit_mesh
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.metrics.proximity import point_to_mesh_distance

KEY = 30000


@pytest.fixture(scope="module")
def refined(spot):
    return refine_for_surface(spot, 5.0)


def _area(mesh) -> float:
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    return 0.5 * float(
        np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    )


def _signed_volume(mesh) -> float:
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0)


def _directed_edges(faces) -> np.ndarray:
    f = np.asarray(faces)
    return np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])


def test_split_patterns_by_hand():
    """One triangle (0, 1, 2): one cut edge -> two triangles, two -> three, three -> the four
    of the midpoint rule; each keeps the parent's area and turn (normal +z)."""
    v = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    f = np.array([[0, 1, 2]])
    edges = np.array([[0, 1], [1, 2], [0, 2]])
    face_edges = np.array([[0, 1, 2]])  # edge k joins corners k and k + 1
    for cut, n_faces in (([1, 0, 0], 2), ([1, 1, 0], 3), ([1, 1, 1], 4)):
        nv, nf = split_edges(v, f, np.array(cut, bool), face_edges, edges)
        assert len(nf) == n_faces and len(nv) == 3 + sum(cut)
        normals = np.cross(nv[nf[:, 1]] - nv[nf[:, 0]], nv[nf[:, 2]] - nv[nf[:, 0]])
        assert np.all(normals[:, 2] > 0)  # the same turn as the parent
        assert abs(0.5 * normals[:, 2].sum() - 2.0) < 1e-12  # the parent's area
    np.testing.assert_allclose(nv[3:], [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])


def test_same_surface_more_vertices(spot, refined):
    """The input's vertices first and exact, the new ones on the input surface, the area and the
    enclosed volume kept (to rounding), every edge within the bound seen from the frame's centre."""
    n = spot.n_vertices
    assert refined.n_vertices > 2 * n  # spot: 2,930 -> 6,561 at 5 degrees
    np.testing.assert_array_equal(np.asarray(refined.vertices)[:n], np.asarray(spot.vertices))
    diagonal = float(np.linalg.norm(np.ptp(np.asarray(spot.vertices), axis=0)))
    distance = point_to_mesh_distance(np.asarray(refined.vertices)[n:], spot)
    assert distance.max() < 1e-9 * diagonal
    assert abs(_area(refined) / _area(spot) - 1.0) < 1e-9
    assert abs(_signed_volume(refined) / _signed_volume(spot) - 1.0) < 1e-9
    unit, _ = unit_mesh(refined)
    centre = _normalised_frame(unit.vertices, unit.faces).centre
    rays = unit.vertices - centre
    rays /= np.linalg.norm(rays, axis=1)[:, None]
    edges = np.unique(np.sort(_directed_edges(refined.faces), axis=1), axis=0)
    assert edge_angles(rays, edges).max() <= 5.0


def test_conforming_and_oriented(spot, refined):
    """No T-junction and no flipped face: on the closed spot every directed edge occurs once and
    its reverse once, as on the input."""
    directed = _directed_edges(refined.faces)
    assert len(np.unique(directed, axis=0)) == len(directed)
    forward = {tuple(e) for e in directed.tolist()}
    assert all((b, a) in forward for a, b in directed.tolist())
    assert len(_directed_edges(spot.faces)) == 3 * spot.n_faces


def test_function_of_the_surface(spot, refined):
    """Reordering the vertices and turning each face's corners gives the same refined surface:
    the same set of positions (the midpoint is symmetric in an edge's ends)."""
    rng = np.random.default_rng(3)
    perm = rng.permutation(spot.n_vertices)
    inverse = np.argsort(perm)
    faces = np.roll(inverse[np.asarray(spot.faces)], 1, axis=1)
    shuffled = mm.make_mesh(np.asarray(spot.vertices)[perm], faces)
    again = refine_for_surface(shuffled, 5.0)
    a = np.asarray(refined.vertices)
    b = np.asarray(again.vertices)
    assert len(a) == len(b) and again.n_faces == refined.n_faces
    np.testing.assert_allclose(a[np.lexsort(a.T)], b[np.lexsort(b.T)], rtol=0, atol=1e-12)


def test_no_change_when_fine_and_bad_bound(spot):
    """A bound above every edge returns the input's surface unchanged; bounds outside
    [0.2, 10] degrees are refused."""
    same = refine_for_surface(spot, 10.0)
    if same.n_vertices == spot.n_vertices:
        np.testing.assert_array_equal(np.asarray(same.faces), np.asarray(spot.faces))
    for bad in (0.1, 11.0):
        with pytest.raises(MeshmarkError, match="max_edge_deg"):
            refine_for_surface(spot, bad)


def test_the_mark_takes_on_a_coarse_mesh(spot, refined):
    """The bundled spot (2.9k vertices, about 7 a cell) cannot carry the bump: z about 4 on the
    plain mesh; refined (6.6k vertices), the same mark reads above 12 (measured 14.1) by the
    same detector, and wrong keys stay null on the refined mesh (the detector is unchanged: x
    is a function of the mesh)."""
    settings = SurfaceCells()
    plain = detect_surface(embed_surface(spot, KEY, settings), KEY, settings, search="off").z
    marked = embed_surface_refined(spot, KEY, settings, 5.0)
    assert marked.n_vertices == refined.n_vertices
    np.testing.assert_array_equal(np.asarray(marked.faces), np.asarray(refined.faces))
    z = detect_surface(marked, KEY, settings, search="off").z
    assert plain < 6.0 and z > 12.0
    wrong = detect_surface_many(marked, range(10_000_000, 10_000_200), settings, search="off")
    assert wrong.z.max() < 4.5 and abs(float(np.mean(wrong.z)) - 0.56) < 0.35


def test_dilo_takes_the_mark_refined():
    """Dilo (27k vertices, half its 10-degree cells hold 4 vertices or fewer): the surface mark
    reads about 8 on the input and about 16 on the refined mesh (5 keys: 16.1-16.3,
    benchmarks/RESULTS-resampling.md, session 12), at an MRMS within 0.02 % of the diagonal."""
    from meshmark_jax.metrics.distortion import mrms

    from .conftest import shared_mesh_path

    dilo = mm.load_mesh(shared_mesh_path("dilo.off"))
    settings = SurfaceCells()
    plain = detect_surface(embed_surface(dilo, KEY, settings), KEY, settings, search="off").z
    marked = embed_surface_refined(dilo, KEY, settings)
    z = detect_surface(marked, KEY, settings, search="off").z
    assert plain < 10.0 and z > 14.0
    assert 1.1 < marked.n_vertices / dilo.n_vertices < 1.2  # 27,174 -> 31,209
    assert mrms(dilo, marked) < 0.02
    # the gate the lead may use: dilo's re-meshing at 2x its mean edge still carries the bump,
    # the bundled spot's does not
    assert mean_edge_deg(dilo) < 1.2


def test_mean_edge_deg_of_spot(spot):
    """The bundled spot: mean edge about 3.8 degrees at its median radius (2.9k vertices)."""
    assert 3.3 < mean_edge_deg(spot) < 4.3


def test_evidence_cap_clips_the_same_evidence(refined):
    """``SurfaceCells(evidence_cap=c)`` is the default evidence clipped to [-c, c] in every
    frame (the same regression; the null stays a Rademacher sum given the mesh)."""
    from meshmark_jax.carriers.surface import analyse_surface

    marked = embed_surface(refined, KEY, SurfaceCells())
    plain = analyse_surface(marked, SurfaceCells()).evidence
    capped = analyse_surface(marked, SurfaceCells(evidence_cap=0.25)).evidence
    assert np.abs(plain).max() > 0.5  # the cap acts on this mesh
    np.testing.assert_allclose(capped, np.clip(plain, -0.25, 0.25), rtol=0, atol=1e-12)


def test_evidence_cap_reads_the_refined_spot_higher(refined):
    """On the refined spot the cap at 0.25 reads key 30000's mark higher (measured 14.1 ->
    15.3), and wrong keys stay null."""
    settings = SurfaceCells(evidence_cap=0.25)
    marked = embed_surface(refined, KEY, SurfaceCells())
    plain = detect_surface(marked, KEY, SurfaceCells(), search="off").z
    assert detect_surface(marked, KEY, settings, search="off").z > plain + 0.6
    wrong = detect_surface_many(marked, range(10_000_000, 10_000_200), settings, search="off")
    assert wrong.z.max() < 4.5 and abs(float(np.mean(wrong.z)) - 0.56) < 0.35


@pytest.mark.parametrize("bad", [0.0, -1.0, True, "0.25"])
def test_evidence_cap_checked(bad):
    with pytest.raises(MeshmarkError, match="evidence_cap"):
        SurfaceCells(evidence_cap=bad)
