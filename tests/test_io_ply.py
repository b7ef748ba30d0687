"""The NumPy PLY reader of triangle meshes (io/ply.read_triangles) against trimesh's."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.io import ply
from meshmark_jax.io.sniff import trimesh_arrays

from .conftest import shared_mesh_path
from .test_io_formats import meshlab_ply, quad_grid

ROOT = Path(__file__).resolve().parents[1]
FORMATS = ["ascii", "binary_little_endian", "binary_big_endian"]


def scanner_ply(fmt: str, corners: int = 3) -> bytes:
    """Triangles (or ``corners``-gons) with extra vertex, face and element properties.

    Vertices carry normals, a colour and a double quality; faces a colour and a flag after
    the index list; a ``camera`` element stands before the vertices.
    """
    verts, quads = quad_grid()
    if corners == 3:
        faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    else:
        faces = quads
    rng = np.random.default_rng(7)
    n, f = len(verts), len(faces)
    normals = rng.standard_normal((n, 3)).astype("f4")
    colours = rng.integers(0, 256, (n, 3)).astype("u1")
    quality = rng.random(n)
    face_rgb = rng.integers(0, 256, (f, 3)).astype("u1")
    flags = rng.integers(-5, 5, f).astype("i2")
    head = (
        f"ply\nformat {fmt} 1.0\ncomment scanner\nelement camera 2\nproperty float view_px\n"
        f"property float view_py\nelement vertex {n}\nproperty float x\nproperty float y\n"
        "property float z\nproperty float nx\nproperty float ny\nproperty float nz\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"property double quality\nelement face {f}\nproperty uchar red\n"
        "property list uchar uint vertex_indices\nproperty short flags\nend_header\n"
    )
    if fmt == "ascii":
        rows = ["1.5 2.5", "3.5 4.5"]
        rows += [
            " ".join(
                [
                    *(repr(float(c)) for c in verts[i]),
                    *map(str, normals[i]),
                    *map(str, colours[i]),
                    repr(float(quality[i])),
                ]
            )
            for i in range(n)
        ]
        rows += [
            " ".join(map(str, [face_rgb[j, 0], corners, *faces[j], flags[j]])) for j in range(f)
        ]
        return head.encode() + ("\n".join(rows) + "\n").encode()
    o = "<" if fmt == "binary_little_endian" else ">"
    cam = np.array([(1.5, 2.5), (3.5, 4.5)], [("a", o + "f4"), ("b", o + "f4")])
    vdt = np.dtype([("p", o + "f4", 3), ("n", o + "f4", 3), ("c", "u1", 3), ("q", o + "f8")])
    vb = np.zeros(n, vdt)
    vb["p"], vb["n"], vb["c"], vb["q"] = verts, normals, colours, quality
    fdt = np.dtype([("r", "u1"), ("k", "u1"), ("i", o + "u4", corners), ("fl", o + "i2")])
    fb = np.zeros(f, fdt)
    fb["r"], fb["k"], fb["i"], fb["fl"] = face_rgb[:, 0], corners, faces, flags
    return head.encode() + cam.tobytes() + vb.tobytes() + fb.tobytes()


def _both(tmp_path, data: bytes):
    path = tmp_path / "m.ply"
    path.write_bytes(data)
    return ply.read_triangles(data), trimesh_arrays(path, data, text=False), path


@pytest.mark.parametrize("fmt", FORMATS)
def test_fast_reader_gives_trimesh_arrays_with_extra_properties(tmp_path, fmt):
    fast, slow, _ = _both(tmp_path, scanner_ply(fmt))
    assert fast is not None  # the fast path took it
    verts, quads = quad_grid()
    assert fast[0].shape == verts.shape and fast[1].shape == (2 * len(quads), 3)
    for a, b in zip(fast, slow, strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("fmt", FORMATS)
def test_polygon_faces_fall_back_to_the_trimesh_path(tmp_path, fmt):
    quads = scanner_ply(fmt, corners=4)
    fast, slow, path = _both(tmp_path, quads)
    assert fast is None
    v, f = ply.read(path, quads)  # trimesh's quad split, as before
    np.testing.assert_array_equal(v, slow[0])
    np.testing.assert_array_equal(f, slow[1])
    mixed = meshlab_ply(fmt.replace("binary_big_endian", "binary_little_endian"))
    assert ply.read_triangles(mixed) is None
    path.write_bytes(mixed)
    mesh = mm.load_mesh(path)  # the polygon reader (binary) or trimesh (ascii) fans them
    assert mesh.n_faces == 2 * (len(quad_grid()[1]) - 5) + 4 + 3


def test_ascii_rows_that_are_not_one_a_line_fall_back(tmp_path):
    data = scanner_ply("ascii")
    head = data.index(b"end_header\n") + 11
    lines = data[head:].split(b"\n")
    lines[5] = lines[5].replace(b" ", b"\n", 1)  # a vertex row over two lines
    assert ply.read_triangles(data[:head] + b"\n".join(lines)) is None
    lines = data[head:].split(b"\n")
    lines[5] = lines[5] + b" 0.5"  # one number too many
    assert ply.read_triangles(data[:head] + b"\n".join(lines)) is None


def test_a_truncated_binary_triangle_file_is_refused(tmp_path):
    data = scanner_ply("binary_little_endian")
    path = tmp_path / "cut.ply"
    path.write_bytes(data[:-7])
    assert ply.read_triangles(data[:-7]) is None
    with pytest.raises(mm.MeshFormatError, match="truncated"):
        mm.load_mesh(path)


def test_shared_scan_reads_as_trimesh_does(tmp_path):
    path = shared_mesh_path("horse.ply")
    raw = path.read_bytes()
    fast, slow = ply.read_triangles(raw), trimesh_arrays(path, raw, text=False)
    np.testing.assert_array_equal(fast[0], slow[0])
    np.testing.assert_array_equal(fast[1], slow[1])


def test_cli_detect_of_a_ply_imports_neither_trimesh_nor_scipy_beyond_lapack(tmp_path, spot):
    mm.save_mesh(spot, tmp_path / "spot.ply")
    key = tmp_path / "k.key"
    mm.Key.from_secret(8).save(key)
    code = f"""import sys
from meshmark_jax.cli import main
main(['detect', {str(tmp_path / "spot.ply")!r}, '--key-file', {str(key)!r}])
print(sorted(m for m in sys.modules if m.split('.')[0] == 'trimesh'
             or m.split('.')[:2] in (['scipy', 'spatial'], ['scipy', 'sparse'],
                                     ['scipy', 'special'], ['scipy', 'stats'])))
"""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=300
    )
    assert res.returncode == 0, res.stderr
    out = res.stdout.strip().splitlines()
    assert "not detected" in out[0] and out[-1] == "[]", out
