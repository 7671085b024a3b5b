"""The plant's equations in readable Python: the reference forms the compiled kernels
(gw_dynamics/models/plant/jit.py) are tested against. Only tests use them; ``pl`` is a
:class:`gw_dynamics.models.plant.core.Plant` whose constants they read."""
import math

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.models import geometry as G
from gw_dynamics.models.plant.core import (ALPHA, EZ, N_VEL, PHI1, PHI2, R1, R2, V1, V2, VB, W1, W2,
                                           WA, WB)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def mass_matrix_reference(pl, x1) -> np.ndarray:
    """M(x1) = sum_k m_k Pv_k' Pv_k + Pw_k' J_k Pw_k over platform, MOSA2, TM1, TM2, with
    the partial velocities stacked as (12 x 19) matrices."""
    p = pl.p
    r2m, s_m, e2, s1, s2 = pl._bodies(x1, None)
    pv = pl._pv_template.copy()
    pw = pl._pw_template.copy()
    # rows 0-2 platform, 3-5 MOSA2, 6-8 TM1, 9-11 TM2 (frame b)
    pv[3:6, WB] = -Q.skew(s_m)
    pv[3:6, WA] = Q.cross3(EZ, r2m @ p.mosa2_com_t2_m)
    pv[6:9, WB] = -Q.skew(s1)
    pv[9:12, V2] = r2m
    pv[9:12, WB] = -Q.skew(s2)
    pv[9:12, WA] = Q.cross3(EZ, e2)
    pw[9:12, W2] = r2m
    jblk = pl._j_template.copy()
    jblk[3:6, 3:6] = r2m @ p.j_mosa2_t2 @ r2m.T
    return pv.T @ (pl._mass_weights[:, None] * pv) + pw.T @ jblk @ pw

def rhs_reference(pl, x1, x2, ext):
    """Generalised forces minus velocity-product terms (right side of M x2' = ...),
    written for reading; :func:`rhs` is the same in scalar arithmetic (tests compare)."""
    p = pl.p
    r2m, s_m, e2, s1, s2 = pl._bodies(x1, x2)
    w = x2[WB]
    vb = x2[VB]
    ad = x2[WA]
    f = np.zeros(N_VEL)
    w_x_vb = Q.cross3(w, vb)
    # -- platform
    jp = p.j_platform_b
    f[VB] += ext['f_b'] - p.m_platform_kg * w_x_vb
    f[WB] += ext['t_b'] - Q.cross3(w, jp @ w)
    # -- MOSA2
    rc = r2m @ p.mosa2_com_t2_m
    sd = ad * Q.cross3(EZ, rc)                                  # d/dt|b s_m
    sdd0 = ad * ad * Q.cross3(EZ, Q.cross3(EZ, rc))
    a0 = w_x_vb + Q.cross3(w, Q.cross3(w, s_m)) + 2.0 * Q.cross3(w, sd) + sdd0
    jm = r2m @ p.j_mosa2_t2 @ r2m.T
    wm = w + ad * EZ
    w0 = ad * Q.cross3(w, EZ)
    tm = -(jm @ w0) - Q.cross3(wm, jm @ wm)
    fm = -p.m_mosa2_kg * a0
    apply(f, fm, tm, s_m, Q.cross3(EZ, rc))
    # -- TM1
    v1 = x2[V1]
    a0 = w_x_vb + Q.cross3(w, Q.cross3(w, s1)) + 2.0 * Q.cross3(w, pl._r_t1 @ v1)
    w1 = x2[W1]
    w0 = Q.cross3(w, pl._r_t1 @ w1)
    ft = -pl._m_tm * a0
    tt = -pl._j_tm * w0
    f[V1] += pl._r_t1.T @ ft
    f[W1] += pl._r_t1.T @ tt
    f[VB] += ft
    f[WB] += Q.cross3(s1, ft) + tt
    # -- TM2
    v2 = x2[V2]
    w2 = x2[W2]
    sd = ad * Q.cross3(EZ, e2) + r2m @ v2
    sdd0 = ad * ad * Q.cross3(EZ, Q.cross3(EZ, e2)) + 2.0 * ad * Q.cross3(EZ, r2m @ v2)
    a0 = w_x_vb + Q.cross3(w, Q.cross3(w, s2)) + 2.0 * Q.cross3(w, sd) + sdd0
    w0 = ad * Q.cross3(EZ, r2m @ w2) + Q.cross3(w, ad * EZ + r2m @ w2)
    ft = -pl._m_tm * a0
    tt = -pl._j_tm * w0
    f[V2] += r2m.T @ ft
    f[W2] += r2m.T @ tt
    f[VB] += ft
    f[WB] += Q.cross3(s2, ft) + tt
    f[WA] += float(EZ @ Q.cross3(e2, ft) + EZ @ tt)
    # -- internal: TM-housing forces (actuation + stiffness) and the MOSA2 drive torque
    f[V1] += ext['f_tm'][0] - pl._m_tm * pl._kp * x1[R1]
    f[W1] += ext['t_tm'][0] - pl._j_tm * pl._ka * x1[PHI1]
    f[V2] += ext['f_tm'][1] - pl._m_tm * pl._kp * x1[R2]
    f[W2] += ext['t_tm'][1] - pl._j_tm * pl._ka * x1[PHI2]
    f[WA] += ext['t_mosa2']
    return f

