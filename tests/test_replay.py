"""Bags users can trust, end to end through the scripts (issue 6): replay of every node kind
bit-identical, a changed parameter's metric difference, a truncated bag, a killed run's bag
recovered and replayed, and the report made from a replay's bag."""
import json
import os
import signal
import subprocess
import time

import pytest

from gwtest import (REPO, Bag, assert_identical_to_reference, assert_no_reorder_no_drop,
                    assert_report_matches_summary, replay, start)
from gwtest.runner import finish

N_STEPS = 300
STEP_NS = 100_000_000
SMOKE = ('--scenario', 'smoke', '--duration', '30', '--no-report', '--seed', '1')


@pytest.fixture(scope='module')
def recorded(gw_run):
    return gw_run(*SMOKE)


@pytest.mark.parametrize('nodes,spacecraft,outputs', [
    ('plant', 'a,b,c', ['/sc_a/plant/truth', '/sc_b/plant/truth', '/sc_c/plant/truth']),
    ('sensors', 'b', ['/sc_b/sensors/frame']),
    ('navigation', 'a', ['/sc_a/navigation/solution', '/sc_a/navigation/acquisition',
                         '/sc_a/fdir/events']),
    ('dfacs', 'c', ['/sc_c/dfacs/cmd']),
    ('link_delay', 'a', ['/clock', '/sc_a/link/beams_in', '/sc_b/link/beams_in',
                         '/sc_c/link/beams_in']),
    ('navigation,dfacs', 'a,b', ['/sc_a/navigation/solution', '/sc_a/navigation/acquisition',
                                 '/sc_a/fdir/events', '/sc_a/dfacs/cmd',
                                 '/sc_b/navigation/solution', '/sc_b/navigation/acquisition',
                                 '/sc_b/fdir/events', '/sc_b/dfacs/cmd']),
])
def test_replay_is_bit_identical(recorded, tmp_path, nodes, spacecraft, outputs):
    r = replay(tmp_path / 'rp', recorded.bag_dir, '--nodes', nodes, '--spacecraft', spacecraft,
               '--no-metrics').check_ok()
    s = r.summary
    assert s['kind'] == 'replay' and s['identical'] is True, s['compare']
    assert sorted(s['compare']) == sorted(outputs)
    for t in outputs:
        assert s['compare'][t]['identical'], (t, s['compare'][t])
    assert f'{outputs[0]}: identical' in r.stderr
    assert s['n_steps'] == s['steps_done'] == N_STEPS and s['bag']['lost'] == {}
    # the replay's bag: the regenerated outputs in order, the fed inputs exactly as recorded
    rb, src = r.bag(), recorded.bag()
    for t in outputs:
        if t not in rb.types:             # an event topic with no event in 30 s
            assert t not in src.types and s['compare'][t]['replayed'] == 0
            continue
        h = rb.history(t)
        if not t.endswith('/acquisition'):
            assert_no_reorder_no_drop(h, STEP_NS, n_steps=N_STEPS)
        assert_identical_to_reference(h, src.history(t))
    for t in s['played_topics']:
        assert_identical_to_reference(rb.history(t), src.history(t))


def test_changed_parameter_reports_the_metric_difference(recorded, tmp_path):
    r = replay(tmp_path / 'rp', recorded.bag_dir, '--nodes', 'navigation', '--spacecraft', 'a',
               '-p', 'navigation.estimator:=st_kf').check_ok()
    s = r.summary
    assert s['identical'] is False and s['overrides'] == {'navigation.estimator': 'st_kf'}
    d = s['compare']['/sc_a/navigation/solution']
    assert not d['identical']
    first = d['first_difference']
    assert first['step'] == 0 and first['field'] == 'estimator'
    assert (first['recorded'], first['replayed']) == (0, 2)         # mekf -> st_kf
    assert 'DIFFERENT from message 0 (step 0' in r.stderr and 'field estimator' in r.stderr
    # the metrics before (the recording) and after (the replay), over the same 30 s
    before = s['metrics_recorded']['spacecraft']['a']
    after = s['metrics']['spacecraft']['a']
    assert before['estimator_name'] == 'mekf' and after['estimator_name'] == 'st_kf'
    assert before['e_m_rad'] == after['e_m_rad']                   # same star tracker data
    ch = s['metric_changes']
    for i in range(3):
        k = f'spacecraft.a.e_e_rad[{i}]'
        assert ch[k]['before'] == before['e_e_rad'][i] and ch[k]['after'] == after['e_e_rad'][i]
    assert 'spacecraft.a.err[0]' in ch and 'metrics changed' in r.stderr
    # spacecraft b and c were not replayed: their metrics did not move
    assert not [k for k in ch if k.startswith(('spacecraft.b', 'spacecraft.c'))]
    # the replay's bag is a full bag: the report is made from it
    rep = subprocess.run([str(REPO / 'scripts' / 'report.sh'), str(r.dir)], capture_output=True,
                         text=True, timeout=600)
    assert rep.returncode == 0, rep.stderr[-2000:]
    text = (r.dir / 'report' / 'report.md').read_text()
    assert (r.dir / 'report' / 'fig10_errors_a.png').stat().st_size > 10_000
    assert_report_matches_summary(text, json.loads((r.dir / 'summary.json').read_text()))


