"""Attitude estimators (no middleware).

Backbone version: an alpha-beta tracker on the measured attitude and MOSA2 angle (first
order in the attitude and rate residuals). The MEKF of the reference paper and its
baselines replace it (docs/architecture.md, "Navigation").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gw_dynamics import quaternion as Q
from gw_dynamics.params import get_float


@dataclass
class AlphaBetaParams:
    alpha: float      # position gain (0..1]
    beta: float       # rate gain

    @classmethod
    def from_params(cls, p) -> 'AlphaBetaParams':
        return cls(get_float(p, 'navigation.alpha_beta.alpha', min=1e-6, max=1.0),
                   get_float(p, 'navigation.alpha_beta.beta', min=0.0, max=2.0))


class AlphaBetaEstimator:
    def __init__(self, params: AlphaBetaParams, dt_s: float):
        self.p = params
        self.dt = dt_s
        self.q = None
        self.w = np.zeros(3)
        self.a = 0.0
        self.wa = 0.0

    def update(self, q_meas: np.ndarray | None, alpha_meas: float | None):
        dt = self.dt
        if self.q is None:
            if q_meas is None:
                return None
            self.q = q_meas.copy()
            self.a = alpha_meas if alpha_meas is not None else 0.0
            return self.state()
        q_pred = Q.normalize(Q.propagate(self.q, self.w, dt))
        a_pred = self.a + self.wa * dt
        if q_meas is not None:
            r = Q.to_rotvec(Q.mul(Q.conj(q_pred), q_meas))
            q_pred = Q.normalize(Q.mul(q_pred, Q.from_rotvec(self.p.alpha * r)))
            self.w = self.w + self.p.beta * r / dt
        if alpha_meas is not None:
            ra = alpha_meas - a_pred
            a_pred += self.p.alpha * ra
            self.wa += self.p.beta * ra / dt
        self.q, self.a = q_pred, a_pred
        return self.state()

    def state(self):
        return self.q.copy(), self.w.copy(), self.a, self.wa


class AlphaBetaVector:
    """The same tracker on a vector of linear quantities (TM poses)."""

    def __init__(self, params: AlphaBetaParams, dt_s: float, n: int):
        self.p, self.dt = params, dt_s
        self.x = None
        self.v = np.zeros(n)

    def update(self, z: np.ndarray):
        if self.x is None:
            self.x = np.array(z, dtype=float)
            return self.x.copy(), self.v.copy()
        pred = self.x + self.v * self.dt
        r = z - pred
        self.x = pred + self.p.alpha * r
        self.v = self.v + self.p.beta * r / self.dt
        return self.x.copy(), self.v.copy()
