"""What a new user met (issue 25): forged and stale records, races, interrupts, bad paths.

Each test reproduces one defect of 0.1.0 on the command line and checks the fix: a record
that cannot be authenticated with the key, or that describes another file, never changes a
decision silently; two embeds to one output cannot both succeed; the marked mesh and its
record appear together or not at all; every path is checked before the work.
"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap

import pytest

import meshmark_jax as mm
from meshmark_jax.cli import main
from meshmark_jax.io.record import record_path

SECRET = "owner passphrase for the safety tests"


@pytest.fixture(scope="module")
def marked(tmp_path_factory, spot_path):
    """spot marked with SECRET at the default settings, with its record."""
    out = tmp_path_factory.mktemp("safety") / "m.obj"
    assert main(["embed", str(spot_path), str(out), "--key", SECRET]) == 0
    return out


def _detect_json(capsys, *argv):
    capsys.readouterr()
    rc = main(["detect", *map(str, argv), "--json"])
    out, err = capsys.readouterr()
    return rc, json.loads(out), err


def _errors(capsys):
    """The lines of stderr that are meshmark's messages (progress bars left out)."""
    err = capsys.readouterr().err.replace("\r", "\n")
    return [line[line.index("meshmark:") :] for line in err.splitlines() if "meshmark:" in line]


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


# --- item 3: the record is evidence only when the key authenticates it and the file matches


def test_forged_record_beside_an_unmarked_mesh_is_named_and_ignored(
    tmp_path, spot_path, marked, capsys
):
    plain = tmp_path / "spot.obj"
    shutil.copy(spot_path, plain)
    forged = json.loads(record_path(marked).read_text())
    forged["params"]["alpha"] = 0.99  # the repro: a decision level of 0.99 from a file
    for i in range(3):
        secret = f"somebody's key {i}"
        forged["key_fingerprint"] = mm.Key.from_secret(secret).fingerprint
        record_path(plain).write_text(json.dumps(forged))
        rc, det, err = _detect_json(capsys, plain, "--key", secret)
        assert rc == 0 and det["alpha"] == mm.Params().alpha and det["watermarked"] is False
        assert det["record"]["used"] is False and det["record"]["status"] == "bad-mac"
        assert str(record_path(plain)) in err and "not used" in err
    # named explicitly, a record that fails authentication is refused
    capsys.readouterr()
    assert main(["detect", str(plain), "--key", secret, "--record", str(record_path(plain))]) == 2
    err = _errors(capsys)
    assert len(err) == 1 and str(record_path(plain)) in err[0]


def test_a_genuine_record_of_another_file_is_not_used_unless_named(
    tmp_path, spot_path, marked, capsys
):
    plain = tmp_path / "spot.obj"
    shutil.copy(spot_path, plain)
    shutil.copy(record_path(marked), record_path(plain))
    rc, det, err = _detect_json(capsys, plain, "--key", SECRET)
    rec = det["record"]
    assert rec["status"] == "verified" and rec["output_matches"] is False
    assert rec["used"] is False and "another file" in err and det["watermarked"] is False
    # the owner testing a changed copy with the record of the original names it: used, said so
    rc, det, err = _detect_json(capsys, plain, "--key", SECRET, "--record", record_path(plain))
    assert det["record"]["used"] is True and det["record"]["output_matches"] is False
    assert "another file" in err


def test_stale_record_after_force_no_record(tmp_path, spot_path, capsys):
    out = tmp_path / "o.obj"
    assert main(["embed", str(spot_path), str(out), "--key", "key a"]) == 0
    assert (
        main(
            [
                "embed",
                str(spot_path),
                str(out),
                "--key",
                "key b",
                "--force",
                "--no-record",
                "--preset",
                "paper",
            ]
        )
        == 0
    )
    rc, det, err = _detect_json(capsys, out, "--key", "key b")
    assert det["record"]["status"] == "other-key" and det["record"]["used"] is False
    assert str(record_path(out)) in err
    rc, det, err = _detect_json(capsys, out, "--key", "key a")
    assert det["record"]["status"] == "verified" and det["record"]["output_matches"] is False
    assert det["record"]["used"] is False
    rc, det, err = _detect_json(capsys, out, "--key", "key b", "--preset", "paper")
    assert det["watermarked"] is True


