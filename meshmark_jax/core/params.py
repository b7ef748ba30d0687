"""Parameters of the scheme and its presets.

``Params()`` is the library default; ``Params.paper()`` is exactly the paper's equations
(vertex moments of eqs 1-2, uniform 1-ring mean for H, t = 1.4 deg, b = 0.6). ``Params`` is a
frozen, hashable dataclass, so it can be a static argument of ``jax.jit``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .errors import MeshmarkError

__all__ = ["FRAMES", "LAYOUTS", "MOMENTS", "OPERATORS", "SCHEDULES", "Params"]

MOMENTS = ("surface", "vertex")
OPERATORS = ("umbrella", "area", "ball")
#: Key schedule versions (keys.py): "v1" of release 0.1.0, "v2" from 0.2.0 on.
SCHEDULES = ("v1", "v2")
#: The frame the intervals are drawn in (``affine.py``).
FRAMES = ("similarity", "affine")
#: Where the labelled intervals lie on the polar angle (``layout.py``).
LAYOUTS = ("angle", "area")


@dataclass(frozen=True)
class Params:
    """Settings of key schedule, embedding and detection.

    The defaults differ from the paper where measurement said so (benchmarks/tune_defaults.py,
    results in benchmarks/results/): surface moments (the vertex frame tilts by 0.5-9 deg
    under 15-50 % simplification, benchmarks/RESULTS-experiment.md), and intervals of 0.7 deg
    with gaps under 0.35 deg (the surface frame tilts by < 0.05 deg, so narrower intervals are
    safe, and twice as many of them raise z by about sqrt(2): on fish 13.8 vs 8.9 unattacked,
    8.2 vs 5.7 after 50 % quadric simplification).

    Attributes:
        t_deg: length t of each labelled theta-interval, degrees (sec. 3.1).
        eps_deg: gaps between labelled intervals are U(0, eps) degrees; the first interval
            starts in [0, eps) (sec. 3.2).
        b: tail threshold in units of sigma (eqs 9-10); G(-0.6) = 0.2743.
        min_vertices: intervals with fewer vertices are skipped by the detector.
        moments: ``"surface"`` (area-weighted moments over the triangles) or ``"vertex"``
            (eqs 1-2) for the canonical frame.
        operator: neighbourhood operator H: ``"umbrella"`` (uniform 1-ring mean of r, the
            paper's simplest choice), ``"area"`` (1-ring mean weighted by incident area) or
            ``"ball"`` (a surface-area-weighted Gaussian mean over a Euclidean ball, defined by
            the surface rather than the connectivity, so that re-meshing changes it less).
        radius: radius of the ``"ball"`` operator as a fraction of sqrt(surface area).
        target: where G1/G2 put a moved vertex, as a fraction of the threshold b sigma.
        reach: G1/G2 move only tail vertices with |d_r| < reach * b sigma (``inf``: all of
            them, as the paper does); the nearest-to-threshold ones cost least distortion.
        passes: embedding passes; each recomputes the frame and the statistics on the output.
        alpha: false-alarm level of the decision ``watermarked = p_value <= alpha``.
        schedule: the key schedule's stream version (keys.py): ``"v2"`` (one SHAKE-256 call
            per key, the default for new marks) or ``"v1"`` (one HMAC per uniform, the
            stream of release 0.1.0, whose marks it detects).
        frame: ``"similarity"`` (the canonical frame of sec. 2, the default) or
            ``"affine"`` (experimental: the mesh whitened by its volume covariance first,
            ``affine.py``, so that the mark survives non-uniform scale and shear; marks made
            in one frame are not found in the other).
        layout: ``"angle"`` (intervals of ``t_deg`` on the polar angle, the default) or
            ``"area"`` (experimental, for ``frame="affine"``: on the area-weighted quantile
            of the polar angle, ``layout.py``, so that every interval covers the same share
            of the surface; marks made in one layout are not found in the other).
    """

    t_deg: float = 0.7
    eps_deg: float = 0.35
    b: float = 0.6
    min_vertices: int = 10
    moments: str = "surface"
    operator: str = "umbrella"
    radius: float = 0.01
    target: float = 0.5
    reach: float = math.inf
    passes: int = 4
    alpha: float = 1e-6
    schedule: str = "v2"
    frame: str = "similarity"
    layout: str = "angle"

    def __post_init__(self):
        if not (0.0 < self.t_deg < 180.0):
            raise MeshmarkError(f"t_deg must lie in (0, 180) degrees, got {self.t_deg}")
        if not (0.0 < self.eps_deg < 180.0):
            raise MeshmarkError(f"eps_deg must lie in (0, 180) degrees, got {self.eps_deg}")
        if not (self.b > 0.0):
            raise MeshmarkError(f"b must be positive, got {self.b}")
        if int(self.min_vertices) != self.min_vertices or self.min_vertices < 3:
            raise MeshmarkError(f"min_vertices must be an integer >= 3, got {self.min_vertices}")
        if self.moments not in MOMENTS:
            raise MeshmarkError(f"moments must be one of {MOMENTS}, got {self.moments!r}")
        if self.operator not in OPERATORS:
            raise MeshmarkError(f"operator must be one of {OPERATORS}, got {self.operator!r}")
        if not (0.0 < self.radius < 1.0):
            raise MeshmarkError(f"radius must lie in (0, 1), got {self.radius}")
        if not (0.0 <= self.target < 1.0):
            raise MeshmarkError(f"target must lie in [0, 1), got {self.target}")
        if not (self.reach > 1.0):
            raise MeshmarkError(f"reach must exceed 1, got {self.reach}")
        if int(self.passes) != self.passes or self.passes < 1:
            raise MeshmarkError(f"passes must be a positive integer, got {self.passes}")
        if not (0.0 < self.alpha < 1.0):
            raise MeshmarkError(f"alpha must lie in (0, 1), got {self.alpha}")
        if self.schedule not in SCHEDULES:
            raise MeshmarkError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.frame not in FRAMES:
            raise MeshmarkError(f"frame must be one of {FRAMES}, got {self.frame!r}")
        if self.layout not in LAYOUTS:
            raise MeshmarkError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")

    @classmethod
    def paper(cls) -> Params:
        """The paper's scheme as written: vertex moments, 1-ring mean, t = 1.4, b = 0.6."""
        return cls(moments="vertex", operator="umbrella", t_deg=1.4, eps_deg=1.4, b=0.6)

    def replace(self, **changes) -> Params:
        return dataclasses.replace(self, **changes)

    @property
    def t(self) -> float:
        """Interval length in radians."""
        return math.radians(self.t_deg)

    @property
    def eps(self) -> float:
        """Gap bound in radians."""
        return math.radians(self.eps_deg)

    @property
    def max_intervals(self) -> int:
        """Static upper bound on the number of labelled intervals in [0, pi]."""
        return int(math.floor(math.pi / self.t)) + 1
