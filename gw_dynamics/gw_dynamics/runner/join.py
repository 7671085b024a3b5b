"""Hosts that start their part of a run themselves: the agent (``scripts/host.sh --join``)
and the coordinator's side of it (:class:`JoinServer`, used by the supervisor). No rclpy.

A host whose launcher in the host plan is ``join`` is not started by the coordinator: its
operator (or its boot) runs ``scripts/host.sh --join ADDRESS:PORT --host NAME --key-file F``
there, with its own checkout of the same code. The agent connects to the coordinator (and
keeps trying until ``--timeout``, so either may be started first); the coordinator's start
gate waits for every joining host. Nothing is shared but the network::

    coordinator: {address: 10.0.0.1, port: 7447, key_file: /etc/gw/join.key}
    hosts:
      sc_b: {address: 10.0.0.3, runs: [b], launcher: join}

- **Authentication**: ``multiprocessing.connection`` over TCP, whose HMAC challenge runs
  both ways with the key file's secret: only a holder of the key can join, or command an
  agent. Messages are pickles, read only after that handshake.
- **Same code**: the agent says its code identity (a hash of the packages' Python sources,
  message definitions and config files); another identity is refused, named.
- **Files**: before the host's first process starts, the coordinator sends the run's inputs
  (``RUN/.run``: launch specs, params files, the host's Fast DDS profile; and any params file
  a command names outside the run directory and the repository). The agent writes them into
  its own work directory, with the coordinator's run directory and repository paths mapped
  to its own, in the files and in the commands.
- **Processes**: started, signalled and reaped by the agent; their exit status, CPU time and
  peak memory come back when they end, their logs line by line.
- **While it runs**: every ``SYNC_S`` the agent sends what changed in its ``.run/progress``
  and ``.run/faults`` (the supervisor's start-up lines, watchdog and diagnosis read them);
  an agent not heard for ``lost_after_s`` is lost (its host is named, its processes count as
  cut off).
- **At the end**: the coordinator collects every file the host's processes wrote (shards,
  checkpoints, ROS logs) into the run directory, before the bag is merged, in chunks, as
  they are (only the synced progress and fault reports have the paths mapped back).
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from multiprocessing.connection import (AuthenticationError, Connection, answer_challenge,
                                        deliver_challenge)
from pathlib import Path

from gw_dynamics.framework.process import reap
from gw_dynamics.runner.hosts import cpu_cannot

PROTOCOL = 1
SYNC_S = 0.25
CHUNK = 4 << 20                     # bytes of a collected file per message
SYNCED = ('.run/progress', '.run/faults')      # sent while the run goes
NOT_INPUTS = ('progress', 'faults', 'checkpoints', 'restarts', 'launcher.lock', 'processes.json')
MIN_KEY = 16
HEARTBEAT_S = 1.0                   # the coordinator's word to every agent while nothing else goes
SEND_TIMEOUT_S = 20.0               # a send that cannot go out (the peer's network is down)
HANDSHAKE_S = 10.0                  # connect + the key's challenge, both ways


class JoinError(RuntimeError):
    interrupted = False              # the wait for the hosts was interrupted (SIGINT)


# ------------------------------------------------------------------------------ shared
def code_identity() -> str:
    """What the coordinator and an agent must share: the packages of the checkout (their
    Python sources, message definitions and config files; not their tests)."""
    h = hashlib.sha256()
    root = repo_root()
    for pkg in sorted(root.glob('gw_*')):
        for f in sorted(pkg.rglob('*')):
            rel = f.relative_to(root)
            if f.suffix in ('.py', '.msg', '.yaml') and f.is_file() and \
                    not {'test', 'build', 'install', '__pycache__'} & set(rel.parts):
                h.update(str(rel).encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


def repo_root() -> Path:
    """This checkout (GW_REPO, set by scripts/env.sh)."""
    return Path(os.environ.get('GW_REPO') or Path(__file__).resolve().parents[3])


def read_key(path: Path | str) -> bytes:
    """The shared secret of a key file (ConfigError if it is missing or too short)."""
    from gw_dynamics.framework.params import ConfigError
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f'the join key file {path}: {exc.strerror}') from None
    return check_key(data, f'the join key file {path}')


def check_key(data: bytes, where: str) -> bytes:
    """The secret of a key's bytes (``where``: whence, for the ConfigError if it is too short)."""
    from gw_dynamics.framework.params import ConfigError
    key = data.strip()
    if any(c in key for c in b' \t\r\n'):
        raise ConfigError(f'{where}: the secret must be one line without spaces (the key goes '
                          'to an agent started over ssh as one line), e.g. '
                          '`head -c 32 /dev/urandom | base64 -w0 > FILE`')
    if len(key) < MIN_KEY:
        raise ConfigError(f'{where}: at least {MIN_KEY} bytes of secret, '
                          f'got {len(key)} (e.g. `head -c 32 /dev/urandom | base64 > FILE`)')
    return key


