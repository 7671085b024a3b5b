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
converges first). A MOSA angle sensor or a GRS test mass channel flagged invalid
(:class:`FlagMonitor`) is detected at once and recovered when valid again; a GRS channel at
its full scale (:class:`RangeMonitor`: saturated, railed) is isolated until back in range.

Thrusters (:class:`ThrusterMonitor`): a command/response check, the force TM1's motion in
its housing shows against the wrench commanded; a jump of it along one thruster's signature
isolates that thruster, and DFACS re-solves the allocation on the other eleven.

The PAAM of each bench (:class:`PaamMonitor`): a command/response check of its position
readback; a mechanism that does not follow its command is isolated (stuck).

The incoming beam of each bench (:class:`BeamMonitor`): an established link's loss is
detected and its return recovered (with acquisition: once the link end tracks again).

Each transition is an :class:`Event` (navigation publishes it on ``fdir/events``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.params import get_float, get_int

from gw_navigation.mekf import star_tracker_sigma_rad

DETECTED, ISOLATED, RECOVERED = 'detected', 'isolated', 'recovered'


@dataclass(frozen=True)
class Event:
    step: int
    unit: str           # 'star_tracker', 'mosa_angle', 'grs_tm1', 'grs_tm2', 'thruster_N'
                        # (1-12), 'thrusters', 'laser_link_1', 'laser_link_2', 'paam_1',
                        # 'paam_2' (the bench)
    kind: str           # DETECTED (seen, nothing to exclude), ISOLATED (excluded), RECOVERED
    check: str          # the check that saw it: flagged_invalid, frozen, innovation_mean,
                        # innovation_variance, consistent, timeout; at_range_limit,
                        # in_range (GRS); beam_lost, beam_seen (links); command_response,
                        # command_followed (PAAM); thrusters:
                        # force_signature, output_estimate, unexplained, no_redundancy,
                        # force_consistent
    action: str         # what navigation does: coast, exclude, readmit; reallocate,
                        # reallocated, none (thrusters, PAAM); reacquire, attitude_pointing
                        # (links)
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
        return cls(sigma_rad=star_tracker_sigma_rad(p),
                   window=get_int(p, f + 'window', min=10),
                   mean_sigma=get_float(p, f + 'mean_sigma', positive=True),
                   var_ratio=get_float(p, f + 'var_ratio', min=1.0),
                   frozen_after=get_int(p, f + 'frozen_after', min=2),
                   arm_after_s=get_float(p, f + 'arm_after_s', min=0.0),
                   rearm_s=get_float(p, f + 'rearm_s', min=0.0),
                   max_isolation_s=get_float(p, f + 'max_isolation_s', positive=True))


def _floats(v):
    return v.tolist() if isinstance(v, np.ndarray) else v


def predicted(q_bi, omega_b_radps, dt_s: float) -> tuple[float, float, float, float]:
    """The attitude ``dt_s`` after q_bi at the body rate omega: q (x) exp(omega dt),
    normalised (quaternion.from_rotvec's rotation, in scalar arithmetic: it runs every step)."""
    o0, o1, o2 = _floats(omega_b_radps)
    p0, p1, p2 = o0 * dt_s, o1 * dt_s, o2 * dt_s
    a = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if a < 1e-8:
        c, s = 1.0 - a * a / 8.0, 0.5 - a * a / 48.0
    else:
        c, s = math.cos(0.5 * a), math.sin(0.5 * a) / a
    rw, rx, ry, rz = c, s * p0, s * p1, s * p2
    qw, qx, qy, qz = _floats(q_bi)
    w = qw * rw - qx * rx - qy * ry - qz * rz
    x = qw * rx + qx * rw + qy * rz - qz * ry
    y = qw * ry - qx * rz + qy * rw + qz * rx
    z = qw * rz + qx * ry - qy * rx + qz * rw
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


def innovation(q_pred, q_st) -> tuple[float, float, float]:
    """nu = 2 vec(q_pred* (x) q_st), the small rotation from the prediction to the sample
    (scalar arithmetic: it runs every step)."""
    pw, px, py, pz = _floats(q_pred)
    qw, qx, qy, qz = _floats(q_st)
    w = pw * qw + px * qx + py * qy + pz * qz
    x = pw * qx - px * qw - py * qz + pz * qy
    y = pw * qy + px * qz - py * qw - pz * qx
    z = pw * qz - px * qy + py * qx - pz * qw
    s = 2.0 if w >= 0 else -2.0
    return s * x, s * y, s * z


class _Window:
    """The last ``n`` innovations with their running sums (recomputed exactly from the
    samples at every wrap, so no rounding accumulates)."""

    def __init__(self, n: int):
        self.cap = n
        self.clear()

    def clear(self) -> None:
        self.buf: list = [None] * self.cap
        self.n = 0
        self.i = 0
        self.sx = self.sy = self.sz = self.sq = 0.0

    def __len__(self) -> int:
        return self.n

    def append(self, nu) -> None:
        x, y, z = nu
        if self.n == self.cap:
            ox, oy, oz = self.buf[self.i]
            self.sx -= ox
            self.sy -= oy
            self.sz -= oz
            self.sq -= ox * ox + oy * oy + oz * oz
        else:
            self.n += 1
        self.buf[self.i] = nu
        self.sx += x
        self.sy += y
        self.sz += z
        self.sq += x * x + y * y + z * z
        self.i += 1
        if self.i == self.cap:
            self.i = 0
            if self.n == self.cap:
                self.sx = math.fsum(b[0] for b in self.buf)
                self.sy = math.fsum(b[1] for b in self.buf)
                self.sz = math.fsum(b[2] for b in self.buf)
                self.sq = math.fsum(b[0] * b[0] + b[1] * b[1] + b[2] * b[2] for b in self.buf)

    def stats(self, sigma: float) -> tuple[float, float]:
        """(max |mean| / (sigma / sqrt(n)) over the axes, mean square / sigma^2)."""
        n = self.n
        m = max(abs(self.sx), abs(self.sy), abs(self.sz)) / n
        return m / (sigma / math.sqrt(n)), max(0.0, self.sq) / (3 * n) / (sigma * sigma)


class StarTrackerMonitor:
    NOMINAL, OUTAGE, FROZEN, INCONSISTENT = range(4)

    def __init__(self, p: StMonitorParams, dt_s: float):
        self.p = p
        self.dt = dt_s
        self.reset()

    def reset(self) -> None:
        self.state = self.NOMINAL
        self._nu = _Window(self.p.window)
        self._last = None                 # the previous sample (w, x, y, z) as floats
        self._same = 0                    # samples in a row equal to the one before
        self._armed_at = self.p.arm_after_s
        self._isolated_at = None

    def _stats(self) -> tuple[float, float]:
        """(max |mean nu| / (sigma / sqrt(n)) over the axes, mean nu^2 / sigma^2)."""
        return self._nu.stats(self.p.sigma_rad)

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
        cur = tuple(_floats(q_st))
        same = self._last is not None and cur == self._last
        self._same = self._same + 1 if same else 0
        self._last = cur
        if self.state == self.OUTAGE:
            self.state = self.NOMINAL
            self.rearm(t)
            ev.append(Event(k, 'star_tracker', RECOVERED, 'flagged_invalid', 'readmit'))
        if self.state == self.FROZEN:
            if same:
                return False, ev
            self.state = self.NOMINAL
            self.rearm(t)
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
        self._nu.append(innovation(q_pred, cur))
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
                self.rearm(t)
                ev.append(Event(k, 'star_tracker', RECOVERED, 'consistent', 'readmit', m))
                return True, ev
        if t - self._isolated_at >= self.p.max_isolation_s:
            self.state = self.NOMINAL
            self.rearm(t)
            ev.append(Event(k, 'star_tracker', RECOVERED, 'timeout', 'readmit',
                            t - self._isolated_at))
            return True, ev
        return False, ev

    def hold(self, t: float) -> None:
        """Another unit's fault makes the predicted attitude unreliable: a tracker in use is
        not tested until ``rearm_s`` after ``t``; an isolated one goes on being tested for
        readmission (and timed out)."""
        if self.state == self.NOMINAL:
            self.rearm(t)

    def rearm(self, t: float) -> None:
        """The innovation tests start again ``rearm_s`` after ``t`` (an empty window)."""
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


def at_full_scale(pose, range_m: float) -> float:
    """A test mass's readout (6: r, phi) against its position full scale: the largest
    position channel over 0.999 range_m (>= 1: at the rail, a saturated channel)."""
    return max(abs(pose[0]), abs(pose[1]), abs(pose[2])) / (0.999 * range_m)


class RangeMonitor:
    """A GRS test mass channel at its full scale (a saturated or railed readout: nothing
    else flags it, :func:`at_full_scale` on the on-board range) isolates the channel (its
    samples excluded) until a sample is within range again."""

    def __init__(self, unit: str, range_m: float):
        self.unit = unit
        self.range_m = range_m
        self.out = False

    def check(self, k: int, pose) -> tuple[bool, list[Event]]:
        """(use the sample, events) for one test mass's 6 readout values (None: none)."""
        if pose is None:
            return False, []
        r = at_full_scale(pose, self.range_m)
        at_limit = r >= 1.0
        if at_limit and not self.out:
            self.out = True
            return False, [Event(k, self.unit, ISOLATED, 'at_range_limit', 'exclude', r)]
        if not at_limit and self.out:
            self.out = False
            return True, [Event(k, self.unit, RECOVERED, 'in_range', 'readmit', r)]
        return not at_limit, []


@dataclass(frozen=True)
class PaamMonitorParams:
    sigma_rad: float            # the readback's noise per sample and axis (datasheet)
    n_sigma: float = 6.0        # readback off its command by more than this many sigma ...
    persist: int = 3            # ... this many samples in a row: the mechanism is stuck
    hold: int = 10              # recovered: following its command again this many samples

    @classmethod
    def from_params(cls, p, dt_s: float) -> 'PaamMonitorParams':
        f = 'navigation.fdir.paam.'
        asd = get_float(p, 'onboard.sensors.paam.asd_rad', positive=True)
        return cls(sigma_rad=asd * math.sqrt(0.5 / dt_s),
                   n_sigma=get_float(p, f + 'n_sigma', positive=True),
                   persist=get_int(p, f + 'persist', min=1),
                   hold=get_int(p, f + 'hold', min=1))


class PaamMonitor:
    """Command/response check of one bench's PAAM: its position readback against the angles
    DFACS commanded for the step before (the mechanism settles within a step, so a working
    one reads its command plus the readback's noise). Off by more than ``n_sigma`` sigma on
    an axis for ``persist`` samples in a row: isolated (stuck; its value the deviation in
    sigma). Nothing on board can take over a PAAM's job (the attitude and MOSA2 pointing
    hold the incoming beam, the PAAM alone sets the outgoing one), so the action is ``none``
    and the beam goes out mispointed by the deviation; recovered once the readback follows
    the command again for ``hold`` samples."""

    def __init__(self, unit: str, p: PaamMonitorParams):
        self.unit = unit
        self.p = p
        self.stuck = False
        self.run = 0

    def check(self, k: int, meas_rad, cmd_rad) -> list[Event]:
        """Events for one readback (2 angles, None: no readback) and the command it answers
        (None: none yet)."""
        if meas_rad is None or cmd_rad is None:
            return []
        p = self.p
        m0, m1 = _floats(meas_rad)
        c0, c1 = _floats(cmd_rad)
        dev = max(abs(m0 - c0), abs(m1 - c1)) / p.sigma_rad
        off = dev > p.n_sigma
        if off != self.stuck:
            self.run += 1
            if self.run >= (p.hold if self.stuck else p.persist):
                self.stuck, self.run = off, 0
                if off:
                    return [Event(k, self.unit, ISOLATED, 'command_response', 'none', dev)]
                return [Event(k, self.unit, RECOVERED, 'command_followed', 'none', dev)]
        else:
            self.run = 0
        return []


@dataclass(frozen=True)
class BeamMonitorParams:
    arm_after_s: float = 200.0      # nothing judged before (the start's pointing transient)
    arm_s: float = 10.0             # the link counts as established once seen this long
    lost_s: float = 1.0             # ... and as lost once not seen this long
    hold_s: float = 2.0             # recovered: seen again this long

    @classmethod
    def from_params(cls, p) -> 'BeamMonitorParams':
        f = 'navigation.fdir.links.'
        return cls(**{n: get_float(p, f + n, min=0.0) for n in
                      ('arm_after_s', 'arm_s', 'lost_s', 'hold_s')})


class BeamMonitor:
    """The incoming beam of one bench (its QPD's detection): once the link has been seen
    for ``arm_s`` in a row (after ``arm_after_s``; with acquisition, while its link end is
    TRACKING: the acquisition's own comings and goings are not losses), a loss of ``lost_s``
    is detected (the
    remote's laser off or the path blocked: the bench falls back on attitude pointing, or
    the acquisition state machine takes the link back through its stages); recovered when
    the beam is seen again for ``hold_s`` and, with acquisition, the link end is tracking
    again."""

    def __init__(self, unit: str, p: BeamMonitorParams, dt_s: float):
        self.unit = unit
        self.dt = dt_s
        self.arm_after_s = p.arm_after_s
        self.n_arm, self.n_lost, self.n_hold = (max(1, int(round(x / dt_s)))
                                                for x in (p.arm_s, p.lost_s, p.hold_s))
        self.seen_run = 0            # samples in a row with the beam
        self.lost_run = 0            # ... without it
        self.armed = False
        self.out = False

    def check(self, k: int, seen: bool, tracking: bool = True, reacquire: bool = False
              ) -> list[Event]:
        if seen:
            self.seen_run += 1
            self.lost_run = 0
        else:
            self.lost_run += 1
            self.seen_run = 0
        if not self.out:
            # armed on an established link: seen for arm_s (with acquisition: tracking)
            if self.seen_run >= self.n_arm and k * self.dt >= self.arm_after_s and tracking:
                self.armed = True
            if self.armed and self.lost_run >= self.n_lost:
                self.out = True
                return [Event(k, self.unit, DETECTED, 'beam_lost',
                              'reacquire' if reacquire else 'attitude_pointing',
                              self.lost_run * self.dt)]
            return []
        if self.seen_run >= self.n_hold and tracking:
            self.out = False
            return [Event(k, self.unit, RECOVERED, 'beam_seen', 'none', self.seen_run * self.dt)]
        return []


@dataclass(frozen=True)
class ThrMonitorParams:
    window: int = 100               # GRS samples per fit (10 s)
    threshold_n: float = 3.0e-6     # a change of the residual force beyond this: a fault
    persist: int = 20               # ... for this many samples in a row
    ref_tau_s: float = 300.0        # the nominal residual: a running mean over this
    arm_after_s: float = 200.0
    match: float = 0.1              # isolated: the change lies along one thruster's
                                    # signature within this (|off-axis part| / |change|)
    hold_s: float = 30.0            # recovered: the residual within half the threshold this long
    max_actions: int = 4            # isolations and output corrections per fault at most

    @classmethod
    def from_params(cls, p) -> 'ThrMonitorParams':
        f = 'navigation.fdir.thrusters.'
        return cls(window=get_int(p, f + 'window', min=10),
                   threshold_n=get_float(p, f + 'threshold_n', positive=True),
                   persist=get_int(p, f + 'persist', min=1),
                   ref_tau_s=get_float(p, f + 'ref_tau_s', positive=True),
                   arm_after_s=get_float(p, f + 'arm_after_s', min=0.0),
                   match=get_float(p, f + 'match', positive=True),
                   hold_s=get_float(p, f + 'hold_s', min=0.0),
                   max_actions=get_int(p, f + 'max_actions', min=1))


def curvature_weights(n: int, dt_s: float) -> np.ndarray:
    """w such that w . y is the least-squares second derivative of n samples y, dt_s apart,
    fitted with a quadratic (exact for any quadratic)."""
    tau = (np.arange(n) - 0.5 * (n - 1)) * dt_s
    v = np.column_stack([np.ones(n), tau, 0.5 * tau * tau])
    return np.linalg.pinv(v)[2]


def blame(columns: np.ndarray, change: np.ndarray) -> tuple[int, float, float]:
    """(thruster j, its thrust change a [N], off-axis ratio) explaining ``change`` best as a
    change of one thruster's thrust along its column: change ~ a columns[:, j]."""
    C = np.asarray(columns, float)
    a = (C.T @ change) / (C * C).sum(axis=0)
    off = np.linalg.norm(change[:, None] - C * a[None, :], axis=0)
    j = int(np.argmin(off))
    size = float(np.linalg.norm(change))
    return j, float(a[j]), float(off[j] / size) if size > 0 else math.inf


class ThrusterMonitor:
    """Thruster FDIR from what navigation sees: a command/response check.

    TM1 floats free in its housing, so its GRS position, twice differentiated, is minus the
    housing's acceleration: the SC's, plus its angular acceleration times the housing's
    offset from the centre of mass. The command (``f_thr_b_n``, ``t_thr_b_nm``: the wrench
    the allocation intends, the isolated thrusters' believed output included) predicts it
    on the on-board mass and inertia. Their difference, as a force (the quadratic fit's
    second derivative over ``window`` samples of TM1's position plus the prediction
    integrated twice), is the *residual*: the solar pressure and what the on-board model
    misses, which change slowly (its running mean over ``ref_tau_s`` is the nominal
    residual), plus a faulty thruster's error da, which jumps, along that thruster's
    *signature* c_j = d_j + m (J^-1 (r_j x d_j)) x r_h1 (direction, lever arm and housing
    offset, all on-board; the 12 signatures are 13 degrees apart at least).

    - A change beyond ``threshold_n`` for ``persist`` samples along one signature within
      ``match``: that thruster is *isolated*: DFACS switches it off and re-solves the
      allocation on the others with its believed output (``ok``, ``out_n``, published with
      the solution). Switched off, it is believed to deliver nothing; a change along it
      afterwards (on a window begun after the switch) corrects the belief (a valve stuck
      open goes on delivering its level: ``output_estimate``); one along another isolates
      that one too. A change along no signature is *detected* only (``unexplained``),
      tried again on each fresh window.
    - *Recovered*: the residual back within half the threshold for ``hold_s``; or, after a
      change no thruster explains, steady at a new level for ``hold_s``: that level becomes
      the reference (``new_reference``: a force the model misses, e.g. the solar pressure's
      model error, from which later faults are judged).

    A thruster whose loss would leave the others unable to give every force and torque is
    not isolated (``no_redundancy``).
    """

    NOMINAL, FAULTY = 0, 1

    @classmethod
    def from_params(cls, params, dt_s: float) -> 'ThrusterMonitor':
        """On the on-board database (``onboard.*``): the thruster layout, the mass and inertia
        the thrusters move while TM1 floats free (the platform with MOSA2 at its nominal
        angle and the suspended TM2), TM1's housing."""
        from gw_dynamics.models import geometry as G
        from gw_dynamics.models.plant.core import model_params
        pp = model_params(params)
        r2 = G.r_b_t(2)
        c2 = pp.pivot_b_m + r2 @ pp.mosa2_com_t2_m          # MOSA2's centre of mass
        j = pp.j_platform_b + r2 @ pp.j_mosa2_t2 @ r2.T + \
            pp.m_mosa2_kg * (float(c2 @ c2) * np.eye(3) - np.outer(c2, c2))
        return cls(ThrMonitorParams.from_params(params), dt_s, pp.thruster_matrix,
                   pp.m_platform_kg + pp.m_mosa2_kg + pp.m_tm_kg, j, pp.housing1_b_m,
                   G.r_b_t(1))

    def __init__(self, p: ThrMonitorParams, dt_s: float, b_matrix: np.ndarray, mass_kg: float,
                 inertia_b: np.ndarray, housing1_b_m: np.ndarray, r_b_h1: np.ndarray):
        self.p = p
        self.dt = dt_s
        self.B = np.asarray(b_matrix, float)
        self.m = float(mass_kg)
        self.j_inv = np.linalg.inv(np.asarray(inertia_b, float))
        self.h1 = np.asarray(housing1_b_m, float)
        self.r_b_h1 = np.asarray(r_b_h1, float)
        self.w2 = curvature_weights(p.window, dt_s)
        self.n = self.B.shape[1]
        # the residual force a unit thrust change of each thruster makes (3 x n)
        self.signatures = self.B[:3] + self.m * np.cross(
            (self.j_inv @ self.B[3:]).T, self.h1).T
        self.reset()

    def reset(self) -> None:
        W = self.p.window
        self.ok = np.ones(self.n, dtype=bool)
        self.out_n = np.zeros(self.n)         # believed output of an isolated thruster
        self.state = self.NOMINAL
        self._buf = np.zeros((2 * W, 3))      # each sample twice: a time-ordered slice
        self._i = 0
        self._filled = 0
        self._p = np.zeros(3)                 # the predicted acceleration, integrated twice
        self._v = np.zeros(3)
        self._ref = None
        self._count = 0
        self._quiet = 0
        self._acted: list[int] = []           # thrusters acted on in this fault
        self._actions = 0
        self._level = None                    # an unexplained change's level (then steady
        self._steady = 0                      # for this many samples: the new reference)
        self._hist: list = []                 # the last persist residuals (steadiness)
        self._next_try = 0                    # no new diagnosis before this step (a window on)
        self._no_redundancy: set[int] = set()

    def _clear(self) -> None:
        self._filled = 0
        self._p[:] = 0.0
        self._v[:] = 0.0
        self._count = 0
        self._next_try = 0
        self._hist = []

    def residual(self) -> np.ndarray | None:
        """The residual force over the last window [N], frame b (None: window not full)."""
        if self._filled < self.p.window:
            return None
        W = self.p.window
        return -self.m * (self.w2 @ self._buf[self._i:self._i + W])

    def _push(self, tm1_r_h_m, f_cmd_b_n, t_cmd_b_nm) -> np.ndarray | None:
        # the housing's acceleration the command predicts: the SC's, plus the angular
        # acceleration's at the housing's offset
        alpha = self.j_inv @ np.asarray(t_cmd_b_nm, float)
        a = np.asarray(f_cmd_b_n, float) / self.m + Q.cross3(alpha, self.h1)   # np.cross's arithmetic
        h = self.dt
        self._p += self._v * h + 0.5 * h * h * a
        self._v += a * h
        y = self.r_b_h1 @ np.asarray(tm1_r_h_m, float) + self._p
        W = self.p.window
        i = self._i
        self._buf[i] = y
        self._buf[i + W] = y
        self._i = i + 1 if i + 1 < W else 0
        self._filled = min(self._filled + 1, W)
        return self.residual()

    def check(self, k: int, tm1_r_h_m, f_cmd_b_n, t_cmd_b_nm) -> list[Event]:
        """Events for step k from TM1's GRS position (housing-1 frame; None: no valid
        readout) and the intended force and torque of the command applied over the step
        before (frame b; None: no command yet)."""
        if f_cmd_b_n is None or tm1_r_h_m is None or \
                not math.isfinite(float(np.sum(tm1_r_h_m))):
            self._clear()               # no readout (or a non-finite one): a fresh window
            return []
        r = self._push(tm1_r_h_m, f_cmd_b_n, t_cmd_b_nm)
        if r is None:
            self._hist = []
            return []
        self._hist.append(r)
        if len(self._hist) > self.p.persist:
            self._hist.pop(0)
        t = k * self.dt
        if self._ref is None or t < self.p.arm_after_s:
            self._ref = r.copy()        # the start's transients: the reference is the latest
            return []
        delta = r - self._ref
        size = float(np.linalg.norm(delta))
        h, thr = self.dt, self.p.threshold_n
        if self.state == self.NOMINAL:
            if size <= thr:
                self._count = 0
                self._ref += (h / self.p.ref_tau_s) * delta
                return []
            self._count += 1
            if self._count < self.p.persist:
                return []
            self.state = self.FAULTY
            self._acted, self._actions, self._quiet = [], 0, 0
            self._level, self._steady, self._count = None, 0, 0
            ev = self._diagnose(k, delta, size)
            # unexplained: judged again a whole window later (the change fully in it), and
            # then, still unexplained, held as a level new jumps are judged from
            return ev or [Event(k, 'thrusters', DETECTED, 'unexplained', 'none', size)]
        # FAULTY: back to the reference (recovered), or at a level no thruster explains
        # (unexplained: steady for hold_s it becomes the reference), or a new jump from it
        # (diagnosed as a jump from that level)
        units = [f'thruster_{j + 1}' for j in self._acted] or ['thrusters']
        if size <= 0.5 * thr:
            self._quiet += 1
            self._level = None
            if self._quiet * h < self.p.hold_s:
                return []
            self.state = self.NOMINAL
            return [Event(k, u, RECOVERED, 'force_consistent',
                          'reallocated' if self._acted else 'none', size) for u in units]
        self._quiet = 0
        if self._level is None:
            if size <= thr or k < self._next_try or not self._settled():
                return []
            ev = self._diagnose(k, delta, size)
            if not ev:                  # nothing explains it: watch it as a level
                self._level, self._steady, self._count = r.copy(), 0, 0
            return ev
        jump = r - self._level
        d = float(np.linalg.norm(jump))
        if d <= 0.5 * thr:
            self._steady += 1
            self._count = 0
            if self._steady * h < self.p.hold_s:
                return []
            self._ref = r.copy()        # the new reference: later changes judged from it
            self._level = None
            self.state = self.NOMINAL
            return [Event(k, u, RECOVERED, 'new_reference',
                          'reallocated' if self._acted else 'none', size) for u in units]
        self._steady = 0
        if d <= thr:                    # moving, not (yet) a jump: the level stays
            self._count = 0
            return []
        self._count += 1
        if self._count < self.p.persist or k < self._next_try or not self._settled():
            return []
        ev = self._diagnose(k, jump, d)
        if ev:
            self._level = None          # re-judged on a fresh window, from the reference
        else:
            self._level, self._count = r.copy(), 0
        return ev

    def _settled(self) -> bool:
        """The residual has moved less than a quarter of the threshold over the last
        persist samples (a change judged again while a fault is being handled must be
        whole: a mixture caught half-way may look like another thruster's)."""
        return len(self._hist) == self.p.persist and \
            float(np.linalg.norm(self._hist[-1] - self._hist[0])) <= 0.25 * self.p.threshold_n

    def _diagnose(self, k: int, delta: np.ndarray, size: float) -> list[Event]:
        """The thruster the change points at, isolated or its belief corrected (events);
        [] when no thruster explains it (tried again on the next fresh window)."""
        self._next_try = k + self.p.window    # tried again a whole window later
        if self._actions >= self.p.max_actions:
            return []
        j, a, off = blame(self.signatures, delta)
        if off > self.p.match:
            return []
        unit = f'thruster_{j + 1}'
        if self.ok[j]:
            rest = self.ok.copy()
            rest[j] = False
            if np.linalg.matrix_rank(self.B[:, rest]) < 6:
                if j in self._no_redundancy:
                    return []
                self._no_redundancy.add(j)
                return [Event(k, unit, DETECTED, 'no_redundancy', 'none', a)]
            self.ok[j] = False
            self.out_n[j] = 0.0        # switched off: believed to deliver nothing until seen
            ev = Event(k, unit, ISOLATED, 'force_signature', 'reallocate', a)
        else:
            self.out_n[j] = max(0.0, self.out_n[j] + a)
            ev = Event(k, unit, ISOLATED, 'output_estimate', 'reallocate', a)
        self._actions += 1
        if j not in self._acted:
            self._acted.append(j)
        self._clear()                  # the next window begins after the re-allocation
        return [ev]