def apply(f, force, torque, s, v_alpha):
    """Add MOSA2's force (at its CoM s, frame b) and torque to the generalised forces;
    ``v_alpha`` is its CoM's partial velocity for the MOSA2 rate."""
    f[VB] += force
    f[WB] += Q.cross3(s, force) + torque
    f[WA] += float(v_alpha @ force + EZ @ torque)

def rhs(pl, x1, x2, ext):
    """:func:`rhs_reference` in scalar arithmetic (~5x faster for 3-vectors)."""
    cr = _cross
    (r1x, r1y, r1z, f1x, f1y, f1z, r2x, r2y, r2z, f2x, f2y, f2z) = x1[:12].tolist()
    alpha = float(x1[ALPHA])
    u = x2.tolist()
    v1, w1, v2, w2 = u[0:3], u[3:6], u[6:9], u[9:12]
    vb, w, ad = u[12:15], u[15:18], u[18]
    th = G.MOSA2_NOMINAL_RAD + alpha
    c2, s2 = math.cos(th), math.sin(th)
    c1, s1_ = pl._c1, pl._s1
    mp, mm, mt, jt = pl._mp, pl._mm, pl._m_tm, pl._j_tm
    px, py, pz = pl._pivot
    cx, cy, cz = pl._com
    # MOSA2 CoM, TM positions (frame b)
    rc = (c2 * cx - s2 * cy, s2 * cx + c2 * cy, cz)
    sm = (px + rc[0], py + rc[1], pz + rc[2])
    h2x, h2y, h2z = pl._h2
    e2t = (h2x + r2x, h2y + r2y, h2z + r2z)
    e2 = (c2 * e2t[0] - s2 * e2t[1], s2 * e2t[0] + c2 * e2t[1], e2t[2])
    h1x, h1y, h1z = pl._h1
    sa = (h1x + c1 * r1x - s1_ * r1y, h1y + s1_ * r1x + c1 * r1y, h1z + r1z)
    sb = (px + e2[0], py + e2[1], pz + e2[2])
    wxvb = cr(w, vb)
    f = [0.0] * N_VEL
    fb, tb = ext['f_b'], ext['t_b']
    # platform
    (pxx, pxy, pxz), (_, pyy, pyz), (_, _, pzz) = pl._jp
    jw = (pxx * w[0] + pxy * w[1] + pxz * w[2], pxy * w[0] + pyy * w[1] + pyz * w[2],
          pxz * w[0] + pyz * w[1] + pzz * w[2])
    gyro = cr(w, jw)
    FVB = [fb[0] - mp * wxvb[0], fb[1] - mp * wxvb[1], fb[2] - mp * wxvb[2]]
    FWB = [tb[0] - gyro[0], tb[1] - gyro[1], tb[2] - gyro[2]]
    # MOSA2
    sd = (-ad * rc[1], ad * rc[0], 0.0)
    ad2 = ad * ad
    wsm = cr(w, cr(w, sm))
    wsd = cr(w, sd)
    a0 = (wxvb[0] + wsm[0] + 2 * wsd[0] - ad2 * rc[0],
          wxvb[1] + wsm[1] + 2 * wsd[1] - ad2 * rc[1],
          wxvb[2] + wsm[2] + 2 * wsd[2])
    ja, jb, jz = pl._jm
    cc, ss, cs = c2 * c2, s2 * s2, c2 * s2
    jxx, jyy, jxy = ja * cc + jb * ss, ja * ss + jb * cc, (ja - jb) * cs
    wm = (w[0], w[1], w[2] + ad)
    jwm = (jxx * wm[0] + jxy * wm[1], jxy * wm[0] + jyy * wm[1], jz * wm[2])
    w0 = (ad * w[1], -ad * w[0], 0.0)
    jw0 = (jxx * w0[0] + jxy * w0[1], jxy * w0[0] + jyy * w0[1], 0.0)
    g = cr(wm, jwm)
    tm = (-jw0[0] - g[0], -jw0[1] - g[1], -jw0[2] - g[2])
    fm = (-mm * a0[0], -mm * a0[1], -mm * a0[2])
    t_ = cr(sm, fm)
    for i in range(3):
        FVB[i] += fm[i]
        FWB[i] += t_[i] + tm[i]
    FWA = (-rc[1]) * fm[0] + rc[0] * fm[1] + tm[2]
    # TM1
    v1b = (c1 * v1[0] - s1_ * v1[1], s1_ * v1[0] + c1 * v1[1], v1[2])
    w1b = (c1 * w1[0] - s1_ * w1[1], s1_ * w1[0] + c1 * w1[1], w1[2])
    wsa = cr(w, cr(w, sa))
    wv1 = cr(w, v1b)
    ft = tuple(-mt * (wxvb[i] + wsa[i] + 2 * wv1[i]) for i in range(3))
    ww1 = cr(w, w1b)
    tt = (-jt * ww1[0], -jt * ww1[1], -jt * ww1[2])
    f[0] = c1 * ft[0] + s1_ * ft[1]
    f[1] = -s1_ * ft[0] + c1 * ft[1]
    f[2] = ft[2]
    f[3] = c1 * tt[0] + s1_ * tt[1]
    f[4] = -s1_ * tt[0] + c1 * tt[1]
    f[5] = tt[2]
    t_ = cr(sa, ft)
    for i in range(3):
        FVB[i] += ft[i]
        FWB[i] += t_[i] + tt[i]
    # TM2
    v2b = (c2 * v2[0] - s2 * v2[1], s2 * v2[0] + c2 * v2[1], v2[2])
    w2b = (c2 * w2[0] - s2 * w2[1], s2 * w2[0] + c2 * w2[1], w2[2])
    sd = (-ad * e2[1] + v2b[0], ad * e2[0] + v2b[1], v2b[2])
    sdd0 = (-ad2 * e2[0] - 2 * ad * v2b[1], -ad2 * e2[1] + 2 * ad * v2b[0], 0.0)
    wsb = cr(w, cr(w, sb))
    wsd = cr(w, sd)
    ft = tuple(-mt * (wxvb[i] + wsb[i] + 2 * wsd[i] + sdd0[i]) for i in range(3))
    zw2 = (-ad * w2b[1], ad * w2b[0], 0.0)
    ww = cr(w, (w2b[0], w2b[1], ad + w2b[2]))
    tt = tuple(-jt * (zw2[i] + ww[i]) for i in range(3))
    f[6] = c2 * ft[0] + s2 * ft[1]
    f[7] = -s2 * ft[0] + c2 * ft[1]
    f[8] = ft[2]
    f[9] = c2 * tt[0] + s2 * tt[1]
    f[10] = -s2 * tt[0] + c2 * tt[1]
    f[11] = tt[2]
    t_ = cr(sb, ft)
    for i in range(3):
        FVB[i] += ft[i]
        FWB[i] += t_[i] + tt[i]
    FWA += e2[0] * ft[1] - e2[1] * ft[0] + tt[2]
    # internal forces: actuation, coupling stiffness, MOSA2 drive
    ftm, ttm = ext['f_tm'], ext['t_tm']
    kp, ka = pl._kpl, pl._kal
    pos = (r1x, r1y, r1z, f1x, f1y, f1z, r2x, r2y, r2z, f2x, f2y, f2z)
    for i in range(3):
        f[i] += ftm[0][i] - mt * kp[i] * pos[i]
        f[3 + i] += ttm[0][i] - jt * ka[i] * pos[3 + i]
        f[6 + i] += ftm[1][i] - mt * kp[i] * pos[6 + i]
        f[9 + i] += ttm[1][i] - jt * ka[i] * pos[9 + i]
    f[12:15] = FVB
    f[15:18] = FWB
    f[18] = FWA + ext['t_mosa2']
    return np.array(f)
