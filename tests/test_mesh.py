"""Mesh I/O: load -> embed -> save_mesh(template) -> reload for every supported format.

The writer must keep the file: every row, face, UV, normal, colour and comment stays where it
was, only the coordinates of moved vertices change, and they change to exactly the embedded
positions (rounded to float32 where the file stores float32). Writes are atomic, never touch
the input and refuse an existing output unless forced.
"""

import os

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.cli import main

from .conftest import shared_mesh_path

FAST = mm.Params(passes=1)  # the writer is under test, not the embedding's strength


def ellipsoid(subdivisions: int = 3, seed: int = 0) -> trimesh.Trimesh:
    """A bumpy ellipsoid with a clear principal axis (x), as a trimesh."""
    sphere = trimesh.creation.icosphere(subdivisions)
    rng = np.random.default_rng(seed)
    v = sphere.vertices * [1.0, 0.6, 0.4]
    v = v * (1.0 + 0.02 * rng.standard_normal((len(v), 1)))
    return trimesh.Trimesh(v, sphere.faces, process=False)


def embed_moved(mesh: mm.Mesh, key: int = 11) -> tuple[mm.Mesh, np.ndarray]:
    marked = mm.embed(mesh, key, FAST, carriers="intervals", check=False)
    moved = np.any(marked.vertices != mesh.vertices, axis=1)
    assert moved.sum() > 10  # the round trip must have something to carry
    return marked, moved


def float32_round_trip(src, out):
    """Embed the mesh of ``src``, save it on ``src``'s layout to ``out`` and read it back:
    same faces, moved vertices within float32 rounding, the others bit for bit."""
    mesh = mm.load_mesh(src)
    marked, moved = embed_moved(mesh)
    mm.save_mesh(marked, out, template=src, original=mesh)
    back = mm.load_mesh(out)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_allclose(back.vertices, marked.vertices, rtol=0, atol=1.2e-7)
    np.testing.assert_array_equal(back.vertices[~moved], mesh.vertices[~moved])
    return mesh, marked, moved, back


def no_temp_files(folder) -> bool:
    return not [p for p in os.listdir(folder) if ".tmp" in p]


# ---------------------------------------------------------------------------------------------
# OBJ: the bundled spot (UVs and normals) through the CLI


def test_spot_obj_through_cli_keeps_every_non_position_line(tmp_path, spot_path, spot, spot_marked):
    key_file = tmp_path / "k.key"
    mm.Key.from_secret(1234).save(key_file)  # spot_marked is embedded with key 1234
    out = tmp_path / "spot_marked.obj"
    assert main(["embed", str(spot_path), str(out), "--key-file", str(key_file)]) == 0
    before = spot_path.read_bytes().splitlines(keepends=True)
    after = out.read_bytes().splitlines(keepends=True)
    assert len(before) == len(after)
    changed = [i for i, (a, b) in enumerate(zip(before, after, strict=True)) if a != b]
    assert changed and all(before[i].startswith(b"v ") for i in changed)
    for prefix in (b"vt ", b"vn ", b"f "):  # the rows that carry attributes and topology
        rows = [ln for ln in before if ln.startswith(prefix)]
        assert rows == [ln for ln in after if ln.startswith(prefix)]
        assert rows or prefix == b"vn "  # spot has UVs and faces (no normals)
    moved = np.any(spot_marked.vertices != spot.vertices, axis=1)
    v_rows = [i for i, ln in enumerate(before) if ln.startswith(b"v ")]
    assert len(v_rows) == spot.n_vertices  # spot has one 'v' row per unique position
    assert sorted(changed) == [v_rows[i] for i in np.flatnonzero(moved)]
    np.testing.assert_array_equal(mm.load_mesh(out).vertices, spot_marked.vertices)
    np.testing.assert_array_equal(mm.load_mesh(out).faces, spot.faces)
    assert mm.detect(mm.load_mesh(out), 1234).watermarked
    assert no_temp_files(tmp_path)


# ---------------------------------------------------------------------------------------------
# PLY with colours and an extra property, ascii and both binary byte orders


