"""A host that joins a run (gw_dynamics.runner.join), coordinator and agent on loopback:
the agent gets the run's inputs with the coordinator's paths mapped to its own work
directory, runs what it is given there (never in the coordinator's run directory), sends
progress, logs and the end of each process while they run and every file they wrote at the
end; a wrong key, other code or a host the plan does not have is refused, named; an agent
that goes silent is lost."""
import json
import os
import signal
import socket
import sys
import textwrap
import threading
from multiprocessing.connection import Client
from pathlib import Path

import pytest

from gwtest.guard import until

from gw_dynamics.runner import join as J

REPO = J.repo_root()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


@pytest.fixture
def pair(tmp_path):
    """A coordinator's run directory and JoinServer, an agent thread joined to it."""
    made = []

    def make(lost_after_s=30.0):
        run = tmp_path / 'coordinator' / 'run'
        (run / '.run').mkdir(parents=True)
        (run / 'logs').mkdir()
        key = tmp_path / 'join.key'
        J.make_key(key)
        port = free_port()
        server = J.JoinServer('127.0.0.1', port, J.read_key(key), run, REPO, ['sc_b'],
                              lost_after_s=lost_after_s)
        agent = J.Agent('127.0.0.1', port, J.read_key(key), 'sc_b', tmp_path / 'agent', REPO,
                        timeout_s=30, quiet=True)
        result = []
        t = threading.Thread(target=lambda: result.append(agent.run()), daemon=True)
        t.start()
        server.wait(30)
        made.append((server, t))
        return run, server, agent, result, t
    yield make
    for server, t in made:
        server.close()
        t.join(30)


CHILD = textwrap.dedent('''
    import json, os, pathlib, sys
    spec_path = pathlib.Path(sys.argv[1])
    run = spec_path.parents[1]
    spec = json.loads(spec_path.read_text())
    print('running in', run, 'logs to', os.environ['ROS_LOG_DIR'], flush=True)
    print('params file', sys.argv[3], flush=True)
    (run / '.run' / 'progress').mkdir(parents=True, exist_ok=True)
    (run / '.run' / 'progress' / 'sc_b_plant.json').write_text(json.dumps(
        {'node': '/sc_b/plant', 'next_step': 5, 'params': spec['params'],
         'user': pathlib.Path(sys.argv[3]).read_text()}))
    (run / '.shards').mkdir(exist_ok=True)
    (run / '.shards' / 'sc_b_plant.mcap').write_bytes(bytes(range(256)) * (36 * 1024 + 3))
    sys.exit(3)
''')


def test_a_joined_host_runs_its_part_in_its_own_directory_and_sends_its_files_back(pair, tmp_path):
    run, server, agent, result, t = pair()
    (run / '.run' / 'overrides.yaml').write_text('x: 1\n')
    (run / '.run' / 'launch_sc_b.json').write_text(json.dumps(
        {'params': str(run / '.run' / 'overrides.yaml')}))
    outside = tmp_path / 'user params.yaml'
    outside.write_text('y: 2\n')
    argv = [sys.executable, '-c', CHILD, str(run / '.run' / 'launch_sc_b.json'), '--params-file',
            str(outside)]
    server.announce('sc_b', [argv])
    proc = server.start('sc_b', 'sc[b]', argv, {'ROS_LOG_DIR': str(run / 'logs' / 'ros')},
                        run / 'logs' / 'sc_b.log')
    until(lambda: proc.poll() is not None, 'the process ended')
    assert proc.returncode == 3 and proc.ended['signal'] is None and proc.pid > 0
    here = tmp_path / 'agent'
    # it ran in the agent's directory, with the run's paths mapped there
    log = (run / 'logs' / 'sc_b.log').read_text()
    assert f'running in {here} logs to {here / "logs" / "ros"}' in log, log
    # the params file outside the run and the repository travelled with the inputs
    assert f'params file {here / ".run" / "join" / "0_user params.yaml"}\n' in log, log
    # progress came back while it ran, with the agent's paths mapped back to the coordinator's
    prog = json.loads((run / '.run' / 'progress' / 'sc_b_plant.json').read_text())
    assert prog['params'] == str(run / '.run' / 'overrides.yaml')
    assert prog['user'] == 'y: 2\n'            # a params file outside the run travelled with it
    assert not (run / '.shards').exists()       # nothing but progress before the collection
    assert server.collect(60) == []
    shard = (run / '.shards' / 'sc_b_plant.mcap').read_bytes()
    assert shard == (here / '.shards' / 'sc_b_plant.mcap').read_bytes()
    assert len(shard) > J.CHUNK * 2            # sent in several pieces
    d = server.describe()['sc_b']
    assert d['lost'] is None and d['files_collected'] == 1 and d['workdir'] == str(here)
    server.close()
    t.join(30)
    assert result == [1]                        # its process ended with 3
    assert agent.collected_ok


