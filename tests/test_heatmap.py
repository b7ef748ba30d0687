"""The displacement heatmap: a picture of where the mark moved the mesh."""

import sys

import numpy as np
import pytest
from PIL import Image

import meshmark_jax as mm
from meshmark_jax.cli import main
from meshmark_jax.metrics.heatmap import displacement_heatmap


def _reddish(path) -> float:
    """Share of orange-to-dark-red pixels in the two views (the colour bar, on the right, left
    out): red well above blue and green well below the cream of unmoved faces."""
    rgb = np.asarray(Image.open(path).convert("RGB"), np.float64)
    rgb = rgb[:, : int(0.85 * rgb.shape[1])]
    return float(np.mean((rgb[..., 0] - rgb[..., 2] > 80) & (rgb[..., 1] < 170)))


def test_heatmap_shows_the_moved_vertices(tmp_path, spot, spot_marked):
    # A displacement known exactly (no XLA rounding): a quarter of the vertices, those of
    # largest x, moved by 1 % of the diagonal; the rest stay.
    verts = spot.vertices.copy()
    part = verts[:, 0] > np.quantile(verts[:, 0], 0.75)
    verts[part, 1] += 0.01 * np.linalg.norm(np.ptp(verts, axis=0))
    patch = displacement_heatmap(spot, mm.Mesh(verts, spot.faces), tmp_path / "patch.png")
    still = displacement_heatmap(spot, spot, tmp_path / "still.png")
    marked = displacement_heatmap(spot, spot_marked, tmp_path / "moved.png")
    assert Image.open(patch).size[0] > 600
    # The moved quarter is drawn red (measured 0.011 of the picture), and an unmoved copy has
    # no red. The mark's strongest displacements are red too (measured 0.0028-0.0036 of the
    # picture on spot, under both schedules; the bound leaves room for other renderers).
    assert _reddish(patch) > 0.005 and _reddish(still) < 1e-4
    assert _reddish(marked) > 0.001
    with pytest.raises(mm.OutputExistsError):
        displacement_heatmap(spot, spot_marked, marked)
    with pytest.raises(mm.MeshGeometryError, match="same vertices"):
        displacement_heatmap(spot, mm.Mesh(spot.vertices[:-1], spot.faces[:10]), tmp_path / "x.png")


def test_cli_heatmap_and_missing_extra(tmp_path, spot_path, capsys, monkeypatch):
    png = tmp_path / "where.png"
    out = tmp_path / "m.obj"
    assert main(["embed", str(spot_path), str(out), "--key", "k", "--heatmap", str(png)]) == 0
    assert png.stat().st_size > 10_000 and "heatmap" in capsys.readouterr().out
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if the extra were not installed
    out2 = tmp_path / "m2.obj"
    assert (
        main(
            [
                "embed",
                str(spot_path),
                str(out2),
                "--key",
                "k",
                "--heatmap",
                str(tmp_path / "w2.png"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "meshmark-jax[plots]" in err and not out2.exists()  # refused before the work
