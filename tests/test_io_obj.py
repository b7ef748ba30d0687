"""OBJ reading and layout-keeping writing: relative indices, colours, w, groups, materials.

Relative (negative) indices count back from the rows seen so far; trimesh counts them from the
end of the file, so ``v v v f -3 -2 -1`` repeated reads as three vertices without
``io.obj.resolve_relative_indices``.
"""

from pathlib import Path

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.io.obj import resolve_relative_indices

from .conftest import shared_mesh_path


def bumpy(subdivisions: int = 2, seed: int = 0) -> trimesh.Trimesh:
    sphere = trimesh.creation.icosphere(subdivisions)
    rng = np.random.default_rng(seed)
    v = (
        sphere.vertices
        * [1.0, 0.6, 0.4]
        * (1.0 + 0.02 * rng.standard_normal((len(sphere.vertices), 1)))
    )
    return trimesh.Trimesh(v, sphere.faces, process=False)


def row(x) -> str:
    return " ".join(repr(float(c)) for c in x)


def corners(mesh: mm.Mesh) -> np.ndarray:
    return mesh.vertices[mesh.faces]


def interleaved_obj(tm: trimesh.Trimesh, rng: np.random.Generator) -> str:
    """Vertices written just before the first face that uses them; each face index written
    relative (negative) or absolute at random; blocks of ``v`` and ``f`` lines interleaved."""
    lines, number = [], {}  # vertex id -> 1-based row in the file
    for face in tm.faces:
        for vid in face:
            if vid not in number:
                lines.append(f"v {row(tm.vertices[vid])}")
                number[vid] = len(number) + 1
        seen = len(number)
        tokens = [str(number[v] - seen - 1) if rng.random() < 0.7 else str(number[v]) for v in face]
        lines.append("f " + " ".join(tokens))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("seed", range(4))
def test_interleaved_relative_indices_read_as_the_mesh(tmp_path, seed):
    tm = bumpy(2, seed)
    path = tmp_path / "interleaved.obj"
    path.write_text(interleaved_obj(tm, np.random.default_rng(seed)))
    mesh = mm.load_mesh(path)
    assert mesh.n_vertices == len(tm.vertices) and mesh.n_faces == len(tm.faces)
    np.testing.assert_array_equal(corners(mesh), tm.vertices[tm.faces])


def test_triangle_soup_with_relative_indices_round_trips(tmp_path):
    tm = bumpy(3)
    lines = []
    for face in tm.faces:  # every triangle after its own three rows: 'v v v f -3 -2 -1'
        lines += [f"v {row(tm.vertices[v])}" for v in face] + ["f -3 -2 -1"]
    src, out = tmp_path / "soup.obj", tmp_path / "out.obj"
    src.write_text("\n".join(lines) + "\n")
    mesh = mm.load_mesh(src)
    assert mesh.n_vertices == len(tm.vertices)  # merged soup: 642, not 3
    moved = mm.Mesh(mesh.vertices * 1.001, mesh.faces)
    back = mm.io.write_verified(moved, out, template=src, original=mesh)
    np.testing.assert_array_equal(corners(back), corners(moved))
    faces_in = [ln for ln in src.read_text().splitlines() if ln.startswith("f")]
    assert faces_in == [ln for ln in out.read_text().splitlines() if ln.startswith("f")]


def test_relative_index_before_the_first_row_is_refused(tmp_path):
    path = tmp_path / "bad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n")
    with pytest.raises(mm.MeshFormatError, match="before the first row"):
        mm.load_mesh(path)


def test_relative_uv_and_normal_indices_resolve_per_kind():
    text = "v 0 0 0\nvt 0 0\nvn 0 0 1\nv 1 0 0\nvt 1 0\nv 0 1 0\nf -3/-2/-1 -2/-1/-1 -1/1/1\n"
    assert resolve_relative_indices(text).splitlines()[-1] == "f 1/1/1 2/2/1 3/1/1"


