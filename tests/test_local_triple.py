"""Session 13 of the local carrier: the triple of marks on one MRMS ladder
(``carriers/triple_embed.py``), its weighted-Bonferroni detector (``carriers/triple.py``) and
the interleaved units (``carriers/local_interleave.py``, ``LocalUnits.interleave``)."""

import math

import numpy as np
import pytest

from meshmark_jax import attacks
from meshmark_jax.carriers.local_interleave import interleave_bins, interleaved
from meshmark_jax.carriers.local_units import LocalUnits, descriptor_radius, local_coordinates
from meshmark_jax.carriers.triple import (
    LOCAL_PAIR_PARTS,
    TRIPLE_PARTS,
    detect_triple,
    detect_triple_many,
    triple_weights,
)
from meshmark_jax.carriers.triple_embed import TRIPLE_LADDER, choose_triple
from meshmark_jax.core.errors import MeshmarkError

KEY = 77
#: session 10's crop mode, as the triple's default
LOCAL = LocalUnits(depth=8.0)


@pytest.fixture(scope="module")
def triple(spot11k):
    """spot midpoint-subdivided (11.7k vertices, takes the surface mark), the triple's mark."""
    return choose_triple(spot11k, KEY, LOCAL)


def test_weights_checked():
    assert triple_weights(TRIPLE_PARTS) == pytest.approx((1 / 3,) * 3)
    assert triple_weights(LOCAL_PAIR_PARTS) == (0.5, 0.5)
    with pytest.raises(MeshmarkError, match="summing to 1"):
        triple_weights(TRIPLE_PARTS, (0.5, 0.5, 0.5))
    with pytest.raises(MeshmarkError, match="parts"):
        triple_weights(("surface", "local"))


def test_ladder_stops_at_first_fit(spot11k, triple):
    """The first rung that fits is kept, and the result is within the budget."""
    assert triple.fits and triple.mrms_pct <= 0.02
    assert (triple.reach_intervals, triple.reach_local) == TRIPLE_LADDER[triple.rung]
    loose = choose_triple(spot11k, KEY, LOCAL, max_mrms_pct=1.0)
    assert loose.rung == 0 and loose.mrms_pct >= triple.mrms_pct - 1e-6
    if triple.rung > 0:  # the rungs before did not fit
        assert loose.mrms_pct > 0.02


def test_triple_detected_and_combined_exactly(spot11k, triple):
    """Marked: p = min(1, 3 min_k p_k), the local and surface parts over z 4 on the plain mesh
    (the interval part, at the ladder's reach 1.5 here, reads about 2); unmarked: no."""
    found = detect_triple(triple.mesh, KEY, local=LOCAL)
    assert found.watermarked and found.p_value < 1e-6
    assert found.p_value == pytest.approx(
        min(1.0, 3.0 * float(np.min(found.p_parts))), rel=1e-12, abs=0
    )
    assert found.carrier == TRIPLE_PARTS[int(np.argmin(found.p_parts))]
    assert found.z_parts[1] > 4.0 and found.z_parts[2] > 10.0, found.z_parts
    clean = detect_triple(spot11k, KEY, local=LOCAL)
    assert not clean.watermarked and np.all(clean.z_parts < 4.0)


def test_many_keys_equal_one(triple):
    """``detect_triple_many`` equals ``detect_triple`` key by key (z within 1e-4)."""
    keys = [KEY, 5, 6]
    many = detect_triple_many(triple.mesh, keys, local=LOCAL, chunk=2)
    for i, key in enumerate(keys):
        one = detect_triple(triple.mesh, key, local=LOCAL)
        assert np.allclose(many.z_parts[i], one.z_parts, atol=1e-4), (key, many.z_parts[i])
        assert many.p_value[i] == pytest.approx(one.p_value, rel=1e-3, abs=1e-300)


def test_local_pair_has_no_interval_mark(spot11k):
    """The local pair writes no interval mark: its interval z stays null."""
    pair = choose_triple(spot11k, KEY, LOCAL, parts=LOCAL_PAIR_PARTS)
    assert pair.reach_intervals == math.inf and pair.fits
    full = detect_triple(pair.mesh, KEY, local=LOCAL)  # read as a triple: the interval part
    assert abs(full.z_parts[0]) < 3.0 and full.z_parts[2] > 5.0


def test_interleave_is_a_bin_permutation():
    """theta' moves whole bins: within-bin offsets kept, (0, pi) onto itself, padding kept;
    an interval of width t holds bins from far-apart parts of theta."""
    t_deg, pieces = 1.5, 4
    sigma = interleave_bins(pieces, t_deg)
    assert sorted(sigma) == list(range(len(sigma))) and len(sigma) == 480
    width = np.pi / len(sigma)
    theta = np.random.default_rng(0).uniform(0, np.pi, 20000)
    out = interleaved(np.append(theta, 4.0), pieces, t_deg)
    assert out[-1] == 4.0 and np.all((out[:-1] >= 0) & (out[:-1] < np.pi + 1e-6))
    off_in, off_out = np.mod(theta, width), np.mod(out[:-1].astype(np.float64), width)
    assert np.allclose(off_in, off_out, atol=1e-5)
    place = np.argsort(sigma)  # bin at each place
    spans = [np.ptp(place[k : k + pieces]) for k in range(0, len(sigma) - pieces, pieces)]
    assert np.median(spans) > len(sigma) / 4  # neighbours in theta' lie far apart in theta


def test_interleaved_coordinate_kept_away_from_a_crop(spot11k):
    """A crop leaves theta' as it was far from the cut (within 1e-4 rad, as theta:
    test_local_carrier.py), and theta' is the interleaving of theta."""
    from scipy.spatial import cKDTree

    settings = LocalUnits(interleave=4)
    rho = descriptor_radius(spot11k, settings)  # the same rho before and after

    def coordinate(mesh, units):
        return local_coordinates(mesh, units, [1.0], rho=rho)[0]

    full, plain = coordinate(spot11k, settings), coordinate(spot11k, LocalUnits())
    assert np.array_equal(full, interleaved(plain, 4, settings.t_deg))
    assert np.mean(np.abs(full - plain) > 0.1) > 0.9  # the units are moved
    cropped = attacks.crop(spot11k, 0.3, axis=1, side="high")
    _, idx = cKDTree(np.asarray(spot11k.vertices)).query(np.asarray(cropped.vertices))
    kept = np.zeros(spot11k.n_vertices, bool)
    kept[idx] = True
    gone = cKDTree(np.asarray(spot11k.vertices)[~kept])
    far = gone.query(np.asarray(cropped.vertices))[0] > 1.1 * rho
    assert far.mean() > 0.3
    after = coordinate(cropped, settings)
    assert np.mean(np.abs(after[far] - full[idx][far]) < 1e-4) > 0.99
