"""The detection layer: one key or many against a suspect mesh.

``detect`` (the public ``detect`` and ``detect_many``), the many-key kernel (``batched``), the
candidate frames against added geometry and scene parts (``candidates``), the crop search
(``crop``), the search modes and their exact multiple-test combination (``search``), the
differentiable soft detector (``soft``) and registry scans (``scan``). The modules of this
package import the core and the carriers, never the embedder, the attacks, the metrics or the
studies (``tests/test_layout.py``).
"""

from .._compat import lazy_submodules

__getattr__ = lazy_submodules(__name__)
