"""The middleware-free kernel: which spacecraft it runs, and that preparing the modules (loading
compiled kernels, lazy imports) changes nothing they compute."""
import numpy as np
import pytest

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.framework.module import Module, Port, null_step
from gw_dynamics.runner.kernel import Kernel
from gw_dynamics.runner.spec import config_files, scenario_file

SMOKE = config_files() + [scenario_file('smoke')]


def test_without_a_list_the_kernel_runs_the_scenarios_spacecraft(tmp_path):
    two = tmp_path / 'two.yaml'
    two.write_text('/**:\n  ros__parameters:\n    scenario:\n      spacecraft: [a, c]\n')
    k = Kernel(SMOKE + [two], {'sim.duration_s': 1.0})
    assert k.spacecraft == ['a', 'c'] and sorted(k.mods) == [0, 2]
    k = Kernel(SMOKE, {'sim.duration_s': 1.0, 'scenario.spacecraft': ['b']})
    assert k.spacecraft == ['b'] and sorted(k.mods) == [1]
    k = Kernel(SMOKE + [two], {'sim.duration_s': 1.0}, ['b', 'c'])
    assert k.spacecraft == ['b', 'c']


def _records(k, n):
    out = []

    def record(topic, t_ns, arr, typ):
        out.append((topic, codec_for(typ).encode(t_ns, arr, '')))
    k.run_loop(n, record)
    return out


def test_prepare_changes_nothing_the_steps_compute(monkeypatch):
    """A kernel whose modules were never prepared (prepare a no-op: the first step loads
    everything lazily) and one whose modules were prepared twice give the same bytes."""
    from gw_dynamics.framework.module import Module
    ov = {'sim.duration_s': 3.0, 'sim.seed': 4}
    classes = {type(m) for m in Kernel(SMOKE, ov, ['a']).mods[0].values()}
    with monkeypatch.context() as mp:
        for cls in classes | {Module}:
            mp.setattr(cls, 'prepare', lambda self: None)
        plain = Kernel(SMOKE, ov, ['a'])
    again = Kernel(SMOKE, ov, ['a'])
    for mod in list(again.mods[0].values()) + [again.link]:
        mod.prepare()                          # a second time: nothing may move either
    a, b = _records(plain, 20), _records(again, 20)
    assert len(a) == len(b) > 60
    assert all(x == y for x, y in zip(a, b))
    assert np.isfinite(plain.mods[0]['navigation'].est.f.P).all()


def test_a_spacecraft_list_given_as_text_or_empty():
    assert Kernel(SMOKE, {'sim.duration_s': 1.0}, 'a, b').spacecraft == ['a', 'b']
    with pytest.raises(ValueError, match='no spacecraft'):
        Kernel(SMOKE, {'sim.duration_s': 1.0}, [])


def test_null_step_gives_default_records_of_the_right_steps():
    """The benchmark mode's step: every per-step output, stamped with the step it belongs to
    (the plant's step k opens k + 1; nothing after the last), no events."""
    k = Kernel(SMOKE, {'sim.duration_s': 1.0}, ['a'])
    n = k.run.clock.n_steps
    mods = k.mods[0]
    assert int(null_step(mods['plant'], 3)['truth'][0]['step']) == 4
    assert null_step(mods['plant'], n - 1) == {}
    assert int(null_step(mods['sensors'], n - 1)['frame'][0]['step']) == n - 1
    nav = null_step(mods['navigation'], 5)
    assert list(nav) == ['nav'] and int(nav['nav'][0]['step']) == 5     # no acquisition event
    assert not bool(nav['nav'][0]['valid'])
    assert int(null_step(mods['dfacs'], 2)['cmd'][0]['step']) == 2


