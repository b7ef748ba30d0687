"""Tests of meshmark_jax.attacks: purity, seeding, and that levels mean what the field means."""

from __future__ import annotations

import builtins
import functools
import math
from pathlib import Path

import numpy as np
import pytest

from meshmark_jax import Mesh, load_mesh, make_mesh
from meshmark_jax import attacks as A
from meshmark_jax.core.errors import MeshGeometryError, MeshmarkError, MissingExtraError

SPOT = Path(__file__).resolve().parents[1] / "meshmark_jax" / "data" / "spot.obj"
SHARED_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"

try:
    import vtk  # noqa: F401

    HAVE_VTK = True
except ImportError:
    HAVE_VTK = False


@pytest.fixture(scope="module")
def spot() -> Mesh:
    return load_mesh(SPOT)


def _tetrahedron() -> Mesh:
    vertices = [[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
    faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    return make_mesh(vertices, faces)


def _face_normals(mesh: Mesh) -> np.ndarray:
    c = mesh.vertices[mesh.faces]
    return np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])


def _faces_by_centroid(mesh: Mesh):
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    # Rounded, so that the last bit of a sum taken in another order cannot swap neighbours.
    order = np.lexsort(np.round(centroids, 9).T[::-1])
    return centroids[order], _face_normals(mesh)[order]


ALL_ATTACKS = [
    ("similarity", functools.partial(A.similarity, scale=1.5, translation=(1, 2, 3), seed=1)),
    ("rotate", functools.partial(A.rotate, axis="y", angle_deg=33.0)),
    ("flip", A.flip),
    ("reorder", functools.partial(A.reorder, seed=2)),
    ("simplify-quadric", functools.partial(A.simplify, ratio=0.5)),
    ("noise", functools.partial(A.noise, amplitude_pct=0.5, seed=3)),
    ("noise-gaussian", functools.partial(A.noise, amplitude_pct=0.5, kind="gaussian", seed=3)),
    ("smooth", functools.partial(A.smooth, iterations=5)),
    ("quantize", functools.partial(A.quantize, bits=7)),
    ("subdivide-midpoint", functools.partial(A.subdivide, scheme="midpoint")),
    ("subdivide-loop", functools.partial(A.subdivide, scheme="loop")),
    ("crop", functools.partial(A.crop, fraction=0.3, seed=4)),
]
if HAVE_VTK:
    ALL_ATTACKS.append(("simplify-vtk", functools.partial(A.simplify, ratio=0.5, method="vtk")))


@pytest.mark.parametrize("name,attack", ALL_ATTACKS, ids=[n for n, _ in ALL_ATTACKS])
def test_attacks_leave_input_untouched_and_return_new_arrays(spot, name, attack):
    v_before, f_before = spot.vertices.copy(), spot.faces.copy()
    out = attack(spot)
    np.testing.assert_array_equal(spot.vertices, v_before)
    np.testing.assert_array_equal(spot.faces, f_before)
    assert isinstance(out, Mesh)
    assert not np.shares_memory(out.vertices, spot.vertices)
    assert not np.shares_memory(out.faces, spot.faces)
    assert out.vertices.dtype == np.float64 and out.faces.dtype == np.int64
    assert out.faces.min() >= 0 and out.faces.max() < out.n_vertices


@pytest.mark.parametrize(
    "make",
    [
        lambda s: functools.partial(A.noise, amplitude_pct=0.3, seed=s),
        lambda s: functools.partial(A.noise, amplitude_pct=0.3, kind="gaussian", seed=s),
        lambda s: functools.partial(A.reorder, seed=s),
        lambda s: functools.partial(A.similarity, seed=s),
        lambda s: functools.partial(A.crop, fraction=0.3, seed=s, axis=0),
    ],
    ids=["noise", "gaussian", "reorder", "similarity", "crop"],
)
def test_seeded_attacks_reproduce_and_differ(spot, make):
    first, again = make(7)(spot), make(7)(spot)
    np.testing.assert_array_equal(first.vertices, again.vertices)
    np.testing.assert_array_equal(first.faces, again.faces)
    seeds = [make(s)(spot) for s in range(8, 12)]
    assert any(
        m.vertices.shape != first.vertices.shape or not np.array_equal(m.vertices, first.vertices)
        for m in seeds
    )


