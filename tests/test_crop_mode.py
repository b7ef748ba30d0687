"""The crop mode (``carriers="crop"``, opt-in; issue 22, session 14): the local mark and the
surface mark on the pair's ladder (``carriers/crop_embed.py``), and its detector, the whitened
pair and the local part combined by the weighted Bonferroni rule (``carriers/crop.py``)."""

import math

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.crop import CROP_WEIGHT, detect_crop
from meshmark_jax.carriers.crop_embed import CROP_REACHES, choose_crop
from meshmark_jax.carriers.default import carriers_of_record, embed_report
from meshmark_jax.core.errors import MeshmarkError
from meshmark_jax.metrics.report import distortion_report

from .conftest import shared_mesh_path

KEY = 20
#: a key whose local mark at full reach costs the bundled spot its detection (the self-check;
#: key 22 until session 15's rho per vertex, with which key 22 keeps full reach)
FALLBACK_KEY = 3


@pytest.fixture(scope="module")
def fish():
    """fish.off (24,980 vertices): takes the whitened surface mark and a local mark."""
    return mm.load_mesh(shared_mesh_path("fish.off"))


@pytest.fixture(scope="module")
def marked(fish):
    return embed_report(fish, KEY, carriers="crop")


def test_layout_within_budget(fish, marked):
    """The local mark and the whitened surface mark, no interval mark, within MRMS 0.02 %
    at the first reach of the ladder that fits (fish: the second, reach 3)."""
    assert marked.carriers == ("local-rho", "surface-affine") and marked.smooth_reach is None
    assert marked.reach in CROP_REACHES
    assert marked.mrms_pct <= 0.02
    measured = float(distortion_report(fish, marked.mesh)["mrms_pct"])
    assert measured == pytest.approx(marked.mrms_pct, rel=1e-9)
    if marked.reach != CROP_REACHES[0]:  # the rungs before it did not fit
        loose = choose_crop(fish, KEY, max_mrms_pct=1.0)
        assert loose.reach == math.inf and loose.mrms_pct > 0.02
    assert carriers_of_record({"carriers": list(marked.carriers)}) == "crop"
    assert carriers_of_record({"carriers": ["intervals", "local-rho"]}) == "crop"
    assert carriers_of_record({"carriers": ["local-rho", "smooth", "surface-affine"]}) == (
        "crop-chain"
    )
    assert carriers_of_record({"carriers": ["local", "surface-affine"]}) == "crop-0.5"


def test_combined_exactly_and_not_the_interval_mark(marked):
    """p = min(1, p_pair / w, p_local / (1 - w)); the pair reads the surface mark (its
    interval part finds nothing: the crop mode does not write it), the local part its own."""
    found = detect_crop(marked.mesh, KEY)
    p_pair, p_local = found.pair.p_value, found.local.p_value
    want = min(1.0, p_pair / CROP_WEIGHT, p_local / (1.0 - CROP_WEIGHT))
    assert found.detection.p_value == pytest.approx(want, rel=1e-12, abs=0)
    assert found.detection.watermarked and found.pair.carrier == "surface-affine"
    assert found.local.z > 5.5 and found.local.p_value < 1e-6
    assert found.detection.carriers_tested == found.pair.carriers_tested + 1
    assert found.smooth is None  # the smooth part is crop-chain's (tests/test_crop_smooth.py)
    assert abs(mm.detect(marked.mesh, KEY, carriers="intervals").z) < 4.0
    # staged (``mm.detect``'s): the pair decides alone, the same decision, p no smaller
    staged = detect_crop(marked.mesh, KEY, early=True)
    assert staged.local is None and staged.detection.watermarked
    assert staged.detection.p_value == pytest.approx(p_pair / CROP_WEIGHT, rel=1e-12, abs=0)
    assert staged.detection.p_value >= found.detection.p_value
    assert mm.detect(marked.mesh, KEY, carriers="crop").p_value == staged.detection.p_value


def test_staged_reads_the_local_part_where_the_pair_does_not_decide(marked):
    """A cropped copy: the pair alone does not decide, so the staged test reads the local part
    and gives the full test's result."""
    cropped = attacks.crop(marked.mesh, 0.1, axis=0, side="low")
    staged, full = detect_crop(cropped, KEY, early=True), detect_crop(cropped, KEY)
    assert staged.local is not None
    assert staged.detection.p_value == pytest.approx(full.detection.p_value, rel=1e-9, abs=0)
    assert staged.detection.watermarked == full.detection.watermarked


