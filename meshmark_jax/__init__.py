"""meshmark-jax: blind robust watermarking of 3D meshes (Zafeiriou, Tefas, Pitas, ICIP 2005).

Pipeline: mesh -> canonical frame -> neighbourhood operator -> key schedule -> embed / detect.

The public names are loaded on first use (PEP 562 module ``__getattr__``): ``import
meshmark_jax`` itself imports neither JAX nor SciPy, so the ``meshmark`` command answers
``--help`` at once, and ``meshmark_jax.detect`` pulls in JAX and the detector only, never the
evaluation code (experiments, plots, attacks, metrics, scans) or its dependencies.
"""

from __future__ import annotations

import importlib
import sys
import types

from . import _compat
from .core.errors import (
    MarkNotTakenError,
    MeshFormatError,
    MeshGeometryError,
    MeshmarkError,
    MissingExtraError,
    NotAMeshError,
    OutputExistsError,
    SecretError,
)

__version__ = "0.9.0"

#: public name -> the submodule defining it (imported when the name is first used)
_LAZY = {
    "Analysis": "core.analysis",
    "analyse": "core.analysis",
    "Detection": "detection.detect",
    "DetectionBatch": "detection.detect",
    "detect": "carriers.default",
    "detect_many": "carriers.default",
    "embed": "carriers.default",
    "ExperimentResult": "evaluation",
    "run_experiment": "evaluation",
    "Frame": "core.frame",
    "canonical_frame": "core.frame",
    "Key": "core.keys",
    "Schedule": "core.keys",
    "schedule": "core.keys",
    "Mesh": "core.mesh",
    "make_mesh": "core.mesh",
    "bundled_mesh_path": "io",
    "load_mesh": "io",
    "save_mesh": "io",
    "Params": "core.params",
    "Part": "parts",
    "Scene": "parts",
    "detect_scene": "parts",
    "embed_scene": "parts",
    "load_scene": "parts",
    "SoftDetection": "detection.soft",
    "soft_ratio": "detection.soft",
}
#: subpackages and modules reachable as attributes without an explicit import
_SUBMODULES = frozenset(
    {
        "attacks",
        "carriers",
        "cli",
        "core",
        "detection",
        "embedding",
        "evaluation",
        "io",
        "metrics",
        "parts",
    }
)


class _Package(types.ModuleType):
    """The package's module type: importing the 0.2.0 path ``meshmark_jax.detect`` (or
    ``meshmark_jax.embed``, see ``_compat``) binds that module on the package, where the
    public function of the same name (``_LAZY``) must stay."""

    def __setattr__(self, name: str, value) -> None:
        if isinstance(value, types.ModuleType) and name in _LAZY:
            home = importlib.import_module(f".{_LAZY[name]}", __name__)
            value = getattr(home, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
_compat.install(__name__)


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value  # later lookups skip this function
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    if name in _compat.OLD_PATHS:  # 0.2.0's flat modules: refused with their home named
        raise AttributeError(_compat.moved(__name__, name))
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | _SUBMODULES)


__all__ = [
    "Analysis",
    "Detection",
    "DetectionBatch",
    "ExperimentResult",
    "Frame",
    "Key",
    "Mesh",
    "MarkNotTakenError",
    "MeshFormatError",
    "MeshGeometryError",
    "MeshmarkError",
    "MissingExtraError",
    "NotAMeshError",
    "OutputExistsError",
    "Params",
    "Part",
    "Scene",
    "Schedule",
    "SecretError",
    "analyse",
    "bundled_mesh_path",
    "canonical_frame",
    "detect",
    "detect_many",
    "detect_scene",
    "embed",
    "embed_scene",
    "load_mesh",
    "load_scene",
    "make_mesh",
    "run_experiment",
    "save_mesh",
    "schedule",
    "SoftDetection",
    "soft_ratio",
]
