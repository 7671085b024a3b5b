"""The Foxglove bridge of a run or a replay (``--foxglove [PORT]``): checked before anything
starts, started beside the run's processes (not one of them: it is not in the start gate,
and its failure does not fail the run), stopped after them; its counts go to summary.json
``foxglove``."""
from __future__ import annotations

import errno
import json
import signal
import socket
import subprocess
import sys
from pathlib import Path

from gw_dynamics.framework.params import ConfigError

STATS = Path('.run') / 'foxglove.json'


def add_arguments(ap) -> None:
    """The live-view options of run.sh and replay.sh."""
    ap.add_argument('--foxglove', type=int, nargs='?', const=8765, default=None, metavar='PORT',
                    help='serve it live to Foxglove (WebSocket, default port 8765; README, '
                    '"Watching a run live"): every topic with its ros2msg schema, CDR as '
                    'published, the simulated time; at most --foxglove-rate messages a second '
                    'per topic')
    ap.add_argument('--foxglove-host', default='127.0.0.1', metavar='ADDR',
                    help='address the Foxglove server listens on (default 127.0.0.1; 0.0.0.0: '
                    'every interface)')
    ap.add_argument('--foxglove-topics', default='all', metavar='LIST',
                    help='topics streamed: comma-separated shell patterns, e.g. "/sc_a/*,/clock" '
                    '(default all)')
    ap.add_argument('--foxglove-backlog', type=int, default=4096, metavar='N',
                    help="frames each viewer's outbox holds (default 4096): a slower viewer "
                    'loses its oldest messages, counted in summary.json foxglove.viewers')
    ap.add_argument('--foxglove-rate', type=float, default=20.0, metavar='HZ',
                    help='messages a second of wall time per topic at most (default 20; 0: every '
                    'message; event topics are sent whole)')


def check_server(host: str, port: int, rate_hz: float, backlog: int = 4096,
                 probe_port: bool = True) -> None:
    """ConfigError if the server could not start: no foxglove-sdk or websockets, a port in use
    (``probe_port``: it listens on this host) or out of range, a negative rate, an outbox of
    no frames."""
    if backlog < 1:
        raise ConfigError(f'--foxglove-backlog must be >= 1, got {backlog}')
    if not 0 < port < 65536:
        raise ConfigError(f'--foxglove PORT must be 1-65535, got {port}')
    if not rate_hz >= 0:
        raise ConfigError(f'--foxglove-rate must be >= 0 (0: every message), got {rate_hz}')
    try:
        import foxglove  # noqa: F401
        import websockets  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f'--foxglove needs the foxglove-sdk and websockets packages ({exc}); '
                          'scripts/bootstrap.sh installs them') from None
    if not probe_port:
        return
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.bind((host, port))
    except OSError as exc:
        why = 'in use' if exc.errno == errno.EADDRINUSE else exc.strerror
        raise ConfigError(f'--foxglove: cannot listen on {host}:{port} ({why})') from None
    finally:
        s.close()


class Viewer:
    def __init__(self, run_dir: Path, env: dict, host: str, port: int, topics: str,
                 rate_hz: float, label: str = 'gw_run', backlog: int = 4096):
        self.run_dir = Path(run_dir)
        self.label = label
        self.env = dict(env)
        self.host, self.port = host, port
        self.cmd = [sys.executable, '-m', 'gw_dynamics.bag.transport.foxglove_node',
                    '--host', host, '--port', str(port), '--topics', topics,
                    '--max-rate-hz', str(rate_hz), '--backlog', str(backlog),
                    '--stats', str(self.run_dir / STATS)]
        self.proc: subprocess.Popen | None = None
        self.where = ''
        self.remote = False
        self._full_cmd = list(self.cmd)

    def place(self, host, env: dict, base_env: dict) -> None:
        """In a run over hosts: start it on ``host`` (runner.hosts.Host, the universe's: local,
        a network namespace or ssh) with that host's environment ``env`` (its DDS profile), as
        the supervisor starts that host's processes."""
        self.env = dict(env)
        self._full_cmd = host.command(self.cmd, self.env, base_env)
        self.where = f' on host {host.name} ({host.address})'
        self.remote = host.launcher == 'ssh'

    def start(self) -> None:
        log = self.run_dir / 'logs' / 'foxglove.log'
        log.parent.mkdir(parents=True, exist_ok=True)
        with open(log, 'wb') as fh:
            self.proc = subprocess.Popen(self._full_cmd, stdout=fh, stderr=subprocess.STDOUT,
                                         env=self.env, stdin=subprocess.DEVNULL,
                                         start_new_session=True)
        print(f'{self.label}: live view: Foxglove WebSocket server on ws://{self.host}:{self.port}'
              f'{self.where} (Foxglove: Open connection; layouts in docs/foxglove/)',
              file=sys.stderr, flush=True)

    def stop(self) -> dict:
        """Stop the bridge; its report (the stats it wrote, or what went wrong)."""
        p = self.proc
        if p is None:
            return {'error': 'not started'}
        from gw_dynamics.framework.process import interrupt_and_wait
        # the bridge stops its relay (~3 s for a viewer that does not read, at most ~25 s)
        interrupt_and_wait(p, 40)
        stats = self.run_dir / STATS
        if self.remote:
            # over ssh the local client ends at once (255) and the bridge there stops on the
            # hang-up, then writes its counts (a shared file system, as the launcher needs)
            import time
            t0 = time.monotonic()
            while not stats.is_file() and time.monotonic() - t0 < 40.0:
                time.sleep(0.2)
        try:
            out = json.loads(stats.read_text())
        except (OSError, ValueError):
            out = {'url': f'ws://{self.host}:{self.port}'}
        ok = (0, -signal.SIGINT) + ((255,) if self.remote and 'streams' in out else ())
        if p.returncode not in ok:
            out['error'] = (f'ended with code {p.returncode} (log: '
                            f'{self.run_dir / "logs" / "foxglove.log"})')
        out['log'] = 'logs/foxglove.log'
        return out
