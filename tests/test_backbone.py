"""The ROS 2 backbone end to end: real processes started through scripts/run.sh.

Asserts on the recorded bags: every per-step topic holds every step in order with simulated
stamps; the three layouts give identical payloads; the same seed repeats and
another seed differs; a killed navigation process ends the run non-zero with the node and
the topic named and a readable bag; a process frozen at the end is named, not waited for;
SIGINT ends every process and finalises the bag; two runs at once do not cross-talk.
"""
import json
import os
import signal
import time

import pytest

from gwtest import Bag, assert_identical_to_reference, assert_no_reorder_no_drop, run, start
from gwtest.checks import per_step_topics
from gwtest.kernel import kernel_payloads
from gwtest.runner import finish

DURATION = '30'
N_STEPS = 300
STEP_NS = 100_000_000


@pytest.fixture(scope='module')
def runs(tmp_path_factory, gw_run):
    """Runs of the smoke scenario in run.sh's default layout (one process per spacecraft):
    seed 1 (the session's, shared with the replay tests), composed seed 1 with its nodes
    handing messages on through DDS, seed 2, and two seed-1 runs started at the same time; paper_dispersed seed 3 in
    the three layouts (composed with the in-process hand-over, its default)."""
    base = tmp_path_factory.mktemp('backbone')
    out = {}
    common = ('--scenario', 'smoke', '--duration', DURATION, '--no-report')
    out['ref'] = gw_run(*common, '--seed', '1')
    out['composed_dds'] = run(base / 'composed_dds', *common, '--seed', '1', '--layout', 'composed',
                              '-p', 'run.intra_process:=false').check_ok()
    out['seed2'] = run(base / 'seed2', *common, '--seed', '2').check_ok()
    # the dispersed truth (paper_dispersed) in the three layouts
    disp = ('--scenario', 'paper_dispersed', '--duration', DURATION, '--no-report', '--seed', '3')
    for layout in ('distributed', 'composed', 'spacecraft'):
        out[f'dispersed_{layout}'] = run(base / f'dispersed_{layout}', *disp,
                                         '--layout', layout).check_ok()
    t0 = time.monotonic()
    p1 = start(base / 'twin1', *common, '--seed', '1')
    p2 = start(base / 'twin2', *common, '--seed', '1')
    out['twin1'] = finish(p1, base / 'twin1', t0).check_ok()
    out['twin2'] = finish(p2, base / 'twin2', t0).check_ok()
    return out


def test_every_step_topic_holds_every_step_in_order(runs):
    r = runs['ref']
    bag = r.bag()
    topics = per_step_topics('abc')
    assert set(topics) <= set(bag.topics()), set(topics) - set(bag.topics())
    bag.load(topics)
    for topic in topics:
        assert_no_reorder_no_drop(bag.history(topic), STEP_NS, n_steps=N_STEPS)


def test_summary_accounts_for_every_message(runs):
    s = runs['ref'].summary
    assert s['status'] == 'ok' and s['errors'] == []
    assert s['seed'] == 1 and s['layout'] == 'spacecraft' and s['n_steps'] == N_STEPS
    assert s['sim_s'] == pytest.approx(N_STEPS * 0.1)
    assert s['wall_s'] > 0 and s['real_time_factor'] > 0
    roles = sorted({n['role'] for n in s['nodes']})
    assert roles == ['dfacs', 'link_delay', 'navigation', 'plant', 'recorder', 'sensors']
    assert len(s['nodes']) == 14 and len({n['pid'] for n in s['nodes']}) == 5
    topics = s['bag']['topics']
    for t in per_step_topics('abc'):
        assert topics[t]['published'] == topics[t]['recorded'] == N_STEPS, (t, topics[t])
    assert s['bag']['lost'] == {} and s['bag']['truncated_shards'] == []
    assert sum(t['recorded'] for t in topics.values()) == s['bag']['message_count']
    meta = (runs['ref'].bag_dir / 'metadata.yaml').read_text()
    assert 'storage_identifier: mcap' in meta


