"""The crop-chain smooth mark written by the optimiser (session 18; ``carriers/smooth_linear.py``,
``carriers/smooth_optimize.py``): the matrix form of the smooth residual is the package's
residual, and the optimised offsets read higher than the rule's at the rule's MRMS."""

import jax.numpy as jnp
import numpy as np
import pytest

import meshmark_jax as mm
from meshmark_jax import attacks
from meshmark_jax.carriers.crop import CROP_SMOOTH, smooth_key
from meshmark_jax.carriers.local import detect_local, embed_local
from meshmark_jax.carriers.local_samples import _residual, _rim, _smooth_ops, _smoother
from meshmark_jax.carriers.local_smooth import smooth_analysis
from meshmark_jax.carriers.local_units import descriptor_radius, local_params
from meshmark_jax.carriers.smooth_linear import evidence, residual
from meshmark_jax.carriers.smooth_optimize import optimised_smooth_mark
from meshmark_jax.core.analysis import analyse, connectivity
from meshmark_jax.core.params import Params
from meshmark_jax.metrics.report import distortion_report

KEY = 20


@pytest.fixture(scope="module")
def spot_loop():
    """The bundled spot after one Loop subdivision (11,720 vertices): units for the smooth
    part's key (the bundled spot has too few vertices for a useful smooth mark)."""
    return attacks.subdivide(mm.load_mesh(mm.bundled_mesh_path()), "loop")


def test_matrix_form_is_the_package_residual(spot_loop):
    """``smooth_linear.residual`` at offsets delta along the normals equals the detector's own
    residual (``local_samples._residual`` of ``smooth_analysis``) of the mesh so moved, to
    float32 precision, for offsets away from the reference (broken by leaving out the
    analysis's normalisation, or the high-pass: errors of order 1)."""
    mesh, settings = spot_loop, CROP_SMOOTH
    rho = descriptor_radius(mesh, settings)
    normals = _smooth_ops(mesh, settings, rho).normals
    scale = 1e-3 * float(np.linalg.norm(np.ptp(np.asarray(mesh.vertices), axis=0)))
    rng = np.random.default_rng(3)
    delta0 = rng.standard_normal(mesh.n_vertices) * scale  # the mesh as built, at delta0
    ev = evidence(mesh, mesh, normals, delta0, settings)
    assert ev.check < 1e-4
    delta = delta0 + rng.standard_normal(mesh.n_vertices) * scale
    moved = np.asarray(mesh.vertices) + normals * (delta - delta0)[:, None]
    lp = local_params(settings, Params())
    an = analyse(mesh, lp, connectivity(mesh, lp), pad=True)
    ops = _smooth_ops(mesh, settings, rho)
    smoother, rim = _smoother(mesh, settings, rho), _rim(mesh, settings, rho)
    want = np.asarray(_residual(smooth_analysis(an, moved, ops), mesh.n_vertices, smoother, rim)[0])
    got = np.asarray(residual(ev, jnp.asarray(delta, jnp.float32), 0))
    n = mesh.n_vertices
    assert np.max(np.abs(got - want[:n])) <= 1e-3 * np.max(np.abs(want[:n]))


def test_optimised_mark_reads_higher_at_the_rules_mrms(spot_loop):
    """On spot-loop (key 20, reach 3), the optimised offsets (started at the rule's) read a
    higher smooth z than the rule's, unattacked and after 50 % simplification, at the rule's
    MRMS within 1 % (measured: z 2.25 -> 4.31 unattacked, 1.54 -> 2.86 simplified; broken by
    dropping the gradient steps, which returns the rule's mark: no gain)."""
    skey = smooth_key(KEY)
    inner = Params().replace(reach=3.0)
    rule = embed_local(spot_loop, skey, CROP_SMOOTH, inner)
    opt = optimised_smooth_mark(spot_loop, rule, skey, CROP_SMOOTH, steps=60)
    mrms = [float(distortion_report(spot_loop, m)["mrms_pct"]) for m in (rule, opt)]
    assert mrms[1] == pytest.approx(mrms[0], rel=0.01)

    def z(m):
        return float(detect_local(m, skey, CROP_SMOOTH, Params(), 1e-6).z)

    assert z(opt) > z(rule) + 1.0
    simplified = [attacks.simplify(m, 0.5) for m in (rule, opt)]
    assert z(simplified[1]) > z(simplified[0]) + 0.3
