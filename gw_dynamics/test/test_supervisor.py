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
