"""The core layer: what every other layer builds on.

Errors and settings (``errors``, ``params``), the ``Mesh`` pytree (``mesh``), shared
infrastructure (``padding``, ``compile_cache``, ``lapack_kernels``, ``progress``), and the
paper's scheme up to the score: the canonical frame (``frame``), the neighbourhood operator
(``operator``), the analysed mesh (``analysis``), the key and its schedule (``keys``,
``streams``), the per-unit statistics (``statistics``) and the detection statistic with its
null (``score``). Nothing here imports a carrier, a detector, the embedder or the studies.
"""

from .._compat import lazy_submodules

__getattr__ = lazy_submodules(__name__)
