"""Bad and awkward input: every case has a defined result or a specific ``MeshmarkError``.

Files are generated under ``tmp_path``. For the command line, every error is one line on
stderr starting with ``meshmark: error:``, exit status 2, no traceback and no output file
(not even a partial or temporary one). The table of cases and results is in
docs/reliability.md.
"""

import os
import warnings

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.cli import main
from meshmark_jax.detection.detect import MIN_EIGEN_GAP, IllConditionedAxisWarning

KEY = 1234  # spot_marked (conftest) carries this key


@pytest.fixture(scope="module")
def key_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("key") / "owner.key"
    mm.Key.from_secret(KEY).save(path)
    return path


def obj_text(vertices, faces) -> str:
    rows = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, float).tolist()]
    rows += ["f " + " ".join(str(i + 1) for i in f) for f in faces]
    return "\n".join(rows) + "\n"


def binary_ply(mesh) -> bytes:
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(
        file_type="ply", encoding="binary"
    )


def run_cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def assert_one_line_error(rc, err):
    assert rc == 2
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("meshmark: error: "), err


# ---------------------------------------------------------------------------------------------
# Files that cannot be watermarked: a specific exception (API), one line and status 2 (CLI)


def unreadable_cases(spot):
    tri = [[0, 1, 2]]
    soup = np.random.default_rng(0).random((50, 3))
    line = np.outer(np.arange(30.0), [1.0, 2.0, 0.5])
    ply = binary_ply(spot)
    return {
        "empty.obj": (b"", mm.MeshFormatError, "empty"),
        "garbage.obj": (bytes(range(256)) * 8, mm.MeshFormatError, "binary data"),
        "garbage_text.obj": (b"hello world\nthis is not a mesh\n", mm.MeshFormatError, "no vert"),
        "garbage.ply": (os.urandom(3000), mm.MeshFormatError, "PLY"),
        "garbage.stl": (bytes(range(256)) * 8, mm.MeshFormatError, "STL"),
        "garbage.off": (bytes(range(1, 256)) * 8, mm.MeshFormatError, ""),
        "garbage.glb": (b"glTF" + os.urandom(500), mm.MeshFormatError, ""),
        "truncated.ply": (ply[: len(ply) // 2], mm.MeshFormatError, "truncated"),
        "forged_count.ply": (
            ply.replace(f"element vertex {spot.n_vertices}".encode(), b"element vertex 4000000000"),
            mm.MeshFormatError,
            "truncated",
        ),
        "nan.obj": (
            obj_text([[np.nan, 0, 0], [1, 0, 0], [0, 1, 0]], tri).encode(),
            mm.MeshGeometryError,
            "NaN",
        ),
        "inf.obj": (
            obj_text([[np.inf, 0, 0], [1, 0, 0], [0, 1, 0]], tri).encode(),
            mm.MeshGeometryError,
            "Inf",
        ),
        "overflow.obj": (
            obj_text([[1e308, 0, 0], [-1e308, 0, 0], [0, 1, 0]], tri).encode(),
            mm.MeshGeometryError,
            "overflow",
        ),
        "identical.obj": (
            obj_text([[1, 2, 3]] * 3, tri).encode(),
            mm.MeshGeometryError,
            "coincide",
        ),
        "collinear.obj": (
            obj_text(line, [[i, i + 1, i + 2] for i in range(28)]).encode(),
            mm.MeshGeometryError,
            "zero area",
        ),
        "points.obj": (obj_text(soup, []).encode(), mm.MeshGeometryError, "point cloud"),
        "points.ply": (
            trimesh.PointCloud(soup).export(file_type="ply"),
            mm.MeshGeometryError,
            "point cloud",
        ),
        "bad_index.obj": (
            obj_text([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 7]]).encode(),
            mm.MeshmarkError,
            "",
        ),
        "unsupported.xyz": (b"0 0 0\n1 0 0\n", mm.MeshFormatError, "unsupported"),
    }


def test_unreadable_files_raise_specific_errors(tmp_path, spot):
    for name, (data, error, words) in unreadable_cases(spot).items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(error, match=words or None) as info:
            mm.load_mesh(path)
        assert str(path) in str(info.value), name  # the message names the file
        assert "\n" not in str(info.value), name


def test_cli_one_line_errors_and_no_output(tmp_path, spot, key_file, capsys):
    for name, (data, _, _) in unreadable_cases(spot).items():
        path = tmp_path / name
        path.write_bytes(data)
        out = tmp_path / ("out_" + name)
        rc, stdout, err = run_cli(capsys, "embed", path, out, "--key-file", key_file)
        assert_one_line_error(rc, err)
        assert stdout == "" and not out.exists(), name
        rc, stdout, err = run_cli(capsys, "detect", path, "--key-file", key_file, "--json")
        assert_one_line_error(rc, err)
        assert "WATERMARKED" not in stdout and '"watermarked": true' not in stdout
    assert not [p for p in os.listdir(tmp_path) if p.startswith("out_") or ".tmp" in p]


def test_cli_missing_files_and_folders(tmp_path, spot_path, key_file, capsys):
    rc, _, err = run_cli(capsys, "detect", tmp_path / "nope.obj", "--key-file", key_file)
    assert_one_line_error(rc, err)
    assert "no such file" in err
    rc, _, err = run_cli(
        capsys, "embed", spot_path, tmp_path / "no" / "out.obj", "--key-file", key_file
    )
    assert_one_line_error(rc, err)
    rc, _, err = run_cli(capsys, "embed", spot_path, spot_path, "--key-file", key_file, "--force")
    assert_one_line_error(rc, err)
    assert "input" in err


@pytest.mark.parametrize(
    "content",
    [None, "", "meshmark-key-v1 zz", "meshmark-key-v1 abcd", "\x00\xff binary", "other-format 00"],
)
def test_cli_key_file_errors_are_one_line(tmp_path, spot_path, capsys, content):
    key = tmp_path / "k.key"
    if content is None:
        key.mkdir()  # a folder where a key file is expected
    else:
        key.write_bytes(content.encode("latin-1"))
    out = tmp_path / "out.obj"
    rc, _, err = run_cli(capsys, "embed", spot_path, out, "--key-file", key)
    assert_one_line_error(rc, err)
    assert not out.exists()
    rc, _, err = run_cli(capsys, "detect", spot_path, "--key-file", tmp_path / "absent.key")
    assert_one_line_error(rc, err)


# ---------------------------------------------------------------------------------------------
# Awkward meshes that load: a defined result


def test_too_few_vertices_for_any_interval(tmp_path, key_file, capsys):
    """Defined: detect gives n_intervals 0, z 0, p 1, not watermarked; embed raises."""
    tm = trimesh.creation.icosphere(0)  # 12 vertices
    tm.vertices *= [1.0, 0.5, 0.3]
    mesh = mm.make_mesh(tm.vertices, tm.faces)
    det = mm.detect(mesh, KEY)
    assert (det.n_intervals, det.z, det.p_value, det.watermarked) == (0, 0.0, 1.0, False)
    with pytest.raises(mm.MeshGeometryError, match="no usable interval"):
        mm.embed(mesh, KEY)
    path = tmp_path / "tiny.obj"
    path.write_text(obj_text(tm.vertices, tm.faces))
    rc, _, err = run_cli(capsys, "embed", path, tmp_path / "o.obj", "--key-file", key_file)
    assert_one_line_error(rc, err)
    assert not (tmp_path / "o.obj").exists()
    rc, stdout, _ = run_cli(capsys, "detect", path, "--key-file", key_file)
    assert rc == 0 and "not detected" in stdout and "0 intervals" in stdout
    rc, _, _ = run_cli(capsys, "detect", path, "--key-file", key_file, "--exit-code")
    assert rc == 1


@pytest.mark.parametrize("shape", ["sphere", "cube"])
def test_undefined_principal_axis_is_reported_and_warned(tmp_path, key_file, capsys, shape):
    tm = trimesh.creation.icosphere(3) if shape == "sphere" else trimesh.creation.box()
    if shape == "cube":
        for _ in range(4):
            tm = tm.subdivide()
    with pytest.warns(IllConditionedAxisWarning, match="ill-conditioned"):
        det = mm.detect(mm.make_mesh(tm.vertices, tm.faces), KEY)
    assert det.eigen_gap < MIN_EIGEN_GAP and not det.watermarked
    path = tmp_path / f"{shape}.obj"
    path.write_text(obj_text(tm.vertices, tm.faces))
    rc, stdout, err = run_cli(capsys, "detect", path, "--key-file", key_file)
    assert rc == 0 and "not detected" in stdout
    assert err.strip().startswith("meshmark: warning: principal axis is ill-conditioned")
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("scale", [1e30, 1e-30])
def test_huge_and_tiny_scales_embed_and_detect(spot, spot_marked, scale):
    mesh = mm.Mesh(spot.vertices * scale, spot.faces)
    marked = mm.embed(mesh, KEY)
    # The host normalisation removes the scale: the same vertices move by the same amount.
    np.testing.assert_allclose(marked.vertices / scale, spot_marked.vertices, rtol=1e-9, atol=1e-12)
    det, ref = mm.detect(marked, KEY), mm.detect(spot_marked, KEY)
    assert det.watermarked and det.z == pytest.approx(ref.z, abs=1e-3)
    assert not mm.detect(mesh, KEY).watermarked


def test_huge_scale_file_round_trip(tmp_path, spot, key_file, capsys):
    src, out = tmp_path / "huge.obj", tmp_path / "huge_marked.obj"
    src.write_text(obj_text(spot.vertices * 1e30, spot.faces))
    rc, _, err = run_cli(capsys, "embed", src, out, "--key-file", key_file)
    assert rc == 0, err
    rc, stdout, _ = run_cli(capsys, "detect", out, "--key-file", key_file)
    assert rc == 0 and "WATERMARKED" in stdout


def with_extra(mesh, vertices=(), faces=()):
    v = np.concatenate([mesh.vertices, np.asarray(vertices, float).reshape(-1, 3)])
    f = np.concatenate([mesh.faces, np.asarray(faces, np.int64).reshape(-1, 3)])
    return mm.make_mesh(v, f)


def test_isolated_vertices_never_move_and_do_not_matter(tmp_path, spot, spot_marked):
    isolated = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [-0.1, 0.05, 0.4]])  # no faces
    assert mm.detect(with_extra(spot_marked, isolated), KEY).watermarked
    assert not mm.detect(with_extra(spot, isolated), KEY).watermarked
    # In a PLY file (which keeps unreferenced vertices) they are written back unchanged.
    tm = trimesh.Trimesh(np.concatenate([spot.vertices, isolated]), spot.faces, process=False)
    src, out = tmp_path / "iso.ply", tmp_path / "iso_marked.ply"
    src.write_bytes(tm.export(file_type="ply", encoding="ascii"))
    mesh = mm.load_mesh(src)
    assert mesh.n_vertices == spot.n_vertices + 3
    marked = mm.embed(mesh, KEY)
    np.testing.assert_array_equal(marked.vertices[-3:], mesh.vertices[-3:])
    mm.save_mesh(marked, out, template=src, original=mesh)
    back = mm.load_mesh(out)
    np.testing.assert_array_equal(back.vertices[-3:], mesh.vertices[-3:])
    assert mm.detect(back, KEY).watermarked


