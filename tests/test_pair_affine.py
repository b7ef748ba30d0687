"""The pair with the whitened surface mark (``carriers/pair_affine_embed.py``,
``carriers/pair_affine.py``): the variant written by the whitened gap, the parts tested by
the suspect's gap, a stretch kept, the many-key path, the null over wrong keys."""

import numpy as np
import pytest
import trimesh

import meshmark_jax as mm
from meshmark_jax.carriers.pair_affine import (
    GAP_AFFINE_ONLY,
    GAP_PLAIN_ONLY,
    detect_pair_affine,
    detect_pair_affine_many,
)
from meshmark_jax.carriers.pair_affine_embed import choose_pair_affine, surface_variant
from meshmark_jax.core.errors import MeshmarkError

KEY = "pair affine test key"


def stretched(mesh: mm.Mesh, s: float, axis) -> mm.Mesh:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    c = mesh.vertices.mean(axis=0)
    return mm.make_mesh(
        (mesh.vertices - c) @ (np.eye(3) + (s - 1.0) * np.outer(a, a)) + c, mesh.faces
    )


@pytest.fixture(scope="module")
def pair(spot11k):
    return choose_pair_affine(spot11k, KEY)


def test_the_whitened_variant_is_written_where_the_gap_allows(pair):
    """spot11k: whitened gap 0.12 >= 0.1, so the pair carries the whitened surface mark,
    within the pair's MRMS budget; its gap lies in the detector's band, so three parts."""
    assert pair.carriers == ("intervals", "surface-affine")
    assert 0.1 <= pair.gap < GAP_AFFINE_ONLY
    assert pair.mrms_pct <= 0.02 and pair.surface_z > 10.0
    found = detect_pair_affine(pair.mesh, KEY)
    assert found.watermarked and found.carriers_tested == 3
    assert found.carrier == "surface-affine"
    assert found.surface_z == pytest.approx(pair.surface_z, abs=0.5)


def test_a_stretch_keeps_the_pair(pair):
    """Scale 1.10 along an oblique axis: the pair's whitened part reads within 0.5 of its
    unattacked z; the 0.4.0 detector (plain surface part) loses it on the same suspect."""
    z0 = detect_pair_affine(pair.mesh, KEY).z
    suspect = stretched(pair.mesh, 1.10, [1.0, 0.7, -0.4])
    found = detect_pair_affine(suspect, KEY)
    assert found.watermarked and found.carrier == "surface-affine"
    assert found.z == pytest.approx(z0, abs=0.5)
    assert not mm.detect(suspect, KEY, carriers="pair-0.4").watermarked


def test_refused_mesh_gets_the_plain_surface_mark():
    """A bumpy ellipsoid (axes 2, 1.4, 1: the plain frame well determined; whitened, a
    bumpy sphere, gap 0.013): the plain surface mark is written (z 18 alone) and the
    detector tests the intervals and the plain surface part only, as ``mm.detect`` does."""
    sphere = trimesh.creation.icosphere(subdivisions=5)
    v = np.asarray(sphere.vertices)
    theta, phi = np.arccos(v[:, 2]), np.arctan2(v[:, 1], v[:, 0])
    r = 1.0 + 0.08 * np.sin(3 * theta) * np.cos(2 * phi) + 0.05 * np.cos(5 * phi) * np.sin(theta)
    mesh = mm.make_mesh(v * r[:, None] * [2.0, 1.4, 1.0], np.asarray(sphere.faces))
    variant, gap = surface_variant(mesh)
    assert variant == "surface" and gap < GAP_PLAIN_ONLY
    made = choose_pair_affine(mesh, KEY)
    assert made.carriers == ("intervals", "surface")
    found = detect_pair_affine(made.mesh, KEY)
    assert found.watermarked and found.carriers_tested == 2
    assert found.surface_z == pytest.approx(mm.detect(made.mesh, KEY).surface_z, abs=1e-6)


def test_many_keys_match_one_key_and_the_null(pair, spot11k):
    """``detect_pair_affine_many``: entry k is ``detect_pair_affine`` of key k (p to 1e-9);
    400 wrong keys on the marked and on the unmarked mesh: p <= 0.01 at most 12 times each
    (nominal 4 at most: the weighted Bonferroni bound is conservative), none detected."""
    keys = [KEY, 11, 12]
    batch = detect_pair_affine_many(pair.mesh, keys, surface="both")
    for k, key in enumerate(keys):
        one = detect_pair_affine(pair.mesh, key, surface="both")
        assert batch.p_value[k] == pytest.approx(one.p_value, rel=1e-9, abs=1e-300)
        assert batch.carrier[k] == one.carrier and batch.carriers_tested == 3
    assert batch.watermarked.tolist() == [True, False, False]
    wrong = list(range(5000, 5400))
    for suspect in (pair.mesh, spot11k):
        b = detect_pair_affine_many(suspect, wrong)
        assert not b.watermarked.any()
        assert np.sum(b.p_value <= 0.01) <= 12


