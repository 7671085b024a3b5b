"""Link-delay core (no middleware): carries the beam each bench emits to the remote
spacecraft with the light time of the orbits.

For a receiving bench at reception time t_r, the beam that arrives was emitted at
t_e = t_r - dt, dt solving |r_R(t_r) - r_E(t_r - dt)| = c dt on the ephemeris (the exact
form of the reference paper's eq 8), or a fixed delay when configured (``link.delay_mode:
fixed``). The emitter's state at t_e (laser on, emission direction) is interpolated between
the two emitted steps that bracket t_e; before the run's first step the first step's state
holds. What arrives:

- ``k_from_i``: the direction the light appears to come from at the receiver, i.e. the
  reversed propagation direction aberrated by the receiver's velocity (first order in v/c);
- ``offset_rad``: the angle between the emitted beam axis (in the inertial frame, i.e. with
  the emitter's own aberration) and the emitter->receiver ray: the emitter's pointing error;
- ``intensity_w_m2``: far field of a Gaussian beam of waist w0 (divergence half-angle
  theta = lambda / (pi w0)): I = 2 P / (pi (theta L)^2) exp(-2 (offset / theta)^2);
- ``present``: laser on and offset below ``link.max_offset_divergences`` x theta (a beam
  pointed further away does not arrive).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gw_dynamics.framework.constants import C_MPS
from gw_dynamics.framework.params import get_float, get_str
from gw_dynamics.framework.quaternion import norm3
from gw_dynamics.models.link import jit as _lj


@dataclass
class LinkParams:
    delay_mode: str                 # 'ephemeris' or 'fixed'
    fixed_delay_s: float
    wavelength_m: float
    beam_waist_m: float
    max_offset_div: float

    @property
    def divergence_rad(self) -> float:
        return self.wavelength_m / (math.pi * self.beam_waist_m)

    @classmethod
    def from_params(cls, p) -> 'LinkParams':
        return cls(
            delay_mode=get_str(p, 'link.delay_mode', choices=('ephemeris', 'fixed')),
            fixed_delay_s=get_float(p, 'link.fixed_delay_s', positive=True),
            wavelength_m=get_float(p, 'payload.wavelength_m', positive=True),
            beam_waist_m=get_float(p, 'payload.beam_waist_m', positive=True),
            max_offset_div=get_float(p, 'link.max_offset_divergences', positive=True),
        )


def aberrate(n: np.ndarray, v_mps: np.ndarray) -> np.ndarray:
    """Propagation direction ``n`` (unit, inertial) as seen by an observer moving at ``v``
    (first order in v/c), normalised."""
    b = v_mps / C_MPS
    m = n - b + float(n @ b) * n
    return m / norm3(m)


def emitted_axis_inertial(k_emitter_frame: np.ndarray, v_emitter_mps: np.ndarray) -> np.ndarray:
    """Axis of a beam emitted along ``k`` in the emitter's rest frame, seen in the inertial
    frame (inverse aberration, first order)."""
    b = v_emitter_mps / C_MPS
    m = k_emitter_frame + b - float(k_emitter_frame @ b) * k_emitter_frame
    return m / norm3(m)


class LinkDelay:
    def __init__(self, params: LinkParams, ephemeris, light_time_fn=None):
        self.p = params
        self.eph = ephemeris
        self._lt = light_time_fn

    def emission_time(self, emitter: int, receiver: int, t_r_s: float) -> float:
        if self.p.delay_mode == 'fixed' or self._lt is None:
            return t_r_s - self.p.fixed_delay_s
        dt, t_e = self._lt(self.eph, emitter, receiver, t_r_s)
        return t_e

    def arriving(self, emitter: int, receiver: int, t_r_s: float, t_e_s: float,
                 laser_on: bool, k_emit_i: np.ndarray, power_w: float) -> dict:
        """Arriving-beam values for a reception at t_r of what ``emitter`` sent at t_e."""
        r_e, v_e = self.eph.state(emitter, t_e_s)
        r_r, v_r = self.eph.state(receiver, t_r_s)
        # compiled: link_jit.arrival is emitted_axis_inertial, the offset of the ray from that
        # axis (atan2, not acos: acos(1 - theta^2/2) loses every digit below ~1e-8 rad) and
        # -aberrate(ray, v_r)
        dist, offset, k_from = _lj.arrival(r_e, v_e, r_r, v_r,
                                           np.asarray(k_emit_i, dtype=float), C_MPS)
        theta = self.p.divergence_rad
        intensity = 2.0 * power_w / (math.pi * (theta * dist) ** 2) * math.exp(-2.0 * (offset / theta) ** 2)
        present = bool(laser_on) and offset < self.p.max_offset_div * theta
        return {'present': present, 'k_from_i': k_from, 'offset_rad': offset,
                'intensity_w_m2': intensity if present else 0.0, 'light_time_s': t_r_s - t_e_s,
                'distance_m': dist}


def interpolate_direction(k0: np.ndarray, k1: np.ndarray, f: float) -> np.ndarray:
    k = (1.0 - f) * k0 + f * k1
    return k / norm3(k)
