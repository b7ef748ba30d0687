"""The mark record: embed writes it, detect reads it (settings, mismatch, provenance)."""

import hashlib
import json

import pytest

import meshmark_jax as mm
from meshmark_jax.cli import main
from meshmark_jax.io.record import check_record, params_from_dict, params_to_dict, sign_record

SECRET = "correct horse battery staple"


def sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def paper_marked(tmp_path_factory, spot_path):
    folder = tmp_path_factory.mktemp("rec")
    out = folder / "marked.obj"
    assert (
        main(["embed", str(spot_path), str(out), "--key", SECRET, "--preset", "paper", "--json"])
        == 0
    )
    return out


def test_embed_writes_the_record(paper_marked, spot_path, capsys):
    rec_path = paper_marked.with_name("marked.obj.mark.json")
    text = rec_path.read_text()
    assert SECRET not in text
    rec = json.loads(text)
    assert params_from_dict(rec["params"]) == mm.Params.paper()
    assert rec["key_fingerprint"] == mm.Key.from_secret(SECRET).fingerprint
    assert rec["input"]["sha256"] == sha(spot_path)
    assert rec["output"]["sha256"] == sha(paper_marked)
    assert rec["method"] == "rule" and rec["meshmark_version"] == mm.__version__
    assert rec["created_utc"].endswith("+00:00")
    # the paper's preset is the paper's interval mark alone, and the record says so
    assert rec["carriers"] == ["intervals"]
    suspect = mm.load_mesh(paper_marked)
    det = mm.detect(suspect, SECRET, mm.Params.paper(), carriers="intervals")
    assert rec["self_check"]["z"] == pytest.approx(det.z, abs=1e-9)
    assert isinstance(rec["distortion"]["n_samples"], int)
    assert "mrms" not in rec["distortion"] and "mrms_pct" in rec["distortion"]


def test_detect_uses_the_record_beside_the_file(paper_marked, capsys):
    capsys.readouterr()
    # Without the record the defaults would be used: the paper-preset mark reads low there.
    assert main(["detect", str(paper_marked), "--key", SECRET, "--no-record", "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert main(["detect", str(paper_marked), "--key", SECRET, "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert found["watermarked"] and found["z"] > plain["z"] + 2
    assert found["record"]["settings_mismatch"] == [] and found["record"]["key_matches"]


def test_settings_mismatch_is_reported(paper_marked, capsys):
    capsys.readouterr()
    assert main(["detect", str(paper_marked), "--key", SECRET, "--preset", "default"]) == 0
    out, err = capsys.readouterr()
    assert "settings differ from the record" in err and "t_deg" in err
    assert "with the recorded settings" in err and "WATERMARKED" in err
    assert main(["detect", str(paper_marked), "--key", "another key", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["record"]["key_matches"] is False and "is of key" in err


def test_record_opt_out_and_no_overwrite(tmp_path, spot_path, capsys):
    out = tmp_path / "m.obj"
    assert main(["embed", str(spot_path), str(out), "--key", SECRET, "--no-record"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.obj"]
    out.unlink()
    (tmp_path / "m.obj.mark.json").write_text("mine")
    assert main(["embed", str(spot_path), str(out), "--key", SECRET]) == 2
    assert "record exists" in capsys.readouterr().err and not out.exists()
    assert (tmp_path / "m.obj.mark.json").read_text() == "mine"
    assert (
        main(
            [
                "detect",
                str(spot_path),
                "--key",
                SECRET,
                "--record",
                str(tmp_path / "m.obj.mark.json"),
            ]
        )
        == 2
    )
    assert "not a meshmark record" in capsys.readouterr().err


def test_params_round_trip_with_infinite_reach():
    params = mm.Params(reach=float("inf"), t_deg=1.1)
    text = json.dumps(params_to_dict(params), allow_nan=False)  # strict JSON
    assert params_from_dict(json.loads(text)) == params


def _signed(secret=SECRET):
    rec = {
        "format": "meshmark-record",
        "format_version": 2,
        "key_fingerprint": mm.Key.from_secret(secret).fingerprint,
        "params": params_to_dict(mm.Params()),
        "output": {"path": "x.obj", "sha256": "0" * 64},
        "self_check": {"z": 7.25},
    }
    return sign_record(rec, mm.Key.from_secret(secret))


def test_the_record_mac_authenticates_every_field():
    key = mm.Key.from_secret(SECRET)
    rec = _signed()
    assert len(rec["mac"]) == 64 and SECRET not in json.dumps(rec)
    assert check_record(rec, key).status == "verified"
    # the canonical form ignores key order and whitespace: a pretty-printed copy verifies
    again = json.loads(json.dumps(dict(reversed(list(rec.items()))), indent=4))
    assert check_record(again, key).status == "verified"
    for edit in (
        ("params", "alpha", 0.99),
        ("self_check", "z", 9.0),
        ("output", "sha256", "1" * 64),
    ):
        forged = json.loads(json.dumps(rec))
        forged[edit[0]][edit[1]] = edit[2]
        assert check_record(forged, key).status == "bad-mac"
    other = mm.Key.from_secret("another key")
    assert check_record(rec, other).status == "other-key"
    rec["key_fingerprint"] = other.fingerprint  # claimed for the other key: still no MAC match
    assert check_record(rec, other).status == "bad-mac"
    unsigned = {k: v for k, v in _signed().items() if k != "mac"}
    assert check_record(unsigned, key).status == "unsigned"


def test_the_record_output_hash_is_checked_against_the_file(tmp_path):
    key = mm.Key.from_secret(SECRET)
    suspect = tmp_path / "s.obj"
    suspect.write_bytes(b"v 0 0 0\n")
    rec = _signed()
    assert check_record(rec, key, suspect).output_matches is False
    rec = {k: v for k, v in rec.items() if k != "mac"}
    rec["output"]["sha256"] = sha(suspect)
    assert check_record(sign_record(rec, key), key, suspect).output_matches is True


@pytest.mark.parametrize(
    "field, value",
    [
        ("t_deg", "wide"),
        ("t_deg", -1.0),
        ("passes", 2.5),
        ("moments", 3),
        ("b", None),
        ("alpha", True),
    ],
)
def test_bad_settings_in_a_record_are_a_format_error(field, value):
    values = params_to_dict(mm.Params())
    values[field] = value
    with pytest.raises(mm.core.errors.MeshFormatError, match=field):
        params_from_dict(values)


def test_a_record_without_schedule_means_the_old_schedule():
    import dataclasses

    if "schedule" not in {f.name for f in dataclasses.fields(mm.Params)}:
        pytest.skip("Params has no schedule field yet")
    values = params_to_dict(mm.Params())
    assert params_from_dict(values).schedule == mm.Params().schedule
    del values["schedule"]
    assert params_from_dict(values).schedule == "v1"