def test_a_signal_reaches_the_process_on_its_host(pair):
    run, server, agent, result, t = pair()
    proc = server.start('sc_b', 'p', [sys.executable, '-c', 'import time; time.sleep(120)'], {},
                        run / 'logs' / 'p.log')
    until(lambda: proc.pid is not None, 'started')
    proc.send_signal(signal.SIGTERM)
    until(lambda: proc.poll() is not None, 'the process ended')
    assert proc.ended['signal'] == signal.SIGTERM and proc.ended['exit_code'] is None
    assert proc.returncode == -signal.SIGTERM


def test_a_command_that_cannot_start_is_an_ended_process_with_the_reason(pair):
    run, server, agent, result, t = pair()
    proc = server.start('sc_b', 'p', ['/nonexistent/gw_plant'], {}, run / 'logs' / 'p.log')
    until(lambda: proc.poll() is not None, 'reported')
    assert proc.returncode == 127
    assert 'could not start on host sc_b' in (run / 'logs' / 'p.log').read_text()


def test_who_may_join_is_checked(tmp_path):
    key, other = tmp_path / 'k', tmp_path / 'other'
    J.make_key(key)
    J.make_key(other)
    port = free_port()
    server = J.JoinServer('127.0.0.1', port, J.read_key(key), tmp_path / 'run', REPO, ['sc_b'])
    try:
        with pytest.raises(J.JoinError, match='refused the key'):
            J.Agent('127.0.0.1', port, J.read_key(other), 'sc_b', tmp_path / 'a', REPO,
                    timeout_s=5, quiet=True).connect()
        for hello, why in (({'host': 'sc_c', 'code': server.code}, 'is not a joining host'),
                           ({'host': 'sc_b', 'code': '0' * 16}, 'runs other code')):
            c = Client(('127.0.0.1', port), authkey=J.read_key(key))
            c.send({'op': 'hello', 'protocol': J.PROTOCOL, 'pid': 1, **hello})
            answer = c.recv()
            assert answer['op'] == 'refused' and why in answer['why'], answer
            c.close()
        with pytest.raises(J.JoinError, match=r'host sc_b did not join within 0.5 s \(start '
                           r'`scripts/host.sh --join 127.0.0.1:\d+ --host NAME'):
            server.wait(0.5)
        assert any('does not hold the join key' in r for r in server.refused)
    finally:
        server.close()


def test_an_agent_that_goes_silent_is_lost(tmp_path):
    key = tmp_path / 'k'
    J.make_key(key)
    port = free_port()
    server = J.JoinServer('127.0.0.1', port, J.read_key(key), tmp_path / 'run', REPO, ['sc_b'],
                          lost_after_s=0.3)
    try:
        c = Client(('127.0.0.1', port), authkey=J.read_key(key))
        c.send({'op': 'hello', 'protocol': J.PROTOCOL, 'host': 'sc_b', 'code': server.code,
                'pid': 1, 'workdir': '/w', 'repo': str(REPO)})
        assert c.recv()['op'] == 'welcome'
        server.wait(10)
        until(lambda: server.lost('sc_b') is not None, 'lost')   # it never syncs
        assert server.lost('sc_b').startswith('its agent was not heard for')
        assert server.collect(5) == [f'host sc_b: its files could not be collected '
                                     f'({server.lost("sc_b")})']
        c.close()
    finally:
        server.close()


def test_paths_map_whole_names_only_and_back():
    m = J.PathMap([('/tmp/run', '/w/agent'), ('/repo', '/home/gw/repo'),
                   ('/tmp/run/sub', '/w/other')])
    assert m('/tmp/run/.run/x.yaml') == '/w/agent/.run/x.yaml'
    assert m('/tmp/run/sub/y') == '/w/other/y'                 # the longest prefix first
    assert m('/tmp/run2/x') == '/tmp/run2/x'                   # not a prefix of a name
    assert m('/x/tmp/run/y') == '/x/tmp/run/y'                 # not inside another path
    assert m('"/repo/a", "/tmp/run"') == '"/home/gw/repo/a", "/w/agent"'
    assert m('ROS=/tmp/run/logs') == 'ROS=/w/agent/logs'
    assert m.back(m('/tmp/run/.run/p.json /repo/x')) == '/tmp/run/.run/p.json /repo/x'
    assert m.data('shard.mcap', b'/tmp/run') == b'/tmp/run'    # binary files are not touched
    # a JSON document's strings, escaped characters and all
    spec = json.dumps([{'ros_args': ['--params-file', '/tmp/run/.run/p.yaml', '/repo/ü.yaml']}])
    assert '\\u00fc' in spec
    assert json.loads(m.data('.run/launch_x.json', spec.encode())) == [
        {'ros_args': ['--params-file', '/w/agent/.run/p.yaml', '/home/gw/repo/ü.yaml']}]


