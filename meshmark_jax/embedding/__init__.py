"""The embedding layer: how a key's mark is written into a mesh.

The paper's rule (``rule``: the G1/G2 offsets and the radial move), the public ``embed``
(``embed``), and the optimiser (``optimize_problem``: the fixed problem; ``optimize``: the optax
loop; ``attack_maps``: the real attacks as differentiable maps of the offsets).
"""


def __getattr__(name: str):
    """``package.module`` without an import first: the module is loaded on first use."""
    import importlib

    try:
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
