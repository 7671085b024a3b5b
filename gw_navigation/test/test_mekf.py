"""The MEKF (eqs 19-43) and its baselines against independent computations."""
import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.stats import chi2

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.params import load_node_params
from gw_dynamics.models.plant.core import Command, Plant, PlantParams, QUAT, model_params
from gw_dynamics.models.sensors.core import GrsParams, GrsReadout, StarTracker, StarTrackerParams
from gw_dynamics.runner.spec import config_files
from gw_navigation.estimators import make_estimator
from gw_navigation.navigation_module import command_of, samples_of
from gw_navigation.mekf import (H_FULL, N_ERR, SPEEDS16, Mekf, MekfConfig, SmallAngleFilter,
                                SpacecraftModel)
from navkit import command_record, sensor_frame

DT = 0.1
R_I = np.array([1.495978707e11, 0.0, 0.0])


class StillOrbit:
    def state(self, sc, t):
        return R_I, np.zeros(3)

    def pos(self, sc, t):
        return R_I


def params(**over):
    """The flight software's parameters (what the filter is given)."""
    return load_node_params(config_files(), '/sc_a/navigation', over)


def truth(**over):
    """The truth's parameters (what the plant and sensors simulate)."""
    return load_node_params(config_files(), '/sc_a/plant', over)


def make_filter(p=None):
    p = p or params()
    pp = model_params(p)
    return Mekf(SpacecraftModel(pp, DT), MekfConfig.from_params(p, DT), DT), pp


def oplus(x1, x2, d, xd=None):
    """True state = estimate (+) error-state d (the filter's error definition); with ``xd``
    (the uncertainty states: force, torque, drift) also those."""
    y1, y2 = x1.copy(), x2.copy()
    y1[:12] += d[0:12]
    y1[19] += d[15]
    y1[QUAT] = Q.normalize(Q.mul(x1[QUAT], np.array([1.0, *d[12:15]])))
    y2[SPEEDS16] += d[16:32]
    if xd is None:
        return y1, y2
    return y1, y2, xd + d[32:44]


def ominus(y1, y2, x1, x2, yd=None, xd=None):
    d = np.zeros(N_ERR)
    d[0:12] = y1[:12] - x1[:12]
    d[15] = y1[19] - x1[19]
    dq = Q.mul(Q.conj(x1[QUAT]), y1[QUAT])
    d[12:15] = (dq if dq[0] >= 0 else -dq)[1:]
    d[16:32] = y2[SPEEDS16] - x2[SPEEDS16]
    if yd is not None:
        d[32:44] = yd - xd
    return d


def continuous(model, x1, x2, ext, xd=None):
    """(dx1, dx2) of the estimator model with V_b pinned (as the filter propagates); ``xd``
    adds the unknown force and torque (frame b) to the platform's."""
    if xd is not None:
        ext = dict(ext, f_b_n=ext['f_b_n'] + xd[0:3], t_b_nm=ext['t_b_nm'] + xd[3:6])
    minv = np.linalg.inv(model.plant.mass_matrix(x1))
    d1, acc = model.plant.derivatives(x1, x2, minv, ext)
    d2 = np.zeros_like(x2)
    d2[SPEEDS16] = acc[SPEEDS16]
    d1[12:15] = 0.0
    return d1, d2


def nominal_state(f, omega=(1e-6, -2e-6, 5e-7)):
    x1 = np.zeros(20)
    x2 = np.zeros(19)
    x1[:12] = np.random.default_rng(1).normal(size=12) * 1e-8
    x1[QUAT] = Q.normalize(np.array([0.9, 0.2, -0.3, 0.1]))
    x1[19] = 0.004
    x2[15:18] = omega
    x2[:12] = np.random.default_rng(2).normal(size=12) * 1e-10
    return x1, x2


