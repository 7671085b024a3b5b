"""Params files: ROS section matching, nesting, validation with clear errors."""
import pytest

from gw_dynamics.framework.params import (ConfigError, get_float, get_vector, load_node_params,
                                          node_matches, read_params_file)


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize('pattern,fqn,expected', [
    ('/**', '/sc_a/plant', True), ('/**', '/link_delay', True),
    ('/**/plant', '/sc_a/plant', True), ('/**/plant', '/plant', True),
    ('/**/plant', '/sc_a/sensors', False), ('/sc_a/plant', '/sc_a/plant', True),
    ('/sc_a/plant', '/sc_b/plant', False), ('/sc_*/plant', '/sc_b/plant', True),
    ('plant', '/plant', True),
])
def test_section_patterns(pattern, fqn, expected):
    assert node_matches(pattern, fqn) is expected


def test_later_files_and_specific_sections_override(tmp_path):
    a = write(tmp_path, 'a.yaml', '/**:\n  ros__parameters:\n    sim: {step_ns: 100, duration_s: 1.0}\n'
              '    plant: {gain: 1.0}\n')
    b = write(tmp_path, 'b.yaml', '/sc_b/plant:\n  ros__parameters:\n    plant: {gain: 2.0}\n')
    assert load_node_params([a, b], '/sc_a/plant')['plant']['gain'] == 1.0
    p = load_node_params([a, b], '/sc_b/plant', {'sim.step_ns': 5})
    assert p['plant']['gain'] == 2.0 and p['sim']['step_ns'] == 5 and p['sim']['duration_s'] == 1.0


@pytest.mark.parametrize('text,match', [
    ('/**:\n  ros__parameters:\n    a: [1, 2.0]\n', 'mixes integers and floats'),
    ('/**:\n  ros__parameters:\n    a: []\n', 'empty list'),
    ('/**:\n  params:\n    a: 1\n', "exactly one key 'ros__parameters'"),
    ('/**:\n  ros__parameters:\n    a: .nan\n', 'finite'),
    ('- just\n- a list\n', 'top level must be a mapping'),
    ('/**:\n  ros__parameters:\n    a: [1\n', 'not valid YAML'),
])
def test_malformed_files_are_named_with_the_reason(tmp_path, text, match):
    p = write(tmp_path, 'bad.yaml', text)
    with pytest.raises(ConfigError, match=match) as e:
        read_params_file(p)
    assert 'bad.yaml' in str(e.value)


def test_typed_getters():
    p = {'x': {'m': 700.0, 'n': -1.0, 'v': [1.0, 2.0]}}
    assert get_float(p, 'x.m', positive=True) == 700.0
    with pytest.raises(ConfigError, match='x.n must be > 0'):
        get_float(p, 'x.n', positive=True)
    with pytest.raises(ConfigError, match='missing parameter x.q'):
        get_float(p, 'x.q')
    with pytest.raises(ConfigError, match='3 elements'):
        get_vector(p, 'x.v', 3)


def test_a_misspelt_parameter_or_node_is_named_with_the_closest_declared_ones(tmp_path):
    from gw_dynamics.framework.params import check_names, check_sections, declared_names
    f = tmp_path / 'base.yaml'
    f.write_text('/**:\n  ros__parameters:\n    navigation:\n      estimator: mekf\n'
                 '      tracker: {alpha: 0.1, beta: 0.01}\n')
    declared = declared_names([f])
    assert {'navigation.estimator', 'navigation.tracker.alpha', 'run.dir'} <= declared
    check_names(['navigation.estimator', 'run.id', 'dispersions.mass.sigma'], declared, '-p')
    with pytest.raises(ConfigError, match=r'-p: unknown parameter navigation.estimatr; '
                                          r'did you mean navigation.estimator\?'):
        check_names(['navigation.estimatr'], declared, '-p')
    with pytest.raises(ConfigError, match=r'unknown parameter navigation.zzz; the declared '
                                          r'navigation\.\* parameters'):
        check_names(['navigation.zzz'], declared, 'x.yaml')
    user = tmp_path / 'user.yaml'
    user.write_text('/sc_a/navigaton:\n  ros__parameters:\n    navigation:\n      estimator: st_kf\n')
    fqns = ['/sc_a/navigation', '/sc_a/plant', '/link_delay']
    with pytest.raises(ConfigError, match=r"section '/sc_a/navigaton' addresses no node.*"
                                          r"did you mean /sc_a/navigation"):
        check_sections(user, fqns)
    user.write_text('/**:\n  ros__parameters:\n    sim: {seed: 3}\n/sc_a/*:\n  ros__parameters:\n'
                    '    navigation: {estimator: st_kf}\n')
    check_sections(user, fqns)