@pytest.mark.parametrize('ref,other,layout,n_procs', [
    ('ref', 'composed_dds', 'composed', 1),
    ('dispersed_distributed', 'dispersed_composed', 'composed', 1),
    ('dispersed_distributed', 'dispersed_spacecraft', 'spacecraft', 5)])
def test_layouts_give_identical_payloads(runs, ref, other, layout, n_procs):
    """One process per spacecraft (in-process within it, DDS between the spacecraft and the
    link delay) against composed through DDS (run.intra_process false); one process per node
    against composed (its nodes handing messages to each other in the process, the default)
    and against one process per spacecraft."""
    a, b = runs[ref].bag(), runs[other].bag()
    assert a.topics() == b.topics()
    a.load()
    b.load()
    for topic in a.topics():
        assert_identical_to_reference(b.history(topic), a.history(topic))
    s = runs[other].summary
    assert s['layout'] == layout
    assert len({n['pid'] for n in s['nodes']}) == n_procs
    if layout == 'spacecraft':
        by_pid = {}
        for n in s['nodes']:
            by_pid.setdefault(n['pid'], set()).add(n['spacecraft'])
        assert sorted(map(sorted, (v for v in by_pid.values() if v != {None}))) == [['a'], ['b'], ['c']]


@pytest.mark.parametrize('layout', ['composed', 'spacecraft'])
def test_dispersed_truth_is_reported_the_same_in_every_layout(runs, layout):
    """paper_dispersed (each spacecraft's truth drawn from the seed; its bytes are the same
    in every layout: test_layouts_give_identical_payloads): the draws reported in the
    summary and in the bag."""
    from gw_dynamics.bag.shards import read_metadata
    from gw_dynamics.framework.dispersions import META
    for r in (runs['dispersed_distributed'], runs[f'dispersed_{layout}']):
        d = r.summary['dispersions']
        assert sorted(d) == ['a', 'b', 'c'] and 'mass' in d['a'] and 'thruster_gain' in d['c']
        assert d['a']['mass']['value'] != d['b']['mass']['value'] != 700.0
        assert json.loads(read_metadata(r.bag_dir, META)['json']) == d
    assert runs['dispersed_distributed'].summary['dispersions'] == \
        runs[f'dispersed_{layout}'].summary['dispersions']
    assert runs['ref'].summary['dispersions'] == {'a': {}, 'b': {}, 'c': {}}


def test_same_seed_repeats_other_seed_differs(runs):
    a = runs['ref'].bag().payloads()
    c = runs['seed2'].bag().payloads()
    for topic in a:
        if topic.endswith('/sensors/frame'):
            assert a[topic] != c[topic], f'{topic} identical with another seed'
    # noise-free topics do not depend on the seed before the loop closes on the noise
    assert a['/clock'] == c['/clock']


def test_concurrent_runs_do_not_cross_talk(runs):
    a = runs['ref'].bag().payloads()
    for k in ('twin1', 'twin2'):
        b = runs[k].bag().payloads()
        assert set(a) == set(b)
        for topic in a:
            if topic == '/gw/status':     # the same records but for each run's identity
                assert_identical_to_reference(runs[k].history(topic), runs['ref'].history(topic))
                assert a[topic] != b[topic]
            else:
                assert a[topic] == b[topic], f'{topic} of {k} differs from the solo run'
    assert runs['twin1'].summary['domain_id'] != runs['twin2'].summary['domain_id']


