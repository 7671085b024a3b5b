"""The launcher's process supervision without ROS: a process whose nodes finished (done and
shard closed) but that does not exit is killed after the grace period and reported as a
warning, not a failure; one that has not closed its shard is left alone; the last process
alive that stops moving once all others ended is named, not waited for forever; the
recorder's end when a node's DONE status never reaches it."""
import json
import os
import signal
import subprocess
import sys

from gw_dynamics.framework.checkpoint import file_name
from gw_dynamics.runner.spec import NodeSpec
from gw_dynamics.bag.transport.recorder_node import gone_for_good
from gw_dynamics.runner.supervisor import Child, EXIT_GRACE_S, LINGER_WATCHDOGS, Supervisor


def progress(run_dir, node, **kw):
    d = run_dir / '.run' / 'progress'
    d.mkdir(parents=True, exist_ok=True)
    (d / f'{file_name(node)}.json').write_text(json.dumps(
        {'node': node, 'next_step': 10, 'n_steps': 10, 'started': True, **kw}))


def sleeper():
    return subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])


def test_a_finished_process_that_hangs_at_exit_is_killed_and_reported(tmp_path):
    sup = Supervisor(tmp_path, [NodeSpec('plant', 'a', 'plant', '/sc_a', 'x', 'y')],
                     layout='distributed', domain_id=99, n_steps=10, step_ns=1, watchdog_s=1.0,
                     quiet=True)
    hung = Child('plant[a]', ['/sc_a/plant'], [], tmp_path / 'a.log', proc=sleeper())
    busy = Child('plant[b]', ['/sc_b/plant'], [], tmp_path / 'b.log', proc=sleeper())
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
    progress(tmp_path, '/sc_a/plant', next_step=5, phase='running')
    progress(tmp_path, '/recorder', next_step=0, phase='running')
    try:
        assert sup._lingering(0.0) is None               # the end has not begun
        assert sup._lingering(100.0) is None and sup._linger is None
        progress(tmp_path, '/sc_a/plant', done=True, closed=True, phase='done')
        progress(tmp_path, '/recorder', next_step=0, phase='running',
                 waiting=['the DONE status of /sc_b/plant'])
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


def test_a_run_whose_every_process_is_frozen_is_named(tmp_path):
    """One process for all (composed) stuck in a step: no node's periodic work runs, so no
    watchdog fires; the supervisor names the nodes once no progress file has changed for
    the start-up timeout plus LINGER_WATCHDOGS watchdog times (the process's nodes' start-up
    timeouts while one is at its first steps), a change timed on the supervisor's clock
    when it sees it, or from the start of the process's life."""
    specs = [NodeSpec(r, 'a', r, '/sc_a', 'x', 'y') for r in ('plant', 'navigation')]
    sup = Supervisor(tmp_path, specs, layout='composed', domain_id=99, n_steps=10,
                     step_ns=1, watchdog_s=2.0, startup_s=30.0, quiet=True)
    limit = 30.0 + LINGER_WATCHDOGS * 2.0
    first = 3 * 30.0 + LINGER_WATCHDOGS * 2.0        # three nodes at their first steps
    c = Child('composed', ['/sc_a/plant', '/sc_a/navigation', '/recorder'], [],
              tmp_path / 'c.log', proc=sleeper(), t_started=1000.0)
    sup.children = [c]
    try:
        assert sup._frozen(1000.0 + first) is None          # loading: from its start
        err = sup._frozen(1000.0 + first + 1)
        assert err.startswith('/sc_a/plant (process composed), /sc_a/navigation (process '
                              'composed), /recorder (process composed) did not answer') \
            and f'for {first + 1:.0f} s' in err
        progress(tmp_path, '/sc_a/plant', next_step=3, phase='running')
        progress(tmp_path, '/sc_a/navigation', next_step=3, phase='running')
        # the recorder never counts steps: it does not keep the process at its first ones
        progress(tmp_path, '/recorder', next_step=0, phase='running')
        assert sup._frozen(2000.0) is None                   # seen changed now
        assert sup._frozen(2000.0 + limit) is None           # past the first steps
        assert 'did not answer' in sup._frozen(2000.0 + limit + 1)
        progress(tmp_path, '/sc_a/navigation', next_step=10, phase='done', done=True)
        assert sup._frozen(2010.0) is None                   # any change counts
        err = sup._frozen(2010.0 + limit + 1)                # a done node is not named
        assert err.startswith('/sc_a/plant (process composed), /recorder (process composed) '
                              'did not answer'), err
        c.t_started = 5000.0                                 # restarted: a new wait
        assert sup._frozen(5000.0 + limit) is None
        other = Child('recorder', ['/recorder'], [], tmp_path / 'r.log', proc=sleeper())
        sup.children.append(other)
        other.proc.kill()
        other.proc.wait()
        other.exit_code = 0                                  # a process ended: _lingering's
        assert sup._frozen(9000.0) is None
    finally:
        c.proc.kill()
        c.proc.wait()


