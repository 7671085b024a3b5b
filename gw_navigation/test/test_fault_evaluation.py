"""The ground-side evaluation of the faults (gw_navigation.evaluation.faults): the schedule
matched with the on-board events, the estimation error around each fault."""
import numpy as np
import pytest

from gw_navigation.evaluation.faults import error_around, fdir_units, match, paam_error, remote_fault


def ev(t, unit, kind, check='c'):
    return {'t_s': t, 'step': int(t * 10), 'unit': unit, 'kind': kind, 'check': check,
            'action': 'a', 'value': 0.0}


def fault(name, unit, start, end, **kw):
    return dict({'name': name, 'spacecraft': 'a', 'unit': unit, 'kind': 'k', 'start_s': start,
                 'end_s': end, 'value': []}, **kw)


def test_a_thruster_fault_is_answered_by_its_thruster_or_an_unexplained_detection():
    inj = [fault('st', 'star_tracker', 100.0, 130.0),
           fault('t3', 'thruster', 200.0, None, thruster=3),
           fault('t5', 'thruster', 400.0, None, thruster=5)]
    events = [ev(100.0, 'star_tracker', 'detected'), ev(130.0, 'star_tracker', 'recovered'),
              ev(203.6, 'thruster_3', 'isolated'), ev(213.6, 'thruster_3', 'isolated'),
              ev(243.5, 'thruster_3', 'recovered'),
              ev(300.0, 'thruster_7', 'isolated'),                  # no fault: unexpected
              ev(404.0, 'thrusters', 'detected'), ev(450.0, 'thrusters', 'recovered')]
    got, rest = match(inj, events)
    assert [(f['name'], d and d['t_s'], r and r['t_s']) for f, d, r in got] == \
        [('st', 100.0, 130.0), ('t3', 203.6, 243.5), ('t5', 404.0, 450.0)]
    assert [(e['t_s'], e['unit']) for e in rest] == [(300.0, 'thruster_7')]


def test_the_error_around_a_fault_stops_at_the_next_one_and_a_lasting_one_counts_from_its_recovery():
    t = np.arange(0.0, 400.0, 0.1)
    err = np.full(t.size, 1e-7)
    err[(t >= 100) & (t < 120)] = 5e-6            # this fault's effect
    err[(t >= 200) & (t < 230)] = 9e-6            # the next fault's
    out = error_around(t, err, 100.0, None, 60.0, 10.0, limit_s=200.0, back_from_s=110.0)
    assert out['peak_rad'] == 5e-6 and out['nominal_rad'] == 1e-7
    assert abs(out['back_within_s'] - 10.0) < 0.05           # from its recovery at 110 s
    # without the limit the next fault's error would be taken for this one's
    assert error_around(t, err, 100.0, None, 60.0, 10.0)['peak_rad'] == 9e-6
    # a fault with an end: back within counted from the end
    out = error_around(t, err, 100.0, 115.0, 60.0, 10.0, limit_s=200.0)
    assert abs(out['back_within_s'] - 5.0) < 0.05


def test_a_link_lost_while_the_remote_spacecraft_has_a_fault_is_its_consequence():
    thr = fault('t11', 'thruster', 1000.0, None, thruster=11)          # on A
    lost_b = ev(1081.7, 'laser_link_2', 'detected')                      # B2 receives from A
    assert remote_fault(lost_b, 'b', [thr], 200.0) is thr
    assert remote_fault(lost_b, 'b', [thr], 50.0) is None                # too long after
    assert remote_fault(ev(1081.7, 'laser_link_1', 'detected'), 'b', [thr], 200.0) is None  # B1 <- C
    assert remote_fault(ev(990.0, 'laser_link_2', 'detected'), 'b', [thr], 200.0) is None   # before
    assert remote_fault(ev(1081.7, 'star_tracker', 'isolated'), 'b', [thr], 200.0) is None


def test_a_paam_fault_is_answered_by_its_bench_and_explains_only_its_beams_loss():
    paam = fault('p1', 'paam', 700.0, 760.0, bench=1, kind='stuck', value=[0.0, 0.0])
    assert fdir_units(paam) == ('paam_1',)
    got, rest = match([paam], [ev(700.3, 'paam_2', 'isolated'), ev(700.3, 'paam_1', 'isolated'),
                               ev(761.0, 'paam_1', 'recovered')])
    assert [(d['unit'], d['t_s'], r['t_s']) for _, d, r in got] == [('paam_1', 700.3, 761.0)]
    assert [e['unit'] for e in rest] == ['paam_2']
    # A's bench 1 points at B (B's bench 2 receives it), bench 2 at C
    assert remote_fault(ev(712.0, 'laser_link_2', 'detected'), 'b', [paam], 200.0) is paam
    assert remote_fault(ev(712.0, 'laser_link_1', 'detected'), 'c', [paam], 200.0) is None
    assert remote_fault(ev(712.0, 'laser_link_1', 'detected'), 'c',
                        [dict(paam, bench=2)], 200.0)['bench'] == 2


def test_a_paam_faults_cost_is_where_it_sat_against_its_command():
    """The emission error: truth's angles at step k against DFACS's command for step k-1
    (the one applied), the fault's bench only, over its window."""
    def rec(k, paam):
        return {'step': k, 'paam_rad': np.asarray(paam, dtype=float)}
    cmd = [rec(k, [2e-6, 1e-6, 5e-6, 5e-6]) for k in range(0, 30)]
    truth = [rec(k, [2e-6, 1e-6, 0.0, 0.0] if 10 <= k < 20 else [2e-6, 1e-6, 5e-6, 5e-6])
             for k in range(0, 30)]
    truth[25]['paam_rad'] = np.array([9e-6, 9e-6, 5e-6, 5e-6])       # the other bench: not it
    d = {'/sc_a/dfacs/cmd': cmd, '/sc_a/plant/truth': truth}
    f = fault('p2', 'paam', 1.0, 2.0, bench=2)
    assert paam_error(d, 'a', 2, 0.1, f)['peak_rad'] == np.hypot(5e-6, 5e-6)
    assert paam_error(d, 'a', 1, 0.1, dict(f, end_s=None))['peak_rad'] == \
        pytest.approx(np.hypot(7e-6, 8e-6), rel=1e-12)
    assert paam_error(d, 'a', 2, 0.1, dict(f, start_s=2.05, end_s=2.5))['peak_rad'] == 0.0