def _pid_past(prog, step: int, not_pid=None, timeout_s: float = 180.0):
    """The pid of a node's process once its progress file says it passed ``step`` (a pid
    other than ``not_pid``: its restarted life)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            p = json.loads(prog.read_text())
            if p['started'] and p['next_step'] > step and p['pid'] != not_pid:
                return p['pid']
        except (OSError, ValueError):
            pass
        time.sleep(0.2)
    return None


def test_killed_navigation_twice_stops_the_run_and_names_it(tmp_path):
    """A killed flight process is restarted (test_faults: its rebuild); killed again within
    run.restart_window_s of its restart point, it stops the run, named."""
    out = tmp_path / 'killed'
    t0 = time.monotonic()
    # a watchdog short enough to name the killed node quickly, long enough that a node of a
    # live run is never taken for dead on a loaded host (4 s failed once at load ~6 on 2
    # cores: a plant stalled 4 s at its second step, before the kill)
    proc = start(out, '--scenario', 'smoke', '--duration', '3000', '--no-report',
                 '--timeout', '20', '--layout', 'distributed', '-p', 'run.restart_window_s:=600.0')
    prog = out / '.run' / 'progress' / 'sc_a__navigation.json'
    # past 300 steps: its shard (flushed every 64 kB, ~90 solutions) has data on disk
    pid = _pid_past(prog, 300)
    assert pid, 'navigation never made progress'
    os.kill(pid, signal.SIGKILL)
    pid2 = _pid_past(prog, 0, not_pid=pid)
    assert pid2, 'navigation was not restarted'
    os.kill(pid2, signal.SIGKILL)
    r = finish(proc, out, t0, timeout=180)
    assert r.returncode == 1, r.stderr[-3000:]
    assert '/sc_a/navigation' in r.stderr and 'SIGKILL' in r.stderr
    s = r.summary
    assert s['status'] == 'failed'
    assert any('/sc_a/navigation' in e and 'killed again' in e for e in s['errors']), s['errors']
    first, second = s['faults']['restarts']
    assert first['node'] == second['node'] == '/sc_a/navigation'
    assert first['restarted'] and not second['restarted']
    assert first['died_at_step'] > 300
    # the bag is closed and readable; the killed lives' shards are recovered up to their cut
    bag = Bag(r.bag_dir)
    h = bag.history('/sc_a/plant/truth')
    assert len(h) > 50 and h.steps == list(range(len(h)))
    assert s['bag']['truncated_shards'] == ['.shards/sc_a__navigation.mcap',
                                            '.shards/sc_a__navigation.r1.mcap']
    sol = bag.history('/sc_a/navigation/solution')
    assert 0 < len(sol) <= len(h) and sol.steps == list(range(len(sol)))


def test_a_process_that_stops_answering_at_the_end_is_named_not_waited_for(tmp_path):
    """The recorder frozen (SIGSTOP) once the run goes: nothing waits on its outputs, so no
    node's watchdog can name it; every other process still ends (their last messages'
    acknowledgements are waited for 10 s at most) and the supervisor names the recorder once
    it has not moved for 2 watchdog times + 15 s: exit 1, the bag readable, nothing hangs."""
    out = tmp_path / 'frozen'
    t0 = time.monotonic()
    # the default watchdog (10 s): a shorter one can stop a live run on a loaded host
    proc = start(out, '--scenario', 'smoke', '--duration', '300', '--no-report')
    prog = out / '.run' / 'progress'
    deadline = time.monotonic() + 180
    pid = None
    while time.monotonic() < deadline and proc.poll() is None and pid is None:
        try:                          # the start gate open (a plant stepped): stop it there
            if json.loads((prog / 'sc_a__plant.json').read_text())['next_step'] > 0:
                pid = json.loads((prog / 'recorder.json').read_text())['pid']
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.05)
    assert pid, 'the recorder never started'
    os.kill(pid, signal.SIGSTOP)
    try:
        r = finish(proc, out, t0, timeout=300)
    finally:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert r.returncode == 1, r.stderr[-3000:]
    s = r.summary
    assert s['status'] == 'failed'
    # (phase running, waiting for DONE statuses; or, stopped a moment later, done with its
    # shard not closed)
    assert any(e.startswith('/recorder (') and 'did not end' in e
               for e in s['errors']), s['errors']
    ends = {p['process']: (p['exit_code'], p['signal']) for p in s['processes']}
    assert ends.pop('recorder') == (None, signal.SIGKILL)     # stopped: only SIGKILL ends it
    assert all(e == (0, None) for e in ends.values()), ends
    bag = Bag(r.bag_dir)
    h = bag.history('/sc_a/plant/truth')
    assert h.steps == list(range(3000))


@pytest.mark.parametrize('layout', ['distributed', 'composed'])
def test_sigint_ends_every_process_and_finalizes_the_bag(tmp_path, layout):
    """SIGINT to run.sh: every node stops on it (each closes its own shard: none needs
    recovery), run.sh exits 130 and the bag holds every step up to the interruption."""
    out = tmp_path / layout
    t0 = time.monotonic()
    proc = start(out, '--scenario', 'smoke', '--duration', '3000', '--no-report',
                 '--layout', layout)
    progress = out / '.run' / 'progress'
    deadline = time.monotonic() + 180
    pids = {}
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            ps = [json.loads(p.read_text()) for p in progress.glob('*.json')]
        except (OSError, ValueError):
            ps = []
        plants = [p['next_step'] for p in ps if p['node'].endswith('/plant')]
        if len(ps) == 14 and min(plants) > 200:
            pids = {p['pid'] for p in ps}
            break
        time.sleep(0.2)
    assert pids, 'the run never made progress'
    os.kill(proc.pid, signal.SIGINT)
    r = finish(proc, out, t0, timeout=120)
    assert r.returncode == 130, r.stderr[-3000:]
    s = r.summary
    assert s['status'] == 'interrupted' and s['errors'] == ['run interrupted (SIGINT)']
    assert s['bag']['truncated_shards'] == [], s['bag']
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    bag = Bag(r.bag_dir)
    h = bag.history('/sc_a/plant/truth')
    assert 200 < len(h) < 30000 and h.steps == list(range(len(h)))
    # the summary counts the steps the bag holds whole (the progress files lag the loop)
    whole = []
    for topic in [f'/sc_{s}/{t}' for s in 'abc' for t in ('plant/truth', 'sensors/frame',
                                                          'navigation/solution', 'dfacs/cmd')]:
        steps = bag.history(topic).steps
        whole.append(next((i for i, k in enumerate(steps) if k != i), len(steps)))
    assert s['steps_done'] == min(whole) >= 200 and s['sim_s'] == pytest.approx(min(whole) * 0.1)


OBSERVER = r"""
import json, sys, time
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from gw_msgs.msg import SpacecraftTruth
rclpy.init()
node = rclpy.create_node('observer')
got = []
qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
node.create_subscription(SpacecraftTruth, '/sc_a/plant/truth', got.append, qos, raw=True)
print('subscribed', flush=True)
deadline = time.monotonic() + float(sys.argv[1])
while time.monotonic() < deadline and len(got) < int(sys.argv[2]):
    rclpy.spin_once(node, timeout_sec=0.2)