def test_F_and_G_match_numerical_jacobians_of_the_model():
    f, pp = make_filter()
    x1, x2 = nominal_state(f)
    ext = {'f_b_n': np.zeros(3), 't_b_nm': np.array([1e-6, -2e-6, 3e-6]), 'f_tm_n': np.zeros((2, 3)),
           't_tm_nm': np.zeros((2, 3)), 't_mosa2_nm': 1e-7}
    minv = np.linalg.inv(f.model.plant.mass_matrix(x1))
    acc = continuous(f.model, x1, x2, ext)[1]
    f._r2 = __import__('gw_navigation.mekf', fromlist=['rz_t2']).rz_t2(x1[19])
    vj = f.velocity_jacobian(x1, x2, ext, minv, acc[SPEEDS16])
    F, G = f.matrices(minv, x2[15:18], acc[15:18], x2[18], acc[18], vj)
    h = 1e-3                                          # s, for d/dt of the error state
    scale = np.r_[np.full(12, 1e-9), np.full(3, 1e-7), 1e-7, np.full(12, 1e-11), np.full(3, 1e-9),
                  1e-9, np.full(6, 1e-9), np.full(6, 1e-9)]
    xd = np.r_[2e-7, -1e-7, 3e-7, 1e-7, 2e-7, -3e-7, np.zeros(6)]

    def err_rate(d):
        y1, y2, yd = oplus(x1, x2, d, xd)
        dy1, dy2 = continuous(f.model, y1, y2, ext, yd)
        dx1, dx2 = continuous(f.model, x1, x2, ext, xd)
        return (ominus(y1 + h * dy1, y2 + h * dy2, x1 + h * dx1, x2 + h * dx2, yd, xd) - d) / h

    base = err_rate(np.zeros(N_ERR))
    J = np.zeros((N_ERR, N_ERR))
    for j in range(N_ERR):
        d = np.zeros(N_ERR)
        d[j] = scale[j]
        J[:, j] = (err_rate(d) - base) / scale[j]
    # kinematic rows (x_im, dq_v, alpha): exact, including -[omega x]
    np.testing.assert_allclose(J[0:16], F[0:16], atol=2e-3 * np.abs(F[0:16]).max(), rtol=1e-3)
    # dynamic rows on the positions: stiffness through the inverse inertia + rotating housing
    np.testing.assert_allclose(J[16:32, 0:12], F[16:32, 0:12], rtol=1e-3,
                               atol=1e-3 * np.abs(F[16:32, 0:12]).max())
    # on the speeds: Coriolis, centripetal, gyroscopic terms (the paper neglects them: ~|omega|)
    np.testing.assert_allclose(J[16:32, 16:32], F[16:32, 16:32], rtol=1e-2,
                               atol=1e-3 * np.abs(J[16:32, 16:32]).max())
    # the unknown force and torque drive the speeds as generalised forces; the random walks
    # (force, torque, GRS drift) have no dynamics and nothing depends on the drift
    np.testing.assert_allclose(J[16:32, 32:38], F[16:32, 32:38], rtol=1e-5,
                               atol=1e-6 * np.abs(F[16:32, 32:38]).max())
    assert np.abs(F[16:32, 32:38]).max() > 1e-4                   # ~1/m, 1/J
    np.testing.assert_allclose(J[32:44], 0.0, atol=1e-9)        # (rounding of xd + d - xd)
    assert not F[32:44].any() and not F[:, 38:44].any()
    # G: accelerations per unit generalised force equal the inverse-inertia rows
    for j in (12, 15, 18, 0, 3):
        e = dict(ext)
        gen = np.zeros(19)
        gen[j] = 1e-9
        e['f_b_n'] = ext['f_b_n'] + gen[12:15]
        e['t_b_nm'] = ext['t_b_nm'] + gen[15:18]
        e['t_mosa2_nm'] = ext['t_mosa2_nm'] + gen[18]
        e['f_tm_n'] = ext['f_tm_n'] + np.array([gen[0:3], gen[6:9]])
        e['t_tm_nm'] = ext['t_tm_nm'] + np.array([gen[3:6], gen[9:12]])
        a1 = continuous(f.model, x1, x2, e)[1][SPEEDS16]
        a0 = continuous(f.model, x1, x2, ext)[1][SPEEDS16]
        np.testing.assert_allclose((a1 - a0) / 1e-9, G[16:32, j], rtol=1e-5,
                                   atol=1e-9 * np.abs(G[16:32, j]).max())


