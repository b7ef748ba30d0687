"""Defects a new user met (issue 25, items 7-9): each case as the user met it, then its fix.

Scans on Dask workers started in another folder, a scan whose every file failed, an
interrupted scan's output; the experiment table's TPR beside its detection rate; OBJ with
tabs, a truncated OFF, a Draco-compressed GLB; ``detect | head``; a ``trimesh.Trimesh`` or a
list handed to ``detect``; the self-check's advice on the command line.
"""

import functools
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax import cli
from meshmark_jax.core.score import p_value_from_z
from meshmark_jax.detection import scan as scan_module
from meshmark_jax.detection.scan import NamedKey, scan
from meshmark_jax.embedding.embed import self_check
from meshmark_jax.evaluation.results import ExperimentResult, _empty_per_key
from meshmark_jax.io.gltf import join_glb, split_glb

KEY = 1234  # spot_marked (tests/conftest.py) carries this key


def run_cli(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


@pytest.fixture(scope="module")
def sphere():
    """A small mesh (642 vertices): quick to analyse and to compile for."""
    m = trimesh.creation.icosphere(3)
    rng = np.random.default_rng(0)
    v = m.vertices * (1.0 + 0.02 * rng.standard_normal((len(m.vertices), 1)))
    return mm.make_mesh(v * [1.0, 0.8, 0.6], m.faces)


@pytest.fixture(scope="module")
def key_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("key") / "owner.key"
    mm.Key.from_secret(KEY).save(path)
    return path


# ---------------------------------------------------------------- item 7: Dask scans


def test_dask_worker_in_another_folder_finds_files_typed_relative(tmp_path, sphere, monkeypatch):
    distributed = pytest.importorskip("dask.distributed")
    (tmp_path / "shop").mkdir()
    (tmp_path / "elsewhere").mkdir()
    mm.save_mesh(sphere, tmp_path / "shop" / "ball.ply")
    keys = [NamedKey("alice", mm.Key.from_secret(KEY))]
    monkeypatch.chdir(tmp_path / "elsewhere")  # the worker process starts in this folder
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        monkeypatch.chdir(tmp_path)  # the client's folder: paths are typed from here
        rows = list(scan(["shop"], keys, scheduler=cluster.scheduler_address, search="off"))
    assert len(rows) == 1
    assert rows[0]["error"] is None, rows[0]["error"]
    assert rows[0]["vertices"] == sphere.n_vertices
    assert rows[0]["file"] == os.path.join("shop", "ball.ply")  # reported as typed


def test_scan_whose_every_file_failed_exits_non_zero(tmp_path, key_file, capsys):
    (tmp_path / "a.off").write_text("OFF\n3 1 0\n0 0 0\nnot a number\n")
    (tmp_path / "b.obj").write_text("just words\n")
    keys = tmp_path / "keys.txt"
    keys.write_text(f"{key_file}\n")
    out = tmp_path / "rows.csv"
    rc, _, err = run_cli(capsys, "scan", tmp_path, "--keys", keys, "--out", out, "--quiet")
    assert rc != 0
    assert "every file failed" in err and "2 of 2" in err
    assert out.exists()  # the error rows are the scan's complete answer
    rc, _, err = run_cli(capsys, "scan", tmp_path / "missing", "--keys", keys, "--quiet")
    assert rc != 0 and "every file failed" in err


def test_scan_with_some_files_failed_still_exits_zero(tmp_path, sphere, key_file, capsys):
    mm.save_mesh(sphere, tmp_path / "ok.ply")
    (tmp_path / "bad.obj").write_text("just words\n")
    keys = tmp_path / "keys.txt"
    keys.write_text(f"{key_file}\n")
    rc, out, err = run_cli(capsys, "scan", tmp_path, "--keys", keys, "--quiet", "--search", "off")
    assert rc == 0, err
    assert "1 files failed" in err and len(out.strip().splitlines()) == 3  # header + 2 rows


@pytest.mark.parametrize("failure", [KeyboardInterrupt, RuntimeError])
def test_interrupted_scan_output_is_marked_partial(
    tmp_path, key_file, capsys, monkeypatch, failure
):
    def two_rows_then_stop(*args, **kwargs):
        for i in range(2):
            row = dict.fromkeys(scan_module.COLUMNS)
            row.update(file=f"m{i}.ply", key="owner", z=0.5, watermarked=False)
            yield row
        raise failure("stopped")

    monkeypatch.setattr(scan_module, "scan", two_rows_then_stop)
    keys = tmp_path / "keys.txt"
    keys.write_text(f"{key_file}\n")
    out = tmp_path / "rows.csv"
    if failure is KeyboardInterrupt:
        rc, _, err = run_cli(capsys, "scan", tmp_path, "--keys", keys, "--out", out)
        assert rc == 130
    else:
        with pytest.raises(RuntimeError):
            cli.main(["scan", str(tmp_path), "--keys", str(keys), "--out", str(out)])
        err = capsys.readouterr().err
    assert not out.exists()  # no file under the final name looks complete
    partial = tmp_path / "rows.csv.partial"
    assert partial.exists()
    assert partial.read_text().splitlines()[1].startswith("m0.ply")
    assert "partial" in err and str(partial) in err


def test_completed_scan_leaves_no_partial_file(tmp_path, sphere, key_file, capsys):
    mm.save_mesh(sphere, tmp_path / "ok.ply")
    keys = tmp_path / "keys.txt"
    keys.write_text(f"{key_file}\n")
    out = tmp_path / "rows.json"
    rc, _, err = run_cli(
        capsys,
        "scan",
        tmp_path / "ok.ply",
        "--keys",
        keys,
        "--out",
        out,
        "--quiet",
        "--search",
        "off",
    )
    assert rc == 0, err
    assert json.loads(out.read_text().splitlines()[0])["file"].endswith("ok.ply")
    assert not (tmp_path / "rows.json.partial").exists()


# ---------------------------------------------------------------- item 8: the experiment table


def _result(z_right, z_wrong, alpha=1e-6):
    k = len(z_right)
    pk = _empty_per_key(k, 1)
    pk["z_right"][:, 0], pk["z_wrong"][:, 0] = z_right, z_wrong
    pk["ratio_right"][:, 0], pk["ratio_wrong"][:, 0] = 0.3, 0.5
    p_right = p_value_from_z(np.asarray(z_right))
    p_wrong = p_value_from_z(np.asarray(z_wrong))
    pk["wm_right"][:, 0], pk["wm_wrong"][:, 0] = p_right <= alpha, p_wrong <= alpha
    pk["n_intervals"][:, 0], pk["axis_drift_deg"][:, 0], pk["n_vertices"][:, 0] = 40, 0.1, 900
    pk["mrms_pct"][:] = 0.01
    config = {
        "mesh": "m",
        "n_vertices": 900,
        "n_keys": k,
        "mrms_measured": k,
        "wall_s": 1.0,
        "workers": 1,
        "params": {"alpha": alpha},
    }
    return ExperimentResult(config, [("quadric", 70)], pk)


def _table_row(result):
    """The first level's printed figures by column name (columns are right-aligned)."""
    head, _, row = result.table().splitlines()[:3]
    out = {}
    for name in ("det", "FA", "TPR@1e-6"):
        end = head.index(name) + len(name)
        out[name] = row[:end].split()[-1]
    return out


def test_experiment_table_tpr_does_not_contradict_the_detection_rate():
    # 5 keys: every correct key below the decision threshold (z 4.75 at 1e-6), the five
    # wrong keys close together, so a Gaussian fit of them puts the 1e-6 threshold near 1
    result = _result([3.4, 3.6, 3.7, 3.9, 4.0], [-0.2, 0.0, 0.1, 0.2, 0.3])
    row = _table_row(result)
    assert float(row["det"]) == 0.0
    assert row["TPR@1e-6"] in ("0.000", "n/a"), row
    s = result.summary[0]
    assert s["tpr_at_1e-6_calibrated"] == 0.0
    assert s["tpr_at_1e-6_gauss"] > 0.9  # the extrapolation stays in the files, named so


def test_experiment_table_tpr_counts_keys_over_the_calibrated_threshold():
    result = _result([3.0, 5.5, 6.0, 7.0], [0.1, -0.5, 0.4, -1.0])
    row = _table_row(result)
    assert float(row["det"]) == pytest.approx(0.75)
    assert float(row["TPR@1e-6"]) == pytest.approx(0.75)
    assert result.summary[0]["tpr_at_1e-3_calibrated"] == pytest.approx(0.75)


# ---------------------------------------------------------------- item 9: files


def _obj_lines(mesh, sep):
    rows = [sep.join(["v", *map(repr, p)]) for p in np.asarray(mesh.vertices).tolist()]
    rows += [sep.join(["f", *(str(i + 1) for i in f)]) for f in mesh.faces]
    return "\n".join(rows) + "\n"


def test_obj_with_tab_separators_reads_like_spaces(tmp_path, sphere):
    (tmp_path / "tabs.obj").write_text("# tabbed\n" + _obj_lines(sphere, "\t"))
    (tmp_path / "spaces.obj").write_text(_obj_lines(sphere, " "))
    tabs, spaces = mm.load_mesh(tmp_path / "tabs.obj"), mm.load_mesh(tmp_path / "spaces.obj")
    np.testing.assert_array_equal(tabs.vertices, spaces.vertices)
    np.testing.assert_array_equal(tabs.faces, spaces.faces)
    moved = mm.Mesh(tabs.vertices * 1.001, tabs.faces)
    mm.save_mesh(moved, tmp_path / "out.obj", template=tmp_path / "tabs.obj", original=tabs)
    text = (tmp_path / "out.obj").read_text()
    assert text.startswith("# tabbed\nv\t") and "\nf\t1\t" in text  # the layout is kept
    np.testing.assert_allclose(mm.load_mesh(tmp_path / "out.obj").vertices, moved.vertices)


def test_obj_with_tabs_and_slashes_goes_through_trimesh(tmp_path, sphere):
    rows = ["vn\t0\t0\t1"] + [
        line for line in _obj_lines(sphere, "\t").splitlines() if line.startswith("v")
    ]
    rows += ["f\t" + "\t".join(f"{i + 1}//1" for i in f) for f in sphere.faces]
    (tmp_path / "slashes.obj").write_text("\n".join(rows) + "\n")
    got = mm.load_mesh(tmp_path / "slashes.obj")
    assert got.n_vertices == sphere.n_vertices and got.n_faces == sphere.n_faces


def _off_text(mesh):
    rows = [f"OFF\n{mesh.n_vertices} {mesh.n_faces} 0"]
    rows += [" ".join(map(repr, p)) for p in np.asarray(mesh.vertices).tolist()]
    rows += ["3 " + " ".join(map(str, f)) for f in mesh.faces]
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("keep", [0.3, 0.7, 0.999])
def test_truncated_off_says_truncated(tmp_path, sphere, keep):
    text = _off_text(sphere)
    path = tmp_path / "cut.off"
    path.write_text(text[: int(len(text) * keep)])
    with pytest.raises(mm.MeshFormatError) as info:
        mm.load_mesh(path)
    message = str(info.value)
    assert "truncated" in message and str(sphere.n_vertices) in message
    assert "inhomogeneous" not in message and "array element" not in message


def test_off_with_a_count_over_the_rows_is_truncated_not_numpy(tmp_path):
    path = tmp_path / "short.off"
    path.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(mm.MeshFormatError, match="truncated"):
        mm.load_mesh(path)


def _draco_glb(path, mesh):
    doc, binary = split_glb(trimesh.Trimesh(mesh.vertices, mesh.faces).export(file_type="glb"))
    prim = doc["meshes"][0]["primitives"][0]
    prim["extensions"] = {
        "KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {"POSITION": 0}}
    }
    for acc in doc["accessors"]:  # Draco data lives in the extension's view, not the accessors'
        acc.pop("bufferView", None)
        acc.pop("byteOffset", None)
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    path.write_bytes(join_glb(doc, binary))


def test_draco_glb_is_refused_clearly_by_detect(tmp_path, sphere, key_file, capsys):
    path = tmp_path / "draco.glb"
    _draco_glb(path, sphere)
    with pytest.raises(mm.MeshFormatError, match="Draco") as info:
        mm.load_mesh(path)
    assert "coincide" not in str(info.value)
    rc, out, err = run_cli(capsys, "detect", path, "--key-file", key_file)
    assert rc == 2 and out == ""
    assert "Draco" in err and "coincide" not in err and len(err.strip().splitlines()) == 1
    rc, _, err = run_cli(capsys, "embed", path, tmp_path / "o.glb", "--key-file", key_file)
    assert rc == 2 and "Draco" in err and not (tmp_path / "o.glb").exists()


# ---------------------------------------------------------------- item 9: the command line


class _ClosedPipe:
    """A stdout whose reader has gone (``meshmark detect ... | head`` after head quit)."""

    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")

    def fileno(self):
        raise OSError("no descriptor")


def test_detect_into_a_closed_pipe_exits_quietly(spot_path, key_file, capsys, monkeypatch):
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    rc = cli.main(["detect", str(spot_path), "--key-file", str(key_file), "--search", "off"])
    err = capsys.readouterr().err
    assert rc == 141  # 128 + SIGPIPE, what a shell reports for a tool ended by the pipe
    assert "Broken pipe" not in err and "error" not in err


def test_command_into_a_closed_pipe_prints_nothing(tmp_path):
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader has gone before the first write
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "meshmark_jax.cli", "keygen", str(tmp_path / "k.key")],
            stdout=write_end,
            stderr=subprocess.PIPE,
            timeout=60,
            cwd=tmp_path,
        )
    finally:
        os.close(write_end)
    assert proc.stderr.decode() == ""
    assert proc.returncode == 141