def test_degenerate_duplicate_and_non_manifold_faces(spot, spot_marked):
    f = spot.faces
    zero_area = np.stack([f[:30, 0], f[:30, 0], f[:30, 1]], axis=1)  # (i, i, j) on an edge
    duplicate = f[100:160]
    a, b = f[200, 0], f[200, 1]
    far = np.argmax(np.linalg.norm(spot.vertices - spot.vertices[a], axis=1))
    fin = [[a, b, far]]  # a third face on edge (a, b): a non-manifold edge
    extra = np.concatenate([zero_area, duplicate, fin])
    mesh = with_extra(spot, faces=extra)
    det = mm.detect(mesh, KEY)
    assert not det.watermarked and np.isfinite([det.z, det.ratio, det.null_sd]).all()
    marked = mm.embed(mesh, KEY)
    assert mm.detect(marked, KEY).watermarked
    np.testing.assert_array_equal(marked.faces, mesh.faces)
    # A marked mesh that gains such faces afterwards still tests as marked.
    assert mm.detect(
        with_extra(spot_marked, faces=np.concatenate([zero_area, duplicate])), KEY
    ).watermarked


def test_several_components(spot):
    shifted = spot.vertices + [3.0, 0.0, 0.0]
    mesh = mm.make_mesh(
        np.concatenate([spot.vertices, shifted]),
        np.concatenate([spot.faces, spot.faces + spot.n_vertices]),
    )
    assert not mm.detect(mesh, KEY).watermarked
    marked = mm.embed(mesh, KEY)
    assert mm.detect(marked, KEY).watermarked
    assert np.any(marked.vertices[: spot.n_vertices] != spot.vertices)
    assert np.any(marked.vertices[spot.n_vertices :] != shifted)