def test_H_is_the_measurement_jacobian():
    f, _ = make_filter()
    x1, x2 = nominal_state(f)

    xd = np.zeros(12)

    def h(y1, yd):
        """GRS (the readout drift on its angle rows), star tracker, MOSA2 angle."""
        dq = Q.mul(Q.conj(x1[QUAT]), y1[QUAT])
        grs = y1[:12].copy()
        grs[[3, 4, 5, 9, 10, 11]] += yd[6:12]
        return np.r_[grs, (dq if dq[0] >= 0 else -dq)[1:], y1[19]]

    z0 = h(x1, xd)
    H = np.zeros((16, N_ERR))
    for j in range(N_ERR):
        d = np.zeros(N_ERR)
        d[j] = 1e-8
        y1, _, yd = oplus(x1, x2, d, xd)
        H[:, j] = (h(y1, yd) - z0) / 1e-8
    # eq 36's [E16, 0], and the drift on the GRS angle rows
    expect = np.hstack([np.eye(16), np.zeros((16, 28))])
    expect[[3, 4, 5, 9, 10, 11], range(38, 44)] = 1.0
    np.testing.assert_allclose(H, expect, atol=1e-6)
    np.testing.assert_array_equal(H_FULL, expect)


def test_discrete_covariance_matches_the_exact_discretisation():
    """eq 38 with the second-order transition (E + F dt + F^2 dt^2 / 2, as the filter steps
    it) against van Loan's exact discretisation of the same F, G and the zero-order-held
    noise, over one step (every correlation within 1e-4) and over 1000 steps (every variance
    within 1e-4). The paper's first-order E + F dt misses the dt^2 / 2 by which an unknown
    torque moves the attitude (and a force a TM) in a step: 0.2 % of those variances after
    1000 steps."""
    f, _ = make_filter()
    x1, x2 = nominal_state(f, omega=(1e-4, -2e-4, 3e-4))
    f.initialise(x1[QUAT], x1[:12], x1[19])
    f.x1, f.x2 = x1.copy(), x2.copy()
    minv = f.model.minv(x1.copy())
    F, G = f.matrices(minv, x2[15:18])
    S = f.model.noise_psd(x1[QUAT], R_I)
    Qk = S / (2 * DT)
    phi = expm(F * DT)
    # Gamma = int_0^dt expm(F s) ds G (ZOH noise held over the step)
    blk = np.zeros((2 * N_ERR, 2 * N_ERR))
    blk[:N_ERR, :N_ERR] = F
    blk[:N_ERR, N_ERR:] = np.eye(N_ERR)
    gam = expm(blk * DT)[:N_ERR, N_ERR:] @ G
    gs = G * DT + 0.5 * F @ G * DT * DT
    for fs, tol in ((np.eye(N_ERR) + F * DT + 0.5 * F @ F * DT * DT, 1e-4),
                    (np.eye(N_ERR) + F * DT, None)):
        P_exact = P_approx = f.P.copy()
        for n in range(1000):
            P_exact = phi @ P_exact @ phi.T + gam @ Qk @ gam.T
            P_approx = fs @ P_approx @ fs.T + gs @ Qk @ gs.T
            if n == 0 and tol:
                one = np.abs(P_approx - P_exact) / np.sqrt(np.outer(np.diag(P_exact), np.diag(P_exact)))
                assert one.max() < tol
        rel = np.abs(np.diag(P_approx) - np.diag(P_exact)) / np.diag(P_exact)
        if tol:
            assert rel.max() < tol, rel.max()
        else:
            assert rel.max() > 1e-3                      # first order: what the extra term mends


