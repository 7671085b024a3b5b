"""Simulated time: integer nanoseconds everywhere.

The step length is defined once, in ``gw_dynamics/config/sim.yaml`` (``sim.step_ns``); every
node and tool reads it from there. Step ``k`` starts at ``t_k = k * step_ns``. A run of
``n_steps`` steps covers ``[0, n_steps * step_ns)``: every per-step topic carries exactly the
stamps ``t_0 .. t_{n_steps-1}``.
"""
from __future__ import annotations

from dataclasses import dataclass

NS_PER_S = 1_000_000_000


def s_to_ns(seconds: float) -> int:
    """Seconds (float, e.g. from a config file) to integer nanoseconds, rounded."""
    return int(round(float(seconds) * NS_PER_S))


def ns_to_s(ns: int) -> float:
    return ns / NS_PER_S


def ns_to_stamp(ns: int) -> tuple[int, int]:
    """Integer nanoseconds to a (sec, nanosec) pair of builtin_interfaces/Time."""
    if ns < 0:
        raise ValueError(f'negative simulated time {ns} ns')
    return ns // NS_PER_S, ns % NS_PER_S


def stamp_to_ns(sec: int, nanosec: int) -> int:
    return int(sec) * NS_PER_S + int(nanosec)


@dataclass(frozen=True)
class StepClock:
    """The run's time grid."""

    step_ns: int
    n_steps: int

    def __post_init__(self):
        if self.step_ns <= 0:
            raise ValueError(f'step_ns must be positive, got {self.step_ns}')
        if self.n_steps <= 0:
            raise ValueError(f'n_steps must be positive, got {self.n_steps}')

    @classmethod
    def from_duration(cls, step_ns: int, duration_s: float) -> 'StepClock':
        duration_ns = s_to_ns(duration_s)
        n = duration_ns // step_ns
        if n * step_ns != duration_ns:
            raise ValueError(
                f'duration {duration_s} s is not a whole number of {step_ns} ns steps')
        return cls(step_ns, int(n))

    @property
    def dt_s(self) -> float:
        return self.step_ns / NS_PER_S

    @property
    def duration_ns(self) -> int:
        return self.step_ns * self.n_steps

    def t_ns(self, k: int) -> int:
        return k * self.step_ns

    def step_of(self, t_ns: int) -> int:
        """Index of the step whose stamp is exactly ``t_ns`` (raises if off-grid)."""
        k, r = divmod(t_ns, self.step_ns)
        if r:
            raise ValueError(f'{t_ns} ns is not on the {self.step_ns} ns grid')
        return int(k)