print(json.dumps([bytes(b).hex() for b in got]), flush=True)
"""


def test_composed_layout_still_publishes_to_subscribers_outside_it(tmp_path):
    """Composed: the nodes hand per-step messages to each other in the process, yet a
    subscriber outside it (here another process, as ``ros2 topic echo`` would be) receives
    them through DDS, the same bytes as the bag's."""
    import subprocess
    import sys
    domain = 201 + os.getpid() % 20
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    obs = subprocess.Popen([sys.executable, '-c', OBSERVER, '120', '200'], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert obs.stdout.readline().strip() == 'subscribed'
        # long enough for discovery to match the observer (it is not in the start gate)
        r = run(tmp_path / 'composed', '--scenario', 'smoke', '--duration', '300', '--no-report',
                '--layout', 'composed', '--domain-id', str(domain)).check_ok()
        so, se = obs.communicate(timeout=180)
    finally:
        obs.kill()
    # DDS pads a sample to a multiple of 4 bytes on the wire (the codec accepts that)
    seen = [bytes.fromhex(h) for h in json.loads(so.strip().splitlines()[-1])]
    assert len(seen) >= 100, (len(seen), se[-2000:])
    recorded = r.bag().payloads()['/sc_a/plant/truth']
    i = next(j for j, d in enumerate(recorded) if d == seen[0][:len(d)])   # matched from here
    for d, o in zip(recorded[i:], seen):
        assert o[:len(d)] == d and o[len(d):] == bytes(len(o) - len(d)) and len(o) - len(d) < 4


@pytest.mark.parametrize('name,scenario,seed', [('ref', 'smoke', 1),
                                                ('dispersed_distributed', 'paper_dispersed', 3)])
def test_kernel_without_middleware_gives_the_same_bytes(runs, name, scenario, seed):
    """The numeric kernel (every module in one loop, no ROS) reproduces the recorded
    per-step messages bit for bit: the nodes add transport, not behaviour (the dispersed
    truth too: the plants and sensors draw it from their parameters in either)."""
    got = kernel_payloads(scenario, float(DURATION), seed)
    bag = runs[name].bag().payloads()
    for topic in per_step_topics('abc'):
        assert got[topic] == bag[topic], f'{topic}: kernel and nodes differ'


def test_two_runs_on_one_domain_never_mix(tmp_path, monkeypatch):
    """Two runs on one explicit ROS domain. On this machine the second is refused before it
    starts (exit 2, the domain named, nothing written). One that did not take this machine's
    lock (a run of another host on the network; here: another lock folder) is seen by its
    nodes through the first run's status (NodeStatus.run_id): it stops, naming the other
    run. The first run (long enough to outlive the second's start-up on a loaded host) either
    stops too, naming it, or goes on with exactly the data of a solo run (checked on what it
    recorded until it is interrupted): never with the other run's messages in it."""
    domain = 221 + os.getpid() % 11
    common = ('--scenario', 'smoke', '--no-report', '--domain-id', str(domain))
    t0 = time.monotonic()
    a = start(tmp_path / 'A', *common, '--duration', '3000', '--seed', '1')
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / 'A' / '.run' / 'run.json').exists():     # A holds the domain
            assert a.poll() is None and time.monotonic() < deadline, 'run A did not start'
            time.sleep(0.2)
        b = run(tmp_path / 'B', *common, '--duration', '10', '--seed', '2', timeout=120)
        assert b.returncode == 2, b.stderr[-2000:]
        assert f'ROS domain {domain} is in use by another gw-pointing run' in b.stderr
        assert not (tmp_path / 'B').exists()
        monkeypatch.setenv('GW_DOMAIN_LOCK_DIR', str(tmp_path / 'other_host_locks'))
        c = run(tmp_path / 'C', *common, '--duration', '10', '--seed', '2', timeout=300)
        monkeypatch.delenv('GW_DOMAIN_LOCK_DIR')
        assert a.poll() is None or a.returncode != 0, 'run A ended before run C could meet it'
        assert c.returncode == 1, c.stderr[-3000:]
        assert 'of another run' in c.stderr and f'ROS domain {domain}' in c.stderr, c.stderr[-3000:]
        try:
            a.wait(timeout=30)          # A stops by itself when it saw C's status
        except Exception:  # noqa: BLE001 - still running: it did not see C; stop it
            os.killpg(a.pid, signal.SIGINT)
        ra = finish(a, tmp_path / 'A', t0, timeout=300)
    finally:
        if a.poll() is None:
            os.killpg(a.pid, signal.SIGKILL)
    if ra.returncode == 1:
        assert 'of another run' in ra.stderr, ra.stderr[-3000:]
        return
    assert ra.returncode == 130, ra.stderr[-3000:]
    bag = ra.bag().payloads()
    n = ra.summary['steps_done']
    assert n > 10
    ref = kernel_payloads('smoke', 3000.0, 1, n_steps=n + 1)
    for topic in per_step_topics('abc'):
        got = bag[topic]
        assert got and got == ref[topic][:len(got)], f'{topic}: run A holds data of another run'


