"""The campaign's own logic (gw_navigation.evaluation.campaign), without a cluster: run
identities, the reproduce command, the summary's independence of the order the runs
finished in, failed runs kept out of the statistics, the dispersion drivers against scipy,
and a task that fails (a worker of other code; a run that raises) recorded, not raised.
The cluster itself (LocalCluster, a scheduler and workers by hand, a killed worker, resume)
is tested through scripts/campaign.sh in tests/test_campaign.py (another basename than this
file's: one pytest session collects both)."""
import copy
import json
import random

import numpy as np
import pytest
from scipy.stats import spearmanr

from gw_navigation.evaluation import campaign as C


@pytest.fixture(scope='module')
def specs():
    return C.make_specs([3, 1, 2], 40.0, 'paper_dispersed', ['a'], 'kernel', {'navigation.estimator': 'mekf'})


def test_run_ids_are_unique_per_setting(specs):
    assert len({s['id'] for s in specs}) == 3
    s = specs[0]
    assert s['id'].startswith('paper_dispersed_s3_40s_a_kernel_')
    assert C.run_id(s) == s['id']
    for field, value in [('seed', 4), ('duration_s', 41.0), ('spacecraft', ['b']),
                         ('engine', 'ros'), ('overrides', {}), ('inputs', '0' * 16),
                         ('extra_files', [['x.yaml', 'a: 1\n']]), ('baselines', False)]:
        t = dict(s, **{field: value})
        assert C.run_id(t) != s['id'], field


def test_reproduce_command_names_every_setting(specs):
    cmd = C.reproduce_command(specs[1])
    assert cmd[:2] == ['scripts/run.sh', '--scenario']
    text = ' '.join(cmd)
    for part in ('--scenario paper_dispersed', '--seed 1', '--duration 40', '--spacecraft a',
                 '--layout spacecraft', '-p navigation.estimator:=mekf', f'--out runs/{specs[1]["id"]}'):
        assert part in text, part
    assert C._ros_value([1.5, True]) == '[1.5,true]'


def fake_record(spec, rng, status='ok'):
    m = {'err': [float(x) for x in rng.uniform(0.6, 0.9, 3)],
         'e_e_rad': [float(x) for x in rng.uniform(5e-7, 1e-6, 3)],
         'e_m_rad': [5e-6] * 3, 'control_error': {'rms_rad': [1e-6] * 3}}
    disp = {'a': {'mass': {'value': float(rng.normal(600, 5))},
                  'cop': {'value': [float(x) for x in rng.normal(0, 1, 3)]}}}
    return {'id': spec['id'], 'spec': spec, 'status': status,
            'error': None if status == 'ok' else 'RuntimeError: broke',
            'result': None if status != 'ok' else {'seed': spec['seed'], 'spacecraft': {'a': m},
                                                   'dispersions': disp},
            'execution': {'wall_s': float(rng.uniform(1, 9)), 'worker': f'w{rng.integers(9)}'}}


def test_summary_is_the_same_whatever_order_and_workers(specs):
    rng = np.random.default_rng(5)
    recs = {s['id']: fake_record(s, rng) for s in specs}
    a = C.summarise(specs, recs, {'workers': 2}, {'scenario': 'x'})
    shuffled = list(specs)
    random.Random(3).shuffle(shuffled)
    other = copy.deepcopy(recs)
    for r in other.values():
        r['execution'] = {'wall_s': 99.0, 'worker': 'elsewhere'}
    b = C.summarise(shuffled, dict(reversed(list(other.items()))), {'workers': 7}, {'scenario': 'x'})
    assert a['results_sha256'] == b['results_sha256']
    assert C.strip_execution(a) == C.strip_execution(b)
    assert a != b                                     # the execution blocks do differ
    assert [r['seed'] for r in a['runs']] == [1, 2, 3]
    json.dumps(a)
    # the worst run is the lowest ERR of any axis
    lows = {r['seed']: min(r['spacecraft']['a']['err']) for r in a['runs']}
    assert a['worst'][0]['seed'] == min(lows, key=lows.get)
    assert a['worst'][0]['err'] == min(lows.values())
    # a changed result changes the digest
    recs[specs[0]['id']]['result']['spacecraft']['a']['err'][0] += 1e-12
    assert C.summarise(specs, recs)['results_sha256'] != a['results_sha256']