def simulate(seed, n_steps, estimator='mekf', slew=None, p=None, truth_over=None):
    """Core-only loop: plant (no control, thrusters on their bias, noise on), star tracker,
    GRS, MOSA angle, the estimator fed with the commands. ``truth_over``: what the truth has
    that the estimator's parameters (``p``) do not say."""
    p = p or params(**{'sim.seed': seed})
    tp = truth(**{'sim.seed': seed, **(truth_over or {})})
    pp = PlantParams.from_params(tp)
    plant = Plant(pp, 0, StillOrbit(), seed, DT)
    q0 = Q.normalize(np.array([0.7, 0.1, 0.5, -0.2]))
    plant.reset(0.0, q0)
    st = StarTracker(StarTrackerParams.from_params(tp))
    st.reset(seed, 0)
    grs = GrsReadout(GrsParams.from_params(tp), 1 / DT)
    grs.reset(seed, 0)
    rng = np.random.default_rng(1000 + seed)
    est = make_estimator(p, DT, estimator)
    thrust = np.full(12, 5e-5)
    out = []
    cmd = None
    for k in range(n_steps):
        t_cmd_nm = np.zeros(3) if slew is None else slew(k * DT)
        q_m, valid, status = st.measure(plant.q_bi, None)
        meas = grs.measure(np.array([np.r_[plant.x1[0:3], plant.x1[3:6]], np.r_[plant.x1[6:9], plant.x1[9:12]]]))
        frame = sensor_frame(k, q_m, valid, meas, plant.alpha + rng.normal(0, 2.2e-7))[0]
        e = est.step(k, samples_of(frame), command_of(cmd), R_I, [], q0)
        out.append((plant.q_bi.copy(), None if e is None else e))
        c = Command(thrust_n=None if slew is not None else thrust, t_thr_b_nm=t_cmd_nm,
                    f_thr_b_n=np.zeros(3))
        cmd = command_record(c, pp)[0]
        plant.step(c)
    return out, est


def errors(out):
    return np.array([Q.to_rotvec(Q.mul(Q.conj(qt), e.q)) for qt, e in out if e is not None]), \
        [e.p_att for _, e in out if e is not None]


def test_nees_of_an_ensemble_lies_in_its_chi_square_band():
    """Ensemble NEES over 12 seeds at 5 instants (independent runs): 60 samples x 3 dof."""
    seeds, times = range(1, 13), (200, 400, 600, 800, 999)
    vals = []
    for s in seeds:
        out, _ = simulate(s, 1000)
        e, p = errors(out)
        vals += [e[i] @ np.linalg.solve(p[i], e[i]) for i in times]
    n = len(vals)
    mean = float(np.mean(vals))
    lo, hi = chi2.ppf(0.025, 3 * n) / n, chi2.ppf(0.975, 3 * n) / n
    assert lo <= mean <= hi, (mean, lo, hi)


def test_mekf_fuses_the_inertial_sensors():
    """Same data, same dynamics model: the GRS fusion beats the star-tracker-only filter."""
    out_m, _ = simulate(3, 3000, 'mekf')
    out_s, _ = simulate(3, 3000, 'st_kf')
    em, _ = errors(out_m)
    es, _ = errors(out_s)
    a, b = np.abs(em[1000:]).mean(0), np.abs(es[1000:]).mean(0)
    assert np.all(a < b) and a.mean() < 0.6 * b.mean(), (a, b)
    assert np.all(a < 2.5e-7)


@pytest.mark.parametrize('bad', ['nan', 'nonunit', 'invalid', 'outlier'])
def test_bad_star_tracker_samples_are_rejected_and_the_estimate_stays_sane(bad):
    p = params()
    est = make_estimator(p, DT, 'mekf')
    out, est = simulate(5, 300, 'mekf', p=p)
    q_true = out[-1][0]
    frame = sensor_frame(300, q_true, True, np.zeros((2, 6)), 0.0)[0]
    frame['grs']['valid'] = False           # only the star tracker speaks in this step
    frame['mosa_angle']['valid'] = False
    qm = {'nan': (np.nan, 0, 0, 1), 'nonunit': (0.1, 0.2, 0.3, 1.4), 'invalid': None,
          'outlier': tuple(np.r_[Q.mul(q_true, Q.from_rotvec([0.01, 0, 0]))[1:],
                                 Q.mul(q_true, Q.from_rotvec([0.01, 0, 0]))[0]])}[bad]
    if qm is None:
        frame['star_tracker']['valid'] = False
    else:
        frame['star_tracker']['q_bi_meas'] = qm
    log = []
    before = dict(est.rejected)
    e = est.step(300, samples_of(frame), None, R_I, log, None)
    assert np.all(np.isfinite(e.q)) and abs(np.linalg.norm(e.q) - 1) < 1e-12
    assert Q.angle_between(e.q, q_true) < 1e-5
    if bad != 'invalid':
        assert est.rejected.get('star_tracker', 0) == before.get('star_tracker', 0) + 1
        assert any('star_tracker' in line for line in log)