# ---------------------------------------------------------------- item 9: the library


def _not_meshes(mesh):
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    return {
        "trimesh": tm,
        "list": [mesh.vertices.tolist(), mesh.faces.tolist()],
        "tuple": (mesh.vertices, mesh.faces),
        "array": mesh.vertices,
        "lists in a Mesh": mm.Mesh(mesh.vertices.tolist(), mesh.faces.tolist()),
    }


@pytest.mark.parametrize("name", ["trimesh", "list", "tuple", "array", "lists in a Mesh"])
@pytest.mark.parametrize("call", ["detect", "detect off", "detect_many", "embed"])
def test_not_a_mesh_is_named_as_such(sphere, name, call):
    value = _not_meshes(sphere)[name]
    run = {
        "detect": functools.partial(mm.detect, value, KEY),
        "detect off": functools.partial(mm.detect, value, KEY, search="off"),
        "detect_many": functools.partial(mm.detect_many, value, [KEY, 5]),
        "embed": functools.partial(mm.embed, value, KEY),
    }[call]
    with pytest.raises(mm.MeshmarkError) as info:
        run()
    message = str(info.value)
    assert isinstance(info.value, TypeError)
    assert "mm.load_mesh" in message and "mm.make_mesh" in message
    if name == "trimesh":
        assert "trimesh.Trimesh" in message


def test_not_a_mesh_error_is_exported_as_both_kinds():
    assert "NotAMeshError" in mm.__all__
    assert issubclass(mm.NotAMeshError, mm.MeshmarkError)
    assert issubclass(mm.NotAMeshError, TypeError)
    assert mm.NotAMeshError is mm.core.errors.NotAMeshError


def test_self_check_advice_is_one_a_command_line_user_can_follow(spot):
    with pytest.raises(mm.MarkNotTakenError) as info:
        self_check(spot, KEY)  # an unmarked mesh: the check fails at once
    message = str(info.value)
    assert "--method optimized" in message and "--max-mrms" in message
    assert "--t-deg" in message
    # an API-only setting is named as such
    assert "passes" not in message or "library only" in message