def test_crop_lost_by_default_found_by_the_local_part(marked):
    """A 10 % crop moves the global frames: the default misses it, the crop mode's local part
    finds it at 1e-6 (fish, key 20: local z about 6)."""
    cropped = attacks.crop(marked.mesh, 0.1, axis=0, side="low")
    assert not mm.detect(cropped, KEY).watermarked
    det = mm.detect(cropped, KEY, carriers="crop")
    assert det.watermarked and det.carrier == "local"
    assert not mm.detect(cropped, KEY + 1, carriers="crop").watermarked


def test_many_keys_agree_with_one(marked):
    """``detect_many(carriers="crop")``: the marked key found, wrong keys not, and each key's
    p as ``detect`` gives it (the local part's sorted path: z within 1e-3)."""
    keys = [KEY, 1001, 1002]
    batch = mm.detect_many(marked.mesh, keys, carriers="crop")
    assert list(batch.watermarked) == [True, False, False]
    for i, k in enumerate(keys):
        one = detect_crop(marked.mesh, k).detection
        assert float(batch.z[i]) == pytest.approx(one.z, abs=1e-3)
        assert str(batch.carrier[i]) == one.carrier


def test_fallback_where_the_surface_mark_does_not_take(spot):
    """The bundled spot (2.9k vertices, surface z about 4.6): the interval mark at full
    strength, then the local mark on the marked mesh's units; detected, by the interval part.
    The interval mark alone is over the budget there (MRMS about 0.06 %), so the budget does
    not lower the local reach; the self-check does (key 3: at full reach the mark reads
    under the level, so reach 3 is kept)."""
    chosen = embed_report(spot, FALLBACK_KEY, carriers="crop")
    assert chosen.carriers == ("intervals", "local-rho") and chosen.surface_z < 10
    assert chosen.reach == 3.0 and chosen.mrms_pct > 0.02
    det = mm.detect(chosen.mesh, FALLBACK_KEY, carriers="crop")
    assert det.watermarked and det.carrier == "intervals"
    # the local mark went in over the interval mark
    alone = mm.embed(spot, FALLBACK_KEY, carriers="intervals")
    assert float(distortion_report(spot, alone)["mrms_pct"]) > 0.02
    assert np.abs(chosen.mesh.vertices - alone.vertices).max() > 0
    local_z = [detect_crop(m, FALLBACK_KEY).local.z for m in (chosen.mesh, alone)]
    assert local_z[0] > local_z[1] + 0.5
    with pytest.raises(MeshmarkError, match="refine"):
        embed_report(spot, KEY, carriers="crop", refine=True)


def test_scan_finish_is_the_crop_detector(marked, tmp_path):
    """``default.scan(carriers="crop")`` reads the file with ``detect_crop_many``."""
    from meshmark_jax.carriers.default import scan

    path = tmp_path / "cropped.ply"
    mm.save_mesh(attacks.crop(marked.mesh, 0.1, axis=0, side="low"), path)
    rows = list(scan([path], [KEY, 1001], carriers="crop"))
    assert [r["error"] for r in rows] == [None, None]
    assert [bool(r["watermarked"]) for r in rows] == [True, False]
    one = mm.detect(mm.load_mesh(path), KEY, carriers="crop")
    assert float(rows[0]["z"]) == pytest.approx(one.z, abs=1e-3)


def test_marks_of_0_5_read_by_their_own_crop_mode(fish):
    """0.5.0's crop mode (one rho for the mesh, ``carriers="crop-0.5"``) is still written and
    read by name, and its record selects it: after a 10 % crop its mark is found by its own
    detector and not by today's, whose units (rho per vertex) are not those it marked."""
    old = embed_report(fish, KEY, carriers="crop-0.5")
    assert old.carriers == ("local", "surface-affine") and old.mrms_pct <= 0.02
    assert carriers_of_record({"carriers": list(old.carriers)}) == "crop-0.5"
    cropped = attacks.crop(old.mesh, 0.1, axis=0, side="low")
    own = mm.detect(cropped, KEY, carriers="crop-0.5")
    assert own.watermarked and own.carrier == "local"
    assert not mm.detect(cropped, KEY, carriers="crop").watermarked
