"""Schedule versions end to end: a mark of release 0.1.0 (stream v1) stays detectable, by an
explicit ``schedule="v1"`` (``--schedule v1``), and is not found by the v2 default."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.cli import main


@pytest.fixture(scope="module")
def v1_marked(spot):
    return mm.embed(spot, 77, mm.Params(schedule="v1"))


def test_a_v1_mark_is_found_with_v1_and_not_with_the_v2_default(v1_marked, spot):
    found = mm.detect(v1_marked, 77, mm.Params(schedule="v1"))
    blind = mm.detect(v1_marked, 77)  # the default schedule, v2: other intervals
    assert found.watermarked and found.z > 6
    assert not blind.watermarked and abs(blind.z) < 4
    v2_marked = mm.embed(spot, 77)
    assert mm.detect(v2_marked, 77).watermarked
    assert not mm.detect(v2_marked, 77, mm.Params(schedule="v1")).watermarked


def test_many_keys_use_the_version_of_their_params(v1_marked):
    keys = [mm.Key.from_secret(k) for k in (5, 77, 9)]
    many = mm.detect_many(v1_marked, keys, mm.Params(schedule="v1"))
    one = mm.detect(v1_marked, 77, mm.Params(schedule="v1"))
    np.testing.assert_allclose(many.z[1], one.z, atol=1e-3)
    assert many.watermarked.tolist() == [False, True, False]
    assert not mm.detect_many(v1_marked, keys).watermarked.any()


def test_cli_schedule_flag(tmp_path, spot_path, capsys):
    out = tmp_path / "old.obj"
    assert (
        main(
            ["embed", str(spot_path), str(out), "--key", "pass", "--schedule", "v1", "--no-record"]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["detect", str(out), "--key", "pass", "--json", "--exit-code"]) == 1
    assert main(["detect", str(out), "--key", "pass", "--schedule", "v1", "--exit-code"]) == 0
    assert "WATERMARKED" in capsys.readouterr().out
