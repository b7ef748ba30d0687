"""The local carrier's samples: its residual, the vertices it leaves out, and its operators.

Split from ``local`` (session 17), which embeds and detects with them. The residual a unit
pools is the analysis's d (d_r, or the residual about local centres, ``_centred``, or the band
of the surface's smoothings, ``local_smooth``) less its local mean S d, with S the
row-normalised kernel of ``local_units.residual_smoother`` at ``highpass`` x rho; the
vertices left out are the rim (``_rim``) and, at detection, the band at a cut
(``local_cut``). None of it depends on the local coordinate theta, so the detector takes the
residual once per mask (``_residual``) and pairs it with each factor's theta (``_samples``):
on igea cropped 30 % the crop-chain smooth part's four factors took four products with S
before (benchmarks/RESULTS-crop-chain.md, session 17).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..core.mesh import Mesh
from ..core.statistics import Samples
from .local_centre import local_residual
from .local_smooth import smooth_operators
from .local_units import (
    LocalUnits,
    boundary_vertices,
    descriptor_radius,
    residual_smoother,
    rim_band,
)

__all__: list[str] = []  # private helpers of ``local`` (imported there by name)


def _smoother(mesh: Mesh, settings: LocalUnits, rho=None):
    """S at ``highpass`` x rho (``local_units.residual_smoother``); None with highpass 0."""
    if settings.highpass == 0:
        return None
    rho = descriptor_radius(mesh, settings) if rho is None else rho
    return residual_smoother(mesh, settings.highpass * rho)


def _residual(an, n: int, smoother=None, rim=None):
    """The analysis's residual (d, less its local mean S d with ``smoother`` S) and validity,
    padded as ``an.d``: ``(d, valid)``. ``rim`` (``(n,) bool``): vertices left out, of the
    statistics and of S d (whose weights are then renormalised over the vertices kept)."""
    d = an.d
    valid = np.asarray(an.valid)
    if rim is not None:
        valid = valid & ~np.pad(rim, (0, len(valid) - n))
    if smoother is not None:
        keep = valid[:n]
        dn = np.where(keep, np.asarray(d, np.float64)[:n], 0.0)
        if rim is None:
            dn = dn - smoother @ dn
        else:  # the mean over the vertices kept: the rim's outliers do not leak into it
            dn = dn - (smoother @ dn) / np.maximum(smoother @ keep.astype(np.float64), 1e-12)
        d = np.zeros(len(valid), np.float32)
        d[:n] = np.where(keep, dn, 0.0)
    return jnp.asarray(d), jnp.asarray(valid)


def _samples(an, theta: np.ndarray, smoother=None, rim=None, residual=None) -> Samples:
    """The samples of ``_residual`` with the local coordinate as theta (padding: 4 > pi);
    ``residual``: ``_residual(an, len(theta), smoother, rim)`` if already taken."""
    n = theta.shape[0]
    full = np.full(an.theta.shape[0], 4.0, np.float32)
    full[:n] = theta
    d, valid = _residual(an, n, smoother, rim) if residual is None else residual
    return Samples(jnp.asarray(full), d, valid)


def _centred(an, vertices, op, centres):
    """``an`` with d replaced by the residual about the local ``centres`` (normalised units,
    padded as ``an.d``); ``an`` itself where ``centres`` is None."""
    if centres is None:
        return an
    d = np.zeros(an.d.shape[0], np.float32)
    d[: len(vertices)] = local_residual(vertices, op, centres) / an.norm.scale
    return an._replace(d=jnp.asarray(d))


def _smooth_ops(mesh: Mesh, settings: LocalUnits, rho: float, known=None):
    """``local_smooth.smooth_operators`` at ``rho`` with ``settings.smooth``; None if unset.
    ``known``: ``(radius, smoother)`` already built (``_smoother``'s), taken for a kernel of
    that radius instead of building it again (the crop-chain smooth part's outer kernel is
    its high-pass smoother: both at 0.25 rho)."""
    if not settings.smooth:
        return None
    return smooth_operators(mesh, rho, *settings.smooth, known=known)


def _rim(mesh: Mesh, settings: LocalUnits, rho=None):
    """The vertices left out with ``settings.rim``: the boundary's, and with ``band`` > 0
    those within ``band`` x rho of it (``local_units.rim_band``); None without ``rim``."""
    if not settings.rim:
        return None
    if settings.band > 0:
        rho = descriptor_radius(mesh, settings) if rho is None else rho
        return rim_band(mesh, settings.band * rho)
    return boundary_vertices(mesh.faces, mesh.n_vertices)
