"""The on-board FDIR monitors (gw_navigation.fdir) on crafted sample streams: each fault
kind detected within its latency and recovered; nominal noise (and noise at the top of the
dispersed range) never raises anything."""
import math

import numpy as np
import pytest

from gw_dynamics.framework import quaternion as Q
from gw_navigation import fdir as F

DT = 0.1
SIGMA = 6.3e-6


def params(**kw):
    d = dict(sigma_rad=SIGMA, window=100, mean_sigma=8.0, var_ratio=9.0, frozen_after=3,
             arm_after_s=20.0, rearm_s=10.0, max_isolation_s=120.0)
    d.update(kw)
    return F.StMonitorParams(**d)


Q0 = Q.normalize(np.array([0.9, 0.1, -0.3, 0.2]))


def stream(n, rng, scale=1.0, bias=None, frozen=None, invalid=None, k0=0):
    """Star tracker samples about Q0 (which the estimate predicts exactly)."""
    out = []
    for k in range(k0, k0 + n):
        q = Q.mul(Q0, Q.from_rotvec(rng.normal(0.0, SIGMA * scale(k) if callable(scale)
                                               else SIGMA * scale, 3)))
        if bias is not None and bias[0] <= k < bias[1]:
            q = Q.mul(q, Q.from_rotvec(np.asarray(bias[2])))
        if frozen is not None and frozen[0] <= k < frozen[1]:
            q = out[frozen[0] - k0 - 1]
        if invalid is not None and invalid[0] <= k < invalid[1]:
            q = None
        out.append(q)
    return out


def run(samples, p=None):
    m = F.StarTrackerMonitor(p or params(), DT)
    used, events = [], []
    for k, q in enumerate(samples):
        use, ev = m.check(k, q, Q0)
        used.append(use)
        events += ev
    return used, events


@pytest.mark.parametrize('scale', [1.0, 1.6])
def test_nominal_noise_raises_nothing(scale):
    """An hour of samples at the datasheet's noise, and at 1.6x it (3 sigma of the 20 %
    noise dispersion): no event, every sample used."""
    used, events = run(stream(36000, np.random.default_rng(1), scale=scale))
    assert events == [] and all(used)


def test_a_bias_jump_is_isolated_within_seconds_and_readmitted_after_it():
    b = [30e-6, 0.0, 0.0]                                   # 30 urad, ~5 sigma of one sample
    used, events = run(stream(3000, np.random.default_rng(2), bias=(1000, 1600, b)))
    iso = [e for e in events if e.kind == F.ISOLATED]
    rec = [e for e in events if e.kind == F.RECOVERED]
    assert len(iso) == 1 and iso[0].check == 'innovation_mean' and iso[0].action == 'exclude'
    assert 1000 <= iso[0].step <= 1000 + 30                     # within 3 s
    assert len(rec) == 1 and rec[0].check == 'consistent' and 1600 <= rec[0].step <= 1600 + 110
    assert not any(used[iso[0].step:1600]) and all(used[rec[0].step:])
    assert all(used[:iso[0].step])


def test_noise_ten_times_the_datasheet_is_isolated_by_the_variance_check():
    used, events = run(stream(3000, np.random.default_rng(3),
                              scale=lambda k: 10.0 if 1000 <= k < 1500 else 1.0))
    iso = [e for e in events if e.kind == F.ISOLATED]
    assert len(iso) == 1 and iso[0].check == 'innovation_variance' and iso[0].value > 9.0
    assert 1000 <= iso[0].step <= 1000 + 20
    rec = [e for e in events if e.kind == F.RECOVERED]
    assert len(rec) == 1 and 1500 <= rec[0].step <= 1500 + 110


def test_a_frozen_tracker_is_isolated_at_its_third_repeat_and_readmitted_when_it_moves():
    used, events = run(stream(1200, np.random.default_rng(4), frozen=(500, 700)))
    assert [(e.step, e.kind, e.check) for e in events] == [
        (501, F.ISOLATED, 'frozen'), (700, F.RECOVERED, 'frozen')]
    assert all(used[:501]) and not any(used[501:700]) and all(used[700:])


