"""The navigation estimators (gw_navigation.estimators: mekf, st_kf, small_angle,
star_tracker) on a core-only simulation: bad sensor samples, convergence, the benefit of
the inertial sensors, large angles.

The plant core (gw_dynamics.models.plant.core, uncontrolled, thrusters on a constant bias that the
estimators are told) and the sensor cores (star tracker, GRS readout, MOSA angle) generate
the data, recorded once per scenario and fed identically to every estimator. What
test_mekf.py already covers (MEKF Jacobians, discretisation, NEES, one bad MEKF sample, the
90 deg slew) is not repeated here.
"""
import math

import numpy as np
import pytest

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.module import quat
from gw_dynamics.framework.params import load_node_params
from gw_dynamics.models.plant.core import Command, Plant, PlantParams
from gw_dynamics.runner.spec import config_files
from gw_dynamics.models.sensors.core import (GrsParams, GrsReadout, MosaAngleSensor, StarTracker,
                                             StarTrackerParams)
from gw_navigation.estimators import ESTIMATORS, make_estimator
from gw_navigation.navigation_module import command_of, samples_of
from navkit import command_record, sensor_frame

DT = 0.1
R_I = np.array([1.495978707e11, 0.0, 0.0])
Q0 = Q.normalize(np.array([0.7, 0.1, 0.5, -0.2]))          # initial (and nominal) attitude
NAMES = ('mekf', 'st_kf', 'small_angle', 'star_tracker')


class StillOrbit:
    def state(self, sc, t):
        return R_I, np.zeros(3)

    def pos(self, sc, t):
        return R_I


def params(**over):
    """What the estimators are given: the flight software's parameters."""
    return load_node_params(config_files(), '/sc_a/navigation', over)


def truth(**over):
    """What the plant and the sensors simulate: the truth's parameters."""
    return load_node_params(config_files(), '/sc_a/plant', over)


def record(seed, n_steps, q0=Q0, **over):
    """Core-only run: (flight params, [(q_true, frame array, command array of the step
    before)]); ``over`` goes to both worlds (each takes its own parameters)."""
    p = params(**{'sim.seed': seed, **over})
    tp = truth(**{'sim.seed': seed, **over})
    pp = PlantParams.from_params(tp)
    plant = Plant(pp, 0, StillOrbit(), seed, DT)
    plant.reset(0.0, q0)
    stp = StarTrackerParams.from_params(tp)
    st = StarTracker(stp)
    st.reset(seed, 0)
    grs = GrsReadout(GrsParams.from_params(tp), 1 / DT)
    grs.reset(seed, 0)
    mosa = MosaAngleSensor(tp['sensors']['mosa_angle']['asd_rad'], 1 / DT)
    mosa.reset(seed, 0)
    thrust = np.full(12, 5e-5)
    c = Command(thrust_n=thrust, t_thr_b_nm=np.zeros(3), f_thr_b_n=np.zeros(3))
    cmd = command_record(Command(thrust_n=thrust), pp)
    out, prev = [], None
    for k in range(n_steps):
        q_m, valid, _ = st.measure(plant.q_bi, None)
        meas = grs.measure(np.array([plant.x1[0:6], plant.x1[6:12]]))
        out.append((plant.q_bi.copy(), sensor_frame(k, q_m, valid, meas, mosa.measure(plant.alpha),
                                                  stp.sigma_rad), prev))
        prev = cmd
        plant.step(c)
    return p, out


def feed(p, data, name, tweak=None, q_ref=Q0):
    """Run estimator ``name`` on recorded data; ``tweak(k, frame)`` may corrupt a copy of the
    frame, or return a replacement frame. Returns (estimates (None before the first),
    attitude errors (nan when none), log, estimator)."""
    est = make_estimator(p, DT, name)
    log, ests, errs = [], [], []
    for k, (q_true, arr, cmd) in enumerate(data):
        fr = arr.copy()[0]
        if tweak is not None:
            fr = tweak(k, fr) or fr
        e = est.step(k, samples_of(fr), None if cmd is None else command_of(cmd[0]), R_I, log,
                     q_ref)
        ests.append(e)
        errs.append(np.full(3, np.nan) if e is None else Q.to_rotvec(Q.mul(Q.conj(q_true), e.q)))
    return ests, np.array(errs), log, est


