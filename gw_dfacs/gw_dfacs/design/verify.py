"""Verification of a designed loop, independent of how it was solved: the discrete closed
loop on the ZOH plant, margins, noise and disturbance responses, the coupled
platform/MOSA2 loop. Rationale: :mod:`gw_dfacs.design.synthesis`."""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla


from gw_dfacs.design.solve import LoopResult, weights
from gw_dfacs.design.spec import Physics

# ------------------------------------------------------------------ verification
def zoh_plant(J: float, T: float):
    """Exact ZOH discretisation of 1/(J s^2): x = [angle, rate]."""
    return (np.array([[1.0, T], [0.0, 1.0]]), np.array([T * T / (2 * J), T / J]),
            np.array([1.0, 0.0]))


def freq_ss(A, B, C, D, z):
    """SISO frequency response C (zI - A)^-1 B + D at the points z (vectorised)."""
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B.reshape(1, n, 1), (len(z), n, 1)).astype(complex))
    return (C.reshape(1, 1, n) @ x)[:, 0, 0] + D


def closed_loop(res_or_mats, J: float, T: float):
    """Discrete closed loop of the controller (DFACS convention) and the exact ZOH plant.
    Inputs [r, d] (reference angle, torque disturbance), outputs [e = y - r, u, y]."""
    A, B, C, D = res_or_mats
    Ap, Bp, Cp = zoh_plant(J, T)
    n, npl = A.shape[0], 2
    Acl = np.zeros((npl + n, npl + n))
    Acl[:npl, :npl] = Ap + D * np.outer(Bp, Cp)
    Acl[:npl, npl:] = np.outer(Bp, C)
    Acl[npl:, :npl] = np.outer(B, Cp)
    Acl[npl:, npl:] = A
    Bcl = np.zeros((npl + n, 2))
    Bcl[:npl, 0] = -D * Bp
    Bcl[npl:, 0] = -B
    Bcl[:npl, 1] = Bp
    Ccl = np.zeros((3, npl + n))
    Dcl = np.zeros((3, 2))
    Ccl[0, :npl] = Cp
    Dcl[0, 0] = -1.0
    Ccl[1, :npl] = D * Cp
    Ccl[1, npl:] = C
    Dcl[1, 0] = -D
    Ccl[2, :npl] = Cp
    return Acl, Bcl, Ccl, Dcl


def simulate(Acl, Bcl, Ccl, Dcl, r, d):
    x = np.zeros(Acl.shape[0])
    out = np.empty((len(r), Ccl.shape[0]))
    for k in range(len(r)):
        w = np.array([r[k], d[k]])
        out[k] = Ccl @ x + Dcl @ w
        x = Acl @ x + Bcl @ w
    return out


def h2_rms(Acl, bcol, crow, dval=0.0) -> float:
    """rms output per unit-variance white input sample (discrete H2 norm)."""
    Pg = sla.solve_discrete_lyapunov(Acl, np.outer(bcol, bcol))
    return float(math.sqrt(max(crow @ Pg @ crow + dval ** 2, 0.0)))


def margins(L, w):
    """Gain (upper/lower) and phase margins of a loop L(e^jwT) sampled at w (rad/s)."""
    mag = np.abs(L)
    ph = np.degrees(np.unwrap(np.angle(L)))
    out = {'pm_deg': math.inf, 'f_c_hz': [], 'gm_up_db': math.inf, 'gm_lo_db': -math.inf}
    lm = np.log(mag)
    for i in np.where(np.diff(np.sign(lm)) != 0)[0]:
        t = lm[i] / (lm[i] - lm[i + 1])
        wc = w[i] * (w[i + 1] / w[i]) ** t
        phc = ph[i] + t * (ph[i + 1] - ph[i])
        pm = (phc + 180.0) % 360.0
        pm = pm - 360.0 if pm > 180.0 else pm
        out['f_c_hz'].append(wc / (2 * math.pi))
        if abs(pm) < abs(out['pm_deg']):
            out['pm_deg'] = pm
            out['w_c'] = wc
    k = np.floor((ph + 180.0) / 360.0)
    for i in np.where(np.diff(k) != 0)[0]:
        target = 360.0 * max(k[i], k[i + 1]) - 180.0
        t = (target - ph[i]) / (ph[i + 1] - ph[i])
        g = -20 * math.log10(math.exp(lm[i] + t * (lm[i + 1] - lm[i])))
        if g > 0:
            out['gm_up_db'] = min(out['gm_up_db'], g)
        else:
            out['gm_lo_db'] = max(out['gm_lo_db'], g)
    return out


