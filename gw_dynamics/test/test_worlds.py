"""Two parameter worlds: the truth (plant, sensors, link delay) and the flight software's own
knowledge (navigation, DFACS) never share a parameter, and a flight node is never given a
truth file (gw_dynamics.framework.params worlds, gw_dynamics.runner.spec.world_files)."""
import re
from pathlib import Path

import pytest

from gw_dynamics.runner.spec import (NodeSpec, config_file_names, config_files, scenario_file,
                                     set_ros_args, world_files)
from gw_dynamics.framework.params import (FLIGHT_GROUPS, RUN_GROUPS, TRUTH_GROUPS, ConfigError,
                                          flatten, load_node_params, read_params_file,
                                          world_of_fqn)

REPO = Path(__file__).resolve().parents[2]
FLIGHT = ('/sc_a/navigation', '/sc_b/dfacs')
TRUTH = ('/sc_a/plant', '/sc_c/sensors', '/link_delay')


def groups(params: dict) -> set[str]:
    return set(params)


def keys_of(path) -> set[str]:
    return {k for sec in read_params_file(path).values() for k in sec}


def test_roles_belong_to_their_worlds():
    assert [world_of_fqn(f) for f in FLIGHT] == ['flight', 'flight']
    assert [world_of_fqn(f) for f in TRUTH] == ['truth'] * 3
    assert world_of_fqn('/recorder') == world_of_fqn('/player') == 'run'
    assert not (TRUTH_GROUPS & FLIGHT_GROUPS) and not (RUN_GROUPS & (TRUTH_GROUPS | FLIGHT_GROUPS))


@pytest.mark.parametrize('scenario', ['paper', 'paper_dispersed', 'acquisition', 'large_angle',
                                      'smoke', 'faults'])
def test_each_node_sees_its_own_world_only(scenario):
    files = config_files() + [scenario_file(scenario)]
    for fqn in FLIGHT:
        p = load_node_params(files, fqn)
        assert groups(p) <= RUN_GROUPS | FLIGHT_GROUPS, (fqn, groups(p))
        assert 'onboard' in p and 'navigation' in p and 'dfacs' in p
    for fqn in TRUTH:
        p = load_node_params(files, fqn)
        assert groups(p) <= RUN_GROUPS | TRUTH_GROUPS, (fqn, groups(p))
        assert 'spacecraft' in p and 'orbit' in p
        # the dispersion table is truth: the truth's nodes have it, the flight's never
        assert ('dispersions' in p) == (scenario in ('paper_dispersed', 'acquisition')), fqn
        # so is the fault schedule
        assert ('faults' in p) == (scenario == 'faults'), fqn
    for fqn in FLIGHT:
        assert 'dispersions' not in load_node_params(files, fqn)
        assert 'faults' not in load_node_params(files, fqn)
    # the package files each hold one world (sim.yaml: the run-wide settings)
    for pkg, names in config_file_names().items():
        for f in (x for x in config_files() if x.parent.parent.name == pkg):
            g = {k.split('.')[0] for k in keys_of(f)}
            allowed = RUN_GROUPS | (TRUTH_GROUPS if pkg == 'gw_dynamics' else FLIGHT_GROUPS)
            assert g <= allowed, (f, g - allowed)


def test_a_truth_only_change_leaves_the_knowledge_untouched(tmp_path):
    """Another spacecraft mass, sensor noise and orbit in the truth (as a changed file, a
    scenario section and as -p): every flight node's parameters stay the same, and the files
    the flight nodes are given have the same contents."""
    base = config_files() + [scenario_file('paper')]
    changed = []
    for f in base:
        if f.name == 'spacecraft.yaml':
            g = tmp_path / 'spacecraft.yaml'
            g.write_text(f.read_text().replace('mass_kg: 700.0', 'mass_kg: 710.0'))
            changed.append(g)
        else:
            changed.append(f)
    extra = tmp_path / 'truth_scenario.yaml'
    extra.write_text('/**:\n  ros__parameters:\n    sensors:\n      star_tracker:\n'
                     '        mean_abs_error_rad: 9.0e-6\n    orbit:\n      arm_m: 2.5e+9\n'
                     '    navigation:\n      estimator: st_kf\n')
    over = {'spacecraft.tm.mass_kg': 2.0, 'plant.initial.rate_b_radps': [1e-7, 0.0, 0.0]}
    for fqn in FLIGHT:
        before = load_node_params(base, fqn)
        after = load_node_params(changed + [extra], fqn, over)
        assert after.pop('navigation')['estimator'] == 'st_kf'     # the flight part is taken ...
        before.pop('navigation')
        assert after == before                                    # ... and nothing of the truth
    for fqn in TRUTH[:2]:
        t = load_node_params(changed + [extra], fqn, over)
        assert t['spacecraft']['mass_kg'] == 710.0 and t['spacecraft']['tm']['mass_kg'] == 2.0
        assert t['orbit']['arm_m'] == 2.5e9
    # the nodes' command lines: the files the flight node is given hold the same parameters
    # (and no truth parameter); the plant's hold the changed truth
    def node_files(files, d):
        specs = [NodeSpec('navigation', 'a', 'navigation', '/sc_a', 'x', 'y'),
                 NodeSpec('plant', 'a', 'plant', '/sc_a', 'x', 'y')]
        set_ros_args(specs, files, d)
        return [[Path(a) for a in s.ros_args if a.endswith('.yaml')] for s in specs]
    nav_a, _ = node_files(base, tmp_path / 'a')
    nav_b, plant_b = node_files(changed + [extra], tmp_path / 'b')
    for f in nav_b:
        assert not {k.split('.')[0] for k in keys_of(f)} & TRUTH_GROUPS, f
    pa = load_node_params(nav_a, '/sc_a/navigation', world='all')
    pb = load_node_params(nav_b, '/sc_a/navigation', world='all')
    assert pb.pop('navigation') != pa.pop('navigation') and pb == pa
    assert load_node_params(plant_b, '/sc_a/plant')['spacecraft']['mass_kg'] == 710.0


