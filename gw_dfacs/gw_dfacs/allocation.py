"""Thruster allocation (no middleware): the wrench DFACS asks for -> 12 thrust commands
within the thrusters' range and resolution.

The thruster layout (as the on-board database, gw_navigation/config/onboard.yaml, knows it)
is balanced: equal thrust on all thrusters gives zero net force and torque, so every command
is a common bias (mid-range by default) plus the minimum-norm solution B+ w of B f = w. When that would leave the
[min, max] range, the requested wrench is scaled down as a whole (its direction kept) to the
largest feasible fraction and the saturation is reported. Commands are rounded to the
thruster resolution (Table 1: 0.1 uN).

With thrusters isolated by the on-board FDIR (navigation's ``thruster_isolated``), those are
commanded 0 (switched off) and the wrench is solved on the others, less the wrench the
isolated ones are believed to deliver anyway (``thruster_out_n``: a valve stuck open): the
thrusts closest to the bias that give it, f = bias + B_h+ (w - B_iso f_iso - B_h bias); when
that leaves the range (eleven or fewer thrusters have less room to balance), the bounded
least-squares thrusts instead (scipy's lsq_linear: the wrench first, the bias second), which
meet the wrench whenever the range allows it. The reported wrench is what all of them are
believed to deliver (navigation's model propagates with it).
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
        self._reduced = {}          # isolated set -> (healthy mask, B_h, B_h+, B_h+ B_h bias)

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

    def allocate(self, force_b_n, torque_b_nm, isolated=None, out_n=None) -> Allocation:
        """``isolated`` (bool per thruster, or None) and their believed output ``out_n``."""
        if isolated is not None and np.any(isolated):
            return self._allocate_reduced(force_b_n, torque_b_nm, np.asarray(isolated, bool),
                                          np.asarray(out_n, float))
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

    def _allocate_reduced(self, force_b_n, torque_b_nm, iso, out_n) -> Allocation:
        key = tuple(np.nonzero(iso)[0].tolist())
        if key not in self._reduced:
            ok = ~iso
            bh = self.B[:, ok]
            if np.linalg.matrix_rank(bh) < 6:
                raise ConfigError(f'thrusters {[i + 1 for i in key]} isolated: the others cannot '
                                  'produce every force and torque (rank < 6)')
            ph = np.linalg.pinv(bh)
            self._reduced[key] = (ok, bh, ph, ph @ (bh @ np.full(int(ok.sum()), self.bias)))
        ok, bh, ph, c_bias = self._reduced[key]
        w = np.concatenate([force_b_n, torque_b_nm])
        f_iso = np.where(iso, out_n, 0.0)
        w_h = w - self.B @ f_iso                 # what the healthy thrusters must give
        fh = self.bias - c_bias + ph @ w_h       # the thrusts closest to the bias that give it
        scale = 1.0
        if fh.min() < self.f_min or fh.max() > self.f_max:
            # out of range: the bounded least-squares thrusts (the wrench first, then the
            # bias), which give the wrench exactly whenever the range allows it at all
            fh, scale = self._bounded(bh, w_h)
        if self.res > 0:
            fh = np.round(fh / self.res) * self.res
        fh = np.minimum(np.maximum(fh, self.f_min), self.f_max)
        f = np.zeros(self.n)
        f[ok] = fh
        return Allocation(f, self.B @ (f + f_iso), scale)

    def _bounded(self, bh, w_h) -> tuple[np.ndarray, float]:
        """min |B_h f - w_h|^2 + eps^2 |f - bias|^2 over f_min <= f <= f_max (scipy's bounded
        least squares, eps = 1e-4: the wrench first, the bias only among the thrusts that give
        it); scale 1 when the wrench is met (to 1e-10 N, N m, before the rounding to the
        resolution), else the achieved fraction along the request."""
        from scipy.optimize import lsq_linear
        n = bh.shape[1]
        eps = 1e-4
        a = np.vstack([bh, eps * np.eye(n)])
        b = np.concatenate([w_h, eps * np.full(n, self.bias)])
        sol = lsq_linear(a, b, bounds=(self.f_min, self.f_max), method='bvls')
        fh = np.clip(sol.x, self.f_min, self.f_max)
        got = bh @ fh
        if np.all(np.abs(got - w_h) <= 1e-10):
            return fh, 1.0
        nw = float(w_h @ w_h)
        return fh, (min(1.0 - 1e-12, max(0.0, float(got @ w_h) / nw)) if nw > 0 else 0.0)