def sane(ests):
    """Every estimate finite, unit, with a finite covariance."""
    for e in ests:
        if e is None:
            continue
        assert np.all(np.isfinite(e.q)) and abs(np.linalg.norm(e.q) - 1.0) < 1e-12
        assert np.all(np.isfinite(e.omega)) and math.isfinite(e.alpha)
        assert np.all(np.isfinite(e.tm_x)) and np.all(np.isfinite(e.p_att))


@pytest.fixture(scope='module')
def nominal():
    """300 steps of the nominal configuration, seed 4."""
    return record(4, 300)


# ----------------------------------------------------------------------------- bad input
BAD_Q = {'nan': (np.nan, 0.0, 0.0, 1.0), 'nonunit': (0.1, 0.2, 0.3, 1.4),
         'zero': (0.0, 0.0, 0.0, 0.0), 'inf': (np.inf, 0.0, 0.0, 1.0)}
BAD_CASES = [(n, b) for n in NAMES for b in sorted(BAD_Q)]
WHY = {'nan': 'not finite', 'nonunit': 'not unit', 'zero': 'not unit', 'inf': 'not finite'}
OUTAGE = range(100, 200)


@pytest.mark.parametrize('name,bad', BAD_CASES)
def test_bad_star_tracker_quaternions_are_rejected_and_logged(nominal, name, bad):
    """100 consecutive corrupt star tracker quaternions (10 s): each one rejected, counted
    and logged with its reason; the estimator keeps going on the other sensors and its
    model, never outputs a non-finite or non-unit quaternion, stays within its attitude
    accuracy, and converges again once the star tracker is back.

    Bounds: the filters have converged to ~3e-6 at 10 s (their initial sigma is 3e-5) and
    their rate error grows the attitude error by ~1e-6 over the outage (measured: 4.4e-6 at
    most): 1e-5. The raw star tracker holds its last sample (one 6.3e-6 per-axis noise
    draw, < 4 sigma norm) and cannot do better."""
    p, data = nominal

    def tweak(k, fr):
        if k in OUTAGE:
            fr['star_tracker']['q_bi_meas'] = BAD_Q[bad]
    ests, err, log, est = feed(p, data, name, tweak)
    sane(ests)
    assert all(e is not None for e in ests)
    assert est.rejected == {'star_tracker': len(OUTAGE)}
    assert len(log) == len(OUTAGE)
    assert all(line.startswith('rejected star_tracker sample') and WHY[bad] in line for line in log)
    n = np.linalg.norm(err, axis=1)
    if name == 'star_tracker':
        held = [e.q for e in ests[OUTAGE.start:OUTAGE.stop]]
        assert all(np.array_equal(q, held[0]) for q in held)          # the last valid sample
        assert n[OUTAGE.start:OUTAGE.stop].max() < 4 * 6.3e-6 * math.sqrt(3)
    else:
        assert n[OUTAGE.start:OUTAGE.stop].max() < 1e-5
        # really propagating: the attitude covariance grows without star tracker updates
        p0 = np.trace(ests[OUTAGE.start].p_att)
        p1 = np.trace(ests[OUTAGE.stop - 1].p_att)
        assert p1 > 1.05 * p0, (p0, p1)
        assert n[250:].max() < 5e-6


@pytest.mark.parametrize('name', NAMES)
def test_a_star_tracker_flagged_invalid_is_not_used(nominal, name):
    """The flag is authoritative: a sample flagged invalid (here carrying a quaternion 30 deg
    off) never enters the estimate."""
    p, data = nominal
    wrong = Q.from_rotvec(np.array([0.0, 0.0, math.radians(30.0)]))

    def tweak(k, fr):
        if k in OUTAGE:
            q = Q.mul(quat(fr['star_tracker']['q_bi_meas']), wrong)
            fr['star_tracker']['q_bi_meas'] = (q[1], q[2], q[3], q[0])
            fr['star_tracker']['valid'] = False
    ests, err, log, est = feed(p, data, name, tweak)
    sane(ests)
    n = np.linalg.norm(err, axis=1)
    assert n[OUTAGE.start:OUTAGE.stop].max() < (1e-5 if name != 'star_tracker' else 4e-5)
    assert est.rejected.get('star_tracker', 0) == 0     # not a rejection: an absent sample