def make_key(path: Path) -> None:
    """A new random key file (mode 600)."""
    import base64
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)     # FileExistsError
    with os.fdopen(fd, 'wb') as f:
        f.write(base64.b64encode(os.urandom(32)) + b'\n')


class PathMap:
    """Rewrites the coordinator's paths (run directory, repository, outside files) to the
    agent's, in strings and text files; :meth:`back` the other way."""

    def __init__(self, pairs: list[tuple[str, str]]):
        # longest first: a run directory inside the repository maps as the run directory
        self.pairs = sorted([(a.rstrip('/'), b.rstrip('/')) for a, b in pairs if a],
                            key=lambda p: -len(p[0]))

    def __call__(self, s: str) -> str:
        return self._sub(s, self.pairs)

    def back(self, s: str) -> str:
        return self._sub(s, sorted([(b, a) for a, b in self.pairs], key=lambda p: -len(p[0])))

    @staticmethod
    def _sub(s: str, pairs) -> str:
        out, i = [], 0
        while i < len(s):
            at_start = i == 0 or s[i - 1] in ' "\'=:,[\n\t'
            for a, b in pairs if at_start else ():
                if s.startswith(a, i) and (i + len(a) == len(s) or s[i + len(a)] in '/"\' \n\t:,]'):
                    out.append(b)
                    i += len(a)
                    break
            else:
                out.append(s[i])
                i += 1
        return ''.join(out)

    def data(self, rel: str, data: bytes, back: bool = False) -> bytes:
        """A file's bytes with the paths mapped: every string of a JSON document (escaped
        characters included), the text of a YAML, XML or text file; others as they are."""
        if not rel.endswith(('.json', '.yaml', '.yml', '.xml', '.txt')):
            return data
        try:
            text = data.decode()
        except UnicodeDecodeError:
            return data
        f = self.back if back else self
        if rel.endswith('.json'):
            try:
                doc = json.loads(text)
            except ValueError:
                pass                        # not (yet) whole: mapped as text below
            else:
                return json.dumps(_map_strings(doc, f), indent=1).encode()
        return f(text).encode()


def _timeval(seconds: float) -> bytes:
    return struct.pack('ll', int(seconds), int(seconds % 1 * 1e6))


def _limit(conn_or_sock, option: int, seconds: float) -> None:
    """A socket time limit (SO_SNDTIMEO / SO_RCVTIMEO) on a socket or a Connection's."""
    if isinstance(conn_or_sock, socket.socket):
        conn_or_sock.setsockopt(socket.SOL_SOCKET, option, _timeval(seconds))
        return
    s = socket.socket(fileno=os.dup(conn_or_sock.fileno()))
    try:
        s.setsockopt(socket.SOL_SOCKET, option, _timeval(seconds))
    finally:
        s.close()


def limit_send(conn, seconds: float) -> None:
    """A send that cannot go out within ``seconds`` (a full socket buffer: the peer's
    network is down) fails with an OSError instead of blocking for ever."""
    _limit(conn, socket.SO_SNDTIMEO, seconds)


def limit_recv(conn, seconds: float) -> None:
    """A read that gets nothing for ``seconds`` (0: no limit) fails with an OSError: a
    message that stops half way is a loss, not a hang."""
    _limit(conn, socket.SO_RCVTIMEO, seconds)


def handshake(sock: socket.socket, key: bytes, server: bool) -> Connection:
    """The key's HMAC challenge both ways on a connected socket (multiprocessing.connection's
    own), each read limited to HANDSHAKE_S: a peer that says nothing, or goes away, is an
    OSError/EOFError, a wrong key an AuthenticationError. The socket is the Connection's."""
    sock.settimeout(None)
    limit_recv(sock, HANDSHAKE_S)
    conn = Connection(sock.detach())
    try:
        if server:
            deliver_challenge(conn, key)
            answer_challenge(conn, key)
        else:
            answer_challenge(conn, key)
            deliver_challenge(conn, key)
    except BaseException:
        conn.close()
        raise
    return conn


def shut(conn_or_sock) -> None:
    """Shut a connection's socket down (wakes a thread blocked reading it) and close it."""
    if conn_or_sock is None:
        return
    try:
        fd = conn_or_sock.fileno()
        s = socket.socket(fileno=os.dup(fd))
        try:
            s.shutdown(socket.SHUT_RDWR)
        finally:
            s.close()
    except (OSError, ValueError):
        pass
    try:
        conn_or_sock.close()
    except OSError:
        pass


def _map_strings(obj, f):
    if isinstance(obj, str):
        return f(obj)
    if isinstance(obj, list):
        return [_map_strings(x, f) for x in obj]
    if isinstance(obj, dict):
        return {k: _map_strings(v, f) for k, v in obj.items()}
    return obj


def _safe_rel(rel: str) -> str:
    p = Path(rel)
    if p.is_absolute() or '..' in p.parts or not p.parts:
        raise JoinError(f'refused a file path outside the run directory: {rel!r}')
    return str(p)


