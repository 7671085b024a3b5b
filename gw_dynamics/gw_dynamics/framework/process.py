"""Process-level helpers every long-running gw-pointing process shares."""
from __future__ import annotations

import os
import signal


def set_parent_death_signal() -> None:
    """Ask Linux to SIGTERM this process when its parent (a launcher, a campaign) dies, so
    that no orphan keeps running (prctl PR_SET_PDEATHSIG; nothing elsewhere)."""
    try:
        import ctypes
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)       # PR_SET_PDEATHSIG
    except OSError:
        pass


class _Uninterrupted:
    """``with UNINTERRUPTED:`` defers a SIGINT (KeyboardInterrupt) to the end of the block, so
    a message is published and written to the shard both or neither (ports_node), and a
    shard's bytes are handed to the OS whole and once (bag.shards: an interrupt between a
    write and the buffer's reset would write the buffer twice): an interrupted run's bag
    then has every message its nodes published, once. Active once
    ``gw_dynamics.ros.executor_node.run_nodes`` installed :func:`on_sigint`."""
    __slots__ = ('depth', 'pending')

    def __init__(self) -> None:
        self.depth = 0
        self.pending = False

    def __enter__(self) -> None:
        self.depth += 1

    def __exit__(self, *exc) -> None:
        self.depth -= 1
        if self.pending and self.depth == 0:
            self.pending = False
            raise KeyboardInterrupt


UNINTERRUPTED = _Uninterrupted()


def on_sigint(signum, frame) -> None:
    if UNINTERRUPTED.depth:
        UNINTERRUPTED.pending = True
    else:
        raise KeyboardInterrupt


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def interruptible(*, term: bool = True) -> None:
    """A command-line tool's main: SIGINT raises KeyboardInterrupt whatever the process
    inherited, and (``term``) SIGTERM does the same, so that the tool ends the way Ctrl-C
    ends it (its workers stopped, what it keeps said). A background job of a shell without
    job control (a CI job, ``tool.sh ... &``) inherits SIGINT ignored and Python leaves it
    so: a ``kill -INT`` would otherwise be lost and the tool run to its end."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if term:
        signal.signal(signal.SIGTERM, _raise_interrupt)


def interrupt_and_wait(proc, timeout_s: float) -> None:
    """A child still running gets SIGINT (it closes what it writes), then SIGKILL if it has
    not ended within ``timeout_s``; returns once it has ended."""
    import signal
    import subprocess
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def reap(proc) -> dict | None:
    """A child process's end, if it has ended (None: still running), without waiting:
    {'exit_code' (None when a signal ended it), 'signal', 'cpu_s', 'maxrss_kb'} from wait4.
    ``proc`` is a Popen; its returncode is set so that Popen never waits for it again."""
    try:
        pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
    except ChildProcessError:               # already reaped elsewhere: nothing known
        pid, status, ru = proc.pid, 0, None
    if pid == 0:
        return None
    proc.returncode = 0
    signalled = os.WIFSIGNALED(status)
    return {'exit_code': None if signalled else os.WEXITSTATUS(status),
            'signal': os.WTERMSIG(status) if signalled else None,
            'cpu_s': (ru.ru_utime + ru.ru_stime) if ru else 0.0,
            'maxrss_kb': ru.ru_maxrss if ru else 0}