def test_files_stay_inside_the_directory():
    for bad in ('../x', '/etc/passwd', 'a/../../b', ''):
        with pytest.raises(J.JoinError, match='outside the run directory'):
            J._write(Path('/nonexistent'), bad, b'')


def test_a_key_file_is_checked(tmp_path):
    from gw_dynamics.framework.params import ConfigError
    (tmp_path / 'short').write_text('abc\n')
    with pytest.raises(ConfigError, match='at least 16 bytes'):
        J.read_key(tmp_path / 'short')
    with pytest.raises(ConfigError, match='No such file'):
        J.read_key(tmp_path / 'none')
    J.make_key(tmp_path / 'k')
    assert os.stat(tmp_path / 'k').st_mode & 0o777 == 0o600
    assert len(J.read_key(tmp_path / 'k')) >= 32
    # one line: an agent started over ssh gets the key as one line of its input
    (tmp_path / 'wrapped').write_text('A' * 76 + '\n' + 'B' * 12 + '\n')
    with pytest.raises(ConfigError, match='one line without spaces'):
        J.read_key(tmp_path / 'wrapped')


def test_an_agent_whose_coordinator_goes_silent_stops_its_processes_and_keeps_its_files(tmp_path):
    from multiprocessing.connection import Listener
    key = tmp_path / 'k'
    J.make_key(key)
    listener = Listener(('127.0.0.1', 0), authkey=J.read_key(key))
    port = listener.address[1]
    agent = J.Agent('127.0.0.1', port, J.read_key(key), 'sc_b', tmp_path / 'a', REPO,
                    timeout_s=10, quiet=True)
    result = []
    t = threading.Thread(target=lambda: result.append(agent.run()), daemon=True)
    t.start()
    conn = listener.accept()
    assert conn.recv()['op'] == 'hello'
    conn.send({'op': 'welcome', 'run_dir': '/c/run', 'repo': str(REPO), 'lost_after_s': 0.5})
    conn.send({'op': 'inputs', 'files': {}, 'paths': [['/c/run', str(tmp_path / 'a')]]})
    conn.send({'op': 'start', 'id': 'p', 'argv': [sys.executable, '-c', 'import time; time.sleep(300)'],
               'env': {}, 'log': 'logs/p.log'})
    t.join(60)                               # then nothing more is heard from the coordinator
    assert result == [1]
    assert agent.ended['p']['signal'] == signal.SIGINT   # stopped in order
    assert (tmp_path / 'a' / 'logs' / 'p.log').exists() and not agent.collected_ok
    conn.close()
    listener.close()


def test_a_peer_that_stalls_or_breaks_off_does_not_keep_a_host_out(tmp_path):
    key = tmp_path / 'k'
    J.make_key(key)
    port = free_port()
    server = J.JoinServer('127.0.0.1', port, J.read_key(key), tmp_path / 'run', REPO, ['sc_b'])
    try:
        stalled = socket.create_connection(('127.0.0.1', port))          # never says a word
        probe = socket.create_connection(('127.0.0.1', port))            # reads, then goes
        probe.recv(100)
        probe.close()
        agent = J.Agent('127.0.0.1', port, J.read_key(key), 'sc_b', tmp_path / 'a', REPO,
                        timeout_s=30, quiet=True)
        assert agent.connect()['op'] == 'welcome'
        server.wait(30)
        until(lambda: any('broke off' in r for r in server.refused), 'the probe noted')
        stalled.close()
        agent.conn.close()
    finally:
        server.close()
    # closed: nobody listens there any more
    with pytest.raises(ConnectionRefusedError):
        socket.create_connection(('127.0.0.1', port), timeout=5)


def test_an_agent_gives_up_on_a_coordinator_that_never_answers(tmp_path, monkeypatch):
    monkeypatch.setattr(J, 'HANDSHAKE_S', 0.5)
    key = tmp_path / 'k'
    J.make_key(key)
    mute = socket.socket()
    mute.bind(('127.0.0.1', 0))
    mute.listen(4)                     # connections are taken (backlog), never answered
    try:
        agent = J.Agent('127.0.0.1', mute.getsockname()[1], J.read_key(key), 'sc_b',
                        tmp_path / 'a', REPO, timeout_s=2, quiet=True)
        with pytest.raises(J.JoinError, match='no coordinator answered on 127.0.0.1:\\d+ within 2 s'):
            agent.connect()
    finally:
        mute.close()


