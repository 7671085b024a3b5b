"""Thruster allocation (no middleware): the wrench DFACS asks for -> 12 thrust commands
within the thrusters' range and resolution.

The thruster layout (as the on-board database, gw_navigation/config/onboard.yaml, knows it)
is balanced: equal thrust on all thrusters gives zero net force and torque, so every command
is a common bias (mid-range by default) plus the minimum-norm solution B+ w of B f = w. When that would leave the
[min, max] range, the requested wrench is scaled down as a whole (its direction kept) to the
largest feasible fraction and the saturation is reported. Commands are rounded to the
thruster resolution (Table 1: 0.1 uN).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gw_dynamics.framework.params import ConfigError, get_float, get_vector


@dataclass
class Allocation:
    thrust_n: np.ndarray        # per thruster, within range, quantised
    wrench: np.ndarray          # the [force; torque] those thrusts produce (frame b)
    scale: float                # 1 if the request was met, < 1 if it was scaled down


class ThrusterAllocator:
    def __init__(self, positions_b_m: np.ndarray, directions_b: np.ndarray, f_min_n: float,
                 f_max_n: float, resolution_n: float, bias_n: float):
        d = directions_b / np.linalg.norm(directions_b, axis=1)[:, None]
        self.B = np.vstack([d.T, np.cross(positions_b_m, d).T])
        if np.linalg.matrix_rank(self.B) < 6:
            raise ConfigError('thruster layout cannot produce every force and torque (rank < 6)')
        ones = np.ones(len(d))
        if np.linalg.norm(self.B @ ones) > 1e-3:
            raise ConfigError('thruster layout is not balanced: equal thrusts give a net wrench '
                              f'{(self.B @ ones).round(4).tolist()}')
        if not f_min_n <= bias_n <= f_max_n:
            raise ConfigError(f'thruster bias {bias_n} N outside [{f_min_n}, {f_max_n}] N')
        self.pinv = np.linalg.pinv(self.B)
        self.f_min, self.f_max, self.res, self.bias = f_min_n, f_max_n, resolution_n, bias_n
        self.n = len(d)

    @classmethod
    def from_params(cls, p) -> 'ThrusterAllocator':
        """From the on-board database (``onboard.spacecraft.thrusters``): the layout DFACS
        believes in, not the thrusters' true directions and gains."""
        pos = np.array(get_vector(p, 'onboard.spacecraft.thrusters.positions_b_m')).reshape(-1, 3)
        dirs = np.array(get_vector(p, 'onboard.spacecraft.thrusters.directions_b')).reshape(-1, 3)
        if pos.shape != dirs.shape:
            raise ConfigError('thruster positions and directions differ in number')
        return cls(pos, dirs, get_float(p, 'onboard.spacecraft.thrusters.min_n', min=0.0),
                   get_float(p, 'onboard.spacecraft.thrusters.max_n', positive=True),
                   get_float(p, 'onboard.spacecraft.thrusters.resolution_n', min=0.0),
                   get_float(p, 'dfacs.thrusters.bias_n', positive=True))

    def allocate(self, force_b_n, torque_b_nm) -> Allocation:
        w = np.concatenate([force_b_n, torque_b_nm])
        delta = self.pinv @ w
        scale = 1.0
        # the largest fraction of delta within range: min over thrusters of (limit - bias) /
        # delta_i, i.e. (f_max - bias) / max(delta) and (f_min - bias) / min(delta) (division
        # is monotonic, so this is the same number as the minimum of the quotients)
        d_hi, d_lo = float(delta.max()), float(delta.min())
        lim = np.inf
        if d_hi > 0:
            lim = (self.f_max - self.bias) / d_hi
        if d_lo < 0:
            lim = min(lim, (self.f_min - self.bias) / d_lo)
        if lim < 1.0:
            scale = lim
        f = self.bias + scale * delta
        if self.res > 0:
            f = np.round(f / self.res) * self.res
        f = np.minimum(np.maximum(f, self.f_min), self.f_max)
        return Allocation(f, self.B @ f, scale)
