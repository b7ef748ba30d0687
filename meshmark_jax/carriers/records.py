"""Which detector reads a mark: the marks a mark record names, mapped to ``carriers``.

The CLI writes ``embed_report``'s ``carriers`` tuple into each mark record
(``<output>.mark.json``), and ``meshmark detect`` and the self-check map it back here to the
detector that reads those marks (``default.DETECT_CARRIERS``). The names, by release:

* ``("intervals",)``, or no ``carriers`` field (0.3 and earlier): the interval mark alone.
* ``("intervals", "surface")``: 0.4.0's pair (and a pair on a mesh the whitening refused).
* ``("intervals", "surface-affine")``: the whitened pair (0.5.0's default).
* ``"local"`` with any other: 0.5.0's crop mode, one rho for the whole mesh
  (``crop.CROP_LOCAL_05``).
* ``"local-rho"`` with any other: the crop mode since session 15, rho set per vertex
  (``crop.CROP_LOCAL``). The two local marks' units differ, so each needs its own detector.
* ``"smooth"`` with ``"local-rho"``: the crop mode with the smooth mark (0.7.0,
  ``"crop-chain"``), whose detector reads a third part.
"""

from __future__ import annotations

from ..core.errors import MeshmarkError

__all__ = ["carriers_of_record"]


def carriers_of_record(record: dict | None) -> str:
    """Which carriers to test for a mark record (module docstring): ``"auto"`` (the whitened
    pair's detector), ``"pair-0.4"``, ``"intervals"``, ``"crop"``, ``"crop-0.5"`` or
    ``"crop-chain"``. No record: ``"auto"``."""
    if record is None:
        return "auto"
    named = tuple(record.get("carriers", ("intervals",)))
    if named == ("intervals",):
        return "intervals"
    if sorted(named) == ["intervals", "surface"]:
        return "pair-0.4"
    if sorted(named) == ["intervals", "surface-affine"]:
        return "auto"
    if "smooth" in named:  # the crop mode with the smooth mark (``crop_embed``)
        return "crop-chain"
    if "local-rho" in named:  # the crop mode's marks (``crop_embed.CropEmbedding.carriers``)
        return "crop"
    if "local" in named:  # 0.5.0's crop mode
        return "crop-0.5"
    raise MeshmarkError(f"the record names unknown carriers {list(named)!r}")