def test_lingering_in_one_process_names_the_node_still_at_work(tmp_path):
    """The composed process: every node done but the recorder, which waits for a DONE
    status that never came: named alone (the others' shards close at the process's end)."""
    specs = [NodeSpec('plant', 'a', 'plant', '/sc_a', 'x', 'y'),
             NodeSpec('recorder', None, 'recorder', '/', 'x', 'y')]
    sup = Supervisor(tmp_path, specs, layout='composed', domain_id=99, n_steps=10,
                     step_ns=1, watchdog_s=2.0, quiet=True)
    limit = LINGER_WATCHDOGS * 2.0 + EXIT_GRACE_S
    c = Child('composed', ['/sc_a/plant', '/recorder'], [], tmp_path / 'c.log', proc=sleeper())
    sup.children = [c]
    progress(tmp_path, '/sc_a/plant', phase='done', done=True, closed=False)
    progress(tmp_path, '/recorder', next_step=0, phase='running', waiting=['x'])
    try:
        assert sup._lingering(10.0) is None
        err = sup._lingering(10.0 + limit + 1)
        assert err.startswith('/recorder (phase running, next step 0, waiting for x) did not '
                              "end: the run's end had begun (the other nodes finished) and it "
                              'made no progress'), err
        c.lives, c.t_started = 2, 10.0 + limit               # a restarted life loading
        assert sup._lingering(10.0 + limit + 2) is None
        assert sup._lingering(10.0 + limit + 119) is None    # within the start-up timeout
        assert sup._lingering(10.0 + limit + 121) is None    # the wait starts again
        assert 'did not end' in sup._lingering(10.0 + 2 * limit + 122)
    finally:
        c.proc.kill()
        c.proc.wait()


def _two_children(tmp_path, **kw):
    specs = [NodeSpec('plant', 'a', 'plant', '/sc_a', 'x', 'y'),
             NodeSpec('navigation', 'a', 'navigation', '/sc_a', 'x', 'y')]
    sup = Supervisor(tmp_path, specs, layout='distributed', domain_id=99, n_steps=10,
                     step_ns=1, watchdog_s=2.0, quiet=True, **kw)
    a = Child('plant[a]', ['/sc_a/plant'], [], tmp_path / 'a.log', proc=sleeper())
    b = Child('navigation[a]', ['/sc_a/navigation'], [], tmp_path / 'b.log', proc=sleeper())
    sup.children = [a, b]
    return sup, a, b


def _end(c, sig):
    c.proc.kill()
    c.proc.wait()
    c.signal, c.exit_code = sig, None


def test_a_kill_is_the_supervisors_own_per_process_and_the_fault_schedules_never(tmp_path):
    """The stop's SIGKILL of one hung process does not make another's SIGKILL (the user's, a
    crash) 'ours': that one is named; a fault-schedule kill is restarted, also when the
    stop's signals followed it, and a process the supervisor killed is not."""
    sup, a, b = _two_children(tmp_path, restartable={'/sc_a/plant', '/sc_a/navigation'})
    restarted = []
    sup._restart = lambda c, fqn, step, event: restarted.append(fqn)
    progress(tmp_path, '/sc_a/plant', next_step=5)
    progress(tmp_path, '/sc_a/navigation', next_step=5)
    try:
        sup._signal(a, signal.SIGKILL)                    # the stop's kill: ours
        a.proc.wait()
        a.signal = signal.SIGKILL
        _end(b, signal.SIGKILL)                           # someone else's
        sup._alive_at_failure = {'/sc_a/plant': True, '/sc_a/navigation': True}
        lines = sup.diagnose()
        assert '/sc_a/navigation was killed by SIGKILL' in lines
        assert not any(line.startswith('/sc_a/plant was killed') for line in lines), lines
        sup._restart_killed()
        assert restarted == ['/sc_a/navigation']          # not the one the supervisor killed
    finally:
        for c in (a, b):
            if c.proc.poll() is None:
                c.proc.kill()


