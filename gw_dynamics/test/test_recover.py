"""scripts/bag_recover.sh (recover_cli): a run in progress is refused (exit 2) and left
untouched; a killed run is recovered; a closed output pipe never stops the recovery; exit
statuses 0/1/2/3/130 and their help."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from gw_dynamics.runner.spec import NodeSpec
from gw_dynamics.runner.supervisor import (PROCESSES_FILE, RUN_LOCK, Supervisor,
                                           process_start_time, run_lock_holder)
from robustness_kit import make_run, recover, recover_cmd, snapshot

REPO = Path(__file__).resolve().parents[2]

LAUNCHER = textwrap.dedent('''
    import sys, time
    from pathlib import Path
    from gw_dynamics.runner.spec import NodeSpec
    from gw_dynamics.runner.supervisor import Supervisor
    run = Path(sys.argv[1])
    specs = [NodeSpec('plant', 'a', 'plant', '/sc_a', '/bin/sleep', 'x', ['600'])]
    sup = Supervisor(run, specs, layout='distributed', domain_id=99, n_steps=10, step_ns=1,
                     watchdog_s=1.0, quiet=True)
    sup.start()
    print('started', flush=True)
    time.sleep(600)
''')


def start_launcher(run: Path) -> subprocess.Popen:
    """A launcher (the real Supervisor) whose one process is a `sleep`: a run in progress."""
    p = subprocess.Popen([sys.executable, '-c', LAUNCHER, str(run)], stdout=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline() == 'started\n'
    return p


def wait_dead(pid, timeout=10.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        st = process_start_time(pid)
        if st is None:
            return
        try:
            with open(f'/proc/{pid}/stat') as f:
                if f.read().rsplit(')', 1)[1].split()[0] == 'Z':
                    return
        except OSError:
            return
        time.sleep(0.05)
    raise AssertionError(f'pid {pid} still alive')


def test_a_run_in_progress_is_refused_and_untouched(tmp_path):
    run = make_run(tmp_path / 'run')
    launcher = start_launcher(run)
    procs = json.loads((run / PROCESSES_FILE).read_text())['processes']
    child = procs[0]['pid']
    try:
        assert run_lock_holder(run)['pid'] == launcher.pid
        before = snapshot(run)
        for extra in ((), ('--force',)):
            r = recover(run, *extra)
            assert r.returncode == 2, r.stderr
            assert f'{run} is a run in progress: its launcher gw_run (pid {launcher.pid}) is ' \
                   f'still running and holds {run / RUN_LOCK}' in r.stderr
            assert '--force does not override this' in r.stderr and 'Traceback' not in r.stderr
            assert snapshot(run) == before           # nothing written, moved or removed
            assert not (run / 'bag').exists() and not (run / 'summary.json').exists()
        # the launcher is SIGKILLed: its lock goes with it, but its process still runs
        launcher.kill()
        launcher.wait()
        assert run_lock_holder(run) is None
        r = recover(run)
        assert r.returncode == 2 and f'plant[a] (pid {child})' in r.stderr and \
            'its launcher is gone but 1 of its processes still run' in r.stderr, r.stderr
        assert snapshot(run) == before
        # --force recovers what they wrote so far
        r = recover(run, '--force')
        assert r.returncode == 0, r.stderr
        assert '--force: recovering while 1 processes of the run still run' in r.stderr
        assert (run / 'bag' / 'metadata.yaml').is_file()
    finally:
        for pid in (launcher.pid, child):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        launcher.wait()


def test_a_killed_run_whose_processes_ended_is_recovered(tmp_path):
    run = make_run(tmp_path / 'run')
    launcher = start_launcher(run)
    child = json.loads((run / PROCESSES_FILE).read_text())['processes'][0]['pid']
    launcher.kill()
    launcher.wait()
    os.kill(child, signal.SIGKILL)
    wait_dead(child)
    r = recover(run)
    assert r.returncode == 0, r.stderr
    s = json.loads((run / 'summary.json').read_text())
    assert s['status'] == 'recovered' and s['steps_done'] > 250
    # a recorded pid now used by another process (another start time) is not the run's
    info = json.loads((run / PROCESSES_FILE).read_text())
    info['processes'][0].update(pid=os.getpid(), start_time=1)
    (run / PROCESSES_FILE).write_text(json.dumps(info))
    r = recover(run)
    assert r.returncode == 0 and 'is a finished bag' in r.stderr


def test_the_supervisor_holds_the_lock_until_released(tmp_path):
    run = tmp_path / 'run'
    (run / '.run').mkdir(parents=True)
    sup = Supervisor(run, [NodeSpec('plant', 'a', 'plant', '/sc_a', '/bin/true', 'x')],
                     layout='distributed', domain_id=99, n_steps=1, step_ns=1, watchdog_s=1.0,
                     quiet=True)
    sup.start()
    try:
        h = run_lock_holder(run)
        assert h['pid'] == os.getpid() and h['tool'] == 'gw_run'
        # a second launcher on the same directory is refused
        from gw_dynamics.runner.supervisor import RunDirInUse, hold_run_lock
        with pytest.raises(RunDirInUse, match=f'is in use by gw_run \\(pid {os.getpid()}\\)'):
            hold_run_lock(run, 'other')
        # the children do not inherit it (a SIGKILLed launcher releases it at once)
        for c in sup.children:
            c.proc.wait()
    finally:
        sup.release_lock()
    assert run_lock_holder(run) is None and (run / RUN_LOCK).is_file()


@pytest.mark.parametrize('how', ['stderr', 'both'])
def test_a_closed_output_pipe_does_not_stop_the_recovery(tmp_path, how):
    """stdout/stderr a pipe whose reader has gone (`|& head -0`): every write fails with
    EPIPE; the recovery still writes a complete bag and summary.json, exit 0."""
    run = make_run(tmp_path / 'run')
    r, w = os.pipe()
    os.close(r)                                   # the reader is gone before the first line
    try:
        p = subprocess.run(recover_cmd(run), stdout=w if how == 'both' else None, stderr=w,
                           timeout=120)
    finally:
        os.close(w)
    assert p.returncode == 0
    s = json.loads((run / 'summary.json').read_text())
    assert s['status'] == 'recovered' and s['bag']['message_count'] > 500
    assert (run / 'bag' / 'metadata.yaml').is_file() and \
        (run / 'bag' / 'bag_0.mcap').stat().st_size > 1000


def test_bag_recover_sh_piped_into_head(tmp_path):
    """The script itself, its output piped into `head -1` (stderr too)."""
    run = make_run(tmp_path / 'run')
    p = subprocess.run(['bash', '-c', f'set -o pipefail; "{REPO}/scripts/bag_recover.sh" '
                        f'"{run}" 2>&1 | head -1'], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.count('\n') == 1
    assert json.loads((run / 'summary.json').read_text())['status'] == 'recovered'


def test_exit_statuses_and_help(tmp_path):
    h = subprocess.run(recover_cmd(tmp_path, '--help')[:3] + ['--help'], capture_output=True,
                       text=True)
    assert h.returncode == 0
    for words in ('Here: 0 recovered', '1 the recovery failed', '2 not a run directory',
                  '3 the bag was recovered but summary.json', '130 interrupted',
                  'never acts on a run whose launcher is alive', 'Exit status: 0 done'):
        assert words in ' '.join(h.stdout.split()), h.stdout
    # 2: not a directory, a file, no shards
    r = recover(tmp_path / 'nowhere')
    assert r.returncode == 2 and f'{tmp_path / "nowhere"} is not a run directory (it does not ' \
        'exist)' in r.stderr
    (tmp_path / 'f').write_text('x')
    r = recover(tmp_path / 'f')
    assert r.returncode == 2 and 'is not a run directory (it is a file)' in r.stderr
    (tmp_path / 'empty').mkdir()
    r = recover(tmp_path / 'empty')
    assert r.returncode == 2 and 'no shards in' in r.stderr
    # 0, then 0 nothing to do; --force rebuilds it (the old one moved aside)
    run = make_run(tmp_path / 'run')
    assert recover(run).returncode == 0
    r = recover(run)
    assert r.returncode == 0 and 'is a finished bag' in r.stderr
    r = recover(run, '--force')
    assert r.returncode == 0 and 'moved the finished' in r.stderr
    assert len(list(run.glob('bag.replaced-*'))) == 1
    # an unfinished merge's leftovers (killed mid-merge) are cleared
    (run / '.bag.partial-abc').mkdir()
    (run / '.bag.partial-abc' / 'bag_0.mcap').write_bytes(b'\x89MCAP0\r\n')
    r = recover(run, '--force')
    assert r.returncode == 0 and not (run / '.bag.partial-abc').exists()
    assert len(list(run.glob('bag.replaced-*'))) == 2       # distinct names, same second too
    # an unreadable run.json: recovered without its settings, said
    run2 = make_run(tmp_path / 'run2')
    (run2 / '.run' / 'run.json').write_text('')
    r = recover(run2)
    assert r.returncode == 0 and 'run.json is unreadable' in r.stderr


def test_a_failed_rebuild_puts_the_previous_bag_back(tmp_path):
    run = make_run(tmp_path / 'run')
    assert recover(run).returncode == 0
    before = snapshot(run / 'bag')
    # a shard that cannot be read: the rebuild fails (exit 1), the finished bag is back
    shard = sorted((run / '.shards').glob('*.mcap'))[0]
    shard.chmod(0o000)
    if os.geteuid() == 0:                         # root reads it anyway: make it a directory
        shard.chmod(0o644)
        data = shard.read_bytes()
        shard.unlink()
        shard.mkdir()
    try:
        r = recover(run, '--force')
        assert r.returncode == 1 and 'recovery failed: ' in r.stderr and \
            f'{run / "bag"} is back in place' in r.stderr, r.stderr
        assert snapshot(run / 'bag') == before and not list(run.glob('bag.replaced-*'))
    finally:
        if shard.is_dir():
            shard.rmdir()
            shard.write_bytes(data)
        shard.chmod(0o644)


def test_a_cut_summary_json_is_replaced_by_the_recovered_one(tmp_path):
    """A run whose disk filled left a 0-byte (or cut) summary.json: it says nothing, the
    recovery writes one (a non-empty broken one is kept aside)."""
    run = make_run(tmp_path / 'run')
    (run / 'summary.json').write_text('')
    r = recover(run)
    assert r.returncode == 0 and 'was empty (0 bytes): replaced' in r.stderr, r.stderr
    assert json.loads((run / 'summary.json').read_text())['status'] == 'recovered'
    (run / 'summary.json').write_text('{"status": "fa')
    r = recover(run, '--force')
    assert r.returncode == 0 and 'is not valid JSON' in r.stderr
    assert json.loads((run / 'summary.json').read_text())['status'] == 'recovered'
    assert [p.read_text() for p in run.glob('summary.json.broken-*')] == ['{"status": "fa']


@pytest.mark.parametrize('keep', [0, 200])
def test_a_topic_whose_shard_holds_no_message_is_said_missing(tmp_path, keep):
    """A node's shard cut before its first message (or empty): its topic is not in the bag
    at all. The recovery says so, counts no step as complete and exits 3 (before: 'every
    spacecraft topic is complete for steps 0..299', the topic left out of the count)."""
    run = make_run(tmp_path / 'run')
    shard = run / '.shards' / 'sc_a__sensors.mcap'
    shard.write_bytes(shard.read_bytes()[:keep])
    r = recover(run)
    assert r.returncode == 3, r.stderr
    assert ('no step is complete: /sc_a/sensors/frame has no readable message' in r.stderr
            and '/sc_a/sensors/frame: 0 recorded' in r.stderr), r.stderr
    s = json.loads((run / 'summary.json').read_text())
    assert s['steps_done'] == 0 and s['bag']['missing_topics'] == ['/sc_a/sensors/frame']
    assert s['bag']['topics']['/sc_a/plant/truth']['recorded'] == 300