def test_large_slew_mekf_follows_small_angle_filter_does_not():
    """A 90 deg slew about z in 600 s (bang-bang torque): the MEKF is global, the small-angle
    pseudo-linear filter of ref. [12] is only valid near its linearisation attitude. (At up to
    5 mrad/s the estimator model's pinned platform translation misses ~2e-5 of the torque:
    the unknown-torque state takes it up, the estimate errs at most ~2 star tracker sigmas
    around the torque reversal, measured 1.2e-5 rad.)"""
    jz = 450.0
    a = 4 * (math.pi / 2) / 600.0 ** 2

    def slew(t):
        if t < 300:
            return np.array([0.0, 0.0, jz * a])
        if t < 600:
            return np.array([0.0, 0.0, -jz * a])
        return np.zeros(3)
    out_m, _ = simulate(7, 7000, 'mekf', slew=slew)
    out_s, _ = simulate(7, 7000, 'small_angle', slew=slew)
    em, _ = errors(out_m)
    es, _ = errors(out_s)
    total = Q.angle_between(out_m[0][0], out_m[-1][0])
    assert total == pytest.approx(math.pi / 2, rel=0.02)
    assert np.abs(em[100:]).max() < 2e-5              # the MEKF tracks through the slew
    assert np.abs(es[-1000:]).max() > 1e-2            # the small-angle filter is far off


def _spd(n, seed):
    a = np.random.default_rng(seed).normal(size=(n, n))
    return a @ a.T * 1e-14 + np.eye(n) * 1e-16


def test_compiled_covariance_prediction_is_eq_38_with_the_reference_F_and_G():
    from gw_navigation import mekf_jit as J
    from gw_navigation.mekf import rz_t2
    f, pp = make_filter()
    x1, x2 = nominal_state(f, omega=(3e-4, -2e-4, 1e-4))
    x2[18] = 2e-5                                  # MOSA2 turning: the TM2 housing terms
    minv = np.linalg.inv(f.model.plant.mass_matrix(x1))
    f._r2 = rz_t2(x1[19])
    rng = np.random.default_rng(3)
    wd, vj = rng.normal(size=3) * 1e-6, rng.normal(size=(16, 16)) * 1e-3
    F, G = f.matrices(minv, x2[15:18], wd, x2[18], 3e-7, vj)
    Jf, Jg = J.jacobians(np.ascontiguousarray(minv[SPEEDS16]), f._kx, x2[15:18].copy(), wd,
                         float(x2[18]), 3e-7, f._r1, np.ascontiguousarray(f._r2), vj, 1.0)
    np.testing.assert_allclose(Jf, F, rtol=1e-13, atol=1e-13 * np.abs(F).max())
    np.testing.assert_array_equal(Jg, G)
    P, Qk = _spd(N_ERR, 4), _spd(19, 5) * 1e-6
    q_direct = np.random.default_rng(4).uniform(0.0, 1e-16, N_ERR)
    for q in (np.zeros(N_ERR), q_direct):
        Fs = np.eye(N_ERR) + F * DT + 0.5 * (F @ F) * DT * DT
        Gs = G * DT + 0.5 * (F @ G) * DT * DT
        ref = Fs @ P @ Fs.T + Gs @ Qk @ Gs.T + np.diag(q)
        got = J.predict_cov(P, np.ascontiguousarray(minv[SPEEDS16]), f._kx, x2[15:18].copy(), wd,
                            float(x2[18]), 3e-7, f._r1, np.ascontiguousarray(f._r2), vj, Qk, DT, q, 1.0)
        np.testing.assert_allclose(got, 0.5 * (ref + ref.T), rtol=1e-12, atol=1e-12 * np.abs(ref).max())
        np.testing.assert_array_equal(got, got.T)
    # the small-angle filter's F: no -[omega x] on its additive angles, the rest the same
    sa = SmallAngleFilter(f.model, f.cfg, DT)
    sa._r2 = f._r2
    Fa, Ga = sa.matrices(minv, x2[15:18], wd, x2[18], 3e-7, vj)
    Ja, _ = J.jacobians(np.ascontiguousarray(minv[SPEEDS16]), f._kx, x2[15:18].copy(), wd,
                        float(x2[18]), 3e-7, f._r1, np.ascontiguousarray(f._r2), vj, 0.0)
    np.testing.assert_allclose(Ja, Fa, rtol=1e-13, atol=1e-13 * np.abs(F).max())
    assert not Fa[12:15, 12:15].any() and np.abs(F[12:15, 12:15]).max() > 1e-5
    diff = np.abs(Fa - F) > 0
    diff[12:15, 12:15] = False
    assert not diff.any() and np.array_equal(Ga, G)


