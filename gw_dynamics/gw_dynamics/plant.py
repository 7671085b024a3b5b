"""Spacecraft plant core (no middleware): Basilisk-style ``reset`` / ``step``.

Backbone version: rigid-body attitude of the spacecraft (Euler's equations, RK4, quaternion
renormalised every step) and the MOSA2 rotation (a rigid rotor about z_b driven by its
torque, reacting on the spacecraft); the spacecraft centre of mass follows the orbit
ephemeris. The full 19-DoF coupled model with the test masses, disturbances and actuator
noise replaces it (docs/architecture.md, "Plant").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import geometry as G
from . import quaternion as Q
from .params import ConfigError, get_float, get_vector


@dataclass
class Command:
    """Actuator command applied over one step (names as in gw_msgs/ActuatorCommand)."""
    t_thr_b_nm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    f_thr_b_n: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t_mosa2_nm: float = 0.0
    paam_rad: np.ndarray = field(default_factory=lambda: np.zeros(4))
    laser_on: tuple[bool, bool] = (True, True)


@dataclass
class PlantParams:
    inertia_b_kgm2: np.ndarray
    mosa2_inertia_kgm2: float
    init_att_error_rad: np.ndarray
    init_rate_b_radps: np.ndarray
    init_alpha_mosa2_rad: float
    laser_power_w: float

    @classmethod
    def from_params(cls, p: dict) -> 'PlantParams':
        inertia = np.array(get_vector(p, 'spacecraft.inertia_diag_kgm2', 3))
        if np.any(inertia <= 0):
            raise ConfigError(f'spacecraft.inertia_diag_kgm2 must be positive, got {inertia}')
        return cls(
            inertia_b_kgm2=inertia,
            mosa2_inertia_kgm2=get_float(p, 'spacecraft.mosa.inertia_zz_kgm2', positive=True),
            init_att_error_rad=np.array(get_vector(p, 'plant.initial.attitude_error_rad', 3)),
            init_rate_b_radps=np.array(get_vector(p, 'plant.initial.rate_b_radps', 3)),
            init_alpha_mosa2_rad=get_float(p, 'plant.initial.alpha_mosa2_rad', min=-0.05, max=0.05),
            laser_power_w=get_float(p, 'payload.laser_power_w', positive=True),
        )


class Plant:
    """Truth dynamics of one spacecraft."""

    def __init__(self, params: PlantParams, sc: int, ephemeris, seed: int):
        self.p = params
        self.sc = sc
        self.eph = ephemeris
        self.seed = seed
        self.t_s = 0.0

    def reset(self, t0_s: float, q_bi0: np.ndarray) -> None:
        """Initial state: ``q_bi0`` (the nominal pointing attitude) rotated by the configured
        initial attitude error, the configured rates and MOSA2 angle."""
        self.t_s = float(t0_s)
        self.q_bi = Q.normalize(Q.mul(q_bi0, Q.from_rotvec(self.p.init_att_error_rad)))
        self.omega_b = self.p.init_rate_b_radps.astype(float).copy()
        self.alpha = float(self.p.init_alpha_mosa2_rad)
        self.omega_alpha = 0.0
        self.paam = np.zeros(4)
        self.laser_on = [True, True]
        self.last_t_thr = np.zeros(3)
        self.last_f_thr = np.zeros(3)

    # ------------------------------------------------------------------ dynamics
    def _deriv(self, q, w, wa, t_b, t_m):
        inertia = self.p.inertia_b_kgm2
        jm = self.p.mosa2_inertia_kgm2
        # MOSA2 spins about z_b: its angular momentum jm*(w_z + wa) couples into the body.
        h = inertia * w + np.array([0.0, 0.0, jm * (w[2] + wa)])
        # body: I w' = t_b - t_m z - w x h  (the MOSA2 drive torque reacts on the body)
        wdot = (t_b - np.array([0.0, 0.0, t_m]) - Q.cross3(w, h)) / inertia
        # MOSA2 relative acceleration: jm (w_z' + wa') = t_m
        wadot = t_m / jm - wdot[2]
        qdot = 0.5 * Q.mul(q, np.array([0.0, w[0], w[1], w[2]]))
        return qdot, wdot, wa, wadot

    def step(self, cmd: Command, dt_s: float) -> None:
        t_b = np.asarray(cmd.t_thr_b_nm, dtype=float)
        t_m = float(cmd.t_mosa2_nm)
        q, w, a, wa = self.q_bi, self.omega_b, self.alpha, self.omega_alpha
        k1 = self._deriv(q, w, wa, t_b, t_m)
        k2 = self._deriv(q + 0.5 * dt_s * k1[0], w + 0.5 * dt_s * k1[1], wa + 0.5 * dt_s * k1[3], t_b, t_m)
        k3 = self._deriv(q + 0.5 * dt_s * k2[0], w + 0.5 * dt_s * k2[1], wa + 0.5 * dt_s * k2[3], t_b, t_m)
        k4 = self._deriv(q + dt_s * k3[0], w + dt_s * k3[1], wa + dt_s * k3[3], t_b, t_m)
        s = dt_s / 6.0
        self.q_bi = Q.normalize(q + s * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]))
        self.omega_b = w + s * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        self.alpha = a + s * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        self.omega_alpha = wa + s * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        self.paam = np.asarray(cmd.paam_rad, dtype=float).copy()
        self.laser_on = [bool(cmd.laser_on[0]), bool(cmd.laser_on[1])]
        self.last_t_thr = t_b.copy()
        self.last_f_thr = np.asarray(cmd.f_thr_b_n, dtype=float).copy()
        self.t_s += dt_s

    # ------------------------------------------------------------------ outputs
    def position(self) -> tuple[np.ndarray, np.ndarray]:
        return self.eph.pos(self.sc, self.t_s), self.eph.vel(self.sc, self.t_s)

    def emissions(self):
        """[(laser_on, k_i, power_w)] of bench 1 and 2 at the current time."""
        r_ib = Q.dcm(self.q_bi)
        out = []
        for b in (1, 2):
            k_b = G.emission_direction_b(b, self.alpha, self.paam[2 * b - 2], self.paam[2 * b - 1])
            out.append((self.laser_on[b - 1], r_ib @ k_b, self.p.laser_power_w))
        return out

    def angular_momentum_i(self) -> np.ndarray:
        inertia = self.p.inertia_b_kgm2
        jm = self.p.mosa2_inertia_kgm2
        h_b = inertia * self.omega_b + np.array([0.0, 0.0, jm * (self.omega_b[2] + self.omega_alpha)])
        return Q.dcm(self.q_bi) @ h_b


def finite_or_raise(name: str, v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{name} is not finite: {a.tolist()}')
    return a


__all__ = ['Plant', 'PlantParams', 'Command', 'finite_or_raise', 'math']