@pytest.mark.parametrize('name', ['mekf', 'star_tracker'])
def test_a_star_tracker_flagged_invalid_is_counted_and_logged_once(nominal, name):
    """An outage flagged by the sensor is an absent sample: counted, logged when it begins
    and when it ends (not every sample), never a rejection."""
    p, data = nominal

    def tweak(k, fr):
        if k in OUTAGE:
            fr['star_tracker']['valid'] = False
    _, _, log, est = feed(p, data, name, tweak)
    assert est.absent == {'star_tracker': len(OUTAGE)}
    assert est.rejected.get('star_tracker', 0) == 0
    assert len(log) == 2, log
    assert f'star_tracker flagged invalid from step {OUTAGE.start}' in log[0]
    assert f'valid again at step {OUTAGE.stop} after {len(OUTAGE)} invalid samples' in log[1]


@pytest.mark.parametrize('sensor', ['grs', 'mosa_angle'])
@pytest.mark.parametrize('name', NAMES)
def test_non_finite_grs_and_mosa_samples_are_rejected_and_logged(nominal, name, sensor):
    """The MEKF drops those rows of its update; the baselines' alpha-beta trackers coast."""
    p, data = nominal

    def tweak(k, fr):
        if k in OUTAGE:
            if sensor == 'grs':
                fr['grs']['tm'][1]['phi_h_rad'] = (0.0, np.nan, 0.0)
            else:
                fr['mosa_angle']['alpha_mosa2_rad'] = np.inf
    ests, err, log, est = feed(p, data, name, tweak)
    sane(ests)
    assert est.rejected == {sensor: len(OUTAGE)}
    why = 'GRS readout not finite' if sensor == 'grs' else 'MOSA2 angle not finite'
    assert len(log) == len(OUTAGE) and all(f'rejected {sensor} sample' in s and why in s for s in log)
    for e in ests[OUTAGE.start:OUTAGE.stop]:
        assert np.all(np.isfinite(e.tm_x)) and math.isfinite(e.alpha)
    # the MOSA2 angle estimate carries on (tracker or filter) within the sensor accuracy
    # scale (per-sample sigma 2.2e-7, the angle constant here)
    truth = data[150][1][0]['mosa_angle']['alpha_mosa2_rad']
    assert abs(ests[150].alpha - truth) < 5e-6


@pytest.mark.parametrize('name', NAMES)
def test_no_estimate_is_built_before_a_valid_star_tracker_sample(nominal, name):
    """The first 20 samples corrupt: no estimate at all (None) rather than one built from
    them; the first valid sample starts the estimator at star-tracker accuracy."""
    p, data = nominal

    def tweak(k, fr):
        if k < 20:
            fr['star_tracker']['q_bi_meas'] = BAD_Q['nan'] if k % 2 else BAD_Q['nonunit']
    ests, err, log, est = feed(p, data[:60], name, tweak)
    assert all(e is None for e in ests[:20]) and all(e is not None for e in ests[20:])
    assert len(log) == 20
    sane(ests)
    assert np.linalg.norm(err[20]) < 4 * 6.3e-6 * math.sqrt(3)


@pytest.mark.parametrize('name', NAMES)
def test_a_repeated_or_out_of_order_frame_is_rejected_and_logged(nominal, name):
    p, data = nominal
    est = make_estimator(p, DT, name)
    log = []
    for k in range(50):
        cmd = data[k][2]
        est.step(k, samples_of(data[k][1][0]), None if cmd is None else command_of(cmd[0]), R_I,
                 log, Q0)
    n = len(log)
    est.step(50, samples_of(data[49][1][0]), None, R_I, log, Q0)      # frame of step 49 again
    est.step(49, samples_of(data[49][1][0]), None, R_I, log, Q0)      # step going backwards
    assert len(log) == n + 2
    assert 'its step field is 49' in log[-2] and 'processed already' in log[-1]
    assert est.rejected['frame'] == 2


@pytest.mark.parametrize('name', NAMES)
def test_a_repeated_frame_does_not_break_the_estimate(nominal, name):
    """Frames of step 99 delivered again for steps 100-109 (a stuck sensor bus): each is
    rejected (its step field) and the estimator propagates over those steps without
    measurements; the estimate stays sane and accurate, and every later sample is used."""
    p, data = nominal

    def tweak(k, fr):
        if 100 <= k < 110:
            return data[99][1].copy()[0]
    ests, err, log, est = feed(p, data[:200], name, tweak)
    sane(ests)
    assert est.rejected == {'frame': 10} and len(log) == 10, log[:12]
    lim = 1e-5 if name != 'star_tracker' else 4e-5
    assert np.linalg.norm(err[100:200], axis=1).max() < lim


