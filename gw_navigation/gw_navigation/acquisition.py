"""Laser link acquisition (reference paper section 3.1), no middleware.

One :class:`LinkEnd` per bench of a spacecraft: the end of one arm (A-B joins A1 and B2, B-C
joins B1 and C2, C-A joins C1 and A2). Arms are acquired in sequence (A-B, then B-C, then
C-A by default); the transmitter of an arm (the spacecraft shared with the previous arm: A,
then B, then C) starts when its previous arm is tracking, which it knows locally; receivers
stare from the start. Every decision is taken from what the spacecraft itself sees (its CCD
and QPD, its estimate) and the simulated clock, never from the other spacecraft's state:
the only coupling is the light.

Stages (gw_msgs/AcquisitionStatus):

- PRE_POINTING: point the bench at the remote spacecraft from "ground navigation" (the
  ephemeris plus a ground-navigation error) until the attitude has settled;
- SCANNING (transmitter): laser on, the bench axis swept along an Archimedean spiral
  around the ground direction covering the uncertainty cone, pitch from the beam divergence,
  speed such that every point of the cone stays lit for the round trip; ends when the CCD
  sees the receiver's answer (or, at the end of the spiral, in FAILED and a retry);
- STARING (receiver): laser off, waiting for the CCD to see the transmitter's beam (timeout:
  FAILED and retry);
- CCD_ALIGN: the axis aligned on the incoming beam seen by the CCD. The receiver keeps the
  direction it measured (the transmitter's spiral moves on), points at it with its
  attitude, then turns its laser on: its beam, point-ahead compensated, goes back along the
  incoming one. The transmitter, seeing that answer, ends its scan, turns its laser off and
  aligns on the receiver's beam, then turns its laser back on;
- ROUGH: if the QPD does not see the remote beam after alignment, lasers on and off in turn
  while the CCD keeps aligning, until the QPD sees it;
- FINE: pointing on the QPD/DWS angles of arrival, lasers on;
- TRACKING: the QPD error below threshold for the hold time: the link is established and
  kept (its bench keeps pointing on the QPD while the next arm is acquired).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gw_dynamics.framework.params import ConfigError, get_float, get_int, get_str_list
from gw_dynamics.framework.seeds import stream
from gw_dynamics.models import geometry as G

IDLE, PRE_POINTING, SCANNING, STARING, CCD_ALIGN, ROUGH, FINE, TRACKING, FAILED = range(9)
NAMES = ('IDLE', 'PRE_POINTING', 'SCANNING', 'STARING', 'CCD_ALIGN', 'ROUGH', 'FINE',
         'TRACKING', 'FAILED')
TRANSMITTER, RECEIVER = 0, 1


@dataclass
class AcqParams:
    sequence: list[str]            # e.g. ['A-B', 'B-C', 'C-A']; the first letter transmits
    cone_rad: float                # uncertainty cone half-angle the spiral covers
    pitch_rad: float               # spiral pitch (from the beam divergence)
    speed_radps: float             # speed along the spiral
    ground_nav_attitude_rad: float  # 1-sigma of the pointing knowledge at pre-pointing
    settle_rad: float              # pre-pointing: attitude error below this ...
    settle_s: float                # ... for this long
    answer_rad: float              # the receiver answers when it points this close to the beam
    align_rad: float               # CCD_ALIGN done when the CCD error is below this ...
    align_s: float                 # ... for this long
    qpd_wait_s: float              # after alignment, wait this long for the QPD
    rough_period_s: float          # laser on/off period in ROUGH
    fine_rad: float                # TRACKING when the QPD error is below this ...
    fine_s: float                  # ... for this long
    stare_timeout_s: float         # receiver gives up after this
    max_attempts: int
    cone_growth: float             # the cone of a retry, relative to the previous one
    max_turn_radps: float = math.inf   # cap of the spiral's angular rate about its centre

    @classmethod
    def from_params(cls, p) -> 'AcqParams':
        g = lambda n, **kw: get_float(p, f'navigation.acquisition.{n}', **kw)  # noqa: E731
        div = get_float(p, 'onboard.payload.wavelength_m', positive=True) / (
            math.pi * get_float(p, 'onboard.payload.beam_waist_m', positive=True))
        seq = get_str_list(p, 'navigation.acquisition.sequence')
        for arm in seq:
            a, _, b = arm.partition('-')
            if a not in G.SC_NAMES or b not in G.SC_NAMES or a == b:
                raise ConfigError(f'navigation.acquisition.sequence: bad arm {arm!r}')
        pitch = g('pitch_divergences', positive=True) * div
        return cls(
            sequence=seq, cone_rad=g('cone_rad', positive=True), pitch_rad=pitch,
            speed_radps=g('dwell_divergences', positive=True) * div / g('dwell_s', positive=True),
            ground_nav_attitude_rad=g('ground_nav_attitude_rad', min=0.0),
            settle_rad=g('settle_rad', positive=True), settle_s=g('settle_s', min=0.0),
            answer_rad=g('answer_rad', positive=True),
            align_rad=g('align_rad', positive=True), align_s=g('align_s', min=0.0),
            qpd_wait_s=g('qpd_wait_s', positive=True), rough_period_s=g('rough_period_s', positive=True),
            fine_rad=g('fine_rad', positive=True), fine_s=g('fine_s', min=0.0),
            stare_timeout_s=g('stare_timeout_s', positive=True),
            max_attempts=get_int(p, 'navigation.acquisition.max_attempts', min=1),
            cone_growth=g('cone_growth', min=1.0),
            max_turn_radps=get_float(p, 'navigation.acquisition.max_turn_radps', math.inf,
                                     positive=True))

    @property
    def _inner(self) -> tuple[float, float, float]:
        """(radius, arc length, time) where the spiral's turn rate speed / r falls to
        ``max_turn_radps``: inside it the spiral turns at that rate (slower than ``speed``,
        so every point is lit longer), outside it runs at ``speed``."""
        r_c = self.speed_radps / self.max_turn_radps
        b = self.pitch_rad / (2 * math.pi)
        return r_c, spiral_length(r_c, self.pitch_rad), (r_c / b) / self.max_turn_radps

    def spiral_at(self, t: float) -> tuple[float, float]:
        """(radius, angle) of the scan t seconds after it started."""
        if t <= 0:
            return 0.0, 0.0
        r_c, s_c, t_c = self._inner
        if t < t_c:
            phi = self.max_turn_radps * t
            return self.pitch_rad / (2 * math.pi) * phi, phi
        return spiral_point(s_c + self.speed_radps * (t - t_c), self.pitch_rad)

    def scan_duration(self, cone: float) -> float:
        r_c, s_c, t_c = self._inner
        if cone <= r_c:
            return (cone / (self.pitch_rad / (2 * math.pi))) / self.max_turn_radps
        return t_c + (spiral_length(cone, self.pitch_rad) - s_c) / self.speed_radps


def spiral_length(r_max: float, pitch: float) -> float:
    """Arc length of the Archimedean spiral r = pitch phi / 2 pi from 0 to r_max."""
    b = pitch / (2 * math.pi)
    phi = r_max / b
    return 0.5 * b * (phi * math.sqrt(1 + phi * phi) + math.asinh(phi))


def spiral_point(s: float, pitch: float) -> tuple[float, float]:
    """(radius, angle) at arc length s along r = pitch phi / 2 pi (inverse of the length,
    a few Newton steps)."""
    b = pitch / (2 * math.pi)
    if s <= 0:
        return 0.0, 0.0
    phi = math.sqrt(2 * s / b)                          # large-phi approximation as start
    for _ in range(8):
        f = 0.5 * b * (phi * math.sqrt(1 + phi * phi) + math.asinh(phi)) - s
        phi -= f / (b * math.sqrt(1 + phi * phi))
    return b * phi, phi


def tangent_basis(v: np.ndarray, e_z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors across a pointing direction: u in the bench plane, w out of it."""
    w = e_z - float(e_z @ v) * v
    w = w / np.linalg.norm(w)
    u = np.cross(w, v)
    return u, w


