"""DFACS cores: thruster allocation, PID loops, the pointing-law switch, the DFACS module."""
import numpy as np
import pytest

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.framework.module import RunInfo
from gw_dynamics.framework.params import ConfigError, load_node_params
from gw_dynamics.models import geometry as G
from gw_dynamics.runner.spec import config_files

from gw_dfacs.allocation import ThrusterAllocator
from gw_dfacs.controllers import Dfacs, LoopConfig, Pid, PidGains
from gw_dfacs.dfacs_module import DfacsModule
from gw_dfacs.hinf import DiscreteController


def params(over=None):
    o = {'sim.duration_s': 100.0}
    o.update(over or {})
    return load_node_params(config_files(), '/sc_a/dfacs', o)


@pytest.fixture(scope='module')
def alloc():
    return ThrusterAllocator.from_params(params())


# ---------------------------------------------------------------- allocation
def test_allocation_reproduces_feasible_wrench(alloc):
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = np.concatenate([rng.normal(0, 2e-5, 3), rng.normal(0, 1e-5, 3)])
        a = alloc.allocate(w[:3], w[3:])
        assert a.scale == 1.0
        assert np.all(a.thrust_n >= alloc.f_min) and np.all(a.thrust_n <= alloc.f_max)
        # quantisation to 0.1 uN: every thrust is a multiple of the resolution
        assert np.allclose(np.round(a.thrust_n / alloc.res) * alloc.res, a.thrust_n, atol=1e-15)
        # the produced wrench equals the request up to the rounding of 12 thrusts
        bound = np.abs(alloc.B).sum(axis=1) * alloc.res / 2
        assert np.all(np.abs(a.wrench - w) <= bound + 1e-15)
        assert np.allclose(a.wrench, alloc.B @ a.thrust_n)


def test_allocation_scales_infeasible_wrench_keeping_direction(alloc):
    w = np.array([1e-3, -2e-3, 5e-4, 1e-3, 0.0, -1e-3])      # far beyond 12 x 100 uN
    a = alloc.allocate(w[:3], w[3:])
    assert 0 < a.scale < 1
    assert np.all(a.thrust_n >= alloc.f_min - 1e-15) and np.all(a.thrust_n <= alloc.f_max + 1e-15)
    assert np.min(a.thrust_n) <= alloc.f_min + alloc.res or np.max(a.thrust_n) >= alloc.f_max - alloc.res
    cos = a.wrench @ w / np.linalg.norm(a.wrench) / np.linalg.norm(w)
    assert cos > 0.999


def test_allocation_scale_is_the_smallest_quotient_of_the_itemised_limits(alloc):
    """The scale is min over thrusters of (limit - bias) / delta_i, computed from the extreme
    deltas: the same number, bit for bit."""
    rng = np.random.default_rng(9)
    for _ in range(300):
        w = rng.normal(size=6) * 10.0 ** rng.uniform(-7, -3)
        delta = alloc.pinv @ w
        q = [((alloc.f_max if d > 0 else alloc.f_min) - alloc.bias) / d for d in delta if d != 0]
        a = alloc.allocate(w[:3], w[3:])
        assert a.scale == min(1.0, min(q))


def test_allocation_zero_request_is_the_bias(alloc):
    a = alloc.allocate(np.zeros(3), np.zeros(3))
    assert np.allclose(a.thrust_n, alloc.bias)
    assert np.allclose(a.wrench, 0.0, atol=1e-12)


@pytest.mark.parametrize('isolated,out_n', [((2,), (0.0,)), ((2,), (9e-5,)), ((0, 7), (0.0, 3e-5))])
def test_allocation_on_the_healthy_thrusters_gives_the_wrench_with_the_believed_output(
        alloc, isolated, out_n):
    """Isolated thrusters are commanded off (0) and the others give the request less what the
    isolated ones are believed to deliver; the reported wrench counts that output."""
    iso = np.zeros(12, dtype=bool)
    iso[list(isolated)] = True
    out = np.zeros(12)
    out[list(isolated)] = out_n
    rng = np.random.default_rng(5)
    for _ in range(30):
        w = np.concatenate([rng.normal(0, 1e-5, 3), rng.normal(0, 5e-6, 3)])
        a = alloc.allocate(w[:3], w[3:], iso, out)
        assert a.scale == 1.0
        assert (a.thrust_n[iso] == 0.0).all()
        h = a.thrust_n[~iso]
        assert (h >= alloc.f_min).all() and (h <= alloc.f_max).all()
        bound = np.abs(alloc.B).sum(axis=1) * alloc.res / 2
        assert np.all(np.abs(a.wrench - w) <= bound + 1e-15)
        np.testing.assert_allclose(a.wrench, alloc.B @ (a.thrust_n + out), rtol=0, atol=1e-15)
    # none isolated: exactly the full allocation
    w = rng.normal(0, 1e-5, 6)
    full = alloc.allocate(w[:3], w[3:])
    same = alloc.allocate(w[:3], w[3:], np.zeros(12, bool), np.zeros(12))
    assert (full.thrust_n == same.thrust_n).all()


def test_allocation_on_the_healthy_thrusters_scales_an_infeasible_request(alloc):
    iso = np.zeros(12, dtype=bool)
    iso[4] = True
    w = np.array([1e-3, -2e-3, 5e-4, 1e-3, 0.0, -1e-3])
    a = alloc.allocate(w[:3], w[3:], iso, np.zeros(12))
    assert 0 <= a.scale < 1 and a.thrust_n[4] == 0.0
    h = a.thrust_n[~iso]
    assert (h >= alloc.f_min - 1e-15).all() and (h <= alloc.f_max + 1e-15).all()


def test_allocation_beyond_the_minimum_norm_range_uses_the_bounded_solution(alloc):
    """Two thrusters out, one of them stuck open at 20 uN: where the minimum-norm thrusts
    leave the range, the bounded least-squares ones give the wrench within it whenever they
    can (scale 1), else the best they can (scale < 1, counted by DFACS)."""
    iso = np.zeros(12, dtype=bool)
    iso[[2, 10]] = True
    out = np.zeros(12)
    out[10] = 2e-5
    ok = ~iso
    bh = alloc.B[:, ok]
    ph = np.linalg.pinv(bh)
    rng = np.random.default_rng(11)
    rescued = 0
    for _ in range(200):
        w = np.concatenate([rng.normal(0, 3e-5, 3), rng.normal(0, 1.5e-5, 3)])
        w_h = w - alloc.B @ out
        minnorm = alloc.bias - ph @ (bh @ np.full(10, alloc.bias)) + ph @ w_h
        a = alloc.allocate(w[:3], w[3:], iso, out)
        h = a.thrust_n[ok]
        assert (h >= alloc.f_min - 1e-15).all() and (h <= alloc.f_max + 1e-15).all()
        assert a.thrust_n[2] == 0.0 and a.thrust_n[10] == 0.0
        if minnorm.min() >= alloc.f_min and minnorm.max() <= alloc.f_max:
            continue
        if a.scale == 1.0:
            rescued += 1
            bound = np.abs(alloc.B).sum(axis=1) * alloc.res
            assert np.all(np.abs(a.wrench - w) <= bound + 1e-12), (a.wrench - w)
        else:
            assert 0.0 <= a.scale < 1.0
    assert rescued >= 5                       # the bounded solution met what min-norm could not


def test_allocation_refuses_an_isolated_set_without_redundancy(alloc):
    iso = np.ones(12, dtype=bool)
    iso[:5] = False                               # 5 thrusters cannot give 6 components
    with pytest.raises(ConfigError, match='rank < 6'):
        alloc.allocate(np.zeros(3), np.zeros(3), iso, np.zeros(12))


def test_allocation_rejects_bad_layouts():
    pos = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    d = np.array([[0, 1.0, 0], [0, 1.0, 0]])
    with pytest.raises(ConfigError, match='rank'):
        ThrusterAllocator(pos, d, 1e-6, 1e-4, 1e-7, 5e-5)
    p = params()
    al = ThrusterAllocator.from_params(p)
    dirs = al.B[:3].T.copy()
    pos = np.array(p['onboard']['spacecraft']['thrusters']['positions_b_m']).reshape(-1, 3)
    dirs[0] *= -1.0
    with pytest.raises(ConfigError, match='not balanced'):
        ThrusterAllocator(pos, dirs, 1e-6, 1e-4, 1e-7, 5e-5)
    with pytest.raises(ConfigError, match='bias'):
        ThrusterAllocator(pos, al.B[:3].T, 1e-6, 1e-4, 1e-7, 2e-4)


# ---------------------------------------------------------------- PID
def test_pid_closes_a_double_integrator_and_rejects_a_constant_torque():
    """Discrete double integrator J x'' = u + d with the PID at 0.01 Hz: the error settles to
    zero despite the constant torque (integral action)."""
    j, dt, d = 450.0, 0.1, 2e-7
    pid = Pid(PidGains.from_bandwidth(0.01, 0.7), j, dt, 1)
    x, v = np.array([1e-5]), np.zeros(1)
    hist = []
    for _ in range(int(3000 / dt)):
        u = pid(x, v)
        a = (u + d) / j
        x = x + v * dt + 0.5 * a * dt * dt
        v = v + a * dt
        hist.append(x[0])
    hist = np.array(hist)
    assert abs(hist[-1]) < 1e-9
    assert np.max(np.abs(hist[-1000:])) < 1e-9
    # the response is damped: the overshoot stays well below the initial error
    assert np.min(hist) > -0.6e-5


# ---------------------------------------------------------------- law switch
def test_pointing_law_switch():
    hinf = Dfacs(LoopConfig.from_params(params()), params(), 0.1)
    assert hinf.law == 'hinf'
    assert isinstance(hinf.att, DiscreteController) and hinf.att.n_channels == 3
    assert isinstance(hinf.mosa, DiscreteController) and hinf.mosa.n_channels == 1
    p = params({'dfacs.pointing_law': 'pid'})
    pid = Dfacs(LoopConfig.from_params(p), p, 0.1)
    assert isinstance(pid.att, Pid) and isinstance(pid.mosa, Pid)
    with pytest.raises(ConfigError, match='dfacs.pointing_law'):
        LoopConfig.from_params(params({'dfacs.pointing_law': 'lqr'}))


# ---------------------------------------------------------------- module
def nav_record(valid=True):
    arr = codec_for('gw_msgs/NavSolution').template('')
    m = arr[0]
    m['valid'] = valid
    m['q_bi_est']['w'] = 1.0
    m['q_bi_ref']['w'] = 1.0
    return arr


def module(over=None):
    p = params(over)
    return DfacsModule(p, 0, RunInfo(p))


@pytest.mark.parametrize('law', ['hinf', 'pid'])
def test_module_signs(law):
    """A positive attitude error gives a restoring torque; a TM1 displaced along +x of its
    housing asks the SC to move that way (drag-free); a displaced TM2 is pushed back."""
    mod = module({'dfacs.pointing_law': law})
    nav = nav_record()
    nav[0]['att_err_rad'] = [2e-6, -1e-6, 3e-6]
    nav[0]['alpha_mosa2_err_rad'] = 1e-6
    # well above the force / torque resolution of the thrusters (0.1 uN)
    nav[0]['tm_est'][0]['r_h_m'] = [1e-7, 0.0, 0.0]
    nav[0]['tm_est'][1]['r_h_m'] = [0.0, 2e-9, 0.0]
    for k in range(100):                     # 10 s of a constant error
        cmd = mod.step(k, {'nav': nav[0]})['cmd'][0]
    t = np.array(cmd['t_thr_b_nm'])
    assert np.all(np.sign(t) == -np.sign(nav[0]['att_err_rad']))
    assert cmd['t_mosa2_nm'] < 0
    f = np.array(cmd['f_thr_b_n'])
    assert f @ (G.r_b_t(1) @ np.array([1.0, 0.0, 0.0])) > 0
    assert cmd['f_tm2_n'][1] < 0 and cmd['f_tm2_n'][0] == 0.0


def test_module_invalid_navigation_commands_nothing_but_forwards_payload():
    mod = module()
    nav = nav_record(valid=False)
    nav[0]['att_err_rad'] = [1e-3, 1e-3, 1e-3]
    nav[0]['paam_cmd_rad'] = [1e-6, -2e-6, 1.0, 0.0]            # third one beyond the range
    nav[0]['laser_cmd'] = [True, False]
    cmd = mod.step(0, {'nav': nav[0]})['cmd'][0]
    assert np.allclose(cmd['f_thr_b_n'], 0, atol=1e-12)
    assert np.allclose(cmd['t_thr_b_nm'], 0, atol=1e-12)
    assert cmd['t_mosa2_nm'] == 0.0
    paam_max = mod.paam_max
    assert list(cmd['paam_rad']) == [1e-6, -2e-6, paam_max, 0.0]
    assert mod.counters['saturated_paam'] == 1
    assert list(cmd['laser_on']) == [True, False]


def test_module_saturates_within_authority():
    mod = module()
    nav = nav_record()
    nav[0]['att_err_rad'] = [1e-2, 0.0, 0.0]                     # a 10 mrad error
    nav[0]['tm_est'][1]['r_h_m'] = [1e-3, 0.0, 0.0]
    for k in range(50):
        cmd = mod.step(k, {'nav': nav[0]})['cmd'][0]
    assert abs(cmd['t_thr_b_nm'][0]) <= mod.loops.att.u_max * (1 + 1e-6) + 1e-9
    assert np.all(np.abs(cmd['f_tm2_n']) <= mod.f_grs_max_n)
    assert mod.counters['saturated_attitude_law'] > 0
    assert mod.counters['saturated_grs_force'] == 50
    th = np.array(cmd['thrust_n'])
    assert np.all(th >= mod.alloc.f_min) and np.all(th <= mod.alloc.f_max)