def test_a_fault_schedule_kill_stays_a_crash_when_the_stop_signals_it_too(tmp_path):
    import os
    sup, a, b = _two_children(tmp_path, restartable={'/sc_a/plant'},
                              kills=[{'name': 'k', 'node': '/sc_a/plant', 'step': 3}])
    sup.env = dict(os.environ)
    a.cmd = [sys.executable, '-c', 'import time; time.sleep(60)']
    progress(tmp_path, '/sc_a/plant', next_step=4, pid=a.proc.pid)
    try:
        sup._inject_kills(100.0)
        assert a.fault_killed and signal.SIGKILL not in a.sent
        for sig in (signal.SIGINT, signal.SIGKILL):      # the stop's signals (a joined host's
            sup._signal(a, sig)                           # end not reported yet)
        a.proc.wait()
        a.signal = signal.SIGKILL
        sup._alive_at_failure = {'/sc_a/plant': True}
        assert '/sc_a/plant was killed by SIGKILL' in sup.diagnose()
        sup._restart_killed()
        assert a.lives == 2 and a.alive and [e['restarted'] for e in sup.restarts] == [True]
        assert a.sent == set() and not a.fault_killed     # the new life starts clean
    finally:
        for c in (a, b):
            if c.proc.poll() is None:
                c.proc.kill()


def test_lingering_counts_a_hung_at_exit_kill_as_ended_well_and_names_a_shard_left_open(tmp_path):
    sup, a, b = _two_children(tmp_path)
    limit = LINGER_WATCHDOGS * 2.0 + EXIT_GRACE_S
    try:
        _end(a, signal.SIGKILL)
        a.hung_at_exit = True                 # finished, killed by us at exit: ended well
        progress(tmp_path, '/sc_a/navigation', next_step=10, phase='done', done=True,
                 closed=False)
        assert sup._lingering(0.0) is None
        err = sup._lingering(limit + 1)
        assert err.startswith('/sc_a/navigation (done, its shard not closed) did not end'), err
        progress(tmp_path, '/sc_a/navigation', next_step=10, phase='done', done=True,
                 closed=True)                 # closed: a move; then _kill_hung_at_exit's
        assert sup._lingering(limit + 2) is None
        assert sup._lingering(2 * limit + 3) is None      # finished: not this check's
    finally:
        for c in (a, b):
            if c.proc.poll() is None:
                c.proc.kill()


def test_wait_ends_with_the_lingering_process_named(tmp_path, monkeypatch):
    """The watch loop itself: one process ended well, the other alive and still: the loop
    ends failed with it named (small constants), and stops it."""
    import threading
    import gw_dynamics.runner.supervisor as SUP
    monkeypatch.setattr(SUP, 'EXIT_GRACE_S', 0.2)
    monkeypatch.setattr(SUP, 'GRACE_INT_S', 0.5)
    sup, a, b = _two_children(tmp_path)
    sup.watchdog_s = 0.1
    a.proc.kill()
    a.proc.wait()
    # a process that has ended (not yet reaped: the loop's first look reaps it), so that its
    # end never depends on how fast an interpreter starts on a loaded machine (a process
    # still starting after EXIT_GRACE_S with its nodes done would be killed as hung)
    a.proc = subprocess.Popen(['true'])
    os.waitid(os.P_PID, a.proc.pid, os.WEXITED | os.WNOWAIT)
    progress(tmp_path, '/sc_a/plant', phase='done', done=True, closed=True)
    progress(tmp_path, '/sc_a/navigation', next_step=4, phase='running', waiting=['x'])
    out = {}
    t = threading.Thread(target=lambda: out.update(o=sup.wait()), daemon=True)
    t.start()
    t.join(60)
    try:
        assert not t.is_alive(), 'the watch loop did not end'
        o = out['o']
        assert o.status == 'failed'
        assert any(e.startswith('/sc_a/navigation (phase running, next step 4, waiting for x) '
                                'did not end') for e in o.errors), o.errors
        assert a.exit_code == 0 and not b.alive
    finally:
        for c in (a, b):
            if c.proc.poll() is None:
                c.proc.kill()


