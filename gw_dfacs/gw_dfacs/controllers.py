"""Control laws (no middleware).

Every loop is a discrete PID on an estimated error and its estimated rate, with gains set by
a bandwidth (natural frequency w_n, damping zeta, integral corner w_n / 10):
u = -J (w_n^2 e + 2 zeta w_n de + (w_n^3 / 10) int e). Loops of the drag-free and attitude
control system (DFACS):

- SC attitude (3 axes) -> thruster torque;
- MOSA2 angle -> MOSA2 drive torque;
- drag-free: TM1's position in its housing -> thruster force (the SC follows TM1);
- suspension: TM2's position -> GRS forces on TM2; TM1/TM2 attitude -> GRS torques.

The SC attitude and MOSA2 pointing loops use the mixed-sensitivity H-infinity design
(hinf.py, matrices in config/controller.yaml) when ``dfacs.pointing_law`` is ``hinf`` (the
default) and the PID law above when it is ``pid``; the test-mass loops are always PID.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gw_dynamics.framework.params import ConfigError, get, get_float, get_vector

POINTING_LAWS = ('hinf', 'pid')


@dataclass
class PidGains:
    kp: float
    kd: float
    ki: float

    @classmethod
    def from_bandwidth(cls, f_hz: float, zeta: float, integral: bool = True) -> 'PidGains':
        wn = 2 * math.pi * f_hz
        return cls(wn * wn, 2 * zeta * wn, wn ** 3 / 10.0 if integral else 0.0)


class Pid:
    """u = -inertia * (kp e + kd de + ki int e), per component."""

    def __init__(self, gains: PidGains, inertia, dt_s: float, n: int):
        self.g = gains
        self.inertia = np.asarray(inertia, dtype=float) * np.ones(n)
        self.dt = dt_s
        self.integral = np.zeros(n)

    def __call__(self, e, de) -> np.ndarray:
        e = np.asarray(e, dtype=float)
        self.integral += e * self.dt
        return -self.inertia * (self.g.kp * e + self.g.kd * np.asarray(de) + self.g.ki * self.integral)


@dataclass
class LoopConfig:
    attitude_hz: float
    mosa_hz: float
    dragfree_hz: float
    suspension_hz: float
    tm_attitude_hz: float
    damping: float
    pointing_law: str = 'hinf'

    @classmethod
    def from_params(cls, p) -> 'LoopConfig':
        g = lambda n: get_float(p, f'dfacs.bandwidth_hz.{n}', positive=True, max=1.0)  # noqa: E731
        law = get(p, 'dfacs.pointing_law', 'hinf')
        if law not in POINTING_LAWS:
            raise ConfigError(f'parameter dfacs.pointing_law must be one of {POINTING_LAWS}, '
                              f'got {law!r}')
        return cls(g('attitude'), g('mosa2'), g('dragfree'), g('suspension'), g('tm_attitude'),
                   get_float(p, 'dfacs.damping', positive=True), law)


class Dfacs:
    """All DFACS loops of one spacecraft."""

    def __init__(self, cfg: LoopConfig, p, dt_s: float):
        # the on-board database's mass properties (knowledge, not the truth)
        inertia = np.array(get_vector(p, 'onboard.spacecraft.inertia_diag_kgm2', 3))
        j_m = get_vector(p, 'onboard.spacecraft.mosa2.inertia_diag_kgm2', 3)[2]
        c = get_vector(p, 'onboard.spacecraft.mosa2.com_from_pivot_t2_m', 3)
        m_m = get_float(p, 'onboard.spacecraft.mosa2.mass_kg', positive=True)
        m_t = get_float(p, 'onboard.spacecraft.tm.mass_kg', positive=True)
        j_t = get_float(p, 'onboard.spacecraft.tm.inertia_kgm2', positive=True)
        m_sys = get_float(p, 'onboard.spacecraft.mass_kg', positive=True) + m_m + 2 * m_t
        j_pivot = j_m + m_m * (c[0] ** 2 + c[1] ** 2)
        z = cfg.damping
        self.inertia, self.j_pivot = inertia, j_pivot
        self.law = cfg.pointing_law
        if self.law == 'hinf':
            from gw_dfacs.hinf import load_controllers
            hinf = load_controllers(p)
            self.att, self.mosa = hinf['attitude'], hinf['mosa2']
        else:
            self.att = Pid(PidGains.from_bandwidth(cfg.attitude_hz, z), inertia, dt_s, 3)
            self.mosa = Pid(PidGains.from_bandwidth(cfg.mosa_hz, z), j_pivot, dt_s, 1)
        self.dragfree = Pid(PidGains.from_bandwidth(cfg.dragfree_hz, z), m_sys, dt_s, 3)
        self.susp = Pid(PidGains.from_bandwidth(cfg.suspension_hz, z), m_t, dt_s, 3)
        self.tm_att = Pid(PidGains.from_bandwidth(cfg.tm_attitude_hz, z, integral=False), j_t, dt_s, 6)
        self.m_t, self.j_t = m_t, j_t