class LinkEnd:
    """The state machine of one bench's link."""

    def __init__(self, p: AcqParams, sc: int, bench: int, seed: int):
        self.p = p
        self.sc, self.bench = sc, bench
        self.remote = G.remote_of(sc, bench)
        a, b = sorted((sc, self.remote))
        self.arm = None
        for i, arm in enumerate(p.sequence):
            x, _, y = arm.partition('-')
            ends = {G.SC_NAMES.index(x), G.SC_NAMES.index(y)}
            if ends == {sc, self.remote}:
                self.arm, self.order = arm, i
                self.role = TRANSMITTER if G.SC_NAMES.index(x) == sc else RECEIVER
        if self.arm is None:
            self.arm, self.order, self.role = G.link_name(a, b), None, RECEIVER
        self.state = IDLE
        self.attempt = 1
        self.cone = p.cone_rad
        self.t_state = 0.0
        self.t_ok = None
        self.reason = 'start'
        self.history: list[tuple[float, int, str]] = []
        rng = stream(seed, sc, 'ground_navigation')
        # pointing knowledge error of this bench's direction at pre-pointing (fixed for the
        # run); the orbit-determination error is not here but in the truth's orbit (the
        # ground's ephemeris is off by it: orbit.od_* of the scenario's dispersions)
        self.ground_err = rng.normal(0.0, 1.0, 2) * p.ground_nav_attitude_rad
        self.laser = False
        self.seen = None               # incoming beam seen by the CCD: its offset from the
        self.t_seen = None             # ephemeris direction (in-plane, out-of-plane) [rad]
        self.t_qpd = None              # last time the QPD saw the beam [s]

    @property
    def name(self) -> str:
        return NAMES[self.state]

    def _go(self, t: float, state: int, reason: str) -> None:
        self.answering = False
        self.state = state
        self.t_state = t
        self.t_ok = None
        self.reason = reason
        self.history.append((t, state, reason))

    def _held(self, t: float, ok: bool, dur: float) -> bool:
        if not ok:
            self.t_ok = None
            return False
        if self.t_ok is None:
            self.t_ok = t
        return t - self.t_ok >= dur

    # ------------------------------------------------------------------ per step
    def step(self, t: float, previous_tracking: bool, att_err_norm: float, ccd, qpd,
             ccd_offset=None) -> None:
        """Advance on the local observations: ``ccd``/``qpd`` (detected, lambda, eta) of this
        bench, the attitude pointing error norm (from the desired axes of this stage), the
        offset of the incoming direction the CCD measures from the ephemeris direction
        (in-plane, out-of-plane; None when nothing is seen: the directions turn with the
        constellation, ~2e-7 rad/s, so what is kept is the offset, not an inertial direction),
        and whether this spacecraft's previous arm in the sequence is tracking."""
        p = self.p
        s = self.state
        dt_state = t - self.t_state
        ccd_err = math.hypot(ccd[1], ccd[2]) if ccd[0] else None
        qpd_err = math.hypot(qpd[1], qpd[2]) if qpd[0] else None
        if qpd_err is not None:
            self.t_qpd = t
        # the QPD's grace (qpd_wait_s) runs from its last detection, or from the state's entry
        # when it has not seen the beam in this state yet
        t_lost = t - max(self.t_state, self.t_qpd if self.t_qpd is not None else -math.inf)
        if ccd_offset is not None:
            # what the CCD sees, averaged over ~2 s (its noise: ~0.5 µrad a sample)
            if self.seen is None or self.t_seen is None or t - self.t_seen > 30.0:
                self.seen = np.array(ccd_offset, dtype=float)
            else:
                self.seen = 0.95 * self.seen + 0.05 * np.asarray(ccd_offset)
            self.t_seen = t
        if s == IDLE:
            if self.order is None:
                return
            if self.role == RECEIVER or previous_tracking:
                self._go(t, PRE_POINTING, 'arm scheduled')
        elif s == PRE_POINTING:
            if self._held(t, att_err_norm < p.settle_rad, p.settle_s):
                if self.role == TRANSMITTER:
                    self._go(t, SCANNING, 'pointed at the ground-navigation direction')
                else:
                    self._go(t, STARING, 'pointed; laser off, CCD watching')
        elif s == SCANNING:
            if ccd[0]:
                self._go(t, CCD_ALIGN, 'CCD sees the receiver\'s beam')
            elif dt_state > p.scan_duration(self.cone) + 40.0:
                self._fail(t, f'spiral of {self.cone * 1e6:.1f} µrad finished without an answer')
        elif s == STARING:
            if ccd[0]:
                self._go(t, CCD_ALIGN, 'CCD sees the transmitter\'s beam')
            elif dt_state > p.stare_timeout_s:
                self._fail(t, f'no beam within {p.stare_timeout_s:.0f} s')
        elif s == CCD_ALIGN:
            if self.role == RECEIVER and not self.answering and att_err_norm < p.answer_rad:
                self.answering = True
            # aligned: on the CCD error while the beam is seen, else on the attitude error to
            # the direction the CCD measured
            ok = ccd_err < p.align_rad if ccd[0] else att_err_norm < p.align_rad
            if self._held(t, ok, p.align_s):
                self._go(t, FINE if qpd_err is not None else ROUGH,
                         'aligned on the incoming beam' + ('; QPD sees it' if qpd_err is not None else ''))
            elif dt_state > p.stare_timeout_s:
                self._fail(t, 'could not align on the incoming beam')
        elif s == ROUGH:
            if qpd_err is not None:
                self._go(t, FINE, 'QPD sees the beam')
            elif dt_state > p.qpd_wait_s + 10 * p.rough_period_s:
                self._fail(t, 'the QPD never saw the beam')
        elif s == FINE:
            if qpd_err is None:
                if t_lost > p.qpd_wait_s:
                    self._go(t, ROUGH, f'QPD lost the beam for {t_lost:.1f} s')
                return
            if self._held(t, qpd_err < p.fine_rad, p.fine_s):
                self._go(t, TRACKING, f'QPD error {qpd_err * 1e9:.0f} nrad: link established')
        elif s == TRACKING:
            if qpd_err is None and t_lost > p.qpd_wait_s:
                self._go(t, FINE, f'QPD lost the beam for {t_lost:.1f} s')
        elif s == FAILED:
            if self.attempt < p.max_attempts and dt_state > 20.0:
                self.attempt += 1
                self.cone *= p.cone_growth
                self._go(t, PRE_POINTING, f'retry {self.attempt} (cone {self.cone * 1e6:.1f} µrad)')

    def _fail(self, t: float, why: str) -> None:
        self._go(t, FAILED, why + (f'; retry {self.attempt + 1} of {self.p.max_attempts} follows'
                                   if self.attempt < self.p.max_attempts else '; no retry left'))

    # ------------------------------------------------------------------ outputs
    def laser_on(self, t: float) -> bool:
        s = self.state
        if s == SCANNING or s == FINE or s == TRACKING:
            return True
        if s == CCD_ALIGN:
            # the receiver answers as soon as it points within answer_rad of the beam it saw
            # (its answer must reach the transmitter while the spiral is near); the
            # transmitter aligns dark on that answer
            return self.role == RECEIVER and self.answering
        if s == ROUGH:
            k = int((t - self.t_state) / (self.p.rough_period_s / 2))
            return (k % 2 == 0) == (self.role == RECEIVER)
        return False

    def scan_offset(self, t: float) -> tuple[float, float]:
        """(in-plane, out-of-plane) offset of the desired axis while scanning [rad]."""
        if self.state != SCANNING:
            return 0.0, 0.0
        r, phi = self.p.spiral_at(t - self.t_state)
        r = min(r, self.cone)
        return r * math.cos(phi), r * math.sin(phi)

    def base_offset(self) -> tuple[float, float]:
        """Offset of this stage's desired axis from the ephemeris direction (in-plane,
        out-of-plane) without the spiral: the incoming beam's once seen, else the
        ground-navigation one."""
        if self.state in (CCD_ALIGN, ROUGH, FINE, TRACKING) and self.seen is not None:
            return float(self.seen[0]), float(self.seen[1])
        return float(self.ground_err[0]), float(self.ground_err[1])

    def scan_motion(self, t: float, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The spiral's (offset, rate, acceleration) at t while scanning (zeros otherwise),
        by central differences over h (the step): the navigation module adds it unshaped
        to the shaped :meth:`base_offset`, so the commanded path is the spiral itself."""
        if self.state != SCANNING:
            z = np.zeros(2)
            return z, z.copy(), z.copy()
        m, c, pl = (np.array(self.scan_offset(t + d)) for d in (-h, 0.0, h))
        return c, (pl - m) / (2.0 * h), (pl - 2.0 * c + m) / (h * h)

    def desired_offset(self, t: float) -> tuple[float, float]:
        """Offset of this stage's desired axis from the ephemeris direction (in-plane,
        out-of-plane): :meth:`base_offset` plus the spiral while scanning."""
        du, dw = self.scan_offset(t)
        b = self.base_offset()
        return b[0] + du, b[1] + dw

    def uses_ccd(self) -> bool:
        return self.state in (CCD_ALIGN, ROUGH)

    def uses_qpd(self) -> bool:
        return self.state in (FINE, TRACKING)

    def tracking(self) -> bool:
        return self.state == TRACKING