def test_the_last_messages_wait_for_their_acknowledgements_within_one_deadline():
    """A process's end (executor_node.deliver_last): the status and event publishers first,
    then the steps'; one deadline for all of them, so a reader that never answers costs it
    once, not once a publisher; the topics still waiting are returned."""
    from types import SimpleNamespace as NS
    from gw_dynamics.ros.executor_node import deliver_last
    t = [0.0]
    calls = []

    class Pub:
        def __init__(self, topic, acked_after):
            self.topic_name, self.after = topic, acked_after

        def wait_for_all_acked(self, timeout):
            wait = timeout.nanoseconds / 1e9
            calls.append((self.topic_name, round(wait, 3)))
            if self.after <= wait:
                t[0] += self.after
                return True
            t[0] += wait
            return False

    def node(events, outputs):
        return NS(event_outputs=[NS(pub=p) for p in events], outputs=[NS(pub=p) for p in outputs])
    n1 = node([Pub('/gw/status', 0.5)], [Pub('/sc_a/plant/truth', 1.0)])
    n2 = node([Pub('/gw/status', 0.5), Pub('/sc_a/fdir/events', 0.0)], [Pub('/x', 0.0)])
    assert deliver_last([n1, n2], 10.0, clock=lambda: t[0]) == []
    assert [c[0] for c in calls] == ['/gw/status', '/gw/status', '/sc_a/fdir/events',
                                     '/sc_a/plant/truth', '/x']          # events first
    calls.clear()
    t[0] = 0.0
    n3 = node([Pub('/gw/status', 99.0)], [Pub('/y', 0.0), Pub('/y', 0.0), Pub('/z', 0.0)])
    # after the deadline the rest is only looked at: the ones not acknowledged yet are
    # named, each topic once
    assert deliver_last([n3, n1], 10.0, clock=lambda: t[0]) == ['/gw/status', '/sc_a/plant/truth']
    assert calls[0] == ('/gw/status', 10.0) and t[0] == 10.0            # one deadline
    assert all(c[1] == 0.0 for c in calls[1:]) and len(calls) == 6       # the rest looked at
    calls.clear()
    t[0] = 0.0
    n4 = node([Pub('/gw/status', 99.0)], [Pub('/late', 99.0), Pub('/fine', 0.0)])
    assert deliver_last([n4], 10.0, clock=lambda: t[0]) == ['/gw/status', '/late']


def test_frozen_counts_a_joined_hosts_nodes_by_the_files_its_agent_syncs(tmp_path):
    """A host that joined the run: its nodes' progress files are written here by its agent
    when they change there; a run whose every process (there too) has stopped moving is
    named, the joined host's nodes with the others."""
    from gw_dynamics.runner.hosts import Host

    class Remote:                        # a joined host's process (runner.join.RemoteProcess)
        pid = 4242

        def poll(self):
            return None
    specs = [NodeSpec(r, 'a', r, '/sc_a', 'x', 'y') for r in ('plant',)] + \
        [NodeSpec(r, 'b', r, '/sc_b', 'x', 'y') for r in ('plant',)]
    sup = Supervisor(tmp_path, specs, layout='spacecraft', domain_id=99, n_steps=10,
                     step_ns=1, watchdog_s=2.0, startup_s=30.0, quiet=True)
    limit = 30.0 + LINGER_WATCHDOGS * 2.0
    here = Child('sc[a]', ['/sc_a/plant'], [], tmp_path / 'a.log', proc=sleeper(), t_started=100.0)
    there = Child('sc[b]', ['/sc_b/plant'], [], tmp_path / 'b.log', proc=Remote(), t_started=100.0,
                  host=Host('sc_b', '10.0.0.3', ('b',), 'join'))
    sup.children = [here, there]
    try:
        assert there.remote and there.alive
        progress(tmp_path, '/sc_a/plant', next_step=5, phase='running')
        progress(tmp_path, '/sc_b/plant', next_step=5, phase='running')
        assert sup._frozen(1000.0) is None
        progress(tmp_path, '/sc_b/plant', next_step=6, phase='running')     # the agent synced
        assert sup._frozen(1000.0 + limit) is None
        err = sup._frozen(1000.0 + 2 * limit + 1)        # seen changed at 1000 + limit
        assert err.startswith('/sc_a/plant (process sc[a]), /sc_b/plant (process sc[b]) did not '
                              'answer'), err
    finally:
        here.proc.kill()
        here.proc.wait()


