"""Running nodes: one EventsExecutor per process, the order of shutdown, exit codes, the
console-script entry point of a node class."""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path
from typing import Callable

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future

from gw_dynamics.framework import params as P
from gw_dynamics.framework.process import set_parent_death_signal
from gw_dynamics.ros.handover import INTRA
from gw_dynamics.framework.process import on_sigint
from gw_dynamics.ros.step_node import _PROCESS_NODES, NodeFault, StepNode, write_fault

EXIT_FAULT = 3
EXIT_INTERRUPTED = 130
ACK_WAIT_S = 10.0        # at the end, for the readers to acknowledge the last messages


def _run_dir_from_args(argv: list[str], fqn: str) -> Path | None:
    """run.dir from the --params-file files of a command line (for faults raised while a
    node was being built)."""
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']
    try:
        d = P.get_str(P.load_node_params(files, fqn), 'run.dir', '')
    except (P.ConfigError, OSError):
        return None
    return Path(d) if d else None


def _profiler():
    """CPU-time profile of the spin loop when GW_PROFILE_DIR is set (development aid)."""
    if not os.environ.get('GW_PROFILE_DIR'):
        return None
    import cProfile
    p = cProfile.Profile(time.process_time)
    p.enable()
    return p



def deliver_last(nodes, limit_s: float, clock=time.monotonic) -> list[str]:
    """Wait for every reader to acknowledge the nodes' last messages: the status and event
    publishers first, then the steps', ``limit_s`` in all however many publishers wait on a
    reader that no longer answers. Returns the topics still unacknowledged (none: all)."""
    deadline = clock() + limit_s
    pubs = [p.pub for n in nodes for p in getattr(n, 'event_outputs', [])] + \
        [p.pub for n in nodes for p in getattr(n, 'outputs', [])]
    for i, pub in enumerate(pubs):
        left = deadline - clock()
        if left <= 0 or not pub.wait_for_all_acked(Duration(seconds=left)):
            # the time is up: the rest only looked at (acknowledged meanwhile, or not)
            rest = [q for q in pubs[i + 1:] if not q.wait_for_all_acked(Duration(seconds=0))]
            return list(dict.fromkeys(q.topic_name for q in [pub] + rest))
    return []


def run_nodes(factories: list[Callable[[], Node]], *, args: list[str] | None = None,
              intra_process: bool = False) -> int:
    """Create the nodes, spin them on one EventsExecutor until every StepNode is done, a fault
    is raised or the process is interrupted; then close shards and shut down in the order
    that avoids Fast DDS spinning at exit. Returns the process exit code."""
    set_parent_death_signal()
    INTRA.__init__()                        # this run's nodes register anew
    # before rclpy.init, whose handler chains to this one: SIGINT still stops the executor,
    # but never between publishing a message and recording it
    signal.signal(signal.SIGINT, on_sigint)
    # a hang-up (a node started over ssh whose connection the supervisor closes) ends the
    # run as an interrupt does: the shard closed, nothing lost
    signal.signal(signal.SIGHUP, on_sigint)
    _PROCESS_NODES.clear()                  # this run's step nodes register anew
    rclpy.init(args=args if args is not None else sys.argv)
    from rclpy.experimental import EventsExecutor
    executor = EventsExecutor()
    nodes: list[Node] = []
    code = 0
    reason = ''
    try:
        for f in factories:
            n = f()
            nodes.append(n)
            executor.add_node(n)
        steppers = [n for n in nodes if isinstance(n, StepNode)]
        if intra_process and steppers and all(n.ctx.intra_process for n in steppers):
            INTRA.link(executor)
        # the executor spins in C++ until every node is done (a future each node's last step
        # completes), instead of returning to Python after every event
        all_done = Future()

        def check_done() -> None:
            if all(n.done for n in steppers) and not all_done.done():
                all_done.set_result(True)
        for n in steppers:
            n.on_done = check_done
        prof = _profiler()
        try:
            check_done()
            while not all_done.done():
                # bounded waits: without a timeout this call hung every process of a run,
                # busy (tried once: a smoke run never ended)
                executor.spin_until_future_complete(all_done, timeout_sec=1.0)
                if not all_done.done() and not rclpy.ok():
                    raise ExternalShutdownException()
        finally:
            if prof is not None:
                prof.disable()
                prof.dump_stats(os.environ['GW_PROFILE_DIR'] + f'/{os.getpid()}.prof')
        # deliver the last messages before leaving: the steps', and the DONE status (a reader
        # that never gets it, the recorder, would wait for it to the end of time)
        left = deliver_last(nodes, ACK_WAIT_S)
        if left:
            print(f'not every reader acknowledged the last messages within {ACK_WAIT_S:.0f} s '
                  f'(still waiting on {", ".join(left[:4])}{" ..." if len(left) > 4 else ""}); '
                  'exiting', file=sys.stderr, flush=True)
    except NodeFault as exc:
        code, reason = EXIT_FAULT, str(exc)
        print(f'FAULT {exc.node}: {exc}', file=sys.stderr, flush=True)
        if not any(getattr(n, 'fault', None) is exc for n in nodes):   # raised in a constructor
            argv = getattr(exc, 'argv', None) or (args if args is not None else sys.argv)
            write_fault(_run_dir_from_args(argv, exc.node), exc.node, str(exc), exc.topic, exc.step)
    except (KeyboardInterrupt, ExternalShutdownException):
        code, reason = EXIT_INTERRUPTED, 'interrupted'
    finally:
        for n in nodes:
            if isinstance(n, StepNode):
                try:
                    n.close(reason)
                except Exception as exc:  # noqa: BLE001
                    print(f'could not close the shard of {n.fqn}: {exc}', file=sys.stderr)
        executor.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return code


def main_for(node_cls) -> Callable[[], None]:
    """Console-script entry point for one node class."""
    def main() -> None:
        sys.exit(run_nodes([lambda: node_cls()]))
    return main