# ----------------------------------------------------------------------------- accuracy
def mean_abs(err, start):
    return float(np.abs(err[start:]).mean())


def test_the_star_tracker_only_filters_converge():
    """Nominal configuration, 100 s: the star-tracker-only KF and the small-angle filter
    average the star tracker down by far more than its own noise (measured ratios 0.06 and
    0.10 on seed 41; required < 0.25) and their error keeps decreasing after the start."""
    p, data = record(41, 1000)
    res = {n: feed(p, data, n) for n in NAMES}
    raw = mean_abs(res['star_tracker'][1], 0)
    assert raw == pytest.approx(5.0e-6, rel=0.1)       # the star tracker's mean |error| per axis
    for n in ('st_kf', 'small_angle', 'mekf'):
        err = res[n][1]
        sane(res[n][0])
        assert mean_abs(err, 500) < 0.25 * raw, (n, mean_abs(err, 500) / raw)
        assert mean_abs(err, 500) < 0.5 * float(np.abs(err[:50]).mean())


def test_the_mekf_beats_the_star_tracker_only_filter_and_near_q0_is_the_small_angle_one():
    """The inertial sensors (GRS: TM angles relative to the housing, i.e. the SC's rotation
    relative to free-falling masses) let the MEKF track attitude motion that the
    star-tracker-only filter can only average. Shown where that motion dominates: thruster
    noise 1e-4 N/rtHz (1000 x nominal, in the truth and in the knowledge: every filter is told).
    At nominal noise the motion is predictable for ~300 s and the separation needs longer
    runs (test_mekf.test_mekf_fuses_the_inertial_sensors, 300 s). Three seeds, 100 s each,
    mean |error| over the second half: the MEKF below st_kf on every seed, < 0.5 of it on the
    ensemble. The small-angle filter is the MEKF with the attitude linearised about q0: at
    q0 (here the attitude stays within ~1e-4 rad of it) the two agree to 1 %."""
    tot = {n: 0.0 for n in NAMES[:3]}
    for seed in (21, 23, 25):
        p, data = record(seed, 1000, **{'spacecraft.thrusters.noise_asd_n': 1e-4,
                                        'onboard.spacecraft.thrusters.noise_asd_n': 1e-4})
        e = {n: mean_abs(feed(p, data, n)[1], 500) for n in NAMES[:3]}
        assert e['mekf'] < e['st_kf'], (seed, e)
        assert e['small_angle'] == pytest.approx(e['mekf'], rel=0.01), (seed, e)
        for n in tot:
            tot[n] += e[n]
    assert tot['mekf'] < 0.5 * tot['st_kf'], tot


# ----------------------------------------------------------------------------- large angles
@pytest.mark.parametrize('deg', [30.0, 60.0])
def test_far_from_the_nominal_attitude_the_mekf_converges_the_small_angle_filter_does_not(deg):
    """The spacecraft tens of degrees away from the nominal attitude the small-angle filter
    linearises about (the guidance reference, e.g. before pre-pointing): the MEKF is global
    and converges as usual; the pseudo-linear filter of ref. [12] maps the measurement to
    angles as 2 vec(q0* q) = 2 sin(a/2) and back as 2 atan(sin(a/2)), so it settles on a
    wrong attitude, off by exactly a - 2 atan(sin(a/2)) (0.0171 rad at 30 deg, 0.120 at
    60 deg)."""
    a = math.radians(deg)
    axis = np.array([0.48, -0.6, 0.64])
    q_true0 = Q.mul(Q0, Q.from_rotvec(a * axis))
    p, data = record(8, 300, q0=q_true0)
    _, em, _, _ = feed(p, data, 'mekf', q_ref=Q0)
    _, es, _, _ = feed(p, data, 'small_angle', q_ref=Q0)
    assert np.linalg.norm(em[200:], axis=1).max() < 3e-6
    assert mean_abs(em, 200) < 1e-6
    bias = a - 2 * math.atan(math.sin(a / 2))
    ns = np.linalg.norm(es[200:], axis=1)
    assert np.all(ns == pytest.approx(bias, rel=0.01)), (ns.min(), ns.max(), bias)


