"""The affine frame (``Params(frame="affine")``, ``affine.py``, ``affine_embed.py``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.cli import main
from meshmark_jax.core.errors import MeshGeometryError
from meshmark_jax.core.mesh import Mesh
from meshmark_jax.detection.affine import (
    affine_frame,
    boundary_caps,
    volume_moments,
    whiten,
)
from meshmark_jax.embedding.affine_embed import least_move, whitened_budget
from meshmark_jax.io.record import params_from_dict, params_to_dict

AFF = mm.Params(frame="affine")
#: A 1.05 stretch along an oblique axis (about the origin; spot sits near it).
AXIS = np.array([1.0, 1.0, 0.5]) / 1.5
STRETCH = np.eye(3) + 0.05 * np.outer(AXIS, AXIS)
KEY = 3  # spot, this axis: similarity mark z 8.5 -> 3.7 stretched; affine mark 9.4 -> 9.4


def cube() -> Mesh:
    """The unit cube [0, 1]^3, outward-oriented triangles."""
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float64)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return Mesh(v, np.array(f, np.int64))


def reference_moments(v, f):
    """Float64 NumPy transcription: tetrahedra from the origin."""
    t = np.asarray(v, np.float64)[f]
    vol = np.einsum("fi,fi->f", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0
    s = t.sum(axis=1)
    c = (vol[:, None] * s).sum(0) / (4.0 * vol.sum())
    outer = np.einsum("fki,fkj->fij", t, t) + np.einsum("fi,fj->fij", s, s)
    second = np.einsum("f,fij->ij", vol, outer) / (20.0 * vol.sum())
    return vol.sum(), c, second - np.outer(c, c)


def procrustes_residual(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between ``b`` and the best rotation of ``a`` (both centred and of
    RMS radius 1: the whitening keeps the size only roughly), over b's extent."""
    a, b = (x - x.mean(0) for x in (a, b))
    a, b = (x / np.sqrt((x * x).sum(1).mean()) for x in (a, b))
    u, _, vt = np.linalg.svd(a.T @ b)
    return float(np.abs(a @ (u @ vt) - b).max() / np.ptp(b, axis=0).max())


def test_volume_moments_of_the_cube_and_the_reference(spot):
    vol, c, cov = (
        np.asarray(x, np.float64)
        for x in volume_moments(cube().vertices.astype(np.float32), cube().faces.astype(np.int32))
    )
    assert vol == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(c, 0.5, atol=1e-6)
    np.testing.assert_allclose(cov, np.eye(3) / 12.0, atol=1e-6)
    v = np.asarray(spot.vertices, np.float64)
    v = (v - v.mean(0)) / np.ptp(v, axis=0).max()
    got = volume_moments(v.astype(np.float32), np.asarray(spot.faces, np.int32))
    for a, b in zip(got, reference_moments(v, spot.faces), strict=True):
        np.testing.assert_allclose(np.asarray(a), b, rtol=2e-4, atol=1e-7)


def test_cone_caps_close_an_open_mesh():
    """The cube without its top (two triangles): the cap to the square's centre is flat, so
    the solid is the cube again (tetrahedra from the vertex mean alone would give 5/6)."""
    m = cube()
    top = [i for i, t in enumerate(m.faces) if np.all(m.vertices[t][:, 2] == 1)]
    open_cube = Mesh(m.vertices, np.delete(m.faces, top, axis=0))
    caps, loop = boundary_caps(open_cube.faces, 8)
    assert caps.shape == (4, 3) and set(loop) == {0}
    frame = affine_frame(open_cube)
    assert frame.volume == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(frame.center, 0.5, atol=1e-5)
    np.testing.assert_allclose(frame.eigenvalues, 1.0 / 12.0, rtol=1e-4)


@pytest.mark.parametrize("open_mesh", [False, True])
def test_whitening_undoes_an_affine_map_up_to_a_rotation(spot, open_mesh):
    mesh = spot
    if open_mesh:  # three holes: the faces around three vertices removed
        keep = ~np.isin(spot.faces, [0, 1000, 2000]).any(axis=1)
        mesh = Mesh(spot.vertices, spot.faces[keep])
        assert len(set(boundary_caps(mesh.faces, mesh.n_vertices)[1])) == 3
    rng = np.random.default_rng(4)
    a = np.eye(3) + 0.15 * rng.standard_normal((3, 3))
    moved = Mesh(mesh.vertices @ a.T + rng.standard_normal(3), mesh.faces)
    w0, w1 = whiten(mesh)[0].vertices, whiten(moved)[0].vertices
    assert procrustes_residual(w0, w1) < 2e-4  # float32 moments
    assert procrustes_residual(mesh.vertices, moved.vertices) > 1e-2  # the map is not one