def test_every_parameter_the_code_reads_is_declared():
    """The check of names refuses what is not declared, so every name the code reads (a
    literal in a get_* call) is in a package config file or LAUNCHER_PARAMS: a new parameter
    without a declaration fails here, not in a user's run."""
    import re
    from pathlib import Path
    from gw_dynamics.framework.params import CHECKED_ELSEWHERE, declared_names
    from gw_dynamics.runner.spec import config_files
    declared = declared_names(config_files())
    repo = Path(__file__).resolve().parents[2]
    pat = re.compile(r"get(?:_float|_int|_str|_bool|_str_list|_list|_vector)?\("
                     r"[\w.]+, *'([a-z0-9_.]+)'")
    read = set()
    for pkg in ('gw_dynamics', 'gw_navigation', 'gw_dfacs'):
        for src in (repo / pkg / pkg).rglob('*.py'):
            read.update(pat.findall(src.read_text()))
    assert len(read) > 80
    missing = sorted(n for n in read if n not in declared and not n.startswith(CHECKED_ELSEWHERE)
                     and '.' in n and not n.startswith('x.'))
    assert missing == []


def test_the_shipped_scenarios_pass_the_check_of_names():
    from gw_dynamics.runner.spec import check_parameters, config_files, scenario_file
    for name in ('paper', 'paper_dispersed', 'acquisition', 'large_angle', 'smoke'):
        check_parameters(config_files() + [scenario_file(name)], {})


def test_a_spacecraft_list_names_each_spacecraft_once():
    from gw_dynamics.framework.constants import spacecraft_list
    assert spacecraft_list('a, c') == ['a', 'c']
    with pytest.raises(ValueError, match="spacecraft a named twice in 'a,b,a'"):
        spacecraft_list('a,b,a')
    with pytest.raises(ValueError, match="unknown spacecraft 'd'"):
        spacecraft_list('a,d')


def test_the_scenarios_spacecraft_follow_the_command_lines_p():
    """-p scenario.spacecraft:=[...] chooses the spacecraft as the scenario file does (it
    was once read from the files only, and a -p of an unknown spacecraft passed silently)."""
    from gw_dynamics.runner.kernel import Kernel
    from gw_dynamics.runner.spec import config_files, scenario_file, scenario_settings
    files = config_files() + [scenario_file('paper')]
    assert scenario_settings(files)['spacecraft'] == ['a', 'b', 'c']
    assert scenario_settings(files, {'scenario.spacecraft': ['c', 'a']})['spacecraft'] == ['c', 'a']
    assert Kernel(files, {'scenario.spacecraft': ['b']}, prepare=False).spacecraft == ['b']
    for bad, said in ((['d'], "unknown spacecraft 'd'"), (['a', 'a'], 'named twice'),
                      ([], 'no spacecraft')):
        with pytest.raises(ConfigError, match=said):
            scenario_settings(files, {'scenario.spacecraft': bad})
        with pytest.raises(ConfigError, match=said):
            Kernel(files, {'scenario.spacecraft': bad}, prepare=False)
    for bad in (['a', 'd'], ['a,b'], [' a']):
        with pytest.raises(ValueError, match='unknown spacecraft'):
            Kernel(files, {}, bad, prepare=False)


def test_written_params_read_back_as_written(tmp_path):
    """A string that YAML 1.2 (our loader, and rcl) would read as a number is quoted when
    written: a random hex run id such as 272e80107489 once came back as inf and stopped a
    run."""
    from gw_dynamics.framework.params import dump_params
    vals = {'run': {'id': '272e80107489', 'other': '1e5', 'hex': 'ab12', 'n': 3, 'x': 1e-5,
                    'flag': True, 'word': 'yes_no', 'zeros': '040619260858', 'x0': '0x1f',
                    'digits': '123456789012', 'neg': '-0012'}}
    f = tmp_path / 'p.yaml'
    text = dump_params({'/**': {'ros__parameters': vals}})
    f.write_text(text)
    # quoted in the text: rcl's parser reads an unquoted 040619260858 as 40619260858.0 (a
    # run id once did, and every node of a replay refused its parameters)
    for v in ('272e80107489', '1e5', '040619260858', '0x1f', '123456789012', '-0012'):
        assert f"'{v}'" in text, (v, text)
    assert "'ab12'" not in text and 'ab12' in text
    got = read_params_file(f)['/**']
    assert got['run.zeros'] == '040619260858' and got['run.x0'] == '0x1f'
    assert got['run.digits'] == '123456789012' and got['run.neg'] == '-0012'
    assert got['run.id'] == '272e80107489' and got['run.other'] == '1e5'
    assert got['run.hex'] == 'ab12' and got['run.n'] == 3 and got['run.x'] == 1e-5
    assert got['run.flag'] is True and got['run.word'] == 'yes_no'
