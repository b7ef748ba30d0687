"""embed checks its own result: MarkNotTakenError in the library, one detection in the CLI."""

import importlib

import numpy as np
import pytest
from scipy.spatial import Delaunay

import meshmark_jax as mm
from meshmark_jax.cli import main

KEY = 77
detect_module = importlib.import_module("meshmark_jax.detection.detect")  # mm.detect: the function


@pytest.fixture(scope="module")
def flat_mesh(tmp_path_factory):
    """A noisy planar patch: the mark does not take there (self-check z near 4 < 4.9)."""
    rng = np.random.default_rng(5)
    g = np.stack(np.meshgrid(np.linspace(0, 2, 40), np.linspace(0, 1, 30)), -1).reshape(-1, 2)
    g = g + rng.normal(0, 0.004, g.shape)
    return mm.make_mesh(np.column_stack([g, np.zeros(len(g))]), Delaunay(g).simplices)


def test_embed_raises_when_the_mark_does_not_take(flat_mesh):
    with pytest.raises(mm.MarkNotTakenError, match="did not take") as info:
        mm.embed(flat_mesh, KEY)
    assert isinstance(info.value, mm.MeshmarkError)
    assert "method='optimized'" in str(info.value)
    det = info.value.detection
    unchecked = mm.embed(flat_mesh, KEY, check=False)
    # the self-check tests the frame the mark was made in (search="off"), not the candidates
    plain = mm.detect(unchecked, KEY, search="off", carriers="intervals")
    assert det.z == pytest.approx(plain.z, abs=1e-6) and det.frames_tested == 1
    assert not det.watermarked and det.n_intervals > 0


def test_embed_check_passes_through_a_mark_that_takes(spot, spot_marked):
    np.testing.assert_array_equal(mm.embed(spot, 1234, check=True).vertices, spot_marked.vertices)
    with pytest.raises(TypeError, match="config"):
        mm.embed(spot, 1234, config=object())


def test_embed_reports_progress_per_pass(spot):
    events = []
    mm.embed(spot, 1234, mm.Params(passes=3), progress=events.append, check=False)
    assert [(e.stage, e.done, e.total) for e in events] == [("embed", i, 3) for i in (1, 2, 3)]


def test_cli_refuses_and_detects_once(tmp_path, flat_mesh, spot_path, capsys, monkeypatch):
    calls = []
    real = detect_module.detect

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(detect_module, "detect", counted)
    key = tmp_path / "k.key"
    assert main(["keygen", str(key)]) == 0
    src = tmp_path / "flat.ply"
    mm.save_mesh(flat_mesh, src)
    out = tmp_path / "out.ply"
    assert main(["embed", str(src), str(out), "--key-file", str(key)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did not take" in err[0] and "nothing written" in err[0]
    assert "--method optimized" in err[0]
    assert not out.exists() and len(calls) == 1
    calls.clear()
    assert main(["embed", str(spot_path), str(tmp_path / "m.obj"), "--key-file", str(key)]) == 0
    assert len(calls) == 1  # the self-check is the only detection of the call
