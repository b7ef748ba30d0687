"""Collection scans: key lists, folder walks, error rows, local processes and Dask on loopback."""

import csv
import io
import json
import os
import stat

import pytest

import meshmark_jax as mm
from meshmark_jax import cli
from meshmark_jax.core.errors import SecretError
from meshmark_jax.detection.scan import (
    COLUMNS,
    NamedKey,
    add_keys,
    find_meshes,
    read_keyfile,
    rows_to_text,
    scan,
)

MARK = 1234  # the key spot_marked carries (tests/conftest.py)


@pytest.fixture(scope="module")
def tree(tmp_path_factory, spot, spot_marked):
    root = tmp_path_factory.mktemp("collection")
    (root / "shop" / "uploads").mkdir(parents=True)
    mm.save_mesh(spot, root / "shop" / "cow.obj")
    mm.save_mesh(spot_marked, root / "shop" / "uploads" / "cow-copy.ply")
    (root / "shop" / "broken.off").write_text("OFF\n3 1 0\n0 0 0\nnot a number\n")
    (root / "shop" / "readme.txt").write_text("not a mesh, not picked up by the walk\n")
    key_dir = root / "keys"
    key_dir.mkdir()
    mm.Key.from_secret(77).save(key_dir / "bob.key")
    keyfile = key_dir / "registered.tsv"
    keyfile.write_text(
        "# registered owners\n"
        f"alice\t{mm.Key.from_secret(MARK).material.hex()}\n"
        "\n"
        "bob.key\n"
        f"carol\t{mm.Key.from_secret(5).material.hex()}\n"
    )
    return root, keyfile


def _by_file_key(rows):
    return {(os.path.basename(r["file"]), r["key"]): r for r in rows}


def _check_rows(rows):
    got = _by_file_key(rows)
    assert set(got) == {
        (f, k) for f in ("cow.obj", "cow-copy.ply") for k in ("alice", "bob", "carol")
    } | {("broken.off", None)}
    assert got[("cow-copy.ply", "alice")]["watermarked"]
    assert got[("cow-copy.ply", "alice")]["z"] > 5
    marked = [k for k, r in got.items() if r["watermarked"]]
    assert marked == [("cow-copy.ply", "alice")]
    err = got[("broken.off", None)]
    assert err["error"] and "broken.off" in err["error"] and err["z"] is None
    assert got[("cow.obj", "bob")]["fingerprint"] == mm.Key.from_secret(77).fingerprint
    return got


def test_read_keyfile_resolves_paths_and_names(tree):
    _, keyfile = tree
    keys = read_keyfile(keyfile)
    assert [k.name for k in keys] == ["alice", "bob", "carol"]
    assert keys[0].key == mm.Key.from_secret(MARK)
    assert keys[1].key == mm.Key.from_secret(77)
    assert mm.Key.from_secret(MARK).material.hex() not in repr(keys)


@pytest.mark.parametrize(
    "text, message",
    [
        ("alice\t00ff\n", "line 1: expected NAME<TAB>64 hex"),
        ("# only a comment\n", "holds no keys"),
        (f"a\t{'11' * 32}\na\t{'22' * 32}\n", "repeated: a"),
        ("missing.key\n", "missing.key"),
    ],
)
def test_bad_key_lists_are_refused(tmp_path, text, message):
    path = tmp_path / "keys.tsv"
    path.write_text(text)
    with pytest.raises(SecretError, match=message):
        read_keyfile(path)


def test_add_keys_writes_an_owner_only_list(tmp_path):
    path = add_keys(tmp_path / "list.tsv", [NamedKey("dan", mm.Key.from_secret(9))])
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert read_keyfile(path)[0].key == mm.Key.from_secret(9)
    with pytest.raises(SecretError, match="one line without tabs"):
        add_keys(path, [NamedKey("a\tb", mm.Key.from_secret(1))])


def test_walk_picks_mesh_suffixes_only(tree):
    root, _ = tree
    names = [p.name for p in find_meshes([root])]
    assert names == ["broken.off", "cow.obj", "cow-copy.ply"]
    assert [p.name for p in find_meshes([root / "shop" / "readme.txt", root / "shop"])][
        0
    ] == "readme.txt"  # a file named explicitly is kept


def test_scan_in_process_and_in_local_processes_agree(tree):
    root, keyfile = tree
    keys = read_keyfile(keyfile)
    serial = list(scan([root], keys))
    got = _check_rows(serial)
    pooled = _by_file_key(scan([root / "shop"], keys, workers=2))
    assert set(pooled) == set(got)
    for k, r in got.items():
        assert pooled[k]["watermarked"] == r["watermarked"]
        if r["z"] is not None:
            assert pooled[k]["z"] == pytest.approx(r["z"], abs=1e-9)
    cow = mm.load_mesh(root / "shop" / "uploads" / "cow-copy.ply")
    one = mm.detect(cow, MARK, carriers="intervals")  # detection.scan alone: the intervals
    assert got[("cow-copy.ply", "alice")]["z"] == pytest.approx(one.z, rel=1e-4)


def test_scan_on_a_dask_cluster_gives_the_same_rows(tree):
    distributed = pytest.importorskip("dask.distributed")
    root, keyfile = tree
    keys = read_keyfile(keyfile)
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        rows = list(scan([root], keys, scheduler=cluster.scheduler_address))
    got = _check_rows(rows)
    local = _by_file_key(scan([root], keys))
    for k, r in got.items():
        assert r["z"] == local[k]["z"] and r["watermarked"] == local[k]["watermarked"]


def test_csv_and_json_lines_carry_no_secret(tree):
    root, keyfile = tree
    rows = list(scan([root / "shop" / "cow.obj"], read_keyfile(keyfile)))
    text = rows_to_text(rows, "csv")
    parsed = list(csv.DictReader(io.StringIO(text)))
    assert tuple(parsed[0]) == COLUMNS and len(parsed) == 3
    lines = [json.loads(x) for x in rows_to_text(rows, "json").splitlines()]
    assert [x["key"] for x in lines] == ["alice", "bob", "carol"]
    for secret in (MARK, 77, 5):
        assert mm.Key.from_secret(secret).material.hex() not in text


def test_cli_scan_streams_rows_and_a_progress_bar(tree, tmp_path, capsys):
    root, keyfile = tree
    out = tmp_path / "rows.json"
    assert cli.main(["scan", str(root), "--keys", str(keyfile), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "3/3 files" in err and "1 marks found, 1 files failed" in err
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    _check_rows(rows)
    assert cli.main(["scan", str(root), "--keys", str(keyfile), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_cli_keys_add(tmp_path, capsys):
    mm.Key.from_secret(3).save(tmp_path / "erin.key")
    lst = tmp_path / "list.tsv"
    assert cli.main(["keys-add", str(lst), str(tmp_path / "erin.key")]) == 0
    assert mm.Key.from_secret(3).fingerprint in capsys.readouterr().out
    assert read_keyfile(lst)[0] == NamedKey("erin", mm.Key.from_secret(3))
    assert lst.read_text() == f"erin\t{mm.Key.from_secret(3).material.hex()}\n"
