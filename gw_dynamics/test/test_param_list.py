"""The parameter reference (scripts/run.sh --list-params, docs/parameters.md): names from the
declarations the parameter check uses, checks recorded from the modules' own getters."""
from pathlib import Path

import pytest

from gw_dynamics.framework import params as P
from gw_dynamics.framework.constants import SPACECRAFT
from gw_dynamics.runner import param_list as L
from gw_dynamics.runner import spec as S

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize('name,unit', [
    ('spacecraft.mass_kg', 'kg'),
    ('sensors.grs.position_asd_m', 'm/sqrt(Hz)'),
    ('spacecraft.grs.torque_noise_asd_nm', 'N m/sqrt(Hz)'),
    ('navigation.mekf.disturbance.force_rw_n', 'N/sqrt(s)'),
    ('dfacs.bandwidth_hz.attitude', 'Hz'),            # the group's unit
    ('navigation.initial_sigma.rate_radps', 'rad/s'),
    ('navigation.estimator', ''),
    ('navigation.tracker.alpha', ''),
])
def test_unit_from_the_name(name, unit):
    assert L.unit_of(name) == unit


def test_yaml_comments(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text(
        "'/sc_a/plant':\n"
        '  ros__parameters:\n'
        '    spacecraft:\n'
        '      mass_kg: 700.0      # platform, Table 1\n'
        '      noise:              # white levels\n'
        '        a_m: 1.0\n'
        '        b_m: 2.0          # its own\n'
        '                          # continued here\n'
        '      list_m: [1.0, 2.0,\n'
        '               3.0]       # a list on two lines\n'
        '      plain: 3\n')
    c = L.yaml_comments(f)
    assert c['spacecraft.mass_kg'] == 'platform, Table 1'
    assert c['spacecraft.noise.a_m'] == 'white levels'           # the group's comment
    assert c['spacecraft.noise.b_m'] == 'its own continued here'
    assert c['spacecraft.plain'] == ''
    assert set(c) == {'spacecraft.mass_kg', 'spacecraft.noise.a_m', 'spacecraft.noise.b_m',
                      'spacecraft.list_m', 'spacecraft.plain'}


def test_recording_checks_notes_each_getter_and_only_inside():
    p = {'a': {'x_m': 2.0, 'n': 3, 's': 'mekf', 'v': [1.0, 2.0]}}
    P.get_float(p, 'a.x_m', min=0.0)                 # outside: nothing kept anywhere
    with P.recording_checks() as seen:
        P.get_float(p, 'a.x_m', positive=True, max=5.0)
        P.get_int(p, 'a.n', min=1)
        P.get_str(p, 'a.s', choices=('mekf', 'st_kf'))
        P.get_vector(p, 'a.v', 2)
        with pytest.raises(P.ConfigError):
            P.get_float(p, 'a.missing')
    assert seen == {'a.x_m': 'finite number, > 0, <= 5', 'a.n': 'integer, >= 1',
                    'a.s': 'one of mekf, st_kf', 'a.v': '2 finite numbers',
                    'a.missing': 'finite number'}
    assert P._CHECKS is None


@pytest.fixture(scope='module')
def paper():
    files = S.config_files() + [S.scenario_file('paper')]
    return files, {e.name: e for e in L.reference(files, {}, list(SPACECRAFT))}


def test_reference_holds_every_declared_name_with_its_check(paper):
    files, entries = paper
    assert set(entries) == set(P.declared_names(S.config_files()))
    est = entries['navigation.estimator']
    assert est.default == 'mekf' and est.declared_in == 'gw_navigation/config/navigation.yaml'
    assert est.check.startswith('one of ') and 'st_kf' in est.check and 'small_angle' in est.check
    m = entries['spacecraft.mass_kg']
    assert (m.unit, m.check, m.default) == ('kg', 'finite number, > 0', 700.0)
    assert 'Table 1' in m.comment
    # the flight software's copy is its own parameter, declared in its own file
    assert entries['onboard.spacecraft.mass_kg'].declared_in == 'gw_navigation/config/onboard.yaml'
    # most parameters are checked by the module that reads them
    checked = sum(1 for e in entries.values() if e.check)
    assert checked > 0.6 * len(entries), checked


def test_reference_says_what_a_scenario_and_the_command_line_change():
    files = S.config_files() + [S.scenario_file('paper_dispersed')]
    entries = {e.name: e for e in L.reference(files, {'navigation.estimator': 'st_kf'}, ['a'])}
    e = entries['navigation.estimator']
    assert (e.run_value, e.set_by, e.default) == ('st_kf', '-p', 'mekf')
    u = entries['navigation.pointing.use_aoa']
    assert u.default is True and u.run_value is False
    assert u.set_by == 'gw_dynamics/config/scenarios/paper_dispersed.yaml'
    text = L.format_text(list(entries.values()))
    assert 'navigation.estimator = st_kf (set by -p; package default mekf)' in text


def test_docs_parameters_md_is_current(paper):
    """docs/parameters.md is generated (scripts/run.sh --list-params md): regenerate it when
    a declaration or a check changes."""
    files, entries = paper
    want = L.format_markdown(list(entries.values()), 'gw-pointing parameters')
    have = (REPO / 'docs' / 'parameters.md').read_text()
    assert have == want, 'docs/parameters.md is stale: scripts/run.sh --list-params md > docs/parameters.md'