def test_truncated_bag_replays_its_readable_prefix(recorded, tmp_path):
    src = tmp_path / 'cut' / 'bag'
    src.mkdir(parents=True)
    data = (recorded.bag_dir / 'bag_0.mcap').read_bytes()
    (src / 'bag_0.mcap').write_bytes(data[:int(len(data) * 0.6)])
    (src / 'metadata.yaml').write_text((recorded.bag_dir / 'metadata.yaml').read_text())
    r = replay(tmp_path / 'rp', src, '--nodes', 'navigation', '--spacecraft', 'a',
               '--no-metrics')
    assert r.returncode == 3, r.stderr[-3000:]           # a partial result, said
    s = r.summary
    assert s['status'] == 'ok' and s['partial_input'] is True and 'partial input' in r.stderr
    assert s['source_truncated'] is True and s['source_error']
    assert 'damaged or cut short' in r.stderr and 'replaying its complete steps' in r.stderr
    assert 50 < s['n_steps'] < N_STEPS and s['steps_done'] == s['n_steps']
    assert s['identical'] is True
    h = r.bag().history('/sc_a/navigation/solution')
    assert_no_reorder_no_drop(h, STEP_NS, n_steps=s['n_steps'])
    # nothing readable at all: a clear error, exit status 2
    bad = tmp_path / 'empty' / 'bag'
    bad.mkdir(parents=True)
    (bad / 'bag_0.mcap').write_bytes(data[:100])
    (bad / 'metadata.yaml').write_text((recorded.bag_dir / 'metadata.yaml').read_text())
    r2 = replay(tmp_path / 'rp2', bad, '--nodes', 'navigation', '--spacecraft', 'a')
    assert r2.returncode == 2 and 'carries no parameters (the bag is damaged or cut short' in r2.stderr
    # with the parameters given, it is the missing steps that are reported
    r3 = replay(tmp_path / 'rp3', bad, '--nodes', 'navigation', '--spacecraft', 'a',
                *[a for f in recorded.summary['param_files'] for a in ('--params-file', f)])
    assert r3.returncode == 2 and 'no complete step' in r3.stderr and 'truncated' in r3.stderr


def test_replay_rejects_bad_usage(recorded, tmp_path):
    r = replay(tmp_path / 'a', recorded.bag_dir, '--nodes', 'navigation,guidance')
    assert r.returncode == 2 and "unknown node kind(s) ['guidance']" in r.stderr
    r = replay(tmp_path / 'b', recorded.bag_dir, '--nodes', 'dfacs', '--spacecraft', 'd')
    assert r.returncode == 2 and "unknown spacecraft 'd'" in r.stderr
    r = replay(tmp_path / 'b2', recorded.bag_dir, '--nodes', 'dfacs', '--spacecraft', 'a,a')
    assert r.returncode == 2 and 'spacecraft a named twice' in r.stderr
    r = replay(tmp_path / 'b3', recorded.bag_dir, '--nodes', 'dfacs', '--duration', '-1')
    assert r.returncode == 2 and '--duration must be > 0, got -1' in r.stderr
    r = replay(tmp_path / 'c', tmp_path / 'nowhere', '--nodes', 'dfacs')
    assert r.returncode == 2 and 'is not a run directory' in r.stderr