def test_an_outage_is_detected_at_once_and_recovered_at_the_first_valid_sample():
    used, events = run(stream(1000, np.random.default_rng(5), invalid=(300, 400)))
    assert [(e.step, e.kind, e.check, e.action) for e in events] == [
        (300, F.DETECTED, 'flagged_invalid', 'coast'), (400, F.RECOVERED, 'flagged_invalid', 'readmit')]
    assert not any(used[300:400]) and all(used[400:])


def test_nothing_is_tested_before_it_is_armed():
    """A converging estimate (large innovations in the first seconds) raises nothing before
    arm_after_s; a bias present from the start is caught once armed."""
    b = [1e-4, 0.0, 0.0]
    used, events = run(stream(600, np.random.default_rng(6), bias=(0, 600, b)), params(arm_after_s=20.0))
    assert all(used[:299])
    iso = [e for e in events if e.kind == F.ISOLATED]
    assert len(iso) == 1 and iso[0].step == 299              # armed at 200, its first full window


def test_a_lasting_inconsistency_is_readmitted_after_the_timeout():
    b = [5e-5, 0.0, 0.0]
    used, events = run(stream(3000, np.random.default_rng(7), bias=(300, 3000, b)),
                       params(max_isolation_s=60.0, rearm_s=1000.0))
    rec = [e for e in events if e.kind == F.RECOVERED]
    iso = [e for e in events if e.kind == F.ISOLATED]
    assert rec and rec[0].check == 'timeout' and rec[0].step - iso[0].step == pytest.approx(600, abs=1)


def test_innovation_and_prediction():
    w = np.array([1e-3, -2e-3, 5e-4])
    q1 = np.array(F.predicted(Q0, w, 0.1))
    np.testing.assert_allclose(q1, Q.normalize(Q.mul(Q0, Q.from_rotvec(w * 0.1))), rtol=0, atol=1e-15)
    np.testing.assert_allclose(F.predicted(Q0, w * 1e-9, 0.1),          # the small-angle series
                               Q.normalize(Q.mul(Q0, Q.from_rotvec(w * 1e-10))), rtol=0, atol=1e-15)
    # 2 sin(a/2) n = a n (1 - a^2/24): 2e-9 relative at these angles
    np.testing.assert_allclose(F.innovation(Q0, q1), w * 0.1, rtol=1e-8, atol=1e-15)
    np.testing.assert_allclose(F.innovation(q1, -q1), 0.0, atol=1e-15)      # q and -q
    # against the quaternion helpers
    q2 = Q.mul(q1, Q.from_rotvec(np.array([3e-5, -1e-5, 2e-5])))
    dq = Q.mul(Q.conj(q1), q2)
    np.testing.assert_allclose(F.innovation(q1, q2), 2.0 * dq[1:], rtol=1e-12, atol=1e-18)


def test_the_running_window_is_the_plain_statistics():
    rng = np.random.default_rng(11)
    w = F._Window(50)
    xs = rng.normal(0.0, 1e-5, (437, 3)) + np.array([2e-6, 0.0, -1e-6])
    for i, x in enumerate(xs):
        w.append(tuple(x))
        a = xs[max(0, i - 49):i + 1]
        m, v = w.stats(1e-5)
        assert len(w) == len(a)
        assert m == pytest.approx(np.max(np.abs(a.mean(axis=0))) / (1e-5 / math.sqrt(len(a))), rel=1e-9)
        assert v == pytest.approx((a * a).mean() / 1e-10, rel=1e-9)
    w.clear()
    assert len(w) == 0


def test_flag_monitor():
    m = F.FlagMonitor('mosa_angle')
    got = [e for k, v in enumerate([True, False, False, True, True, False]) for e in m.check(k, v)]
    assert [(e.step, e.kind) for e in got] == [(1, F.DETECTED), (3, F.RECOVERED), (5, F.DETECTED)]
    assert all(e.unit == 'mosa_angle' and e.check == 'flagged_invalid' for e in got)


# ---------------------------------------------------------------- PAAM
PAAM_SIGMA = 2.2e-8


def _paam_monitor(**kw):
    return F.PaamMonitor('paam_1', F.PaamMonitorParams(**dict(dict(sigma_rad=PAAM_SIGMA), **kw)))


