"""The import paths of 0.2.0: refused since 0.4.0, with the new path named.

In 0.2.0 the package was flat (``meshmark_jax.frame``, ``meshmark_jax.detect``, ...). The
modules live in layer subpackages (``core``, ``detection``, ``embedding``, ``metrics``,
``io``) since 0.3.0, which answered the old paths for one release with a
``DeprecationWarning``. Since 0.4.0 a meta-path finder answers an old dotted path with a
``ModuleNotFoundError`` that names the module's home, so an old script fails with the fix in
its message. ``lazy_submodules`` gives the subpackages their attribute access to modules not
yet imported.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

LAYERS = {
    "core": (
        "errors",
        "params",
        "mesh",
        "padding",
        "lapack_kernels",
        "compile_cache",
        "progress",
        "frame",
        "operator",
        "analysis",
        "streams",
        "keys",
        "statistics",
        "score",
    ),
    "detection": ("soft", "batched", "candidates", "crop", "search", "detect", "scan"),
    "embedding": ("rule", "embed", "optimize", "optimize_problem", "attack_maps"),
    "metrics": ("proximity", "heatmap"),
    "io": ("record",),
}
#: old module name (without the package prefix) -> its home now
OLD_PATHS = {name: f"{layer}.{name}" for layer, names in LAYERS.items() for name in names}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finder and loader of the old paths: ``meshmark_jax.<old>`` -> ``meshmark_jax.<new>``."""

    def __init__(self, package: str):
        self.package = package

    def find_spec(self, fullname, path=None, target=None):
        prefix, _, name = fullname.rpartition(".")
        if prefix != self.package or name not in OLD_PATHS:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        raise ModuleNotFoundError(moved(self.package, spec.name.rpartition(".")[2]), name=spec.name)

    def exec_module(self, module) -> None:  # never reached: create_module refuses
        raise ModuleNotFoundError(module.__name__)


def moved(package: str, name: str) -> str:
    """The message for the old path ``package.name``."""
    new = f"{package}.{OLD_PATHS[name]}"
    return (
        f"{package}.{name} moved to {new} in 0.3.0, and the old path was removed in 0.4.0: "
        f"import {new}"
    )


def install(package: str) -> None:
    """Answer the old paths of ``package`` (idempotent)."""
    if not any(isinstance(f, _Alias) and f.package == package for f in sys.meta_path):
        sys.meta_path.append(_Alias(package))


def lazy_submodules(package: str):
    """A module ``__getattr__`` for ``package``: ``package.module`` loads the module on first
    use, so ``mm.core.score`` works without an import first."""

    def __getattr__(name: str):
        try:
            return importlib.import_module(f".{name}", package)
        except ModuleNotFoundError as exc:
            if exc.name != f"{package}.{name}":
                raise
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None

    return __getattr__
