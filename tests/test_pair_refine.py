"""``mm.embed(..., refine=True)`` (``pair_embed.pair_ladder(refine=True)``): an adaptive mesh
on which the surface mark does not take (dilo) is refined and then carries both marks; a mesh
coarse everywhere (the bundled spot) is not refined; the default keeps the input's vertices."""

import pytest

import meshmark_jax as mm
from meshmark_jax.carriers.default import embed_report
from meshmark_jax.carriers.pair_embed import refinable
from meshmark_jax.core.errors import MeshmarkError

from .conftest import shared_mesh_path

KEY = 30001
#: a key whose whitened first look fails on dilo as it is (z 8.0), so ``refine`` acts
DILO_KEY = 1


@pytest.fixture(scope="module")
def dilo():
    return mm.load_mesh(shared_mesh_path("dilo.off"))


def test_dilo_refined_carries_both_marks(dilo):
    """Without ``refine`` dilo keeps the interval mark alone and its vertex count (for this
    key: the whitened mark alone reads 8.0-10.7 on dilo by key since session 13's axes, and
    some keys pass the self-check unrefined at about 10.5); with it,
    the refined pair (27,174 -> 31,209 vertices; whitened gap 0.30, so the whitened surface
    mark) reads surface z about 13.7 (0.4.0's plain pair about 16: benchmarks/
    RESULTS-resampling.md, session 12) at an MRMS within the pair's 0.02 %."""
    plain = embed_report(dilo, DILO_KEY, check=False)
    assert plain.carriers == ("intervals",) and not plain.refined
    assert plain.mesh.n_vertices == dilo.n_vertices
    chosen = embed_report(dilo, DILO_KEY, refine=True)
    assert chosen.refined and chosen.carriers == ("intervals", "surface-affine")
    assert 1.1 < chosen.mesh.n_vertices / dilo.n_vertices < 1.2
    assert chosen.surface_z > 12.0 and chosen.mrms_pct < 0.02
    found = mm.detect(chosen.mesh, DILO_KEY)
    assert found.watermarked and found.carrier == "surface-affine" and found.z > 12.0


def test_spot_is_not_refined(spot):
    """The bundled spot is coarse everywhere (mean edge 3.8 degrees from the centre): a
    re-meshing at its density cannot carry the bump, so ``refine`` leaves it as the default
    does (the interval mark alone, the same vertices)."""
    assert not refinable(spot)
    chosen = embed_report(spot, KEY, refine=True, check=False)
    assert not chosen.refined and chosen.carriers == ("intervals",)
    assert chosen.mesh.n_vertices == spot.n_vertices


def test_refine_needs_the_surface_mark(spot):
    with pytest.raises(MeshmarkError, match="refine"):
        embed_report(spot, KEY, carriers="intervals", refine=True)


def test_a_first_look_on_the_self_checks_edge_is_refined_too(dilo):
    """Key 1: dilo's whitened surface mark alone reads z 10.15 (the first look passes), the
    pair 9.0 (the self-check fails): without ``refine`` the interval mark alone; with it the
    refined pair (surface z about 13.9), as where the first look fails (session 13)."""
    plain = embed_report(dilo, 1, check=False)
    assert plain.carriers == ("intervals",) and not plain.refined
    chosen = embed_report(dilo, 1, refine=True)
    assert chosen.refined and chosen.carriers == ("intervals", "surface-affine")
    assert chosen.surface_z > 12.0 and chosen.mrms_pct < 0.02
