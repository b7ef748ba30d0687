"""The detection layer: one key or many against a suspect mesh.

``detect`` (the public ``detect`` and ``detect_many``), the many-key kernel (``batched``), the
candidate frames against added geometry and scene parts (``candidates``), the crop search
(``crop``), the search modes and their exact multiple-test combination (``search``), the
differentiable soft detector (``soft``) and registry scans (``scan``). The modules of this
package import the core and the carriers, never the embedder, the attacks, the metrics or the
studies (``tests/test_layout.py``).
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
