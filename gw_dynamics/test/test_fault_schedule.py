"""The fault schedule (gw_dynamics.framework.faults): parsed and checked, entry by entry,
on the step grid; and what the sensors module does with each star tracker and MOSA angle
fault."""
import re

import pytest

from gw_dynamics.framework import faults as F, quaternion as Q
from gw_dynamics.framework.params import ConfigError


def table(**entries):
    return {'faults': dict({'enabled': True}, **entries)}


BIAS = {'spacecraft': 'a', 'unit': 'star_tracker', 'kind': 'bias', 'start_s': 10.0,
        'duration_s': 5.0, 'value': [1e-5, 0.0, 0.0]}


def test_a_schedule_in_start_order_per_spacecraft():
    p = table(z_out={'spacecraft': 'b', 'unit': 'star_tracker', 'kind': 'outage', 'start_s': 1.0},
              bias=BIAS,
              noise={'spacecraft': 'a', 'unit': 'star_tracker', 'kind': 'noise', 'start_s': 2.0,
                     'duration_s': 1.0, 'value': 10},
              drop={'spacecraft': 'a', 'unit': 'mosa_angle', 'kind': 'dropout', 'start_s': 10.0,
                    'duration_s': 0.5})
    s = F.schedule(p, 'a')
    assert [f.name for f in s] == ['noise', 'bias', 'drop']
    assert s[0].value == (10.0,) and s[1].value == (1e-5, 0.0, 0.0) and s[2].value == ()
    assert s[1].start_ns == 10_000_000_000 and s[1].end_ns == 15_000_000_000
    assert [f.name for f in F.schedule(p)] == ['z_out', 'noise', 'bias', 'drop']
    assert F.schedule(p, 'b')[0].end_ns is None                        # to the end of the run
    assert F.schedule(dict(p, faults=dict(p['faults'], enabled=False))) == []
    assert F.schedule({}) == []
    assert s[1].describe() == {'name': 'bias', 'spacecraft': 'a', 'unit': 'star_tracker',
                               'kind': 'bias', 'start_s': 10.0, 'end_s': 15.0,
                               'value': [1e-5, 0.0, 0.0]}


def test_active_on_the_step_grid():
    f = F.schedule(table(bias=BIAS))[0]
    assert not f.active(9_900_000_000) and f.active(10_000_000_000)
    assert f.active(14_900_000_000) and not f.active(15_000_000_000)
    inj = F.Injector([f], 'star_tracker')
    assert inj.active(12_000_000_000) == [f] and inj.active(0) == []
    assert F.Injector([f], 'mosa_angle').active(12_000_000_000) == []


@pytest.mark.parametrize('entry,message', [
    (dict(BIAS, spacecraft='d'), 'spacecraft must be one of'),
    (dict(BIAS, unit='gyro'), 'unit must be one of'),
    (dict(BIAS, kind='dropout'), 'a star_tracker fault is one of'),
    (dict(BIAS, value=[1.0, 2.0]), 'rotation vector'),
    (dict(BIAS, start_s=-1.0), 'start_s must be >= 0'),
    (dict(BIAS, duration_s=float('nan')), 'must be a finite number'),
    (dict(BIAS, kind='outage'), 'takes no value'),
    (dict(BIAS, kind='noise', value=[1.0]), 'must be a finite number'),
    (dict(BIAS, colour='red'), "unknown keys ['colour']"),
    ('bias', 'must be a mapping')])
def test_a_bad_entry_is_named(entry, message):
    with pytest.raises(ConfigError, match=re.escape(message)) as exc:
        F.schedule(table(st1=entry))
    assert 'faults.st1' in str(exc.value)


THRUSTER = {'spacecraft': 'b', 'unit': 'thruster', 'thruster': 3, 'kind': 'stuck_on',
            'start_s': 400.0, 'duration_s': 30.0, 'value': 8e-5}


def test_a_thruster_fault_names_its_thruster():
    f = F.schedule(table(t=THRUSTER), 'b')[0]
    assert (f.unit, f.kind, f.channel, f.value) == ('thruster', 'stuck_on', 3, (8e-5,))
    assert f.describe()['thruster'] == 3 and 'thruster' not in F.schedule(table(b=BIAS))[0].describe()
    assert F.schedule(table(t=dict(THRUSTER, kind='gain', value=0.5)))[0].value == (0.5,)
    assert F.schedule(table(t=dict(THRUSTER, kind='stuck_off', value=None)))[0].value == ()


@pytest.mark.parametrize('entry,message', [
    (dict(THRUSTER, thruster=13), 'which thruster, 1-12'),
    (dict(THRUSTER, thruster=0), 'which thruster, 1-12'),
    (dict(THRUSTER, thruster=True), 'which thruster, 1-12'),
    ({k: v for k, v in THRUSTER.items() if k != 'thruster'}, 'which thruster, 1-12'),
    (dict(THRUSTER, value=-1e-6), 'must be >= 0'),
    (dict(THRUSTER, kind='gain', value=[0.5]), 'must be a finite number'),
    (dict(THRUSTER, kind='stuck_off'), 'takes no value'),
    (dict(THRUSTER, kind='frozen'), 'a thruster fault is one of'),
    (dict(BIAS, thruster=2), 'a star_tracker fault has no thruster key')])
