"""Compiled (numba) steps of the star-tracker-only filter (gw_navigation.estimators.StKf):
a multiplicative Kalman filter on attitude, body rate and the unknown torque (9 error
states: dq_v, d_omega, d_t). The test compares them with the textbook formulas written out in
numpy (gw_navigation/test/test_estimators.py).

Why compiled: the filter runs beside the loop as a baseline (Monte Carlo, reports) for every
spacecraft and step; in numpy its 9 x 9 arithmetic is ~20 small array operations a step,
~1 ms of interpreter overhead on this project's machines, compiled ~20 us.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _qmul(p, q):
    return np.array([p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3],
                     p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2],
                     p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1],
                     p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]])


@njit(cache=True)
def _rotvec_quat(x, y, z):
    """Quaternion of the rotation vector (x, y, z) (the series below 1e-8 rad, as
    gw_dynamics.framework.quaternion.from_rotvec)."""
    a = math.sqrt(x * x + y * y + z * z)
    if a < 1e-8:
        s = 0.5 - a * a / 48.0
        q = np.array([1.0 - a * a / 8.0, s * x, s * y, s * z])
        return q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    s = math.sin(0.5 * a) / a
    return np.array([math.cos(0.5 * a), s * x, s * y, s * z])


@njit(cache=True)
def _unit(q):
    return q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


@njit(cache=True)
def predict(q, w, td, P, jinv, j, torque, s_acc_k, q_direct, dt):
    """One step of the rigid body (J w' = torque + td - w x J w, the attitude turned by the
    mean rate) and of the covariance P = Fs P Fs' + Gs S Gs' + Q_direct with Fs = E + F dt,
    Gs = G dt + F G dt^2 / 2, F = [[-[w x], E/2, 0], [0, 0, J^-1], [0, 0, 0]], G = [0; E; 0]
    (F at the rate after the step). Returns (q, w, P)."""
    jw = j @ w
    cx = np.array([w[1] * jw[2] - w[2] * jw[1], w[2] * jw[0] - w[0] * jw[2],
                   w[0] * jw[1] - w[1] * jw[0]])
    wdot = jinv @ (torque + td - cx)
    w1 = w + wdot * dt
    m = 0.5 * (w + w1) * dt
    q1 = _unit(_qmul(q, _rotvec_quat(m[0], m[1], m[2])))
    F = np.zeros((9, 9))
    F[0, 1], F[0, 2] = w1[2], -w1[1]
    F[1, 0], F[1, 2] = -w1[2], w1[0]
    F[2, 0], F[2, 1] = w1[1], -w1[0]
    for i in range(3):
        F[i, 3 + i] = 0.5
    F[3:6, 6:9] = jinv
    G = np.zeros((9, 3))
    for i in range(3):
        G[3 + i, i] = 1.0
    Fs = F * dt
    for i in range(9):
        Fs[i, i] += 1.0
    Gs = G * dt + (0.5 * dt * dt) * (F @ G)
    Pn = Fs @ P @ Fs.T + Gs @ s_acc_k @ Gs.T + q_direct
    return q1, w1, Pn


@njit(cache=True)
def gate(P, e, sig_q2):
    """e' S^-1 e of the attitude innovation e (3), S = P_att + sig_q2 E."""
    S = P[0:3, 0:3].copy()
    for i in range(3):
        S[i, i] += sig_q2
    return float(e @ np.linalg.solve(S, e))


@njit(cache=True)
def update(q, w, td, P, e, sig_q2):
    """Joseph-form update on the attitude innovation e = vec(q^-1 (x) q_m) (H = [E 0 0]);
    multiplicative attitude reset, additive rate and torque. Returns (q, w, td, P)."""
    S = P[0:3, 0:3].copy()
    for i in range(3):
        S[i, i] += sig_q2
    K = np.ascontiguousarray(np.linalg.solve(S, np.ascontiguousarray(P[:, 0:3].T)).T)
    dx = K @ e
    IKH = np.eye(9)
    IKH[:, 0:3] -= K
    Pn = IKH @ P @ IKH.T + (K @ K.T) * sig_q2
    Pn = 0.5 * (Pn + Pn.T)
    q1 = _unit(_qmul(q, np.array([1.0, dx[0], dx[1], dx[2]])))
    return q1, w + dx[3:6], td + dx[6:9], Pn


def warmup() -> None:
    """Compile (or load from the cache) every function on arrays of the run's shapes."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    z3, P = np.zeros(3), np.eye(9) * 1e-12
    jinv = np.eye(3) / 450.0
    q1, w1, P1 = predict(q, z3, z3, P, jinv, np.eye(3) * 450.0, z3, np.eye(3) * 1e-20,
                         np.eye(9) * 0.0, 0.1)
    gate(P1, z3, 1e-12)
    update(q1, w1, z3, P1, z3, 1e-12)
