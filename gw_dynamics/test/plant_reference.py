"""The plant's equations in readable Python: the reference forms the compiled kernels
(gw_dynamics/models/plant/jit.py) are tested against. Only tests use them; ``pl`` is a
:class:`gw_dynamics.models.plant.core.Plant` whose constants they read."""
import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.models.plant.core import (EZ, N_VEL, PHI1, PHI2, R1, R2, V1, V2, VB, W1, W2, WA,
                                           WB)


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
    f[VB] += ext['f_b_n'] - p.m_platform_kg * w_x_vb
    f[WB] += ext['t_b_nm'] - Q.cross3(w, jp @ w)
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
    f[V1] += ext['f_tm_n'][0] - pl._m_tm * pl._kp * x1[R1]
    f[W1] += ext['t_tm_nm'][0] - pl._j_tm * pl._ka * x1[PHI1]
    f[V2] += ext['f_tm_n'][1] - pl._m_tm * pl._kp * x1[R2]
    f[W2] += ext['t_tm_nm'][1] - pl._j_tm * pl._ka * x1[PHI2]
    f[WA] += ext['t_mosa2_nm']
    return f

def apply(f, force, torque, s, v_alpha):
    """Add MOSA2's force (at its CoM s, frame b) and torque to the generalised forces;
    ``v_alpha`` is its CoM's partial velocity for the MOSA2 rate."""
    f[VB] += force
    f[WB] += Q.cross3(s, force) + torque
    f[WA] += float(v_alpha @ force + EZ @ torque)