def test_a_stuck_paam_is_isolated_at_its_third_sample_off_and_recovered_once_it_follows():
    rng = np.random.default_rng(3)
    mon = _paam_monitor()
    cmd = np.array([2.0e-6, 1.7e-6])
    got = []
    for k in range(400):
        sits = np.zeros(2) if 100 <= k < 200 else cmd          # jammed at its zero
        meas = sits + rng.normal(0.0, PAAM_SIGMA, 2)
        got += mon.check(k, meas, cmd)
    assert [(e.step, e.kind, e.check, e.action) for e in got] == [
        (102, F.ISOLATED, 'command_response', 'none'), (209, F.RECOVERED, 'command_followed', 'none')]
    assert got[0].value == pytest.approx(2.0e-6 / PAAM_SIGMA, rel=0.05)    # in sigma
    assert got[1].value < 6.0
    # no readback or no command yet: nothing to judge
    assert mon.check(400, None, cmd) == [] and mon.check(401, cmd, None) == []


def test_paam_readback_noise_and_a_few_outliers_raise_nothing():
    """Readback noise of the datasheet's level over a whole 4000 s run of one bench's two
    axes at 10 Hz: never isolated at the default 6 sigma; twice that noise (an off-nominal
    unit) needs the threshold doubled, and then is not isolated either; two samples off in a
    row (a glitch) are not a stuck mechanism."""
    rng = np.random.default_rng(4)
    cmd = np.array([2.0e-6, -1.7e-6])
    for scale in (1.0, 2.0):
        mon = _paam_monitor(n_sigma=12.0 if scale == 2.0 else 6.0)
        for k in range(40_000):
            assert mon.check(k, cmd + rng.normal(0.0, scale * PAAM_SIGMA, 2), cmd) == [], (scale, k)
    mon = _paam_monitor()
    seq = [cmd, cmd + 1e-6, cmd + 1e-6, cmd, cmd + 1e-6, cmd]
    assert [e for k, m in enumerate(seq) for e in mon.check(k, m, cmd)] == []


def test_a_paam_command_that_moves_is_followed_not_detected():
    """The check compares with the command whatever it is: a command sweeping the whole
    range (acquisition offsets, a new point-ahead angle) raises nothing while the mechanism
    follows."""
    rng = np.random.default_rng(5)
    mon = _paam_monitor()
    for k in range(2000):
        cmd = 5e-5 * np.array([math.sin(k / 50.0), math.cos(k / 70.0)])
        assert mon.check(k, cmd + rng.normal(0.0, PAAM_SIGMA, 2), cmd) == []


# ---------------------------------------------------------------- thrusters

def test_curvature_weights_give_the_second_derivative_of_any_quadratic():
    w = F.curvature_weights(100, 0.1)
    t = np.arange(100) * 0.1
    for c0, c1, c2 in ((0.0, 0.0, 1.0), (3.0, -2.0, 0.5), (1e3, 1e2, -7e-9)):
        assert abs(w @ (c0 + c1 * t + 0.5 * c2 * t * t) - c2) <= 1e-9 * max(1.0, abs(c0), abs(c1))


def _onboard_thrusters():
    """The monitor on the on-board layout, mass, inertia and TM1 housing."""
    from gw_dynamics.framework.params import load_node_params
    from gw_dynamics.runner.spec import config_files
    return F.ThrusterMonitor.from_params(
        load_node_params(config_files(), '/sc_a/navigation', {}), 0.1)


