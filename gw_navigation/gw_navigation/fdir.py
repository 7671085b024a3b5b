"""On-board fault detection, isolation and recovery (FDIR) of the attitude sensors (no
middleware): what navigation concludes about its sensors from what it sees, never from the
fault schedule (the truth's).

Star tracker (:class:`StarTrackerMonitor`), per sample, against the attitude navigation
predicts for its time (the last estimate moved on by its rate over the step):

- *flagged invalid* (the unit reports no solution): detected at once; navigation coasts on
  the other sensors; recovered at the first valid sample;
- *frozen*: ``frozen_after`` samples in a row bit-identical to the one before (a live
  tracker's noise never repeats a quaternion exactly): isolated, its samples excluded until
  one differs;
- *inconsistent*: over the last ``window`` samples, the mean innovation nu = 2 vec(q_pred*
  (x) q_st) beyond ``mean_sigma`` sigma / sqrt(window) on an axis (a bias: a jump of the
  mounting or of the solution), or the mean of nu^2 beyond ``var_ratio`` sigma^2 (a noise
  far above the datasheet's): isolated, excluded; while excluded the same tests run on the
  samples withheld against the coasting estimate, and a full window passing both readmits
  the tracker (recovered); after ``max_isolation_s`` it is readmitted anyway (the estimate
  may have drifted while coasting; the estimator's own gate and re-initialisation take over).

sigma is the tracker's datasheet accuracy (on-board knowledge). The tests arm
``arm_after_s`` after the start and ``rearm_s`` after every readmission (the estimate
converges first). A MOSA angle sensor or a GRS flagged invalid (:class:`FlagMonitor`) is
detected at once and recovered when valid again.

Each transition is an :class:`Event` (navigation publishes it on ``fdir/events``).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.params import get_float, get_int

DETECTED, ISOLATED, RECOVERED = 'detected', 'isolated', 'recovered'


@dataclass(frozen=True)
class Event:
    step: int
    unit: str           # 'star_tracker', 'mosa_angle', 'grs'
    kind: str           # DETECTED (seen, nothing to exclude), ISOLATED (excluded), RECOVERED
    check: str          # the check that saw it: flagged_invalid, frozen, innovation_mean,
                        # innovation_variance, consistent, timeout
    action: str         # what navigation does: coast, exclude, readmit
    value: float = 0.0  # the check's statistic (sigmas, variance ratio, samples)


@dataclass(frozen=True)
class StMonitorParams:
    sigma_rad: float            # per-axis accuracy of one sample (datasheet)
    window: int = 100
    mean_sigma: float = 8.0
    var_ratio: float = 9.0
    frozen_after: int = 3
    arm_after_s: float = 200.0
    rearm_s: float = 60.0
    max_isolation_s: float = 600.0

    @classmethod
    def from_params(cls, p) -> 'StMonitorParams':
        f = 'navigation.fdir.star_tracker.'
        mean_abs = get_float(p, 'onboard.sensors.star_tracker.mean_abs_error_rad', positive=True)
        return cls(sigma_rad=mean_abs * math.sqrt(math.pi / 2.0),   # mean |N(0, s)| = s sqrt(2/pi)
                   window=get_int(p, f + 'window', min=10),
                   mean_sigma=get_float(p, f + 'mean_sigma', positive=True),
                   var_ratio=get_float(p, f + 'var_ratio', min=1.0),
                   frozen_after=get_int(p, f + 'frozen_after', min=2),
                   arm_after_s=get_float(p, f + 'arm_after_s', min=0.0),
                   rearm_s=get_float(p, f + 'rearm_s', min=0.0),
                   max_isolation_s=get_float(p, f + 'max_isolation_s', positive=True))


def predicted(q_bi: np.ndarray, omega_b_radps: np.ndarray, dt_s: float) -> np.ndarray:
    """The attitude ``dt_s`` after q_bi at the body rate omega."""
    return Q.normalize(Q.mul(q_bi, Q.from_rotvec(np.asarray(omega_b_radps, float) * dt_s)))


def innovation(q_pred: np.ndarray, q_st: np.ndarray) -> np.ndarray:
    """nu = 2 vec(q_pred* (x) q_st), the small rotation from the prediction to the sample."""
    dq = Q.mul(Q.conj(q_pred), q_st)
    return 2.0 * (dq if dq[0] >= 0 else -dq)[1:]


class StarTrackerMonitor:
    NOMINAL, OUTAGE, FROZEN, INCONSISTENT = range(4)

    def __init__(self, p: StMonitorParams, dt_s: float):
        self.p = p
        self.dt = dt_s
        self.reset()

    def reset(self) -> None:
        self.state = self.NOMINAL
        self._nu: deque = deque(maxlen=self.p.window)
        self._last = None                 # the previous sample (w, x, y, z) as floats
        self._same = 0                    # samples in a row equal to the one before
        self._armed_at = self.p.arm_after_s
        self._isolated_at = None

    def _stats(self) -> tuple[float, float]:
        """(max |mean nu| / (sigma / sqrt(n)) over the axes, mean nu^2 / sigma^2)."""
        a = np.asarray(self._nu)
        n = len(a)
        s = self.p.sigma_rad
        return (float(np.max(np.abs(a.mean(axis=0)))) / (s / math.sqrt(n)),
                float((a * a).mean()) / (s * s))

    def check(self, k: int, q_st: np.ndarray | None, q_pred: np.ndarray | None
              ) -> tuple[bool, list[Event]]:
        """(use the sample, events) for the star tracker sample of step k (None: flagged
        invalid) and navigation's predicted attitude for step k (None: no estimate yet)."""
        t = k * self.dt
        ev: list[Event] = []
        if q_st is None:
            self._last, self._same = None, 0
            if self.state in (self.NOMINAL, self.FROZEN):
                if self.state == self.FROZEN:
                    ev.append(Event(k, 'star_tracker', RECOVERED, 'frozen', 'coast'))
                self.state = self.OUTAGE
                ev.append(Event(k, 'star_tracker', DETECTED, 'flagged_invalid', 'coast'))
            return False, ev
        cur = tuple(float(x) for x in q_st)
        same = self._last is not None and cur == self._last
        self._same = self._same + 1 if same else 0
        self._last = cur
        if self.state == self.OUTAGE:
            self.state = self.NOMINAL
            self._rearm(t)
            ev.append(Event(k, 'star_tracker', RECOVERED, 'flagged_invalid', 'readmit'))
        if self.state == self.FROZEN:
            if same:
                return False, ev
            self.state = self.NOMINAL
            self._rearm(t)
            ev.append(Event(k, 'star_tracker', RECOVERED, 'frozen', 'readmit'))
            return True, ev
        if self._same >= self.p.frozen_after - 1 and self.state == self.NOMINAL:
            self.state = self.FROZEN
            ev.append(Event(k, 'star_tracker', ISOLATED, 'frozen', 'exclude',
                            float(self._same + 1)))
            return False, ev
        if q_pred is None or t < self._armed_at:
            self._nu.clear()
            return self.state == self.NOMINAL, ev
        self._nu.append(innovation(q_pred, np.asarray(q_st, float)))
        full = len(self._nu) == self.p.window
        if self.state == self.NOMINAL:
            if full:
                m, v = self._stats()
                check = 'innovation_mean' if m > self.p.mean_sigma else \
                    'innovation_variance' if v > self.p.var_ratio else None
                if check is not None:
                    self.state = self.INCONSISTENT
                    self._isolated_at = t
                    self._nu.clear()
                    ev.append(Event(k, 'star_tracker', ISOLATED, check, 'exclude',
                                    m if check == 'innovation_mean' else v))
                    return False, ev
            return True, ev
        # INCONSISTENT: the withheld samples against the coasting estimate
        if full:
            m, v = self._stats()
            if m <= self.p.mean_sigma and v <= self.p.var_ratio:
                self.state = self.NOMINAL
                self._rearm(t)
                ev.append(Event(k, 'star_tracker', RECOVERED, 'consistent', 'readmit', m))
                return True, ev
        if t - self._isolated_at >= self.p.max_isolation_s:
            self.state = self.NOMINAL
            self._rearm(t)
            ev.append(Event(k, 'star_tracker', RECOVERED, 'timeout', 'readmit',
                            t - self._isolated_at))
            return True, ev
        return False, ev

    def _rearm(self, t: float) -> None:
        self._nu.clear()
        self._armed_at = t + self.p.rearm_s


class FlagMonitor:
    """A sensor that flags its own samples invalid: detected at the first invalid one,
    recovered at the first valid one."""

    def __init__(self, unit: str):
        self.unit = unit
        self.out = False

    def check(self, k: int, valid: bool) -> list[Event]:
        if not valid and not self.out:
            self.out = True
            return [Event(k, self.unit, DETECTED, 'flagged_invalid', 'coast')]
        if valid and self.out:
            self.out = False
            return [Event(k, self.unit, RECOVERED, 'flagged_invalid', 'readmit')]
        return []