def _inside(root: Path, rel: str) -> Path:
    """``root/rel``, refused if it is not inside ``root`` once links are followed."""
    path = Path(root) / _safe_rel(rel)
    if not path.parent.resolve().is_relative_to(Path(root).resolve()):
        raise JoinError(f'refused a file path that leads out of the run directory: {rel!r}')
    return path


def _write(root: Path, rel: str, data: bytes, append: bool = False) -> None:
    path = _inside(root, rel)
    path.parent.mkdir(parents=True, exist_ok=True)
    if append:
        with open(path, 'ab') as f:
            f.write(data)
        return
    tmp = path.with_name(f'.{path.name}.join-tmp')
    tmp.write_bytes(data)
    os.replace(tmp, path)


# ------------------------------------------------------------------------------ coordinator
class RemoteProcess:
    """The coordinator's handle on a process an agent started (what the supervisor needs
    of a Popen: pid, poll, send_signal; its end with CPU time and peak memory)."""

    def __init__(self, link: 'AgentLink', label: str, log: Path):
        self.link, self.label, self.log = link, label, log
        self.pid: int | None = None      # on its host
        self.returncode: int | None = None
        self.ended: dict | None = None   # {'exit_code', 'signal', 'cpu_s', 'maxrss_kb'}

    def poll(self) -> int | None:
        return self.returncode

    def send_signal(self, sig: int) -> None:
        self.link.send({'op': 'signal', 'id': self.label, 'sig': int(sig)})

    @property
    def lost(self) -> str | None:
        return self.link.lost if self.ended is None else None


class AgentLink:
    """One joined host: its connection, the reader that applies what it sends."""

    def __init__(self, server: 'JoinServer', host: str, conn: Connection, hello: dict):
        self.server, self.host, self.conn, self.hello = server, host, conn, hello
        self.procs: dict[str, RemoteProcess] = {}
        self.lost: str | None = None
        self.heard = time.monotonic()
        self.inputs_sent = False
        self.paths = PathMap([])                 # coordinator -> agent paths, once inputs went
        self.collected = threading.Event()
        self.collect_error: str | None = None
        self.files_collected = 0
        self.bytes_collected = 0
        self._send_lock = threading.Lock()
        self.closing = False                     # bye sent: its end of the connection is no loss
        self._open: dict[str, object] = {}
        limit_send(conn, SEND_TIMEOUT_S)
        limit_recv(conn, max(server.lost_after_s, 5.0))
        self._thread = threading.Thread(target=self._read, name=f'join-{host}', daemon=True)
        self._thread.start()

    def send(self, msg: dict) -> None:
        if self.lost:
            return
        try:
            with self._send_lock:
                self.conn.send(msg)
        except (OSError, EOFError, ValueError) as exc:
            self._lose(f'its agent\'s connection broke ({exc.__class__.__name__}: {exc})')

    def _lose(self, why: str) -> None:
        if self.lost is None and not self.closing:
            self.lost = why
        self.collected.set()

    def _read(self) -> None:
        run_dir = self.server.run_dir
        try:
            while True:
                msg = self.conn.recv()
                self.heard = time.monotonic()
                op = msg.get('op')
                if op == 'started':
                    self.procs[msg['id']].pid = msg['pid']
                elif op == 'sync':
                    for rel, data in msg.get('files', {}).items():
                        if not str(Path(_safe_rel(rel))).startswith(tuple(d + '/' for d in SYNCED)):
                            raise JoinError(f'a synced file outside {", ".join(SYNCED)}: {rel!r}')
                        _write(run_dir, rel, self.paths.data(rel, data, back=True))
                    for label, data in msg.get('logs', {}).items():
                        p = self.procs.get(label)
                        if p is not None:
                            with open(p.log, 'ab') as f:
                                f.write(data)
                    for label, end in msg.get('ended', {}).items():
                        p = self.procs[label]
                        p.ended = end
                        p.returncode = end['exit_code'] if end['signal'] is None else -end['signal']
                elif op == 'start_failed':
                    p = self.procs[msg['id']]
                    with open(p.log, 'ab') as f:
                        f.write(f'[join] could not start on host {self.host}: {msg["why"]}\n'.encode())
                    p.ended = {'exit_code': 127, 'signal': None, 'cpu_s': 0.0, 'maxrss_kb': 0}
                    p.returncode = 127
                elif op == 'file':
                    rel = _safe_rel(msg['path'])
                    f = self._open.get(rel)
                    if f is None:
                        path = _inside(run_dir, rel)
                        path.parent.mkdir(parents=True, exist_ok=True)
                        f = self._open[rel] = open(path.with_name(f'.{path.name}.join-tmp'), 'wb')
                    data = msg['data']
                    f.write(data)
                    self.bytes_collected += len(data)
                    if not msg['more']:
                        f.close()
                        del self._open[rel]
                        path = run_dir / rel
                        os.replace(path.with_name(f'.{path.name}.join-tmp'), path)
                        self.files_collected += 1
                elif op == 'collected':
                    self.collect_error = msg.get('error')
                    self.collected.set()
                elif op == 'heartbeat':
                    pass
        except (EOFError, OSError) as exc:
            self._lose(f'its agent\'s connection was closed ({exc.__class__.__name__})')
        except Exception as exc:              # noqa: BLE001 - a protocol error loses the host
            self._lose(f'its agent sent what the coordinator cannot take ({exc!r})')
        finally:
            for f in self._open.values():
                f.close()


