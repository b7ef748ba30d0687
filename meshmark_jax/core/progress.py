"""Progress events: how library code reports long work without printing.

Long-running functions take ``progress=None`` (silent) or a callable that receives one
``Progress`` per step. The CLI turns them into a bar on stderr (``stderr_bar``).
"""

from __future__ import annotations

import sys
import time
from typing import NamedTuple, TextIO


class Progress(NamedTuple):
    """One step of a long computation.

    Attributes:
        stage: what is running, e.g. ``"embed"`` (a G1/G2 pass), ``"distortion"``.
        done: steps finished so far (>= 1).
        total: steps in all for this stage.
    """

    stage: str
    done: int
    total: int


def stderr_bar(stream: TextIO | None = None, min_seconds: float = 2.0):
    """A ``progress`` callable that draws one line per stage on ``stream`` (stderr).

    Nothing is drawn for work that finishes within ``min_seconds`` of the bar's creation, so
    short calls stay quiet.
    """
    stream = stream or sys.stderr
    start = time.perf_counter()
    drawn: set[str] = set()

    def update(event: Progress) -> None:
        if event.stage not in drawn and time.perf_counter() - start < min_seconds:
            return
        drawn.add(event.stage)
        width = 24
        fill = int(width * min(event.done, event.total) / max(event.total, 1))
        end = "\n" if event.done >= event.total else ""
        stream.write(
            f"\r{event.stage:<12} [{'#' * fill}{'.' * (width - fill)}] "
            f"{event.done}/{event.total}{end}"
        )
        stream.flush()

    return update
