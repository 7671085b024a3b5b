"""Guidance core (no middleware): desired pointing, point-ahead angles, pointing errors.

- Desired optical axes (eqs 12-14): the direction each bench's incident beam comes from, in
  the spacecraft's rest frame (light time and aberration included, ``paa.beam_directions``),
  from the ephemeris ("ground navigation"). The desired attitude puts MOSA1's axis on bench
  1's beam and the bench plane normal along V_S2 x V_S1; the desired MOSA2 angle puts its
  axis on bench 2's beam (eq 14).
- Point-ahead angles (eqs 9-11) of both benches and the PAAM command that compensates them
  (the in-plane / out-of-plane PAA themselves, ``paa.paam_angles``).
- These move slowly (~2e-7 rad/s): they are evaluated on a fixed grid of anchor times
  (``navigation.guidance.anchor_s``) and interpolated in between (slerp / linear), which is
  exact to ~1e-12 rad (measured ~5e-13) and makes them cheap per step; the grid is the same in every process
  layout.
- Pointing error from the attitude (eqs 12-14): rotation vector of q_ref* (x) q_est and
  alpha_est - alpha_ref. From angles of arrival on both benches (eqs 15-18): the same
  construction with the measured incident directions in the body frame (exact; eq 18 is its
  small-angle linearisation). With one bench only (the paper's note): that bench's measured
  direction, taken to inertial with the attitude estimate, replaces its ephemeris direction.
- Reference shaping (acquisition): a bench's desired offset from its ephemeris direction
  jumps when a stage changes (the spiral starts, the CCD sees the beam...). ``OffsetShaper``
  turns those jumps into smooth trajectories (critically damped second order, exact
  discretisation), and ``reference_derivatives`` gives the rate and acceleration of the
  resulting desired attitude and MOSA2 angle, which DFACS applies as feedforward: the SC and
  MOSA2 loops then follow the same trajectory together, so a bench that already holds its
  link keeps pointing while the other one moves.
"""
from __future__ import annotations

import math

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.models import geometry as G

from gw_navigation import paa as PAA