class JoinServer:
    """Listens for the agents of the plan's joining hosts (``hosts``: their names)."""

    def __init__(self, address: str, port: int, key: bytes, run_dir: Path, repo: Path,
                 hosts: list[str], lost_after_s: float = 10.0):
        self.address, self.port = address, port
        self.run_dir, self.repo = Path(run_dir), Path(repo)
        self.expected = list(hosts)
        self.lost_after_s = lost_after_s
        self.links: dict[str, AgentLink] = {}
        self.refused: list[str] = []
        self.code = code_identity()
        self._extra: dict[str, str] = {}         # outside file -> its name under .run/join/
        self._argvs: dict[str, list[list[str]]] = {}   # host -> every command it will start
        self.key = key
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind((address, port))
            self.listener.listen(16)
        except OSError as exc:
            self.listener.close()
            raise JoinError(f'cannot listen for joining hosts on {address}:{port}: '
                            f'{exc.strerror}') from None
        self._closed = False
        self._thread = threading.Thread(target=self._accept, name='join-accept', daemon=True)
        self._thread.start()
        threading.Thread(target=self._heartbeat, name='join-heartbeat', daemon=True).start()

    def _heartbeat(self) -> None:
        while not self._closed:
            time.sleep(HEARTBEAT_S)
            for link in list(self.links.values()):
                if not link.closing:
                    link.send({'op': 'heartbeat'})

    def _accept(self) -> None:
        """Each connection's handshake in a thread of its own: a peer that stalls or goes
        away costs the others nothing."""
        while not self._closed:
            try:
                sock, peer = self.listener.accept()
            except OSError:
                if self._closed:
                    return
                time.sleep(0.05)
                continue
            if self._closed:
                sock.close()
                return
            threading.Thread(target=self._admit, args=(sock, peer), daemon=True,
                             name=f'join-admit-{peer[0]}').start()

    def _admit(self, sock: socket.socket, peer) -> None:
        try:
            conn = handshake(sock, self.key, server=True)
        except AuthenticationError:
            self.refused.append(f'{peer[0]} does not hold the join key: refused')
            return
        except BaseException as exc:           # noqa: BLE001 - one peer's trouble, not the run's
            self.refused.append(f'{peer[0]} broke off its handshake ({exc.__class__.__name__})')
            try:
                sock.close()
            except OSError:
                pass
            return
        try:
            if not conn.poll(HANDSHAKE_S):
                raise TimeoutError('no hello')
            hello = conn.recv()
            host = hello.get('host')
            why = None
            if hello.get('op') != 'hello' or hello.get('protocol') != PROTOCOL:
                why = f'speaks another protocol ({hello.get("protocol")!r}, not {PROTOCOL})'
            elif host not in self.expected:
                why = (f'is not a joining host of this run\'s plan (those are '
                       f'{", ".join(self.expected)})')
            elif host in self.links:
                why = 'has joined already (a second agent for it?)'
            elif hello.get('code') != self.code:
                why = (f'runs other code ({hello.get("code")}) than the coordinator '
                       f'({self.code}): check out the same commit there')
            elif self._closed:
                why = 'came after the run had ended'
            if why:
                self.refused.append(f'host {host}: {why}')
                conn.send({'op': 'refused', 'why': f'host {host} {why}'})
                shut(conn)
                return
            conn.send({'op': 'welcome', 'run_dir': str(self.run_dir), 'repo': str(self.repo),
                       'lost_after_s': max(3 * self.lost_after_s, 30.0)})
            self.links[host] = AgentLink(self, host, conn, hello)
        except BaseException as exc:           # noqa: BLE001
            self.refused.append(f'{peer[0]}: its hello failed ({exc.__class__.__name__}: {exc})')
            shut(conn)

    def missing(self) -> list[str]:
        return [h for h in self.expected if h not in self.links]

    def wait(self, timeout_s: float, on_wait=None, check=None, hint=None) -> None:
        """Until every joining host joined (JoinError naming the others after timeout_s;
        ``check(missing)``, asked as it waits: why one of them never will, or None;
        ``hint(missing)``: what the timeout's error says to do, instead of starting the agent)."""
        t_end = time.monotonic() + timeout_s
        last = 0.0
        while self.missing():
            now = time.monotonic()
            why = check(self.missing()) if check else None
            if why:
                raise JoinError(why + (f'; refused: {"; ".join(self.refused)}' if self.refused else ''))
            if now > t_end:
                how = (f'scripts/host.sh --join {self.address}:{self.port} --host NAME '
                       '--key-file FILE')
                raise JoinError(
                    f'host {", ".join(self.missing())} did not join within {timeout_s:g} s '
                    f'({hint(self.missing()) if hint else f"start `{how}` there"})' +
                    (f'; refused: {"; ".join(self.refused)}' if self.refused else ''))
            if on_wait and now - last > 2.0:
                on_wait(self.missing())
                last = now
            time.sleep(0.05)

    def _inputs(self) -> dict[str, bytes]:
        """RUN/.run's input files and the outside params files, as the agent gets them."""
        files = {}
        run = self.run_dir / '.run'
        for p in sorted(run.rglob('*')):
            rel = p.relative_to(self.run_dir)
            if not p.is_file() or rel.parts[1] in NOT_INPUTS:
                continue
            files[str(rel)] = p.read_bytes()
        for outside, name in self._extra.items():
            files[f'.run/join/{name}'] = Path(outside).read_bytes()
        return files

    def _outside_files(self, argv: list[str]) -> None:
        """Params files a command names outside the run directory and the repository (its
        ``--params-file`` arguments, and those of the launch spec it is given with
        ``--spec``): they travel with the inputs (``.run/join/N_NAME``)."""
        args = list(argv)
        for flag, value in zip(argv, argv[1:]):
            if flag == '--spec':
                try:
                    spec = json.loads(Path(value).read_text())
                except (OSError, ValueError) as exc:
                    raise JoinError(f'cannot read the launch spec {value}: {exc}') from None
                for node in spec if isinstance(spec, list) else []:
                    args += [str(a) for a in node.get('ros_args', [])]
        for flag, value in zip(args, args[1:]):
            if flag != '--params-file' or value in self._extra:
                continue
            p = Path(value)
            if p.is_relative_to(self.run_dir) or p.is_relative_to(self.repo):
                continue
            if not p.is_file():
                raise JoinError(f'a params file of the run is not there: {value}')
            self._extra[value] = f'{len(self._extra)}_{p.name}'

    def mapping_for(self, link: AgentLink) -> list[tuple[str, str]]:
        agent = link.hello
        pairs = [(str(self.run_dir), agent['workdir']), (str(self.repo), agent['repo'])]
        pairs += [(o, f'{agent["workdir"]}/.run/join/{n}') for o, n in self._extra.items()]
        return pairs

    def start(self, host: str, label: str, argv: list[str], env: dict[str, str],
              log: Path, unset: list[str] = ()) -> RemoteProcess:
        """Starts ``argv`` on the host with its own environment plus ``env`` and without the
        variables ``unset`` (the coordinator's numeric settings it does not have)."""
        link = self.links[host]
        proc = link.procs[label] = RemoteProcess(link, label, log)
        if not link.inputs_sent:
            for c in self._argvs.get(host, [argv]):
                self._outside_files(c)
            pairs = self.mapping_for(link)
            link.paths = PathMap(pairs)
            link.send({'op': 'inputs', 'files': self._inputs(), 'paths': pairs})
            link.inputs_sent = True
        link.send({'op': 'start', 'id': label, 'argv': argv, 'env': env, 'unset': list(unset),
                   'log': str(log.relative_to(self.run_dir)) if log.is_relative_to(self.run_dir)
                   else f'logs/{log.name}'})
        return proc

    def announce(self, host: str, argvs: list[list[str]]) -> None:
        """Every command the host will start (its outside files are gathered at once)."""
        self._argvs[host] = [list(a) for a in argvs]

    def check(self) -> None:
        """Marks a host lost whose agent was not heard for lost_after_s."""
        now = time.monotonic()
        for link in self.links.values():
            if link.lost is None and now - link.heard > self.lost_after_s:
                link._lose(f'its agent was not heard for {now - link.heard:.0f} s')

    def lost(self, host: str) -> str | None:
        link = self.links.get(host)
        if link is None:
            return 'its agent never joined' if host in self.expected else None
        self.check()
        return link.lost

    def collect(self, timeout_s: float = 300.0) -> list[str]:
        """Every file each joined host's processes wrote, into the run directory; returns
        what could not be collected (one line a host)."""
        problems = []
        for link in self.links.values():
            link.collected.clear()
            link.send({'op': 'collect'})
        t_end = time.monotonic() + timeout_s
        for host, link in self.links.items():
            while not link.collected.wait(0.5):
                self.check()
                if link.lost or time.monotonic() > t_end:
                    break
            if link.lost:
                problems.append(f'host {host}: its files could not be collected ({link.lost})')
            elif not link.collected.is_set():
                problems.append(f'host {host}: its files were not all collected within {timeout_s:g} s')
            elif link.collect_error:
                problems.append(f'host {host}: {link.collect_error}')
        return problems

    def describe(self) -> dict:
        return {h: {'agent_pid': l.hello.get('pid'), 'workdir': l.hello.get('workdir'),
                    'repo': l.hello.get('repo'), 'lost': l.lost,
                    'files_collected': l.files_collected, 'bytes_collected': l.bytes_collected}
                for h, l in self.links.items()}

    def close(self) -> None:
        """Says bye to every agent and stops listening (a later agent finds no one)."""
        self._closed = True
        shut(self.listener)
        for link in list(self.links.values()):
            was_lost = link.lost is not None
            link.closing = True          # its end of the connection after this is no loss
            if not was_lost:
                link.send({'op': 'bye'})
        for link in list(self.links.values()):
            if link.lost is None:
                link._thread.join(5)     # the agent closes on bye
            shut(link.conn)


class AgentsOverSsh:
    """The agents of the joining hosts that the coordinator starts itself, over ssh
    (``launcher: {ssh: DEST, join: true}``): each ``ssh DEST 'cd REPO && exec scripts/host.sh
    --join ... --key-file -'``, its output in ``logs/agent_HOST.log``. The key goes on the
    agent's standard input, which stays open: its end (this process gone) stops the agent."""

    def __init__(self, hosts: list, coordinator, key: bytes, logs: Path, repo: Path):
        self.hosts = {h.name: h for h in hosts}
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        try:
            for h in hosts:
                self._start(h, coordinator, key, Path(logs), repo)
        except BaseException:            # a Ctrl-C among the starts: end those started
            self.end(grace_s=0.0)
            raise

    def _start(self, h, coordinator, key: bytes, logs: Path, repo: Path) -> None:
        log = self.logs[h.name] = logs / f'agent_{h.name}.log'
        try:
            with open(log, 'wb') as fh:
                p = subprocess.Popen(h.agent_command(coordinator, str(repo)),
                                     stdin=subprocess.PIPE, stdout=fh,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        except OSError as exc:           # no ssh client, or no room for its log
            raise JoinError(f'host {h.name}: cannot start its agent over ssh: '
                            f'{exc.strerror}') from None
        self.procs[h.name] = p
        try:
            p.stdin.write(key + b'\n')
            p.stdin.flush()
        except OSError:
            pass                         # it ended at once: ended_before_joining says so

    def __bool__(self) -> bool:
        return bool(self.procs)

    def hint(self, missing: list[str]) -> str:
        """For a join timeout: where the agents started over ssh say what they did."""
        by_ssh = [m for m in missing if m in self.procs]
        if not by_ssh:
            return 'start `scripts/host.sh --join ...` there'
        tails = []
        for m in by_ssh:
            try:
                t = self.logs[m].read_text(errors='replace').strip()[-300:]
            except OSError:
                t = ''
            tails.append(f'{m}: {t or "(no output yet)"}')
        return (f'started over ssh: {", ".join(by_ssh)}; a checkout that is not set up yet runs '
                f'scripts/bootstrap.sh first (set it up there, or raise coordinator.timeout_s); '
                f'their output (RUN/logs/agent_HOST.log) ends: {" | ".join(tails)}')

    def ended_before_joining(self, missing: list[str]) -> str | None:
        """Why one of the ``missing`` hosts never will join: its ssh ended (None: none did)."""
        for name in missing:
            p = self.procs.get(name)
            if p is not None and p.poll() is not None:
                try:
                    tail = self.logs[name].read_text(errors='replace').strip()[-800:]
                except OSError:
                    tail = ''
                return (f'host {name}: its agent, started by ssh {self.hosts[name].target}, '
                        f'ended with exit {p.returncode} before it joined: {tail or "(no output)"}')
        return None

    def end(self, lost=lambda name: None, grace_s: float = 15.0) -> dict[str, int]:
        """After the bye (or a start that failed): each agent ends by itself; one that does
        not gets the end of its input (it stops its processes), then its ssh a SIGTERM, then
        a SIGKILL; a ``lost(name)`` host's ssh is ended at once. Exit statuses by host.
        A Ctrl-C meanwhile does not cut it short (it is ignored here, in the main thread)."""
        import threading as _t
        shield = _t.current_thread() is _t.main_thread()
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if shield else None
        try:
            return self._end(lost, grace_s)
        finally:
            if shield:
                signal.signal(signal.SIGINT, old)

    def _end(self, lost, grace_s: float) -> dict[str, int]:
        for name, p in self.procs.items():
            if p.poll() is None and lost(name):
                p.terminate()            # a lost host: its session cannot end by itself
        steps = ((lambda p: None, grace_s), (lambda p: p.stdin.close(), grace_s),
                 (lambda p: p.terminate(), 5.0), (lambda p: p.kill(), 5.0))
        for act, wait_s in steps:
            alive = [p for p in self.procs.values() if p.poll() is None]
            if not alive:
                break
            for p in alive:
                try:
                    act(p)
                except OSError:
                    pass
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)
        for p in self.procs.values():
            try:
                p.stdin.close()
            except OSError:
                pass
        return {n: p.wait() for n, p in self.procs.items()}