def test_a_signal_after_the_run_is_kept_for_the_phase_after_the_bag_not_lost(tmp_path):
    """Between the watch loop's end and the metrics phase (the bag is being finished, which
    must not be cut short) a SIGINT is held back, not ignored: run_cli acts on it once the
    bag and summary.json are written (a Ctrl-C there used to vanish: the report then ran to
    its end, or a test's signal was lost)."""
    sup, a, b = _two_children(tmp_path)
    for c in (a, b):
        c.proc.kill()
        c.proc.wait()
        c.proc = subprocess.Popen(['true'])
        os.waitid(os.P_PID, c.proc.pid, os.WEXITED | os.WNOWAIT)
    progress(tmp_path, '/sc_a/plant', phase='done', done=True, closed=True)
    progress(tmp_path, '/sc_a/navigation', phase='done', done=True, closed=True)
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        out = sup.run()
        assert out.status == 'ok' and sup.deferred_signal is None
        os.kill(os.getpid(), signal.SIGINT)          # no KeyboardInterrupt: held back
        assert sup.deferred_signal == 'SIGINT'
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def test_a_silent_node_is_named_with_where_it_stood(tmp_path):
    """A node that faults waiting on another that is alive but silent: the diagnosis names
    the silent one first, with its phase, next step and what it waited for when the failure
    showed (its progress file), e.g. a restarted life that never got an answer."""
    sup, a, b = _two_children(tmp_path)
    progress(tmp_path, '/sc_a/plant', next_step=422, phase='running',
             waiting=['/sc_a/navigation/solution (step 421)'])
    progress(tmp_path, '/sc_a/navigation', next_step=400, phase='running',
             waiting=[f'the FLUSHED answer of /n{i} to its restart' for i in range(5)])
    d = tmp_path / '.run' / 'faults'
    d.mkdir(parents=True)
    (d / f'{file_name("/sc_a/plant")}.json').write_text(json.dumps(
        {'node': '/sc_a/plant', 'message': 'waited 120.0 s (wall) for '
         '/sc_a/navigation/solution at step 421', 'topic': '/sc_a/navigation/solution',
         'step': 421, 'wall_time': 1.0}))
    try:
        sup._alive_at_failure = {'/sc_a/plant': True, '/sc_a/navigation': True}
        sup._progress_at_failure = sup.progress()
        lines = sup.diagnose()
        assert lines[0] == ('/sc_a/navigation was still running but not answering (phase '
                            'running, next step 400, waiting for the FLUSHED answer of /n0 to '
                            'its restart, the FLUSHED answer of /n1 to its restart, the '
                            'FLUSHED answer of /n2 to its restart ...)'), lines
        assert lines[1].startswith('/sc_a/plant: waited 120.0 s'), lines
        # without a progress file: named, nothing more said
        sup._progress_at_failure = {}
        assert sup.diagnose()[0] == '/sc_a/navigation was still running but not answering'
    finally:
        for c in (a, b):
            c.proc.kill()
            c.proc.wait()