def rotation_between(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Rotation vector (body axes of q0) of the shortest rotation from q0 to q1."""
    d = Q.mul(Q.conj(q0), q1)
    return Q.to_rotvec(d if d[0] >= 0 else -d)


def slerp_rotvec(q0: np.ndarray, rv: np.ndarray, f: float) -> np.ndarray:
    """q0 turned by the fraction f of the rotation vector rv (body axes)."""
    return Q.normalize(Q.mul(q0, Q.from_rotvec(f * rv)))


def slerp(q0: np.ndarray, q1: np.ndarray, f: float) -> np.ndarray:
    return slerp_rotvec(q0, rotation_between(q0, q1), f)


class Guidance:
    def __init__(self, sc: int, ephemeris, anchor_s: float = 10.0):
        self.sc = sc
        self.eph = ephemeris
        self.anchor = float(anchor_s)
        self._cache: dict[int, dict] = {}
        self._segment = None

    # ------------------------------------------------------------------ anchors
    def _at(self, t_s: float) -> dict:
        """Everything guidance knows at exactly ``t_s``."""
        d1 = PAA.beam_directions(self.eph, self.sc, 1, t_s)
        d2 = PAA.beam_directions(self.eph, self.sc, 2, t_s)
        v1, v2 = np.asarray(d1['n_lr']), np.asarray(d2['n_lr'])
        q_ref, a_ref = G.desired_attitude(v1, v2)
        e_z = PAA.plane_normal(v1, v2)
        paa = []
        for d in (d1, d2):
            total, ip, op = PAA.decompose(np.asarray(d['n_lr']), np.asarray(d['n_ls']), e_z)
            paa.append((float(total), float(ip), float(op)))
        return {'q': q_ref, 'alpha': a_ref, 'v': (v1, v2), 'paa': paa,
                'light_time_s': (float(d1['light_time_lr_s']), float(d2['light_time_lr_s']))}

    def _anchor(self, i: int) -> dict:
        a = self._cache.get(i)
        if a is None:
            if len(self._cache) > 8:
                for key in sorted(self._cache)[:-4]:
                    del self._cache[key]
            a = self._cache[i] = self._at(i * self.anchor)
        return a

    def reference(self, t_s: float) -> dict:
        """Desired attitude, its rate, MOSA2 angle, desired directions and PAA at ``t_s``."""
        i = int(math.floor(t_s / self.anchor))
        f = t_s / self.anchor - i
        seg = self._segment
        if seg is None or seg[0] != i:
            # the rotation from one anchor to the next (what slerp interpolates), once per
            # anchor interval
            a, b = self._anchor(i), self._anchor(i + 1)
            rv = rotation_between(a['q'], b['q'])
            seg = self._segment = (i, a, b, rv, rv / self.anchor)
        _, a, b, rv, w = seg
        q = slerp_rotvec(a['q'], rv, f)                           # slerp(a.q, b.q, f)
        w = w.copy()
        lerp = lambda x, y: (1.0 - f) * x + f * y      # noqa: E731
        v = tuple(lerp(a['v'][k], b['v'][k]) for k in range(2))
        v = tuple(x / Q.norm3(x) for x in v)
        paa = [tuple(lerp(a['paa'][k][j], b['paa'][k][j]) for j in range(3)) for k in range(2)]
        return {'q': q, 'omega_b': w, 'alpha': lerp(a['alpha'], b['alpha']), 'v': v, 'paa': paa,
                'paam': np.array([paa[0][1], paa[0][2], paa[1][1], paa[1][2]])}

    # ------------------------------------------------------------------ errors
    @staticmethod
    def error_from_attitude(ref: dict, q_est, alpha_est) -> tuple[np.ndarray, float]:
        """Attitude error about the body axes and MOSA2 angle error (eqs 12-14)."""
        return G.attitude_error(ref['q'], q_est), float(alpha_est - ref['alpha'])

    @staticmethod
    def error_from_aoa(lam, eta, alpha_meas) -> tuple[np.ndarray, float]:
        """Pointing error from the angles of arrival of both benches (eqs 15-18, exact): the
        desired attitude built from the measured incident directions in the body frame."""
        l1 = G.r_b_t(1) @ np.array([1.0, -lam[0], eta[0]])
        l2 = G.r_b_t(2, alpha_meas) @ np.array([1.0, -lam[1], eta[1]])
        q_des, a_des = G.desired_attitude(l1 / Q.norm3(l1), l2 / Q.norm3(l2))
        # the current body relative to the desired one
        return Q.to_rotvec(Q.conj(q_des)), float(alpha_meas - a_des)

    @staticmethod
    def error_one_bench(ref: dict, bench: int, lam, eta, q_est, alpha_est) -> tuple[np.ndarray, float]:
        """One bench sees its beam: its measured direction (to inertial with the estimate)
        replaces its ephemeris direction in eqs 12-14."""
        r_t = G.r_b_t(bench, alpha_est if bench == 2 else 0.0)
        l_b = r_t @ np.array([1.0, -lam, eta])
        l_i = Q.dcm(q_est) @ (l_b / Q.norm3(l_b))
        v = list(ref['v'])
        v[bench - 1] = l_i
        q_ref, a_ref = G.desired_attitude(v[0], v[1])
        return G.attitude_error(q_ref, q_est), float(alpha_est - a_ref)


def eq18(lam1, eta1, lam2, eta2) -> np.ndarray:
    """The paper's small-angle eq 18 (for comparison in tests): [theta, phi, psi, d_alpha]."""
    m = np.array([[0, 1, 0, -1], [0, -1 / math.sqrt(3), 0, -1 / math.sqrt(3)], [-1, 0, 0, 0],
                  [1, 0, -1, 0]], dtype=float)
    return m @ np.array([lam1, eta1, lam2, eta2])


class OffsetShaper:
    """Critically damped second-order prefilter of a 2-vector (a bench's in-plane and
    out-of-plane offset): x'' = w^2 (target - x) - 2 w x', discretised exactly for a target
    held over the step. Starts at rest on the first target."""

    def __init__(self, omega_radps: float, dt_s: float):
        if not (omega_radps > 0 and dt_s > 0):
            raise ValueError('OffsetShaper needs omega_radps > 0 and dt_s > 0')
        w = float(omega_radps)
        # the exact discretisation (the matrix exponential of [[0, 1, 0], [-w^2, -2w, w^2],
        # [0, 0, 0]] dt) in closed form: the critically damped response over the step
        h = float(dt_s)
        e = math.exp(-w * h)
        self.ad = e * np.array([[1.0 + w * h, h], [-w * w * h, 1.0 - w * h]])
        self.bd = np.array([1.0 - e * (1.0 + w * h), w * w * h * e])
        self.w = w
        self.x = None
        self.v = np.zeros(2)
        self.target = np.zeros(2)

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(offset, rate, acceleration) now, for the current target."""
        a = self.w * self.w * (self.target - self.x) - 2.0 * self.w * self.v
        return self.x.copy(), self.v.copy(), a

    def set_target(self, target) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Set the target for the coming step; returns ``state()``."""
        self.target = np.asarray(target, dtype=float).copy()
        if self.x is None:
            self.x = self.target.copy()
        return self.state()

    def shift(self, dx, dv) -> None:
        """Move the state by (dx, dv) (a motion handed over from outside the shaper, e.g.
        the end of a spiral scan, continues from where it was)."""
        self.x = self.x + np.asarray(dx, dtype=float)
        self.v = self.v + np.asarray(dv, dtype=float)

    def advance(self) -> None:
        """Move to the next step (the target held)."""
        xv = self.ad @ np.stack([self.x, self.v]) + np.outer(self.bd, self.target)
        self.x, self.v = xv[0], xv[1]


def reference_derivatives(q_m, q_0, q_p, a_m: float, a_0: float, a_p: float, h: float):
    """Rate and acceleration of a desired attitude and MOSA2 angle from three samples at
    t - h, t, t + h (central differences; rates in the frame of the desired attitude at t):
    (omega_b [rad/s], domega_b [rad/s^2], alpha_dot [rad/s], alpha_ddot [rad/s^2])."""
    r_p = Q.to_rotvec(Q.mul(Q.conj(q_0), q_p))
    r_m = Q.to_rotvec(Q.mul(Q.conj(q_m), q_0))
    return ((r_p + r_m) / (2.0 * h), (r_p - r_m) / (h * h),
            (a_p - a_m) / (2.0 * h), (a_p - 2.0 * a_0 + a_m) / (h * h))
