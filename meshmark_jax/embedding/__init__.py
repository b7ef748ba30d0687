"""The embedding layer: how a key's mark is written into a mesh.

The paper's rule (``rule``: the G1/G2 offsets and the radial move), the public ``embed``
(``embed``), and the optimiser (``optimize_problem``: the fixed problem; ``optimize``: the optax
loop; ``attack_maps``: the real attacks as differentiable maps of the offsets).
"""

from .._compat import lazy_submodules

__getattr__ = lazy_submodules(__name__)