def test_flat_and_misoriented_meshes_are_refused(spot):
    g = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0)), -1).reshape(-1, 2)
    sheet_v = np.c_[g, 0.01 * np.sin(g[:, 0])]
    idx = np.arange(25).reshape(5, 5)
    q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    sheet = Mesh(sheet_v, np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]))
    with pytest.raises(MeshGeometryError, match="needs a solid"):
        mm.embed(sheet, 1, AFF)
    flipped = spot.faces.copy()
    flipped[::3] = flipped[::3, ::-1]
    with pytest.raises(MeshGeometryError, match="consistently oriented"):
        mm.detect(Mesh(spot.vertices, flipped), 1, AFF)


def test_least_move_changes_the_whitened_radius_by_delta_and_moves_less():
    rng = np.random.default_rng(0)
    b = rng.standard_normal((3, 3))
    w = b @ b.T + np.eye(3)  # symmetric positive definite
    y = rng.standard_normal((50, 3))
    delta = 1e-4 * rng.standard_normal(50)
    moved = least_move(w)(y, np.zeros(3), delta)
    change = np.linalg.norm(moved, axis=1) - np.linalg.norm(y, axis=1)
    np.testing.assert_allclose(change, delta, rtol=2e-3)  # first order in delta
    ray = mm.embedding.rule.radial_move(y, np.zeros(3), delta)
    w_inv = np.linalg.inv(w)
    least = np.linalg.norm((moved - y) @ w_inv.T, axis=1)
    along_ray = np.linalg.norm((ray - y) @ w_inv.T, axis=1)
    assert np.all(least <= along_ray * (1 + 1e-9)) and least.sum() < 0.9 * along_ray.sum()


def test_whitened_budget_bounds_the_original_rms(spot):
    white, frame = whiten(spot)
    budget = whitened_budget(0.01, spot, white, frame)
    rng = np.random.default_rng(1)
    d = rng.standard_normal(white.vertices.shape)
    diag_w = np.linalg.norm(np.ptp(white.vertices, axis=0))
    d *= budget / 100 * diag_w / np.sqrt((d * d).sum(1).mean())  # whitened RMS = budget
    back = d @ np.linalg.inv(frame.matrix).T
    rms = 100 * np.sqrt((back * back).sum(1).mean()) / np.linalg.norm(np.ptp(spot.vertices, 0))
    assert 0.3 * 0.01 < rms <= 0.01


@pytest.fixture(scope="module")
def affine_marked(spot):
    return mm.embed(spot, KEY, AFF)


def test_affine_mark_survives_a_stretch_that_the_similarity_mark_does_not(spot, affine_marked):
    stretched = Mesh(affine_marked.vertices @ STRETCH.T, affine_marked.faces)
    det = mm.detect(stretched, KEY, AFF)
    assert det.watermarked and det.z > 8.0
    assert mm.detect(stretched, KEY).z < 3.0  # the frame must be named (or recorded)
    similarity = mm.embed(spot, KEY)
    assert not mm.detect(Mesh(similarity.vertices @ STRETCH.T, similarity.faces), KEY).watermarked
    assert mm.metrics.mrms(spot, affine_marked) < 2.0 * mm.metrics.mrms(spot, similarity)


def test_default_is_the_similarity_frame(spot, spot_marked):
    assert mm.Params().frame == "similarity"
    a = mm.detect(spot_marked, 1234)
    b = mm.detect(spot_marked, 1234, mm.Params(frame="similarity"))
    assert a == b and a.watermarked
    assert mm.detect(spot_marked, 1234, AFF).z < 3.0  # another carrier
    with pytest.raises(mm.MeshmarkError, match="frame"):
        mm.Params(frame="affin")


def test_many_keys_in_the_affine_frame(affine_marked):
    batch = mm.detect_many(affine_marked, [KEY, 11, 12, 13], AFF, method="vmap")
    assert batch.watermarked.tolist() == [True, False, False, False]
    assert batch.z[0] == pytest.approx(mm.detect(affine_marked, KEY, AFF).z, abs=1e-3)


def test_record_round_trip_of_the_frame():
    assert params_to_dict(AFF)["frame"] == "affine"
    assert params_from_dict(params_to_dict(AFF)).frame == "affine"
    values = params_to_dict(mm.Params())
    assert "frame" not in values  # default records stay readable by 0.2.0
    assert params_from_dict(values).frame == "similarity"


def test_cli_records_the_frame_and_detect_uses_it(tmp_path, spot_path, capsys):
    out = tmp_path / "marked.obj"
    assert main(["embed", str(spot_path), str(out), "--key", str(KEY), "--frame", "affine"]) == 0
    record = json.loads((tmp_path / "marked.obj.mark.json").read_text())
    assert record["params"]["frame"] == "affine"
    capsys.readouterr()
    assert main(["detect", str(out), "--key", str(KEY), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["watermarked"]
    assert main(["detect", str(out), "--key", str(KEY), "--json", "--no-record"]) == 0
    assert not json.loads(capsys.readouterr().out)["watermarked"]  # blind: the default frame