def verify_loop(res: LoopResult, ph: Physics) -> None:
    sp, T = res.spec, ph.dt
    A, B, C, D = res.a, res.b, res.c, res.d
    m: dict = {}
    fails: list = []
    w = np.logspace(-6, math.log10(math.pi / T) - 1e-6, 30000)
    z = np.exp(1j * w * T)
    Kf = freq_ss(A, B, C, D, z)                 # DFACS convention (u = K e, e = y - r)
    Kmix = -Kf
    w1, w2, w3, f = weights(sp)
    ww = 1j * (2 / T) * np.tan(w * T / 2)       # w-plane frequency of each z
    W1, W2, W3, F = (np.asarray(x(ww)).ravel() for x in (w1, w2, w3, f))
    worst = {}
    for J in sorted(set(sp.inertias) | {sp.inertia}):
        G = T * T * (z + 1) / (2 * J * (z - 1) ** 2)
        L = Kmix * G
        S = 1 / (1 + L)
        Tc = L * S
        mg = margins(L, w)
        Acl, Bcl, Ccl, Dcl = closed_loop((A, B, C, D), J, T)
        rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
        worst[J] = (rho, mg)
        if J == sp.inertia:
            m['closed_loop_spectral_radius'] = rho
            m.update({k: v for k, v in mg.items() if k != 'w_c'})
            m['delay_margin_s'] = math.radians(mg['pm_deg']) / mg['w_c']
            m['modulus_margin'] = float(1 / np.max(np.abs(S)))
            m['s_peak_db'] = float(20 * np.log10(np.max(np.abs(S))))
            m['t_peak_db'] = float(20 * np.log10(np.max(np.abs(Tc))))
            m['ks_peak_nm_per_rad'] = float(np.max(np.abs(Kf * S)))
            iS = int(np.argmax(np.abs(S) > 1 / math.sqrt(2)))
            iT = int(np.where(np.abs(Tc) > 1 / math.sqrt(2))[0][-1])
            m['f_bw_s_hz'] = float(w[iS] / (2 * math.pi))
            m['f_bw_t_hz'] = float(w[iT + 1] / (2 * math.pi))
            Kd = Kmix / F
            blocks = np.stack([W1 * S, W1 * S * G * sp.w_d, W2 * Kd * S, W2 * Kd * S * G * sp.w_d,
                               W3 * Tc, W3 * S * G * sp.w_d], axis=-1).reshape(-1, 3, 2)
            m['gamma_achieved'] = float(np.max(np.linalg.svd(blocks, compute_uv=False)[:, 0]))
            tab = {}
            for fhz in (1e-4, 1e-3, 1e-2, 0.1, 1.0):
                i = int(np.argmin(np.abs(w - 2 * math.pi * fhz)))
                tab[f'{fhz:g}'] = {'s_db': float(20 * np.log10(abs(S[i]))),
                                   't_db': float(20 * np.log10(abs(Tc[i]))),
                                   'ks_nm_per_rad': float(abs(Kf[i] * S[i])),
                                   'sg_rad_per_nm': float(abs(S[i] * G[i])),
                                   'k_nm_per_rad': float(abs(Kf[i]))}
            m['at_hz'] = tab
            m['k_peak_nm_per_rad'] = float(np.max(np.abs(Kf)))
            m['k_1hz_rel'] = tab['1']['k_nm_per_rad'] / m['k_peak_nm_per_rad']
            # time domain on the discrete loop
            n = int(round(4000.0 / T))
            zero = np.zeros(n)
            y = simulate(Acl, Bcl, Ccl, Dcl, np.full(n, sp.e_ref), zero)
            m['step_effort_peak_nm'] = float(np.max(np.abs(y[:, 1])))
            y = simulate(Acl, Bcl, Ccl, Dcl, zero, np.full(n, sp.d_ref))
            e = np.abs(y[:, 0])
            ip = int(np.argmax(e))
            late = np.where(e > 0.01 * e[ip])[0]
            m['dist_step_peak_rad'] = float(e[ip])
            m['dist_step_settle_1pct_s'] = float((late[-1] + 1) * T)
            m['dist_step_final_rad'] = float(e[-1])
            if sp.ramp_rate > 0:
                y = simulate(Acl, Bcl, Ccl, Dcl, sp.ramp_rate * T * np.arange(n), zero)
                m['ramp_peak_error_rad'] = float(np.max(np.abs(y[:, 0])))
                m['ramp_final_error_rad'] = float(abs(y[-1, 0]))
            # noise budgets (rms)
            if sp.name == 'attitude':
                sig_t = max(ph.thruster_torque_asd) / math.sqrt(2 * T)
                m['rms_att_from_thruster_noise_rad'] = sig_t * h2_rms(Acl, Bcl[:, 1], Ccl[2])
                m['rms_torque_from_star_tracker_nm'] = ph.star_tracker_sigma * h2_rms(
                    Acl, Bcl[:, 0], Ccl[1], Dcl[1, 0])
                m['rms_att_from_star_tracker_rad'] = ph.star_tracker_sigma * h2_rms(
                    Acl, Bcl[:, 0], Ccl[2])
            else:
                sig_m = ph.mosa_torque_asd / math.sqrt(2 * T)
                sig_s = ph.mosa_sensor_asd / math.sqrt(2 * T)
                m['rms_angle_from_drive_noise_rad'] = sig_m * h2_rms(Acl, Bcl[:, 1], Ccl[2])
                m['rms_angle_from_sensor_noise_rad'] = sig_s * h2_rms(Acl, Bcl[:, 0], Ccl[2])
                m['rms_torque_from_sensor_noise_nm'] = sig_s * h2_rms(
                    Acl, Bcl[:, 0], Ccl[1], Dcl[1, 0])
    m['axes'] = {f'{J:g}': {'spectral_radius': r, 'pm_deg': g['pm_deg'],
                            'gm_up_db': g['gm_up_db'], 'gm_lo_db': g['gm_lo_db']}
                 for J, (r, g) in worst.items()}

    def req(ok, text):
        if not ok:
            fails.append(f'{sp.name}: {text}')
    for J, (rho, mg) in worst.items():
        req(rho < 1.0, f'closed loop unstable for J = {J} (|z| = {rho})')
        req(mg['pm_deg'] >= sp.pm_min_deg,
            f'phase margin {mg["pm_deg"]:.1f} deg < {sp.pm_min_deg} (J = {J})')
        req(mg['gm_up_db'] >= sp.gm_min_db,
            f'upper gain margin {mg["gm_up_db"]:.1f} dB < {sp.gm_min_db} (J = {J})')
        req(mg['gm_lo_db'] <= -sp.gm_min_db,
            f'lower gain margin {mg["gm_lo_db"]:.1f} dB > -{sp.gm_min_db} (J = {J})')
    lo, hi = sp.f_bw_range_hz
    req(lo <= m['f_bw_t_hz'] <= hi, f'bandwidth {m["f_bw_t_hz"]:.4f} Hz outside [{lo}, {hi}] Hz')
    req(A[0, 0] == 1.0 and not np.any(A[0, 1:]), 'no integrator')
    req(m['dist_step_settle_1pct_s'] <= sp.settle_max_s,
        f'torque-step error not within 1 % of its peak after {sp.settle_max_s} s '
        f'({m["dist_step_settle_1pct_s"]:.0f} s)')
    req(m['step_effort_peak_nm'] <= sp.step_effort_max,
        f'a {sp.e_ref} rad error step costs {m["step_effort_peak_nm"]:.3g} N m > '
        f'{sp.step_effort_max}')
    req(m['ks_peak_nm_per_rad'] <= sp.ks_max,
        f'||K S|| = {m["ks_peak_nm_per_rad"]:.3g} > {sp.ks_max}')
    req(m['at_hz']['0.1']['t_db'] <= sp.t_01hz_max_db,
        f'|T(0.1 Hz)| = {m["at_hz"]["0.1"]["t_db"]:.1f} dB > {sp.t_01hz_max_db} dB')
    req(m['k_1hz_rel'] <= 0.1,
        f'controller does not roll off (|K(1 Hz)| / max |K| = {m["k_1hz_rel"]:.2f})')
    if sp.ramp_rate > 0:
        req(m['ramp_final_error_rad'] <= 1e-3 * m['ramp_peak_error_rad'] + 1e-12,
            'steady-state error to a reference ramp')
    req(m['gamma_achieved'] <= 1.1 * res.gamma,
        f'gamma achieved {m["gamma_achieved"]:.3f} >> design {res.gamma}')
    res.metrics, res.failures = m, fails