def test_bad_arguments(pair):
    with pytest.raises(MeshmarkError):
        detect_pair_affine(pair.mesh, KEY, surface="plain")
    with pytest.raises(MeshmarkError):
        detect_pair_affine_many(pair.mesh, [])


def test_the_combination_is_the_weighted_bonferroni_of_the_parts(pair):
    """The pair's p is min(1, k min_k p_k) over the k parts, each part's p that of its own
    detector run alone (intervals: ``mm.detect(carriers="intervals")``; the surface parts:
    ``detect_surface_affine`` and ``detect_surface``, same frame search)."""
    from meshmark_jax.carriers.surface import detect_surface
    from meshmark_jax.carriers.surface_affine import detect_surface_affine

    suspect = stretched(pair.mesh, 1.05, [0.2, 1.0, 0.3])  # every part's p well above 0
    found = detect_pair_affine(suspect, KEY, surface="both")
    parts = [
        mm.detect(suspect, KEY, carriers="intervals").p_value,
        detect_surface_affine(suspect, KEY).p_value,
        detect_surface(suspect, KEY).p_value,
    ]
    assert found.carriers_tested == 3
    assert found.p_value == pytest.approx(min(1.0, 3.0 * min(parts)), rel=1e-6, abs=0.0)


def test_a_stretched_scene_is_read_through_the_shared_candidates(pair, spot11k):
    """The pair beside a larger unmarked model, the scene stretched by 1.10: the whitened
    part's candidates (found once for all parts, each whitened on its own) read the marked
    part, single-key and many-key alike; with the frame search off the scene is not."""
    ico = trimesh.creation.icosphere(4)
    size = float(np.ptp(spot11k.vertices, axis=0).max())
    blob = np.asarray(ico.vertices) * [1.0, 0.8, 0.6] * size + [3.0 * size, 0.0, 0.0]
    scene = mm.make_mesh(
        np.concatenate([pair.mesh.vertices, blob]),
        np.concatenate([pair.mesh.faces, np.asarray(ico.faces) + pair.mesh.n_vertices]),
    )
    suspect = stretched(scene, 1.10, [0.3, 1.0, 0.5])
    found = detect_pair_affine(suspect, KEY)
    assert found.watermarked and found.carrier == "surface-affine"
    assert found.surface_z > 10.0
    many = detect_pair_affine_many(suspect, [KEY, 21])
    assert many.watermarked.tolist() == [True, False]
    assert many.surface_z[0] == pytest.approx(found.surface_z, abs=1e-9)
    assert not detect_pair_affine(suspect, KEY, search="off").watermarked


def test_the_gap_is_read_before_the_whitened_evidence(pair, monkeypatch):
    """Session 13: the parts are chosen from the plain candidate's whitened frame before any
    regression, so a suspect whose gap is under ``GAP_PLAIN_ONLY`` (a bumpy sphere: gap
    0.01) never computes the whitened evidence, and one in the band computes it once a
    candidate; the result is the weighted Bonferroni of the parts run alone either way."""
    from meshmark_jax.carriers import affine_evidence
    from meshmark_jax.carriers.surface import detect_surface

    calls = []
    real = affine_evidence.WhitenedSurface.evidence

    def counted(self, settings):
        calls.append(self.gap)
        return real(self, settings)

    monkeypatch.setattr(affine_evidence.WhitenedSurface, "evidence", counted)
    sphere = trimesh.creation.icosphere(subdivisions=4)
    v = np.asarray(sphere.vertices)
    r = 1.0 + 0.05 * np.sin(3 * np.arccos(v[:, 2])) * np.cos(2 * np.arctan2(v[:, 1], v[:, 0]))
    bumpy = mm.make_mesh(v * r[:, None], np.asarray(sphere.faces))
    found = detect_pair_affine(bumpy, KEY)
    assert calls == [] and found.carriers_tested == 2
    parts = [
        mm.detect(bumpy, KEY, carriers="intervals").p_value,
        detect_surface(bumpy, KEY).p_value,
    ]
    assert found.p_value == pytest.approx(min(1.0, 2.0 * min(parts)), rel=1e-9, abs=0.0)
    many = detect_pair_affine_many(bumpy, [KEY, 3])
    assert calls == [] and many.p_value[0] == pytest.approx(found.p_value, rel=1e-9, abs=0.0)
    found = detect_pair_affine(pair.mesh, KEY)  # spot11k: gap 0.12, one candidate, 3 parts
    assert found.carriers_tested == 3 and len(calls) == 1
    assert GAP_PLAIN_ONLY <= calls[0] < GAP_AFFINE_ONLY
