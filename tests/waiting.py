"""Waiting in tests: on a condition, never for a fixed time.

A test's result never depends on how fast the machine is: a wait ends when its condition holds
or when the process it waits on has ended (then the test fails with that process's stderr).
:data:`HANG_GUARD_S` only stops a test that would otherwise wait for ever (a child that hangs);
it is far above any run of the suite on a loaded machine, and reaching it is reported as a hang.
"""
from __future__ import annotations

import time

#: Seconds after which a wait or a child process counts as hung. A guard against hangs only: no
#: test's outcome depends on it.
HANG_GUARD_S = 1800.0


def wait_until(condition, proc, what: str, poll_s: float = 0.005):
    """Poll ``condition()`` until it returns something other than ``None`` and return that; fail if
    ``proc`` ends first (with its stderr). ``what`` names the condition in the failure."""
    guard = time.monotonic() + HANG_GUARD_S
    while True:
        value = condition()
        if value is not None:
            return value
        if proc.poll() is not None:
            raise AssertionError(f"the run ended (exit {proc.returncode}) before {what}: {proc.stderr.read()}")
        if time.monotonic() > guard:
            raise AssertionError(f"hang guard: still no {what} after {HANG_GUARD_S:.0f} s and the run is alive")
        time.sleep(poll_s)
