"""``meshmark attack``: run registry attacks on a mesh file, into a new file.

An owner's robustness check before publishing: attack a marked copy the way a pirate would
(``meshmark attack marked.obj attacked.obj quadric:0.5,noise:0.1``), then ``meshmark detect``
the result. The attacks are those of ``attacks.registry`` (``meshmark attack --list``), run in
the order given, each with ``--seed``.
"""

from __future__ import annotations

from pathlib import Path

from ..core.errors import MeshmarkError
from .common import _parse_attacks

__all__ = ["cmd_attack"]


def _listing() -> str:
    from ..attacks.registry import REGISTRY

    width = max(len(name) for name in REGISTRY)
    return "\n".join(f"{name:<{width}}  {kind.level}" for name, kind in REGISTRY.items())


def cmd_attack(args) -> int:
    if args.list:
        print(_listing())
        return 0
    if args.input is None or args.output is None or args.attacks is None:
        raise MeshmarkError(
            "meshmark attack INPUT OUTPUT NAME:LEVEL[,NAME:LEVEL...] "
            "(meshmark attack --list names the attacks)"
        )
    from ..attacks.registry import check_level, run
    from ..io import load_mesh, save_mesh

    steps = [
        check_level(name, level)
        for name, level in _parse_attacks(args.attacks, "attack", optional_level=True)
    ]
    if Path(args.output).resolve() == Path(args.input).resolve():
        raise MeshmarkError(f"{args.output}: the output must be a new file, not the input")
    mesh = out = load_mesh(args.input)
    for name, level in steps:
        out = run(out, name, level, seed=args.seed)
    save_mesh(out, args.output, force=args.force)  # read back before it is kept
    done = ", ".join(f"{name}:{level:g}" for name, level in steps)
    print(
        f"{args.input} ({mesh.n_vertices} vertices) -> {done} -> {args.output} "
        f"({out.n_vertices} vertices, {out.n_faces} faces)"
    )
    return 0
