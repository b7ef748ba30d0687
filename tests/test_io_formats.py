"""PLY (polygons, extra properties), OFF, STL, format conversion and the read-back check.

Each round trip: load -> an embed-like vertex change -> save with the input as template ->
reload, checking the positions and that everything else in the file is unchanged.
"""

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.cli import main
from meshmark_jax.io import FORMATS

GRID = 12  # a bumpy height field of GRID x GRID quads


def quad_grid():
    """Vertices ``(n, 3)`` and quad faces ``(q, 4)`` of a bumpy, curved sheet."""
    u, v = np.meshgrid(np.linspace(-1, 1, GRID + 1), np.linspace(-1, 1, GRID + 1))
    rng = np.random.default_rng(3)
    z = 0.3 * (u**2 - 0.5 * v**2) + 0.01 * rng.standard_normal(u.shape)
    verts = np.stack([u.ravel(), 0.7 * v.ravel(), z.ravel()], axis=1)
    i = np.arange(GRID * (GRID + 1)).reshape(GRID, GRID + 1)[:, :GRID].ravel()
    quads = np.stack([i, i + 1, i + GRID + 2, i + GRID + 1], axis=1)
    return verts, quads


def meshlab_ply(fmt: str) -> bytes:
    """A MeshLab-style PLY: normals, colours with alpha, quality, quads and two pentagons."""
    verts, quads = quad_grid()
    n = len(verts)
    g = GRID + 1
    faces = [list(q) for q in quads[5:]]
    faces.append([0, 1, 2, g + 2, g + 1, g])  # a hexagon over quads 0 and 1
    faces.append([3, 5, g + 5, g + 4, g + 3])  # a pentagon over quads 3 and 4
    rng = np.random.default_rng(4)
    normals = rng.standard_normal((n, 3)).astype("f4")
    colours = rng.integers(0, 256, (n, 4)).astype("u1")
    quality = rng.random(n).astype("f4")
    head = (
        f"ply\nformat {fmt} 1.0\ncomment VCGLIB generated\nelement vertex {n}\n"
        "property float x\nproperty float y\nproperty float z\nproperty float nx\n"
        "property float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\n"
        "property uchar blue\nproperty uchar alpha\nproperty float quality\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    if fmt == "ascii":
        rows = [
            " ".join(
                [
                    *(repr(float(c)) for c in verts[i]),
                    *map(str, normals[i]),
                    *map(str, colours[i]),
                    str(quality[i]),
                ]
            )
            for i in range(n)
        ]
        rows += [" ".join(map(str, [len(f), *f])) for f in faces]
        return head.encode() + ("\n".join(rows) + "\n").encode()
    dt = np.dtype([("p", "<f4", 3), ("n", "<f4", 3), ("c", "u1", 4), ("q", "<f4")])
    block = np.zeros(n, dt)
    block["p"], block["n"], block["c"], block["q"] = verts, normals, colours, quality
    body = b"".join(
        np.array([len(f)], "u1").tobytes() + np.array(f, "<i4").tobytes() for f in faces
    )
    return head.encode() + block.tobytes() + body


def embed_like(mesh: mm.Mesh) -> mm.Mesh:
    shift = np.zeros_like(mesh.vertices)
    shift[::2, 2] = 1e-3
    return mm.Mesh(mesh.vertices + shift, mesh.faces)


def corners(mesh: mm.Mesh) -> np.ndarray:
    return mesh.vertices[mesh.faces]


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_meshlab_ply_with_polygons_keeps_extra_properties_and_faces(tmp_path, fmt):
    src, out = tmp_path / "in.ply", tmp_path / "out.ply"
    data = meshlab_ply(fmt)
    src.write_bytes(data)
    mesh = mm.load_mesh(src)
    verts, quads = quad_grid()
    assert mesh.n_vertices == len(verts)
    assert mesh.n_faces == 2 * (len(quads) - 5) + 4 + 3  # quads and n-gons fan-split
    moved = embed_like(mesh)
    back = mm.io.write_verified(moved, out, template=src, original=mesh)
    np.testing.assert_allclose(corners(back), corners(moved), rtol=0, atol=1e-6)
    new = out.read_bytes()
    if fmt == "ascii":
        a, b = data.splitlines(), new.splitlines()
        assert sum(x != y for x, y in zip(a, b, strict=True)) == len(verts[::2])
        assert all(x.split()[3:] == y.split()[3:] for x, y in zip(a, b, strict=True))
    else:
        assert len(new) == len(data)
        head = data.index(b"end_header\n") + 11
        dt = np.dtype([("p", "<f4", 3), ("rest", "V20")])
        va = np.frombuffer(data, dt, len(verts), head)
        vb = np.frombuffer(new, dt, len(verts), head)
        assert va["rest"].tobytes() == vb["rest"].tobytes()  # normals, colours, quality
        assert data[head + len(verts) * 32 :] == new[head + len(verts) * 32 :]  # faces


def test_off_with_quads_round_trip(tmp_path):
    verts, quads = quad_grid()
    lines = ["OFF", f"{len(verts)} {len(quads)} 0", "# comment inside"]
    lines += ["  " + " ".join(repr(float(c)) for c in v) for v in verts]  # indented rows
    lines += ["4 " + " ".join(map(str, q)) + " 255 0 0" for q in quads]  # face colours
    src, out = tmp_path / "in.off", tmp_path / "out.off"
    src.write_text("\n".join(lines) + "\n")
    mesh = mm.load_mesh(src)
    assert mesh.n_faces == 2 * len(quads)
    moved = embed_like(mesh)
    back = mm.io.write_verified(moved, out, template=src, original=mesh)
    np.testing.assert_array_equal(corners(back), corners(moved))
    a, b = src.read_text().splitlines(), out.read_text().splitlines()
    changed = [i for i, (x, y) in enumerate(zip(a, b, strict=True)) if x != y]
    assert len(changed) == len(verts[::2]) and all(b[i].startswith("  ") for i in changed)


def test_hand_made_ascii_stl_with_crlf(tmp_path):
    tm = trimesh.creation.icosphere(3)
    tm.vertices *= [1.0, 0.6, 0.4]
    rows = ["solid part"]
    for tri in tm.faces:
        rows += ["  facet normal 0 0 0", "    outer loop"]
        rows += ["      vertex " + " ".join(f"{c:.9e}" for c in tm.vertices[v]) for v in tri]
        rows += ["    endloop", "  endfacet"]
    rows.append("endsolid part")
    src, out = tmp_path / "in.stl", tmp_path / "out.stl"
    src.write_bytes(("\r\n".join(rows) + "\r\n").encode())
    mesh = mm.load_mesh(src)
    moved = embed_like(mesh)
    back = mm.io.write_verified(moved, out, template=src, original=mesh)
    np.testing.assert_array_equal(corners(back), corners(moved))
    a, b = src.read_bytes().split(b"\r\n"), out.read_bytes().split(b"\r\n")
    assert len(a) == len(b)
    assert all(x == y for x, y in zip(a, b, strict=True) if b"vertex" not in x)
    assert all(y.startswith(b"      vertex ") for x, y in zip(a, b, strict=True) if x != y)


@pytest.mark.parametrize("suffix", sorted(FORMATS))
def test_conversion_writes_a_plain_file_that_reads_back(tmp_path, suffix):
    src = tmp_path / "in.off"
    verts, quads = quad_grid()
    tm = trimesh.Trimesh(verts, np.concatenate([quads[:, :3], quads[:, [0, 2, 3]]]), process=False)
    src.write_bytes(tm.export(file_type="off").encode())
    mesh = mm.load_mesh(src)
    moved = embed_like(mesh)
    out = tmp_path / f"out{suffix}"
    if suffix == ".off":
        out = tmp_path / "other.off"
    back = mm.io.write_verified(moved, out, template=src, original=mesh)
    tol = FORMATS[suffix].precision * np.abs(moved.vertices).max()
    np.testing.assert_allclose(corners(back), corners(moved), rtol=0, atol=tol)
    assert src.read_bytes() == tm.export(file_type="off").encode()


def test_cli_converts_and_says_so_before_the_work(tmp_path, capsys, spot_path):
    key = tmp_path / "k.key"
    mm.Key.from_secret(1234).save(key)
    src = tmp_path / "spot.off"
    spot = mm.load_mesh(spot_path)
    mm.save_mesh(spot, src)
    out = tmp_path / "spot.ply"
    assert main(["embed", str(src), str(out), "--key-file", str(key)]) == 0
    err = capsys.readouterr().err
    assert ".off -> .ply" in err and "plain PLY" in err
    assert mm.detect(mm.load_mesh(out), 1234).watermarked
    rc = main(["embed", str(src), str(tmp_path / "x.abc"), "--key-file", str(key)])
    assert rc == 2 and "unsupported output" in capsys.readouterr().err


def _drops_a_moved_row(raw: bytes, data: bytes) -> bytes:
    """The first vertex row the rewrite changed, put back as it was (a lost move)."""
    lines, old = data.split(b"\n"), raw.split(b"\n")
    first = next(i for i, ln in enumerate(lines) if ln.startswith(b"v ") and ln != old[i])
    lines[first] = old[first]
    return b"\n".join(lines)


def _drops_a_face(raw: bytes, data: bytes) -> bytes:
    """The last face row left out (a rewrite that loses a triangle)."""
    lines = data.split(b"\n")
    last = max(i for i, ln in enumerate(lines) if ln.startswith(b"f "))
    return b"\n".join(lines[:last] + lines[last + 1 :])


@pytest.mark.parametrize(
    ("breakage", "message"),
    [
        (_drops_a_moved_row, "reads back up to .* away from the mesh written"),
        (_drops_a_face, "reads back with 287 faces, not 288"),
    ],
)
def test_a_write_that_does_not_read_back_is_an_error_and_leaves_nothing(
    tmp_path, monkeypatch, breakage, message
):
    verts, quads = quad_grid()
    src, out = tmp_path / "in.obj", tmp_path / "out.obj"
    tm = trimesh.Trimesh(verts, np.concatenate([quads[:, :3], quads[:, [0, 2, 3]]]), process=False)
    src.write_bytes(tm.export(file_type="obj").encode())
    before = src.read_bytes()
    mesh = mm.load_mesh(src)
    assert mesh.n_faces == 2 * GRID * GRID
    honest = FORMATS[".obj"].rewrite

    def broken(raw, pmap, template, path):  # the real rewriter, then the breakage
        written = honest(raw, pmap, template, path)
        return written._replace(data=breakage(raw, written.data))

    monkeypatch.setitem(FORMATS, ".obj", FORMATS[".obj"]._replace(rewrite=broken))
    with pytest.raises(mm.core.errors.WriteVerificationError, match=message):
        mm.save_mesh(embed_like(mesh), out, template=src, original=mesh)
    assert not out.exists() and src.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["in.obj"]


OFF_TRIANGLES = {  # files the NumPy OFF reader takes: each must read as trimesh reads it
    "counts on the header line": b"OFF 4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0.5\n3 0 1 2\n3 1 3 2\n",
    "comments, blank lines, CRLF and tabs": (
        b"# exported\r\nOFF\r\n# counts next\r\n4 2 0\r\n\r\n"
        b"0 0 0\r\n1\t0 0\r\n0 1 0\r\n# mid\r\n1 1 0.5\r\n"
        b"3 0 1 2\r\n3  1 3 2\r\n"
    ),
    "vertex and face colours": (
        b"OFF\n4 2 0\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n"
        b"1 1 0.5 9 9 9\n3 0 1 2 200 10 10\n3 1 3 2 10 200 10\n"
    ),
}
OFF_OTHERS = {  # left to trimesh (None): the fast reader must not guess
    "COFF header": b"COFF\n3 1 0\n0 0 0 1 1 1 1\n1 0 0 1 1 1 1\n0 1 0 1 1 1 1\n3 0 1 2\n",
    "a quad": b"OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n",
    "ragged vertex rows": b"OFF\n3 1 0\n0 0 0\n1 0 0 7\n0 1 0\n3 0 1 2\n",
    "rows after the faces": b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 2 1\n",
}


@pytest.mark.parametrize("case", sorted(OFF_TRIANGLES))
def test_numpy_off_reader_reads_what_trimesh_reads(case):
    from meshmark_jax.io import off
    from meshmark_jax.io.sniff import trimesh_arrays

    raw = off._COMMENT.sub(b"", OFF_TRIANGLES[case])
    fast = off.read_triangles(raw)
    ref = trimesh_arrays(Path("x.off"), raw, text=True)
    assert fast is not None
    assert np.array_equal(fast[0], ref[0]) and np.array_equal(fast[1], ref[1])
    assert fast[1].tolist() == [[0, 1, 2], [1, 3, 2]] and fast[0][3].tolist() == [1, 1, 0.5]


@pytest.mark.parametrize("case", sorted(OFF_OTHERS))
def test_numpy_off_reader_leaves_other_files_to_trimesh(case):
    from meshmark_jax.io import off

    assert off.read_triangles(OFF_OTHERS[case]) is None


@pytest.mark.parametrize("name", ["dilo.off", "fish.off", "foot_vhacd.off"])
def test_numpy_off_reader_on_the_shared_meshes(name):
    from meshmark_jax.io import off
    from meshmark_jax.io.sniff import trimesh_arrays

    from .conftest import shared_mesh_path

    path = shared_mesh_path(name)
    raw = path.read_bytes()
    fast, ref = off.read_triangles(raw), trimesh_arrays(path, raw, text=True)
    assert np.array_equal(fast[0], ref[0]) and np.array_equal(fast[1], ref[1])
