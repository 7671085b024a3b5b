"""The error budget (gw_navigation.evaluation.error_budget): its configurations switch exactly one truth
source on at a time (the flight software's knowledge never), and a short budget runs."""
import numpy as np

from gw_dynamics.framework.params import TRUTH_GROUPS
from gw_navigation.evaluation import error_budget as E


def test_each_row_switches_one_truth_source_on():
    groups = E.dispersion_groups('paper_dispersed')
    # the 0-sigma one left out; the one that only scales noise levels has no row alone (with
    # every noise off it would be the floor)
    assert sorted(groups) == ['initial_state', 'mass_properties', 'solar_pressure', 'test_mass',
                              'thrusters']
    assert E.noise_scaling_groups('paper_dispersed') == ['sensor_noise']
    rows = {k: o for k, _, o in E.configurations(groups)}
    assert list(rows)[:2] == ['all', 'none'] and rows['all'] == {}
    every_noise = {k for _, o in E.NOISE.values() for k in o}
    for key, o in rows.items():
        assert all(k.split('.')[0] in TRUTH_GROUPS for k in o), key   # the truth only
        if key == 'all':
            continue
        off = set(o) - {'dispersions.enabled', 'dispersions.groups'}
        on = every_noise - off
        if key in E.NOISE:
            assert on == set(E.NOISE[key][1]) and o['dispersions.enabled'] is False, key
        elif key.startswith('dispersion:'):
            assert not on and o['dispersions.groups'] == [key.split(':')[1]], key
        else:
            assert key == 'none' and not on and o['dispersions.enabled'] is False


def test_a_short_budget_orders_the_sources(tmp_path):
    """30 s, one seed: every row finite; the star tracker alone costs more than the actuator
    noise alone; "none" is the floor; the markdown lists every row."""
    res = E.run_budget('paper_dispersed', [1], 30.0, ['a'], jobs=1,
                       only=['none', 'star_tracker', 'actuators', 'dispersion:thrusters'])
    assert [r['key'] for r in res['rows']] == ['all', 'none', 'star_tracker', 'actuators',
                                              'dispersion:thrusters']
    rows = {r['key']: r for r in res['rows']}
    for r in rows.values():
        assert np.isfinite(r['e_e_rad']).all() and r['n'] == 1
    st, act, none = (np.mean(rows[k]['e_e_rad']) for k in ('star_tracker', 'actuators', 'none'))
    assert none < act < st
    assert rows['all']['share'] == [1.0, 1.0, 1.0]
    md = E.to_markdown(res)
    assert all(r['label'] in md for r in res['rows']) and 'root-sum-square' in md
    assert 'sensor_noise' in md and res['noise_scaling_groups'] == ['sensor_noise']