@pytest.mark.parametrize('name', ['mekf', 'st_kf'])
def test_the_filter_recovers_from_a_large_initial_attitude_error(nominal, name):
    """Initial attitude estimate ~31 deg off (a false star identification on the first
    sample): a global filter must come back to the truth within the run (30 s)."""
    p, data = nominal
    wrong = Q.from_rotvec(np.array([0.3, -0.4, 0.2]))

    def tweak(k, fr):
        if k == 0:
            q = Q.mul(quat(fr['star_tracker']['q_bi_meas']), wrong)
            fr['star_tracker']['q_bi_meas'] = (q[1], q[2], q[3], q[0])
    ests, err, log, est = feed(p, data, name, tweak)
    sane(ests)
    assert np.linalg.norm(err[0]) > 0.5                # it did start 31 deg off
    assert np.linalg.norm(err[-1]) < 1e-5, (np.linalg.norm(err[-1]), len(log))


def test_estimator_codes_match_the_message_constants():
    """make_estimator: every name builds its class, reports the NavSolution code, and an
    unknown name is a configuration error."""
    from gw_dynamics.framework.params import ConfigError
    msg = {'mekf': 0, 'star_tracker': 1, 'st_kf': 2, 'small_angle': 3}   # NavSolution.msg
    p = params()
    for n in NAMES:
        assert make_estimator(p, DT, n).code == msg[n] == ESTIMATORS[n]
    with pytest.raises(ConfigError):
        make_estimator(p, DT, 'ukf')


def test_compiled_star_tracker_filter_steps_are_the_textbook_formulas():
    """stkf_jit against the formulas in numpy: the rigid-body step with the unknown torque,
    eq 38's covariance with F = [[-[w x], E/2, 0], [0, 0, J^-1], [0, 0, 0]], the gate and the
    Joseph update with the multiplicative reset."""
    from gw_navigation import stkf_jit as SJ
    rng = np.random.default_rng(5)
    j = np.diag([450.0, 455.0, 448.0]) + np.array([[0, 2.0, -1.0], [2.0, 0, 0.5], [-1.0, 0.5, 0]])
    jinv = np.linalg.inv(j)
    q = Q.normalize(rng.normal(size=4))
    w, td, tq = rng.normal(size=3) * 1e-4, rng.normal(size=3) * 1e-7, rng.normal(size=3) * 1e-6
    a = rng.normal(size=(9, 9))
    P = a @ a.T * 1e-14 + np.eye(9) * 1e-16
    s_k = np.diag([1e-20, 2e-20, 3e-20])
    qd = np.diag(rng.uniform(0, 1e-20, 9))
    q1, w1, P1 = SJ.predict(q, w, td, P, jinv, j, tq, s_k, qd, DT)
    w_ref = w + jinv @ (tq + td - np.cross(w, j @ w)) * DT
    q_ref = Q.normalize(Q.mul(q, Q.from_rotvec(0.5 * (w + w_ref) * DT)))
    np.testing.assert_allclose(w1, w_ref, rtol=1e-14, atol=1e-20)
    np.testing.assert_allclose(q1, q_ref, rtol=0, atol=1e-15)
    F = np.zeros((9, 9))
    F[0:3, 0:3] = -Q.skew(w_ref)
    F[0:3, 3:6] = 0.5 * np.eye(3)
    F[3:6, 6:9] = jinv
    G = np.zeros((9, 3))
    G[3:6] = np.eye(3)
    Fs, Gs = np.eye(9) + F * DT, G * DT + 0.5 * F @ G * DT * DT
    np.testing.assert_allclose(P1, Fs @ P @ Fs.T + Gs @ s_k @ Gs.T + qd, rtol=1e-12,
                               atol=1e-12 * np.abs(P1).max())
    e = rng.normal(size=3) * 1e-6
    sig2 = (3.1e-6) ** 2
    H = np.zeros((3, 9))
    H[:, 0:3] = np.eye(3)
    S = H @ P1 @ H.T + sig2 * np.eye(3)
    assert SJ.gate(P1, e, sig2) == pytest.approx(float(e @ np.linalg.solve(S, e)), rel=1e-12)
    K = P1 @ H.T @ np.linalg.inv(S)
    IKH = np.eye(9) - K @ H
    q2, w2, td2, P2 = SJ.update(q1, w1, td, P1, e, sig2)
    dx = K @ e
    np.testing.assert_allclose(P2, IKH @ P1 @ IKH.T + sig2 * K @ K.T, rtol=1e-10,
                               atol=1e-12 * np.abs(P2).max())
    np.testing.assert_allclose(w2, w1 + dx[3:6], rtol=1e-12, atol=1e-22)
    np.testing.assert_allclose(td2, td + dx[6:9], rtol=1e-12, atol=1e-22)
    np.testing.assert_allclose(q2, Q.normalize(Q.mul(q1, np.array([1.0, *dx[0:3]]))), rtol=0,
                               atol=1e-15)