@pytest.mark.parametrize('rows', [np.arange(16), np.r_[0:12, 15], np.r_[12:15], np.r_[15]])
def test_compiled_update_is_the_joseph_form_on_any_subset_of_rows(rows):
    """Eqs 39-41 in the textbook Joseph form with the filter's H (eq 36 and the drift) on
    the rows of any sensor subset; the gate is e' S^-1 e of those rows."""
    from gw_navigation import mekf_jit as J
    P = _spd(N_ERR, 6)
    r_diag = np.random.default_rng(7).uniform(1e-16, 1e-14, 16)
    z = np.random.default_rng(8).normal(size=len(rows)) * 1e-7
    H = np.ascontiguousarray(H_FULL[rows])
    R = np.diag(r_diag[rows])
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    IKH = np.eye(N_ERR) - K @ H
    ref = IKH @ P @ IKH.T + K @ R @ K.T
    Pn, dx = J.kalman_update(P, H, z, r_diag[rows])
    np.testing.assert_allclose(dx, K @ z, rtol=1e-9, atol=1e-9 * np.abs(K @ z).max())
    np.testing.assert_allclose(Pn, 0.5 * (ref + ref.T), rtol=1e-8, atol=1e-9 * np.abs(ref).max())
    assert J.gate_d2(P, H, r_diag[rows], z) == pytest.approx(float(z @ np.linalg.solve(S, z)), rel=1e-10)


def test_predict_passes_the_state_before_it_moves_to_the_compiled_covariance():
    """Mekf.predict end to end: the covariance it leaves is eq 38 with F, G of the Python
    reference (Mekf.matrices) at the estimate *before* the step, Q_k its own."""
    from gw_navigation.mekf import rz_t2
    f, pp = make_filter()
    x1, x2 = nominal_state(f, omega=(3e-4, -2e-4, 1e-4))
    x2[18] = 2e-5
    f.initialise(x1[QUAT], x1[:12], x1[19], x2[15:18])
    f.x1[:], f.x2[:] = x1, x2
    f.P = _spd(N_ERR, 9)
    f.xd[:] = [3e-7, -2e-7, 1e-7, 2e-7, 1e-7, -4e-7] + [0.0] * 6     # an unknown force, torque
    P0 = f.P.copy()
    y1, y2 = f.x1.copy(), f.x2.copy()
    y1[12:15] = 0.0                                     # as predict pins them
    y2[12:15] = 0.0
    cmd = Command(t_thr_b_nm=np.array([1e-6, -2e-6, 3e-6]), t_mosa2_nm=1e-7)
    f.predict(cmd, R_I)
    minv = f.model.minv(y1.copy())
    f_srp_n, t_srp_nm = f.model.srp(y1[QUAT], R_I)
    ext = {'f_b_n': np.asarray(cmd.f_thr_b_n) + f_srp_n + f.xd[0:3],
           't_b_nm': np.asarray(cmd.t_thr_b_nm) + t_srp_nm + f.xd[3:6],
           'f_tm_n': np.asarray(cmd.f_tm_n), 't_tm_nm': np.asarray(cmd.t_tm_nm), 't_mosa2_nm': cmd.t_mosa2_nm}
    acc = f.model.accel(y1, y2, ext, minv)
    f._r2 = rz_t2(y1[19])
    F, G = f.matrices(minv, y2[15:18], acc[12:15], y2[18], acc[15], f._vel_jac)
    Fs = np.eye(N_ERR) + F * DT + 0.5 * (F @ F) * DT * DT
    Gs = G * DT + 0.5 * (F @ G) * DT * DT
    ref = Fs @ P0 @ Fs.T + Gs @ f._qk @ Gs.T + np.diag(f.cfg.direct_noise(DT))
    np.testing.assert_allclose(f.P, 0.5 * (ref + ref.T), rtol=1e-10, atol=1e-12 * np.abs(ref).max())
    assert np.abs(f.P - P0).max() > 1e-2 * np.abs(P0).max()      # the step did move it


