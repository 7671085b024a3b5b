"""Guidance core: desired optical axes from the ephemeris and the pointing error (eqs 12-14).

The desired direction of bench b is where the remote spacecraft appears to be: the
direction of the beam that arrives now (emitted one light time ago). The point-ahead
correction of the *emitted* beam is the PAAM's job (issue "Laser links").
"""
from __future__ import annotations

import numpy as np

from gw_dynamics import geometry as G


class Guidance:
    def __init__(self, sc: int, ephemeris):
        self.sc = sc
        self.eph = ephemeris

    def desired_directions(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        r = self.eph.pos(self.sc, t_s)
        v = []
        for b in (1, 2):
            rr = self.eph.pos(G.remote_of(self.sc, b), t_s)
            d = rr - r
            v.append(d / np.linalg.norm(d))
        return v[0], v[1]

    def reference(self, t_s: float) -> tuple[np.ndarray, float]:
        """(q_bi_ref, alpha_mosa2_ref)."""
        v1, v2 = self.desired_directions(t_s)
        return G.desired_attitude(v1, v2)

    @staticmethod
    def pointing_error(q_ref, alpha_ref, q_est, alpha_est) -> tuple[np.ndarray, float]:
        """(attitude error about the body axes, MOSA2 angle error)."""
        return G.attitude_error(q_ref, q_est), float(alpha_est - alpha_ref)
