"""Compiled (numba) form of the plant's equations of motion: the same arithmetic as
the readable reference forms in gw_dynamics/test/plant_reference.py (``rhs_reference``, ``mass_matrix_reference``) and the RK4 step, on flat
arrays, ~50x faster than the Python version (tests compare them to ~1e-15 relative).

Why numba: the plant, the estimator's model (the MEKF propagates with the same equations)
and the link geometry run every 0.1 s step for three spacecraft; in Python their 3-vector
arithmetic alone would cap the whole loop at ~20x real time. Compiled functions are cached
on disk (``NUMBA_CACHE_DIR``, set by scripts/env.sh; warmed by scripts/bootstrap.sh).

The platform inertia may have products of inertia (J_xy, J_xz, J_yz: cp[31:34]); with them
zero the arithmetic is that of a diagonal inertia, bit for bit.

Packed constants ``cp`` (see :func:`pack_constants`) and external inputs ``ext`` (19):
f_b_n (3), t_b_nm (3), f_tm1_n, f_tm2_n (6, housing frames), t_tm1_nm, t_tm2_nm (6),
t_mosa2_nm [N, N m].
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

N_POS, N_VEL = 20, 19


def pack_constants(p, mosa1_rad: float, mosa2_nominal_rad: float) -> np.ndarray:
    """Flat constants of :class:`gw_dynamics.models.plant.core.PlantParams` for the compiled functions."""
    j = np.asarray(p.j_platform_b, dtype=float)
    return np.concatenate([
        [p.m_platform_kg, p.m_mosa2_kg, p.m_tm_kg, p.j_tm_kgm2],
        p.pivot_b_m, p.mosa2_com_t2_m, p.housing1_b_m, p.housing2_t2_m,
        np.diag(j), np.diag(p.j_mosa2_t2), p.stiffness_pos_s2, p.stiffness_ang_s2,
        [math.cos(mosa1_rad), math.sin(mosa1_rad), mosa2_nominal_rad],
        [j[0, 1], j[0, 2], j[1, 2]]]).astype(np.float64)


@njit(cache=True, inline='always')
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True)
def rhs(x1, x2, ext, cp):
    """Generalised forces minus velocity-product terms (the right side of M x2' = f)."""
    f = np.zeros(N_VEL)
    mp, mm, mt, jt = cp[0], cp[1], cp[2], cp[3]
    px, py, pz = cp[4], cp[5], cp[6]
    cx, cy, cz = cp[7], cp[8], cp[9]
    h1x, h1y, h1z = cp[10], cp[11], cp[12]
    h2x, h2y, h2z = cp[13], cp[14], cp[15]
    jpx, jpy, jpz = cp[16], cp[17], cp[18]
    jxy_p, jxz_p, jyz_p = cp[31], cp[32], cp[33]
    ja, jb, jzz = cp[19], cp[20], cp[21]
    c1, s1 = cp[28], cp[29]
    th = cp[30] + x1[19]
    c2, s2 = math.cos(th), math.sin(th)
    r1x, r1y, r1z = x1[0], x1[1], x1[2]
    r2x, r2y, r2z = x1[6], x1[7], x1[8]
    vbx, vby, vbz = x2[12], x2[13], x2[14]
    wx, wy, wz = x2[15], x2[16], x2[17]
    ad = x2[18]
    # geometry (frame b)
    rcx, rcy, rcz = c2 * cx - s2 * cy, s2 * cx + c2 * cy, cz
    smx, smy, smz = px + rcx, py + rcy, pz + rcz
    ex, ey, ez = h2x + r2x, h2y + r2y, h2z + r2z
    e2x, e2y, e2z = c2 * ex - s2 * ey, s2 * ex + c2 * ey, ez
    sax, say, saz = h1x + c1 * r1x - s1 * r1y, h1y + s1 * r1x + c1 * r1y, h1z + r1z
    sbx, sby, sbz = px + e2x, py + e2y, pz + e2z
    wvx, wvy, wvz = _cross(wx, wy, wz, vbx, vby, vbz)
    # platform
    gx, gy, gz = _cross(wx, wy, wz, jpx * wx + jxy_p * wy + jxz_p * wz,
                        jxy_p * wx + jpy * wy + jyz_p * wz, jxz_p * wx + jyz_p * wy + jpz * wz)
    FVBx = ext[0] - mp * wvx
    FVBy = ext[1] - mp * wvy
    FVBz = ext[2] - mp * wvz
    FWBx = ext[3] - gx
    FWBy = ext[4] - gy
    FWBz = ext[5] - gz
    # MOSA2
    sdx, sdy = -ad * rcy, ad * rcx
    ad2 = ad * ad
    tx, ty, tz = _cross(wx, wy, wz, smx, smy, smz)
    wsx, wsy, wsz = _cross(wx, wy, wz, tx, ty, tz)
    wdx, wdy, wdz = _cross(wx, wy, wz, sdx, sdy, 0.0)
    a0x = wvx + wsx + 2 * wdx - ad2 * rcx
    a0y = wvy + wsy + 2 * wdy - ad2 * rcy
    a0z = wvz + wsz + 2 * wdz
    cc, ss, cs = c2 * c2, s2 * s2, c2 * s2
    jxx, jyy, jxy = ja * cc + jb * ss, ja * ss + jb * cc, (ja - jb) * cs
    wmz = wz + ad
    jwx, jwy, jwz = jxx * wx + jxy * wy, jxy * wx + jyy * wy, jzz * wmz
    w0x, w0y = ad * wy, -ad * wx
    j0x, j0y = jxx * w0x + jxy * w0y, jxy * w0x + jyy * w0y
    gx, gy, gz = _cross(wx, wy, wmz, jwx, jwy, jwz)
    tmx, tmy, tmz = -j0x - gx, -j0y - gy, -gz
    fmx, fmy, fmz = -mm * a0x, -mm * a0y, -mm * a0z
    tx, ty, tz = _cross(smx, smy, smz, fmx, fmy, fmz)
    FVBx += fmx
    FVBy += fmy
    FVBz += fmz
    FWBx += tx + tmx
    FWBy += ty + tmy
    FWBz += tz + tmz
    FWA = -rcy * fmx + rcx * fmy + tmz
    # TM1
    v1bx, v1by, v1bz = c1 * x2[0] - s1 * x2[1], s1 * x2[0] + c1 * x2[1], x2[2]
    w1bx, w1by, w1bz = c1 * x2[3] - s1 * x2[4], s1 * x2[3] + c1 * x2[4], x2[5]
    tx, ty, tz = _cross(wx, wy, wz, sax, say, saz)
    wsx, wsy, wsz = _cross(wx, wy, wz, tx, ty, tz)
    wv1x, wv1y, wv1z = _cross(wx, wy, wz, v1bx, v1by, v1bz)
    ftx = -mt * (wvx + wsx + 2 * wv1x)
    fty = -mt * (wvy + wsy + 2 * wv1y)
    ftz = -mt * (wvz + wsz + 2 * wv1z)
    wwx, wwy, wwz = _cross(wx, wy, wz, w1bx, w1by, w1bz)
    ttx, tty, ttz = -jt * wwx, -jt * wwy, -jt * wwz
    f[0] = c1 * ftx + s1 * fty
    f[1] = -s1 * ftx + c1 * fty
    f[2] = ftz
    f[3] = c1 * ttx + s1 * tty
    f[4] = -s1 * ttx + c1 * tty
    f[5] = ttz
    tx, ty, tz = _cross(sax, say, saz, ftx, fty, ftz)
    FVBx += ftx
    FVBy += fty
    FVBz += ftz
    FWBx += tx + ttx
    FWBy += ty + tty
    FWBz += tz + ttz
    # TM2
    v2bx, v2by, v2bz = c2 * x2[6] - s2 * x2[7], s2 * x2[6] + c2 * x2[7], x2[8]
    w2bx, w2by, w2bz = c2 * x2[9] - s2 * x2[10], s2 * x2[9] + c2 * x2[10], x2[11]
    sdx, sdy, sdz = -ad * e2y + v2bx, ad * e2x + v2by, v2bz
    sddx, sddy = -ad2 * e2x - 2 * ad * v2by, -ad2 * e2y + 2 * ad * v2bx
    tx, ty, tz = _cross(wx, wy, wz, sbx, sby, sbz)
    wsx, wsy, wsz = _cross(wx, wy, wz, tx, ty, tz)
    wdx, wdy, wdz = _cross(wx, wy, wz, sdx, sdy, sdz)
    ftx = -mt * (wvx + wsx + 2 * wdx + sddx)
    fty = -mt * (wvy + wsy + 2 * wdy + sddy)
    ftz = -mt * (wvz + wsz + 2 * wdz)
    zwx, zwy = -ad * w2by, ad * w2bx
    wwx, wwy, wwz = _cross(wx, wy, wz, w2bx, w2by, ad + w2bz)
    ttx, tty, ttz = -jt * (zwx + wwx), -jt * (zwy + wwy), -jt * wwz
    f[6] = c2 * ftx + s2 * fty
    f[7] = -s2 * ftx + c2 * fty
    f[8] = ftz
    f[9] = c2 * ttx + s2 * tty
    f[10] = -s2 * ttx + c2 * tty
    f[11] = ttz
    tx, ty, tz = _cross(sbx, sby, sbz, ftx, fty, ftz)
    FVBx += ftx
    FVBy += fty
    FVBz += ftz
    FWBx += tx + ttx
    FWBy += ty + tty
    FWBz += tz + ttz
    FWA += e2x * fty - e2y * ftx + ttz
    # internal forces: actuation, stiffness, MOSA2 drive
    for i in range(3):
        f[i] += ext[6 + i] - mt * cp[22 + i] * x1[i]
        f[3 + i] += ext[12 + i] - jt * cp[25 + i] * x1[3 + i]
        f[6 + i] += ext[9 + i] - mt * cp[22 + i] * x1[6 + i]
        f[9 + i] += ext[15 + i] - jt * cp[25 + i] * x1[9 + i]
    f[12] = FVBx
    f[13] = FVBy
    f[14] = FVBz
    f[15] = FWBx
    f[16] = FWBy
    f[17] = FWBz
    f[18] = FWA + ext[18]
    return f


@njit(cache=True)
def _skew_into(m, r0, c0, vx, vy, vz, sign):
    m[r0, c0 + 1] += -sign * vz
    m[r0, c0 + 2] += sign * vy
    m[r0 + 1, c0] += sign * vz
    m[r0 + 1, c0 + 2] += -sign * vx
    m[r0 + 2, c0] += -sign * vy
    m[r0 + 2, c0 + 1] += sign * vx


@njit(cache=True)
def mass_matrix(x1, cp):
    """M(x1) = sum_k m_k Pv_k' Pv_k + Pw_k' J_k Pw_k (platform, MOSA2, TM1, TM2)."""
    mp, mm, mt, jt = cp[0], cp[1], cp[2], cp[3]
    c1, s1 = cp[28], cp[29]
    th = cp[30] + x1[19]
    c2, s2 = math.cos(th), math.sin(th)
    pv = np.zeros((12, N_VEL))
    pw = np.zeros((12, N_VEL))
    for row in (0, 3, 6, 9):
        for i in range(3):
            pv[row + i, 12 + i] = 1.0
            pw[row + i, 15 + i] = 1.0
    r1m = np.array([[c1, -s1, 0.0], [s1, c1, 0.0], [0.0, 0.0, 1.0]])
    r2m = np.array([[c2, -s2, 0.0], [s2, c2, 0.0], [0.0, 0.0, 1.0]])
    rc = r2m @ cp[7:10]
    sm = cp[4:7] + rc
    s1v = cp[10:13] + r1m @ x1[0:3]
    e2 = r2m @ (cp[13:16] + x1[6:9])
    s2v = cp[4:7] + e2
    # -[s x] blocks on omega, (z x .) on alpha_dot
    _skew_into(pv, 3, 15, sm[0], sm[1], sm[2], -1.0)
    pv[3, 18], pv[4, 18] = -rc[1], rc[0]
    _skew_into(pv, 6, 15, s1v[0], s1v[1], s1v[2], -1.0)
    pv[6:9, 0:3] = r1m
    pw[6:9, 3:6] = r1m
    _skew_into(pv, 9, 15, s2v[0], s2v[1], s2v[2], -1.0)
    pv[9, 18], pv[10, 18] = -e2[1], e2[0]
    pv[9:12, 6:9] = r2m
    pw[9:12, 9:12] = r2m
    pw[5, 18] = 1.0
    pw[11, 18] = 1.0
    jb = np.zeros((12, 12))
    jb[0, 0], jb[1, 1], jb[2, 2] = cp[16], cp[17], cp[18]
    jb[0, 1] = jb[1, 0] = cp[31]
    jb[0, 2] = jb[2, 0] = cp[32]
    jb[1, 2] = jb[2, 1] = cp[33]
    jm = np.diag(cp[19:22])
    jb[3:6, 3:6] = r2m @ jm @ r2m.T
    for i in range(6, 12):
        jb[i, i] = jt
    w = np.empty(12)
    w[0:3] = mp
    w[3:6] = mm
    w[6:12] = mt
    wpv = pv * w.reshape(12, 1)
    return pv.T @ wpv + pw.T @ (jb @ pw)


@njit(cache=True)
def inverse(m):
    """M^-1 with diagonal equilibration: M spans 1e-4 (TM inertia) to 1e3 (platform mass),
    cond ~1e6; scaling to a unit diagonal keeps the inverse accurate to ~1e-15."""
    n = m.shape[0]
    d = np.empty(n)
    for i in range(n):
        d[i] = 1.0 / math.sqrt(m[i, i])
    ms = m * d.reshape(n, 1) * d.reshape(1, n)
    return np.linalg.inv(ms) * d.reshape(n, 1) * d.reshape(1, n)


@njit(cache=True)
def deriv(x1, x2, minv, ext, cp):
    acc = minv @ rhs(x1, x2, ext, cp)
    d1 = np.empty(N_POS)
    d1[0:12] = x2[0:12]
    qw, qx, qy, qz = x1[15], x1[16], x1[17], x1[18]
    vx, vy, vz = x2[12], x2[13], x2[14]
    # delta' = R(q) V_b
    d1[12] = (1 - 2 * (qy * qy + qz * qz)) * vx + 2 * (qx * qy - qw * qz) * vy + 2 * (qx * qz + qw * qy) * vz
    d1[13] = 2 * (qx * qy + qw * qz) * vx + (1 - 2 * (qx * qx + qz * qz)) * vy + 2 * (qy * qz - qw * qx) * vz
    d1[14] = 2 * (qx * qz - qw * qy) * vx + 2 * (qy * qz + qw * qx) * vy + (1 - 2 * (qx * qx + qy * qy)) * vz
    wx, wy, wz = x2[15], x2[16], x2[17]
    d1[15] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    d1[16] = 0.5 * (qw * wx + qy * wz - qz * wy)
    d1[17] = 0.5 * (qw * wy - qx * wz + qz * wx)
    d1[18] = 0.5 * (qw * wz + qx * wy - qy * wx)
    d1[19] = x2[18]
    return d1, acc


@njit(cache=True)
def rk4(x1, x2, ext, cp, dt, minv, per_stage):
    """One RK4 step; M^-1 held (``per_stage`` False) or evaluated at every stage."""
    m = minv
    if per_stage:
        m = inverse(mass_matrix(x1, cp))
    k1a, k1b = deriv(x1, x2, m, ext, cp)
    y1 = x1 + 0.5 * dt * k1a
    y2 = x2 + 0.5 * dt * k1b
    if per_stage:
        m = inverse(mass_matrix(y1, cp))
    k2a, k2b = deriv(y1, y2, m, ext, cp)
    y1 = x1 + 0.5 * dt * k2a
    y2 = x2 + 0.5 * dt * k2b
    if per_stage:
        m = inverse(mass_matrix(y1, cp))
    k3a, k3b = deriv(y1, y2, m, ext, cp)
    y1 = x1 + dt * k3a
    y2 = x2 + dt * k3b
    if per_stage:
        m = inverse(mass_matrix(y1, cp))
    k4a, k4b = deriv(y1, y2, m, ext, cp)
    s = dt / 6.0
    n1 = x1 + s * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
    n2 = x2 + s * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
    q = n1[15:19]
    nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    n1[15:19] = q / nq
    return n1, n2


def warm(cp) -> None:
    """Call every compiled plant function once on scratch arrays (the constants ``cp`` of
    :func:`pack_constants`): compiles them, or loads them from the cache."""
    x1 = np.zeros(20)
    x1[15] = 1.0
    x2 = np.zeros(19)
    ext = np.zeros(19)
    m = inverse(mass_matrix(x1, cp))
    rhs(x1, x2, ext, cp)
    deriv(x1, x2, m, ext, cp)
    rk4(x1, x2, ext, cp, 0.1, m, False)
    rk4(x1, x2, ext, cp, 0.1, m, True)