def test_a_state_gone_non_finite_is_reported_as_such():
    f, _ = make_filter()
    x1, x2 = nominal_state(f)
    f.initialise(x1[QUAT], x1[:12], x1[19])
    f.P[3, 3] = np.nan
    with pytest.raises(FloatingPointError, match='non-finite'):
        f.update(x1[:12], x1[QUAT], x1[19])


def test_state_check_sees_any_non_finite_element_and_not_an_overflowing_sum():
    f, _ = make_filter()
    x1, x2 = nominal_state(f)
    f.initialise(x1[QUAT], x1[:12], x1[19])
    assert f.state_ok()
    for arr, i in ((f.x1, 7), (f.x2, 3), (f.P, (5, 9)), (f.xd, 4)):
        for bad in (np.nan, np.inf, -np.inf):
            keep = arr[i]
            arr[i] = bad
            assert not f.state_ok()
            arr[i] = keep
    f.x2[0], f.x2[1] = 1e308, 1e308          # finite, but their sum overflows
    with np.errstate(over='ignore'):
        assert f.state_ok()


def test_an_unknown_torque_and_force_are_estimated():
    """The thrusters' true gains are off by up to 3 % (the flight software believes 1): on
    their 50 uN bias they push the spacecraft with a constant wrench it does not know. The
    MEKF's random-walk force and torque take it up (within 15 % after 300 s). Its attitude
    hardly depends on it (the test masses see the spacecraft turn whatever turns it: without
    the states, measured 3.4e-7 against 2.6e-7 rad), but the star-tracker-only filter lives on
    its torque model: with its torque state it estimates the torque (within 30 %) and keeps
    its attitude several times closer than without it, biased by the unknown acceleration."""
    gain = 1.0 + np.array([3, -2, 1, -3, 2, -1, 2, 3, -2, 1, -1, -3]) * 0.01
    over = {'spacecraft.thrusters.gain': gain.tolist()}
    tp = truth()
    nominal = PlantParams.from_params(tp).thruster_matrix
    wrench = nominal @ (5e-5 * gain) - nominal @ np.full(12, 5e-5)
    out, est = simulate(11, 3000, 'mekf', truth_over=over)
    f = est.f
    np.testing.assert_allclose(f.torque_b_nm, wrench[3:], rtol=0.15, atol=0.05 * np.abs(wrench[3:]).max())
    np.testing.assert_allclose(f.force_b_n, wrench[:3], rtol=0.15, atol=0.05 * np.abs(wrench[:3]).max())
    e, _ = errors(out)
    assert np.all(np.abs(e[1000:]).mean(0) < 6e-7)
    blind = {'sim.seed': 11, 'navigation.mekf.disturbance.torque_rw_nm': 0.0,
             'navigation.mekf.initial_sigma.torque_nm': 1e-15}
    res = {}
    for name, p in (('told', params(**{'sim.seed': 11})), ('blind', params(**blind))):
        out_s, est_s = simulate(11, 3000, 'st_kf', p=p, truth_over=over)
        es, _ = errors(out_s)
        res[name] = (np.abs(es[1000:]).mean(), est_s.t_dist_nm.copy())
    np.testing.assert_allclose(res['told'][1], wrench[3:], rtol=0.3, atol=0.1 * np.abs(wrench[3:]).max())
    assert res['told'][0] < 0.3 * res['blind'][0], res


