"""The displacement heatmap: a picture of where the mark moved the mesh."""

import sys

import numpy as np
import pytest
from PIL import Image

import meshmark_jax as mm
from meshmark_jax.cli import main
from meshmark_jax.heatmap import displacement_heatmap


def _reddish(path) -> float:
    """Share of orange-to-red pixels in the two views (the colour bar, on the right, left out)."""
    rgb = np.asarray(Image.open(path).convert("RGB"), np.float64)
    rgb = rgb[:, : int(0.85 * rgb.shape[1])]
    return float(np.mean((rgb[..., 0] > 180) & (rgb[..., 1] < 170) & (rgb[..., 2] < 100)))


def test_heatmap_shows_the_moved_vertices(tmp_path, spot, spot_marked):
    moved = displacement_heatmap(spot, spot_marked, tmp_path / "moved.png")
    still = displacement_heatmap(spot, spot, tmp_path / "still.png")
    assert Image.open(moved).size[0] > 600
    # Strongly moved vertices are drawn red; an unmoved copy has none.
    assert _reddish(moved) > 0.002 and _reddish(still) < 1e-4
    with pytest.raises(mm.OutputExistsError):
        displacement_heatmap(spot, spot_marked, moved)
    with pytest.raises(mm.MeshGeometryError, match="same vertices"):
        displacement_heatmap(spot, mm.Mesh(spot.vertices[:-1], spot.faces[:10]),
                             tmp_path / "x.png")


def test_cli_heatmap_and_missing_extra(tmp_path, spot_path, capsys, monkeypatch):
    png = tmp_path / "where.png"
    out = tmp_path / "m.obj"
    assert main(["embed", str(spot_path), str(out), "--key", "k", "--heatmap", str(png)]) == 0
    assert png.stat().st_size > 10_000 and "heatmap" in capsys.readouterr().out
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if the extra were not installed
    out2 = tmp_path / "m2.obj"
    assert main(["embed", str(spot_path), str(out2), "--key", "k", "--heatmap",
                 str(tmp_path / "w2.png")]) == 2
    err = capsys.readouterr().err
    assert "meshmark-jax[plots]" in err and not out2.exists()  # refused before the work
