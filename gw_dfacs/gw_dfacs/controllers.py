"""Control laws (no middleware).

Backbone version: a PD attitude law per body axis and a PD MOSA2 law. The H-infinity
mixed-sensitivity design, the test-mass loops and the thruster allocation replace it
(docs/architecture.md, "DFACS").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gw_dynamics.params import get_float, get_vector


@dataclass
class PdParams:
    inertia_b_kgm2: np.ndarray
    mosa2_inertia_kgm2: float
    att_bandwidth_hz: float
    mosa_bandwidth_hz: float
    damping: float

    @classmethod
    def from_params(cls, p) -> 'PdParams':
        return cls(np.array(get_vector(p, 'spacecraft.inertia_diag_kgm2', 3)),
                   get_float(p, 'spacecraft.mosa.inertia_zz_kgm2', positive=True),
                   get_float(p, 'dfacs.pd.attitude_bandwidth_hz', positive=True),
                   get_float(p, 'dfacs.pd.mosa_bandwidth_hz', positive=True),
                   get_float(p, 'dfacs.pd.damping', positive=True))


class PdController:
    def __init__(self, params: PdParams):
        self.p = params
        wn = 2 * math.pi * params.att_bandwidth_hz
        self.kp, self.kd = wn * wn, 2 * params.damping * wn
        wm = 2 * math.pi * params.mosa_bandwidth_hz
        self.kpm, self.kdm = wm * wm, 2 * params.damping * wm

    def torque(self, att_err_rad, rate_err_radps) -> np.ndarray:
        return -self.p.inertia_b_kgm2 * (self.kp * np.asarray(att_err_rad) +
                                         self.kd * np.asarray(rate_err_radps))

    def mosa_torque(self, alpha_err_rad, omega_alpha_radps) -> float:
        return float(-self.p.mosa2_inertia_kgm2 * (self.kpm * alpha_err_rad +
                                                   self.kdm * omega_alpha_radps))