def test_the_grs_readout_drift_is_modelled():
    """A GRS whose readout tail reaches up to 0.1 Hz (100 x Fig. 3's corner): the MEKF told
    so (onboard.sensors.grs.corner_hz) carries the drift as a state and stays consistent with
    its covariance; one that believes the readout white to DC trusts the test masses at low
    frequency: a larger error and an overconfident covariance (measured NEES 3.5 against 2.3,
    errors 2.4e-7 against 2.1e-7 rad over 200 s; the effect grows with the run)."""
    over = {'sensors.grs.corner_hz': 0.1}
    res = {}
    for name, kc in (('modelled', 0.1), ('white', 0.0)):
        p = params(**{'sim.seed': 13, 'onboard.sensors.grs.corner_hz': kc})
        out, est = simulate(13, 3000, 'mekf', p=p, truth_over=over)
        e, pa = errors(out)
        nees = [e[i] @ np.linalg.solve(pa[i], e[i]) for i in range(1000, len(e))]
        res[name] = (float(np.mean(nees)), float(np.abs(e[1000:]).mean()))
    assert res['modelled'][0] < 3.0, res
    assert res['white'][0] > 1.3 * res['modelled'][0] and res['white'][1] > res['modelled'][1], res


def test_the_small_angle_filter_is_the_mekf_linearised_about_q0():
    """SmallAngleFilter: theta about the fixed q0 (q = q0 (x) [1, theta/2]), the measurement
    through 2 vec(q0* (x) q_m); started on q0 with the same data as the MEKF it gives the same
    estimate to second order in theta (here theta ~1e-5 rad: equal to 1e-9 rad), and its
    linearisation is exact in the pseudo-linear map it uses."""
    p = params(**{'sim.seed': 17})
    out_m, em_ = simulate(17, 400, 'mekf', p=p)
    out_s, es_ = simulate(17, 400, 'small_angle', p=p)
    em, _ = errors(out_m)
    es, _ = errors(out_s)
    assert np.abs(em - es).max() < 1e-9
    f = es_.f
    q0 = f.q0
    z = Q.mul(Q.conj(q0), f.x1[QUAT])
    np.testing.assert_allclose(2.0 * (z if z[0] >= 0 else -z)[1:], f.theta, rtol=1e-6, atol=1e-15)


def test_the_star_tracker_noise_is_learnt_from_the_innovations():
    """The truth's star tracker 1.3x noisier than the datasheet: with the on-board estimate
    (covariance matching of its innovations) the filter's sigma comes to ~1.3x the
    datasheet's and its covariance with it; without it (the default) the filter keeps the
    datasheet's sigma."""
    sheet = 5.0e-6 * math.sqrt(math.pi / 2.0)
    noisy = {'sensors.star_tracker.mean_abs_error_rad': 1.3 * 5.0e-6}
    fixed_out, fixed = simulate(3, 3000, truth_over=noisy)
    assert fixed.f.star_tracker_sigma_rad() == pytest.approx(sheet, rel=1e-12)
    p = params(**{'sim.seed': 3, 'navigation.mekf.star_tracker_noise.prior_samples': 300})
    learnt_out, learnt = simulate(3, 3000, p=p, truth_over=noisy)
    # 9000 axis samples against a prior of 300: (300 + 9000 * 1.69) / 9300 of the variance
    assert learnt.f.star_tracker_sigma_rad() == pytest.approx(1.29 * sheet, rel=0.02)
    # the attitude covariance, set by the star tracker's averaged noise, follows it (1.29^2)
    ratio = np.trace(learnt_out[-1][1].p_att) / np.trace(fixed_out[-1][1].p_att)
    assert 1.45 < ratio < 1.75, ratio


def test_the_learnt_noise_follows_a_quiet_star_tracker_down():
    sheet = 5.0e-6 * math.sqrt(math.pi / 2.0)
    p = params(**{'sim.seed': 4, 'navigation.mekf.star_tracker_noise.prior_samples': 300})
    _, est = simulate(4, 2000, p=p,
                      truth_over={'sensors.star_tracker.mean_abs_error_rad': 0.8 * 5.0e-6})
    assert est.f.star_tracker_sigma_rad() == pytest.approx(0.8 * sheet, rel=0.03)
