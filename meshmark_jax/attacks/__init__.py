"""The benchmark's attacks (Wang, Lavoue, Denis, Baskurt et al., SMI 2010), each a pure function.

Every attack takes a ``Mesh`` and returns a *new* ``Mesh``; input arrays are never modified.
Random attacks take an explicit ``seed`` (``np.random.default_rng(seed)``), so the same call
gives the same mesh. Levels mean what the benchmark's attack tool means:

* noise: amplitude in % of the mean distance of the vertices to their centroid;
* smoothing: Laplacian, ``v += lambda (mean of the 1-ring - v)`` with ``lambda = 0.03``;
* quantisation: ``2^R`` levels per axis over the bounding box;
* simplification: the fraction of faces removed (on a closed manifold mesh ``E = 3F/2``, so this
  is also the fraction of edges the benchmark's edge collapse removes);
* cropping: the fraction of vertices cut away by a plane.

Attacks that keep the vertex count and order (similarity, noise, smoothing, quantisation, flip)
keep vertex correspondence, so vertex metrics (SNR, displacement) apply to them.

The attacks live by kind: ``similarity`` (similarity, rotation, flip, reordering),
``geometry`` (noise, smoothing, quantisation: vertices moved in place), ``remesh``
(simplification, subdivision: new connectivity), ``resample`` (isotropic re-meshing, re-scan,
signed-distance extraction: the same surface sampled anew; the ``resample`` extra) and ``cut``
(cropping, added geometry). Every
one is importable from here; ``chain``, ``ATTACKS`` and ``standard_attack_set`` compose them.
``registry`` names each attack once (``REGISTRY``, ``run``): its level unit, how to run it at a
level, and how its vertices follow the input's (what the optimiser's maps need).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from ..core.errors import MeshmarkError
from ..core.mesh import Mesh
from ._checks import _check_mesh
from .cut import add_mesh, add_triangles, crop
from .geometry import noise, quantize, smooth
from .registry import REGISTRY, AttackKind, attack_kind, run
from .remesh import simplify, subdivide
from .resample import remesh_isotropic, rescan, sdf_extract
from .similarity import flip, random_rotation_matrix, reorder, rotate, similarity

Attack = Callable[[Mesh], Mesh]

__all__ = [
    "ATTACKS",
    "REGISTRY",
    "Attack",
    "AttackKind",
    "attack_kind",
    "add_mesh",
    "add_triangles",
    "chain",
    "crop",
    "flip",
    "noise",
    "quantize",
    "random_rotation_matrix",
    "remesh_isotropic",
    "reorder",
    "rescan",
    "rotate",
    "run",
    "sdf_extract",
    "similarity",
    "simplify",
    "smooth",
    "standard_attack_set",
    "subdivide",
]


def chain(mesh: Mesh, *attacks: Attack) -> Mesh:
    """Apply attacks in order: ``chain(m, f, g) == g(f(m))``.

    Args:
        mesh: input mesh.
        *attacks: callables ``Mesh -> Mesh`` (e.g. ``functools.partial(noise, ...)``).
    """
    _check_mesh(mesh)
    out = mesh
    for attack in attacks:
        if not callable(attack):
            raise MeshmarkError(f"every attack must be a callable Mesh -> Mesh, got {attack!r}")
        out = attack(out)
    return out


ATTACKS: dict[str, Callable[..., Mesh]] = {
    "similarity": similarity,
    "rotate": rotate,
    "flip": flip,
    "reorder": reorder,
    "simplify": simplify,
    "noise": noise,
    "smooth": smooth,
    "quantize": quantize,
    "subdivide": subdivide,
    "crop": crop,
}


def standard_attack_set(
    seed: int = 0, simplify_method: str = "quadric"
) -> list[tuple[str, float | int | str, Attack]]:
    """The benchmark's attacks at its levels, as ``(name, level, attack)`` triples.

    Levels: noise 0.05/0.1/0.3/0.5 % (uniform), smoothing 5/10/30/50 iterations
    (lambda 0.03), quantisation 11/10/9/8/7 bits, simplification 10/30/50/70 % of faces,
    midpoint and Loop subdivision, cropping 10/30/50 % of vertices, a random similarity
    (rotation, scale in [0.5, 2], translation) and a random reordering. The sqrt(3)
    subdivision of the benchmark is not included.

    Args:
        seed: seed passed to every random attack.
        simplify_method: ``"quadric"`` or ``"vtk"`` (needs the ``vtk`` extra).
    """
    rng = np.random.default_rng(seed)
    scale = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    translation = tuple(float(x) for x in rng.uniform(-1.0, 1.0, 3))
    p = functools.partial
    attacks: list[tuple[str, float | int | str, Attack]] = [
        (
            "similarity",
            "random",
            p(similarity, rotation=None, scale=scale, translation=translation, seed=seed),
        ),
        ("reorder", "random", p(reorder, seed=seed)),
    ]
    # registry name -> (the tables' level, the registry's level): percent for fractions
    levels = {
        "noise": [(a, a) for a in (0.05, 0.1, 0.3, 0.5)],
        "smooth": [(n, n) for n in (5, 10, 30, 50)],
        "quantize": [(r, r) for r in (11, 10, 9, 8, 7)],
        simplify_method: [(pct, pct / 100) for pct in (10, 30, 50, 70)],
        "midpoint": [("midpoint", 0)],
        "loop": [("loop", 0)],
        "crop": [(pct, pct / 100) for pct in (10, 30, 50)],
    }
    for name, pairs in levels.items():
        label = attack_kind(name).label
        attacks += [(label, shown, p(run, name=name, level=lv, seed=seed)) for shown, lv in pairs]
    return attacks
