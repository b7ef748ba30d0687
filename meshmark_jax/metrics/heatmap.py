"""Where the mark lives: the mesh drawn coloured by how far each vertex moved (``plots`` extra).

``displacement_heatmap(original, marked, "moved.png")`` draws two orthographic views (along
the smallest and the middle principal direction of the vertices) with a painter's algorithm:
faces sorted back to front, each coloured by the mean displacement of its corners in % of
the bounding-box diagonal and shaded by its facing ratio so the shape stays readable.
Meshes with more than ``max_faces`` faces are drawn as depth-sorted vertex points instead.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.errors import MeshGeometryError, OutputExistsError
from ..core.mesh import Mesh

__all__ = ["displacement_heatmap", "require_matplotlib"]


def require_matplotlib() -> None:
    """Raise ``MissingExtraError`` now if matplotlib is absent (callers check before work)."""
    from ..core.extras import pyplot as _pyplot

    _pyplot()


def displacement_heatmap(
    original: Mesh,
    marked: Mesh,
    path: str | Path,
    *,
    max_faces: int = 300_000,
    dpi: int = 120,
    force: bool = False,
) -> Path:
    """Render ``marked`` coloured by per-vertex displacement from ``original`` to a PNG.

    Args:
        original: the unmarked mesh ``(n, 3)`` vertices.
        marked: the same vertices in the same order, moved (``embed``'s output).
        path: the image to write (any format matplotlib writes; ``.png`` usual).
        max_faces: above this many faces, draw vertex points instead of faces.
        dpi: resolution of the image.
        force: replace an existing file.

    Returns:
        The path written.

    Raises:
        MeshGeometryError: the vertex arrays do not correspond.
        OutputExistsError: ``path`` exists and not ``force``.
        MissingExtraError: matplotlib is not installed (``pip install 'meshmark-jax[plots]'``).
    """
    from ..core.extras import pyplot as _pyplot

    path = Path(path)
    if original.vertices.shape != marked.vertices.shape:
        raise MeshGeometryError(
            "the heatmap needs the same vertices in the same order (embed's output), got "
            f"{original.vertices.shape} and {marked.vertices.shape}"
        )
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists (use force=True / --force to replace it)")
    plt = _pyplot()
    v = np.asarray(original.vertices, np.float64)
    faces = np.asarray(marked.faces, np.int64)
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) or 1.0
    disp = 100.0 * np.linalg.norm(np.asarray(marked.vertices) - v, axis=1) / diag
    used = np.unique(faces)
    centre = v[used].mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((v[used] - centre).T))  # ascending: vecs[:, 0] thinnest
    vmax = float(disp.max()) or 1.0
    cmap = plt.get_cmap("YlOrRd")
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2), constrained_layout=True)
    for ax, view in zip(axes, (0, 1), strict=True):
        _draw_view(ax, view, v, faces, used, disp, vecs, centre, (cmap, vmax), max_faces)
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, vmax))
    fig.colorbar(mappable, ax=axes, shrink=0.8, label="vertex displacement, % of bbox diagonal")
    moved = float(np.mean(disp[used] > 0)) * 100
    fig.suptitle(f"where the mark lives: {moved:.1f} % of vertices moved, at most {vmax:.4f} %")
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _draw_view(
    ax,
    view: int,
    v: np.ndarray,
    faces: np.ndarray,
    used: np.ndarray,
    disp: np.ndarray,
    vecs: np.ndarray,
    centre: np.ndarray,
    colours: tuple,
    max_faces: int,
) -> None:
    """One orthographic view along principal direction ``vecs[:, view]`` (0 front, 1 side).

    ``v`` ``(n, 3)`` vertices, ``faces`` ``(f, 3)``, ``used`` the referenced vertices, ``disp``
    ``(n,)`` displacements (% of the diagonal), ``colours`` ``(colour map, its maximum)``.
    """
    from matplotlib.collections import PolyCollection

    cmap, vmax = colours
    depth_axis = vecs[:, view]
    right = vecs[:, 2]
    up = np.cross(depth_axis, right)
    x = (v - centre) @ np.stack([right, up], axis=1)  # (n, 2)
    depth = (v - centre) @ depth_axis
    if faces.shape[0] <= max_faces:
        tri = v[faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(normal, axis=1)
        facing = np.abs(normal @ depth_axis) / np.where(norm > 0, norm, 1.0)
        order = np.argsort(-depth[faces].mean(axis=1))  # far first (viewer at -depth)
        colour = cmap(disp[faces].mean(axis=1)[order] / vmax)
        colour[:, :3] *= (0.35 + 0.65 * facing[order])[:, None]
        ax.add_collection(PolyCollection(x[faces[order]], facecolors=colour, edgecolors="none"))
    else:
        order = used[np.argsort(-depth[used])]
        ax.scatter(
            x[order, 0],
            x[order, 1],
            c=disp[order],
            cmap=cmap,
            vmin=0,
            vmax=vmax,
            s=0.3,
            linewidths=0,
        )
    ax.set_xlim(x[used, 0].min(), x[used, 0].max())
    ax.set_ylim(x[used, 1].min(), x[used, 1].max())
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.set_title(("front", "side")[view])
