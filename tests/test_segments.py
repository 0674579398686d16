"""The numba engine's segment times: the same float64 bits as the step-by-step accumulation that
the other engines make, and a segment that stops before a due event (no kernel compiled here)."""
from __future__ import annotations

import itertools
import random

import numpy as np
import pytest

from neurofuzzy.sim.engines.base import fire_due
from neurofuzzy.sim.engines.numba_engine import segment_times


def _loop_times(t0: float, cp: float, steps: int, due: float | None) -> list[float]:
    """The Python loop: add cp one step at a time; stop at the first later step the event is due at."""
    seg = list(itertools.accumulate(itertools.repeat(cp, steps), initial=t0))
    if due is not None:
        seg = seg[:next((i for i in range(1, len(seg)) if due <= seg[i] + cp / 2), len(seg) - 1) + 1]
    return seg


@pytest.mark.parametrize("seed", range(5))
def test_segment_times_have_the_bits_of_the_step_by_step_sum(seed):
    """Accumulated in order, the vectorised times equal the Python loop's bit for bit, for any
    start time and control period (long segments, where rounding drift builds up)."""
    rng = random.Random(seed)
    t0, cp = rng.uniform(0.0, 100.0), rng.choice([1e-3, 2.5e-4, 1 / 3000, rng.uniform(1e-5, 1e-2)])
    got = segment_times(t0, cp, 5000, None)
    assert got.dtype == np.float64
    assert got.tolist() == _loop_times(t0, cp, 5000, None)


@pytest.mark.parametrize("seed", range(5))
def test_a_segment_stops_at_the_first_step_an_event_is_due_at(seed):
    """With an event pending, the segment ends where the loop's would, and its last entry (the
    next segment's start) is the step at which ``fire_due`` fires the event."""
    rng = random.Random(100 + seed)
    t0, cp = rng.uniform(0.0, 10.0), 1e-3
    due = t0 + rng.uniform(0.0, 0.2)
    got = segment_times(t0, cp, 150, due)
    assert got.tolist() == _loop_times(t0, cp, 150, due)
    if len(got) < 151:  # cut: no step of the segment is due, the next start is
        fired = []
        assert not any(fire_due([(due, fired.append)], float(t), cp, None) for t in got[1:-1])
        assert fire_due([(due, fired.append)], float(got[-1]), cp, None)


def test_an_event_due_at_the_second_step_cuts_after_one_and_a_later_one_cuts_nothing():
    """An event due by the second step's start leaves a one-step segment; one due after the
    segment's end leaves every step."""
    assert segment_times(1.0, 1e-3, 10, 1.001).tolist() == [1.0, 1.0 + 1e-3]
    assert len(segment_times(1.0, 1e-3, 10, 5.0)) == 11