def _thruster_run(fault=None, duration_s=1500.0, seed=3, srp_ramp_n=0.0, gap=None,
                  sigma_m=4e-9, cmd_step=None, nan_at=None, push=None):
    """TM1 in its housing under the wrench the thrusters really give (the command's, with a
    thruster fault ``fault`` = (thruster 0-11, kind, value, from_s, to_s)), the solar
    pressure (``srp_ramp_n``: its change over the run) and the SC's rotation at the housing's
    offset, read through a GRS with white noise; the monitor sees the readout and the
    wrench the command intends, and acts as DFACS would (an isolated thruster commanded off,
    the intended wrench counting its believed output). ``cmd_step``: (t_s, force, torque)
    added to the command from t_s (the SC follows it); ``push``: (t_s, force) an external
    force from t_s (to an optional third element) no thruster gives. Returns the events and
    the monitor."""
    dt = 0.1
    mon = _onboard_thrusters()
    B, m, h1 = mon.B, mon.m, mon.h1
    rng = np.random.default_rng(seed)
    x, v = np.zeros(3), np.zeros(3)
    srp0 = np.array([4e-5, -1e-5, 2e-6])
    bias = np.full(12, 5e-5)
    pinv = np.linalg.pinv(B)
    events = []
    for k in range(int(duration_s / dt)):
        t = k * dt
        srp = srp0 * (1.0 + srp_ramp_n / np.linalg.norm(srp0) * t / duration_s)
        w = np.concatenate([-srp0 + 2e-7 * np.array([np.sin(t / 30.0), np.cos(t / 50.0), 0.0]),
                            1e-7 * np.array([0.0, np.sin(t / 40.0), 0.0])])
        if cmd_step is not None and t >= cmd_step[0]:
            w = w + np.concatenate([cmd_step[1], cmd_step[2]])
        if mon.ok.all():
            cmd = bias + pinv @ w
        else:                                        # DFACS: isolated thrusters off, the
            ok = mon.ok                              # others give the rest of the request
            fixed = B[:, ~ok] @ mon.out_n[~ok]
            cmd = np.zeros(12)
            cmd[ok] = bias[ok] + np.linalg.pinv(B[:, ok]) @ (w - fixed - B[:, ok] @ bias[ok])
        intended = B @ np.where(mon.ok, cmd, mon.out_n)
        true = cmd.copy()
        if fault is not None and fault[3] <= t < (fault[4] if fault[4] is not None else np.inf):
            j, kind, value = fault[:3]
            true[j] = {'stuck_off': 0.0, 'stuck_on': value, 'gain': cmd[j] * (value or 0)}[kind]
        wrench = B @ true
        if push is not None and push[0] <= t < (push[2] if len(push) > 2 else np.inf):
            srp = srp + push[1]
        a = (wrench[:3] + srp) / m + np.cross(mon.j_inv @ wrench[3:], h1)   # the housing's
        x = x + v * dt - 0.5 * a * dt * dt           # TM1 floats: x'' = -a
        v = v - a * dt
        readout = None if gap is not None and gap[0] <= t < gap[1] else \
            mon.r_b_h1.T @ x + rng.normal(0.0, sigma_m, 3)       # housing-1 frame
        if nan_at is not None and abs(t - nan_at) < 1e-9:
            readout = np.array([np.nan, 0.0, 0.0])
        events += mon.check(k + 1, readout, intended[:3], intended[3:])
    return [(round(e.step * dt, 1), e.unit, e.kind, e.check, e.value) for e in events], mon


@pytest.mark.parametrize('j', [2, 6, 10, 11])
def test_a_thruster_stuck_off_is_isolated_and_the_loop_consistent_again(j):
    events, mon = _thruster_run((j, 'stuck_off', None, 700.0, None))
    (t_iso, unit, kind, check, value), (t_rec, *rec) = events
    assert (unit, kind, check) == (f'thruster_{j + 1}', 'isolated', 'force_signature')
    assert 700.0 < t_iso <= 706.0                       # persist 2 s into the window
    assert value < 0                                    # it gives less than commanded
    assert tuple(rec[:3]) == (f'thruster_{j + 1}', 'recovered', 'force_consistent')
    hold = F.ThrMonitorParams().hold_s
    assert t_iso + hold < t_rec <= t_iso + hold + 12.0
    assert list(np.nonzero(~mon.ok)[0]) == [j] and mon.out_n[j] == 0.0
    assert mon.state == mon.NOMINAL


def test_a_thruster_stuck_on_is_isolated_and_its_level_learnt():
    events, mon = _thruster_run((2, 'stuck_on', 9e-5, 700.0, None))
    kinds = [(e[1], e[2], e[3]) for e in events]
    assert kinds == [('thruster_3', 'isolated', 'force_signature'),
                     ('thruster_3', 'isolated', 'output_estimate'),
                     ('thruster_3', 'recovered', 'force_consistent')], events
    assert abs(mon.out_n[2] - 9e-5) < 1e-6
    # a partial blockage: switched off, it gives nothing, as believed at once
    events, mon = _thruster_run((5, 'gain', 0.4, 700.0, None))
    assert [e[2] for e in events] == ['isolated', 'recovered'] and mon.out_n[5] == 0.0