def test_random_rotation_is_a_proper_rotation_and_seeded():
    r = A.random_rotation_matrix(3)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_array_equal(r, A.random_rotation_matrix(3))
    assert not np.allclose(r, A.random_rotation_matrix(4))


def test_similarity_scales_distances_and_keeps_orientation(spot):
    out = A.similarity(spot, scale=2.5, translation=(1.0, -2.0, 0.5), seed=9)

    def edges(m):
        return np.linalg.norm(m.vertices[m.faces[:, 0]] - m.vertices[m.faces[:, 1]], axis=1)

    edges_in, edges_out = edges(spot), edges(out)
    np.testing.assert_allclose(edges_out, 2.5 * edges_in, rtol=1e-12)

    # A rotation keeps the signed volume's sign (orientation), scaled by s^3.
    def volume(m):
        c = m.vertices[m.faces]
        return np.einsum("ij,ij->i", c[:, 0], np.cross(c[:, 1], c[:, 2])).sum() / 6

    assert volume(out) == pytest.approx(2.5**3 * volume(spot), rel=1e-9)
    identity = A.similarity(spot, rotation=np.eye(3), translation=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(identity.vertices, spot.vertices + [1.0, 0.0, 0.0])


def test_similarity_rejects_reflections_and_bad_scale(spot):
    with pytest.raises(MeshmarkError, match="determinant -1"):
        A.similarity(spot, rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(MeshmarkError, match="orthogonal"):
        A.similarity(spot, rotation=np.ones((3, 3)))
    with pytest.raises(MeshmarkError, match="scale"):
        A.similarity(spot, scale=0.0)


def test_rotate_quarter_turn_about_z():
    out = A.rotate(_tetrahedron(), "z", 90.0)
    np.testing.assert_allclose(out.vertices[1], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(out.vertices[2], [-1.0, 0.0, 0.0], atol=1e-15)
    around = A.rotate(_tetrahedron(), [0, 0, 2], 180.0, center=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(around.vertices[0], [2.0, 0.0, 0.0], atol=1e-15)


def test_flip_reverses_principal_axis(spot):
    out = A.flip(spot)
    centroid = spot.vertices.mean(axis=0)
    np.testing.assert_allclose(out.vertices.mean(axis=0), centroid, atol=1e-12)
    centred = spot.vertices - centroid
    axis = np.linalg.eigh(centred.T @ centred)[1][:, -1]
    np.testing.assert_allclose((out.vertices - centroid) @ axis, -(centred @ axis), atol=1e-12)
    # A proper rotation: face areas (normal lengths) and orientation are kept.
    n_in, n_out = _face_normals(spot), _face_normals(out)
    np.testing.assert_allclose(np.linalg.norm(n_out, axis=1), np.linalg.norm(n_in, axis=1))
    assert np.linalg.det(np.linalg.lstsq(centred, out.vertices - centroid, rcond=None)[0]) > 0


def test_reorder_is_a_permutation_keeping_geometry_and_orientation(spot):
    out = A.reorder(spot, seed=5)
    assert not np.array_equal(out.vertices, spot.vertices)
    assert not np.array_equal(out.faces, spot.faces)
    sort = lambda v: v[np.lexsort(v.T[::-1])]  # noqa: E731
    np.testing.assert_array_equal(sort(out.vertices), sort(spot.vertices))
    c_in, n_in = _faces_by_centroid(spot)
    c_out, n_out = _faces_by_centroid(out)
    np.testing.assert_allclose(c_out, c_in, atol=1e-12)
    np.testing.assert_allclose(n_out, n_in, atol=1e-12)  # same orientation


@pytest.mark.parametrize("ratio", [0.1, 0.3, 0.5, 0.7])
@pytest.mark.parametrize(
    "method", ["quadric", pytest.param("vtk", marks=pytest.mark.skipif(not HAVE_VTK, reason="vtk"))]
)
def test_simplify_hits_the_face_count(spot, method, ratio):
    out = A.simplify(spot, ratio, method=method)
    target = (1 - ratio) * spot.n_faces
    assert abs(out.n_faces - target) <= 0.02 * spot.n_faces
    # Merged: no duplicate positions, no unreferenced vertices.
    assert np.unique(out.vertices, axis=0).shape[0] == out.n_vertices
    assert np.unique(out.faces).size == out.n_vertices


def test_simplify_rejects_bad_input(spot):
    with pytest.raises(MeshmarkError, match=r"ratio must lie in \[0.0, 1.0\)"):
        A.simplify(spot, 1.0)
    with pytest.raises(MeshmarkError, match="method"):
        A.simplify(spot, 0.5, method="magic")


def test_missing_vtk_names_the_extra(spot, monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "vtk" or name.startswith("vtk."):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(MissingExtraError, match=r"pip install 'meshmark-jax\[vtk\]'") as info:
        A.simplify(spot, 0.5, method="vtk")
    assert isinstance(info.value, ImportError)


@pytest.mark.parametrize("pct", [0.05, 0.5])
def test_uniform_noise_amplitude(spot, pct):
    out = A.noise(spot, pct, seed=1)
    centroid = spot.vertices.mean(axis=0)
    amplitude = pct / 100 * np.linalg.norm(spot.vertices - centroid, axis=1).mean()
    delta = out.vertices - spot.vertices
    assert np.abs(delta).max() <= amplitude
    assert np.abs(delta).max() > 0.99 * amplitude  # 8790 draws reach the bound
    assert np.std(delta) == pytest.approx(amplitude / math.sqrt(3), rel=0.03)
    np.testing.assert_array_equal(out.faces, spot.faces)


def test_gaussian_noise_sd(spot):
    out = A.noise(spot, 0.3, kind="gaussian", seed=2)
    amplitude = 0.003 * np.linalg.norm(spot.vertices - spot.vertices.mean(0), axis=1).mean()
    assert np.std(out.vertices - spot.vertices) == pytest.approx(amplitude, rel=0.03)
    with pytest.raises(MeshmarkError, match="kind"):
        A.noise(spot, 0.3, kind="pink")


def test_smooth_one_step_by_hand():
    tet = _tetrahedron()
    out = A.smooth(tet, iterations=1, lam=0.5)
    v = tet.vertices
    ring_mean = (v.sum(axis=0) - v) / 3  # every other vertex is a neighbour
    np.testing.assert_allclose(out.vertices, v + 0.5 * (ring_mean - v), rtol=1e-14)
    np.testing.assert_array_equal(A.smooth(tet, iterations=0).vertices, v)


def test_smooth_shrinks_and_more_iterations_move_more(spot):
    centroid = spot.vertices.mean(axis=0)
    moves = []
    for n in (5, 50):
        out = A.smooth(spot, n)
        moves.append(np.linalg.norm(out.vertices - spot.vertices, axis=1).mean())
        assert (
            np.linalg.norm(out.vertices - centroid, axis=1).mean()
            < np.linalg.norm(spot.vertices - centroid, axis=1).mean()
        )
    assert moves[1] > 5 * moves[0]


@pytest.mark.parametrize("bits", [3, 7, 11])
def test_quantize_levels_and_error(spot, bits):
    out = A.quantize(spot, bits)
    extent = spot.vertices.max(0) - spot.vertices.min(0)
    for k in range(3):
        assert np.unique(out.vertices[:, k]).size <= 2**bits
    error = np.abs(out.vertices - spot.vertices)
    assert np.all(error <= extent / 2 ** (bits + 1) * (1 + 1e-9))
    assert out.n_vertices == spot.n_vertices
    with pytest.raises(MeshmarkError, match="bits"):
        A.quantize(spot, 0)


def test_quantize_snaps_to_cell_centres():
    tet = _tetrahedron()  # bounding box [0, 1]^3
    out = A.quantize(tet, 1)  # two cells per axis, centres 0.25 and 0.75
    assert set(np.unique(out.vertices)) == {0.25, 0.75}


@pytest.mark.parametrize("scheme", ["midpoint", "loop"])
def test_subdivide_makes_four_faces_each(spot, scheme):
    out = A.subdivide(spot, scheme)
    assert out.n_faces == 4 * spot.n_faces
    n_edges = 3 * spot.n_faces // 2  # spot is closed
    assert out.n_vertices == spot.n_vertices + n_edges
    if scheme == "midpoint":
        np.testing.assert_array_equal(out.vertices[: spot.n_vertices], spot.vertices)
    else:
        assert not np.allclose(out.vertices[: spot.n_vertices], spot.vertices)


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5])
def test_crop_removes_the_requested_fraction(spot, fraction):
    out = A.crop(spot, fraction, side="low")
    removed = 1 - out.n_vertices / spot.n_vertices
    assert fraction - 0.002 <= removed <= fraction + 0.03
    axis = int(np.argmax(spot.vertices.max(0) - spot.vertices.min(0)))
    plane = np.sort(spot.vertices[:, axis])[int(round(fraction * spot.n_vertices)) - 1]
    assert out.vertices[:, axis].min() >= plane
    high = A.crop(spot, fraction, side="high")
    assert (
        high.vertices[:, axis].max()
        <= np.sort(spot.vertices[:, axis])[::-1][int(round(fraction * spot.n_vertices)) - 1]
    )


def test_crop_rejects_bad_input(spot):
    with pytest.raises(MeshmarkError, match="fraction"):
        A.crop(spot, 1.0)
    with pytest.raises(MeshmarkError, match="axis"):
        A.crop(spot, 0.1, axis=3)
    with pytest.raises(MeshGeometryError, match="every face"):
        A.crop(_tetrahedron(), 0.5)


def test_chain_composes_in_order(spot):
    first = functools.partial(A.noise, amplitude_pct=0.1, seed=1)
    second = functools.partial(A.quantize, bits=8)
    chained = A.chain(spot, first, second)
    np.testing.assert_array_equal(chained.vertices, second(first(spot)).vertices)
    assert A.chain(spot).vertices is spot.vertices
    with pytest.raises(MeshmarkError, match="callable"):
        A.chain(spot, "noise")


def test_standard_attack_set_covers_the_benchmark(spot):
    triples = A.standard_attack_set(seed=0)
    levels: dict[str, list] = {}
    for name, level, attack in triples:
        assert callable(attack)
        levels.setdefault(name, []).append(level)
    assert levels["noise"] == [0.05, 0.1, 0.3, 0.5]
    assert levels["smoothing"] == [5, 10, 30, 50]
    assert levels["quantization"] == [11, 10, 9, 8, 7]
    assert levels["simplification"] == [10, 30, 50, 70]
    assert levels["subdivision"] == ["midpoint", "loop"]
    assert levels["crop"] == [10, 30, 50]
    assert {"similarity", "reorder"} <= set(levels)
    out = dict(((n, lv), a) for n, lv, a in triples)[("simplification", 70)](spot)
    assert abs(out.n_faces - 0.3 * spot.n_faces) <= 0.02 * spot.n_faces
    assert set(A.ATTACKS) >= {
        "similarity",
        "reorder",
        "simplify",
        "noise",
        "smooth",
        "quantize",
        "subdivide",
        "crop",
    }


@pytest.mark.skipif(
    not HAVE_VTK or not (SHARED_MESHES / "fish.off").exists(), reason="vtk or shared meshes absent"
)
@pytest.mark.parametrize("ratio", [0.5, 0.7])
def test_vtk_simplify_on_fish_reaches_target(ratio):
    fish = load_mesh(SHARED_MESHES / "fish.off")
    out = A.simplify(fish, ratio, method="vtk")
    assert abs(out.n_faces - (1 - ratio) * fish.n_faces) <= 0.02 * fish.n_faces
