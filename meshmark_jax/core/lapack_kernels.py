"""Load jaxlib's CPU LAPACK kernels without importing all of SciPy's ``linalg``.

jaxlib takes its CPU LAPACK kernels (the frame's 3 x 3 ``eigh``) from SciPy's Cython modules
``scipy.linalg.cython_blas`` and ``cython_lapack``, which it imports the first time such an
operation is lowered. Importing them the usual way runs ``scipy.linalg``'s package
``__init__``, which loads the whole of SciPy's linear algebra: 0.3-0.9 s on the project's
2-core machine, about a tenth of a ``meshmark detect`` call with a warm compilation cache. The
two Cython modules themselves load in 0.02 s.

``preload`` imports just those two under a placeholder parent package, lets jaxlib take its
kernels from them, and removes the placeholder, so that a later ``import scipy.linalg`` runs
the real package as usual (it finds the two modules already loaded). Where anything differs
from what is expected (another jaxlib, SciPy absent, ``scipy.linalg`` already imported) it
does nothing and jaxlib imports SciPy its own way: the result is the same, only slower.
"""

from __future__ import annotations

import sys
import types
from pathlib import Path

__all__ = ["preload"]

_done = False


def preload() -> bool:
    """Initialise jaxlib's LAPACK kernels cheaply, once; True when this call did it."""
    global _done
    if _done or "scipy.linalg" in sys.modules:
        _done = True
        return False
    _done = True
    try:
        import scipy
        from jaxlib import lapack
    except ImportError:
        return False
    placeholder = types.ModuleType("scipy.linalg")
    placeholder.__path__ = [str(Path(scipy.__file__).parent / "linalg")]
    sys.modules["scipy.linalg"] = placeholder
    try:
        import scipy.linalg.cython_blas  # noqa: F401
        import scipy.linalg.cython_lapack  # noqa: F401

        lapack._lapack.initialize()
        return True
    except Exception:  # an unexpected jaxlib or SciPy: let jaxlib do it its own way
        return False
    finally:
        if sys.modules.get("scipy.linalg") is placeholder:
            del sys.modules["scipy.linalg"]
        if vars(scipy).get("linalg") is placeholder:  # not getattr: SciPy's lazy loader
            delattr(scipy, "linalg")