# ------------------------------------------------------------------------------ agent
class Agent:
    """``scripts/host.sh --join``: one host's part of one run."""

    def __init__(self, address: str, port: int, key: bytes, host: str, workdir: Path,
                 repo: Path, timeout_s: float = 600.0, quiet: bool = False, log=sys.stderr):
        self.address, self.port, self.key, self.host = address, port, key, host
        self.workdir, self.repo = Path(workdir), Path(repo)
        self.timeout_s, self.quiet, self.log = timeout_s, quiet, log
        self.conn: Connection | None = None
        self.lost_after_s = 30.0
        self.paths = PathMap([])
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, tuple[Path, int]] = {}     # label -> (log, bytes sent)
        self.sent: dict[str, tuple[int, int]] = {}      # rel -> (mtime_ns, size) sent
        self.inputs: set[str] = set()
        self.ended: dict[str, dict] = {}
        self.collected_ok = False                       # its files went back whole
        self.stopping = False                           # its processes are being stopped

    def say(self, text: str) -> None:
        if not self.quiet:
            print(f'host.sh [{self.host}]: {text}', file=self.log, flush=True)

    def connect(self) -> dict:
        t_end = time.monotonic() + self.timeout_s
        why = ''
        while True:
            try:
                left = max(0.5, min(HANDSHAKE_S, t_end - time.monotonic()))
                sock = socket.create_connection((self.address, self.port), timeout=left)
                self.conn = handshake(sock, self.key, server=False)
                break
            except AuthenticationError:
                raise JoinError(f'the coordinator {self.address}:{self.port} refused the key '
                                '(not the plan\'s key file)') from None
            except (OSError, EOFError) as exc:    # not there yet, or it broke off
                why = getattr(exc, 'strerror', None) or str(exc) or exc.__class__.__name__
            if time.monotonic() > t_end:
                raise JoinError(f'no coordinator answered on {self.address}:{self.port} within '
                                f'{self.timeout_s:g} s ({why})')
            time.sleep(0.5)
        self.conn.send({'op': 'hello', 'protocol': PROTOCOL, 'host': self.host,
                        'code': code_identity(), 'pid': os.getpid(),
                        'workdir': str(self.workdir), 'repo': str(self.repo)})
        if not self.conn.poll(60):
            raise JoinError('the coordinator did not answer the hello within 60 s')
        msg = self.conn.recv()
        if msg.get('op') == 'refused':
            raise JoinError(f'the coordinator refused: {msg["why"]}')
        self.lost_after_s = float(msg.get('lost_after_s', 30.0))
        limit_send(self.conn, SEND_TIMEOUT_S)
        limit_recv(self.conn, self.lost_after_s)
        self.say(f'joined the run of {self.address}:{self.port} (its run directory '
                 f'{msg["run_dir"]}; here {self.workdir})')
        return msg

    def run(self) -> int:
        """Serve the coordinator until it says bye; 0 if every process ended with 0."""
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.connect()
        last_sync = 0.0
        heard = time.monotonic()
        try:
            while True:
                if time.monotonic() - heard > self.lost_after_s:
                    raise TimeoutError(f'the coordinator was not heard for {self.lost_after_s:g} s')
                if self.conn.poll(SYNC_S / 2):
                    msg = self.conn.recv()
                    heard = time.monotonic()
                    op = msg.get('op')
                    if op == 'inputs':
                        self.paths = PathMap([tuple(p) for p in msg['paths']])
                        for rel, data in msg['files'].items():
                            _write(self.workdir, rel, self.paths.data(rel, data))
                            self.inputs.add(str(Path(_safe_rel(rel))))
                    elif op == 'start':
                        self._start(msg)
                    elif op == 'signal':
                        p = self.procs.get(msg['id'])
                        if p is not None and p.returncode is None:
                            try:
                                os.kill(p.pid, msg['sig'])
                            except ProcessLookupError:
                                pass
                    elif op == 'collect':
                        self._sync()
                        self._collect()
                    elif op == 'bye':
                        self.say('the coordinator ended the run')
                        break
                now = time.monotonic()
                if now - last_sync >= SYNC_S:
                    self._sync()
                    last_sync = now
        except (EOFError, OSError) as exc:
            self.say(f'lost the coordinator ({exc.__class__.__name__}: {exc}): stopping this '
                     'host\'s processes')
            return 1
        finally:
            # whatever ends the agent (bye, a lost coordinator, SIGTERM/SIGHUP/SIGINT as
            # KeyboardInterrupt, a bad message) ends its processes first
            self._stop_all()
            shut(self.conn)
        bad = [k for k, e in self.ended.items() if e['signal'] is not None or e['exit_code'] != 0]
        return 1 if bad else 0

    def _start(self, msg: dict) -> None:
        label = msg['id']
        argv = [self.paths(a) for a in msg['argv']]
        env = dict(os.environ)
        for k in ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY'):    # discovery is the profile's
            env.pop(k, None)
        env.update({k: self.paths(v) for k, v in msg['env'].items()})
        for k in msg.get('unset', ()):           # the coordinator has none of these: neither here
            env.pop(k, None)
        why = cpu_cannot(env.get('OPENBLAS_CORETYPE'))
        if why:
            self.conn.send({'op': 'start_failed', 'id': label, 'why': why})
            return
        log = self.workdir / _safe_rel(msg['log'])
        log.parent.mkdir(parents=True, exist_ok=True)
        try:
            with open(log, 'ab') as fh:
                start = fh.tell()
                self.procs[label] = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT,
                                                     stdin=subprocess.DEVNULL, env=env,
                                                     start_new_session=True, cwd=self.workdir)
        except OSError as exc:
            self.conn.send({'op': 'start_failed', 'id': label, 'why': str(exc)})
            return
        self.logs[label] = (log, start)
        self.conn.send({'op': 'started', 'id': label, 'pid': self.procs[label].pid})
        self.say(f'started {label} (pid {self.procs[label].pid})')

    def _reap(self) -> dict[str, dict]:
        ended = {}
        for label, p in self.procs.items():
            if label in self.ended:
                continue
            end = reap(p)
            if end is not None:
                self.ended[label] = ended[label] = end
        return ended

    def _changed(self, dirs) -> dict[str, bytes]:
        out = {}
        for d in dirs:
            root = self.workdir / d
            for p in sorted(root.rglob('*')) if root.is_dir() else []:
                if not p.is_file() or p.name.startswith('.'):
                    continue
                rel = str(p.relative_to(self.workdir))
                try:
                    st = p.stat()
                    stamp = (st.st_ino, st.st_mtime_ns, st.st_size)   # a replace: a new inode
                    if self.sent.get(rel) == stamp:
                        continue
                    out[rel] = p.read_bytes()
                    self.sent[rel] = stamp
                except OSError:
                    continue
        return out

    def _sync(self) -> None:
        logs = {}
        for label, (log, sent) in self.logs.items():
            try:
                size = log.stat().st_size
                if size > sent:
                    with open(log, 'rb') as f:
                        f.seek(sent)
                        logs[label] = f.read(min(size - sent, CHUNK))
                    self.logs[label] = (log, sent + len(logs[label]))
            except OSError:
                continue
        ended = self._reap()
        if ended:                      # the last words of an ended process go with its end
            for label in ended:
                log, sent = self.logs.get(label, (None, 0))
                if log is not None and log.exists() and log.stat().st_size > sent:
                    with open(log, 'rb') as f:
                        f.seek(sent)
                        logs[label] = logs.get(label, b'') + f.read()
                    self.logs[label] = (log, log.stat().st_size)
        self.conn.send({'op': 'sync', 'files': self._changed(SYNCED), 'logs': logs,
                        'ended': ended})

    def _collect(self) -> None:
        """Every file under the work directory that is not an input nor a process log."""
        logs = {str(log.relative_to(self.workdir)) for log, _ in self.logs.values()
                if log.is_relative_to(self.workdir)}
        error = None
        n = 0
        for p in sorted(self.workdir.rglob('*')):
            rel = str(p.relative_to(self.workdir))
            if not p.is_file() or rel in self.inputs or rel in logs or p.name.endswith('.join-tmp') \
                    or rel.startswith(('.run/join/', *(d + '/' for d in SYNCED))):
                continue
            try:
                with open(p, 'rb') as f:
                    while True:
                        data = f.read(CHUNK)
                        more = len(data) == CHUNK
                        if more:
                            # a file that ends exactly on a chunk: peek for the rest
                            nxt = f.read(1)
                            f.seek(-len(nxt), os.SEEK_CUR)
                            more = bool(nxt)
                        self.conn.send({'op': 'file', 'path': rel, 'data': data, 'more': more})
                        if not more:
                            break
                n += 1
            except OSError as exc:
                error = f'could not read {rel}: {exc.strerror}'
        self.conn.send({'op': 'collected', 'files': n, 'error': error})
        self.collected_ok = error is None
        self.say(f'sent {n} files back')

    def _stop_all(self) -> None:
        self.stopping = True            # (host_cli's signal handlers let it finish)
        for sig, grace in ((signal.SIGINT, 10.0), (signal.SIGKILL, 5.0)):
            alive = [p for k, p in self.procs.items() if k not in self.ended]
            if not alive:
                return
            for p in alive:
                try:
                    os.kill(p.pid, sig)
                except ProcessLookupError:
                    pass
            t_end = time.monotonic() + grace
            while time.monotonic() < t_end and any(k not in self.ended for k in self.procs):
                self._reap()
                time.sleep(0.05)

