"""The local carrier's units: bands of a shape descriptor that the mesh alone decides.

The default carrier's units are polar-angle intervals of one global frame, and a crop moves
that frame by up to 40 degrees (benchmarks/RESULTS-search.md). Here the coordinate that the
key's intervals cut is a *local* shape quantity instead, so a vertex far from a cut keeps
its coordinate, whatever else the crop removed (measurements: benchmarks/RESULTS-crop-local.md).

**Descriptor** (a difference of Gaussians of the positions, a scale-space quantity in the
spirit of the feature-point detectors the cropping literature uses, e.g. Alface, Macq and
Cayre, ICIP 2007). With vertex areas a_j (``mesh.vertex_areas``) and the Gaussian means

.. math::

    m_s(x_i) = \\frac{\\sum_j a_j\\, k_s(|x_j - x_i|)\\, x_j}{\\sum_j a_j\\, k_s(|x_j - x_i|)},
    \\qquad k_s(d) = (1 - d^2 / \\rho^2)_+^2\\, e^{-d^2 / 2 s^2},

the descriptor of vertex i is

.. math::

    h_i = n_i \\cdot (m_{\\rho/4}(x_i) - m_{\\rho/2}(x_i)) / \\rho,

n_i the least-variance axis of the rho/2-weighted covariance, oriented along the area-
weighted vertex normal. One pass over the pairs serves every radius of the search
(``local_kernel``): up to 8 radii the kernels are evaluated exactly (session 15); beyond,
k_s is taken piecewise linear in d^2 between 257 knots up to the largest radius (theta
moves by at most 0.01 degree against the exact kernel). With ``local_rho``, each vertex
has its own rho (``local_adaptive``).
h is dimensionless (about a mean curvature times rho), unchanged by a similarity, and
depends only on the surface within rho of the vertex: a crop leaves it as it was (up to
float32 rounding) for every vertex farther than rho from the cut, once rho is the same.
Both means are smooth, so the embedding's own small moves hardly change h (h of the vertex's
own position, ``n . (x_i - m)``, would move by the embedding's step over rho).

**Scale.** rho = ``scale`` x sqrt(total area): a similarity scales both. A crop removes area,
so the detector also tries rho x g for the factors ``search_factors`` (one per crop size it
expects) and pays for them with a Bonferroni factor (``local.detect_local``). With
``edge_scale`` > 0 (the default since session 9: 16), rho = ``edge_scale`` x the median edge
length instead: a
length the surface sets and a crop keeps where the mesh is evenly sampled (bunny, horse:
within 1.5 % after crops of 10-50 %; dilo, spot: not, up to 34 %), so one factor serves
and the search's Bonferroni factor goes; the pairs within rho then grow as n, not n^2.
A simplification lengthens the edges (by about 1.4 at 50 %), so this rho does not
survive it (benchmarks/RESULTS-crop-local.md, session 9).

**Coordinate.** theta_i = pi / 2 + atan(h_i / ``h0``) in (0, pi): the key's interval
schedule (``keys.schedule`` with t = ``t_deg``, eps = ``eps_deg``) cuts it exactly as it
cuts the polar angle of the default carrier, so the statistics, the score and the rule are
``statistics``, ``score`` and ``rule`` unchanged.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from ..core.errors import MeshmarkError
from ..core.keys import Key
from ..core.mesh import Mesh, triangle_areas, vertex_areas
from ..core.params import Params
from .local_interleave import interleaved

__all__ = [
    "LOCAL_KEY_DOMAIN",
    "LocalUnits",
    "PairSmoother",
    "boundary_vertices",
    "coordinate_of",
    "local_coordinate",
    "local_coordinates",
    "residual_smoother",
    "rim_band",
    "shape_descriptors",
    "shape_patches",
    "local_key",
    "local_params",
    "median_edge_length",
    "shape_descriptor",
]

#: Domain of the local carrier's key: its intervals and labels come from the schedule of
#: SHA-256(domain || material), so they are independent of the default carrier's.
LOCAL_KEY_DOMAIN = b"meshmark-jax/local-units/v1"


@dataclass(frozen=True)
class LocalUnits:
    """Settings of the local carrier (experimental; frozen and hashable).

    Attributes:
        scale: rho as a fraction of sqrt(total area).
        h0: the descriptor value mapped to 45 degrees off the middle (theta = pi/2 +- pi/4).
        t_deg: width of a labelled interval of theta, degrees (the key schedule's t).
        eps_deg: gaps between intervals are U(0, eps_deg) degrees.
        search_factors: the factors g of rho the detector tries (1 first); a crop that keeps
            a fraction q of the area is matched by g near 1 / sqrt(q).
        passes: rule passes of the embedding (default 2 since session 9 part 2: after the
            optimiser's default mark, ``local.embed_with_local``'s default; 4 before).
        target: where the rule puts a moved vertex, in thresholds b sigma (``Params.target``).
        highpass: the residual's local mean over a kernel of radius ``highpass`` x rho is
            subtracted (``residual_smoother``); 0: d_r as it is.
        edge_scale: if > 0 (default 16, session 9), rho is this many median edge lengths
            (``median_edge_length``) and ``scale`` is not used; 0: rho from the area
            (sessions 7-8).
        rim: leave out the vertices on the mesh's boundary (``boundary_vertices``) from the
            statistics and from the residual's local mean (default, session 9); False:
            sessions 7-8.
        band: with ``rim``, also leave out the vertices within ``band`` x rho of a boundary
            vertex (``rim_band``; session 9 part 2): a cut halves their descriptor's ball.
            0: the rim alone.
        depth: if > 0 (session 10, experimental), the residual is taken about each vertex's
            own centre, ``depth`` x rho inside the surface from its patch mean
            (``local_centre``), which a crop does not move; 0: d_r about the global centre
            (sessions 7-9).
        smooth: () (default) or (inner, outer, spread), fractions of rho: the residual is
            then the band of the surface's smoothings of ``local_smooth`` (session 11,
            experimental; set ``highpass`` = 0 with it) and the rule's moves are bumps of
            radius spread x rho; ``depth`` is then not used.
        interleave: if > 0 (session 13, experimental), each interval of width t pools about
            this many bins of theta from all over its range (``local_interleave``), so that
            no crop that takes one shape empties a unit; 0: theta as it is.
        local_rho: if > 0 (session 15, experimental), rho is set per vertex: ``edge_scale``
            x the geometric mean of the edge lengths around the vertex, averaged over this
            many rings (``local_adaptive``), which a crop keeps away from the cut on an
            adaptive mesh too; 0: one rho for the mesh (``edge_scale`` x the median edge).
        cut_band: if > 0 (session 17, experimental; detection only, so marks stay valid),
            the detector also leaves out the vertices within ``cut_band`` x rho_i of a
            boundary loop that is long enough to be a cut (``local_cut``); 0: not.
        cut_loop: the shortest loop that ``cut_band`` counts as a cut, in median rho (a
            mesh's own small holes are shorter and keep their vertices).
        cut_either: with ``cut_band``, read the local part with the band and without it,
            Bonferroni over the two where the mesh has a cut (``local_cut``); False: with
            the band alone.
    """

    scale: float = 0.1
    h0: float = 0.05
    t_deg: float = 1.5
    eps_deg: float = 0.75
    search_factors: tuple = (1.0,)
    passes: int = 2
    target: float = 0.5
    highpass: float = 0.25
    edge_scale: float = 16.0
    rim: bool = True
    band: float = 0.0
    depth: float = 0.0
    smooth: tuple = ()
    interleave: int = 0
    local_rho: int = 0
    cut_band: float = 0.0
    cut_loop: float = 4.0
    cut_either: bool = False

    @classmethod
    def study(cls, step: float = 1.02, largest: float = 1.6, **kwargs) -> LocalUnits:
        """Settings with the factor search of a crop study: g = step^k up to ``largest``
        (1.02 to 1.6: 24 factors, crops that keep down to about 40 % of the area)."""
        count = int(np.floor(np.log(largest) / np.log(step) + 1e-9)) + 1
        return cls(search_factors=tuple(float(step**k) for k in range(count)), **kwargs)

    def __post_init__(self):
        checks = (
            ("scale", 0.005 <= self.scale <= 0.5, "lie in [0.005, 0.5]"),
            ("h0", self.h0 > 0, "be positive"),
            ("t_deg", 0.1 <= self.t_deg <= 30.0, "lie in [0.1, 30] degrees"),
            ("eps_deg", 0.0 < self.eps_deg <= 30.0, "lie in (0, 30] degrees"),
            (
                "search_factors",
                len(self.search_factors) >= 1
                and all(0.2 <= float(g) <= 5.0 for g in self.search_factors),
                "be a non-empty tuple of factors in [0.2, 5]",
            ),
            ("passes", isinstance(self.passes, int) and self.passes >= 1, "be an integer >= 1"),
            ("target", 0.0 <= self.target < 1.0, "lie in [0, 1)"),
            ("highpass", 0.0 <= self.highpass <= 2.0, "lie in [0, 2]"),
            (
                "edge_scale",
                self.edge_scale == 0 or 1.0 <= self.edge_scale <= 200.0,
                "be 0 or lie in [1, 200]",
            ),
            ("band", 0.0 <= self.band <= 3.0, "lie in [0, 3]"),
            ("cut_band", 0.0 <= self.cut_band <= 3.0, "lie in [0, 3]"),
            ("cut_loop", 0.0 <= self.cut_loop <= 1000.0, "lie in [0, 1000]"),
            ("cut_either", isinstance(self.cut_either, bool), "be True or False"),
            (
                "interleave",
                isinstance(self.interleave, int) and 0 <= self.interleave <= 32,
                "be an integer in [0, 32]",
            ),
            (
                "local_rho",
                isinstance(self.local_rho, int)
                and 0 <= self.local_rho <= 64
                and (self.local_rho == 0 or (self.edge_scale > 0 and self.smooth == ())),
                "be an integer in [0, 64], and > 0 only with edge_scale > 0 and no smooth",
            ),
            ("depth", self.depth == 0 or 0.25 <= self.depth <= 100.0, "be 0 or in [0.25, 100]"),
            (
                "smooth",
                self.smooth == ()
                or (
                    len(self.smooth) == 3
                    and 0.0 <= float(self.smooth[0]) < float(self.smooth[1]) <= 2.0
                    and 0.0 <= float(self.smooth[2]) <= 1.0
                ),
                "be () or (inner, outer, spread) with 0 <= inner < outer <= 2, spread in [0, 1]",
            ),
        )
        for name, ok, rule in checks:
            if not ok:
                raise MeshmarkError(f"LocalUnits.{name} must {rule}, got {getattr(self, name)!r}")


def local_params(settings: LocalUnits, params: Params | None = None) -> Params:
    """The ``Params`` of the local carrier's schedule and rule (b, min_vertices, operator of
    ``params``; t, eps and target of ``settings``)."""
    params = params or Params()
    return params.__class__(
        **{
            **params.__dict__,
            "t_deg": settings.t_deg,
            "eps_deg": settings.eps_deg,
            "target": settings.target,
        }
    )


def local_key(key) -> Key:
    """The key whose schedule gives the local carrier's intervals and labels."""
    material = Key.from_secret(key).material
    return Key(hashlib.sha256(LOCAL_KEY_DOMAIN + material).digest())


