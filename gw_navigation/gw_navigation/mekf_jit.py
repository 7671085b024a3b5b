"""Compiled (numba) form of the MEKF's covariance arithmetic: the prediction of eq 38 with the
F and G of eq 29 (:meth:`gw_navigation.mekf.Mekf.matrices` is the Python reference, tests
compare), the innovation gate and the Joseph-form update of eqs 39-41 on any subset of the
measurement rows.

Why compiled: on 32 x 32 matrices the arithmetic itself is a few microseconds; in numpy the
cost is the ~60 array operations per step that build F, G and the update, each with its
Python overhead. Compiled, a step's covariance work is one call. The functions are cached on
disk (``NUMBA_CACHE_DIR``) and compiled by :func:`warmup` (scripts/bootstrap.sh).
"""
from __future__ import annotations

import numpy as np
from numba import njit

N_ERR = 32
N_VEL = 19


@njit(cache=True)
def _skew_add(m, r0, c0, vx, vy, vz, sign):
    """m[r0:r0+3, c0:c0+3] += sign * [v x]."""
    m[r0, c0 + 1] -= sign * vz
    m[r0, c0 + 2] += sign * vy
    m[r0 + 1, c0] += sign * vz
    m[r0 + 1, c0 + 2] -= sign * vx
    m[r0 + 2, c0] -= sign * vy
    m[r0 + 2, c0 + 1] += sign * vx


@njit(cache=True)
def _housing_term(r, w, wd):
    """-R' ([wd x] + [w x]^2) R (3 x 3): the rotating-housing stiffness of a TM position."""
    a = np.zeros((3, 3))
    _skew_add(a, 0, 0, wd[0], wd[1], wd[2], 1.0)
    wx = np.zeros((3, 3))
    _skew_add(wx, 0, 0, w[0], w[1], w[2], 1.0)
    a += wx @ wx
    return -(r.T @ a @ r)


@njit(cache=True)
def jacobians(mi, kx, omega, wd, adot, addot, r1, r2, vel_jac):
    """F (32 x 32) and G (32 x 19) of eq 29 (mekf.Mekf.matrices with the velocity Jacobian
    given): ``mi`` the 16 estimated rows of the inverse inertia (16 x 19), ``kx`` the stiffness
    Jacobian (19 x 12), r1/r2 housing-to-body rotations, vel_jac (16 x 16)."""
    F = np.zeros((N_ERR, N_ERR))
    for i in range(12):
        F[i, 16 + i] = 1.0
    _skew_add(F, 12, 12, omega[0], omega[1], omega[2], -1.0)
    F[12, 28] = 0.5
    F[13, 29] = 0.5
    F[14, 30] = 0.5
    F[15, 31] = 1.0
    F[16:32, 0:12] = mi @ kx
    w2 = np.array([omega[0], omega[1], omega[2] + adot])
    # wd + addot ez + adot (omega x ez), omega x ez = (omega_y, -omega_x, 0)
    w2d = np.array([wd[0] + adot * omega[1], wd[1] - adot * omega[0], wd[2] + addot])
    F[16:19, 0:3] += _housing_term(r1, omega, wd)
    F[22:25, 6:9] += _housing_term(r2, w2, w2d)
    F[16:32, 16:32] = vel_jac
    G = np.zeros((N_ERR, N_VEL))
    G[16:32, :] = mi
    return F, G


@njit(cache=True)
def predict_cov(P, mi, kx, omega, wd, adot, addot, r1, r2, vel_jac, qk, dt, kin_noise):
    """Covariance prediction of eq 38: P = Fs P Fs' + Gs Qk Gs' with Fs = E + F dt,
    Gs = G dt + F G dt^2 / 2, plus the optional kinematic noise on dX1; symmetrised."""
    F, G = jacobians(mi, kx, omega, wd, adot, addot, r1, r2, vel_jac)
    Fs = F * dt
    for i in range(N_ERR):
        Fs[i, i] += 1.0
    Gs = G * dt + (0.5 * dt * dt) * (F @ G)
    Pn = Fs @ P @ Fs.T + Gs @ qk @ Gs.T
    if kin_noise > 0.0:
        v = kin_noise * kin_noise * dt
        for i in range(16):
            Pn[i, i] += v
    return 0.5 * (Pn + Pn.T)


@njit(cache=True)
def gate_d2(P, r_diag, start, e):
    """Normalised innovation e' S^-1 e of the measurement rows start..start+len(e), with
    S = P[rows, rows] + R (H selects the rows: eq 36)."""
    n = e.shape[0]
    S = P[start:start + n, start:start + n].copy()
    for i in range(n):
        S[i, i] += r_diag[start + i]
    return float(e @ np.linalg.solve(S, e))


@njit(cache=True)
def kalman_update(P, idx, z, r_m):
    """Joseph-form update (eqs 39-41) on the measured error-state rows ``idx`` (H = the rows
    of the identity): returns (P+, dx)."""
    m = idx.shape[0]
    S = np.empty((m, m))
    PHt = np.empty((N_ERR, m))
    for j in range(m):
        for i in range(N_ERR):
            PHt[i, j] = P[i, idx[j]]
        for i in range(m):
            S[i, j] = P[idx[i], idx[j]]
        S[j, j] += r_m[j]
    K = np.linalg.solve(S, PHt.T).T                 # P H' S^-1 (eq 39)
    K = np.ascontiguousarray(K)
    dx = K @ z                                      # eq 41
    IKH = np.eye(N_ERR)
    for j in range(m):
        for i in range(N_ERR):
            IKH[i, idx[j]] -= K[i, j]
    KR = K * r_m
    Pn = IKH @ P @ IKH.T + KR @ K.T                 # eq 40
    return 0.5 * (Pn + Pn.T), dx


def warmup() -> None:
    """Compile (or load from the cache) every function on arrays of the run's shapes."""
    P = np.eye(N_ERR) * 1e-12
    mi = np.zeros((16, N_VEL))
    kx = np.zeros((N_VEL, 12))
    w = np.zeros(3)
    r = np.eye(3)
    predict_cov(P, mi, kx, w, w, 0.0, 0.0, r, r, np.zeros((16, 16)), np.eye(N_VEL) * 1e-20,
                0.1, 0.0)
    gate_d2(P, np.ones(16), 0, np.zeros(3))
    kalman_update(P, np.arange(16), np.zeros(16), np.ones(16))
