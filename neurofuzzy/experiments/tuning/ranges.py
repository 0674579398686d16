"""The range check of a study's best trial: no tuned value may lie in the outer :data:`EDGE` of
its log range, on either side; a bound the best trial sits against is widened for the next round.

* Position of ``v`` in ``[low, high]``: ``log(v / low) / log(high / low)`` (0 the low end, 1 the high end).
* Binding: a position below :data:`EDGE` or above ``1 − EDGE``.
* Widening: that bound only, by :data:`WIDEN` on its side (``low / WIDEN`` or ``high · WIDEN``:
  the width of a whole first-round half-range again), never below a parameter's hard
  :attr:`~neurofuzzy.experiments.tuning.spaces.Param.floor`.
* A parameter at its hard floor (ρ at 1.05 γ*, eq. 18's feasibility margin) cannot widen: it is
  recorded as ``"at_floor"`` and does not fail the check, since the bound is the theory's, not a
  choice of the search.

:func:`check_ranges` gives the per-parameter record the presets store under ``range_check``.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Mapping, Sequence

from .spaces import Param

__all__ = ["EDGE", "WIDEN", "MAX_ROUNDS", "position", "check_ranges", "binding", "widen"]

#: The outer fraction of a log range (each side) where the best trial must not lie.
EDGE = 0.05
#: A binding bound is moved by this factor on its side (the first round's half-width).
WIDEN = 30.0
#: Rounds of a study (the first one included) before a bound that still binds is reported.
MAX_ROUNDS = 3


def position(value: float, low: float, high: float) -> float:
    """Where ``value`` lies in the log range ``[low, high]``: 0 at ``low``, 1 at ``high``."""
    return math.log(value / low) / math.log(high / low)


def check_ranges(params: Mapping[str, float], ranges: Sequence[Param]) -> dict[str, dict]:
    """Per parameter: ``position``, the ``range`` ``[low, high]``, ``side`` (``"low"``, ``"high"`` or
    ``None``: where it binds) and ``at_floor`` (binding low against a hard floor)."""
    out = {}
    for p in ranges:
        x = position(float(params[p.name]), p.low, p.high)
        side = "low" if x < EDGE else "high" if x > 1 - EDGE else None
        at_floor = side == "low" and p.floor is not None and p.low <= p.floor
        out[p.name] = {"position": x, "range": [p.low, p.high], "side": side, "at_floor": at_floor}
    return out


def binding(check: Mapping[str, dict]) -> list[str]:
    """The parameters of a :func:`check_ranges` record that bind on a side that can widen."""
    return [k for k, c in check.items() if c["side"] is not None and not c["at_floor"]]


def widen(ranges: Sequence[Param], check: Mapping[str, dict]) -> tuple[Param, ...]:
    """``ranges`` with each binding bound moved out by :data:`WIDEN` (a low one not below its floor)."""
    out = []
    for p in ranges:
        side = check[p.name]["side"] if p.name in binding(check) else None
        if side == "low":
            low = p.low / WIDEN
            p = replace(p, low=max(low, p.floor) if p.floor is not None else low)
        elif side == "high":
            p = replace(p, high=p.high * WIDEN)
        out.append(p)
    return tuple(out)