def _oriented_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals ``(n, 3)`` (zero where a vertex has no face area)."""
    face = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    normal = np.zeros_like(v)
    for k in range(3):
        np.add.at(normal, f[:, k], face)
    return normal / np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]


def boundary_vertices(faces: np.ndarray, n: int) -> np.ndarray:
    """``(n,) bool``: the vertices on an edge that only one triangle has (a hole's or a
    cut's rim). Their residual averages one side only, so it is many times a usual one;
    the local carrier can leave them out (``LocalUnits.rim``; a crop makes new ones)."""
    code, count = _unique_counts(_edge_codes(faces, n))
    out = np.zeros(n, bool)
    once = code[count == 1]
    out[once // n] = True
    out[once % n] = True
    return out


def _edge_codes(faces, n: int) -> np.ndarray:
    """Each triangle side as one int64, low index x n + high index (a 1-D key: ``np.unique``
    on it is several times faster than on ``(m, 2)`` rows)."""
    f = np.asarray(faces, np.int64)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    return edges[:, 0] * np.int64(n) + edges[:, 1]


def _unique_counts(code: np.ndarray):
    """``np.unique(code, return_counts=True)`` by one sort (session 11: numpy's hashed
    unique took 0.9 s of igea's detection)."""
    c = np.sort(code)
    first = np.flatnonzero(np.concatenate([[True], c[1:] != c[:-1]]))
    return c[first], np.diff(np.append(first, len(c)))


def rim_band(mesh: Mesh, width: float) -> np.ndarray:
    """``(n,) bool``: the boundary vertices (``boundary_vertices``) and every vertex within
    Euclidean distance ``width`` of one; key-independent, so the null is untouched."""
    from scipy.spatial import cKDTree

    rim = boundary_vertices(mesh.faces, mesh.n_vertices)
    if np.all(np.asarray(width) <= 0) or not rim.any():
        return rim
    v = np.asarray(mesh.vertices, np.float64)
    if np.ndim(width):  # a width per vertex (``LocalUnits.local_rho``)
        distance, _ = cKDTree(v[rim]).query(v, distance_upper_bound=float(np.max(width)))
        return rim | (distance < np.asarray(width))
    distance, _ = cKDTree(v[rim]).query(v, distance_upper_bound=width)
    return rim | np.isfinite(distance)


def _neighbour_pairs(v: np.ndarray, radius: float):
    """Ordered pairs (i, j) with |x_i - x_j| < ``radius``, self-pairs included, and their
    squared distances."""
    from scipy.spatial import cKDTree

    n = len(v)
    pairs = cKDTree(v).query_pairs(radius, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
    j = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
    return i, j, np.sum((v[i] - v[j]) ** 2, axis=1)


def _kernel(i, j, d2, weight, sigma: float, radius: float, n: int):
    """The windowed Gaussian kernel ``(n, n)`` (CSR) of the pairs within ``radius``:
    a_j (1 - d^2 / radius^2)^2 exp(-d^2 / 2 sigma^2), which vanishes with its slope at
    ``radius``, so that a pair entering or leaving the ball changes nothing abruptly."""
    import scipy.sparse as sp

    keep = d2 < radius * radius
    window = (1.0 - d2[keep] / (radius * radius)) ** 2  # C1 at the radius: no jump in h
    values = weight[j[keep]] * window * np.exp(-d2[keep] / (2.0 * sigma * sigma))
    return sp.csr_matrix((values, (i[keep], j[keep])), shape=(n, n))


def shape_descriptors(mesh: Mesh, radii) -> np.ndarray:
    """h_i of every vertex at each rho of ``radii`` (module docstring), ``(S, n) float64``.

    All radii come from one pass over the pairs within the largest (``local_kernel``: a
    cell grid, dense compiled blocks; the exact kernels up to 8 radii, piecewise linear in
    d^2 beyond); the normal n_i is that of the first radius (a least-variance axis hardly
    moves with the scale). A radius per vertex (``(n,)`` arrays): one pass each
    (``local_adaptive``).

    Args:
        mesh: a valid mesh (not validated here).
        radii: S values of rho, in the mesh's units.
    """
    from .local_dense import descriptor_sums

    if np.ndim(radii[0]):  # a radius per vertex (``LocalUnits.local_rho``)
        return np.stack([shape_patches(mesh, r)[0] for r in radii])
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    return descriptor_sums(v, vertex_areas(mesh), _oriented_normals(v, f), radii)


def shape_patches(mesh: Mesh, rho: np.ndarray):
    """At a radius per vertex ``rho`` ``(n,)``: h ``(n,)``, the patch means m_{rho_i/2}
    ``(n, 3)`` and the oriented least-variance axes ``(n, 3)`` (``local_adaptive``)."""
    from .local_adaptive import adaptive_sums

    v = np.asarray(mesh.vertices, np.float64)
    normals = _oriented_normals(v, np.asarray(mesh.faces, np.int64))
    return adaptive_sums(v, vertex_areas(mesh), normals, rho)


class PairSmoother:
    """The row-normalised kernel S of ``residual_smoother``, held as its unordered pairs:
    ``S @ x`` for ``(n,)`` or ``(n, c)`` x, by ``np.bincount`` over the pairs (session 11:
    no sparse matrix to sort; on igea that was 1.8 of the smoother's 4.5 s)."""

    def __init__(self, i, j, k, area):
        self.i, self.j, self.k, self.area = i, j, k, np.asarray(area, np.float64)
        total = self._sum(self.area)
        self.scale = 1.0 / np.where(total > 0, total, 1.0)

    def _sum(self, ax):  # K x with K_ij = k_ij a_j, K_ii = a_i (the kernel is 1 at d = 0)
        n = len(ax)
        return (
            ax
            + np.bincount(self.i, self.k * ax[self.j], minlength=n)
            + np.bincount(self.j, self.k * ax[self.i], minlength=n)
        )

    def __matmul__(self, x):
        x = np.asarray(x, np.float64)
        if x.ndim == 2:
            return np.stack([self @ x[:, c] for c in range(x.shape[1])], axis=1)
        return self._sum(self.area * x) * self.scale

    def matrix(self):
        """S as a scipy CSR matrix, diag(scale) (I + K + K^T) diag(area), the product
        ``__matmul__`` takes (for ``smooth_linear``'s maps of the offsets)."""
        import scipy.sparse as sp

        n = len(self.area)
        k = sp.coo_matrix((self.k, (self.i, self.j)), shape=(n, n))
        return (sp.diags(self.scale) @ (sp.identity(n) + k + k.T) @ sp.diags(self.area)).tocsr()


def residual_smoother(mesh: Mesh, radius: float) -> PairSmoother:
    """The row-normalised kernel ``S`` (``(n, n)``, sigma = ``radius`` / 2, ``PairSmoother``)
    whose ``d - S d`` removes from a residual its local mean: the part that the shape (and
    so the descriptor) explains, leaving each unit's residuals centred on 0."""
    v = np.asarray(mesh.vertices, np.float64)
    if np.ndim(radius):  # a radius per vertex (``LocalUnits.local_rho``)
        from .local_adaptive import adaptive_pairs

        return PairSmoother(*adaptive_pairs(v, radius), vertex_areas(mesh))
    from .local_adaptive import pairs_within  # the kernel's one home (session 17)

    return PairSmoother(*pairs_within(v, radius), vertex_areas(mesh))


def shape_descriptor(mesh: Mesh, radius: float) -> np.ndarray:
    """h_i of every vertex at rho = ``radius``, ``(n,) float64`` (``shape_descriptors``)."""
    return shape_descriptors(mesh, [radius])[0]


def median_edge_length(mesh: Mesh) -> float:
    """The median length of the mesh's edges (each edge once), in the mesh's units."""
    v = np.asarray(mesh.vertices, np.float64)
    n = len(v)
    code = _unique_counts(_edge_codes(mesh.faces, n))[0]
    return float(np.median(np.linalg.norm(v[code // n] - v[code % n], axis=1)))


def descriptor_radius(mesh: Mesh, settings: LocalUnits, factor: float = 1.0):
    """rho x ``factor``, in the mesh's units: rho = ``settings.scale`` x sqrt(total area),
    or ``settings.edge_scale`` x ``median_edge_length`` where ``edge_scale`` > 0; with
    ``settings.local_rho`` > 0 a radius per vertex, ``(n,) float64`` (``local_adaptive``)."""
    if settings.local_rho > 0:
        from .local_adaptive import local_edge_length

        n = mesh.n_vertices
        code = _unique_counts(_edge_codes(mesh.faces, n))[0]
        edges = np.stack([code // n, code % n], axis=1)
        length = local_edge_length(mesh.vertices, edges, settings.local_rho)
        return settings.edge_scale * float(factor) * length
    if settings.edge_scale > 0:
        return settings.edge_scale * median_edge_length(mesh) * float(factor)
    area = float(np.sum(triangle_areas(np.asarray(mesh.vertices, np.float64), mesh.faces)))
    return settings.scale * float(np.sqrt(area)) * float(factor)


def local_coordinates(mesh: Mesh, settings: LocalUnits, factors=None, rho=None) -> np.ndarray:
    """theta_i = pi/2 + atan(h_i / h0) at rho x g for each factor g (default
    ``settings.search_factors``), ``(S, n) float32`` in (0, pi); 4 (> pi, in no interval)
    where h is not finite."""
    factors = settings.search_factors if factors is None else factors
    base = descriptor_radius(mesh, settings) if rho is None else rho
    base = base if np.ndim(base) else float(base)
    h = shape_descriptors(mesh, [base * float(g) for g in factors])
    return coordinate_of(h, settings)


def coordinate_of(h: np.ndarray, settings: LocalUnits) -> np.ndarray:
    """theta = pi/2 + atan(h / h0), float32; 4 (> pi, in no interval) where not finite;
    interleaved (``local_interleave``) where ``settings.interleave`` > 0."""
    theta = np.pi / 2 + np.arctan(np.asarray(h) / settings.h0)
    theta = np.where(np.isfinite(theta), theta, 4.0).astype(np.float32)
    if settings.interleave > 0:
        theta = interleaved(theta, settings.interleave, settings.t_deg)
    return theta


def local_coordinate(mesh: Mesh, settings: LocalUnits, factor: float = 1.0) -> np.ndarray:
    """``local_coordinates`` at one factor, ``(n,) float32``."""
    return local_coordinates(mesh, settings, [factor])[0]
