"""A guard against a test that would hang: wait in wall time for a condition that a working
feature meets at once, failing only after a generous time. Never a speed requirement (those
are benchmarks); for waits in simulated time see :mod:`gwtest.checks`."""
from __future__ import annotations

import time


def until(cond, what: str = 'the condition', timeout_s: float = 60.0) -> None:
    t_end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > t_end:
            raise AssertionError(f'{what}: not within {timeout_s} s')
        time.sleep(0.01)
