"""The default mark (``carriers.default``, ``mm.embed`` / ``mm.detect``): the interval mark and
the surface mark where the mesh takes the surface mark (0.5.0: the whitened one where the
mesh's whitened gap allows, ``tests/test_default_affine.py``; 0.4.0's plain one by name,
``carriers="pair-0.4"``), both tested by the default detector, combined exactly."""

import json

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.carriers import default
from meshmark_jax.carriers.pair_embed import PAIR_MAX_MRMS_PCT
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.core.score import p_value_from_z
from meshmark_jax.metrics.report import distortion_report

KEY = 20_2612


@pytest.fixture(scope="module")
def pair(spot11k):
    return default.embed_report(spot11k, KEY)


@pytest.fixture(scope="module")
def remeshed(pair):
    pytest.importorskip("gpytoolbox")
    from meshmark_jax.attacks import remesh_isotropic

    return remesh_isotropic(pair.mesh, 1.0)


def test_the_public_names_are_the_default_pair():
    assert mm.embed is default.embed and mm.detect is default.detect
    assert mm.detect_many is default.detect_many


def test_a_dense_mesh_gets_both_marks_within_the_budget(spot11k, pair):
    assert pair.carriers == ("intervals", "surface-affine") and pair.surface_z >= 10.0
    assert distortion_report(spot11k, pair.mesh)["mrms_pct"] <= PAIR_MAX_MRMS_PCT
    assert np.array_equal(mm.embed(spot11k, KEY).vertices, pair.mesh.vertices)
    alone = mm.embed(spot11k, KEY, carriers="intervals")
    assert not np.allclose(alone.vertices, pair.mesh.vertices)


def test_a_small_mesh_keeps_the_interval_mark_alone_bit_for_bit(spot):
    chosen = default.embed_report(spot, KEY)
    assert chosen.carriers == ("intervals",) and chosen.surface_z < 10.0
    alone = mm.embed(spot, KEY, carriers="intervals")
    assert np.array_equal(chosen.mesh.vertices, alone.vertices)


def test_the_default_detector_finds_the_pair_after_remeshing_and_the_intervals_do_not(remeshed):
    """The point of the pair: re-meshing keeps the surface mark only (spot11k's whitened gap
    0.12 lies in the detector's band: three parts)."""
    found = mm.detect(remeshed, KEY)
    assert found.watermarked and found.carrier == "surface-affine" and found.carriers_tested == 3
    assert found.surface_z > 8.0
    assert not mm.detect(remeshed, KEY, carriers="intervals").watermarked


@pytest.mark.parametrize(("carriers", "parts"), [("auto", 3), ("all", 3), ("pair-0.4", 2)])
def test_the_combined_p_is_k_times_the_winners_and_z_its_one_test_z(spot_marked, carriers, parts):
    """The bundled spot takes the interval mark alone; its whitened gap (0.12) lies in the
    band, so the default tests three parts (p = 3 p_I), 0.4.0's detector two (p = 2 p_I)."""
    both = mm.detect(spot_marked, 1234, carriers=carriers)
    alone = mm.detect(spot_marked, 1234, carriers="intervals")
    assert both.carrier == "intervals" and alone.carriers_tested == 1
    assert both.carriers_tested == parts
    assert both.p_value == pytest.approx(min(1.0, parts * alone.p_value), rel=1e-9, abs=0)
    assert float(p_value_from_z(both.z)) == pytest.approx(both.p_value, rel=1e-6, abs=0)
    assert alone.z - 0.2 < both.z < alone.z  # a factor 2 or 3 in p costs little z
    assert both.ratio == alone.ratio and both.n_intervals == alone.n_intervals


def test_many_keys_give_the_one_key_numbers(pair):
    keys = [KEY, 7, 8, 9]
    batch = mm.detect_many(pair.mesh, keys)
    for k, key in enumerate(keys):
        one = mm.detect(pair.mesh, key)
        assert batch.z[k] == pytest.approx(one.z, abs=1e-6)
        assert batch.surface_z[k] == pytest.approx(one.surface_z, abs=1e-6)
        assert batch.carrier[k] == one.carrier and bool(batch.watermarked[k]) == one.watermarked
    assert batch.watermarked.tolist() == [True, False, False, False]


def test_wrong_keys_stay_below_their_level(pair):
    batch = mm.detect_many(pair.mesh, range(1000, 1300))
    assert np.mean(batch.p_value <= 0.05) <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 300)
    assert not batch.watermarked.any()


