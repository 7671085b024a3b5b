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
