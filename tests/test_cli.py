"""The meshmark command: embed/detect round trip, JSON, demo, one-line errors."""

import json

import pytest

from meshmark_jax.cli import main


@pytest.fixture()
def keyfile(tmp_path):
    path = tmp_path / "owner.key"
    assert main(["keygen", str(path)]) == 0
    return path


def test_embed_then_detect_with_key_file(tmp_path, spot_path, keyfile, capsys):
    out = tmp_path / "marked.obj"
    assert main(["embed", str(spot_path), str(out), "--key-file", str(keyfile)]) == 0
    capsys.readouterr()
    assert main(["detect", str(out), "--key-file", str(keyfile), "--json"]) == 0
    det = json.loads(capsys.readouterr().out)
    assert det["watermarked"] is True and det["p_value"] < 1e-6
    assert main(["detect", str(spot_path), "--key-file", str(keyfile), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["watermarked"] is False
    # --exit-code turns "not detected" into status 1
    assert main(["detect", str(spot_path), "--key-file", str(keyfile), "--exit-code"]) == 1


def test_obj_keeps_uv_normal_and_face_rows(tmp_path, spot_path, keyfile):
    out = tmp_path / "marked.obj"
    assert main(["embed", str(spot_path), str(out), "--key-file", str(keyfile)]) == 0
    src = spot_path.read_text().splitlines()
    dst = out.read_text().splitlines()
    assert len(src) == len(dst)
    changed = [(a, b) for a, b in zip(src, dst, strict=True) if a != b]
    assert changed and all(a.startswith("v ") and b.startswith("v ") for a, b in changed)
    for prefix in ("vt ", "vn ", "f "):
        assert [x for x in src if x.startswith(prefix)] == [x for x in dst if x.startswith(prefix)]


def test_refuses_to_overwrite(tmp_path, spot_path, keyfile, capsys):
    out = tmp_path / "marked.obj"
    out.write_text("precious")
    assert main(["embed", str(spot_path), str(out), "--key-file", str(keyfile)]) == 2
    assert out.read_text() == "precious"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists" in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"\x00\x01garbage\xff" * 10,
        b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\n",
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, keyfile, capsys, content):
    bad = tmp_path / "bad.obj"
    bad.write_bytes(content)
    out = tmp_path / "out.obj"
    assert main(["embed", str(bad), str(out), "--key-file", str(keyfile)]) == 2
    assert not out.exists()
    assert {p.name for p in tmp_path.iterdir()} == {"bad.obj", "owner.key"}  # no temp files
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("meshmark: error:")


def test_missing_file_and_missing_env(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("MESHMARK_TEST_SECRET", raising=False)
    assert main(["detect", str(tmp_path / "nope.obj"), "--key", "k"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["detect", str(tmp_path / "nope.obj"), "--key-env", "MESHMARK_TEST_SECRET"]) == 2
    assert "MESHMARK_TEST_SECRET" in capsys.readouterr().err


def test_key_file_given_as_passphrase_is_refused(tmp_path, spot_path, keyfile, capsys):
    # `--key owner.key` would otherwise mark with the text "owner.key" as the passphrase
    out = tmp_path / "m.obj"
    assert main(["embed", str(spot_path), str(out), "--key", str(keyfile)]) == 2
    err = capsys.readouterr().err
    assert "--key-file" in err and str(keyfile) not in err
    assert not out.exists()
    assert main(["detect", str(spot_path), "--key", str(keyfile)]) == 2


def test_secret_never_printed(tmp_path, spot_path, capsys, monkeypatch):
    secret = "zebra-quartz-1729-passphrase"
    monkeypatch.setenv("MESHMARK_TEST_SECRET", secret)
    out = tmp_path / "m.obj"
    assert (
        main(["embed", str(spot_path), str(out), "--key-env", "MESHMARK_TEST_SECRET", "--json"])
        == 0
    )
    assert main(["detect", str(out), "--key", secret, "--json"]) == 0
    text = capsys.readouterr()
    assert secret not in text.out and secret not in text.err


def test_demo_runs_and_reports(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    attacked = next(line for line in out.splitlines() if line.startswith("attacked, right key"))
    assert attacked.endswith("WATERMARKED")  # the headline attack is detected
    assert "0 of 100 called watermarked" in out


def test_embed_report_is_exact_below_the_size_and_first_order_beyond(
    tmp_path, spot_path, capsys, monkeypatch
):
    """``meshmark embed`` prints Metro's exact MRMS for a mesh under EMBED_REPORT_EXACT
    vertices and says it printed the first-order estimate for one over it."""
    from meshmark_jax.cli import embed as cli_embed

    assert main(["embed", str(spot_path), str(tmp_path / "a.obj"), "--key", "k1"]) == 0
    exact = capsys.readouterr().out
    assert "MRMS = " in exact and "estimate" not in exact
    monkeypatch.setattr(cli_embed, "EMBED_REPORT_EXACT", 1000)  # spot has 2,930 vertices
    assert main(["embed", str(spot_path), str(tmp_path / "b.obj"), "--key", "k1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["distortion_method"] == "first-order"
    assert result["distortion_hausdorff"] == result["distortion_max_displacement"]


def test_crop_chain_embed_names_its_marks_and_its_record_selects_it(
    tmp_path, spot_path, keyfile, capsys
):
    """``--carriers crop-chain`` on the bundled spot: the interval mark (the surface mark does
    not take), the local mark and the smooth mark are written, the summary names all three, and
    ``detect`` with the record beside the file reads it with that mode's detector."""
    out = tmp_path / "crop.ply"
    argv = ["embed", str(spot_path), str(out), "--key-file", str(keyfile)]
    argv += ["--carriers", "crop-chain"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "the local mark" in printed and "the smooth mark" in printed
    assert "the interval mark" in printed
    record = json.loads((tmp_path / "crop.ply.mark.json").read_text())
    assert record["carriers"] == ["intervals", "local-rho", "smooth"]
    assert main(["detect", str(out), "--key-file", str(keyfile), "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert found["watermarked"] and found["carriers_tested"] >= 3
    assert main(["detect", str(out), "--key-file", str(keyfile)]) == 0
    tested = next(ln for ln in capsys.readouterr().out.splitlines() if "marks tested" in ln)
    assert "the local mark, the smooth mark" in tested  # this mode's parts, named


def test_detect_hints_the_crop_mode_where_nothing_is_found(tmp_path, spot_path, keyfile, capsys):
    """Outside a crop mode, a suspect where nothing is found gets a hint for a cropped copy of
    a crop-mode mark (``--carriers crop``, ``--record``); in a crop mode it does not."""
    argv = ["detect", str(spot_path), "--key-file", str(keyfile)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "not detected" in printed and "--carriers crop" in printed and "--record" in printed
    assert main([*argv, "--carriers", "crop"]) == 0
    printed = capsys.readouterr().out
    assert "not detected" in printed and "if the mesh was cropped" not in printed


def test_embed_output_as_o_flag(tmp_path, spot_path, keyfile, capsys):
    """``embed IN -o OUT`` writes OUT as ``embed IN OUT`` does; an output given twice or not at
    all is a usage error (status 2) that writes nothing."""
    out = tmp_path / "o.obj"
    assert main(["embed", str(spot_path), "-o", str(out), "--key-file", str(keyfile)]) == 0
    assert out.exists() and (tmp_path / "o.obj.mark.json").exists()
    assert main(["detect", str(out), "--key-file", str(keyfile), "--exit-code"]) == 0
    capsys.readouterr()
    other = tmp_path / "p.obj"
    for argv in (["-o", str(other), str(tmp_path / "q.obj")], []):
        with pytest.raises(SystemExit) as exc:
            main(["embed", str(spot_path), *argv, "--key-file", str(keyfile)])
        assert exc.value.code == 2
        assert "output" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".obj") == ["o.obj"]
