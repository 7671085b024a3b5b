"""Compiled (numba) scalar queries of the interpolated ephemeris: one spacecraft's position and
velocity at one time, and the light-time Newton iteration of :mod:`gw_dynamics.models.orbits.core`.

Why compiled: a query is six multiply-adds per coordinate on one quintic Hermite segment, but
through numpy it costs a few microseconds of array creation, and the link delay evaluates
tens of them per step (the light time of every arriving beam iterates 2-4 times). The
vectorised queries of :class:`gw_dynamics.models.orbits.core.Ephemeris` stay in numpy; tests compare the
two. Range checks are the caller's: these functions return a status instead of raising.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

OK = 0
OUT_OF_RANGE = 1
NO_CONVERGENCE = 2


@njit(cache=True)
def _segment(coef, g0_s, h_s, kmax, t_s):
    x = (t_s - g0_s) / h_s
    k = int(x)
    if k > kmax:
        k = kmax
    return coef[k], x - k


@njit(cache=True)
def pos(coef, g0_s, h_s, kmax, t_s):
    """Position (3,) at ``t_s`` from one spacecraft's coefficients ``coef`` (n-1, 6, 3)."""
    c, s = _segment(coef, g0_s, h_s, kmax, t_s)
    s2 = s * s
    b1, b2, b3, b4, b5 = s, s2, s2 * s, s2 * s2, s2 * s2 * s
    r = np.empty(3)
    for j in range(3):
        r[j] = c[0, j] + b1 * c[1, j] + b2 * c[2, j] + b3 * c[3, j] + b4 * c[4, j] + b5 * c[5, j]
    return r


@njit(cache=True)
def state(coef, g0_s, h_s, kmax, t_s):
    """(position (3,), velocity (3,)) at ``t_s``."""
    c, s = _segment(coef, g0_s, h_s, kmax, t_s)
    s2 = s * s
    b1, b2, b3, b4, b5 = s, s2, s2 * s, s2 * s2, s2 * s2 * s
    d2, d3, d4, d5 = 2.0 * s, 3.0 * s2, 4.0 * s2 * s, 5.0 * s2 * s2
    r = np.empty(3)
    v = np.empty(3)
    for j in range(3):
        r[j] = c[0, j] + b1 * c[1, j] + b2 * c[2, j] + b3 * c[3, j] + b4 * c[4, j] + b5 * c[5, j]
        v[j] = (c[1, j] + d2 * c[2, j] + d3 * c[3, j] + d4 * c[4, j] + d5 * c[5, j]) / h_s
    return r, v


@njit(cache=True)
def light_time(coef, g0_s, h_s, kmax, t0_s, t1_s, fixed_m, t_fixed_s, sign, c_mps, tol_s,
               max_iter):
    """Root dt of ``|r(t_fixed + sign dt) - fixed| = c dt`` for the moving spacecraft whose
    coefficients are ``coef``: ``(dt_s, status, t_bad_s)``; status OUT_OF_RANGE with the
    queried time outside ``[t0_s, t1_s]``, NO_CONVERGENCE after ``max_iter`` steps."""
    if not (t0_s <= t_fixed_s <= t1_s):
        return np.nan, OUT_OF_RANGE, t_fixed_s
    r = pos(coef, g0_s, h_s, kmax, t_fixed_s)
    dt = math.sqrt((r[0] - fixed_m[0]) ** 2 + (r[1] - fixed_m[1]) ** 2
                   + (r[2] - fixed_m[2]) ** 2) / c_mps
    for _ in range(max_iter):
        t = t_fixed_s + sign * dt
        if not (t0_s <= t <= t1_s):
            return np.nan, OUT_OF_RANGE, t
        r, v = state(coef, g0_s, h_s, kmax, t)
        d0, d1, d2 = r[0] - fixed_m[0], r[1] - fixed_m[1], r[2] - fixed_m[2]
        dn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        step = (dn - c_mps * dt) / (sign * (d0 * v[0] + d1 * v[1] + d2 * v[2]) / dn - c_mps)
        dt -= step
        if abs(step) < tol_s:
            return dt, OK, 0.0
    return dt, NO_CONVERGENCE, 0.0


def warmup() -> None:
    coef = np.zeros((2, 6, 3))
    coef[:, 0, 0] = 1.0e9
    pos(coef, 0.0, 1.0, 0, 0.5)
    state(coef, 0.0, 1.0, 0, 0.5)
    light_time(coef, 0.0, 1.0, 0, 0.0, 2.0, np.zeros(3), 1.0, -1.0, 3.0e8, 1e-12, 20)
