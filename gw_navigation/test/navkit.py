"""Shared helpers of the navigation tests: message records the estimators read, and the
independent relativistic and light-time references (Lorentz boost, bisection) the guidance
and PAA tests compare with."""
import math

import numpy as np

from gw_dynamics.bag.codec import codec_for

C = 299_792_458.0


def sensor_frame(k, q_m, valid, grs_meas, alpha, sigma=6.27e-6):
    """A gw_msgs/SensorFrame record array (1,) of step k: star tracker sample q_m ([w, x, y,
    z]) with its validity flag and sigma, GRS poses (2 x 6: r, phi per TM), MOSA2 angle."""
    arr = codec_for('gw_msgs/SensorFrame').template('J2000')
    m = arr[0]
    m['step'] = k
    st = m['star_tracker']
    st['q_bi_meas'] = (q_m[1], q_m[2], q_m[3], q_m[0])
    st['valid'], st['sigma_rad'] = valid, sigma
    for i in range(2):
        m['grs']['tm'][i]['r_h_m'] = grs_meas[i, :3]
        m['grs']['tm'][i]['phi_h_rad'] = grs_meas[i, 3:]
    m['grs']['valid'] = True
    m['mosa_angle']['alpha_mosa2_rad'] = alpha
    m['mosa_angle']['valid'] = True
    return arr


def command_record(c, pp):
    """A gw_msgs/ActuatorCommand record array (1,) of a plant Command: per-thruster thrusts
    with the wrench they make, or the wrench alone."""
    arr = codec_for('gw_msgs/ActuatorCommand').template()
    m = arr[0]
    if c.thrust_n is not None:
        m['thrust_n'] = c.thrust_n
        w = pp.thruster_matrix @ c.thrust_n
        m['f_thr_b_n'], m['t_thr_b_nm'] = w[:3], w[3:]
    else:
        m['f_thr_b_n'], m['t_thr_b_nm'] = c.f_thr_b_n, c.t_thr_b_nm
    return arr


def unit(v):
    return v / np.linalg.norm(v)


def boost(k, v_mps):
    """Photon propagation direction in the rest frame of an observer moving at v: the null
    4-vector (1, k) through the 4x4 Lorentz boost, then normalised."""
    beta = np.asarray(v_mps) / C
    b = np.linalg.norm(beta)
    g = 1.0 / math.sqrt(1.0 - b * b)
    nb = beta / b
    lam = np.eye(4)
    lam[0, 0] = g
    lam[0, 1:] = lam[1:, 0] = -g * beta
    lam[1:, 1:] += (g - 1.0) * np.outer(nb, nb)
    p = lam @ np.concatenate([[1.0], k])
    return unit(p[1:])


def bisect(f, lo=9.0, hi=11.0):
    """Root of f on [lo, hi] by bisection down to adjacent floats."""
    flo = f(lo)
    assert flo * f(hi) < 0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        fm = f(mid)
        if (fm < 0) == (flo < 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)
