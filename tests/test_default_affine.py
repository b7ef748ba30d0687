"""The default of 0.5.0 is the whitened pair (``carriers.default`` -> ``pair_affine_embed.
choose_pair_affine`` / ``pair_affine.detect_pair_affine``): the whitened surface mark written
where the mesh's whitened gap allows and read after a stretch that 0.4.0's pair loses;
0.4.0's pair written and read by name (``carriers="pair-0.4"``); ``carriers="all"`` reads
either kind."""

import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax.carriers import default
from meshmark_jax.carriers.combined import detect_either
from meshmark_jax.carriers.pair_affine import detect_pair_affine
from meshmark_jax.carriers.pair_embed import choose_pair

KEY = "whitened default test key"
#: 1.05 along an oblique axis, then a rotation (issue 21's chain without the simplification
#: and the noise, which tests/test_pair_affine.py and the study cover).
AXIS = np.array([1.0, 0.7, -0.4]) / np.linalg.norm([1.0, 0.7, -0.4])


def stretched_and_turned(mesh: mm.Mesh, s: float = 1.05) -> mm.Mesh:
    from scipy.spatial.transform import Rotation

    c = mesh.vertices.mean(axis=0)
    stretch = np.eye(3) + (s - 1.0) * np.outer(AXIS, AXIS)
    turn = Rotation.from_euler("xyz", [30.0, -20.0, 50.0], degrees=True).as_matrix()
    return mm.make_mesh((mesh.vertices - c) @ stretch @ turn.T, mesh.faces)


@pytest.fixture(scope="module")
def whitened(spot11k):
    return default.embed_report(spot11k, KEY)


@pytest.fixture(scope="module")
def old_pair(spot11k):
    return default.embed_report(spot11k, KEY, carriers="pair-0.4")


def test_the_default_writes_the_whitened_mark_and_reads_a_stretch_that_0_4_loses(
    spot11k, whitened, old_pair
):
    """spot11k (whitened gap 0.12 >= 0.1): ``mm.embed`` writes the whitened surface mark
    (the whitened pair's own embedding, bit for bit); scale 1.05 along an oblique axis then a
    rotation: ``mm.detect`` reads it by the whitened part within 1 of its unattacked z,
    while 0.4.0's detector reads neither that copy nor 0.4.0's own pair so attacked."""
    from meshmark_jax.carriers.pair_affine_embed import choose_pair_affine

    assert whitened.carriers == ("intervals", "surface-affine") and whitened.gap >= 0.1
    assert whitened.mrms_pct <= 0.02 and whitened.surface_z >= 10.0 and not whitened.refined
    assert np.array_equal(whitened.mesh.vertices, choose_pair_affine(spot11k, KEY).mesh.vertices)
    assert np.array_equal(mm.embed(spot11k, KEY).vertices, whitened.mesh.vertices)
    z0 = mm.detect(whitened.mesh, KEY).z
    found = mm.detect(stretched_and_turned(whitened.mesh), KEY)
    assert found.watermarked and found.carrier == "surface-affine"
    assert found.z == pytest.approx(z0, abs=1.0)
    assert not mm.detect(stretched_and_turned(whitened.mesh), KEY, carriers="pair-0.4").watermarked
    assert not mm.detect(stretched_and_turned(old_pair.mesh), KEY, carriers="pair-0.4").watermarked


def test_pair_0_4_writes_and_reads_the_0_4_mark(spot11k, old_pair):
    """``carriers="pair-0.4"``: ``pair_embed.choose_pair``'s mark, bit for bit; read by
    0.4.0's detector (``detect_either``'s p, two parts), by a record naming it, and by its
    self-check; the record of the whitened mark selects the default detector."""
    assert old_pair.carriers == ("intervals", "surface") and old_pair.surface_z >= 10.0
    assert np.array_equal(old_pair.mesh.vertices, choose_pair(spot11k, KEY).mesh.vertices)
    found = mm.detect(old_pair.mesh, KEY, carriers="pair-0.4")
    either = detect_either(old_pair.mesh, KEY)
    assert found.watermarked and found.carriers_tested == 2
    assert found.p_value == pytest.approx(either.p_value, rel=1e-9, abs=0)
    assert found.surface_z == pytest.approx(either.surface.z, abs=1e-9)
    assert default.carriers_of_record({"carriers": list(old_pair.carriers)}) == "pair-0.4"
    checked = default.self_check(old_pair.mesh, KEY, carriers=old_pair.carriers)
    assert checked.watermarked and checked.carriers_tested == 2 and checked.frames_tested == 1