def quad_ellipsoid(n_lat: int = 40, n_lon: int = 60) -> str:
    """OBJ text of a bumpy ellipsoid made of quads with an n-gon cap at each pole."""
    rng = np.random.default_rng(4)
    lat = np.linspace(0, np.pi, n_lat + 2)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(lat, lon, indexing="ij")
    r = 1.0 + 0.02 * rng.standard_normal(t.shape)
    v = np.stack([np.cos(t), 0.6 * np.sin(t) * np.cos(p), 0.4 * np.sin(t) * np.sin(p)], -1)
    v = (v * r[..., None]).reshape(-1, 3)
    idx = np.arange(n_lat * n_lon).reshape(n_lat, n_lon) + 1
    faces = [
        " ".join(
            map(
                str,
                [idx[i, j], idx[i + 1, j], idx[i + 1, (j + 1) % n_lon], idx[i, (j + 1) % n_lon]],
            )
        )
        for i in range(n_lat - 1)
        for j in range(n_lon)
    ]
    faces += [" ".join(map(str, idx[0][::-1])), " ".join(map(str, idx[-1]))]  # 60-gons
    return "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in v.tolist()) + "".join(
        f"f {f}\n" for f in faces
    )


def test_quads_and_polygons_are_triangulated_and_written_back(tmp_path, key_file, capsys):
    src, out = tmp_path / "quads.obj", tmp_path / "quads_marked.obj"
    src.write_text(quad_ellipsoid())
    mesh = mm.load_mesh(src)
    assert mesh.n_faces == 39 * 60 * 2 + 2 * 58  # a k-gon becomes k - 2 triangles
    rc, _, err = run_cli(capsys, "embed", src, out, "--key-file", key_file)
    assert rc == 0, err
    f_in = [ln for ln in src.read_text().splitlines() if ln.startswith("f ")]
    f_out = [ln for ln in out.read_text().splitlines() if ln.startswith("f ")]
    assert f_in == f_out  # the polygons are kept as polygons
    assert mm.detect(mm.load_mesh(out), KEY).watermarked