@pytest.mark.parametrize('args,message', [
    (('-p', 'navigation.estimatr:=st_kf'),
     'unknown parameter navigation.estimatr; did you mean navigation.estimator?'),
    (('-p', 'navigation.estimator:=bogus'),
     "/sc_a/navigation: parameter navigation.estimator must be one of"),
    (('-p', 'spacecraft.mass_kg:=-5'), '/sc_a/plant: parameter spacecraft.mass_kg must be > 0'),
    (('--params-file', 'SECTION'), "section '/sc_b/navigaton' addresses no node of a run; "
                                   'did you mean /sc_b/navigation'),
    (('--spacecraft', 'a,a'), "spacecraft a named twice in 'a,a'"),
])
def test_a_bad_parameter_stops_before_anything_starts(tmp_path, args, message):
    """A misspelt name (on the command line or as a params file's node), or a value its node
    would refuse: exit 2 naming it, before any process starts or anything is written."""
    if 'SECTION' in args:
        f = tmp_path / 'user.yaml'
        f.write_text('/sc_b/navigaton:\n  ros__parameters:\n    navigation:\n      estimator: st_kf\n')
        args = ('--params-file', str(f))
    r = run(tmp_path / 'out', '--scenario', 'smoke', '--duration', '5', *args, timeout=120)
    assert r.returncode == 2 and message in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / 'out').exists()


