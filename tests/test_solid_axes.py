"""The closed solid's fourth moments (``carriers/solid_axes.py``) and the whitened carrier's
axes taken from them (``SurfaceCells(axes="volume")``): the exact integral, its rotation, and
the reason for it (axes that quantisation does not turn)."""

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax import attacks as A
from meshmark_jax.carriers.solid_axes import fourth_moment, fourth_moment_axes
from meshmark_jax.carriers.surface_affine import closed_whitened, whitened_settings
from meshmark_jax.carriers.surface_cells import SurfaceCells
from meshmark_jax.carriers.surface_stats import surface_frame
from meshmark_jax.core.errors import MeshmarkError


def _box_moment(a, b, c) -> np.ndarray:
    """The integral for a box of half extents a, b, c about its centre, by hand:
    int x^2 |x|^2 = int x^4 + x^2 y^2 + x^2 z^2 over the box, over its volume."""

    def one(p, q, r):  # the (p, p) entry
        x4, x2 = 2 * p**5 / 5, 2 * p**3 / 3
        return (x4 * 2 * q * 2 * r + x2 * (2 * q**3 / 3) * 2 * r + x2 * 2 * q * (2 * r**3 / 3)) / (
            8 * p * q * r
        )

    return np.diag([one(a, b, c), one(b, c, a), one(c, a, b)])


def test_a_box_by_hand_anywhere_either_orientation():
    box = trimesh.creation.box(extents=(2.0, 4.0, 6.0))
    box.apply_translation((3.0, -1.0, 2.0))  # about the solid's own centroid, not the origin
    want = _box_moment(1.0, 2.0, 3.0)
    np.testing.assert_allclose(fourth_moment(box.vertices, box.faces), want, rtol=1e-12, atol=1e-12)
    flipped = np.asarray(box.faces)[:, ::-1]  # inward faces: the signs cancel
    np.testing.assert_allclose(fourth_moment(box.vertices, flipped), want, rtol=1e-12, atol=1e-12)


def test_the_tensor_turns_with_the_solid():
    mesh = mm.load_mesh(mm.bundled_mesh_path())
    rot = trimesh.transformations.random_rotation_matrix(np.random.default_rng(3).random(3))[:3, :3]
    m = fourth_moment(mesh.vertices, mesh.faces)
    turned = fourth_moment(mesh.vertices @ rot.T + 5.0, mesh.faces)
    np.testing.assert_allclose(turned, rot @ m @ rot.T, rtol=0, atol=1e-9 * np.abs(m).max())
    evals, evecs = fourth_moment_axes(mesh.vertices, mesh.faces)
    assert np.all(np.diff(evals) < 0)  # descending, as the surface covariance's
    np.testing.assert_allclose(m @ evecs, evecs * evals, atol=1e-12 * evals[0])


def test_quantisation_does_not_turn_the_volume_axes():
    # the loop-subdivided spot at 6 bits: the whitened surface covariance's u1 and u3 turn by
    # about 5 degrees (2,930 vertices: 0.85), the solid's fourth moments' by about 0.1
    spot = mm.load_mesh(mm.bundled_mesh_path())
    mesh = mm.make_mesh(*trimesh.remesh.subdivide_loop(spot.vertices, spot.faces, iterations=1))
    quantised = A.quantize(mesh, 6)

    def turn(axes: str) -> float:
        before = surface_frame(closed_whitened(mesh)[0], axes).axes
        after = surface_frame(closed_whitened(quantised)[0], axes).axes
        return max(np.degrees(np.arccos(min(1.0, abs(before[k] @ after[k])))) for k in range(3))

    volume, surface = turn("volume"), turn("surface")
    assert volume < 0.5 and volume < surface / 5, (volume, surface)


def test_the_whitened_carrier_reads_volume_axes_unless_told():
    assert whitened_settings(None).axes == "volume"
    assert whitened_settings(SurfaceCells(axes="surface")).axes == "surface"
    assert SurfaceCells().axes is None  # the plain carrier: its surface covariance, as 0.4.0
    with pytest.raises(MeshmarkError, match="axes"):
        SurfaceCells(axes="moments")
