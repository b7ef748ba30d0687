"""The affine frame (``Params(frame="affine")``): whiten by the volume covariance first.

The canonical frame (``frame.py``) is invariant to similarities only: a stretch of a few
percent along an oblique axis turns the polar angles by more than an interval (issue 21,
``benchmarks/RESULTS-stretch.md``). The affine frame puts an affine normalisation in front
of it. With the solid's volume moments (mean ``c``, covariance ``C``) the whitening

.. math::

    w(x) = W (x - c), \\qquad W = C^{-1/2} \\sqrt{\\operatorname{mean}(\\lambda(C))}

maps the mesh ``X`` and any affine image ``A X + t`` of it to two point sets that differ by a
rotation only: ``c(AX + t) = A c(X) + t`` and ``C(AX) = A C(X) A^T``, so
``W(AX) A = Q W(X)`` with ``Q`` orthogonal. The similarity frame (centroid, surface-moment
principal axis, sign rule), computed on the whitened mesh, fixes ``Q``. (The scale factor
keeps the whitened mesh about the size of the original; the frame does not depend on it.)

The *volume* moments are used because they transform exactly; the surface moments do not
(the area element of a face changes by ``|A^{-T} n|`` with its normal). They are sums over
signed tetrahedra from one apex. For an open mesh each boundary loop is closed by a cone to
the mean of the loop's vertices (``boundary_caps``), itself affine-covariant, so the solid is
defined, and independent of the apex, for bunny-like meshes with holes. A flat sheet (one
added triangle, a scanned patch) closes to zero volume: it does not move the moments at all.

Embedding: ``Y = w^{-1}(embed(w(X)))`` (``affine_embed.whitened_embedding``); detection: the usual
detector on ``w_Y'(Y')``, ``w`` computed from the suspect alone, so the test is one frame
and its p-value is as exact as the similarity frame's. Marks made in one frame are not found
in the other: the setting travels with the mark record.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.errors import MeshGeometryError
from ..core.mesh import Mesh
from ..core.padding import padded_size
from ..core.params import Params

__all__ = [
    "MIN_SOLIDITY",
    "AffineFrame",
    "affine_frame",
    "boundary_caps",
    "closed_solid",
    "closed_whitening",
    "to_similarity",
    "volume_moments",
    "whiten",
]

#: Below this |volume| / area^(3/2) (a sphere: 0.094) the volume covariance is not used:
#: the mesh is a sheet, or too open for its cones to make a solid of it.
MIN_SOLIDITY = 2e-3
#: Largest share of inconsistently oriented edges (the same directed edge in two faces).
MAX_MISORIENTED = 0.01


class AffineFrame(NamedTuple):
    """The whitening ``w(x) = matrix @ (x - center)`` of one mesh (host, float64).

    Attributes:
        matrix: ``(3, 3)`` symmetric W.
        center: ``(3,)`` centroid of the solid.
        volume: the solid's volume (mesh units cubed; sign of the face orientation).
        eigenvalues: ``(3,)`` eigenvalues of the volume covariance, ascending.
    """

    matrix: np.ndarray
    center: np.ndarray
    volume: float
    eigenvalues: np.ndarray

    def apply(self, vertices: np.ndarray) -> np.ndarray:
        """``(n, 3)`` whitened positions."""
        return (np.asarray(vertices, np.float64) - self.center) @ self.matrix.T

    def invert(self, whitened: np.ndarray) -> np.ndarray:
        """``(n, 3)`` positions of whitened ones (``apply``'s inverse)."""
        return np.asarray(whitened, np.float64) @ np.linalg.inv(self.matrix).T + self.center


@jax.jit
def volume_moments(vertices: jax.Array, faces: jax.Array):
    """Volume, centroid and covariance of the solid bounded by closed ``faces``.

    Each face (a, b, c) spans a signed tetrahedron with the origin, of volume
    ``v = a . (b x c) / 6``, first moment ``v (a + b + c) / 4`` and second moment
    ``v / 20 (a a^T + b b^T + c c^T + s s^T)``, ``s = a + b + c``; over a closed surface the
    sums do not depend on the origin.

    Args:
        vertices: ``(n, 3) float32``, best centred near the solid (rounding).
        faces: ``(f, 3) int32``, closed and consistently oriented; faces ``(i, i, i)`` (the
            padding) have zero volume.

    Returns:
        ``(volume (), centroid (3,), covariance (3, 3))``.
    """
    tri = vertices[faces]  # (f, 3, 3)
    vol = jnp.einsum("fi,fi->f", tri[:, 0], jnp.cross(tri[:, 1], tri[:, 2])) / 6.0
    total = jnp.sum(vol)
    s = jnp.sum(tri, axis=1)
    centroid = jnp.sum(vol[:, None] * s, axis=0) / (4.0 * total)
    outer = jnp.einsum("fki,fkj->fij", tri, tri) + jnp.einsum("fi,fj->fij", s, s)
    second = jnp.einsum("f,fij->ij", vol, outer) / (20.0 * total)
    return total, centroid, second - jnp.outer(centroid, centroid)


def boundary_caps(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Cone caps closing every boundary loop (host).

    A boundary edge is an edge of one face only. The boundary edges are grouped into loops
    (connected components, ``candidates.component_labels``); loop k gets an apex vertex
    ``n_vertices + k`` and, for every boundary edge a -> b (as its face orients it), the cap
    triangle (b, a, apex), which orients the cap like the surface.

    Returns:
        ``(caps (c, 3) int64, loop (m,) int64)``: the cap triangles, and for each apex the
        boundary vertices it is the mean of as ``loop_vertex`` rows: ``loop[j]`` is the loop
        of the j-th vertex of ``np.unique(boundary vertices)``.
    """
    return _caps(_EdgeSort(faces, n_vertices))


class _EdgeSort:
    """The directed edges a -> b of ``faces`` (``(3f,)`` each, face by face), their undirected
    codes ``lo n + hi`` and, sorted once (session 13: one unstable sort for the boundary and
    the orientation checks, in place of a stable ``argsort`` and a second sort), the codes
    ``2 (lo n + hi) + (a > b)``: a one-to-one code of the directed edge whose sorted order is
    also that of the undirected codes."""

    def __init__(self, faces: np.ndarray, n_vertices: int):
        f = np.asarray(faces, np.int64).reshape(-1, 3)
        self.n_vertices = n_vertices
        self.a, self.b = f.reshape(-1), f[:, [1, 2, 0]].reshape(-1)
        self.code = np.minimum(self.a, self.b) * n_vertices + np.maximum(self.a, self.b)
        self.sorted = np.sort(2 * self.code + (self.a > self.b))

    def misoriented_share(self) -> float:
        """Share of directed edges that another face also runs in the same direction."""
        s = self.sorted
        return float(np.count_nonzero(s[1:] == s[:-1])) / max(s.size, 1)

    def boundary(self) -> np.ndarray:
        """``(3f,) bool``: the edges of one face only (a closed mesh: none, found at once)."""
        u = self.sorted >> 1  # the undirected codes, sorted
        single = np.ones(u.size, bool)
        repeat = u[1:] == u[:-1]
        single[1:] &= ~repeat
        single[:-1] &= ~repeat
        once = u[single]
        out = np.zeros(u.size, bool)
        if once.size == 0:
            return out
        # only edges with both ends on the boundary can be boundary edges: look those up
        ends = np.zeros(self.n_vertices, bool)
        ends[once // self.n_vertices] = ends[once % self.n_vertices] = True
        maybe = np.flatnonzero(ends[self.a] & ends[self.b])
        at = np.minimum(np.searchsorted(once, self.code[maybe]), once.size - 1)
        out[maybe] = once[at] == self.code[maybe]
        return out


def _caps(edges: _EdgeSort) -> tuple[np.ndarray, np.ndarray]:
    """``boundary_caps`` of the faces of ``edges``."""
    from .candidates import component_labels

    edge = edges.boundary()
    if not edge.any():
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    ba, bb = edges.a[edge], edges.b[edge]
    verts, local = np.unique(np.concatenate([ba, bb]), return_inverse=True)
    la, lb = local[: ba.size], local[ba.size :]
    loop = component_labels(verts.size, np.stack([la, lb, lb], axis=1))
    apex = edges.n_vertices + loop[la]
    return np.stack([bb, ba, apex], axis=1), loop


def _misoriented_share(faces: np.ndarray, n_vertices: int) -> float:
    """Share of directed edges that another face also runs in the same direction."""
    return _EdgeSort(faces, n_vertices).misoriented_share()


def closed_solid(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """The mesh with every boundary loop closed by its cone cap (``boundary_caps``): vertices
    ``(n + loops, 3) float64`` (the loops' apexes, each the mean of its loop's vertices,
    appended after the mesh's own) and faces with the caps appended (a closed mesh as it is)."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    return _capped(v, f, *boundary_caps(f, v.shape[0]))


def _capped(v: np.ndarray, f: np.ndarray, caps: np.ndarray, loop: np.ndarray):
    """``closed_solid`` of vertices ``v`` and faces ``f`` given their ``boundary_caps``."""
    if caps.size:
        boundary = np.unique(np.concatenate([caps[:, 0], caps[:, 1]]))
        n_loops = int(loop.max()) + 1
        counts = np.bincount(loop, minlength=n_loops)[:, None]
        sums = np.stack([np.bincount(loop, v[boundary, k], n_loops) for k in range(3)], 1)
        v = np.concatenate([v, sums / counts])
        f = np.concatenate([f, caps])
    return v, f


def closed_whitening(mesh: Mesh) -> tuple[Mesh, AffineFrame]:
    """``closed_solid`` of the whitened mesh, as a ``Mesh``, and the ``AffineFrame``:
    ``Mesh(*closed_solid(whiten(mesh)[0]))`` bit for bit, with the boundary loops found once
    (the whitened mesh has the same faces, so the same caps; session 13)."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    edges = _EdgeSort(f, v.shape[0])
    caps, loop = _caps(edges)
    frame = affine_frame(mesh, _capped(v, f, caps, loop), edges.misoriented_share())
    return Mesh(*_capped(frame.apply(v), f, caps, loop)), frame


#: The name of session 11 and before (private; kept for its importers).
_closed_solid = closed_solid


def affine_frame(mesh: Mesh, solid=None, misoriented: float | None = None) -> AffineFrame:
    """The whitening of a mesh (moments in ``jit`` float32 on centred, scaled coordinates;
    ``solid``: its ``closed_solid``, and ``misoriented``: its share of misoriented edges,
    computed if omitted).

    Raises:
        MeshGeometryError: the mesh bounds no solid the frame can use: inconsistently
            oriented faces, a sheet, or openings so large that the closed solid is flat
            (``MIN_SOLIDITY``).
    """
    n = mesh.n_vertices
    if misoriented is None:
        misoriented = _misoriented_share(mesh.faces, n)
    if misoriented > MAX_MISORIENTED:
        raise MeshGeometryError(
            "the affine frame needs consistently oriented faces (over 1 % of the edges run "
            "the same way in two faces); re-orient the mesh or use frame='similarity'"
        )
    v, f = closed_solid(mesh) if solid is None else solid
    mid = v[:n].mean(axis=0)
    scale = float(np.max(np.ptp(v, axis=0)))
    x = np.zeros((padded_size(v.shape[0]), 3), np.float32)
    x[: v.shape[0]] = (v - mid) / scale
    faces = np.zeros((padded_size(f.shape[0]), 3), np.int32)  # padding: (0, 0, 0)
    faces[: f.shape[0]] = f
    moments = volume_moments(x, faces)  # dispatched: the host's area overlaps it
    area = _total_area(v, f) / scale**2
    vol, centroid, cov = (np.asarray(a, np.float64) for a in moments)
    ev, basis = np.linalg.eigh(cov) if np.all(np.isfinite(cov)) else (np.zeros(3), None)
    if basis is None or abs(vol) < MIN_SOLIDITY * area**1.5 or ev[0] <= 1e-9 * ev[2]:
        raise MeshGeometryError(
            f"the affine frame needs a solid: this mesh closes to a volume of "
            f"{abs(vol) / max(area, 1e-30) ** 1.5:.2g} x area^1.5 (a sphere 0.094, limit "
            f"{MIN_SOLIDITY:g}): a sheet or a largely open surface; use frame='similarity'"
        )
    matrix = basis @ np.diag(ev**-0.5) @ basis.T * np.sqrt(ev.mean())
    return AffineFrame(matrix, centroid * scale + mid, float(vol) * scale**3, ev * scale**2)


def _total_area(v: np.ndarray, f: np.ndarray) -> float:
    """``triangle_areas(v, f).sum()`` bit for bit (the same products, in the same order),
    from 1-D gathers of the coordinate rows (a third of the fancy-indexed gathers' time)."""
    rows = np.ascontiguousarray(v.T)
    ft = np.ascontiguousarray(np.asarray(f, np.int64).T)
    p0 = [np.take(rows[d], ft[0]) for d in range(3)]
    a = [np.take(rows[d], ft[1]) - p0[d] for d in range(3)]
    b = [np.take(rows[d], ft[2]) - p0[d] for d in range(3)]
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    return float((0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)).sum())


def whiten(mesh: Mesh) -> tuple[Mesh, AffineFrame]:
    """The whitened mesh ``w(X)`` (same faces) and its ``AffineFrame``."""
    frame = affine_frame(mesh)
    return Mesh(frame.apply(mesh.vertices), np.array(mesh.faces, copy=True)), frame


def to_similarity(mesh: Mesh, params: Params) -> tuple[Mesh, Params]:
    """What the similarity-frame pipeline is given for ``params.frame``.

    ``"similarity"``: the mesh and ``params`` as they are; ``"affine"``: the whitened mesh
    and ``params`` with ``frame="similarity"`` (the pipeline after the whitening is the
    similarity frame's, and shares its compilations).
    """
    if params.frame != "affine":
        return mesh, params
    return whiten(mesh)[0], params.replace(frame="similarity")