def test_a_stopped_process_is_named_through_what_the_others_wait_for(tmp_path):
    """One process per spacecraft, B's stopped (SIGSTOP): A's navigation reports the wait
    for its sensors' frame; A's sensors answer, waiting for their beams; the link delay
    answers, waiting for B's truth; B's nodes have not rewritten their progress files since.
    The diagnosis follows the waits to B and names B's nodes as stopped or stuck, first."""
    from gw_dynamics.framework.constants import publisher_of
    assert publisher_of('/sc_a/link/beams_in') == '/link_delay'
    nodes = {'sc[a]': [f'/sc_a/{r}' for r in ('plant', 'sensors', 'navigation', 'dfacs')],
             'sc[b]': [f'/sc_b/{r}' for r in ('plant', 'sensors', 'navigation', 'dfacs')],
             'universe': ['/link_delay', '/recorder']}
    specs = [NodeSpec('plant', 'a', 'plant', '/sc_a', 'x', 'y')]
    sup = Supervisor(tmp_path, specs, layout='spacecraft', domain_id=99, n_steps=10,
                     step_ns=1, watchdog_s=10.0, quiet=True)
    sup.children = [Child(label, fqns, [], tmp_path / f'{label}.log') for label, fqns in
                    nodes.items()]
    waits = {'/sc_a/sensors': [['/sc_a/link/beams_in', 301]],
             '/link_delay': [['/sc_b/plant/truth', 291]],
             '/sc_b/plant': [['/sc_b/dfacs/cmd', 290]]}
    for fqns in nodes.values():
        for f in fqns:
            w = waits.get(f, [])
            progress(tmp_path, f, next_step=300, phase='running', waits=w,
                     waiting=[f'{t} (step {k})' for t, k in w])
    d = tmp_path / '.run' / 'faults'
    d.mkdir(parents=True)
    (d / f'{file_name("/sc_a/navigation")}.json').write_text(json.dumps(
        {'node': '/sc_a/navigation', 'message': 'waited 10.0 s (wall) for /sc_a/sensors/frame '
         'at step 301', 'topic': '/sc_a/sensors/frame', 'step': 301, 'wall_time': 1.0}))
    sup._alive_at_failure = {f: True for fqns in nodes.values() for f in fqns}
    sup._progress_at_failure = sup.progress()
    sup._ages_at_failure = {f: (12.0 if f.startswith('/sc_b/') else 0.4)
                            for fqns in nodes.values() for f in fqns}
    for f in sup._ages_at_failure:      # seen (a file, its stat) since 100 s
        sup._progress_seen[f] = (('ino', 1, 1), 100.0)
    lines = sup.diagnose()
    assert lines[0].startswith(
        '/sc_b/plant was still running but not answering: no sign of life for 12 s (its '
        'process sc[b] stopped, or stuck in a step) (phase running'), lines
    assert lines[0].endswith('(what /sc_a/sensors waited for)'), lines
    named = [line.split(' ')[0] for line in lines]
    assert len(set(named)) == len(named), lines                    # each node once
    assert set(named[:4]) == set(nodes['sc[b]']), lines           # all of B, and only B
    assert named[4:] == ['/sc_a/navigation:'], lines
    # the same without B's silence: the waits prove nothing (a healthy node's snapshot
    # may show none), so the node the fault names is named, as it stood
    sup._ages_at_failure = {f: 0.4 for f in sup._ages_at_failure}
    assert sup.diagnose() == [
        '/sc_a/sensors was still running but not answering (phase running, next step 300, '
        'waiting for /sc_a/link/beams_in (step 301))',
        '/sc_a/navigation: waited 10.0 s (wall) for /sc_a/sensors/frame at step 301']
    # a finished node, a node without a progress file and a life still loading are not
    # silent, however old their files; a dead node ends the chain (it is named as dead)
    sup._ages_at_failure = {f: (12.0 if f.startswith('/sc_b/') else 0.4)
                            for f in sup._ages_at_failure}
    progress(tmp_path, '/sc_b/sensors', next_step=300, phase='done', done=True)
    sup._progress_at_failure = sup.progress()
    assert not sup._silent('/sc_b/sensors') and sup._silent('/sc_b/navigation')
    sup._progress_seen['/sc_b/navigation'] = (None, 0.0)
    assert not sup._silent('/sc_b/navigation')
    b = next(c for c in sup.children if c.label == 'sc[b]')
    b.t_started = sup._progress_seen['/sc_b/plant'][1] + 1.0
    assert not sup._silent('/sc_b/plant')
    sup._alive_at_failure['/link_delay'] = False
    assert sup._holdup('/sc_a/sensors', {}, set()) is None
