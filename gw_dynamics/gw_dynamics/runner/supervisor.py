"""The launcher behind ``scripts/run.sh``: starts a run's processes, watches them, ends them,
merges the bag and writes ``summary.json``.

It is a plain Python program (no rclpy): children are ROS 2 processes; it talks to them
through their exit codes, signals and small files in ``RUN/.run/`` (progress and fault
reports written by :mod:`gw_dynamics.ros.step_node`).
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from gw_dynamics.bag.shards import PARAMS_META, merge_shards, params_metadata
from gw_dynamics.framework import checkpoint as CK
from gw_dynamics.framework.constants import publisher_of
from gw_dynamics.framework.params import ConfigError
from gw_dynamics.framework.process import reap
from gw_dynamics.framework.simtime import s_to_ns
from gw_dynamics.framework.outdir import atomic_write_text
from gw_dynamics.runner.hosts import NUMERIC_ENVS, PROFILE_ENVS
from gw_dynamics.runner.spec import NodeSpec, executable_in, write_spec

GRACE_INT_S = 10.0        # SIGINT -> SIGTERM
GRACE_TERM_S = 5.0        # SIGTERM -> SIGKILL
EXIT_GRACE_S = 15.0       # a process whose nodes all finished must exit within this
# the run's end began (a process ended well, a node is done): the nodes still at work must
# progress (or end) within this many watchdog times plus EXIT_GRACE_S, or the run stops with
# them named (the recorder waits one watchdog time for a DONE that may have been lost)
LINGER_WATCHDOGS = 2.0
# the locks of the ROS domains in use by runs on this machine (GW_DOMAIN_LOCK_DIR: another
# place, e.g. for a test that plays a second host)
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / 'gw_pointing_domains'
DOMAIN_RANGE = range(1, 101)


@dataclass
class Child:
    label: str
    fqns: list[str]
    cmd: list[str]
    log: Path
    proc: subprocess.Popen | None = None
    exit_code: int | None = None
    signal: int | None = None
    cpu_s: float = 0.0
    maxrss_kb: int = 0
    t_end: float = 0.0
    t_done: float | None = None       # when all its nodes reported done
    hung_at_exit: bool = False        # killed by us after finishing (data complete)
    lives: int = 1                    # started this many times (restarts + 1)
    restart_refused: bool = False     # died and is not restarted (the run stops)
    cpu_prev: float = 0.0             # CPU seconds of its earlier lives
    restart_step: int | None = None   # the step its last life was restarted at
    host: object = None               # its host (runner.hosts.Host) in a run over hosts
    env: dict | None = None           # its environment (the supervisor's, or its host's)
    lost: bool = False                # on a joined host that was lost: its end is unknown
    sent: set = field(default_factory=set)   # the signals the supervisor sent its life to end it
    t_started: float = 0.0            # time.monotonic() its current life was started
    fault_killed: bool = False        # its current life was killed by the fault schedule

    @property
    def remote(self) -> bool:
        """Started by the agent of a host that joined the run (runner.join)."""
        return self.host is not None and self.host.launcher == 'join'

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.exit_code is None and self.signal is None


@dataclass
class Outcome:
    status: str                       # ok | failed | interrupted
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    peak_rss_kb: int = 0              # the largest process
    sum_rss_kb: int = 0               # every process's peak, summed (an upper bound of the total)


def run_identity() -> str:
    """A new run's identity (``run.id``, in every node's status): unique per run, not part
    of the simulation (the seed alone sets its random streams)."""
    return uuid.uuid4().hex[:12]


class DomainInUse(RuntimeError):
    """The ROS domain asked for is held by another gw-pointing run on this machine."""


def acquire_domain_id(requested: int | None):
    """(id, lock fd): a ROS domain id no other gw-pointing run on this machine uses, held by a
    lock for the run's life. An explicit id that another run holds raises DomainInUse (two
    runs on one domain would consume each other's messages; a run of another host on the
    same network is caught by the nodes themselves: NodeStatus.run_id)."""
    lock_dir = Path(os.environ.get('GW_DOMAIN_LOCK_DIR') or DOMAIN_LOCK_DIR)
    lock_dir.mkdir(parents=True, exist_ok=True)
    ids = [requested] if requested is not None else list(DOMAIN_RANGE)
    for i in ids:
        fd = os.open(lock_dir / f'{i}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return i, fd
        except BlockingIOError:
            os.close(fd)
            if requested is not None:
                raise DomainInUse(f'ROS domain {i} is in use by another gw-pointing run on this '
                                  f'machine ({lock_dir / f"{i}.lock"}): give this run another '
                                  '--domain-id, or leave it out (a free one is picked)') from None
    raise RuntimeError(f'no free ROS domain id in {DOMAIN_RANGE.start}-{DOMAIN_RANGE.stop - 1}')


# ----------------------------------------------------------------------- the run's lock
# RUN/.run/launcher.lock: flock'ed (exclusive) by the launcher from the start of its
# processes to its exit, so a tool that must not work on a live run (scripts/bag_recover.sh)
# can tell: a launcher killed by SIGKILL releases it with its last file descriptor, which is
# exactly the "killed run" case. Its content (JSON: pid, process start time, tool) says who
# holds it. RUN/.run/processes.json lists the run's processes (pid, start time) for the
# moment between a launcher's death and its children's (they get SIGTERM and close their
# shards; see framework.process.set_parent_death_signal).
RUN_LOCK = Path('.run') / 'launcher.lock'
PROCESSES_FILE = Path('.run') / 'processes.json'


class RunDirInUse(RuntimeError):
    """The run directory is held by a live launcher (or a recovery) on this machine."""


def process_start_time(pid: int) -> int | None:
    """The start time of process ``pid`` (clock ticks since boot, /proc/PID/stat field 22),
    None if there is no such process: with the pid, it names a process without confusion
    with a later one that reuses the pid."""
    try:
        with open(f'/proc/{pid}/stat', 'rb') as f:
            data = f.read()
        return int(data[data.rindex(b')') + 2:].split()[19])
    except (OSError, ValueError, IndexError):
        return None


def process_alive(pid: int | None, start_time: int | None) -> bool:
    """Whether the process ``pid`` that started at ``start_time`` still runs (not a zombie)."""
    if not pid:
        return False
    st = process_start_time(int(pid))
    if st is None or (start_time is not None and st != int(start_time)):
        return False
    try:
        with open(f'/proc/{pid}/stat', 'rb') as f:
            data = f.read()
        return data[data.rindex(b')') + 2:].split()[0] != b'Z'
    except (OSError, ValueError):
        return False


def hold_run_lock(run_dir: Path, tool: str) -> int:
    """Take RUN/.run/launcher.lock (exclusive, non-blocking) for this process and record who
    holds it; the descriptor (returned) is not inherited by children and is released when
    it is closed or the process ends, however it ends. RunDirInUse if another process holds
    it."""
    path = run_dir / RUN_LOCK
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _lock_info(fd)
        os.close(fd)
        raise RunDirInUse(f'{run_dir} is in use by {_holder_words(holder)}') from None
    except BaseException:
        os.close(fd)
        raise
    try:
        info = json.dumps({'pid': os.getpid(), 'start_time': process_start_time(os.getpid()),
                           'tool': tool, 'wall_time': time.time()}).encode() + b'\n'
        os.ftruncate(fd, 0)
        os.pwrite(fd, info, 0)
    except OSError:
        pass                      # the lock is what matters; its content is informative
    return fd


def _lock_info(fd: int) -> dict:
    try:
        return json.loads(os.pread(fd, 4096, 0) or b'{}')
    except (OSError, ValueError):
        return {}


def _holder_words(info: dict) -> str:
    if not info.get('pid'):
        return 'another process'
    return f'{info.get("tool") or "a launcher"} (pid {info["pid"]})'


def run_lock_holder(run_dir: Path) -> dict | None:
    """Who holds RUN/.run/launcher.lock (its recorded pid, start time, tool), None when no
    process holds it (or there is none). Opens the lock read-only: nothing of the run's is
    changed."""
    path = run_dir / RUN_LOCK
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _lock_info(fd) or {'pid': None}
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def live_processes(run_dir: Path) -> list[dict]:
    """The run's processes (RUN/.run/processes.json) still running: a launcher killed hard
    leaves its children running for the few seconds they take to close their shards."""
    try:
        info = json.loads((run_dir / PROCESSES_FILE).read_text())
    except (OSError, ValueError):
        return []
    return [p for p in info.get('processes', [])
            if isinstance(p, dict) and process_alive(p.get('pid'), p.get('start_time'))]


class Supervisor:
    LABEL = 'gw_run'            # progress lines start with it

    def __init__(self, run_dir: Path, specs: list[NodeSpec], *, layout: str, domain_id: int,
                 n_steps: int, step_ns: int, watchdog_s: float, startup_s: float = 120.0,
                 quiet: bool = False,
                 lock_fd: int | None = None, restartable: set[str] | None = None,
                 restart_window_steps: int = 0, kills: list[dict] | None = None,
                 hosts=None):
        """``restartable``: the nodes (flight software, each alone in its process) the
        supervisor restarts when their process is killed, unless it was killed again within
        ``restart_window_steps`` of its restart point; ``kills``: the fault schedule's
        process kills ({'name', 'node', 'step'}), carried out once the node's progress
        reaches the step; ``hosts``: a runner.hosts.HostPlan, each process started on the
        host that carries its spacecraft (or the universe) with that host's discovery
        profile."""
        self.run_dir = run_dir
        self.specs = specs
        self.layout = layout
        self.domain_id = domain_id
        self.n_steps = n_steps
        self.step_ns = step_ns
        self.watchdog_s = watchdog_s
        self.startup_s = startup_s
        self.quiet = quiet
        self.children: list[Child] = []
        # RUN/.run/launcher.lock, held from start() (or from the caller's hold_run_lock) to
        # the process's end
        self.lock_fd: int | None = lock_fd
        self._stop_requested: str | None = None
        self._alive_at_failure: dict[str, bool] = {}
        self._progress_at_failure: dict[str, dict] = {}
        self._ages_at_failure: dict[str, float] = {}   # s since its progress file changed
        self.t0 = 0.0
        self.restartable = set(restartable or ())
        self.restart_window_steps = int(restart_window_steps)
        self.kills = [dict(k) for k in (kills or [])]
        self.restarts: list[dict] = []   # each kill or death of a flight process, and its fate
        self.env: dict[str, str] = {}
        self._last_kill_check = 0.0
        self.hosts = hosts
        self.join = None                 # runner.join.JoinServer when hosts join the run
        self.join_problems: list[str] = []
        self.agent_ssh = None            # runner.join.AgentsOverSsh: agents started over ssh
        self.agent_ssh_exits: dict[str, int] = {}
        self.deferred_signal: str | None = None   # a SIGINT/SIGTERM while the bag is finished
        self._linger: tuple[float, object] | None = None   # (since, the last ones' progress)
        self._t_stuck_check = 0.0
        self._progress_seen: dict[str, tuple] = {}   # node -> (its file's stat, when it changed)

    # --------------------------------------------------------------------- start
    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        env['ROS_LOG_DIR'] = str(self.run_dir / 'logs' / 'ros')
        env['PYTHONUNBUFFERED'] = '1'
        env['RCUTILS_COLORIZED_OUTPUT'] = '0'
        return env

    def start(self) -> None:
        if self.lock_fd is None:
            # held to this process's exit: the bag merge and summary.json come after run()
            self.lock_fd = hold_run_lock(self.run_dir, self.LABEL)
        logs = self.run_dir / 'logs'
        logs.mkdir(parents=True, exist_ok=True)
        if self.layout in ('composed', 'spacecraft'):
            # composed: every node in one process; spacecraft: one process per spacecraft
            # (its plant, sensors, navigation, DFACS), the link delay and the recorder alone
            groups: dict[str, list[NodeSpec]] = {}
            for sp in self.specs:
                key = 'composed' if self.layout == 'composed' else (
                    f'sc[{sp.sc}]' if sp.sc else sp.role)
                groups.setdefault(key, []).append(sp)
            self.children = []
            for label, specs in groups.items():
                spec_path = self.run_dir / '.run' / f'launch_{label.replace("[", "_").rstrip("]")}.json'
                spec_path.parent.mkdir(parents=True, exist_ok=True)
                write_spec(spec_path, specs)
                self.children.append(Child(label, [sp.fqn for sp in specs],
                                           [executable_in('gw_dynamics', 'gw_composed'), '--spec',
                                            str(spec_path)],
                                           logs / f'{label.replace("[", "_").rstrip("]")}.log'))
        else:
            self.children = [Child(s.label, [s.fqn], s.command(),
                                   logs / f'{s.label.replace("[", "_").rstrip("]")}.log')
                             for s in self.specs]
        env = self.env = self._env()
        self._place(env)
        self._wait_for_joining_hosts()
        try:
            self._start_children(env)
        except BaseException:
            # what did start is stopped (here and on joined hosts), the agents ended
            self._stop_all()
            if self.join is not None:
                self.join.close()
                self._end_agents_over_ssh()
            raise

    def _start_children(self, env: dict[str, str]) -> None:
        # every log opened before any process is started: a full or read-only disk is an
        # OSError here, with nothing running yet
        handles = []
        try:
            for c in self.children:
                handles.append(open(c.log, 'wb'))
        except OSError:
            for fh in handles:
                fh.close()
            raise
        self.t0 = time.monotonic()
        try:
            for c, fh in zip(self.children, handles):
                c.t_started = time.monotonic()
                if c.remote:
                    c.proc = self.join.start(c.host.name, c.label, c.cmd, self._join_env(c),
                                             c.log, unset=[k for k in NUMERIC_ENVS if k not in c.env])
                    continue
                c.proc = subprocess.Popen(self._command(c, c.cmd), stdout=fh,
                                          stderr=subprocess.STDOUT, env=c.env or env,
                                          stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            for fh in handles:
                fh.close()
        self._write_processes()

    def _place(self, env: dict[str, str]) -> None:
        """In a run over hosts: each process on the host of its spacecraft (the universe's:
        link delay, recorder), with that host's Fast DDS profile (discovery by unicast
        initial peers, no shared memory) and the RMW told to take it as it is."""
        if self.hosts is None:
            return
        from gw_dynamics.runner import hosts as H
        profiles = self.hosts.write_profiles(self.run_dir)
        by_fqn = {sp.fqn: sp for sp in self.specs}
        for c in self.children:
            c.host = self.hosts.host_of(by_fqn[c.fqns[0]].sc)
            c.env = {**env, **{k: str(profiles[c.host.name]) for k in H.PROFILE_ENVS},
                     'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT'}
            c.env.pop('ROS_STATIC_PEERS', None)

    # what a joined host's process gets of the coordinator's environment (the rest is the
    # agent's own: its paths, its checkout)
    JOIN_ENV = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', *PROFILE_ENVS,
                'RMW_IMPLEMENTATION', 'PYTHONUNBUFFERED', 'RCUTILS_COLORIZED_OUTPUT', *NUMERIC_ENVS)

    def _join_env(self, c: Child) -> dict[str, str]:
        return {k: c.env[k] for k in self.JOIN_ENV if k in (c.env or {})}

    def _wait_for_joining_hosts(self) -> None:
        """In a run whose plan has hosts that join (launcher: join): listen for their agents
        and wait until each has joined (JoinError names the missing ones)."""
        if self.hosts is None or not self.hosts.joining():
            return
        from gw_dynamics.runner import join as J
        co = self.hosts.coordinator
        names = [h.name for h in self.hosts.joining()]
        self.join = J.JoinServer(co.address, co.port, J.read_key(co.key_file), self.run_dir,
                                 J.repo_root(), names, lost_after_s=self.watchdog_s)
        for h in self.hosts.joining():
            self.join.announce(h.name, [c.cmd for c in self.children if c.host is h])

        def on_wait(missing):
            if not self.quiet:
                by_ssh = [m for m in missing if self.agent_ssh and m in self.agent_ssh.procs]
                print(f'[{self.LABEL}] waiting for host {", ".join(missing)} to join ' +
                      (f'(their agents started over ssh: {", ".join(by_ssh)})' if by_ssh else
                       f'(scripts/host.sh --join {co.address}:{co.port} --host NAME --key-file '
                       f'FILE there)'), file=sys.stderr, flush=True)
        try:
            self.agent_ssh = J.AgentsOverSsh([h for h in self.hosts.joining() if h.started_by_ssh],
                                             co, self.join.key, self.run_dir / 'logs', J.repo_root())
            self.join.wait(co.timeout_s, on_wait, check=self.agent_ssh.ended_before_joining,
                           hint=self.agent_ssh.hint if self.agent_ssh else None)
        except J.JoinError:
            self.join.close()
            self._end_agents_over_ssh()
            raise
        except KeyboardInterrupt:
            self.join.close()
            self._end_agents_over_ssh()
            err = J.JoinError(f'interrupted while waiting for host {", ".join(self.join.missing())} '
                              'to join')
            err.interrupted = True
            raise err from None

    def _end_agents_over_ssh(self) -> None:
        """The agents this process started over ssh end (after the bye, or a failed start):
        their exit statuses into agent_ssh_exits."""
        if self.agent_ssh:
            self.agent_ssh_exits = self.agent_ssh.end(self.join.lost)

    @staticmethod
    def _ended_by_us(c: Child) -> bool:
        """Its life ended by a signal the supervisor sent to end it (not the fault schedule's
        kill, which stands for a crash, even if the stop's signals followed it)."""
        return c.signal is not None and c.signal in c.sent and not c.fault_killed

    def _signal(self, c: Child, sig: int, ours: bool = True) -> None:
        """Send ``sig`` to the child's process (through its host's agent if it joined).
        ``ours``: to end it (its death by that signal is then no fault of its own; not so
        for a kill of the fault schedule, which stands for a crash)."""
        if ours:
            c.sent.add(sig)
        if c.remote:
            c.proc.send_signal(sig)
            return
        try:
            os.kill(c.proc.pid, sig)
        except ProcessLookupError:
            pass

    def _command(self, c: Child, cmd: list[str]) -> list[str]:
        """The command line that starts ``cmd`` for ``c`` (on its host, if it has one)."""
        return cmd if c.host is None else c.host.command(cmd, c.env, self.env)

    def _lost_hosts(self) -> list[str]:
        """In a run over hosts: each host that cannot be reached now, with its nodes (the
        others' watchdogs only see that their inputs stopped)."""
        if self.hosts is None:
            return []
        out = []
        for h in self.hosts.hosts:
            why = self.join.lost(h.name) if h.launcher == 'join' and self.join else h.unreachable()
            if why:
                nodes = [f for c in self.children if c.host is h for f in c.fqns]
                out.append(f'host {h.name} ({h.address}) is lost: {why}; its nodes '
                           f'{_names(nodes)} are cut off from the run')
        return out

    def where(self, fqn: str) -> str:
        """' (host NAME, ADDRESS)' for a node of a run over hosts, else ''."""
        c = next((c for c in self.children if fqn in c.fqns), None)
        return '' if c is None or c.host is None else f' (host {c.host.name}, {c.host.address})'

    def _write_processes(self) -> None:
        me = os.getpid()
        procs = [{'process': c.label, 'pid': c.proc.pid,
                  'start_time': process_start_time(c.proc.pid)} for c in self.children
                 if c.proc and not c.remote]       # a joined host's pids are not this machine's
        try:
            atomic_write_text(self.run_dir / PROCESSES_FILE, json.dumps({
                'launcher': {'pid': me, 'start_time': process_start_time(me)},
                'processes': procs}, indent=1) + '\n')
        except OSError as exc:      # informative only (the lock says whether the run lives)
            print(f'{self.LABEL}: warning: {exc}', file=sys.stderr)

    def release_lock(self) -> None:
        """Release RUN/.run/launcher.lock (the end of the process does it too)."""
        if self.lock_fd is not None:
            os.close(self.lock_fd)
            self.lock_fd = None

    # --------------------------------------------------------------------- watch
    def _reap(self) -> None:
        for c in self.children:
            if not c.alive:
                continue
            # the end of a process: from wait4 here, or from its host's agent
            end = c.proc.ended if c.remote else reap(c.proc)
            if end is None and c.remote and c.proc.lost:
                c.lost = True
                c.exit_code = -1                     # not known: its host is cut off
                c.t_end = time.monotonic()
                continue
            if end is None:
                continue
            c.exit_code, c.signal = end['exit_code'], end['signal']
            c.cpu_s = c.cpu_prev + end['cpu_s']
            c.maxrss_kb = max(c.maxrss_kb, end['maxrss_kb'])
            c.t_end = time.monotonic()

    def _node_files(self, kind: str) -> dict[str, dict]:
        """The nodes' reports under .run/<kind>/ (one JSON file a node, keyed by its 'node'),
        skipping a file that is being written or unreadable."""
        d = self.run_dir / '.run' / kind
        out = {}
        for p in sorted(d.glob('*.json')) if d.is_dir() else []:
            try:
                f = json.loads(p.read_text())
                out[f['node']] = f
            except (OSError, ValueError, KeyError):
                continue
        return out

    def faults(self) -> dict[str, dict]:
        return self._node_files('faults')

    def progress(self) -> dict[str, dict]:
        return self._node_files('progress')

    def request_stop(self, why: str) -> None:
        self._stop_requested = why

    def loop_times(self) -> tuple[int, float | None, float | None]:
        """(steps every plant completed, wall time the first plant started, wall time the
        last plant finished or None) from the plants' progress files."""
        plants = [v for k, v in self.progress().items() if k.endswith('/plant')]
        steps = [v['next_step'] for v in plants]
        starts = [v['wall_started'] for v in plants if v.get('wall_started')]
        dones = [v['wall_done'] for v in plants if v.get('wall_done')]
        t0 = min(starts) if starts else None
        t1 = max(dones) if plants and len(dones) == len(plants) else None
        return (min(steps) if steps else 0), t0, t1

    def _print_progress(self) -> None:
        if self.quiet:
            return
        k, t0, t1 = self.loop_times()
        if t0 is None:
            print(self._startup_line(), file=sys.stderr, flush=True)
            return
        sim_s = k * self.step_ns / 1e9
        wall_run = ((t1 or time.time()) - t0) if t0 else 0.0
        rtf = sim_s / wall_run if wall_run > 0 else 0.0
        wall = time.monotonic() - self.t0
        total = self.n_steps * self.step_ns / 1e9
        print(f'[{self.LABEL} {wall:7.1f} s] t_sim {sim_s:9.1f} / {total:.1f} s '
              f'({100.0 * k / self.n_steps:5.1f} %)  real-time factor {rtf:6.1f}x',
              file=sys.stderr, flush=True)

    def _startup_line(self) -> str:
        """Before the first step: how many nodes are up, connected and at the start gate,
        and what the slowest of them still waits for (from the nodes' progress files)."""
        wall = time.monotonic() - self.t0
        prog = self.progress()
        n = len(self.specs)
        phases = [p.get('phase', 'running' if p.get('started') else 'gate') for p in prog.values()]
        connected = sum(ph != 'connecting' for ph in phases)
        line = (f'[{self.LABEL} {wall:7.1f} s] starting: {len(prog)} of {n} nodes built, '
                f'{connected} connected (the run starts when all {n} are)')
        pending = [s.fqn for s in self.specs if s.fqn not in prog]
        if pending:     # its process imports, builds its module, loads the compiled kernels
            line += f'; still loading: {_names(pending)}'
        else:
            waits = [(f, p.get('waiting') or []) for f, p in prog.items()
                     if p.get('phase') == 'connecting']
            if waits:
                f, w = waits[0]
                line += f'; {f} waits for ' + (', '.join(w[:2]) + (' ...' if len(w) > 2 else '')
                                               if w else 'its topics')
        return line

    def wait(self) -> Outcome:
        """Watch until every child ended by itself, or stop them on a fault or a signal."""
        errors: list[str] = []
        last_print = 0.0
        first_failure: float | None = None
        died_by_signal = False
        status = 'ok'
        while True:
            self._reap()
            now = time.monotonic()
            if first_failure is None:
                self._inject_kills(now)
                self._restart_killed()
            if self.join is not None:
                self.join.check()
            if not any(c.alive for c in self.children):
                break
            failed = [c for c in self.children if not c.alive and not c.hung_at_exit and
                      (c.signal is not None or c.exit_code not in (0, None))]
            faults = self.faults()
            if (failed or faults) and first_failure is None:
                first_failure = now
                died_by_signal = any(c.signal is not None for c in failed)
            if first_failure is not None and not self._alive_at_failure:
                # who was alive when the failure showed (the others report faults or die),
                # and where each stood (a silent node's diagnosis says it)
                self._alive_at_failure = {f: c.alive for c in self.children for f in c.fqns}
                self._progress_at_failure = self.progress()
                self._ages_at_failure = {f: now - self._seen_change(f, now)
                                         for c in self.children for f in c.fqns}
            if first_failure is not None:
                # Let the other nodes' watchdogs name what they wait on, then stop everyone.
                # (their timers run late on a loaded host: a margin that grows with the wait)
                grace = (self.watchdog_s + max(3.0, 0.25 * self.watchdog_s)) \
                    if died_by_signal else 1.0
                if now - first_failure > grace or not self._waiting_may_report():
                    status = 'failed'
                    break
            if self._stop_requested:
                status = 'interrupted'
                errors.append(f'run interrupted ({self._stop_requested})')
                break
            if now - last_print > 2.0:
                self._print_progress()
                last_print = now
            if first_failure is None:
                self._kill_hung_at_exit(now)
                stuck = None
                if now - self._t_stuck_check >= 1.0:    # coarse checks: once a second
                    self._t_stuck_check = now
                    prog = self.progress()
                    stuck = self._lingering(now, prog) or self._frozen(now, prog)
                if stuck:
                    status = 'failed'
                    errors.append(stuck)
                    break
            time.sleep(0.05)
        self._stop_all()
        if self.join is not None:
            # every joined host's files (shards above all) into the run directory, before
            # the bag is merged
            if not self.quiet:
                print(f'[{self.LABEL}] collecting the files of host '
                      f'{", ".join(self.join.links)}', file=sys.stderr, flush=True)
            self.join_problems = self.join.collect()
            self.join.close()
            self._end_agents_over_ssh()
            for name, code in self.agent_ssh_exits.items():
                if code != 0 and not self.quiet:
                    print(f'[{self.LABEL}] the agent of host {name} (started over ssh) ended '
                          f'with exit {code}: RUN/logs/agent_{name}.log', file=sys.stderr, flush=True)
        self._print_progress()
        if self.join_problems:
            status = 'failed' if status == 'ok' else status
            errors.extend(self.join_problems)
        if status == 'ok':
            bad = [c for c in self.children if not c.hung_at_exit and
                   (c.signal is not None or c.exit_code != 0)]
            if bad or self.faults():
                status = 'failed'
        if status == 'failed':
            errors = [f'{e["node"]}: {e["why"]}; not restarted' for e in self.restarts
                      if e.get('restarted') is False] + self.diagnose() + errors
            full = self.disk_full()
            if full:
                errors.insert(0, full)
        out = Outcome(status, errors)
        out.warnings = [f'{c.label} did not exit within {EXIT_GRACE_S:.0f} s after its last step '
                        '(middleware teardown); killed; its data are complete'
                        for c in self.children if c.hung_at_exit]
        out.wall_s = time.monotonic() - self.t0
        out.cpu_s = sum(c.cpu_s for c in self.children)
        out.peak_rss_kb = max((c.maxrss_kb for c in self.children), default=0)
        out.sum_rss_kb = sum(c.maxrss_kb or 0 for c in self.children)
        return out

    def run(self) -> Outcome:
        """Start, watch until the end (SIGINT/SIGTERM stop the run in order), then hold
        those signals back so that finalising the bag is not cut short: one that comes is
        kept in ``deferred_signal`` (its name) for the phase after it, never lost."""
        def on_signal(signum, frame):
            self.request_stop(signal.Signals(signum).name)
        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        if not self.children or self.children[0].proc is None:
            self.start()
        outcome = self.wait()

        def defer(signum, frame):
            self.deferred_signal = signal.Signals(signum).name
        signal.signal(signal.SIGINT, defer)
        signal.signal(signal.SIGTERM, defer)
        return outcome

    # --------------------------------------------------------------------- restarts
    def _inject_kills(self, now: float) -> None:
        """The schedule's process kills: SIGKILL to a node's process once its progress
        file says it reached the fault's step (the run's data do not depend on when)."""
        if not self.kills or now - self._last_kill_check < 0.1:
            return
        self._last_kill_check = now
        prog = self.progress()
        for kill in self.kills:
            if kill.get('done'):
                continue
            c = next((c for c in self.children if kill['node'] in c.fqns), None)
            p = prog.get(kill['node'], {})
            if c is None or not c.alive or p.get('pid') != c.proc.pid or \
                    p.get('next_step', -1) < kill['step']:
                continue
            if p.get('done'):           # the node got to the end first: nothing to kill
                kill['done'] = True
                kill['skipped'] = 'the node had finished'
                continue
            try:
                self._signal(c, signal.SIGKILL, ours=False)
            except ProcessLookupError:
                pass
            c.fault_killed = True
            kill['done'] = True
            kill['killed_at_step'] = p['next_step']
            if not self.quiet:
                print(f'[{self.LABEL}] fault {kill["name"]}: killed {kill["node"]} (pid '
                      f'{c.proc.pid}) at step {p["next_step"]}', file=sys.stderr, flush=True)

    def _restart_killed(self) -> None:
        """A flight process killed (by a signal, with no fault report of its own) is
        started again as its node's next life, unless it is not restartable or was killed
        again within the window: then the run stops as for any other death."""
        for c in self.children:
            if c.alive or c.proc is None or c.hung_at_exit or c.signal is None or \
                    self._ended_by_us(c) or c.restart_refused:
                continue
            if len(c.fqns) != 1 or c.fqns[0] not in self.restartable:
                continue
            fqn = c.fqns[0]
            prog = self.progress().get(fqn, {})
            step = prog.get('next_step', 0)
            event = {'node': fqn, 'signal': signal.Signals(c.signal).name,
                     'died_at_step': step, 'life': c.lives - 1, 'wall_s': time.monotonic() - self.t0}
            if fqn in self.faults():
                c.restart_refused = True
                continue
            if prog.get('done') and prog.get('closed'):
                c.hung_at_exit = True      # killed after its last step: its data are complete
                continue
            why = ''
            if c.signal != signal.SIGKILL:
                # a crash (SIGSEGV, SIGABRT...) would crash again: only a kill is restarted
                why = f'ended by {event["signal"]}, not killed: a crash is not restarted'
            elif step < 1:
                why = 'killed before the run\'s first step (the start gate waits for it)'
            elif c.remote:
                why = 'on a host that joined the run: its agent does not restart processes'
            elif any(o.exit_code == 0 for o in self.children if o is not c):
                why = 'killed while the run ends (other processes have finished)'
            elif c.restart_step is not None and step - c.restart_step < self.restart_window_steps:
                why = (f'killed again {(step - c.restart_step) * self.step_ns / 1e9:.1f} s '
                       f'(simulated) after its restart at step {c.restart_step}, within '
                       f'the restart window of {self.restart_window_steps * self.step_ns / 1e9:.0f} s')
            if why:
                event['restarted'] = False
                event['why'] = why
                self.restarts.append(event)
                c.restart_refused = True
                self._stop_restart_record(fqn)
                continue
            self._restart(c, fqn, step, event)

    def _stop_restart_record(self, fqn: str) -> None:
        """The node is not restarted again: the others' watchdogs no longer wait for it."""
        rec = CK.restart_record_path(self.run_dir, fqn)
        try:
            info = json.loads(rec.read_text())
        except (OSError, ValueError):
            return
        info['stopped'] = True
        atomic_write_text(rec, json.dumps(info, indent=1))

    def _restart(self, c: Child, fqn: str, step: int, event: dict) -> None:
        life = c.lives
        rec = CK.restart_record_path(self.run_dir, fqn)
        rec.parent.mkdir(parents=True, exist_ok=True)
        try:
            info = json.loads(rec.read_text())
        except (OSError, ValueError):
            info = {'node': fqn, 'lives': []}
        info['lives'].append({'life': life, 'died_at_step': step, 'signal': event['signal'],
                              'wall_restarted': time.time()})
        try:
            atomic_write_text(rec, json.dumps(info, indent=1))
            with open(c.log, 'ab') as fh:
                fh.write(f'\n[{self.LABEL}] {fqn} ended by {event["signal"]} at step {step}: '
                         f'restarted as life {life}\n'.encode())
                fh.flush()
                proc = subprocess.Popen(self._command(c, c.cmd + ['-p', f'run.restart_generation:={life}']),
                                        stdout=fh, stderr=subprocess.STDOUT, env=c.env or self.env,
                                        stdin=subprocess.DEVNULL, start_new_session=True)
        except OSError as exc:           # a full disk, no more processes: the run stops
            event['restarted'] = False
            event['why'] = f'could not be restarted: {exc}'
            self.restarts.append(event)
            c.restart_refused = True
            self._stop_restart_record(fqn)
            return
        c.proc = proc
        c.t_started = time.monotonic()
        c.cpu_prev = c.cpu_s
        c.t_done = None
        c.signal = c.exit_code = None
        c.sent = set()
        c.fault_killed = False
        c.lives += 1
        c.restart_step = step
        event['restarted'] = True
        event['restarted_as_life'] = life
        self.restarts.append(event)
        self._write_processes()
        if not self.quiet:
            print(f'[{self.LABEL}] {fqn} was killed ({event["signal"]}) at step {step}: '
                  f'restarted (life {life}); it rebuilds from its last checkpoint',
                  file=sys.stderr, flush=True)

    def restart_report(self) -> list[dict]:
        """Each death of a restartable process: killed when, restarted or not (and why), and
        (from the restarted node's record) the steps it rebuilt and where it rejoined."""
        out = []
        lives: dict[str, list] = {}
        for e in self.restarts:
            e = {k: v for k, v in e.items() if k != 'wall_s'}
            rec = CK.restart_record_path(self.run_dir, e['node'])
            if e.get('restarted'):
                if e['node'] not in lives:
                    try:
                        lives[e['node']] = json.loads(rec.read_text()).get('lives', [])
                    except (OSError, ValueError):
                        lives[e['node']] = []
                life = next((x for x in lives[e['node']]
                             if x.get('life') == e['restarted_as_life']), {})
                for k in ('rebuilt_from_step', 'rejoined_at_step', 'identical'):
                    if k in life:
                        e[k] = life[k]
                if 'wall_rejoined' in life and 'wall_restarted' in life:
                    e['restart_wall_s'] = round(life['wall_rejoined'] - life['wall_restarted'], 2)
            out.append(e)
        return out

    def _kill_hung_at_exit(self, now: float) -> None:
        """A process whose nodes all reported done (shards closed) but that does not exit
        (Fast DDS can spin in its participant teardown) is killed after EXIT_GRACE_S: the
        run's data are complete, the run is not failed for it (a warning says so)."""
        prog = None
        for c in self.children:
            if not c.alive:
                continue
            if c.t_done is None:
                if prog is None:
                    prog = self.progress()
                if all(_finished(prog, f) for f in c.fqns):
                    c.t_done = now
            elif now - c.t_done > EXIT_GRACE_S:
                c.hung_at_exit = True
                self._signal(c, signal.SIGKILL)

    def _lingering(self, now: float, prog: dict | None = None) -> str | None:
        """The run's end began (a process ended well, or a node reported done) and the nodes
        still at work, alive, have not moved for LINGER_WATCHDOGS watchdog times +
        EXIT_GRACE_S: no node is left to notice (the others' watchdogs wait on inputs, and
        nothing is sent any more), in any layout (the recorder of the composed process too).
        The error names them and what they say they wait for."""
        ended = [c for c in self.children if not c.alive]
        if any(c.exit_code != 0 and not c.hung_at_exit for c in ended) or \
                any(c.lives > 1 and now - c.t_started < self.startup_s for c in self.children):
            self._linger = None     # a death (the failure path's), or a restart loading
            return None
        prog = self.progress() if prog is None else prog
        # a process whose nodes all finished and closed their shards is _kill_hung_at_exit's
        alive = [c for c in self.children
                 if c.alive and not all(_finished(prog, f) for f in c.fqns)]
        began = bool(ended) or any(prog.get(f, {}).get('done') for c in self.children
                                   for f in c.fqns)
        if not alive or not began:
            self._linger = None
            return None
        fqns = [f for c in alive for f in c.fqns]
        seen = tuple((f, prog.get(f, {}).get('next_step'), prog.get(f, {}).get('phase'),
                      bool(prog.get(f, {}).get('done')), bool(prog.get(f, {}).get('closed')))
                     for f in fqns)
        if self._linger is None or self._linger[1] != seen:
            self._linger = (now, seen)
            return None
        limit = LINGER_WATCHDOGS * self.watchdog_s + EXIT_GRACE_S
        if now - self._linger[0] <= limit:
            return None
        working = [f for f in fqns if not prog.get(f, {}).get('done')]
        parts = []
        for f in working:
            parts.append(f'{f}{self.where(f)}{self._stood(prog.get(f, {}))}')
        if not working:                         # all done, a shard never closed
            parts = [f'{f}{self.where(f)} (done, its shard not closed)' for f in fqns
                     if not _finished(prog, f)]
        return (f'{"; ".join(parts)} did not end: the run\'s end had begun (the other nodes '
                f'finished) and {"it" if len(parts) == 1 else "they"} made no progress for '
                f'{limit:.0f} s')

    def _frozen(self, now: float, prog: dict | None = None) -> str | None:
        """Every process alive and no node of the run has rewritten its progress file (the
        nodes' periodic work does, twice a second, once connected; the time masters from
        their start) for the start-up timeout plus LINGER_WATCHDOGS watchdog times (each
        process's nodes' start-up timeouts while a node of it is at its first steps, which
        load what is not compiled yet): every process is frozen (one process for all, the
        composed layout, stuck in a step: nobody else is left to notice). A file's change
        is timed here, on this clock, from its stat (no clock of another host or of the
        file system compared; a joined host's are written here by its agent's sync, when
        they change there). Not once a process ended (``_lingering``'s). The error names the
        nodes."""
        if not self.children or any(not c.alive for c in self.children):
            return None
        prog = self.progress() if prog is None else prog
        d = self.run_dir / '.run' / 'progress'
        latest, silent, first = 0.0, [], 1
        for c in self.children:
            latest = max(latest, c.t_started)    # a new life starts its wait anew
            # at its first steps: no node of it that is still at work past step 1 (the
            # recorder and the link delay never count steps, the others do)
            steps = [prog.get(f, {}).get('next_step', 0) for f in c.fqns
                     if not prog.get(f, {}).get('done')]
            if steps and max(steps) <= 1:
                first = max(first, len(c.fqns))
            for f in c.fqns:
                p = prog.get(f, {})
                seen = self._seen_change(f, now, d)
                if self._progress_seen[f][0] is not None:
                    latest = max(latest, seen)
                if p.get('done'):
                    continue
                silent.append(f'{f} (process {c.label})')
        limit = self.startup_s * first + LINGER_WATCHDOGS * self.watchdog_s
        if not silent or now - latest <= limit:
            return None
        return (f'{_names(silent, 6)} did not answer: their processes are alive but no node '
                f'of the run reported anything for {now - latest:.0f} s (a process stuck '
                'in a step or in the middleware; see their logs)')

    def _seen_change(self, fqn: str, now: float, d: Path | None = None) -> float:
        """When (this clock) the node's progress file was last seen to change: its stat
        compared with the one seen before (now, the first time or at a change)."""
        d = self.run_dir / '.run' / 'progress' if d is None else d
        try:
            st = (d / f'{CK.file_name(fqn)}.json').stat()
            sig = (st.st_ino, st.st_mtime_ns, st.st_size)
        except OSError:
            sig = None
        last = self._progress_seen.get(fqn)
        if last is None or last[0] != sig:
            self._progress_seen[fqn] = last = (sig, now)
        return last[1]

    def publisher_of(self, topic: str) -> str | None:
        return publisher_of(topic)

    def _waiting_may_report(self) -> bool:
        return any(c.alive for c in self.children)

    def _stop_all(self) -> None:
        def send(sig):
            for c in self.children:
                if c.alive:
                    self._signal(c, sig)
        for sig, grace in ((signal.SIGINT, GRACE_INT_S), (signal.SIGTERM, GRACE_TERM_S),
                           (signal.SIGKILL, 5.0)):
            if not any(c.alive for c in self.children):
                break
            send(sig)
            t_end = time.monotonic() + grace
            while time.monotonic() < t_end and any(c.alive for c in self.children):
                self._reap()
                time.sleep(0.05)
        self._reap()

    # --------------------------------------------------------------------- diagnosis
    DISK_FULL_MARKS = (b'No space left on device', b'ENOSPC', b'no space left on device',
                       b'Disk quota exceeded', b'EDQUOT')

    def disk_full(self) -> str | None:
        """'the disk is full ...' when a process that failed says so in its log (a shard
        that could not be written: OutputWriteError / OSError ENOSPC), else None."""
        hits = []
        for c in self.children:
            if c.hung_at_exit or (c.signal is None and c.exit_code in (0, None)):
                continue
            try:
                with open(c.log, 'rb') as f:
                    f.seek(max(0, os.path.getsize(c.log) - 65536))
                    tail = f.read()
            except OSError:
                continue
            if any(m in tail for m in self.DISK_FULL_MARKS):
                hits.append(c.label)
        try:
            st = os.statvfs(self.run_dir)
            avail = st.f_bavail * st.f_frsize
        except OSError:
            avail = None
        # the logs are on the same file system: a node's last words may not have fit, so a
        # file system with (next to) nothing left is said whoever the logs name
        full_now = avail is not None and avail < 64 * 1024
        if not hits and not full_now:
            return None
        failed = [c.label for c in self.children if not c.hung_at_exit and
                  not (c.signal is None and c.exit_code in (0, None))]
        who = (f'{", ".join(hits)} could not write (see their logs)' if hits else
               f'the processes that failed ({", ".join(failed) or "none yet"}) could not '
               'say so in their logs')
        free = '' if avail is None else f'; {avail / 1e6:.1f} MB free there now'
        return (f'no space left on device (ENOSPC) on the file system of {self.run_dir}: '
                f'{who}{free}; the shards written so far are kept in '
                f'{self.run_dir / ".shards"}')

    def _silent(self, fqn: str) -> bool:
        """Alive at the failure and at work, but its progress file (rewritten twice a second
        by a node whose process runs) had not changed for half a watchdog time (3 s at
        least). Not a node that had finished (it stops rewriting; its process may take a
        while to exit), one with no progress file yet, or a new life still loading (its
        process started after the file's last change)."""
        if not self._alive_at_failure.get(fqn):
            return False
        p = self._progress_at_failure.get(fqn)
        seen = self._progress_seen.get(fqn)
        if not p or p.get('done') or p.get('phase') == 'done' or seen is None or \
                seen[0] is None:
            return False
        c = next((c for c in self.children if fqn in c.fqns), None)
        if c is not None and c.t_started >= seen[1]:
            return False
        return self._ages_at_failure.get(fqn, 0.0) > max(3.0, 0.5 * self.watchdog_s)

    def _holdup(self, node: str, faults: dict, seen: set) -> str | None:
        """From a node that did not report a fault, along the inputs its progress file says
        it waited for (their publishers), to the first that is silent: the node holding the
        loop up. None when the chain ends before one (a node that waits for nothing, died,
        reported a fault, or closes a circle): the waits then prove nothing."""
        seen = set(seen) | {node}
        while not self._silent(node):
            if not self._alive_at_failure.get(node):
                return None
            waits = (self._progress_at_failure.get(node) or {}).get('waits') or []
            nxt = next((p for p in (self.publisher_of(w[0]) for w in waits
                                    if isinstance(w, (list, tuple)) and w and
                                    isinstance(w[0], str)) if p), None)
            if nxt is None or nxt in seen or nxt in faults:
                return None
            seen.add(nxt)
            node = nxt
        return node

    @staticmethod
    def _stood(p: dict | None) -> str:
        """Where a node stood by its progress file: ' (phase running, next step 421,
        waiting for ...)', or '' without one (None)."""
        if p is None:
            return ''
        w = p.get('waiting') or []
        return (f' (phase {p.get("phase", "unknown")}, next step {p.get("next_step", "?")}'
                + (f', waiting for {", ".join(w[:3])}' + (' ...' if len(w) > 3 else '')
                   if w else '') + ')')

    def diagnose(self) -> list[str]:
        """Human-readable causes, root causes first: for every node that reported a fault,
        the chain of nodes it waited on is followed to one that did not report (it died, or
        it is alive but silent); then every fault report."""
        faults = self.faults()
        state: dict[str, str] = {}
        for c in self.children:
            if c.hung_at_exit:
                why = None                       # finished, killed by us at exit
            elif c.lost:
                why = 'is cut off (its host is lost)'
            elif c.signal is not None and not self._ended_by_us(c):
                why = f'was killed by {signal.Signals(c.signal).name}'
            elif c.signal is not None:
                why = None
            elif c.exit_code not in (0, None, 130):
                why = f'exited with code {c.exit_code}'
            else:
                why = None
            for f in c.fqns:
                if why:
                    state[f] = why
                elif self._alive_at_failure.get(f):
                    age = self._ages_at_failure.get(f, 0.0)
                    state[f] = 'was still running but not answering' + (
                        f': no sign of life for {age:.0f} s (its process {c.label} stopped, '
                        'or stuck in a step)' if self._silent(f) else '') + \
                        self._stood(self._progress_at_failure.get(f))
        roots: list[str] = []
        for node, f in sorted(faults.items(), key=lambda kv: kv[1].get('wall_time', 0)):
            seen = {node}
            pub = self.publisher_of(f.get('topic', ''))
            while pub and pub in faults and pub not in seen:
                seen.add(pub)
                pub = self.publisher_of(faults[pub].get('topic', ''))
            if pub and pub not in faults:
                # an answering node that waits in turn: on along what it waits for, to
                # the node that holds the loop up (its process stopped, say)
                via = []
                hold = self._holdup(pub, faults, seen)
                if hold is not None and hold != pub:
                    via, pub = [pub], hold
                if not any(r.startswith(pub + ' ') for r in roots):   # once a node
                    roots.append(f'{pub}{self.where(pub)} {state.get(pub, "did not answer")}'
                                 + (f' (what {via[0]} waited for)' if via else ''))
        for node, why in state.items():
            if node not in faults and (not why.startswith('was still running') or
                                       self._silent(node)) and \
                    not any(r.startswith(node + ' ') for r in roots):
                roots.append(f'{node}{self.where(node)} {why}')
        lines = self._lost_hosts() + list(dict.fromkeys(roots))
        for node, f in sorted(faults.items(), key=lambda kv: kv[1].get('wall_time', 0)):
            lines.append(f'{node}{self.where(node)}: {f["message"]}')
        if not lines:
            for c in self.children:
                if c.signal is not None or c.exit_code not in (0, None):
                    lines.append(f'{c.label} ended with '
                                 f'{"signal " + signal.Signals(c.signal).name if c.signal else "code " + str(c.exit_code)}'
                                 f'{" (sent by the supervisor to stop it)" if self._ended_by_us(c) else ""}'
                                 f' (log: {c.log})')
        return lines


def finalize_bag(run_dir: Path, custom: dict[str, str],
                 param_files: list[Path] | None = None,
                 metadata: dict[str, dict[str, str]] | None = None) -> dict:
    """Merge the shards of a run into RUN/bag (also used by scripts/bag_recover.sh); the
    run's parameter files go into the bag (metadata ``gw_pointing.params``) so that a bag
    alone can be replayed, and ``metadata`` (name -> record) beside them (the run's
    dispersions, ``gw_pointing.dispersions``)."""
    shards = sorted((run_dir / '.shards').glob('*.mcap'))
    bag_dir = run_dir / 'bag'
    if bag_dir.exists():
        raise FileExistsError(f'{bag_dir} exists already')
    meta = {}
    if param_files:
        meta[PARAMS_META] = params_metadata([Path(f) for f in param_files if Path(f).is_file()])
    meta.update(metadata or {})
    res = merge_shards(shards, bag_dir, custom_data=custom, metadata=meta)
    lost = {t: i['published'] - i['recorded'] for t, i in res.topics.items()
            if i['published_complete'] and i['published'] != i['recorded']}
    truncated = set(res.truncated)
    return {
        'bag': str(bag_dir.relative_to(run_dir)),
        'message_count': res.message_count,
        'topics': {t: {'type': i['type'], 'published': i['published'] if i['published_complete'] else None,
                       'recorded': i['recorded']} for t, i in sorted(res.topics.items())},
        'lost': lost,
        'truncated_shards': [str(Path(p).relative_to(run_dir)) for p in res.truncated],
        # why each of them is (a killed writer's end, a cut, a damaged chunk, a failed CRC)
        'shard_problems': {str(s.path.relative_to(run_dir)): s.error or 'cut short'
                           for s in res.shards if str(s.path) in truncated},
        # the shards of killed flight processes that their restarted lives continued
        'restarted_shards': [str(Path(p).relative_to(run_dir)) for p in res.restarted],
        'shards': len(shards),
    }


def close_run_bag(run_dir: Path, custom: dict, param_files: list[Path], outcome: Outcome,
                  keep_shards: bool = False, metadata: dict | None = None) -> dict:
    """finalize_bag, then remove the shards (unless kept or cut short); a bag that cannot
    be finalised or misses messages fails the outcome (its errors say why)."""
    try:
        bag = finalize_bag(run_dir, custom, param_files, metadata)
        if not keep_shards and not bag['truncated_shards']:
            cleanup_shards(run_dir)
    except Exception as exc:  # noqa: BLE001 - a bag problem must not hide the run's outcome
        bag = {'error': f'{type(exc).__name__}: {exc}'}
        hint = ''
        if isinstance(exc, OSError) and (run_dir / '.shards').is_dir():
            hint = (f' (the shards are kept in {run_dir / ".shards"}: once the cause is '
                    f'removed, scripts/bag_recover.sh {run_dir} merges them)')
        if isinstance(exc, OSError) and exc.errno is not None:
            bag['errno'] = errno.errorcode.get(exc.errno, exc.errno)
        outcome.errors.append(f'bag not finalised: {exc}{hint}')
        if outcome.status == 'ok':
            outcome.status = 'failed'
    for shard, why in (bag.get('shard_problems') or {}).items():
        outcome.warnings.append(f'shard {shard} is not whole ({why}): the bag holds its readable '
                                'messages; the shard is kept')
    if bag.get('lost'):
        outcome.errors.append(f'messages missing from the bag: {bag["lost"]}')
        if outcome.status == 'ok':
            outcome.status = 'failed'
    return bag


def cleanup_shards(run_dir: Path) -> None:
    for p in (run_dir / '.shards').glob('*.mcap'):
        p.unlink()
    try:
        (run_dir / '.shards').rmdir()
    except OSError:
        pass


def own_usage() -> tuple[float, int]:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime, ru.ru_maxrss


__all__ = ['Supervisor', 'DomainInUse', 'RunDirInUse', 'hold_run_lock', 'run_lock_holder',
           'live_processes', 'process_alive', 'RUN_LOCK', 'PROCESSES_FILE', 'acquire_domain_id', 'run_identity', 'finalize_bag', 'close_run_bag', 'cleanup_shards', 'publisher_of',
           'ConfigError', 's_to_ns']


def _finished(prog: dict, fqn: str) -> bool:
    """The node's progress file says it did its last step and closed its shard."""
    p = prog.get(fqn, {})
    return bool(p.get('done') and p.get('closed'))


def _names(fqns: list[str], most: int = 4) -> str:
    return ', '.join(fqns[:most]) + (f' and {len(fqns) - most} more' if len(fqns) > most else '')
