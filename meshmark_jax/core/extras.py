"""Optional dependencies loaded on first use, with the install hint when they are missing."""

from __future__ import annotations

from .errors import MissingExtraError

__all__ = ["PLOT_HINT", "pyplot"]

#: How to get the figures.
PLOT_HINT = "pip install 'meshmark-jax[plots]'"


def pyplot():
    """matplotlib's ``pyplot`` on the file-only Agg backend (figures are written, never shown).

    Raises:
        MissingExtraError: matplotlib is not installed.
    """
    try:
        import matplotlib
    except ImportError:
        raise MissingExtraError(f"plots need matplotlib: {PLOT_HINT}") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt
