"""H-infinity attitude / MOSA2 controllers (gw_dfacs.hinf, gw_dfacs.design.synthesis).

- the committed controller.yaml is what the synthesis produces (re-run once per module);
- the discrete closed loops (stored controller + exact ZOH plant, both loops) are stable with
  GM >= 6 dB (upper and lower: the type-3 loop is conditionally stable) and PM >= 30 deg,
  computed here independently of the synthesis' own verification (python-control
  frequency responses, own crossing search);
- time-domain on the discrete loop with the run-time controller: a step torque disturbance
  and a reference ramp leave zero steady-state error; the plant.yaml initial attitude error
  is removed within the torque limit (saturation + anti-windup);
- the run-time DiscreteController equals control.forced_response of the same system;
- malformed parameters raise ConfigError.
"""
from __future__ import annotations

import copy
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from gw_dfacs import hinf
from gw_dfacs.design import synthesis
from gw_dfacs.design.controller_yaml import compare
from gw_dfacs.design.spec import physics_from_params
from gw_dynamics.framework.params import ConfigError, load_node_params, read_params_file, unflatten

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / 'gw_dfacs' / 'config' / 'controller.yaml'
T = 0.1


@pytest.fixture(scope='module')
def params():
    """What DFACS sees: every package's config (source tree) + the committed controllers."""
    from gw_dynamics.runner.spec import config_files
    files = [f for f in config_files() if f.name != 'controller.yaml'] + [COMMITTED]
    return load_node_params(files, '/sc_a/dfacs')


@pytest.fixture(scope='module')
def committed():
    return unflatten(read_params_file(COMMITTED)['/**'])


@pytest.fixture(scope='module')
def fresh(committed):
    """One re-run of the synthesis (about 3 s), at the committed gamma like ``--check``."""
    gammas = {k: v['design']['gamma'] for k, v in committed['dfacs']['hinf'].items()
              if isinstance(v, dict)}
    return synthesis.synthesize(gammas=gammas)


@pytest.fixture(scope='module')
def inertias(params):
    ph = physics_from_params(params)
    return {'attitude': ph.j_axes, 'mosa2': [ph.j_pivot]}


def zoh(J):
    return np.array([[1.0, T], [0.0, 1.0]]), np.array([T * T / (2 * J), T / J])


# ------------------------------------------------------------------ reproducibility
def test_the_cli_writes_the_packages_controller_file():
    assert synthesis.DEFAULT_OUT == Path(__file__).resolve().parents[1] / 'config' / 'controller.yaml'
    assert synthesis.DEFAULT_OUT.is_file()


def test_synthesis_reproduces_committed_file(fresh, committed):
    # tolerance 1e-6 x max|M| per matrix (justified in synthesis' docstring: a re-run on one
    # machine is bit-identical; BLAS/LAPACK differences stay < 1e-10, design changes >= 1e-4)
    assert compare(fresh, committed) == []
    assert fresh.failures == []


def test_compare_detects_a_changed_matrix(fresh, committed):
    bad = copy.deepcopy(committed)
    a = bad['dfacs']['hinf']['attitude']['a']
    a[6] *= 1 + 1e-4
    diffs = compare(fresh, bad)
    assert len(diffs) == 1 and 'attitude.a' in diffs[0]


def test_committed_file_is_ros_params_with_floats():
    text = COMMITTED.read_text()
    assert 'scripts/synthesize_hinf.sh' in text.split('/**:')[0]       # how to regenerate
    flat = read_params_file(COMMITTED)['/**']
    for loop in ('attitude', 'mosa2'):
        n = flat[f'dfacs.hinf.{loop}.n_states']
        for key, size in (('a', n * n), ('b', n), ('c', n), ('d', 1)):
            v = flat[f'dfacs.hinf.{loop}.{key}']
            assert len(v) == size and all(type(x) is float for x in v)
        assert type(flat[f'dfacs.hinf.{loop}.torque_max_nm']) is float


# ------------------------------------------------------------------ discrete loop analysis
def controller_ss(c: hinf.DiscreteController):
    import control as ct
    n = c.n_states
    return ct.ss(c.A, c.B.reshape(n, 1), c.C.reshape(1, n), [[c.D]], T)


def loop_margins(K, J):
    """(spectral radius, PM deg, upper GM dB, lower GM dB) of u = K y on 1/(J s^2) + ZOH."""
    import control as ct
    G = ct.c2d(ct.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0 / J]], [[1.0, 0.0]], [[0.0]]), T, 'zoh')
    rho = float(np.max(np.abs(ct.feedback(G, K, sign=1).poles())))
    w = np.logspace(-6, math.log10(math.pi / T) - 1e-6, 40000)
    L = -(ct.frequency_response(K, w).complex * ct.frequency_response(G, w).complex).ravel()
    mag, ph = np.abs(L), np.degrees(np.unwrap(np.angle(L)))
    ic = np.where(np.diff(np.sign(mag - 1.0)) != 0)[0]
    pms = [((ph[i] + 180.0) % 360.0) for i in ic]
    pms = [p - 360.0 if p > 180.0 else p for p in pms]
    k = np.floor((ph + 180.0) / 360.0)
    gms = [-20 * math.log10(mag[i]) for i in np.where(np.diff(k) != 0)[0]]
    up = min([g for g in gms if g > 0], default=math.inf)
    lo = max([g for g in gms if g < 0], default=-math.inf)
    return rho, min(pms), up, lo, len(ic)


@pytest.mark.parametrize('loop', ['attitude', 'mosa2'])
def test_discrete_closed_loop_stable_with_margins(params, inertias, loop):
    K = controller_ss(hinf.load_controllers(params)[loop])
    for J in inertias[loop]:
        rho, pm, gm_up, gm_lo, n_cross = loop_margins(K, J)
        assert rho < 1.0
        assert n_cross == 1                       # a single gain crossover
        assert pm >= 30.0
        assert gm_up >= 6.0
        assert gm_lo <= -6.0
        # the gain margins in numbers: still stable with the inertia halved or doubled
        for f in (0.5, 2.0):
            assert loop_margins(K, J * f)[0] < 1.0


def test_coupled_platform_mosa2_loop_stable(fresh):
    assert fresh.coupled['stable']


@pytest.mark.parametrize('loop,band', [('attitude', (0.008, 0.05)), ('mosa2', (0.01, 0.1))])
def test_bandwidth_and_roll_off(params, inertias, loop, band):
    import control as ct
    K = controller_ss(hinf.load_controllers(params)[loop])
    G = ct.c2d(ct.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0 / inertias[loop][0]]], [[1.0, 0.0]],
                     [[0.0]]), T, 'zoh')
    f = np.logspace(-5, math.log10(0.5 / T) - 1e-6, 20000)
    k = ct.frequency_response(K, 2 * np.pi * f).complex.ravel()
    L = -k * ct.frequency_response(G, 2 * np.pi * f).complex.ravel()
    t = np.abs(L / (1 + L))
    f_bw = f[np.where(t > 1 / math.sqrt(2))[0][-1]]       # closed-loop (T, -3 dB) bandwidth
    assert band[0] <= f_bw <= band[1]
    # the controller rolls off above the band: |K| falls monotonically from 0.1 Hz, > 20 dB by 1 Hz
    hi = np.abs(k[f >= 0.1])
    assert np.all(np.diff(hi) < 0) and hi[np.searchsorted(f[f >= 0.1], 1.0)] < 0.1 * hi[0]


# ------------------------------------------------------------------ time domain
def run_loop(ctrl, J, n, d=0.0, ref_rate=0.0, x0=0.0):
    """Discrete loop: run-time controller + exact ZOH plant; e = y - r; returns e, u."""
    Ad, Bd = zoh(J)
    ch = ctrl.n_channels
    x = np.zeros((2, ch))
    x[0] = x0
    d = np.broadcast_to(np.asarray(d, dtype=float), (ch,))
    rate = np.broadcast_to(np.asarray(ref_rate, dtype=float), (ch,))
    es, us = np.empty((n, ch)), np.empty((n, ch))
    for k in range(n):
        e = x[0] - rate * k * T
        u = np.asarray(ctrl.step(e)).reshape(ch)
        x = Ad @ x + np.outer(Bd, u + d)
        es[k], us[k] = e, u
    return es, us


def test_step_disturbance_torque_rejected(params, inertias):
    c = hinf.load_controllers(params)
    n = int(4000 / T)
    d = np.array([2e-7, -1e-7, 0.0])                 # SRP-class torque steps per axis
    e, u = run_loop(c['attitude'], inertias['attitude'][0], n, d=d)
    peak = np.max(np.abs(e[:, :2]), axis=0)
    assert np.all(peak > 1e-7) and np.all(peak < 1e-5)
    assert np.all(np.abs(e[-1, :2]) < 1e-3 * peak)  # integral action: error -> 0
    assert np.allclose(u[-1], -d, rtol=1e-3, atol=1e-12)
    assert np.max(np.abs(e[:, 2])) == 0.0
    e, u = run_loop(c['mosa2'], inertias['mosa2'][0], n, d=1e-8)
    assert abs(e[-1, 0]) < 1e-3 * np.max(np.abs(e))
    assert abs(u[-1, 0] + 1e-8) < 1e-11


def test_reference_ramp_tracked(params, inertias):
    c = hinf.load_controllers(params)
    n = int(4000 / T)
    e, _ = run_loop(c['attitude'], inertias['attitude'][0], n, ref_rate=2e-7)
    assert abs(e[-1, 0]) < 1e-3 * np.max(np.abs(e))   # type-3 loop: zero ramp error
    e, _ = run_loop(c['mosa2'], inertias['mosa2'][0], n, ref_rate=1e-8)
    assert abs(e[-1, 0]) < 1e-3 * np.max(np.abs(e))


def test_initial_attitude_error_within_torque_limit(params, inertias):
    """plant.yaml's initial error (2e-5 rad) needs slightly more than the 1e-5 N m budget:
    the clipped, anti-windup controller still converges. The overshoot of an initial error
    is ~1/3 in the linear regime (type-3 loop, |T| peak 2.8 dB), less when saturated."""
    c = hinf.load_controllers(params)['attitude']
    x0 = np.array([2e-5, -1.5e-5, 1e-5])
    e, u = run_loop(c, inertias['attitude'][0], int(2000 / T), x0=x0)
    assert np.max(np.abs(u)) <= c.u_max
    assert np.max(np.abs(u[:, 0])) == c.u_max            # it did saturate
    overshoot = np.max(-np.sign(x0) * e, axis=0)
    assert np.all(overshoot < 0.4 * np.abs(x0))
    assert np.all(np.abs(e[-1]) < 1e-8)
    # a 1e-5 rad error alone stays inside the budget (the effort requirement)
    c.reset()
    _, u = run_loop(c, inertias['attitude'][0], int(600 / T), x0=1e-5)
    assert np.max(np.abs(u)) < 0.9 * c.u_max


def test_anti_windup_holds_the_integrator():
    a = np.array([[1.0, 0.0], [0.0, 0.5]])
    c = hinf.DiscreteController(a, [1.0, 1.0], [-1.0, -1.0], [0.0], u_max=1.0, integrator_state=0)
    for _ in range(50):
        u = c.step(10.0)
    assert u == -1.0 and c.saturated[0]
    assert c.x[0, 0] == 10.0         # integrated once (before saturating), then held
    c.reset()
    assert np.all(c.x == 0.0)
    free = hinf.DiscreteController(a, [1.0, 1.0], [-1.0, -1.0], [0.0], integrator_state=0)
    for _ in range(50):
        free.step(10.0)
    assert free.x[0, 0] == 500.0


def test_compiled_step_is_the_state_space_update_with_anti_windup():
    """hinf_jit.step against the formulas written out in numpy: linear part, clipping, and
    the integrator held only where its increment pushes the output further out."""
    rng = np.random.default_rng(6)
    n, ch = 5, 3
    a = 0.5 * np.eye(n) + rng.normal(size=(n, n)) * 0.05
    a[2] = 0.0
    a[2, 2] = 1.0                                  # state 2: the integrator
    b, c = rng.normal(size=n), rng.normal(size=n)
    ctl = hinf.DiscreteController(a, b, c, [0.7], n_channels=ch, u_max=1.5, integrator_state=2)
    n_sat = n_held = 0
    for _ in range(300):
        x = ctl.x.copy()
        e = rng.normal(size=ch) * rng.choice([0.1, 1.0, 5.0])
        u_lin = c @ x + 0.7 * e
        x_lin = a @ x + b[:, None] * e
        sat = np.abs(u_lin) > 1.5
        hold = sat & (c[2] * (x_lin[2] - x[2]) * np.sign(u_lin) > 0)
        x_ref = x_lin.copy()
        x_ref[2, hold] = x[2, hold]
        u = ctl.step(e)
        np.testing.assert_allclose(u, np.clip(u_lin, -1.5, 1.5), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(ctl.x, x_ref, rtol=1e-13, atol=1e-15)
        np.testing.assert_array_equal(ctl.saturated, sat)
        n_sat += sat.sum()
        n_held += hold.sum()
    assert n_sat > 20 and n_held > 5                  # both branches were exercised
    free = hinf.DiscreteController(0.5 * np.eye(n), b, c, [0.7])      # no limit, no integrator
    u = free.step(100.0)
    assert u == pytest.approx(0.7 * 100.0) and isinstance(u, float)


# ------------------------------------------------------------------ run time == control
@pytest.mark.parametrize('loop', ['attitude', 'mosa2'])
def test_runtime_matches_control_forced_response(params, loop):
    import control as ct
    c = hinf.load_controllers(params)[loop]
    c.u_max = None                                    # the linear system itself
    rng = np.random.default_rng(7)
    n = 3000
    e = rng.normal(0.0, 1e-6, (n, c.n_channels)) + 1e-6 * np.sin(np.arange(n) * 0.01)[:, None]
    u = np.array([c.step(ek) for ek in e])
    for ch in range(c.n_channels):
        ref = ct.forced_response(controller_ss(c), T=np.arange(n) * T, U=e[:, ch]).outputs
        assert np.allclose(u[:, ch], ref, rtol=1e-9, atol=1e-12 * np.max(np.abs(ref)))


# ------------------------------------------------------------------ parameter validation
def _set(p, name, value):
    *path, last = name.split('.')
    d = p
    for k in path:
        d = d[k]
    if value is _DELETE:
        del d[last]
    else:
        d[last] = value


_DELETE = object()


def _mut_a(i, v):
    def f(p):
        a = list(p['dfacs']['hinf']['attitude']['a'])
        a[i] = v
        return a
    return f


@pytest.mark.parametrize('name,value,match', [
    ('dfacs.hinf.mosa2', _DELETE, 'missing parameter group dfacs.hinf.mosa2'),
    ('dfacs.hinf.attitude.n_states', 4, 'must have 16 elements'),
    ('dfacs.hinf.attitude.n_states', 5.0, 'must be an integer'),
    ('dfacs.hinf.attitude.b', [1.0, 2.0], 'must have 5 elements'),
    ('dfacs.hinf.attitude.c', [0.0, 0.0, float('nan'), 0.0, 0.0], 'must be finite'),
    ('dfacs.hinf.attitude.c', ['x'] * 5, 'must be a list of numbers'),
    ('dfacs.hinf.attitude.d', [0.0, 0.0], 'must have 1 elements'),
    ('dfacs.hinf.mosa2.a', _DELETE, 'missing parameter dfacs.hinf.mosa2.a'),
    ('dfacs.hinf.attitude.integrator_state', 9, 'must be <= 4'),
    ('dfacs.hinf.attitude.a', _mut_a(1, 1e-3), 'not a decoupled integrator'),
    ('dfacs.hinf.attitude.a', _mut_a(6, 1.5), 'outside the unit circle'),
    ('dfacs.hinf.attitude.torque_max_nm', -1e-5, 'must be > 0'),
    ('dfacs.hinf.dt_s', 0.2, 'discretised for another step'),
    ('onboard.spacecraft.inertia_diag_kgm2', [600.0, 600.0, 600.0], 'regenerate controller.yaml'),
    ('onboard.spacecraft.mosa2.mass_kg', 40.0, 'regenerate controller.yaml'),
])
def test_bad_params_raise_config_error(params, name, value, match):
    p = copy.deepcopy(params)
    _set(p, name, value(p) if callable(value) else value)
    with pytest.raises(ConfigError, match=match):
        hinf.load_controllers(p)


def test_direct_construction_is_validated():
    with pytest.raises(ConfigError, match='square'):
        hinf.DiscreteController([[1.0, 0.0]], [1.0], [1.0], [0.0])
    with pytest.raises(ConfigError, match='u_max'):
        hinf.DiscreteController([[0.5]], [1.0], [1.0], [0.0], u_max=0.0)
    with pytest.raises(ConfigError, match='outside the unit circle'):
        hinf.DiscreteController([[1.0]], [1.0], [1.0], [0.0])     # integrator not declared
    c = hinf.DiscreteController([[0.5]], [1.0], [1.0], [0.0], n_channels=3)
    with pytest.raises(ValueError):
        c.step([1.0, 2.0])


def test_wrapper_help():
    env = dict(os.environ, GW_SKIP_BOOTSTRAP='1')
    r = subprocess.run([str(REPO / 'scripts' / 'synthesize_hinf.sh'), '--help'], env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert '--check' in r.stdout and '--out' in r.stdout
