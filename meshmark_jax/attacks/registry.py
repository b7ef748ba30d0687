"""One registry of the attacks: name, what its level means, how to run it, how it maps.

Every place that names an attack (the optimiser's attack set, ``meshmark embed --attacks``, the
experiment's presets, the studies) looks it up here, so one name means one attack with one
level unit everywhere. An entry says how the attacked vertices follow the input's (``follows``),
which is what the optimiser's differentiable map of the attack needs (``embedding.attack_maps``):

- ``"surface"``: new vertices on (or near) the input surface: simplification, subdivision; the
  optimiser writes each as the closest point's barycentric combination of the input corners;
- ``"smooth"``: the same vertices, moved by a known linear map (Laplacian smoothing);
- ``"noise"``, ``"quantize"``: the same vertices, the attack re-applied inside the loop;
- ``None``: no differentiable map (the attack is not available to the optimiser).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from ..core.errors import MeshmarkError
from ..core.mesh import Mesh
from .cut import crop
from .geometry import noise, quantize, smooth
from .remesh import simplify, subdivide
from .resample import remesh_isotropic, rescan, sdf_extract
from .similarity import reorder, similarity

__all__ = ["REGISTRY", "SMOOTH_LAMBDA", "AttackKind", "attack_kind", "check_level", "run"]

#: The Laplacian step the benchmark (Wang et al., SMI 2010) smooths with.
SMOOTH_LAMBDA = 0.03


class AttackKind(NamedTuple):
    """One attack of the registry.

    Attributes:
        name: its one name.
        level: what its level means (units).
        apply: ``(mesh, level, seed) -> Mesh``, the real attack.
        follows: how its vertices follow the input's (module docstring), or None.
        label: the name of its rows in the experiment's result tables.
        check: ``level -> problem or ""``: why a level is not valid.
    """

    name: str
    level: str
    apply: Callable[[Mesh, float, int], Mesh]
    follows: str | None
    label: str
    check: Callable[[float], str]


def _fraction(level: float) -> str:
    return "" if 0.0 < level < 1.0 else "the fraction of faces removed must lie in (0, 1)"


def _count(level: float) -> str:
    return "" if level >= 1 and level == int(level) else "level must be a positive integer"


def _positive(level: float) -> str:
    return "" if level > 0 else "level must be positive"


def _any(level: float) -> str:
    return ""


def _simplifier(method: str):
    return lambda mesh, level, seed: simplify(mesh, level, method=method)


def _subdivider(scheme: str):
    return lambda mesh, level, seed: subdivide(mesh, scheme=scheme)


_KINDS = (
    AttackKind(
        "quadric",
        "fraction of faces removed (fast-simplification quadric collapse)",
        _simplifier("quadric"),
        "surface",
        "simplification",
        _fraction,
    ),
    AttackKind(
        "vtk",
        "fraction of faces removed (VTK decimate_pro)",
        _simplifier("vtk"),
        "surface",
        "simplification",
        _fraction,
    ),
    AttackKind(
        "smooth",
        f"Laplacian smoothing iterations, lambda {SMOOTH_LAMBDA}",
        lambda m, lv, s: smooth(m, int(lv), lam=SMOOTH_LAMBDA),
        "smooth",
        "smoothing",
        _count,
    ),
    AttackKind(
        "noise",
        "uniform noise amplitude, % of the mean vertex distance to the centroid",
        lambda m, lv, s: noise(m, lv, seed=s),
        "noise",
        "noise",
        _positive,
    ),
    AttackKind(
        "quantize",
        "bits per coordinate",
        lambda m, lv, s: quantize(m, int(lv)),
        "quantize",
        "quantization",
        _count,
    ),
    AttackKind(
        "loop",
        "Loop subdivision (level ignored)",
        _subdivider("loop"),
        "surface",
        "subdivision",
        _any,
    ),
    AttackKind(
        "midpoint",
        "midpoint subdivision (level ignored)",
        _subdivider("midpoint"),
        "surface",
        "subdivision",
        _any,
    ),
    AttackKind(
        "crop",
        "fraction of the vertices cut away by a random plane",
        lambda m, lv, s: crop(m, lv, seed=s),
        None,
        "crop",
        _fraction,
    ),
    AttackKind(
        "similarity",
        "a random similarity (level ignored)",
        lambda m, lv, s: similarity(m, rotation=None, seed=s),
        None,
        "similarity",
        _any,
    ),
    AttackKind(
        "reorder",
        "a random vertex order (level ignored)",
        lambda m, lv, s: reorder(m, seed=s),
        None,
        "reorder",
        _any,
    ),
    AttackKind(
        "remesh",
        "isotropic re-meshing, target edge in input mean edges",
        lambda m, lv, s: remesh_isotropic(m, lv),
        None,
        "remesh",
        _positive,
    ),
    AttackKind(
        "rescan",
        "re-scan: surface samples per input vertex, screened Poisson depth 9",
        lambda m, lv, s: rescan(m, int(lv * m.n_vertices), seed=s),
        None,
        "rescan",
        _positive,
    ),
    AttackKind(
        "sdf",
        "signed-distance extraction, grid cells along the longest side",
        lambda m, lv, s: sdf_extract(m, int(lv)),
        None,
        "sdf",
        _count,
    ),
)
#: name -> its ``AttackKind``.
REGISTRY: dict[str, AttackKind] = {k.name: k for k in _KINDS}
#: Older spellings still accepted: the function name for the default simplifier.
_ALIASES = {"simplify": "quadric"}


def attack_kind(name: str) -> AttackKind:
    """The registry's entry for ``name`` (or an accepted older spelling of it)."""
    kind = REGISTRY.get(_ALIASES.get(name, name))
    if kind is None:
        raise MeshmarkError(f"unknown attack {name!r} (one of {', '.join(REGISTRY)})")
    return kind


def check_level(name: str, level) -> tuple[str, float]:
    """``(name, level)`` validated: the registry's name and the level as a float."""
    kind = attack_kind(name)
    try:
        level = float(level)
    except (TypeError, ValueError):
        raise MeshmarkError(f"{kind.name}: the level must be a number, got {level!r}") from None
    if problem := kind.check(level):
        raise MeshmarkError(f"{kind.name}: {problem}, got {level:g}")
    return kind.name, level


def run(mesh: Mesh, name: str, level: float, seed: int = 0) -> Mesh:
    """The real attack ``name`` at ``level`` on ``mesh`` (``seed`` for the random ones)."""
    name, level = check_level(name, level)
    return REGISTRY[name].apply(mesh, level, seed)
