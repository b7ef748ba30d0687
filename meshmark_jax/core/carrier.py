"""The carrier interface: how a key's mark is laid on an analysed mesh.

A carrier turns an analysed mesh and a key into *units*: which unit each vertex belongs to and
which label (+1 or -1) the key gives each unit (``statistics.Units``). Everything after that is
shared by every carrier and written once: the per-unit statistics (``statistics.unit_statistics``,
eqs 6-7 and 9-10), the score and its null (``score.detection_units``, eqs 14-15), the decision
(``score.decide``), the soft detector (``soft.soft_units``) and the embedding rule
(``rule.unit_offsets``, eq 5). Given the mesh, the labels of a key the mesh was not marked with
are fair coins in every unit, so the calibrated null of the score holds for any carrier whose
units are decided without that key.

As optax pairs ``init`` and ``update``, a carrier is a pair of pure functions:

- ``plan(keys, params)`` (host side): what each of K keys lays down, as a pytree whose leaves
  have a leading axis K (for the paper's carrier: each key's labelled theta-intervals);
- ``units(samples, plan)`` (jit side): one key's plan (the leaves without their K axis) and the
  mesh's ``Samples`` -> ``Units``. Pure and traceable, so ``jax.vmap`` over the plan's K axis
  tests many keys at once.

The embedding moves each vertex along its ray from the frame's centre (``rule.radial_move``),
the move the residual d_r = r - H r responds to; a carrier that reads another quantity says so
and brings its own move.

The paper's carrier (``INTERVALS``: polar-angle intervals of the one global frame, Zafeiriou,
Tefas and Pitas, ICIP 2005, sec. 3.1) is the first. Its many-key detector has a faster kernel
than ``vmap`` (``detection.batched``: theta sorted once, prefix sums), which any carrier whose
units are intervals of one sorted coordinate could share.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax

from .keys import Key, stack_intervals
from .params import Params
from .statistics import Samples, Units, interval_units

__all__ = ["INTERVALS", "Carrier", "one_plan"]


class Carrier(NamedTuple):
    """A carrier: a name and its two pure functions (module docstring).

    Attributes:
        name: how records and reports name it.
        plan: ``(keys, params) -> plan``, a pytree with a leading axis of ``len(keys)``.
        units: ``(samples, plan of one key) -> Units`` (jit-traceable).
    """

    name: str
    plan: Callable[[list, Params], Any]
    units: Callable[[Samples, Any], Units]


def one_plan(carrier: Carrier, key: Key | str | bytes | int, params: Params) -> Any:
    """One key's plan (the plan of ``[key]`` without its K axis)."""
    return jax.tree_util.tree_map(lambda leaf: leaf[0], carrier.plan([key], params))


#: The paper's carrier: the key's labelled theta-intervals of the canonical frame.
INTERVALS = Carrier("intervals", stack_intervals, interval_units)