def test_a_forced_openblas_kernel_the_cpu_cannot_run_is_named():
    avx2 = 'processor : 0\nflags : fpu sse2 avx avx2 fma\n'
    old = 'processor : 0\nflags : fpu sse2 avx\n'
    assert J.cpu_cannot('Haswell', avx2) is None and J.cpu_cannot(None, old) is None
    assert J.cpu_cannot('Prescott', old) is None                  # not known: not judged
    why = J.cpu_cannot('Haswell', old)
    assert why.startswith("the run uses OpenBLAS's Haswell kernels") and 'lacks avx2, fma' in why


def _fake_ssh(tmp_path, monkeypatch):
    """An `ssh` on PATH that runs the remote command here with sh (its options and
    destination read and dropped), as a real ssh without a terminal would there."""
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    (bin_dir / 'ssh').write_text('#!/bin/sh\nfor a; do last="$a"; done\nexec sh -c "$last"\n')
    (bin_dir / 'ssh').chmod(0o755)
    monkeypatch.setenv('PATH', f'{bin_dir}:{os.environ["PATH"]}')


def _agents_over_ssh(tmp_path, monkeypatch, run, **host_kw):
    """A coordinator's JoinServer for host sc_b (run directory ``run``, logs in run/logs) and
    sc_b's agent started through the `ssh` stand-in: (server, agents, key file)."""
    from gw_dynamics.runner.hosts import Coordinator, Host
    _fake_ssh(tmp_path, monkeypatch)
    key = tmp_path / 'join.key'
    J.make_key(key)
    (run / 'logs').mkdir(parents=True, exist_ok=True)
    port = free_port()
    server = J.JoinServer('127.0.0.1', port, J.read_key(key), run, REPO, ['sc_b'])
    host = Host('sc_b', '127.0.0.2', ('b',), 'join', 'gw@bench-b', **host_kw)
    agents = J.AgentsOverSsh([host], Coordinator('127.0.0.1', port, str(key), 60.0),
                             J.read_key(key), run / 'logs', REPO)
    return server, agents, key


def test_an_agent_started_over_ssh_joins_with_the_key_on_its_input_and_ends_with_the_run(
        tmp_path, monkeypatch):
    """launcher {ssh: DEST, join: true}: the coordinator starts scripts/host.sh --join over
    ssh, the key on its standard input; it joins, and ends after the bye with exit 0."""
    run = tmp_path / 'run'
    server, agents, key = _agents_over_ssh(tmp_path, monkeypatch, run, tmpdir=str(tmp_path / 'b'))
    try:
        server.wait(120, check=agents.ended_before_joining)
        # a new work directory in tmpdir for each run
        assert server.describe()['sc_b']['workdir'].startswith(str(tmp_path / 'b' / 'gw_join_sc_b_'))
        assert server.collect(60) == []
    finally:
        server.close()
        exits = agents.end(server.lost)
    log = (run / 'logs' / 'agent_sc_b.log').read_text()
    assert exits == {'sc_b': 0}, log
    assert 'joined the run of 127.0.0.1:' in log and 'the coordinator ended the run' in log
    assert J.read_key(key).decode() not in log
    assert list((tmp_path / 'b').iterdir()) == []        # removed once its files went back


def test_an_agent_over_ssh_that_cannot_start_is_named_with_its_output(tmp_path, monkeypatch):
    server, agents, _ = _agents_over_ssh(tmp_path, monkeypatch, tmp_path, repo='/nonexistent/gw')
    try:
        with pytest.raises(J.JoinError, match=r'host sc_b: its agent, started by ssh gw@bench-b, '
                           r'ended with exit 2 before it joined: .*/nonexistent/gw'):
            server.wait(120, check=agents.ended_before_joining)
    finally:
        server.close()
        assert agents.end(server.lost) == {'sc_b': 2}