def test_killed_run_is_recovered_and_replayable(tmp_path):
    out = tmp_path / 'killed'
    t0 = time.monotonic()
    # paced to wall time: the progress files (rewritten every 0.5 s of wall time) then lag
    # the nodes by ~5 steps, so the kill lands within the 100-step bound below however fast
    # the layout and however loaded the host (at full speed a node does hundreds of steps
    # between two progress files)
    proc = start(out, '--scenario', 'smoke', '--duration', '3000', '--no-report', '--realtime')
    deadline = time.monotonic() + 600                   # a hang guard (a slow, loaded host)
    progress = out / '.run' / 'progress'
    pids = {}
    try:
        while time.monotonic() < deadline:
            try:
                ps = [json.loads(p.read_text()) for p in progress.glob('*.json')]
            except (OSError, ValueError):
                ps = []
            # past step 100 on every node (a shard reaches the disk at least every simulated
            # second, however small its topics: the first 64 kB of the smallest one, one
            # node's commands, would take ~150-200 steps)
            steps = [p['next_step'] for p in ps if p['node'].startswith('/sc_')]
            if len(ps) == 14 and min(steps) > 100:
                pids = {p['node']: p['pid'] for p in ps}
                k_seen = min(steps)           # every spacecraft node had done this many
                break
            time.sleep(0.2)
    finally:
        pids_now = pids or {p['node']: p['pid'] for p in ps}
        k_kill = max([p['next_step'] for p in ps if p['node'].endswith("/plant")] or [0]) + 100
        for pid in [proc.pid, *pids_now.values()]:       # everything at once: a power cut
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    assert pids, 'the run never made progress'
    try:
        finish(proc, out, t0, timeout=60)
    except AssertionError:
        pass
    assert not (out / 'bag').exists() and any((out / '.shards').glob('*.mcap'))
    rec = subprocess.run([str(REPO / 'scripts' / 'bag_recover.sh'), str(out)],
                         capture_output=True, text=True, timeout=300)
    assert rec.returncode == 0, rec.stderr[-2000:]
    assert 'complete for steps 0..' in rec.stderr
    # a second call does not touch the bag it made
    again = subprocess.run([str(REPO / 'scripts' / 'bag_recover.sh'), str(out)],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and 'is a finished bag' in again.stderr
    s = json.loads((out / 'summary.json').read_text())
    # each shard loses at most its last simulated second (10 steps; shards.FLUSH_SIM_NS) and
    # a step in progress, whatever the load: every topic is there up to k_seen - 11
    assert s['status'] == 'recovered' and k_seen - 11 <= s['steps_done'] <= k_kill, \
        (s['steps_done'], k_seen, k_kill)
    bag = Bag(out / 'bag')
    h = bag.history('/sc_a/plant/truth')
    assert len(h) > 30 and h.steps == list(range(len(h)))
    # the recovered bag replays: the nodes reproduce what was recorded before the kill
    r = replay(tmp_path / 'rp', out, '--nodes', 'navigation', '--spacecraft', 'a',
               '--no-metrics')
    assert r.returncode == 3, r.stderr[-3000:]   # its inputs stop before the run's end
    assert r.summary['identical'] is True and r.summary['n_steps'] >= s['steps_done']


def test_realtime_replay_is_paced_and_identical(recorded, tmp_path):
    """--realtime: the player waits for the wall time of each step (a lower bound on the
    wall time, not a timing measurement); the outputs are the same bytes."""
    r = replay(tmp_path / 'rt', recorded.bag_dir, '--nodes', 'dfacs', '--spacecraft', 'a',
               '--duration', '3', '--realtime', '--no-metrics').check_ok()
    s = r.summary
    assert s['n_steps'] == s['steps_done'] == 30 and s['identical'] is True
    # step k is fed no earlier than k * 0.1 s after the start: the loop took >= 2.9 s (an
    # unpaced replay of this node runs the 30 steps in a small fraction of that)
    assert s['loop_wall_s'] >= 2.9, s['loop_wall_s']


def test_link_delay_replays_a_spacecraft_subset_recording(gw_run, tmp_path):
    """A run of spacecraft a and b only: the link-delay node's ports are those of the run."""
    rec = gw_run('--scenario', 'smoke', '--duration', '10', '--no-report', '--spacecraft', 'a,b')
    r = replay(tmp_path / 'rp', rec.bag_dir, '--nodes', 'link_delay', '--no-metrics').check_ok()
    s = r.summary
    assert sorted(s['compare']) == ['/clock', '/sc_a/link/beams_in', '/sc_b/link/beams_in']
    assert s['identical'] is True and s['n_steps'] == 100
