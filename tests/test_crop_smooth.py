"""The crop mode with the smooth mark (``carriers="crop-chain"``, opt-in; issue 22, session 16;
``carriers/crop.py``, ``carriers/crop_embed.py``): the smooth mark written where the budget
leaves room, and read after a crop chained with a 50 % simplification and a similarity, which
the pair and the local part lose."""

import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers import crop_embed
from meshmark_jax.carriers.crop import CROP_SMOOTH, CROP_WEIGHTS, detect_crop, smooth_key
from meshmark_jax.carriers.crop_embed import CROP_SMOOTH_REACHES
from meshmark_jax.carriers.default import carriers_of_record, embed_report
from meshmark_jax.carriers.local import detect_local
from meshmark_jax.core.params import Params

from .conftest import shared_mesh_path

KEY = 20


@pytest.fixture(scope="module")
def bunny():
    """stanford-bunny.obj (34,834 vertices): room in the budget for the smooth mark (key 20)."""
    return mm.load_mesh(shared_mesh_path("stanford-bunny.obj"))


@pytest.fixture(scope="module")
def marked(bunny):
    """The crop-chain marks with the rule's smooth mark (0.8.0's, ``CROP_SMOOTH_METHOD``
    "rule"): the budget rule and the detector are what these tests check, and the optimiser
    (minutes on the bunny) has its own tests on a smaller mesh (``test_smooth_optimize``, and
    ``test_cli``'s crop-chain embedding on spot, which runs it)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(crop_embed, "CROP_SMOOTH_METHOD", "rule")
        return embed_report(bunny, KEY, carriers="crop-chain")


def chain(mesh):
    """The issue's chain: a 10 % crop (x low), 50 % quadric simplification, a similarity."""
    cut = attacks.simplify(attacks.crop(mesh, 0.1, axis=0, side="low"), 0.5)
    return attacks.similarity(cut, attacks.random_rotation_matrix(11), 0.37, (3.0, -1.0, 2.0))


def test_smooth_mark_where_the_budget_leaves_room(marked):
    """The bunny, key 20: the local mark at full reach, the smooth mark at one of its reaches,
    all three within MRMS 0.02 %, and the smooth mark read with its own key only; the record
    selects ``crop-chain``, and ``mm.detect`` with it reads every part."""
    assert marked.carriers == ("local-rho", "smooth", "surface-affine")
    assert carriers_of_record({"carriers": list(marked.carriers)}) == "crop-chain"
    assert marked.smooth_reach in CROP_SMOOTH_REACHES and marked.reach == float("inf")
    assert marked.mrms_pct <= 0.02
    own = detect_local(marked.mesh, smooth_key(KEY), CROP_SMOOTH)
    assert own.z > 4.0 and own.p_value < 1e-3
    assert detect_local(marked.mesh, KEY, CROP_SMOOTH).z < 3.0  # the key itself draws others


def test_chain_found_by_the_smooth_part(bunny, marked):
    """The chain moves the global frames (the pair loses it) and lengthens every edge (the
    local part's rho per vertex, so its units, are lost); the smooth part reads it at the
    chain's level, 10 % (the bunny, key 20: smooth z about 3.5), and does not read the unmarked
    mesh after the same chain."""
    chained = chain(marked.mesh)
    lost = detect_crop(chained, KEY)  # the pair and the local part alone (``"crop"``)
    assert lost.detection.p_value > 0.1 and lost.smooth is None
    found = detect_crop(chained, KEY, Params(alpha=0.1), smooth=CROP_SMOOTH, early=True)
    assert found.smooth is not None and found.smooth.z > 2.5
    assert found.detection.p_value <= 0.1 and found.detection.watermarked
    assert found.detection.carrier == "smooth"
    assert found.detection.p_value == pytest.approx(
        found.smooth.p_value / CROP_WEIGHTS[2], rel=1e-12, abs=0
    )
    chain_mode = mm.detect(chained, KEY, Params(alpha=0.1), carriers="crop-chain")
    assert chain_mode.p_value == pytest.approx(found.detection.p_value, rel=1e-9)
    assert detect_crop(chain(bunny), KEY, smooth=CROP_SMOOTH).smooth.p_value > 0.1