def test_truth_record_carries_the_plant_state_field_by_field():
    """PlantModule._truth fills the record with one tuple assignment in field order: each
    field must hold what its name says."""
    k = Kernel(SMOKE, {'sim.duration_s': 2.0, 'sim.seed': 2}, ['b'])
    k.run_loop(7)
    m = k.last['/sc_b/plant/truth'][0]
    p = k.mods[1]['plant'].plant
    assert int(m['step']) == 7
    r_i, v_i = p.position()
    np.testing.assert_array_equal(m['r_i_m'], r_i)
    np.testing.assert_array_equal(m['v_i_mps'], v_i)
    q = m['q_bi']
    np.testing.assert_array_equal([q['w'], q['x'], q['y'], q['z']], p.q_bi)
    np.testing.assert_array_equal(m['omega_b_radps'], p.omega_b)
    assert m['alpha_mosa2_rad'] == p.alpha and m['omega_mosa2_radps'] == p.omega_alpha
    for i in range(2):
        for name, v in zip(('r_h_m', 'phi_h_rad', 'v_h_mps', 'omega_h_radps'), p.tm_state(i)):
            np.testing.assert_array_equal(m['tm'][i][name], v)
    for name, v in p.last.items():
        np.testing.assert_array_equal(m[name], v)
    np.testing.assert_array_equal(m['paam_rad'], p.paam)
    assert list(m['laser_on']) == p.laser_on
    for b, (on, k_i, power) in enumerate(p.emissions()):
        e = m['bench_out'][b]
        assert (e['sc'], e['bench'], bool(e['laser_on']), e['power_w']) == (1, b + 1, on, power)
        np.testing.assert_array_equal(e['k_i'], k_i)
        np.testing.assert_array_equal(e['r_i_m'], r_i)
        np.testing.assert_array_equal(e['v_i_mps'], v_i)


def test_nested_field_orders_the_modules_write_as_tuples():
    """Module.record takes nested messages as tuples in definition order (plant, sensors,
    navigation write them so): a reordered .msg must fail here, not shift values."""
    def names(typ, path):
        dt = codec_for(typ).template('J2000').dtype
        for p in path:
            dt = dt[p].base
        return dt.names
    quat = ('x', 'y', 'z', 'w')
    tm_state = ('r_h_m', 'phi_h_rad', 'v_h_mps', 'omega_h_radps')
    assert names('gw_msgs/SpacecraftTruth', ['q_bi']) == quat
    assert names('gw_msgs/SpacecraftTruth', ['tm']) == tm_state
    assert names('gw_msgs/NavSolution', ['q_bi_ref']) == quat
    assert names('gw_msgs/NavSolution', ['q_bi_est']) == quat
    assert names('gw_msgs/NavSolution', ['tm_est']) == tm_state
    assert names('gw_msgs/SensorFrame', ['grs', 'tm']) == ('r_h_m', 'phi_h_rad')


def test_module_record_fills_named_fields_and_keeps_defaults():
    k = Kernel(SMOKE, {'sim.duration_s': 1.0}, ['a'])
    dm = k.mods[0]['dfacs']
    arr = dm.record('cmd', {'step': 3, 't_mosa2_nm': 1.5e-6, 'paam_rad': [1.0, 2.0, 3.0, 4.0]})
    ref = dm.new('cmd')
    ref[0]['step'], ref[0]['t_mosa2_nm'], ref[0]['paam_rad'] = 3, 1.5e-6, [1.0, 2.0, 3.0, 4.0]
    assert codec_for('gw_msgs/ActuatorCommand').encode(0, arr) == \
        codec_for('gw_msgs/ActuatorCommand').encode(0, ref)
    with pytest.raises(KeyError, match='no fields'):
        dm.record('cmd', {'thrust': 1.0})


@pytest.mark.parametrize('scenario', ['smoke', 'acquisition', 'paper_dispersed'])
def test_reset_repeats_the_run_bit_for_bit(scenario):
    """Module.reset of every module (the kernel's reset) puts the run back at its start:
    the same steps again give the same bytes on every topic, dispersions and random streams
    included."""
    k = Kernel(config_files() + [scenario_file(scenario)], {'sim.duration_s': 15.0})

    def run():
        out = []
        k.run_loop(record=lambda topic, t, arr, typ: out.append(
            (topic, t, codec_for(typ).encode(t, arr))))
        return out
    first = run()
    drawn = k.dispersions()
    k.reset()
    second = run()
    assert len(first) > 150 * 4 and first == second
    assert k.dispersions() == drawn


