"""One command-line convention for every script (README, "Command-line conventions"): --help
prints usage, options and the exit status without setting anything up or running anything;
an unknown option is exit 2; -q/--quiet everywhere; scenario names listed where a scenario
is chosen; plain text, no reStructuredText markup."""
import subprocess

import pytest

from gwtest.runner import REPO

PY_SCRIPTS = ['run', 'replay', 'report', 'bag_recover', 'paa_year', 'synthesize_hinf', 'bench',
              'monte_carlo', 'campaign', 'error_budget', 'netns_run', 'host']
SHELL_SCRIPTS = ['bootstrap', 'test', 'dask']
SCENARIO_CHOOSERS = ['run', 'monte_carlo', 'campaign', 'error_budget', 'bench']


def _sh(script, *args, timeout=120):
    return subprocess.run([str(REPO / 'scripts' / f'{script}.sh'), *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize('script', PY_SCRIPTS + SHELL_SCRIPTS)
def test_help_prints_and_runs_nothing(script):
    r = _sh(script, '--help')
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout
    assert f'scripts/{script}.sh' in out
    assert 'Exit status' in out
    for markup in ('``', ':class:', ':func:', ':mod:', 'python -m '):
        assert markup not in out, f'{markup!r} in the help of {script}.sh'
    # nothing was set up or checked, no progress of any kind
    assert '[bootstrap]' not in r.stderr and 'gw_run' not in r.stderr, r.stderr[-2000:]
    if script in PY_SCRIPTS:
        assert out.startswith(f'usage: scripts/{script}.sh')
        assert '-q, --quiet' in out
    if script in SCENARIO_CHOOSERS:
        for name in ('paper', 'paper_dispersed', 'acquisition', 'large_angle', 'smoke'):
            assert name in out


def test_mcap_writer_bench_help():
    r = _sh('bench', '--mcap-writer', '--help')
    assert r.returncode == 0 and r.stdout.startswith('usage: scripts/bench.sh --mcap-writer')


@pytest.mark.parametrize('script', PY_SCRIPTS + ['bootstrap'])
def test_an_unknown_option_is_exit_2(script):
    r = _sh(script, '--no-such-option')
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert 'error' in r.stderr and '--no-such-option' in r.stderr
    assert 'Traceback' not in r.stderr


def test_test_sh_passes_pytest_help_on():
    r = _sh('test', '--pytest-help')
    assert r.returncode == 0 and '--deselect' in r.stdout      # pytest's own option list


def test_list_params():
    """run.sh --list-params: every declared parameter with its value, unit, check and file;
    what the scenario and -p set is said; a misspelt name is still exit 2."""
    r = _sh('run', '--scenario', 'paper_dispersed', '-p', 'navigation.estimator:=st_kf',
            '--list-params')
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.splitlines()
    assert ('navigation.estimator = st_kf (set by -p; package default mekf)  '
            '(one of mekf, star_tracker, st_kf, small_angle)') in lines
    i = lines.index('spacecraft.mass_kg = 700 [kg]  (finite number, > 0)')
    assert lines[i + 1].startswith('    gw_dynamics/config/spacecraft.yaml: ')
    assert len(lines) > 400
    r = _sh('run', '-p', 'navigation.estimatr:=st_kf', '--list-params')
    assert r.returncode == 2 and 'did you mean navigation.estimator' in r.stderr


def test_report_of_a_directory_without_a_bag_is_exit_2(tmp_path):
    (tmp_path / 'summary.json').write_text('{"step_ns": 100000000}')
    r = _sh('report', str(tmp_path))
    assert r.returncode == 2 and f'no bag in {tmp_path / "bag"}' in r.stderr, r.stderr
    assert 'Traceback' not in r.stderr
    r = _sh('report', str(tmp_path / 'nowhere'))
    assert r.returncode == 2 and 'is not a run directory (it does not exist)' in r.stderr


def test_every_run_ends_with_its_key_results(tmp_path):
    """On stdout, also without the metrics (--no-report): the messages and what was lost."""
    from gwtest.runner import run
    r = run(tmp_path / 'k', '--scenario', 'smoke', '--duration', '2', '--no-report').check_ok()
    assert 'metrics: none in the summary' in r.stdout
    assert 'messages: ' in r.stdout and 'lost: none' in r.stdout, r.stdout


def test_a_report_of_one_runs_summary_with_another_runs_bag_is_refused(tmp_path):
    """summary.json and the bag carry the run's identity; report.sh refuses a pair of two
    runs (a bag copied over another run's), exit 2, naming both."""
    import json
    import shutil

    from gw_dynamics.bag.shards import bag_custom_data
    from gwtest.runner import run
    runs = [run(tmp_path / f'r{i}', '--scenario', 'smoke', '--duration', '1', '--no-report').check_ok()
            for i in (1, 2)]
    ids = [r.summary['run_id'] for r in runs]
    assert ids[0] != ids[1] and all(len(i) == 12 for i in ids)
    for r, i in zip(runs, ids):
        assert bag_custom_data(r.dir / 'bag')['gw_pointing.run_id'] == i
    shutil.rmtree(runs[0].dir / 'bag')
    shutil.copytree(runs[1].dir / 'bag', runs[0].dir / 'bag')
    r = _sh('report', str(runs[0].dir))
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert f'is of run {ids[0]}, but the bag in {runs[0].dir / "bag"} of run {ids[1]}' in r.stderr
    assert json.loads((runs[0].dir / 'summary.json').read_text())['run_id'] == ids[0]
    assert not (runs[0].dir / 'report').exists()


def test_an_interrupted_error_budget_stops_its_workers_and_says_so(tmp_path):
    """Started with SIGINT ignored, as a background job of a shell without job control
    inherits it: a SIGINT still ends the budget at once, exit 130 and a line that says what
    is kept (nothing), its worker processes gone, no traceback."""
    import os
    import signal
    import time
    out = tmp_path / 'budget'
    p = subprocess.Popen([str(REPO / 'scripts' / 'error_budget.sh'), '--seeds', '1',
                          '--duration', '300', '--jobs', '2', '--out', str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        err = []
        for line in p.stderr:                    # its first finished task
            err.append(line)
            if '[1/' in line:
                break
        assert any('[1/' in x for x in err), ''.join(err)[-3000:]
        p.send_signal(signal.SIGINT)
        so, se = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    se = ''.join(err) + se
    assert p.returncode == 130, se[-3000:]
    assert 'error_budget: interrupted: nothing written' in se
    assert 'Traceback' not in se, se[-3000:]
    assert not out.exists()                   # the directory it made for it is gone
    # the workers (its process group) end with it
    for _ in range(100):
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        raise AssertionError('worker processes of the interrupted budget still run')


def test_the_monte_carlo_help_shows_its_own_defaults():
    """monte_carlo.sh is the campaign with other defaults: its help says them, not the
    campaign's."""
    import re
    mc = re.sub(r'\s+', ' ', _sh('monte_carlo', '--help').stdout)
    camp = re.sub(r'\s+', ' ', _sh('campaign', '--help').stdout)
    for text in ('(default: paper)', 'number of runs (default 20; --seeds N is the same)',
                 'per run (default: 1000)', '(default: 2; --jobs J is the same)',
                 'default runs/monte_carlo_SCENARIO_TIME'):
        assert text in mc, text
    assert '(default: paper_dispersed)' in camp and "per run (default: the scenario's)" in camp
    assert '(default: the usable cores)' in camp and 'monte_carlo_SCENARIO_TIME' not in camp


BAD_VALUE_SCENARIO = """/**:
  ros__parameters:
    plant:
      initial:
        attitude_error_rad: 5
"""


@pytest.mark.parametrize('script,args,said', [
    ('error_budget', ['--out', '{file}'], 'is a file, not a directory'),
    ('error_budget', ['--scenario', '{bad}'], 'plant.initial.attitude_error_rad must be a list'),
    ('error_budget', ['--duration', 'nan'], '--duration finite'),
    ('campaign', ['--scheduler', 'notanaddress'], 'a Dask scheduler address'),
    ('campaign', ['--dashboard', 'nonsense'], '[HOST]:PORT expected'),
    ('campaign', ['--duration', 'nan'], 'a finite number > 0'),
    ('campaign', ['-p', 'spacecraft.mass_kg:=-1'], 'spacecraft.mass_kg must be > 0'),
    ('run', ['-p', 'plant.initial.attitude_error_rad:=[1,2'], 'the value is not YAML'),
    ('run', ['-p', "plant.noise:='false'"], 'plant.noise must be true or false'),
    ('run', ['--domain-id', '300'], 'a ROS domain id must be 0-232'),
    ('run', ['--domain-id', '-1'], 'a ROS domain id must be 0-232'),
    ('run', ['--seed', '99999999999999999999999'], 'a run seed must be 0-'),
    ('run', ['--params-file', '{dir}'], 'is a directory, not a file'),
    ('run', ['-p', 'scenario.spacecraft:=[a,d]'], "unknown spacecraft 'd'"),
    ('campaign', ['-p', 'scenario.spacecraft:=[b,b]'], 'named twice'),
])
def test_a_bad_value_is_exit_2_before_anything_runs(tmp_path, script, args, said):
    """Values are checked as the modules check them, and the output place, before any run
    (an error budget with --out at a file once computed everything, then lost it)."""
    f = tmp_path / 'afile'
    f.write_text('')
    bad = tmp_path / 'bad.yaml'
    bad.write_text(BAD_VALUE_SCENARIO)
    args = [a.format(file=f, bad=bad, dir=tmp_path / 'adir') for a in args]
    (tmp_path / 'adir').mkdir()
    common = {'error_budget': ['--seeds', '1', '--duration', '5'],
              'campaign': ['--scenario', 'smoke', '--runs', '1', '--duration', '5',
                           '--out', str(tmp_path / 'c')],
              'run': ['--scenario', 'smoke', '--out', str(tmp_path / 'r')]}[script]
    if script == 'error_budget' and '--out' not in args:
        common += ['--out', str(tmp_path / 'e')]
    r = _sh(script, *common, *args)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert said in r.stderr and 'Traceback' not in r.stderr, r.stderr[-2000:]
    assert not any(p.name in ('c', 'r', 'e') for p in tmp_path.iterdir())   # nothing made