def test_an_agent_whose_key_comes_on_its_input_stops_when_that_input_ends(tmp_path):
    """host.sh --key-file -: the key is the first line of standard input; the end of that
    input (the coordinator's ssh gone) stops the agent as a hang-up does, even while it is
    still looking for its coordinator; a short key is refused (exit 2)."""
    import subprocess
    key = tmp_path / 'join.key'
    J.make_key(key)
    cmd = [sys.executable, '-m', 'gw_dynamics.runner.host_cli', '--join',
           f'127.0.0.1:{free_port()}', '--host', 'sc_b', '--key-file', '-', '--timeout', '600',
           '--workdir', str(tmp_path / 'w')]
    p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdin.write(key.read_bytes())
    p.stdin.flush()
    p.stdin.close()                    # nobody listens on the port: only the end of input ends it
    try:
        rc = p.wait(timeout=120)         # (a hang guard: it ends within a second or two)
    finally:
        p.kill()
    err = p.stderr.read()
    assert rc == 130, err.decode()[-2000:]
    assert b'Fatal Python error' not in err
    r = subprocess.run(cmd, input=b'short\n', capture_output=True, timeout=120)
    assert r.returncode == 2 and b'the join key on standard input: at least 16 bytes' in r.stderr


def test_an_agent_that_loses_its_coordinator_and_then_its_input_still_kills_what_it_started(tmp_path):
    """The coordinator dies: the connection ends first, the agent stops its processes
    (SIGINT, then SIGKILL after a grace); the end of its input (ssh gone) comes meanwhile
    and must not cut that stop short, or a process that ignores SIGINT would stay."""
    import subprocess
    from multiprocessing.connection import Listener
    key = tmp_path / 'k'
    J.make_key(key)
    listener = Listener(('127.0.0.1', 0), authkey=J.read_key(key))
    pid_file = tmp_path / 'child.pid'
    err = open(tmp_path / 'agent.err', 'wb')
    agent = subprocess.Popen(
        [sys.executable, '-m', 'gw_dynamics.runner.host_cli', '--join',
         f'127.0.0.1:{listener.address[1]}', '--host', 'sc_b', '--key-file', '-',
         '--workdir', str(tmp_path / 'a'), '--timeout', '60'],
        stdin=subprocess.PIPE, stderr=err)
    child = None
    try:
        agent.stdin.write(key.read_bytes())
        agent.stdin.flush()
        conn = listener.accept()
        assert conn.recv()['op'] == 'hello'
        conn.send({'op': 'welcome', 'run_dir': '/c/run', 'repo': str(REPO), 'lost_after_s': 60})
        conn.send({'op': 'inputs', 'files': {}, 'paths': [['/c/run', str(tmp_path / 'a')]]})
        stubborn = ('import os, signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); '
                    f'open({str(pid_file)!r}, "w").write(str(os.getpid())); time.sleep(300)')
        conn.send({'op': 'start', 'id': 'p', 'argv': [sys.executable, '-c', stubborn], 'env': {},
                   'log': 'logs/p.log'})
        until(lambda: pid_file.exists() and pid_file.read_text(), 'the process started')
        child = int(pid_file.read_text())
        conn.close()                      # the coordinator is gone ...
        listener.close()
        # ... the agent is in its stop's grace (SIGINT sent, SIGKILL 10 s later) ...
        until(lambda: b'lost the coordinator' in (tmp_path / 'agent.err').read_bytes(),
              'the agent stopping its processes')
        agent.stdin.close()               # ... when its ssh's end reaches it
        assert agent.wait(timeout=120) == 1, (tmp_path / 'agent.err').read_text()[-2000:]
        try:
            os.kill(child, 0)
            alive = True
        except ProcessLookupError:
            alive = False
        assert not alive, 'the process that ignores SIGINT was left running'
    finally:
        agent.kill()
        err.close()
        if child is not None:
            try:
                os.kill(child, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_a_join_timeout_of_an_agent_over_ssh_quotes_its_output(tmp_path, monkeypatch):
    """An agent started over ssh that does not join in time (a checkout still setting itself
    up, a hung connection): the error says where it was started and what it printed."""
    (tmp_path / 'scripts').mkdir()
    (tmp_path / 'scripts' / 'host.sh').write_text('#!/bin/sh\necho "[bootstrap] building"\nexec sleep 600\n')
    (tmp_path / 'scripts' / 'host.sh').chmod(0o755)
    server, agents, _ = _agents_over_ssh(tmp_path, monkeypatch, tmp_path, repo=str(tmp_path))
    try:
        until(lambda: b'building' in (tmp_path / 'logs' / 'agent_sc_b.log').read_bytes(), 'its output')
        with pytest.raises(J.JoinError, match=r'host sc_b did not join within 1 s \(started over '
                           r'ssh: sc_b; .*bootstrap.*sc_b: \[bootstrap\] building\)'):
            server.wait(1, check=agents.ended_before_joining, hint=agents.hint)
    finally:
        server.close()
        exits = agents.end(server.lost)        # a host that never joined: ended at once
    assert exits['sc_b'] != 0
