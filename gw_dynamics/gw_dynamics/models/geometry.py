"""Spacecraft and optical-bench geometry shared by the plant, the sensors and guidance.

Frames (reference paper section 2.1):
- b, the SC body frame: x on the bisector of the two MOSA optical axes (for alpha = 0), z
  normal to the plane of the two optical axes, y completing the right-handed frame.
- T1, T2, the MOSA frames: x along the bench's optical axis (laser emission direction), z
  parallel to z_b. MOSA1 is fixed at +30 deg about z_b; MOSA2 at -30 deg + alpha, alpha being
  the MOSA2 rotation ("breathing") angle, so that the opening angle is 60 deg - alpha. This
  matches eq 12 (z = V_S2 x V_S1 puts V_S2 at -60 deg from V_S1) and eq 14 (the desired
  alpha is pi/3 minus the angle between the two directions).
- Bench 1 of spacecraft i points at spacecraft (i+1) mod 3, bench 2 at (i+2) mod 3:
  A1 -> B, A2 -> C, B1 -> C, B2 -> A, C1 -> A, C2 -> B; link A-B joins A1 and B2, B-C joins
  B1 and C2, C-A joins C1 and A2.
"""
from __future__ import annotations

import math

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.constants import bench_towards, remote_of  # noqa: F401 (the geometry's too)

MOSA1_ANGLE_RAD = math.pi / 6.0
MOSA2_NOMINAL_RAD = -math.pi / 6.0
OPENING_RAD = math.pi / 3.0
SC_NAMES = ('A', 'B', 'C')
LINKS = ((0, 1), (1, 2), (2, 0))          # A-B, B-C, C-A


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def r_b_t(bench: int, alpha_mosa2_rad: float = 0.0) -> np.ndarray:
    """R_bT: maps MOSA-frame coordinates of bench 1 or 2 to body coordinates."""
    if bench == 1:
        return rz(MOSA1_ANGLE_RAD)
    if bench == 2:
        return rz(MOSA2_NOMINAL_RAD + alpha_mosa2_rad)
    raise ValueError(f'bench must be 1 or 2, got {bench}')


def bench_name(sc: int, bench: int) -> str:
    return f'{SC_NAMES[sc]}{bench}'


def link_name(a: int, b: int) -> str:
    return f'{SC_NAMES[a]}-{SC_NAMES[b]}'


def paam_rotation(inplane_rad: float, outplane_rad: float) -> np.ndarray:
    """Rotation of the emitted beam by the point-ahead angle mechanism, in the MOSA frame:
    in-plane about z_T, then out-of-plane about -y_T (positive tilts the beam towards +z)."""
    return rz(inplane_rad) @ ry(-outplane_rad)


def emission_direction_b(bench: int, alpha_mosa2_rad: float, paam_in_rad: float = 0.0,
                         paam_out_rad: float = 0.0) -> np.ndarray:
    """Unit emission direction of a bench in body coordinates:
    R_bT(bench, alpha) paam_rotation(in, out) e_x, written out (tests compare)."""
    if bench == 1:
        base = MOSA1_ANGLE_RAD
    elif bench == 2:
        base = MOSA2_NOMINAL_RAD + float(alpha_mosa2_rad)
    else:
        raise ValueError(f'bench must be 1 or 2, got {bench}')
    co = math.cos(paam_out_rad)
    x, y, z = math.cos(paam_in_rad) * co, math.sin(paam_in_rad) * co, math.sin(paam_out_rad)
    cb, sb = math.cos(base), math.sin(base)
    return np.array([cb * x - sb * y, sb * x + cb * y, z])


def desired_frame(v_s1: np.ndarray, v_s2: np.ndarray) -> np.ndarray:
    """R_ic1 of eq 12: columns e_x = V_S1/|V_S1|, e_z = V_S2 x V_S1 normalised, e_y = e_z x e_x."""
    ex = v_s1 / Q.norm3(v_s1)
    ez = Q.cross3(v_s2, v_s1)
    n = Q.norm3(ez)
    if not n > 0:
        raise ValueError('desired optical axes are parallel')
    ez = ez / n
    ey = Q.cross3(ez, ex)
    return np.column_stack([ex, ey, ez])


def opening_angle(v_s1: np.ndarray, v_s2: np.ndarray) -> float:
    return math.atan2(Q.norm3(Q.cross3(v_s1, v_s2)), float(np.dot(v_s1, v_s2)))


def desired_attitude(v_s1: np.ndarray, v_s2: np.ndarray) -> tuple[np.ndarray, float]:
    """(q_bi_ref, alpha_ref): attitude putting MOSA1's axis on V_S1 with the benches' plane
    normal to V_S2 x V_S1 (eqs 12-13), and the MOSA2 angle putting MOSA2's axis on V_S2
    (eq 14, with atan2 instead of arcsin so that it holds beyond 90 deg)."""
    r_ic1 = desired_frame(v_s1, v_s2)
    r_ib = r_ic1 @ r_b_t(1).T
    return Q.from_dcm(r_ib), OPENING_RAD - opening_angle(v_s1, v_s2)


def attitude_error(q_bi_ref: np.ndarray, q_bi: np.ndarray) -> np.ndarray:
    """Small-angle attitude error of q_bi relative to q_bi_ref, about the body axes
    (theta, phi, psi about x_b, y_b, z_b): the rotation vector of q_ref* (x) q."""
    return Q.to_rotvec(Q.mul(Q.conj(q_bi_ref), q_bi))


def aoa_of_direction(k_from_i: np.ndarray, q_bi: np.ndarray, bench: int,
                     alpha_mosa2_rad: float) -> tuple[float, float, np.ndarray]:
    """Angle of arrival (lambda, eta) of a beam appearing to come from unit direction
    ``k_from_i`` (inertial), in the MOSA frame of ``bench`` (eq 15: the reversed incident
    beam is [1, -lambda, eta] in T_i). Also returns the direction in T_i."""
    v_b = Q.dcm(q_bi).T @ k_from_i
    v_t = r_b_t(bench, alpha_mosa2_rad).T @ v_b
    return float(-v_t[1] / v_t[0]), float(v_t[2] / v_t[0]), v_t