def test_the_command_and_its_torque_are_predicted_not_detected():
    """A 20 uN force step and a 5 uN m torque step the command asks for (and the SC follows)
    raise nothing: the prediction carries the force and the angular acceleration at TM1's
    housing."""
    assert _thruster_run(cmd_step=(600.0, np.array([0.0, 2e-5, 0.0]), np.zeros(3)))[0] == []
    assert _thruster_run(cmd_step=(600.0, np.zeros(3), np.array([0.0, 0.0, 5e-6])))[0] == []


def test_noise_and_a_slowly_changing_solar_pressure_raise_nothing():
    """The thruster check must not fire on the GRS noise (one sample's 4 nm) nor on the
    solar pressure changing by 2 uN over the run (the nominal residual follows it); nor
    across a GRS outage or a non-finite readout, nor before it is armed on a start transient."""
    for seed in (1, 2, 3):
        assert _thruster_run(seed=seed, srp_ramp_n=2e-6)[0] == []
    assert _thruster_run(gap=(500.0, 520.0))[0] == []
    assert _thruster_run(nan_at=510.0)[0] == []
    assert _thruster_run((0, 'stuck_off', None, 50.0, 150.0), duration_s=400.0)[0] == []


def test_a_fault_below_the_threshold_is_not_seen():
    # thruster 1 at 0.97 of its command: a 1.5 uN error
    assert _thruster_run((0, 'gain', 0.97, 600.0, None))[0] == []


def test_a_change_along_no_thruster_is_detected_unexplained():
    """A force no single thruster's fault gives (between two signatures) is detected and
    reported unexplained, nothing isolated; once steady for hold_s its level is the new
    reference; its end is the same (a change, then a new level); a thruster fault after it,
    or on top of it, is isolated as usual."""
    mon = _onboard_thrusters()
    C = mon.signatures / np.linalg.norm(mon.signatures, axis=0)
    push = C[:, 0] - C[:, 4]
    push = 1e-5 * push / np.linalg.norm(push)
    hold = F.ThrMonitorParams().hold_s
    events, mon = _thruster_run(push=(600.0, push), duration_s=900.0)
    assert [e[1:4] for e in events] == [('thrusters', 'detected', 'unexplained'),
                                        ('thrusters', 'recovered', 'new_reference')], events
    assert 600.0 < events[0][0] <= 606.0 and 605.0 + hold <= events[1][0] <= 620.0 + hold
    assert mon.ok.all() and mon.state == mon.NOMINAL
    # the push ends at 700 s, thruster 3 sticks off at 800 s
    events, mon = _thruster_run((2, 'stuck_off', None, 800.0, None), push=(600.0, push, 700.0),
                                duration_s=1000.0)
    assert [e[1:4] for e in events] == [
        ('thrusters', 'detected', 'unexplained'), ('thrusters', 'recovered', 'new_reference'),
        ('thrusters', 'detected', 'unexplained'), ('thrusters', 'recovered', 'new_reference'),
        ('thruster_3', 'isolated', 'force_signature'),
        ('thruster_3', 'recovered', 'force_consistent')], events
    # a lasting push and the thruster fault on top of it: still found
    events, mon = _thruster_run((2, 'stuck_off', None, 700.0, None), push=(600.0, push),
                                duration_s=900.0)
    assert [e[1:4] for e in events][2:] == [('thruster_3', 'isolated', 'force_signature'),
                                            ('thruster_3', 'recovered', 'force_consistent')]
    # ... and one that starts while the push is still being watched (inside its hold):
    # judged as a jump from the push's level, once whole, not mixed with it
    for amp in (0.4, 1.0):
        events, mon = _thruster_run((2, 'stuck_off', None, 615.0, None),
                                    push=(600.0, amp * push), duration_s=800.0)
        assert [e[1:4] for e in events] == [
            ('thrusters', 'detected', 'unexplained'), ('thruster_3', 'isolated', 'force_signature'),
            ('thruster_3', 'recovered', 'new_reference')], (amp, events)
        assert list(np.nonzero(~mon.ok)[0]) == [2] and mon.state == mon.NOMINAL


