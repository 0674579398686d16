"""The measurement model's generator and sensors as numba functions (:mod:`neurofuzzy.sim.measurement`).

``standard_normal`` is the counter-based normal draw (splitmix64, Box–Muller), ``measure_robot``
one element's noisy, quantised, delayed measurement; the numba kernels call it per robot and
the eager engine through ``measure_rows``. Compiled without fast-math, so every engine computes
the same bits. Load this module through :func:`neurofuzzy.sim.engines.jit.load`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .cache_lock import guard_all

__all__ = ["standard_normal", "measure_robot", "measure_rows"]

_STRICT = dict(cache=True, error_model="numpy", boundscheck=False, nogil=True, fastmath=False)  # no fast-math: same bits everywhere
# (explicitly: numba gives a function without the option its caller's, fast-math in float32 kernels)

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_TWO_53 = 1.0 / 9007199254740992.0  # 2⁻⁵³


@njit(**_STRICT)
def _mix(x):
    """The splitmix64 finaliser of ``x + γ`` (a bijection of the 64-bit words)."""
    z = x + _GAMMA
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@njit(**_STRICT)
def standard_normal(key, step, channel):
    """``ξ ~ N(0, 1)`` for ``(key, step, channel)`` (int64s; ``step`` may be negative): a pure function."""
    s = _mix(np.uint64(key) ^ _mix(np.uint64(step)))
    h1 = _mix(s ^ np.uint64(2 * channel + 1))
    h2 = _mix(s ^ np.uint64(2 * channel + 2))
    u1 = (np.float64(h1 >> np.uint64(11)) + 1.0) * _TWO_53  # (0, 1]
    u2 = np.float64(h2 >> np.uint64(11)) * _TWO_53  # [0, 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(**_STRICT)
def measure_robot(q, qd, key, step, sig, delay, line, out):
    """One element's measurement at step ``step`` into ``out`` (module docstring), then the
    delay: with ``delay > 0`` ``out`` is swapped with slot ``step mod delay`` of ``line``
    (which then holds this step's measurement, and ``out`` the one of ``step − delay``).

    Shape: ``q, qd: (n,)``; ``sig: (3, n)`` float64 rows ``σ_q, σ_q̇, Δ``;
    ``line: (max(delay, 1), 2, n)``; ``out: (2, n)`` (rows ``q̃``, ``q̃̇``), of ``q``'s dtype.
    """
    n = q.shape[0]
    for i in range(n):
        y = np.float64(q[i]) + sig[0, i] * standard_normal(key, step, i)
        if sig[2, i] > 0:
            y = sig[2, i] * math.floor(y / sig[2, i] + 0.5)
        out[0, i] = y
        out[1, i] = np.float64(qd[i]) + sig[1, i] * standard_normal(key, step, n + i)
    if delay > 0:
        slot = step % delay
        for r in range(2):
            for i in range(n):
                old = line[slot, r, i]
                line[slot, r, i] = out[r, i]
                out[r, i] = old


@njit(**_STRICT)
def measure_rows(q, qd, keys, step, sig, delay, lines, out):
    """:func:`measure_robot` for every element (the eager engine's call).

    Shape: ``q, qd: (B, n)``; ``keys: (B,)`` int64; ``lines: (B, max(delay, 1), 2, n)``; ``out: (B, 2, n)``.
    """
    for b in range(q.shape[0]):
        measure_robot(q[b], qd[b], keys[b], step, sig, delay, lines[b], out[b])


guard_all(globals())  # its dispatchers save to and load from numba's disk cache under a lock (see cache_lock)