def test_measurements_check_the_typed_samples():
    """The estimators' input is typed (Samples): an absent sample (None) is no rejection, a
    non-unit quaternion, a non-finite readout or angle is rejected with its reason, a good
    quaternion comes back normalised."""
    from gw_navigation.estimators import Samples, measurements
    q = np.array([1.0, 1e-9, 0.0, 0.0])
    tm = np.zeros(12)
    assert measurements(Samples(4)) == (None, None, None, {})
    q_m, tm_m, a_m, why = measurements(Samples(4, q, tm, 1e-3))
    assert why == {} and abs(np.linalg.norm(q_m) - 1) < 1e-15 and tm_m is tm and a_m == 1e-3
    bad_tm = tm.copy()
    bad_tm[5] = np.nan
    q_m, tm_m, a_m, why = measurements(Samples(4, 1.3 * q, bad_tm, math.inf))
    assert (q_m, tm_m, a_m) == (None, None, None)
    assert sorted(why) == ['grs', 'mosa_angle', 'star_tracker'] and 'unit' in why['star_tracker']


def test_samples_of_a_frame_record_follow_the_valid_flags(nominal):
    p, data = nominal
    fr = data[30][1].copy()[0]
    s = samples_of(fr)
    assert s.step == 30 and s.q_bi_st.shape == (4,) and s.tm.shape == (12,)
    q = fr['star_tracker']['q_bi_meas']
    assert s.q_bi_st.tolist() == [q['w'], q['x'], q['y'], q['z']]          # (w, x, y, z)
    assert s.tm.tolist() == [float(v) for tm in fr['grs']['tm'] for v in (*tm['r_h_m'],
                                                                         *tm['phi_h_rad'])]
    assert s.alpha_mosa2_rad == fr['mosa_angle']['alpha_mosa2_rad']
    fr['star_tracker']['valid'] = False
    fr['grs']['valid'] = False
    fr['mosa_angle']['valid'] = False
    assert samples_of(fr) == type(s)(30)


def test_the_mekf_re_initialises_a_test_mass_that_lost_the_readout(nominal):
    """A test mass estimate pulled beyond the gate (an unmodelled force acted: a thruster
    fault before its isolation): its channel's samples are refused on their own (the other
    test mass's still fused); after ``reinit_after_rejections`` in a row it starts again
    from the readout (logged, counted) and the attitude stays fine, unless the readout sits
    at its full scale (a saturated channel is never adopted). ``accommodate`` (what the FDIR
    calls when it isolates a thruster) restarts the test masses at once and reopens the
    attitude and rate."""
    p, data = nominal
    n = p['navigation']['mekf']['reinit_after_rejections']
    for railed in (False, True):
        est = make_estimator(p, DT, 'mekf')
        log = []
        for k, (q_true, arr, cmd) in enumerate(data):
            fr = arr.copy()[0]
            if k == 150:
                est.f.x1[0] += 2e-6                    # TM1 x off by 2 um (readout: ~4 nm)
            if railed and k >= 150:
                fr['grs']['tm'][0]['r_h_m'] = (1e-4, 0.0, 0.0)   # at the 100 um full scale
            e = est.step(k, samples_of(fr), None if cmd is None else command_of(cmd[0]),
                         R_I, log, Q0)
        assert 'grs' not in est.rejected and 'grs_tm2' not in est.rejected
        if not railed:
            assert est.tm_reinits == 1 and est.rejected['grs_tm1'] == n
            assert any('its estimate re-initialised from it' in m for m in log)
            tm1 = np.array(data[-1][1][0]['grs']['tm'][0]['r_h_m'])
            assert abs(e.tm_x[0] - tm1[0]) < 1e-7
        else:
            assert est.tm_reinits == 0 and est.rejected['grs_tm1'] == len(data) - 150
            assert any('at its full scale: not adopted' in m for m in log)
        assert np.linalg.norm(Q.to_rotvec(Q.mul(Q.conj(data[-1][0]), e.q))) < 1e-5
    # the FDIR's accommodation: the test masses restarted, the attitude and rate reopened
    f = est.f
    f.P[12:15, 12:15] = np.eye(3) * 1e-20
    tm = np.array(data[-1][1][0]['grs']['tm'].tolist(), dtype=float).reshape(12)
    tm[0:6] = np.nan                                # TM1's channel out: TM2 only
    x_tm1 = f.x1[0:6].copy()
    est.accommodate(tm, log)
    assert f.P[12, 12] == (est._cfg.init_att_rad / 2.0) ** 2
    assert f.P[0, 12] == 0.0 and f.P[28, 28] == est._cfg.init_rate_radps ** 2
    assert f.P[12, 13] == 0.0 and f.P[28, 29] == 0.0          # a diagonal block, no more
    assert (f.x1[0:6] == x_tm1).all() and (f.x1[6:9] == tm[6:9]).all()
    np.testing.assert_array_equal(f.x1[9:12], tm[9:12] - f.xd[9:12])   # less the drift
    assert f.P[22, 22] == est._cfg.accommodate_tm_vel ** 2