class _Monitor(Module):
    """A module the registry does not know, joined to the run by its ports alone."""
    ROLE = 'monitor'
    INPUTS = (Port('nav', 'navigation/solution', 'gw_msgs/NavSolution'),
              Port('truth', 'plant/truth', 'gw_msgs/SpacecraftTruth'),
              Port('cmd', 'dfacs/cmd', 'gw_msgs/ActuatorCommand', offset=-1))
    OUTPUTS = (Port('out', 'monitor/out', 'gw_msgs/ActuatorCommand'),)

    def __init__(self, params, sc, run):
        super().__init__(params, sc, run)
        self.seen = []

    def step(self, k, inputs):
        prev = inputs['cmd']
        self.seen.append((k, int(inputs['nav']['step']), int(inputs['truth']['step']),
                          None if prev is None else int(prev['step'])))
        return {'out': self.record('out', {'step': k})}


def _with_monitor(monkeypatch, inputs=None):
    from gw_dynamics.framework import registry
    every = dict(registry.roles())
    every['monitor'] = registry.Role('monitor', 'flight', 'gw_monitor', 'none:None',
                                     'none:_Monitor', sequence=50)
    cls = type('Monitor', (_Monitor,), {'INPUTS': inputs} if inputs else {})
    real = registry.module_class
    monkeypatch.setattr(registry, 'roles', lambda: every)
    monkeypatch.setattr(registry, 'module_class',
                        lambda role: cls if role == 'monitor' else real(role))


def test_a_module_joins_the_kernel_by_its_ports_alone(monkeypatch):
    """The kernel wires modules by their ports: a new role gets the records of its input
    topics of step k (k - 1 for an offset -1 input, None before the start), its outputs are
    recorded under its namespace, and nothing the other modules compute changes."""
    ov = {'sim.duration_s': 2.0, 'sim.seed': 5}
    plain = _records(Kernel(SMOKE, ov, ['a', 'b']), 12)
    with monkeypatch.context() as mp:
        _with_monitor(mp)
        k = Kernel(SMOKE, ov, ['a', 'b'])
        both = _records(k, 12)
    assert [r for r in both if '/monitor/' not in r[0]] == plain
    assert sum(r[0] == '/sc_b/monitor/out' for r in both) == 12
    for sc in (0, 1):
        assert k.mods[sc]['monitor'].seen == [(i, i, i, i - 1 if i else None) for i in range(12)]


def test_the_kernel_names_a_missing_input_and_a_cycle(monkeypatch):
    ov = {'sim.duration_s': 1.0}
    with monkeypatch.context() as mp:
        _with_monitor(mp, (Port('x', 'nobody/makes', 'gw_msgs/ActuatorCommand'),))
        with pytest.raises(RuntimeError, match=r'/sc_a/monitor needs /sc_a/nobody/makes '
                                               r'\(port x\), which no module of the run makes'):
            Kernel(SMOKE, ov, ['a'])
    with monkeypatch.context() as mp:          # an event topic is recorded, not handed on
        _with_monitor(mp, (Port('x', 'navigation/acquisition', 'gw_msgs/AcquisitionStatus'),))
        with pytest.raises(RuntimeError, match='needs /sc_a/navigation/acquisition'):
            Kernel(SMOKE, ov, ['a'])
    with monkeypatch.context() as mp:
        _with_monitor(mp, (Port('x', 'monitor/out', 'gw_msgs/ActuatorCommand'),))
        with pytest.raises(RuntimeError, match=r'cycle or wait on one: /sc_a/monitor '
                                               r'\(needs /sc_a/monitor\)'):
            Kernel(SMOKE, ov, ['a'])


class _Probe(Module):
    """A streaming module (as the link delay) that listens to a lockstep module's output."""
    ROLE = 'probe'
    LOCKSTEP = False
    INPUTS = (Port('nav_a', '/sc_a/navigation/solution', 'gw_msgs/NavSolution'),
              Port('truth_a', '/sc_a/plant/truth', 'gw_msgs/SpacecraftTruth'))

    def __init__(self, params, sc, run):
        super().__init__(params, sc, run)
        self.got = []

    def step(self, k, inputs):
        self.got += [(k, port, int(rec['step'])) for port, rec in sorted(inputs.items())]
        return {}


