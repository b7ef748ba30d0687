"""Attack presets of the studies: the paper's Fig. 3 and the benchmark's attack set.

An attack is ``(name, level, callable)`` with ``callable: Mesh -> Mesh`` (``None``: no
attack). ``paper_attacks`` is the paper's simplification experiment (Zafeiriou, Tefas and
Pitas 2005, Fig. 3); ``benchmark_attacks`` the attacks of the mesh-watermarking benchmark
(Wang et al., SMI 2010), from ``attacks.standard_attack_set``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

from .. import attacks
from ..core.errors import MeshmarkError
from ..core.mesh import Mesh

__all__ = [
    "PAPER_LEVELS",
    "PRESETS",
    "AttackSpec",
    "benchmark_attacks",
    "paper_attacks",
    "resolve_attacks",
]

AttackSpec = tuple[str, object, Callable[[Mesh], Mesh] | None]

#: Levels of the paper's Fig. 3 (percent of faces removed); the paper used 15-50 %.
PAPER_LEVELS = (0, 15, 30, 40, 50)
PRESETS = ("paper", "benchmark")


def paper_attacks(
    simplifiers: Sequence[str] = ("quadric",), levels: Sequence[float] = PAPER_LEVELS
) -> list[AttackSpec]:
    """The paper's experiment: simplification at ``levels`` percent, for each simplifier.

    Level 0 (no attack) is listed once, as ``("none", 0, None)``.

    Args:
        simplifiers: ``"quadric"`` (edge collapse) and/or ``"vtk"`` (Schroeder decimation).
        levels: percentages of faces removed.
    """
    out: list[AttackSpec] = []
    if any(float(lv) == 0 for lv in levels):
        out.append(("none", 0, None))
    for method in simplifiers:
        if method not in attacks.REGISTRY or attacks.REGISTRY[method].label != "simplification":
            raise MeshmarkError(f"simplifier must be 'quadric' or 'vtk', got {method!r}")
        for lv in levels:
            if float(lv) != 0:
                fn = functools.partial(attacks.run, name=method, level=float(lv) / 100)
                out.append((method, lv, fn))
    return out


def benchmark_attacks(seed: int = 0, simplifier: str = "quadric") -> list[AttackSpec]:
    """No attack plus ``attacks.standard_attack_set(seed, simplifier)`` (Wang et al. 2010)."""
    return [("none", 0, None), *attacks.standard_attack_set(seed, simplify_method=simplifier)]


def resolve_attacks(spec, seed: int, simplifier: str) -> list[AttackSpec]:
    """A preset name (``PRESETS``) or a list of ``(name, level, callable)``, checked."""
    if isinstance(spec, str):
        if spec == "paper":
            sims = ("quadric", "vtk") if simplifier == "both" else (simplifier,)
            return paper_attacks(sims)
        if spec == "benchmark":
            return benchmark_attacks(seed, "quadric" if simplifier == "both" else simplifier)
        raise MeshmarkError(f"unknown attack preset {spec!r} (expected one of {PRESETS})")
    out = []
    for item in spec:
        if len(item) != 3 or not (item[2] is None or callable(item[2])):
            raise MeshmarkError(
                f"each attack must be (name, level, callable or None), got {item!r}"
            )
        out.append((str(item[0]), item[1], item[2]))
    if not out:
        raise MeshmarkError("the attack list is empty")
    return out