def test_the_decision_level_never_comes_from_the_record(tmp_path, spot_path, capsys):
    out = tmp_path / "a.obj"
    assert main(["embed", str(spot_path), str(out), "--key", SECRET, "--alpha", "1e-3"]) == 0
    assert json.loads(record_path(out).read_text())["params"]["alpha"] == 1e-3
    rc, det, err = _detect_json(capsys, out, "--key", SECRET)
    assert det["record"]["used"] is True and det["alpha"] == mm.Params().alpha
    rc, det, err = _detect_json(capsys, out, "--key", SECRET, "--alpha", "1e-4")
    assert det["alpha"] == 1e-4


def test_an_old_unsigned_record_is_used_only_when_named(tmp_path, spot_path, capsys):
    out = tmp_path / "p.obj"
    assert main(["embed", str(spot_path), str(out), "--key", SECRET, "--preset", "paper"]) == 0
    rec = json.loads(record_path(out).read_text())
    del rec["mac"]
    rec["format_version"] = 1
    record_path(out).write_text(json.dumps(rec))  # as 0.1.0 wrote it
    rc, det, err = _detect_json(capsys, out, "--key", SECRET)
    assert det["record"]["status"] == "unsigned" and det["record"]["used"] is False
    assert "--record" in err
    rc, det, err = _detect_json(capsys, out, "--key", SECRET, "--record", record_path(out))
    assert det["record"]["used"] is True and det["watermarked"] is True and "unsigned" in err


# --- item 4: the no-overwrite check is atomic


def _race(monkeypatch, path, text):
    """Make ``path`` appear (another process's file) once the marked mesh is verified, the
    last moment before publication."""
    from meshmark_jax.io import write

    real = write.verify_written

    def then_the_other_process_writes(*args, **kwargs):
        back = real(*args, **kwargs)
        path.write_text(text)
        return back

    monkeypatch.setattr(write, "verify_written", then_the_other_process_writes)


def test_an_output_that_appears_during_the_work_is_not_replaced(
    tmp_path, spot_path, capsys, monkeypatch
):
    out = tmp_path / "same.obj"
    _race(monkeypatch, out, "the other embed's output")
    assert main(["embed", str(spot_path), str(out), "--key", SECRET]) == 2
    err = _errors(capsys)
    assert len(err) == 1 and str(out) in err[0] and "exists" in err[0]
    assert out.read_text() == "the other embed's output"
    assert _names(tmp_path) == ["same.obj"]  # no record, no temporary file


def test_a_record_that_appears_during_the_work_takes_the_mesh_back(
    tmp_path, spot_path, capsys, monkeypatch
):
    out = tmp_path / "same.obj"
    _race(monkeypatch, record_path(out), "the other embed's record")
    assert main(["embed", str(spot_path), str(out), "--key", SECRET]) == 2
    err = _errors(capsys)
    assert len(err) == 1 and str(record_path(out)) in err[0]
    assert record_path(out).read_text() == "the other embed's record"
    assert _names(tmp_path) == ["same.obj.mark.json"]  # the mesh was taken back


# --- item 5: the mesh and its record are one transaction


def test_ctrl_c_during_the_distortion_step_leaves_nothing(tmp_path, spot_path, monkeypatch):
    import meshmark_jax.metrics.report as metrics

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(metrics, "distortion_report", interrupted)
    assert main(["embed", str(spot_path), str(tmp_path / "p.obj"), "--key", SECRET]) == 130
    assert _names(tmp_path) == []


def test_sigterm_during_the_distortion_step_leaves_nothing(tmp_path, spot_path):
    script = textwrap.dedent(f"""
        import os, signal, time
        import meshmark_jax.metrics.report as metrics
        from meshmark_jax.cli import main

        def terminated(*args, **kwargs):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)

        metrics.distortion_report = terminated
        raise SystemExit(main(["embed", {str(spot_path)!r}, "out/p.obj", "--key", "k"]))
    """)
    (tmp_path / "out").mkdir()
    env = {**os.environ, "MESHMARK_JAX_CACHE": "off"}
    proc = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr
    assert "Traceback" not in proc.stderr
    assert _names(tmp_path / "out") == []