def test_planar_point_set_has_a_defined_result():
    rng = np.random.default_rng(5)
    g = np.stack(np.meshgrid(np.linspace(0, 2, 40), np.linspace(0, 1, 30)), -1).reshape(-1, 2)
    g = g + rng.normal(0, 0.004, g.shape)
    from scipy.spatial import Delaunay

    mesh = mm.make_mesh(np.column_stack([g, np.zeros(len(g))]), Delaunay(g).simplices)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the in-plane axis is well defined: no warning
        det = mm.detect(mesh, KEY)
    assert det.eigen_gap > MIN_EIGEN_GAP and not det.watermarked and det.n_intervals > 0
    marked = mm.embed(mesh, KEY, check=False)
    assert np.isfinite(marked.vertices).all()
    assert mm.detect(marked, KEY).z > det.z


def test_make_mesh_rejects_bad_arrays():
    with pytest.raises(mm.MeshGeometryError, match=r"\(n, 3\)"):
        mm.make_mesh(np.zeros((4, 2)), [[0, 1, 2]])
    with pytest.raises(mm.MeshGeometryError, match="triangles"):
        mm.make_mesh(np.eye(4, 3), [[0, 1, 2, 3]])
    with pytest.raises(mm.MeshGeometryError, match="indices"):
        mm.make_mesh(np.eye(3), [[0, 1, 3]])
    with pytest.raises(mm.MeshGeometryError, match="no faces"):
        mm.make_mesh(np.eye(3), np.zeros((0, 3)))


# ---------------------------------------------------------------------------------------------
# Secrets never reach output, JSON or logs


def test_secrets_never_appear_in_output_or_logs(tmp_path, spot_path, capsys, caplog, monkeypatch):
    secret = "Zebra-Quokka-7731-passphrase"
    material = mm.Key.from_secret(secret).material
    forbidden = [secret, material.hex(), material.hex().upper(), repr(material)]
    monkeypatch.setenv("MESHMARK_TEST_SECRET", secret)
    caplog.set_level("DEBUG")
    seen = []
    for n, how in enumerate((["--key", secret], ["--key-env", "MESHMARK_TEST_SECRET"])):
        out = tmp_path / f"marked{n}.obj"
        rc, stdout, err = run_cli(capsys, "embed", spot_path, out, *how, "--json")
        assert rc == 0, err
        seen += [stdout, err]
        rc, stdout, err = run_cli(capsys, "detect", out, *how, "--json")
        assert rc == 0 and '"watermarked": true' in stdout
        seen += [stdout, err]
        rc, stdout, err = run_cli(capsys, "detect", out, *how)
        seen += [stdout, err]
        rc, stdout, err = run_cli(capsys, "detect", tmp_path / "absent.obj", *how)
        assert rc == 2
        seen += [stdout, err]
    seen.append(caplog.text)
    fingerprint = mm.Key.from_secret(secret).fingerprint
    assert fingerprint in seen[0]  # the public fingerprint is what identifies the key
    for text in seen:
        for word in forbidden:
            assert word not in text
    assert secret not in repr(mm.Key.from_secret(secret))