def test_bad_choices_are_refused(spot):
    with pytest.raises(MeshmarkError, match="carriers"):
        mm.embed(spot, KEY, carriers="surface")
    with pytest.raises(MeshmarkError, match="carriers"):
        mm.detect(spot, KEY, carriers="pair")
    with pytest.raises(MeshmarkError, match="carriers"):
        mm.detect_many(spot, [KEY], carriers="pair-0.5")


@pytest.mark.parametrize(
    ("record", "expected"),
    [
        (None, "auto"),
        ({"params": {}}, "intervals"),
        ({"carriers": ["intervals"]}, "intervals"),
        ({"carriers": ["intervals", "surface"]}, "pair-0.4"),
        ({"carriers": ["intervals", "surface-affine"]}, "auto"),
        ({"carriers": ["surface-affine", "intervals"]}, "auto"),
    ],
)
def test_a_record_says_which_marks_to_test(record, expected):
    assert default.carriers_of_record(record) == expected


def test_a_record_naming_an_unknown_carrier_is_refused():
    with pytest.raises(MeshmarkError, match="unknown carriers"):
        default.carriers_of_record({"carriers": ["intervals", "holograms"]})


def test_the_command_line_records_the_pair_and_finds_it_after_remeshing(tmp_path, spot11k, capsys):
    from meshmark_jax.attacks import remesh_isotropic
    from meshmark_jax.cli import main

    src, out = tmp_path / "spot11k.ply", tmp_path / "marked.ply"
    mm.save_mesh(spot11k, src)
    key_file = tmp_path / "owner.key"
    assert main(["keygen", str(key_file)]) == 0
    capsys.readouterr()
    assert main(["embed", str(src), str(out), "--key-file", str(key_file), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    record = json.loads((tmp_path / "marked.ply.mark.json").read_text())
    assert report["carriers"] == record["carriers"] == ["intervals", "surface-affine"]
    key = mm.Key.from_file(key_file)
    moved = tmp_path / "remeshed.ply"
    mm.save_mesh(remesh_isotropic(mm.load_mesh(out), 1.0), moved)
    assert main(["detect", str(moved), "--key-file", str(key_file), "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert found["watermarked"] and found["carrier"] == "surface-affine"
    argv = ["detect", str(moved), "--key-file", str(key_file), "--json", "--carriers", "intervals"]
    assert main(argv) == 0
    assert not json.loads(capsys.readouterr().out)["watermarked"]
    assert mm.detect(mm.load_mesh(out), key).watermarked


def test_the_default_scan_finds_the_remeshed_copy_by_its_surface_mark(tmp_path, remeshed):
    mm.save_mesh(remeshed, tmp_path / "copy.ply")
    keys = [mm.Key.from_secret(KEY), mm.Key.from_secret(99)]
    rows = {row["fingerprint"]: row for row in default.scan([tmp_path], keys)}
    owner, other = rows[keys[0].fingerprint], rows[keys[1].fingerprint]
    assert owner["watermarked"] and owner["carrier"] == "surface-affine"
    assert not other["watermarked"]
    found = mm.detect(mm.load_mesh(tmp_path / "copy.ply"), KEY)
    assert owner["z"] == pytest.approx(found.z, abs=1e-6)
    alone = {r["fingerprint"]: r for r in default.scan([tmp_path], keys, carriers="intervals")}
    assert not alone[keys[0].fingerprint]["watermarked"]
    assert alone[keys[0].fingerprint]["carrier"] == "intervals"


def test_a_forced_pair_is_checked_by_the_default_detector(spot):
    """``carriers="pair"`` keeps both marks even where the surface mark is weak (the bundled
    spot reads about 4); its self-check is the combined detector's (three parts: the gap
    0.12 lies in the band), in the frame it was made in."""
    forced = default.embed_report(spot, KEY, carriers="pair", check=False)
    assert forced.carriers == ("intervals", "surface-affine")
    assert not np.array_equal(forced.mesh.vertices, mm.embed(spot, KEY).vertices)
    try:
        det = default.self_check(forced.mesh, KEY, carriers=forced.carriers)
    except mm.MarkNotTakenError as exc:
        det = exc.detection
        assert not det.watermarked
    assert det.carriers_tested == 3 and det.frames_tested == 1
    assert det.p_value == pytest.approx(float(p_value_from_z(det.z)), rel=1e-6, abs=0)
