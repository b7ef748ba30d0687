"""``meshmark embed --refine``: an adaptive mesh (dilo) is refined, written as a new file that
carries both marks, and the input is left as it was; options that need the input's vertices
are refused before any work."""

import hashlib
import json

import pytest

import meshmark_jax as mm
from meshmark_jax.cli import main

from .conftest import shared_mesh_path


@pytest.fixture(scope="module")
def keyfile(tmp_path_factory):
    """A fixed key (not ``keygen``'s random one): dilo's whitened surface mark alone reads z
    8.0-10.7 over keys, so whether ``--refine`` refines depends on the key (key 1: 8.0 with
    the solid's fourth-moment axes, refined; session 13)."""
    path = tmp_path_factory.mktemp("key") / "owner.key"
    mm.Key.from_secret(1).save(path)
    return path


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_refine_writes_a_refined_pair(tmp_path, keyfile, capsys):
    src = shared_mesh_path("dilo.off")
    before = _sha(src)
    out = tmp_path / "dilo-marked.off"  # the input's format: not through its rows
    capsys.readouterr()
    assert (
        main(["embed", str(src), str(out), "--key-file", str(keyfile), "--refine", "--json"]) == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["carriers"] == ["intervals", "surface-affine"]
    assert report["vertices"] == 27_174 and 1.1 < report["refined_vertices"] / 27_174 < 1.2
    assert report["distortion_snr_db"] is None  # no vertex correspondence after refinement
    assert report["distortion_mrms_pct"] < 0.02
    written = mm.load_mesh(out)
    assert written.n_vertices == report["refined_vertices"]
    assert _sha(src) == before
    assert main(["detect", str(out), "--key-file", str(keyfile), "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert found["watermarked"] and found["carrier"] == "surface-affine" and found["z"] > 12.0


@pytest.mark.parametrize(
    "extra, message",
    [(["--heatmap", "h.png"], "--heatmap"), (["--carriers", "intervals"], "refine")],
)
def test_refine_refuses_what_needs_the_input_vertices(tmp_path, keyfile, capsys, extra, message):
    out = tmp_path / "out.ply"
    extra = [str(tmp_path / e) if e.endswith(".png") else e for e in extra]
    args = ["embed", str(shared_mesh_path("dilo.off")), str(out), "--key-file", str(keyfile)]
    assert main([*args, "--refine", *extra]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