def write_ply(path, mesh: trimesh.Trimesh, fmt: str, colours: np.ndarray, quality: np.ndarray):
    n, f = len(mesh.vertices), len(mesh.faces)
    header = (
        f"ply\nformat {fmt} 1.0\ncomment made by test_mesh\nelement vertex {n}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
        "property float quality\n"
        f"element face {f}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    if fmt == "ascii":
        rows = [
            " ".join([*(f"{c:.7g}" for c in v), *map(str, col), f"{q:.7g}"])
            for v, col, q in zip(mesh.vertices, colours, quality, strict=True)
        ]
        rows += ["3 " + " ".join(map(str, t)) for t in mesh.faces]
        path.write_bytes(header + ("\n".join(rows) + "\n").encode("ascii"))
        return
    e = "<" if fmt == "binary_little_endian" else ">"
    vdt = np.dtype(
        [
            ("x", e + "f4"),
            ("y", e + "f4"),
            ("z", e + "f4"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
            ("alpha", "u1"),
            ("quality", e + "f4"),
        ]
    )
    vert = np.zeros(n, vdt)
    for j, c in enumerate("xyz"):
        vert[c] = mesh.vertices[:, j]
    for j, c in enumerate(("red", "green", "blue", "alpha")):
        vert[c] = colours[:, j]
    vert["quality"] = quality
    fdt = np.dtype([("k", "u1"), ("i", e + "i4", (3,))])
    face = np.zeros(f, fdt)
    face["k"], face["i"] = 3, mesh.faces
    path.write_bytes(header + vert.tobytes() + face.tobytes())


def read_ply_columns(path) -> tuple[bytes, list[list[str]]]:
    """(header bytes, body rows as tokens) of an ascii PLY."""
    data = path.read_bytes()
    cut = data.index(b"end_header\n") + len(b"end_header\n")
    return data[:cut], [ln.split() for ln in data[cut:].decode("ascii").splitlines()]


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_round_trip_keeps_colours_and_extra_properties(tmp_path, fmt):
    tm = ellipsoid()
    rng = np.random.default_rng(1)
    colours = rng.integers(0, 256, (len(tm.vertices), 4)).astype(np.uint8)
    quality = rng.random(len(tm.vertices)).astype(np.float32)
    src, out = tmp_path / "in.ply", tmp_path / "out.ply"
    write_ply(src, tm, fmt, colours, quality)
    # Float32 properties: the new positions are the embedded ones rounded to float32.
    mesh, marked, moved, back = float32_round_trip(src, out)
    assert np.all(np.any(back.vertices[moved] != mesh.vertices[moved], axis=1))
    if fmt == "ascii":
        head_in, rows_in = read_ply_columns(src)
        head_out, rows_out = read_ply_columns(out)
        assert head_in == head_out and len(rows_in) == len(rows_out)
        assert [r[3:] for r in rows_in] == [r[3:] for r in rows_out]  # colours, quality, faces
        return
    e = "<" if fmt == "binary_little_endian" else ">"
    data_in, data_out = src.read_bytes(), out.read_bytes()
    assert len(data_in) == len(data_out)
    cut = data_in.index(b"end_header\n") + len(b"end_header\n")
    assert data_in[:cut] == data_out[:cut]
    vdt = np.dtype([("xyz", e + "f4", (3,)), ("rgba", "u1", (4,)), ("quality", e + "f4")])
    n = len(tm.vertices)
    v_in = np.frombuffer(data_in, vdt, n, cut)
    v_out = np.frombuffer(data_out, vdt, n, cut)
    np.testing.assert_array_equal(v_out["rgba"], colours)
    np.testing.assert_array_equal(v_out["quality"], quality)
    np.testing.assert_array_equal(v_out["xyz"], marked.vertices.astype(np.float32))
    assert data_in[cut + n * vdt.itemsize :] == data_out[cut + n * vdt.itemsize :]  # faces
    assert np.any(v_in["xyz"] != v_out["xyz"])


# ---------------------------------------------------------------------------------------------
# OFF (with per-vertex colours and a comment), STL ascii and binary, GLB


def test_off_round_trip_keeps_comments_and_colours(tmp_path):
    tm = ellipsoid()
    src, out = tmp_path / "in.off", tmp_path / "out.off"
    lines = ["OFF", "# a comment the writer must keep", f"{len(tm.vertices)} {len(tm.faces)} 0"]
    lines += [" ".join(repr(float(c)) for c in v) + " 0.5 0.25 1.0 1.0" for v in tm.vertices]
    lines += ["3 " + " ".join(map(str, t)) for t in tm.faces]
    src.write_text("\n".join(lines) + "\n")
    mesh = mm.load_mesh(src)
    marked, moved = embed_moved(mesh)
    mm.save_mesh(marked, out, template=src, original=mesh)
    np.testing.assert_array_equal(mm.load_mesh(out).vertices, marked.vertices)  # float64 text
    before, after = src.read_text().splitlines(), out.read_text().splitlines()
    n = len(tm.vertices)
    assert before[:3] == after[:3] and before[3 + n :] == after[3 + n :]
    assert [ln.split()[3:] for ln in before[3 : 3 + n]] == [
        ln.split()[3:] for ln in after[3 : 3 + n]
    ]
    assert sum(a != b for a, b in zip(before, after, strict=True)) == moved.sum()


@pytest.mark.parametrize("kind", ["stl", "stl_ascii"])
def test_stl_round_trip(tmp_path, kind):
    tm = ellipsoid()
    src, out = tmp_path / "in.stl", tmp_path / "out.stl"
    data = tm.export(file_type=kind)
    src.write_bytes(data if isinstance(data, bytes) else data.encode("ascii"))
    mesh = mm.load_mesh(src)
    assert mesh.n_vertices == len(tm.vertices)  # the triangle soup is merged back
    marked, moved = embed_moved(mesh)
    mm.save_mesh(marked, out, template=src, original=mesh)
    back = mm.load_mesh(out)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    if kind == "stl":  # binary: float32 corners, normals and attribute words kept
        np.testing.assert_array_equal(back.vertices, marked.vertices.astype(np.float32))
        rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
        a = np.frombuffer(src.read_bytes(), rec, offset=84)
        b = np.frombuffer(out.read_bytes(), rec, offset=84)
        assert src.read_bytes()[:84] == out.read_bytes()[:84]
        np.testing.assert_array_equal(a["n"], b["n"])
        np.testing.assert_array_equal(a["a"], b["a"])
    else:
        np.testing.assert_array_equal(back.vertices, marked.vertices)
        before, after = src.read_text().splitlines(), out.read_text().splitlines()
        assert len(before) == len(after)
        assert all(
            a == b
            for a, b in zip(before, after, strict=True)
            if not a.lstrip().startswith("vertex")
        )


def test_glb_round_trip_keeps_colours(tmp_path):
    tm = ellipsoid()
    colours = np.random.default_rng(2).integers(0, 256, (len(tm.vertices), 4)).astype(np.uint8)
    tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=colours)
    src, out = tmp_path / "in.glb", tmp_path / "out.glb"
    src.write_bytes(tm.export(file_type="glb"))
    float32_round_trip(src, out)
    reread = trimesh.load(str(out), force="mesh", process=False)
    np.testing.assert_array_equal(np.asarray(reread.visual.vertex_colors), colours)


# ---------------------------------------------------------------------------------------------
# Safety: the input is never touched, outputs are not replaced unless forced, writes are atomic


def small_obj(tmp_path):
    src = tmp_path / "in.obj"
    src.write_bytes(ellipsoid(2).export(file_type="obj").encode())
    return src, mm.load_mesh(src)


def test_never_overwrites_the_input(tmp_path):
    src, mesh = small_obj(tmp_path)
    before = src.read_bytes()
    moved = mm.Mesh(mesh.vertices * 1.01, mesh.faces)
    for force in (False, True):
        with pytest.raises(mm.OutputExistsError, match="input"):
            mm.save_mesh(moved, src, template=src, original=mesh, force=force)
    os.link(src, tmp_path / "hard.obj")  # the same file under another name
    with pytest.raises(mm.OutputExistsError, match="input"):
        mm.save_mesh(moved, tmp_path / "hard.obj", template=src, original=mesh, force=True)
    assert src.read_bytes() == before and no_temp_files(tmp_path)


def test_refuses_an_existing_output_unless_forced(tmp_path):
    src, mesh = small_obj(tmp_path)
    out = tmp_path / "out.obj"
    out.write_bytes(b"keep me")
    moved = mm.Mesh(mesh.vertices * 1.01, mesh.faces)
    with pytest.raises(mm.OutputExistsError, match="exists"):
        mm.save_mesh(moved, out, template=src, original=mesh)
    assert out.read_bytes() == b"keep me"
    mm.save_mesh(moved, out, template=src, original=mesh, force=True)
    np.testing.assert_allclose(mm.load_mesh(out).vertices, moved.vertices, rtol=1e-15)
    assert no_temp_files(tmp_path)


def test_output_mode_follows_the_umask_not_mkstemp(tmp_path):
    src, mesh = small_obj(tmp_path)
    old = os.umask(0o022)
    try:
        mm.save_mesh(mesh, tmp_path / "out.obj", template=src, original=mesh)
    finally:
        os.umask(old)
    assert (tmp_path / "out.obj").stat().st_mode & 0o777 == 0o644


def test_failed_writes_leave_nothing(tmp_path, monkeypatch):
    src, mesh = small_obj(tmp_path)
    out = tmp_path / "out.obj"
    other = mm.Mesh(mesh.vertices + 10.0, mesh.faces)  # not the mesh the template holds
    with pytest.raises(mm.MeshFormatError, match="does not match"):
        mm.save_mesh(other, out, template=src, original=other)
    with pytest.raises(mm.MeshGeometryError, match="NaN"):
        mm.save_mesh(
            mm.Mesh(np.full_like(mesh.vertices, np.nan), mesh.faces),
            out,
            template=src,
            original=mesh,
        )

    def broken_replace(a, b):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    monkeypatch.setattr(os, "link", broken_replace)  # publication is a link (io.staging.Staging)
    with pytest.raises(mm.MeshFormatError, match="No space"):
        mm.save_mesh(mesh, out, template=src, original=mesh)
    assert not out.exists() and no_temp_files(tmp_path)


def test_unreferenced_rows_of_stanford_bunny_stay_unchanged(tmp_path):
    src = shared_mesh_path("stanford-bunny.obj")
    mesh = mm.load_mesh(src)
    lines = src.read_bytes().splitlines(keepends=True)
    v_rows = [i for i, ln in enumerate(lines) if ln.startswith(b"v ")]
    rows = np.array([[float(t) for t in lines[i].split()[1:4]] for i in v_rows])
    used = np.zeros(len(rows), bool)
    for ln in lines:
        if ln.startswith(b"f "):
            used[[int(t.split(b"/")[0]) - 1 for t in ln.split()[1:]]] = True
    assert (~used).sum() == 1113 and mesh.n_vertices == used.sum()
    moved = mm.Mesh(mesh.vertices * 1.001 + 1e-4, mesh.faces)  # every used vertex moves
    out = tmp_path / "bunny.obj"
    mm.save_mesh(moved, out, template=src, original=mesh)
    after = out.read_bytes().splitlines(keepends=True)
    changed = np.array([lines[i] != after[i] for i in v_rows])
    np.testing.assert_array_equal(changed, used)
    np.testing.assert_array_equal(mm.load_mesh(out).vertices, moved.vertices)


def test_surface_found_past_the_first_blocks_of_degenerate_faces():
    """validate_mesh tries faces in growing blocks: a mesh whose only face with area comes
    after 40,000 degenerate ones is valid, and the same mesh without it is refused."""
    rng = np.random.default_rng(0)
    v = rng.random((1000, 3))
    f = rng.integers(0, 1000, size=(40_001, 3))
    f[:, 1] = f[:, 0]  # every face has a repeated corner: zero area
    f[-1] = [0, 1, 2]
    mm.core.mesh.validate_mesh(mm.Mesh(v, f))
    f[-1] = [0, 0, 1]
    with pytest.raises(mm.MeshGeometryError, match="zero area"):
        mm.core.mesh.validate_mesh(mm.Mesh(v, f))