def rich_obj(tm: trimesh.Trimesh) -> str:
    """Colours and w on 'v' rows, UVs, normals, two groups with materials, comments, CRLF."""
    rng = np.random.default_rng(5)
    out = ["# hand-made by test_io_obj", "mtllib shop.mtl", "o thing"]
    for i, v in enumerate(tm.vertices):
        extra = " 1.0" if i % 3 == 0 else " " + " ".join(f"{c:.3f}" for c in rng.random(3))
        out.append(f"v  {row(v)}{extra}")  # two spaces after 'v': kept as written
    out += [f"vt {u:.4f} {w:.4f}" for u, w in rng.random((len(tm.vertices), 2))]
    out += ["vn 0 0 1", "vn 0 1 0"]
    half = len(tm.faces) // 2
    for g, (name, faces) in enumerate([("red", tm.faces[:half]), ("blue", tm.faces[half:])]):
        out += [f"g part{g}", f"usemtl {name}", "s 1"]
        out += ["f " + " ".join(f"{i + 1}/{i + 1}/{g + 1}" for i in f) for f in faces]
    return "\r\n".join(out) + "\r\n"


def test_rich_obj_keeps_every_non_position_byte(tmp_path):
    tm = bumpy(2)
    src, out = tmp_path / "rich.obj", tmp_path / "out.obj"
    src.write_bytes(rich_obj(tm).encode())
    mesh = mm.load_mesh(src)
    np.testing.assert_array_equal(
        np.sort(corners(mesh).reshape(-1, 3), axis=0),
        np.sort(tm.vertices[tm.faces].reshape(-1, 3), axis=0),
    )
    shift = np.zeros_like(mesh.vertices)
    shift[::2] = 1e-3  # an embed-like change: half the vertices move
    moved = mm.Mesh(mesh.vertices + shift, mesh.faces)
    mm.save_mesh(moved, out, template=src, original=mesh)
    back = mm.load_mesh(out)
    np.testing.assert_array_equal(corners(back), corners(moved))
    before = src.read_bytes().split(b"\r\n")
    after = out.read_bytes().split(b"\r\n")
    assert len(before) == len(after)
    for a, b in zip(before, after, strict=True):
        if a.startswith(b"v "):
            assert a[:3] == b[:3] and a.split()[4:] == b.split()[4:]  # colours / w kept
        else:
            assert a == b
    assert sum(a != b for a, b in zip(before, after, strict=True)) > 10


OBJ_PLAIN = {  # the NumPy reader takes these: each must read as trimesh reads it
    "unused rows dropped, file order kept": b"v 0 0 0\nv 9 9 9\nv 1 0 0\nv 0 1 0\nv 1 1 .5\n"
    b"f 5 3 4\nf 3 1 4\n",
    "colours, names, comments, CRLF": (
        b"# scan\r\nmtllib m.mtl\r\no part\r\nv 0 0 0 1 0 0\r\n"
        b"v 1 0 0 0 1 0\r\nv 0 1 0 0 0 1\r\ng a\r\ns 1\r\n"
        b"usemtl red\r\nv 1 1 .5 1 1 1\r\nf 1 2 3\r\nf  2 4 3\r\n"
    ),
}
OBJ_OTHERS = {  # left to trimesh (None)
    "uv corners": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\n",
    "a quad": b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n",
    "w coordinates": b"v 0 0 0 1\nv 1 0 0 1\nv 0 1 0 1\nf 1 2 3\n",
    "a polyline": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nl 1 2\n",
    "index past the end": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
    "relative indices": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n",
}


@pytest.mark.parametrize("case", sorted(OBJ_PLAIN))
def test_numpy_obj_reader_reads_what_trimesh_reads(case):
    from meshmark_jax.io.obj import read_plain
    from meshmark_jax.io.sniff import trimesh_arrays

    fast = read_plain(OBJ_PLAIN[case])
    ref = trimesh_arrays(Path("x.obj"), OBJ_PLAIN[case], text=True)
    assert fast is not None and len(fast[0]) == 4
    assert np.array_equal(fast[0], ref[0]) and np.array_equal(fast[1], ref[1])


@pytest.mark.parametrize("case", sorted(OBJ_OTHERS))
def test_numpy_obj_reader_leaves_other_files_to_trimesh(case):
    from meshmark_jax.io.obj import read_plain

    assert read_plain(OBJ_OTHERS[case]) is None


@pytest.mark.parametrize("name", ["cow.obj", "fandisk.obj", "stanford-bunny.obj"])
def test_numpy_obj_reader_on_the_shared_meshes(name):
    from meshmark_jax.io.obj import read_plain
    from meshmark_jax.io.sniff import trimesh_arrays

    path = shared_mesh_path(name)
    raw = path.read_bytes()
    fast, ref = read_plain(raw), trimesh_arrays(path, raw, text=True)
    assert np.array_equal(fast[0], ref[0]) and np.array_equal(fast[1], ref[1])
