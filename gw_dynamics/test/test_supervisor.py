"""The launcher's process supervision without ROS: a process whose nodes finished (done and
shard closed) but that does not exit is killed after the grace period and reported as a
warning, not a failure; one that has not closed its shard is left alone; the last process
alive that stops moving once all others ended is named, not waited for forever; the
recorder's end when a node's DONE status never reaches it."""
import json
import subprocess
import sys

from gw_dynamics.runner.spec import NodeSpec
from gw_dynamics.bag.transport.recorder_node import gone_for_good
from gw_dynamics.runner.supervisor import Child, EXIT_GRACE_S, LINGER_WATCHDOGS, Supervisor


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


def sleeper():
    return subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])


def test_the_last_process_that_stops_moving_after_all_others_ended_is_named(tmp_path):
    """Every node of the run ended but the recorder, which waits for a DONE status that
    never came: nothing else is left to notice, so the supervisor names it after
    LINGER_WATCHDOGS watchdog times + EXIT_GRACE_S without progress (a move restarts the
    wait; a failed process elsewhere is the failure path's, not this one's)."""
    specs = [NodeSpec('plant', 'a', 'plant', '/sc_a', 'x', 'y'),
             NodeSpec('recorder', None, 'recorder', '/', 'x', 'y')]
    sup = Supervisor(tmp_path, specs, layout='distributed', domain_id=99, n_steps=10,
                     step_ns=1, watchdog_s=2.0, quiet=True)
    limit = LINGER_WATCHDOGS * 2.0 + EXIT_GRACE_S
    plant = Child('plant[a]', ['/sc_a/plant'], [], tmp_path / 'a.log', proc=sleeper())
    rec = Child('recorder', ['/recorder'], [], tmp_path / 'r.log', proc=sleeper())
    sup.children = [plant, rec]
    progress(tmp_path, '/sc_a/plant', done=True, closed=True, phase='done')
    progress(tmp_path, '/recorder', next_step=0, phase='running',
             waiting=['the DONE status of /sc_b/plant'])
    try:
        assert sup._lingering(0.0) is None               # both alive: not this case
        plant.exit_code = 0                               # ended well
        assert sup._lingering(100.0) is None              # the wait starts
        assert sup._lingering(100.0 + limit) is None
        progress(tmp_path, '/recorder', next_step=1, phase='running')
        assert sup._lingering(100.0 + limit + 1) is None  # it moved: the wait starts again
        progress(tmp_path, '/recorder', next_step=1, phase='running',
                 waiting=['the DONE status of /sc_b/plant'])
        assert sup._lingering(100.0 + limit + 2) is None  # what it waits for is not a move
        err = sup._lingering(100.0 + 2 * limit + 1.5)
        assert err is not None and err.startswith('/recorder (phase running, next step 1, '
                                                  'waiting for the DONE status of /sc_b/plant)')
        assert f'made no progress for {limit:.0f} s' in err
        plant.exit_code = 3                               # a failure: the fault path reports
        assert sup._lingering(100.0 + 3 * limit) is None
    finally:
        for c in (plant, rec):
            c.proc.kill()
            c.proc.wait()


def test_the_recorder_takes_a_node_gone_from_the_graph_as_ended_after_the_wait():
    gone = {}
    missing = {'/sc_a/plant', '/sc_b/plant'}
    assert not gone_for_good(set(), set(), gone, 0.0, 10.0)              # nothing missing
    assert not gone_for_good(missing, {'/sc_a/plant'}, gone, 0.0, 10.0)
    assert gone == {'/sc_b/plant': 0.0}
    assert not gone_for_good(missing, set(), gone, 5.0, 10.0)            # a left at 5 s
    assert not gone_for_good(missing, set(), gone, 14.0, 10.0)           # a: 9 s only
    assert not gone_for_good(missing, {'/sc_a/plant'}, gone, 16.0, 10.0)  # a is back
    assert '/sc_a/plant' not in gone
    assert not gone_for_good(missing, set(), gone, 17.0, 10.0)
    assert gone_for_good(missing, set(), gone, 27.0, 10.0)