def test_replay_refuses_a_misspelt_parameter(runs, tmp_path):
    """replay.sh with a misspelt -p would otherwise replay unchanged and report 'identical'."""
    r = run(tmp_path / 'rep', str(runs['ref'].bag_dir), '--nodes', 'navigation',
            '-p', 'navigation.estimatr:=st_kf', script='replay.sh', timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert 'unknown parameter navigation.estimatr; did you mean navigation.estimator?' in r.stderr


@pytest.mark.parametrize('damage', ['half', 'random'])
def test_a_report_on_a_damaged_bag_says_so(runs, tmp_path, damage):
    """report.sh on a run whose bag was cut in half or overwritten: the report, summary.json
    (report_input) and the exit status (3) say what it was computed from; the metrics of
    the complete run are kept, not overwritten by those of the readable part."""
    import shutil
    import subprocess
    from gwtest.runner import REPO
    run_dir = tmp_path / 'run'
    shutil.copytree(runs['ref'].dir, run_dir)
    f = run_dir / 'bag' / 'bag_0.mcap'
    size = f.stat().st_size
    f.write_bytes(f.read_bytes()[:size // 2] if damage == 'half' else os.urandom(size))
    for extra in ([], ['--recompute']):
        # one spacecraft's figures: what is said about the input does not depend on them
        r = subprocess.run([str(REPO / 'scripts' / 'report.sh'), str(run_dir), '--spacecraft', 'a',
                            *extra],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 3, r.stderr[-2000:]
        assert 'the bag is damaged or partial' in r.stderr
        text = (run_dir / 'report' / 'report.md').read_text()
        assert '**The bag is damaged or partial**' in text
        inp = json.loads((run_dir / 'summary.json').read_text())['report_input']
        assert inp['complete'] is False and inp['readable_s'] < 30.0
        assert inp['messages_readable'] < inp['messages_declared']
    s = json.loads((run_dir / 'summary.json').read_text())
    assert 'spacecraft' in s.get('metrics_at_run_end', s['metrics']) or damage == 'random'


def test_a_run_that_records_nothing_says_so(tmp_path):
    """-p run.record:=false: the run ends ok, and says there is nothing to report on instead
    of writing an empty 'ok' report."""
    r = run(tmp_path / 'norec', '--scenario', 'smoke', '--duration', '2',
            '-p', 'run.record:=false').check_ok()
    assert 'run.record is false: nothing was recorded, so no metrics and no report' in r.stderr
    assert not (tmp_path / 'norec' / 'report').exists()


def test_sigint_in_the_report_phase_stops_it_and_keeps_the_run(tmp_path, monkeypatch):
    """After the run, while the metrics and the report are computed, SIGINT stops them (exit
    130): the bag and summary.json of the run are complete, the report is said to be
    interrupted (scripts/report.sh makes it later). The run holds in that phase
    (GW_TEST_HOLD_BEFORE_METRICS_S) so that the signal lands in it on any machine."""
    out = tmp_path / 'rep'
    t0 = time.monotonic()
    monkeypatch.setenv('GW_TEST_HOLD_BEFORE_METRICS_S', '600')
    proc = start(out, '--scenario', 'smoke', '--duration', '120')
    deadline = time.monotonic() + 600
    while not (out / 'summary.json').exists():           # written when the bag is finished
        assert proc.poll() is None and time.monotonic() < deadline, 'the run did not finish'
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    r = finish(proc, out, t0, timeout=120)
    assert r.returncode == 130, r.stderr[-2000:]
    assert 'interrupted while computing the metrics and the report' in r.stderr
    s = r.summary
    assert s['status'] == 'ok' and s['report'] == 'interrupted' and s['steps_done'] == 1200
    assert_no_reorder_no_drop(r.history('/sc_a/plant/truth'), STEP_NS)
