"""The interval layout (``Params(layout="area")``, ``core/layout.py``)."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.core.analysis import analyse
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.layout import area_quantile
from meshmark_jax.core.mesh import Mesh
from meshmark_jax.io.record import params_from_dict, params_to_dict

AREA = mm.Params(frame="affine", layout="area")


def uv_sphere() -> Mesh:
    """A UV sphere: its rings are equally spaced in theta, so its vertices crowd the poles
    (a vertex-count quantile is far from the area quantile on it)."""
    s = trimesh.creation.uv_sphere(radius=1.0, count=[64, 64])
    return Mesh(np.asarray(s.vertices, np.float64), np.asarray(s.faces, np.int64))


def test_area_quantile_of_a_sphere_is_its_cap_area():
    """u(theta) = pi (1 - cos theta) / 2 on the unit sphere about the z axis, to within half
    a ring's share (the vertices of one ring share theta and split its area: 64 rings,
    pi * pi / 64 / 2 = 0.077 rad of u at the equator, half of it 0.039).

    Seen to fail: with vertex-count weights (each vertex 1 / n) the largest error is 0.34 rad."""
    m = uv_sphere()
    v = jnp.asarray(m.vertices, jnp.float32)
    theta = jnp.arccos(jnp.clip(v[:, 2], -1.0, 1.0))
    u = np.asarray(area_quantile(theta, v, jnp.asarray(m.faces, jnp.int32)))
    exact = np.pi * (1.0 - np.cos(np.asarray(theta))) / 2.0
    assert np.abs(u - exact).max() < 0.045
    assert u.min() >= 0.0 and u.max() <= np.pi


def test_area_quantile_ignores_faceless_vertices_and_zero_area_faces():
    """Padding (a vertex in no face, faces (0, 0, 0)) moves no real vertex's u."""
    m = uv_sphere()
    v = np.asarray(m.vertices, np.float32)
    theta = np.arccos(np.clip(v[:, 2], -1.0, 1.0))
    f = np.asarray(m.faces, np.int32)
    u = np.asarray(area_quantile(jnp.asarray(theta), jnp.asarray(v), jnp.asarray(f)))
    vp = np.concatenate([v, np.zeros((5, 3), np.float32)])
    tp = np.concatenate([theta, np.full(5, 0.1, np.float32)])
    fp = np.concatenate([f, np.zeros((7, 3), np.int32)])
    up = np.asarray(area_quantile(jnp.asarray(tp), jnp.asarray(vp), jnp.asarray(fp)))
    assert np.abs(up[: v.shape[0]] - u).max() < 1e-5


def test_padded_analysis_gives_the_unpadded_coordinate(spot):
    a = analyse(spot, mm.Params(layout="area"))
    b = analyse(spot, mm.Params(layout="area"), pad=True)
    n = spot.n_vertices
    assert np.abs(np.asarray(b.theta)[:n] - np.asarray(a.theta)).max() < 1e-5
    plain = analyse(spot, mm.Params())
    # the layout changes the coordinate, not the frame, r or d_r
    assert np.abs(np.asarray(a.r) - np.asarray(plain.r)).max() < 1e-6
    assert np.abs(np.asarray(a.theta) - np.asarray(plain.theta)).max() > 0.05


def test_an_area_mark_is_found_in_its_layout_only(spot):
    """Seen to fail: with the layout dropped from ``analyse`` both detections are the same."""
    marked = mm.embed(spot, 5, AREA)
    own = mm.detect(marked, 5, AREA)
    other = mm.detect(marked, 5, mm.Params(frame="affine"))
    assert own.watermarked and own.z > 6.0
    assert other.z < 3.0


def test_layout_setting_checked_and_recorded():
    with pytest.raises(MeshmarkError, match="layout"):
        mm.Params(layout="count")
    assert "layout" not in params_to_dict(mm.Params())  # default records unchanged
    assert params_from_dict(params_to_dict(AREA)) == AREA
    assert params_to_dict(AREA)["layout"] == "area"


def test_crop_search_refuses_the_area_layout(spot):
    with pytest.raises(MeshmarkError, match="crop search"):
        mm.detect(spot, 1, AREA, search="crop")


def test_area_quantile_does_not_follow_the_sampling(spot):
    """Splitting every face in four (the same surface, four times the vertices) moves u of
    spot's own vertices by at most 0.25 deg (measured 0.10; an interval is 0.7).

    Seen to fail: with the area lumped at the vertices (a third of each face at each)
    instead of spread over each face's polar angles, the largest move is 1.1 deg."""
    v = np.asarray(spot.vertices, np.float64)
    v = v - v.mean(axis=0)
    fine = trimesh.Trimesh(v, spot.faces, process=False).subdivide()

    def u_of(x, f):
        x = np.asarray(x, np.float64)
        theta = np.arccos(np.clip(x[:, 2] / np.linalg.norm(x, axis=1), -1.0, 1.0))
        args = (jnp.asarray(theta, jnp.float32), jnp.asarray(x, jnp.float32))
        return np.asarray(area_quantile(*args, jnp.asarray(f, jnp.int32)))

    coarse_u = u_of(v, spot.faces)
    fine_u = u_of(fine.vertices, fine.faces)[: v.shape[0]]
    assert np.degrees(np.abs(fine_u - coarse_u).max()) < 0.25


def test_cli_records_the_layout_and_detect_uses_it(tmp_path, spot_path, capsys):
    """Seen to fail: with ``--layout`` left out of ``cli.common._params`` the record says
    the default layout and the check fails."""
    from meshmark_jax.cli import main

    out = tmp_path / "marked.obj"
    flags = ["--key", "5", "--frame", "affine", "--layout", "area"]
    assert main(["embed", str(spot_path), str(out), *flags]) == 0
    record = json.loads((tmp_path / "marked.obj.mark.json").read_text())
    assert record["params"]["layout"] == "area"
    capsys.readouterr()
    assert main(["detect", str(out), "--key", "5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["watermarked"]