def test_a_streaming_module_gets_every_input_of_its_step(monkeypatch):
    """A streaming module is stepped first with what step k has (the truth the plant made
    at k - 1), then with what the lockstep modules made of step k (navigation's solution)."""
    from gw_dynamics.framework import registry
    every = dict(registry.roles())
    every['probe'] = registry.Role('probe', 'run', 'gw_probe', 'none:None', 'none:_Probe',
                                   per_spacecraft=False, sequence=99)
    real = registry.module_class
    monkeypatch.setattr(registry, 'roles', lambda: every)
    monkeypatch.setattr(registry, 'module_class',
                        lambda role: _Probe if role == 'probe' else real(role))
    k = Kernel(SMOKE, {'sim.duration_s': 1.0}, ['a'])
    k.run_loop(5)
    assert k.shared['probe'].got == [x for i in range(5)
                                     for x in ((i, 'truth_a', i), (i, 'nav_a', i))]


NO_COMPILE = r'''
import importlib, json, sys
from numba.core.registry import CPUDispatcher
from gw_dynamics.framework import registry
from gw_dynamics.runner import jit_warmup
from gw_dynamics.runner.kernel import Kernel
from gw_dynamics.runner.spec import config_files, scenario_file
jit_warmup.main()
mods = ['gw_dynamics.models.plant.jit'] + [m for p in registry.packages() for m in p.jit_modules]
def count():
    return {f'{n}.{k}': len(v.signatures) for n in mods
            for k, v in vars(importlib.import_module(n)).items() if isinstance(v, CPUDispatcher)}
warm = count()
scenario, estimator = sys.argv[1], sys.argv[2]
k = Kernel(config_files() + [scenario_file(scenario)],
           {'sim.duration_s': 3.0, 'navigation.estimator': estimator})
def read_only(topic, t_ns, arr, typ):     # as a node's decoded messages are
    arr.setflags(write=False)
k.run_loop(None, read_only)
print(json.dumps({n: [warm.get(n), c] for n, c in count().items() if warm.get(n) != c}))
'''


@pytest.mark.parametrize('scenario,estimator', [('smoke', 'mekf'), ('smoke', 'st_kf'),
                                                ('smoke', 'small_angle'),
                                                ('acquisition', 'mekf')])
def test_the_warm_up_compiles_every_signature_a_run_uses(scenario, estimator):
    """A node's inputs are decoded messages (read-only arrays) and its state may hold slices:
    after the bootstrap's warm-up (jit_warmup), no compiled kernel may need a new signature
    in a run, or a node would compile at its first step, on the watchdog's time. Fresh
    interpreter: nothing compiled by other tests."""
    import json
    import subprocess
    import sys
    out = subprocess.run([sys.executable, '-c', NO_COMPILE, scenario, estimator],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {}


RESTORED = r"""
import pickle, sys
from gw_dynamics.bag.codec import codec_for
dm = pickle.loads(sys.stdin.buffer.read())
arr = dm.record('cmd', {'step': 4, 't_mosa2_nm': 2.0e-6})
print(len(codec_for('gw_msgs/ActuatorCommand').encode(0, arr)))
"""


def test_a_module_restored_from_its_checkpoint_in_a_new_process_records_and_encodes():
    """A restarted life unpickles its module in a new process, whose codecs have made no
    template yet: what record() makes there still encodes (its cache of templates was once
    pickled with the module, and the new process's codec did not know their layouts: the
    restart failed with a StopIteration)."""
    import subprocess
    import sys

    from gw_dynamics.framework.checkpoint import snapshot
    k = Kernel(SMOKE, {'sim.duration_s': 1.0}, ['a'])
    dm = k.mods[0]['dfacs']
    arr = dm.record('cmd', {'step': 3, 't_mosa2_nm': 1.5e-6})
    size = len(codec_for('gw_msgs/ActuatorCommand').encode(0, arr))
    r = subprocess.run([sys.executable, '-c', RESTORED], input=snapshot(dm),
                       capture_output=True, timeout=300)
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    assert int(r.stdout.decode().strip()) == size