def test_all_finds_both_kinds(whitened, old_pair):
    """``carriers="all"`` tests the intervals and both surface parts: it reads the stretched
    whitened mark by its whitened part and 0.4.0's mark, re-meshed (its interval part gone),
    by its plain part; its p is ``detect_pair_affine(surface="both")``'s."""
    pytest.importorskip("gpytoolbox")
    from meshmark_jax.attacks import remesh_isotropic

    stretched = stretched_and_turned(whitened.mesh)
    a = mm.detect(stretched, KEY, carriers="all")
    assert a.watermarked and a.carrier == "surface-affine" and a.carriers_tested == 3
    both = detect_pair_affine(stretched, KEY, surface="both")
    assert a.p_value == pytest.approx(both.p_value, rel=1e-9, abs=0)
    remeshed = remesh_isotropic(old_pair.mesh, 1.0)
    b = mm.detect(remeshed, KEY, carriers="all")
    assert b.watermarked and b.carrier == "surface" and b.carriers_tested == 3
    assert not mm.detect(remeshed, KEY, carriers="intervals").watermarked


def test_all_tests_three_parts_where_auto_tests_two():
    """A bumpy ellipsoid (whitened gap 0.013 < 0.07): the default embeds the plain surface
    mark (the whitening refuses it) and tests two parts; ``"all"`` tests three, at a
    p-value at most 3/2 of the default's."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=5)
    v = np.asarray(sphere.vertices)
    theta, phi = np.arccos(v[:, 2]), np.arctan2(v[:, 1], v[:, 0])
    r = 1.0 + 0.08 * np.sin(3 * theta) * np.cos(2 * phi) + 0.05 * np.cos(5 * phi) * np.sin(theta)
    mesh = mm.make_mesh(v * r[:, None] * [2.0, 1.4, 1.0], np.asarray(sphere.faces))
    made = default.embed_report(mesh, KEY)
    assert made.carriers == ("intervals", "surface")
    auto = mm.detect(made.mesh, KEY)
    every = mm.detect(made.mesh, KEY, carriers="all")
    assert auto.watermarked and every.watermarked
    assert (auto.carriers_tested, every.carriers_tested) == (2, 3)
    assert auto.p_value <= every.p_value <= 1.5 * auto.p_value * (1 + 1e-9)


def test_many_keys_and_the_scan_follow_the_default(tmp_path, whitened):
    """``detect_many`` and ``scan`` (its ``PairAffinePart``): the stretched whitened copy
    found for the owner's key only, with ``detect``'s z; ``"pair-0.4"`` misses it."""
    stretched = stretched_and_turned(whitened.mesh)
    one = mm.detect(stretched, KEY)
    batch = mm.detect_many(stretched, [KEY, 5, 6])
    assert batch.watermarked.tolist() == [True, False, False]
    assert batch.z[0] == pytest.approx(one.z, abs=1e-6) and batch.carrier[0] == "surface-affine"
    mm.save_mesh(stretched, tmp_path / "copy.ply")
    keys = [mm.Key.from_secret(KEY), mm.Key.from_secret(5)]
    rows = {r["fingerprint"]: r for r in default.scan([tmp_path], keys)}
    owner = rows[keys[0].fingerprint]
    assert owner["error"] is None and owner["watermarked"]
    assert owner["carrier"] == "surface-affine" and not rows[keys[1].fingerprint]["watermarked"]
    read = mm.detect(mm.load_mesh(tmp_path / "copy.ply"), KEY)
    assert owner["z"] == pytest.approx(read.z, abs=1e-6)
    old = {r["fingerprint"]: r for r in default.scan([tmp_path], keys, carriers="pair-0.4")}
    assert not old[keys[0].fingerprint]["watermarked"]


def test_search_off_tests_the_plain_frame_alone(spot):
    """``search="off"`` (the self-check, ``--search off``): one frame, so the mark beside an
    added triangle, found by the robust search in the largest component's frame, is not
    found; on the clean mark (one candidate) it gives ``detect_pair_affine``'s p."""
    from meshmark_jax import attacks

    key = mm.Key.from_secret(KEY)
    marked = mm.embed(spot, key)
    suspect = attacks.add_triangles(marked, 1, 0.3, seed=3)
    found, off = mm.detect(suspect, key), mm.detect(suspect, key, search="off")
    assert found.watermarked and found.frames_tested == 2
    assert not off.watermarked and off.frames_tested == 1 and off.frame == "plain"
    clean, direct = mm.detect(marked, key, search="off"), detect_pair_affine(marked, key)
    assert direct.frames_tested == 1 and clean.carriers_tested == direct.carriers_tested
    assert clean.p_value == pytest.approx(direct.p_value, rel=1e-9, abs=0)
    assert clean.watermarked and clean.carrier == direct.carrier
