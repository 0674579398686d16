"""How much of an exhaustive sweep a run of the suite does.

The sweeps over every write boundary (``tests/test_fault_sweep.py``) and over every shard count
(``tests/test_sweep.py``) take several minutes each; by default they run a fixed, spread-out
subset of their cases (the first and last case and evenly spaced ones between), so that the
slow tests stay a few minutes and still fail when a boundary or a cut of a kind they sample breaks.
``NEUROFUZZY_TEST_EXHAUSTIVE=1`` runs every case.
"""
from __future__ import annotations

import os

EXHAUSTIVE = os.environ.get("NEUROFUZZY_TEST_EXHAUSTIVE") == "1"
#: Cases a sampled sweep keeps at most.
SAMPLED_CASES = 6


def spread(cases: list, keep: int = SAMPLED_CASES) -> list:
    """``cases`` whole with ``NEUROFUZZY_TEST_EXHAUSTIVE=1``, else at most ``keep`` of them: the first,
    the last and evenly spaced ones between, in order (the same ones on every run)."""
    if EXHAUSTIVE or len(cases) <= keep:
        return list(cases)
    step = (len(cases) - 1) / (keep - 1)
    return [cases[round(i * step)] for i in range(keep)]