def coupled_check(att: LoopResult, mosa: LoopResult, ph: Physics) -> dict:
    """Platform z axis + MOSA2 (relative angle) coupled through the MOSA2 inertia, both
    controllers closed, exact ZOH: M q'' = [T_thr, T_m], q = [theta_z, alpha]."""
    T = ph.dt
    jz, jp = ph.j_axes[2], ph.j_pivot
    M = np.array([[jz + jp, jp], [jp, jp]])
    Ac = np.zeros((4, 4))
    Ac[:2, 2:] = np.eye(2)
    Bc = np.zeros((4, 2))
    Bc[2:] = np.linalg.inv(M)
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((2, 6))]]) * T)
    Ap, Bp = E[:4, :4], E[:4, 4:]
    ks = [(att.a, att.b, att.c, att.d), (mosa.a, mosa.b, mosa.c, mosa.d)]
    n = [k[0].shape[0] for k in ks]
    N = 4 + sum(n)
    Acl = np.zeros((N, N))
    Acl[:4, :4] = Ap
    off = 4
    for j, (a, b, c, d) in enumerate(ks):
        cy = np.zeros(4)
        cy[j] = 1.0
        Acl[:4, :4] += d * np.outer(Bp[:, j], cy)
        Acl[:4, off:off + n[j]] = np.outer(Bp[:, j], c)
        Acl[off:off + n[j], :4] = np.outer(b, cy)
        Acl[off:off + n[j], off:off + n[j]] = a
        off += n[j]
    rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
    return {'spectral_radius': rho, 'stable': rho < 1.0}