def test_a_bad_thruster_entry_is_named(entry, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        F.schedule(table(t1=entry))


def test_the_plant_delivers_what_a_faulty_thruster_gives():
    """stuck off: nothing; stuck on: its level whatever the command; gain: the command scaled;
    the other thrusters untouched, the caller's command never changed."""
    import numpy as np

    from gw_dynamics.models.plant.core import Command
    from plantkit import make, plant_params
    pl = make(plant_params(noise=False, thr_gain=None))
    t = np.full(12, 5e-5)
    t[2] = 4e-5
    cmd = Command(thrust_n=t.copy())
    f0, t0 = pl._thrust(cmd)
    col = pl._bthr[:, 2]
    for kind, value, delivered in (('stuck_off', None, 0.0), ('stuck_on', 9e-5, 9e-5),
                                   ('gain', 0.25, 1e-5)):
        entry = dict(THRUSTER, spacecraft='a', kind=kind, value=value)
        pl.thruster_faults = F.schedule(table(t=entry), 'a')
        f, tq = pl._thrust(cmd)
        np.testing.assert_allclose(np.concatenate([f - f0, tq - t0]), col * (delivered - 4e-5),
                                   rtol=1e-9, atol=1e-18)
        assert (cmd.thrust_n == t).all()
    pl.thruster_faults = ()
    np.testing.assert_array_equal(pl._thrust(cmd)[0], f0)



def test_a_thruster_commanded_zero_is_off_and_a_wrench_only_command_refuses_faults():
    """0 is the FDIR's "off" (accepted, no thrust, no noise); below the range otherwise is
    refused; thruster faults need per-thruster commands."""
    import numpy as np

    from gw_dynamics.models.plant.core import Command, CommandError
    from plantkit import make, plant_params
    pl = make(plant_params(noise=True))
    t = np.full(12, 5e-5)
    t[4] = 0.0
    cmd = Command(thrust_n=t)
    pl.check_command(cmd)
    pl.reset(0.0, np.array([1.0, 0.0, 0.0, 0.0]))
    f_off, t_off = pl._thrust(cmd)
    # the same noise draws by hand: thruster 5's command, its noise and its gain all gone
    pl.reset(0.0, np.array([1.0, 0.0, 0.0, 0.0]))
    n = pl.rng_thr.normal(0.0, pl._sig_thr, 12)
    gain = pl.p.thr_gain if pl.p.thr_gain is not None else np.ones(12)
    want = pl._bthr @ np.where(np.arange(12) == 4, 0.0, t * gain + n)
    assert pl._sig_thr > 0
    np.testing.assert_allclose(np.concatenate([f_off, t_off]), want, rtol=0, atol=1e-18)
    t[4] = 5e-7
    with pytest.raises(CommandError, match='or 0: off'):
        pl.check_command(Command(thrust_n=t))
    pl.thruster_faults = F.schedule(table(t=dict(THRUSTER, spacecraft='a')), 'a')
    with pytest.raises(ValueError, match='per-thruster commands'):
        pl._thrust(Command())


def test_a_grs_fault_names_its_test_mass():
    g = {'spacecraft': 'a', 'unit': 'grs', 'test_mass': 2, 'kind': 'dropout', 'start_s': 5.0,
         'duration_s': 1.0}
    f = F.schedule(table(g=g))[0]
    assert (f.unit, f.kind, f.channel, f.value) == ('grs', 'dropout', 2, ())
    assert f.describe()['test_mass'] == 2
    assert F.schedule(table(g=dict(g, kind='saturation')))[0].kind == 'saturation'
    for bad, msg in ((dict(g, test_mass=3), 'which test mass, 1-2'),
                     (dict(g, value=1.0), 'takes no value'),
                     (dict(g, kind='stuck_on'), 'a grs fault is one of'),
                     (dict(g, test_mass=None), 'which test mass'),
                     (dict(g, thruster=1), 'a grs fault has no thruster key')):
        with pytest.raises(ConfigError, match=re.escape(msg)):
            F.schedule(table(g=bad))


PAAM = {'spacecraft': 'b', 'unit': 'paam', 'bench': 2, 'kind': 'stuck', 'start_s': 5.0,
        'duration_s': 1.0, 'value': [0.0, -4.0e-6]}


def test_a_paam_fault_names_its_bench_and_its_angles():
    f = F.schedule(table(p=PAAM))[0]
    assert (f.unit, f.kind, f.channel, f.value) == ('paam', 'stuck', 2, (0.0, -4.0e-6))
    assert f.describe()['bench'] == 2
    in_range = {'payload': {'paam_range_rad': 5e-5}}
    assert F.schedule(dict(table(p=dict(PAAM, value=[5e-5, -5e-5])), **in_range))[0].value == \
        (5e-5, -5e-5)
    for bad, msg in ((dict(PAAM, bench=0), 'which bench, 1-2'),
                     (dict(PAAM, value=None), 'sits at [in-plane, out-of-plane]'),
                     (dict(PAAM, value=[1e-6]), '2 numbers'),
                     (dict(PAAM, value=[1e-6, float('nan')]), 'finite number'),
                     (dict(PAAM, kind='dropout'), 'a paam fault is one of'),
                     (dict(PAAM, test_mass=1), 'a paam fault has no test_mass key')):
        with pytest.raises(ConfigError, match=re.escape(msg)):
            F.schedule(table(p=bad))
    # beyond the mechanism's range (payload.paam_range_rad, when the parameters hold it)
    with pytest.raises(ConfigError, match=re.escape('faults.p.value: a PAAM sits within its range')):
        F.schedule(dict(table(p=dict(PAAM, value=[0.0, 6e-5])), **in_range))


def test_the_plant_holds_a_stuck_paam_at_its_angles():
    """A stuck bench's mechanism sits at the fault's angles whatever it is commanded (its
    emitted beam with it), the other bench's follows its command; unstuck, both follow."""
    import numpy as np

    from gw_dynamics.models import geometry as G
    from gw_dynamics.models.plant.core import Command
    from plantkit import make, quiet_params
    pl = make(quiet_params())
    pl.reset(0.0, np.array([1.0, 0.0, 0.0, 0.0]))
    want = np.array([2.0e-6, 1.7e-6, 2.1e-6, -1.6e-6])
    cmd = Command(thrust_n=np.full(12, 5e-5), paam_rad=want.copy())
    pl.paam_faults = F.schedule(table(p=dict(PAAM, spacecraft='a')), 'a')
    pl.step(cmd)
    np.testing.assert_array_equal(pl.paam, [2.0e-6, 1.7e-6, 0.0, -4.0e-6])
    np.testing.assert_array_equal(cmd.paam_rad, want)
    k2 = pl.emissions()[1][1]
    ref = Q.dcm(pl.q_bi) @ G.emission_direction_b(2, pl.alpha, 0.0, -4.0e-6)
    np.testing.assert_allclose(k2, ref, rtol=0, atol=1e-15)
    pl.paam_faults = ()
    pl.step(cmd)
    np.testing.assert_array_equal(pl.paam, want)


def test_a_process_kill_names_a_flight_node():
    p = {'faults': {'enabled': True,
                    'k': {'spacecraft': 'b', 'unit': 'flight_software', 'node': 'dfacs',
                          'kind': 'killed', 'start_s': 12.0}}}
    (f,) = F.schedule(p)
    assert (f.unit, f.kind, f.node, f.fqn, f.end_ns) == ('flight_software', 'killed', 'dfacs',
                                                         '/sc_b/dfacs', None)
    assert f.describe()['node'] == 'dfacs'
    for entry, message in (({'node': 'plant'}, r'faults\.k\.node: the flight node'),
                           ({'node': 'navigation', 'duration_s': 5.0}, 'has no duration_s'),
                           ({'node': None}, r'faults\.k\.node')):
        bad = {'faults': {'k': {**p['faults']['k'], **entry}}}
        with pytest.raises(ConfigError, match=message):
            F.table(bad)
    bad = {'faults': {'k': {'spacecraft': 'a', 'unit': 'star_tracker', 'kind': 'outage',
                            'start_s': 1.0, 'node': 'navigation'}}}
    with pytest.raises(ConfigError, match='a star_tracker fault has no node key'):
        F.table(bad)


def test_a_fault_that_never_acts_is_named(tmp_path):
    """A fault on a spacecraft the run leaves out, or one that starts after the run's last
    step (a 100 s run of 0.1 s steps: 99.9 s), is named (run.sh warns: it would pass without a
    trace); one at the last step is not, nor a disabled schedule."""
    f = tmp_path / 'faults.yaml'
    f.write_text('/**:\n  ros__parameters:\n    faults:\n      enabled: true\n'
                 '      c_out: {spacecraft: c, unit: star_tracker, kind: outage, start_s: 1.0}\n'
                 '      late: {spacecraft: a, unit: star_tracker, kind: outage, start_s: 99.95}\n'
                 '      edge: {spacecraft: a, unit: star_tracker, kind: outage, start_s: 99.9}\n')
    last = 999 * 100_000_000
    said = F.idle([f], {}, ['a', 'b'], last)
    assert said == [
        {'name': 'c_out', 'spacecraft': 'c', 'start_s': 1.0,
         'reason': 'it is on spacecraft c, which this run leaves out (it runs a, b)'},
        {'name': 'late', 'spacecraft': 'a', 'start_s': 99.95,
         'reason': "it starts at 99.95 s, after the run's last step (at 99.9 s)"}]
    assert F.idle([f], {}, ['a', 'b', 'c'], 2 * last) == []
    assert F.idle([f], {'faults.enabled': False}, ['a'], 10) == []
    # the run's report (summary.json, the bag) holds the faults that act, only
    assert [x['name'] for x in F.report([f], {}, ['a', 'b'], last)] == ['edge']
    assert [x['name'] for x in F.report([f], {}, ['a', 'c'])] == ['c_out', 'edge', 'late']