def test_failed_runs_are_listed_and_left_out_of_the_statistics(specs):
    rng = np.random.default_rng(2)
    recs = {s['id']: fake_record(s, rng) for s in specs}
    bad = specs[0]
    recs[bad['id']] = fake_record(bad, rng, status='failed')
    doc = C.summarise(specs[:], recs)
    assert doc['n_ok'] == 2 and doc['n_failed'] == 1 and doc['n_not_run'] == 0
    assert doc['failed'] == [{'id': bad['id'], 'seed': bad['seed'], 'error': 'RuntimeError: broke'}]
    assert doc['aggregate']['a']['err']['x']['n'] == 2
    good = [recs[s['id']]['result']['spacecraft']['a']['err'][0] for s in specs[1:]]
    assert doc['aggregate']['a']['err']['x']['mean'] == pytest.approx(np.mean(good), rel=1e-15)
    del recs[specs[1]['id']]
    assert C.summarise(specs, recs)['n_not_run'] == 1


def test_drivers_rank_by_spearman_against_scipy():
    rng = np.random.default_rng(11)
    specs = C.make_specs(list(range(1, 13)), 10.0, 'paper_dispersed', ['a'], 'kernel', {})
    recs = {}
    for s in specs:
        r = fake_record(s, rng)
        mass = r['result']['dispersions']['a']['mass']['value']
        r['result']['spacecraft']['a']['err'] = [0.9 - 1e-3 * (mass - 600), 0.95, 0.97]
        recs[s['id']] = r
    doc = C.summarise(specs, recs)
    ranked = doc['drivers']['a']
    assert ranked[0]['parameter'] == 'mass' and ranked[0]['spearman_rho'] == pytest.approx(-1.0)
    ok = [recs[s['id']]['result'] for s in specs]
    x = [r['dispersions']['a']['cop']['value'][1] for r in ok]
    y = [min(r['spacecraft']['a']['err']) for r in ok]
    got = next(d for d in ranked if d['parameter'] == 'cop[1]')
    assert got['spearman_rho'] == pytest.approx(spearmanr(x, y).statistic, rel=1e-12)
    assert {d['parameter'] for d in ranked} == {'mass', 'cop[0]', 'cop[1]', 'cop[2]'}


def test_a_worker_of_other_code_refuses_the_run(specs):
    s = dict(specs[0], inputs='0123456789abcdef')
    rec = C.run_task(s)
    assert rec['status'] == 'failed' and rec['result'] is None
    assert 'runs other code or configuration' in rec['error'] and '0123456789abcdef' in rec['error']
    assert rec['execution']['wall_s'] >= 0


def test_a_run_that_raises_is_a_failed_record(specs, monkeypatch):
    monkeypatch.setenv('GW_TEST_CAMPAIGN_FAIL_SEEDS', '3')
    rec = C.run_task(specs[0])
    assert rec['status'] == 'failed' and 'fails on purpose' in rec['error']
    assert 'Traceback' in rec['traceback']


def test_kept_runs_are_reused_only_when_ok_and_of_the_same_settings(specs, tmp_path):
    rng = np.random.default_rng(1)
    ok, failed = fake_record(specs[0], rng), fake_record(specs[1], rng, 'failed')
    C.keep(tmp_path, ok)
    C.keep(tmp_path, failed)
    assert C.load_kept(tmp_path, specs[0]) == json.loads(json.dumps(ok))
    assert C.load_kept(tmp_path, specs[1]) is None                  # failed: tried again
    assert C.load_kept(tmp_path, specs[2]) is None                  # never ran
    C.run_file(tmp_path, specs[2]).write_text('{"trunc')            # a cut file: run again
    assert C.load_kept(tmp_path, specs[2]) is None


def test_the_default_duration_is_the_scenarios():
    from gw_navigation.evaluation import monte_carlo as MC
    assert C.scenario_duration(MC.param_files('paper_dispersed'), {}) == 4000.0
    assert C.scenario_duration(MC.param_files('smoke'), {}) == 30.0
    assert C.scenario_duration(MC.param_files('paper'), {'sim.duration_s': 12.5}) == 12.5


def test_the_report_reads_the_runs_nees_together_and_names_the_coverage_tool(specs):
    """Runs with an attitude NEES: the report's consistency section has the pooled test and
    points to the tool that says what a consistent filter would score on per-run bands."""
    rng = np.random.default_rng(4)
    recs = {s['id']: fake_record(s, rng) for s in specs}
    for r, (m, ne) in zip(recs.values(), ((2.5, 10.0), (3.4, 20.0), (2.9, 5.0))):
        r['result']['spacecraft']['a']['nees_attitude'] = {
            'mean': m, 'n_effective': ne, 'n_samples': 1000, 'within_band': True}
    doc = C.summarise(specs, recs)
    assert doc['checks']['a']['nees_ensemble']['runs'] == 3
    md = C.to_markdown(doc, [])
    assert 'pooled 95 % band' in md
    assert 'python -m gw_navigation.evaluation.nees_coverage DIR/campaign.json' in md
    # without NEES (e.g. an estimator that gives no covariance) neither is said
    for r in recs.values():
        del r['result']['spacecraft']['a']['nees_attitude']
    assert 'nees_coverage' not in C.to_markdown(C.summarise(specs, recs), [])
