"""scripts/campaign.sh end to end on Dask distributed: a LocalCluster of two workers; a
scheduler and two workers started as separate processes the way they are on a cluster
(scripts/dask.sh), one of them killed in the middle of a run; a campaign interrupted with
Ctrl-C and resumed; a run that raises. Every one gives the same campaign.json results (the
digest and the document without its execution blocks) as the clean LocalCluster campaign,
with every run once. A run of --engine ros (a real ROS run per task) gives the kernel's
metrics, and its bag, made by the report's reproduce command, holds the kernel's records
byte for byte."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

from gw_navigation.evaluation.campaign import strip_execution
from gwtest.checks import per_step_topics
from gwtest.kernel import kernel_payloads

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / 'scripts' / 'campaign.sh'
N_RUNS, DURATION = 6, 30
COMMON = ('--scenario', 'paper_dispersed', '--runs', str(N_RUNS), '--duration', str(DURATION),
          '--spacecraft', 'a')


def _env(**extra):
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.update(extra)
    return env


def _campaign(out: Path, *args, timeout=600, env=None):
    return subprocess.run([str(SCRIPT), *COMMON, '--out', str(out), *args], capture_output=True,
                          text=True, timeout=timeout, env=env or _env())


def _doc(out: Path) -> dict:
    return json.loads((out / 'campaign.json').read_text())


def _same_results(a: dict, b: dict) -> None:
    assert a['results_sha256'] == b['results_sha256']
    assert strip_execution(a) == strip_execution(b)


def _wait_for_run_files(out: Path, n: int, proc, timeout=300) -> None:
    deadline = time.monotonic() + timeout
    while len(list((out / 'runs').glob('*.json'))) < n:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < deadline, 'no run finished in time'
        time.sleep(0.2)


@pytest.fixture(scope='module')
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp('campaign') / 'local'
    r = _campaign(out, '--workers', '2', '--dashboard', ':0')
    assert r.returncode == 0, r.stderr[-4000:]
    return out, r


def test_local_cluster_campaign(local):
    out, r = local
    doc = _doc(out)
    assert doc['n_runs'] == N_RUNS and doc['n_ok'] == N_RUNS and doc['n_failed'] == 0
    assert [x['seed'] for x in doc['runs']] == list(range(1, N_RUNS + 1))
    assert len(list((out / 'runs').glob('*.json'))) == N_RUNS
    assert doc['execution']['workers'] == 2 and doc['execution']['ran'] == N_RUNS
    workers = {x['execution']['worker'] for x in doc['runs']}
    assert len(workers) == 2, workers                        # both workers took runs
    for x in doc['runs']:
        m = x['spacecraft']['a']
        assert all(0.0 < e < 1.0 for e in m['err']), m['err']
        assert set(m['baselines']) >= {'st_kf', 'small_angle'}
        assert x['dispersions']['a'], 'the drawn truth is kept per run'
    assert len({tuple(x['spacecraft']['a']['err']) for x in doc['runs']}) == N_RUNS
    agg = doc['aggregate']['a']['err']['x']
    assert agg['n'] == N_RUNS and agg['min'] <= agg['p5'] <= agg['p50'] <= agg['p95'] <= agg['max']
    assert len(doc['worst']) == 5 and doc['drivers']['a']
    # the progress line: done / running / failed, ETA, the dashboard
    assert f'{N_RUNS}/{N_RUNS} done, ' in r.stderr and ' failed, ETA ' in r.stderr
    assert 'dashboard http://' in r.stderr
    md = (out / 'report.md').read_text()
    assert '![err_hist.png](err_hist.png)' in md and '## The 5 worst runs' in md
    assert (out / 'err_hist.png').stat().st_size > 10000
    assert (out / 'err_vs_dispersion.png').stat().st_size > 10000
    assert doc['worst'][0]['command'] in md and 'scripts/run.sh --scenario paper_dispersed' in md
    # the same command again runs nothing and writes the same results
    again = _campaign(out, '--workers', '2', '--dashboard', ':0')
    assert again.returncode == 0, again.stderr[-3000:]
    assert f'{N_RUNS} of {N_RUNS} runs kept' in again.stderr
    _same_results(doc, _doc(out))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def test_scheduler_and_workers_by_hand_with_a_worker_killed_mid_run(local, tmp_path):
    """The cluster as a user starts it (scripts/dask.sh scheduler / worker, separate
    processes on loopback); a worker process is killed (SIGKILL) while it runs a task: the
    scheduler reruns that task on a worker (its nanny starts a new one), every run is there
    once, and the results are those of the LocalCluster campaign."""
    from distributed import Client
    port = _free_port()
    addr = f'tcp://127.0.0.1:{port}'
    dask_sh = str(REPO / 'scripts' / 'dask.sh')
    kw = dict(stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_env(),
              start_new_session=True)
    procs = [subprocess.Popen([dask_sh, 'scheduler', '--host', '127.0.0.1', '--port', str(port),
                               '--no-dashboard'], **kw)]
    try:
        for i in range(2):
            procs.append(subprocess.Popen([dask_sh, 'worker', addr, '--nthreads', '1',
                                           '--nworkers', '1', '--name', f'w{i}',
                                           '--no-dashboard'], **kw))
        deadline = time.monotonic() + 120
        client = None
        while client is None:
            try:
                client = Client(addr, timeout='5s')
            except (OSError, TimeoutError):
                assert time.monotonic() < deadline, 'the scheduler did not start'
                time.sleep(0.5)
        client.wait_for_workers(2, timeout=120)
        out = tmp_path / 'by_hand'
        camp = subprocess.Popen([str(SCRIPT), *COMMON, '--out', str(out), '--scheduler', addr],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=_env(), start_new_session=True)
        killed = None
        deadline = time.monotonic() + 300
        while killed is None:
            assert camp.poll() is None, camp.communicate()[1][-3000:]
            assert time.monotonic() < deadline, 'no task ever ran'
            busy = [(w, keys) for w, keys in client.processing().items() if keys]
            if busy:
                w, keys = busy[0]
                pid = client.run(os.getpid, workers=[w])[w]
                os.kill(pid, signal.SIGKILL)
                killed = (w, pid, [k.removeprefix('gw-run-') for k in keys])
            else:
                time.sleep(0.1)
        so, se = camp.communicate(timeout=600)
        assert camp.returncode == 0, se[-4000:]
        client.close()
    finally:
        _stop(procs)
    doc = _doc(out)
    assert doc['n_ok'] == N_RUNS and len(list((out / 'runs').glob('*.json'))) == N_RUNS
    assert doc['execution']['scheduler'] == addr
    # the runs in flight on the killed worker were run again by another worker process
    by_id = {x['id']: x for x in doc['runs']}
    for run_id in killed[2]:
        assert by_id[run_id]['status'] == 'ok'
        assert by_id[run_id]['execution']['pid'] != killed[1], run_id
    _same_results(_doc(local[0]), doc)


def test_interrupted_and_resumed(local, tmp_path):
    """Started with SIGINT ignored, as a background job of a shell without job control
    inherits it (a CI job): a SIGINT still interrupts it (seen once: such a campaign ran to
    its end), and the same command resumes it to the same results."""
    out = tmp_path / 'resumed'
    p = subprocess.Popen([str(SCRIPT), *COMMON, '--out', str(out), '--workers', '2',
                          '--dashboard', ':0'], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=_env(),
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    _wait_for_run_files(out, 1, p)
    p.send_signal(signal.SIGINT)
    so, se = p.communicate(timeout=120)
    assert p.returncode == 130, se[-3000:]
    assert 'interrupted; the runs finished so far are kept' in se
    kept = len(list((out / 'runs').glob('*.json')))
    assert 1 <= kept <= N_RUNS
    r = _campaign(out, '--workers', '2', '--dashboard', ':0')
    assert r.returncode == 0, r.stderr[-3000:]
    assert f'{kept} of {N_RUNS} runs kept' in r.stderr
    _same_results(_doc(local[0]), _doc(out))


def test_a_run_that_raises_is_recorded_and_the_campaign_goes_on(tmp_path):
    out = tmp_path / 'failing'
    env = _env(GW_TEST_CAMPAIGN_FAIL_SEEDS='2')
    r = subprocess.run([str(SCRIPT), '--scenario', 'paper_dispersed', '--runs', '3', '--duration',
                        '5', '--spacecraft', 'a', '--no-baselines', '--workers', '2',
                        '--dashboard', ':0', '--out', str(out)],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 1, r.stderr[-3000:]
    doc = _doc(out)
    assert doc['n_ok'] == 2 and doc['n_failed'] == 1
    assert doc['failed'][0]['seed'] == 2 and 'fails on purpose' in doc['failed'][0]['error']
    assert doc['aggregate']['a']['err']['x']['n'] == 2
    assert '## Failed runs' in (out / 'report.md').read_text()
    assert 'fails on purpose' in r.stderr
    # (a rerun tries a failed run again: test_kept_runs_are_reused_only_when_ok_... in
    # gw_navigation/test/test_campaign_summary.py)


def test_engine_ros_reproduces_the_worst_run_of_the_kernel(local, tmp_path):
    """The worst run's reproduce command, run as a task of --engine ros (scripts/run.sh
    --layout spacecraft on a ROS domain of its own): the same metrics as the kernel's task,
    and a bag holding the kernel's per-step records byte for byte."""
    from gwtest.bagview import Bag
    kdoc = _doc(local[0])
    worst = kdoc['worst'][0]
    assert f'--seed {worst["seed"]} ' in worst['command'] and '--layout spacecraft' in worst['command']
    out = tmp_path / 'ros'
    r = subprocess.run([str(SCRIPT), '--scenario', 'paper_dispersed', '--seed-list',
                        str(worst['seed']), '--duration', str(DURATION), '--spacecraft', 'a',
                        '--engine', 'ros', '--workers', '1', '--dashboard', ':0', '--out', str(out)],
                       capture_output=True, text=True, timeout=900, env=_env())
    assert r.returncode == 0, r.stderr[-4000:]
    rdoc = _doc(out)
    assert rdoc['n_ok'] == 1, rdoc['failed']
    got = rdoc['runs'][0]
    want = next(x for x in kdoc['runs'] if x['seed'] == worst['seed'])
    assert got['command'].split(' --out ')[0] == want['command'].split(' --out ')[0]
    for key in ('err', 'e_e_rad', 'e_m_rad', 'nees_attitude', 'control_error', 'baselines'):
        assert got['spacecraft']['a'][key] == want['spacecraft']['a'][key], key
    run_dir = next((out / 'ros').iterdir())
    bag = Bag(run_dir / 'bag').payloads()
    ref = kernel_payloads('paper_dispersed', float(DURATION), worst['seed'], ['a'])
    for topic in per_step_topics('a'):
        assert bag[topic] == ref[topic], f'{topic}: the ROS run and the kernel differ'