def test_a_non_finite_readout_is_no_readout():
    """A NaN in the GRS readout neither poisons the reference nor hides a later fault."""
    mon = _onboard_thrusters()
    assert mon.check(1, np.array([np.nan, 0.0, 0.0]), np.zeros(3), np.zeros(3)) == []
    assert mon.residual() is None
    events, _ = _thruster_run((2, 'stuck_off', None, 700.0, None), nan_at=300.0)
    assert events[0][1:3] == ('thruster_3', 'isolated')


def test_holding_the_tracker_tests_does_not_keep_an_isolated_tracker_out():
    p = F.StMonitorParams(sigma_rad=1e-6, arm_after_s=0.0, rearm_s=60.0)
    m = F.StarTrackerMonitor(p, 0.1)
    m.state = m.INCONSISTENT
    m._isolated_at = 0.0
    m.hold(10.0)
    assert m._armed_at == p.arm_after_s           # an isolated tracker: tests go on
    m.state = m.NOMINAL
    m.hold(10.0)
    assert m._armed_at == 70.0                    # a tracker in use: tests held


def test_a_grs_channel_at_its_full_scale_is_isolated_until_back_in_range():
    m = F.RangeMonitor('grs_tm1', 1e-4)
    ok = np.array([1e-9, -2e-9, 0.0, 1e-7, 0.0, -1e-7])
    assert m.check(1, ok) == (True, [])
    railed = ok.copy()
    railed[0] = 1e-4
    use, ev = m.check(2, railed)
    assert not use and [(e.unit, e.kind, e.check, e.action) for e in ev] == \
        [('grs_tm1', 'isolated', 'at_range_limit', 'exclude')]
    assert m.check(3, railed) == (False, [])            # still out, nothing new
    assert m.check(4, None) == (False, [])              # no readout: nothing to judge
    neg = ok.copy()
    neg[1] = -1e-4
    assert m.check(5, neg)[0] is False                  # either rail
    use, ev = m.check(6, ok)
    assert use and [(e.kind, e.check) for e in ev] == [('recovered', 'in_range')]
    # a large but in-range displacement (90 % of the range) is no saturation
    assert m.check(7, ok + np.array([9e-5, 0, 0, 0, 0, 0])) == (True, [])


def test_an_established_link_lost_is_detected_and_its_return_recovered():
    p = F.BeamMonitorParams(arm_after_s=5.0, arm_s=10.0, lost_s=1.0, hold_s=2.0)
    m = F.BeamMonitor('laser_link_1', p, 0.1)
    seen = [k < 150 or k >= 260 for k in range(400)]     # seen, lost 15-26 s, back
    seen[100:105] = [False] * 5                           # a 0.5 s blink: not a loss
    ev = []
    for k, s in enumerate(seen):
        ev += m.check(k, s)
    assert [(e.step, e.kind, e.check, e.action) for e in ev] == [
        (159, 'detected', 'beam_lost', 'attitude_pointing'), (279, 'recovered', 'beam_seen', 'none')]
    # before arm_after_s, or never established: nothing
    late = F.BeamMonitorParams(arm_after_s=20.0)
    m = F.BeamMonitor('laser_link_2', late, 0.1)
    assert sum((m.check(k, k < 150) for k in range(400)), []) == []   # lost at 15 s < 20 s
    m = F.BeamMonitor('laser_link_2', p, 0.1)
    assert sum((m.check(k, (k // 50) % 2 == 0) for k in range(400)), []) == []  # never 10 s
    # with acquisition: armed only while the link end tracks (the acquisition's own
    # comings and goings are no loss), recovered only once it tracks again
    m = F.BeamMonitor('laser_link_1', p, 0.1)
    ev = []
    for k, s in enumerate(seen):
        ev += m.check(k, s, tracking=k < 150 or k >= 320, reacquire=True)
    assert [(e.step, e.kind, e.action) for e in ev] == [(159, 'detected', 'reacquire'),
                                                        (320, 'recovered', 'none')]
    m = F.BeamMonitor('laser_link_1', p, 0.1)
    assert sum((m.check(k, s, tracking=False, reacquire=True) for k, s in enumerate(seen)), []) == []
