"""The launcher's process supervision without ROS: a process whose nodes finished (done and
shard closed) but that does not exit is killed after the grace period and reported as a
warning, not a failure; one that has not closed its shard is left alone."""
import json
import subprocess
import sys

from gw_dynamics.runner.spec import NodeSpec
from gw_dynamics.runner.supervisor import Child, EXIT_GRACE_S, Supervisor


def progress(run_dir, node, **kw):
    d = run_dir / '.run' / 'progress'
    d.mkdir(parents=True, exist_ok=True)
    (d / f'{node.strip("/").replace("/", "__")}.json').write_text(json.dumps(
        {'node': node, 'next_step': 10, 'n_steps': 10, 'started': True, **kw}))


def test_a_finished_process_that_hangs_at_exit_is_killed_and_reported(tmp_path):
    sup = Supervisor(tmp_path, [NodeSpec('plant', 'a', 'plant', '/sc_a', 'x', 'y')],
                     layout='distributed', domain_id=99, n_steps=10, step_ns=1, watchdog_s=1.0,
                     quiet=True)
    hung = Child('plant[a]', ['/sc_a/plant'], [], tmp_path / 'a.log',
                 proc=subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']))
    busy = Child('plant[b]', ['/sc_b/plant'], [], tmp_path / 'b.log',
                 proc=subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']))
    sup.children = [hung, busy]
    progress(tmp_path, '/sc_a/plant', done=True, closed=True)
    progress(tmp_path, '/sc_b/plant', done=True, closed=False)      # still writing its shard
    try:
        sup._kill_hung_at_exit(100.0)
        assert hung.t_done == 100.0 and busy.t_done is None
        sup._kill_hung_at_exit(100.0 + EXIT_GRACE_S / 2)
        assert not hung.hung_at_exit
        sup._kill_hung_at_exit(100.0 + EXIT_GRACE_S + 0.1)
        assert hung.hung_at_exit and not busy.hung_at_exit
        hung.proc.wait(timeout=10)
        sup._reap()
        assert not hung.alive and busy.alive
    finally:
        busy.proc.kill()
        busy.proc.wait()
        if hung.proc.poll() is None:
            hung.proc.kill()


def test_the_start_up_line_says_what_the_run_waits_for(tmp_path, capsys):
    """Before the first step the progress line counts the nodes built and connected and
    names what is still loading, then what a connecting node still waits for."""
    specs = [NodeSpec(r, 'a', r, '/sc_a', 'x', 'y') for r in ('plant', 'sensors', 'navigation')]
    sup = Supervisor(tmp_path, specs, layout='distributed', domain_id=99, n_steps=10,
                     step_ns=1, watchdog_s=1.0)
    line = sup._startup_line()
    assert 'starting: 0 of 3 nodes built, 0 connected' in line
    assert 'still loading: /sc_a/plant, /sc_a/sensors, /sc_a/navigation' in line
    progress(tmp_path, '/sc_a/plant', next_step=0, started=False, phase='gate', waiting=[])
    progress(tmp_path, '/sc_a/sensors', next_step=0, started=False, phase='connecting',
             waiting=['/sc_a/sensors/frame (no subscriber)'])
    line = sup._startup_line()
    assert '2 of 3 nodes built, 1 connected' in line and 'still loading: /sc_a/navigation' in line
    progress(tmp_path, '/sc_a/navigation', next_step=0, started=False, phase='gate', waiting=[])
    line = sup._startup_line()
    assert '3 of 3 nodes built, 2 connected' in line
    assert '/sc_a/sensors waits for /sc_a/sensors/frame (no subscriber)' in line
    sup._print_progress()                        # no plant has started: the start-up line
    assert 'starting: 3 of 3 nodes built' in capsys.readouterr().err