def test_no_room_for_the_record_keeps_no_mesh(tmp_path, spot_path, capsys, monkeypatch):
    from meshmark_jax.io import staging

    real = staging._write_file

    def full_disk(path, data):
        if path.name.endswith(".mark.json"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # no filename, as write()
        return real(path, data)

    monkeypatch.setattr(staging, "_write_file", full_disk)
    out = tmp_path / "out.obj"
    assert main(["embed", str(spot_path), str(out), "--key", SECRET]) == 2
    err = _errors(capsys)
    assert len(err) == 1 and str(record_path(out)) in err[0] and "space" in err[0]
    assert _names(tmp_path) == []


# --- item 6: every path and option is checked before the work


@pytest.mark.parametrize(
    "heatmap", ["out.obj", "in.obj", "out.obj.mark.json", "nodir/h.png", "h.obj", "sub"]
)
def test_bad_heatmap_paths_are_refused_before_the_work(tmp_path, spot_path, capsys, heatmap):
    src = tmp_path / "in.obj"
    shutil.copy(spot_path, src)
    (tmp_path / "sub").mkdir()
    before = src.read_bytes()
    rc = main(
        [
            "embed",
            str(src),
            str(tmp_path / "out.obj"),
            "--key",
            SECRET,
            "--heatmap",
            str(tmp_path / heatmap),
        ]
    )
    assert rc == 2
    err = _errors(capsys)
    assert len(err) == 1 and err[0].startswith("meshmark: error:") and "--heatmap" in err[0]
    assert _names(tmp_path) == ["in.obj", "sub"] and src.read_bytes() == before


def test_heatmap_is_written_with_the_pair(tmp_path, spot_path):
    out = tmp_path / "out.obj"
    assert (
        main(
            [
                "embed",
                str(spot_path),
                str(out),
                "--key",
                SECRET,
                "--heatmap",
                str(tmp_path / "h.png"),
            ]
        )
        == 0
    )
    assert _names(tmp_path) == ["h.png", "out.obj", "out.obj.mark.json"]
    assert (tmp_path / "h.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_record_with_a_bad_setting_is_one_line(tmp_path, marked, capsys):
    rec = json.loads(record_path(marked).read_text())
    del rec["mac"]
    rec["params"]["t_deg"] = "wide"
    bad = tmp_path / "bad.mark.json"
    bad.write_text(json.dumps(rec))
    capsys.readouterr()
    assert main(["detect", str(marked), "--key", SECRET, "--record", str(bad)]) == 2
    err = _errors(capsys)
    assert len(err) == 1 and "t_deg" in err[0] and str(bad) in err[0]


# --- the transaction itself (io.staging.Staging)


def test_staging_publishes_all_or_nothing(tmp_path):
    from meshmark_jax.core.errors import OutputExistsError
    from meshmark_jax.io import write
    from meshmark_jax.io.staging import Staging

    assert write.Staging is Staging  # still importable from io.write

    a, b = tmp_path / "a.obj", tmp_path / "a.obj.mark.json"
    with Staging() as first, Staging() as second:
        first.write_bytes(a, b"first mesh")
        first.write_bytes(b, b"first record")
        second.write_bytes(a, b"second mesh")
        second.write_bytes(b, b"second record")
        first.publish()
        with pytest.raises(OutputExistsError, match="a.obj: exists"):
            second.publish()  # the loser of the race publishes nothing
    assert a.read_bytes() == b"first mesh" and b.read_bytes() == b"first record"
    assert _names(tmp_path) == ["a.obj", "a.obj.mark.json"]  # staging folders gone


def test_staging_takes_back_what_it_published(tmp_path):
    from meshmark_jax.core.errors import OutputExistsError
    from meshmark_jax.io.staging import Staging

    mesh, record = tmp_path / "m.obj", tmp_path / "m.obj.mark.json"
    record.write_bytes(b"someone's record")
    with Staging() as staging:
        staging.write_bytes(mesh, b"mesh")
        staging.write_bytes(record, b"record")
        with pytest.raises(OutputExistsError, match="mark.json: exists"):
            staging.publish()
    assert _names(tmp_path) == ["m.obj.mark.json"] and record.read_bytes() == b"someone's record"
    # forced, a failure restores the file it replaced
    mesh.write_bytes(b"old mesh")
    (tmp_path / "folder").mkdir()
    with Staging() as staging:
        staging.write_bytes(mesh, b"new mesh")
        staging.write_bytes(tmp_path / "folder", b"cannot replace a folder")
        with pytest.raises(mm.core.errors.MeshFormatError, match="folder"):
            staging.publish(force=True)
    assert mesh.read_bytes() == b"old mesh"
    assert _names(tmp_path) == ["folder", "m.obj", "m.obj.mark.json"]


def test_staging_files_follow_the_umask(tmp_path):
    from meshmark_jax.io.staging import Staging

    old = os.umask(0o027)
    try:
        with Staging() as staging:
            staging.write_bytes(tmp_path / "x.obj", b"x")
            staging.publish()
    finally:
        os.umask(old)
    assert (tmp_path / "x.obj").stat().st_mode & 0o777 == 0o640