@pytest.mark.parametrize('name', NAMES)
@pytest.mark.parametrize('out', [0, 1])
def test_one_test_mass_channel_out_the_other_is_used(nominal, name, out):
    """A test mass's GRS channel flagged out (a dropout) for 100 steps: no rejection, its
    estimate coasts on the model (MEKF) or its tracker (baselines), finite, the other's
    rows fused as usual; the attitude stays within the nominal's accuracy; its values in
    the frame (whatever the channel left there) are never used."""
    p, data = nominal

    def tweak(k, fr):
        if k in OUTAGE:
            fr['grs']['tm_out'][out] = True
            fr['grs']['tm'][out]['r_h_m'] = (np.nan, 1.0, -1.0)     # garbage: not looked at
    ests, err, log, est = feed(p, data, name, tweak)
    sane(ests)
    assert sum(est.rejected.values()) == 0, est.rejected
    _, err0, _, _ = feed(p, data, name)
    assert np.max(np.linalg.norm(err[250:], axis=1)) < 2 * np.max(np.linalg.norm(err0[250:], axis=1)) + 1e-7
    if name in ('mekf', 'small_angle'):
        # the channel's estimate moved on the model alone: still near the truth it left
        tm_true = np.array(data[199][1][0]['grs']['tm'][out]['r_h_m'])
        assert np.max(np.abs(ests[199].tm_x[6 * out:6 * out + 3] - tm_true)) < 1e-7


def test_measurements_with_one_test_mass_out():
    from gw_navigation.estimators import Samples, measurements
    tm = np.arange(12, dtype=float)
    tm[2] = np.nan                                # in TM1's rows: out, so not looked at
    _, got, _, why = measurements(Samples(4, None, tm, None, tm_out=(True, False)))
    assert why == {} and np.isnan(got[0:6]).all() and (got[6:12] == tm[6:12]).all()
    assert measurements(Samples(4, None, tm, None, tm_out=(False, True)))[3] == \
        {'grs': measurements(Samples(4, None, tm, None))[3]['grs']}   # NaN in a used row
    assert measurements(Samples(4, None, np.zeros(12), None, tm_out=(True, True)))[1] is None


def test_a_channel_back_after_the_whole_unit_was_out_restarts_too(nominal):
    """Both channels out together (the unit flagged invalid): when they are back each
    restarts from its readout, as after one channel's outage."""
    p, data = nominal
    for whole in (True, False):
        def tweak(k, fr):
            if 100 <= k < 150:
                if whole:
                    fr['grs']['valid'] = False
                else:
                    fr['grs']['tm_out'][0] = True
        _, err, log, est = feed(p, data, 'mekf', tweak)
        assert est.tm_reinits == (2 if whole else 1), (whole, log)
        assert sum('re-initialised from its readout: its channel is back' in m for m in log) == \
            (2 if whole else 1)