def test_flight_nodes_are_never_given_a_truth_file(tmp_path):
    """world_files: pure files as they are, mixed files (scenario, a user's file, the
    launcher's overrides) split into filtered copies, every parameter's group checked."""
    mixed = tmp_path / 'mine.yaml'
    mixed.write_text('/**:\n  ros__parameters:\n    sim: {duration_s: 10.0}\n'
                     '    plant: {noise: false}\n    dfacs: {feedforward: false}\n'
                     '/sc_b/navigation:\n  ros__parameters:\n    navigation: {estimator: st_kf}\n'
                     '    sensors: {mosa_angle: {asd_rad: 1.0e-6}}\n')
    files = config_files() + [scenario_file('large_angle'), mixed]
    w = world_files(files, tmp_path / 'split')
    for world, bad in (('flight', TRUTH_GROUPS), ('truth', FLIGHT_GROUPS),
                       ('run', TRUTH_GROUPS | FLIGHT_GROUPS)):
        for f in w[world]:
            got = {k.split('.')[0] for k in keys_of(f)}
            assert not got & bad, (world, f, got & bad)
    assert not any(f.parent.parent.name == 'gw_dynamics' and f.name != 'sim.yaml'
                   for f in w['flight'])
    assert not any(f.parent.parent.name in ('gw_navigation', 'gw_dfacs') for f in w['truth'])
    split = [f for f in w['flight'] if f.parent == tmp_path / 'split']
    n = len(config_files())
    assert [f.name for f in split] == [f'{n:02d}_large_angle.flight.yaml', f'{n + 1:02d}_mine.flight.yaml']
    doc = read_params_file(split[-1])
    assert doc == {'/**': {'sim.duration_s': 10.0, 'dfacs.feedforward': False},
                   '/sc_b/navigation': {'navigation.estimator': 'st_kf'}}
    # same parameters for the nodes as load_node_params gives the kernel
    for fqn in ('/sc_b/navigation', '/sc_b/sensors'):
        assert load_node_params(w[world_of_fqn(fqn)], fqn) == load_node_params(files, fqn)
    bad = tmp_path / 'typo.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    navigaton: {estimator: st_kf}\n')
    with pytest.raises(ConfigError, match="typo.yaml.*unknown group 'navigaton'"):
        world_files(files + [bad], tmp_path / 'split2')
    with pytest.raises(ConfigError, match="-p.*unknown group 'sensor'"):
        load_node_params(files, '/sc_a/sensors', {'sensor.x': 1.0})


def test_knowledge_is_the_nominal_truth_where_both_describe_the_same_thing():
    """At nominal (the `paper` scenario) the on-board database says what the universe is:
    every on-board mass property, actuator, payload and orbit value equals its truth
    counterpart, and the sensors' datasheet noise is the simulated sensors' nominal noise."""
    files = config_files()
    k = flatten(load_node_params(files, '/sc_a/navigation')['onboard'])
    t = flatten(load_node_params(files, '/sc_a/plant'))
    shared = {n: v for n, v in k.items() if not n.startswith('sensors.')}
    assert len(shared) > 40
    for n, v in shared.items():
        assert n in t and t[n] == v, (n, v, t.get(n))
    for n, v in k.items():
        if n.startswith('sensors.'):
            assert t[n] == v, (n, v, t.get(n))


# mission evaluation beside the flight code (ground tools: they read the truth to judge it)
EVALUATION = {'analysis.py', 'report.py', 'monte_carlo.py', 'error_budget.py', 'paa_year.py',
              'nees_coverage.py'}


def test_flight_code_names_no_truth_parameter():
    """The navigation and DFACS flight sources read on-board parameters only: no string in
    them names a truth group's parameter (``spacecraft.``, ``sensors.``, ``orbit.`` ... outside
    ``onboard.``). The evaluation tools beside them (metrics, reports, Monte Carlo, error
    budget, one-year PAA, NEES coverage) judge the truth and are left out."""
    pat = re.compile(r"""['"](%s)\.[a-z_]""" % '|'.join(sorted(TRUTH_GROUPS)))
    hits = []
    for pkg in ('gw_navigation', 'gw_dfacs'):
        for f in (REPO / pkg / pkg).rglob('*.py'):
            if f.name in EVALUATION:
                continue
            for i, line in enumerate(f.read_text().splitlines(), 1):
                if pat.search(line):
                    hits.append(f'{f.relative_to(REPO)}:{i}: {line.strip()}')
    assert not hits, '\n'.join(hits)
