"""``scripts/netns_run.sh``: a run split over four "hosts" on one machine, each a Linux
network namespace: the universe (link delay, recorder) and spacecraft A, B and C.

It creates one namespace per host, a bridge in the root namespace without an address and a
veth pair per host (its end inside the namespace named ``eth0``, with an address of a
private test range, 10.231.X.0/24, that exists inside the namespaces only), writes the host
plan and starts ``scripts/run.sh --hosts PLAN`` with every process inside its host's
namespace. With ``--latency-ms N`` the hosts are joined instead by a user-space wire
(:mod:`gw_dynamics.runner.netwire`: a TUN device ``eth0`` per namespace, every packet held
N ms one way), since the kernel's ``tc netem`` is not in every kernel; ``--latency-ms 0``
is the same wire without delay, the run to compare with. Traffic stays inside these
namespaces (the processes' Fast DDS profiles bind their host's address only, no shared
memory). Everything it created is removed on exit, also on failure, Ctrl-C or SIGTERM.
``--cut-host NAME --cut-at-s T`` takes that host's link down once the run reaches T
simulated seconds (a host that goes away).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gw_dynamics.framework import cli

HOSTS = ('universe', 'a', 'b', 'c')


def parse(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    """(its own options, the rest for scripts/run.sh)."""
    ap = _parser()
    if any(a in ('-h', '--help') for a in argv):
        ap.print_help()
        raise SystemExit(cli.EXIT_OK)
    own = argparse.ArgumentParser(add_help=False, prog=ap.prog)
    for act in ap._actions:
        if act.option_strings and act.dest != 'help':
            if act.nargs == 0:
                own.add_argument(*act.option_strings, action='store_true', dest=act.dest)
            elif isinstance(act, argparse._AppendAction):
                own.add_argument(*act.option_strings, action='append', dest=act.dest,
                                 choices=act.choices)
            else:
                own.add_argument(*act.option_strings, type=act.type, dest=act.dest,
                                 default=act.default, choices=act.choices)
    args, rest = own.parse_known_args(argv)
    # the run's own options checked first: an unknown or bad one is named (exit 2) before
    # anything is made
    from gw_dynamics.runner import run_cli
    run_cli.parse(['--out', str(args.out or 'x'), *rest])
    if args.out is None:
        own.error('the following arguments are required: --out')
    ways = [set(args.ssh or []), set(args.join or []), set(args.ssh_join or [])]
    both = sorted({h for i, w in enumerate(ways) for h in w if any(h in o for o in ways[i + 1:])})
    if both:
        own.error(f'host {", ".join(both)}: one of --ssh, --join, --ssh-join')
    if (args.cut_host is None) != (args.cut_at_s is None):
        own.error('--cut-host and --cut-at-s go together')
    if args.latency_ms is not None and not 0 <= args.latency_ms <= 1000:
        own.error('--latency-ms must be between 0 and 1000')
    return args, rest


def _parser() -> argparse.ArgumentParser:
    ap = cli.parser('netns_run', 'Run a scenario split over four hosts, each a network '
                    'namespace of this machine (universe: link delay + recorder; spacecraft A, '
                    'B, C), talking ROS 2 / DDS over a bridge; needs root. Every other option is '
                    'scripts/run.sh\'s (--scenario, --duration, --seed, --out, -p, ...).',
                    'Output: the run directory of scripts/run.sh (its bag merges every host\'s '
                    'shards; summary.json "hosts" and the bag\'s metadata record the plan and '
                    'the Fast DDS profiles), plus DIR.netns.json: the namespaces, links and '
                    'addresses it used (removed with them at the end).')
    ap.add_argument('--latency-ms', type=float, default=None, metavar='N',
                    help='join the hosts by a user-space wire that holds every packet N ms one '
                    'way (0: the same wire without delay); default: a bridge, no added latency')
    ap.add_argument('--ssh', action='append', choices=HOSTS, metavar='HOST', default=None,
                    help='start this host\'s processes by ssh, as a real remote host\'s: an '
                    'OpenSSH server is started in its namespace for the run (one-run keys); '
                    'repeatable (universe, a, b or c)')
    ap.add_argument('--join', action='append', choices=HOSTS, metavar='HOST', default=None,
                    help='this host starts its part itself: its agent (scripts/host.sh --join) '
                    'runs in its namespace, where the run directory is hidden (a private tmpfs '
                    'over it), and sends its files back over the network; repeatable')
    ap.add_argument('--ssh-join', action='append', choices=HOSTS, metavar='HOST', default=None,
                    help='the coordinator starts this host\'s agent over ssh (launcher {ssh: '
                    'DEST, join: true}), through an OpenSSH server in its namespace, where the '
                    'run directory is hidden as with --join: ssh without a shared file system; '
                    'repeatable')
    ap.add_argument('--cut-host', choices=HOSTS, metavar='HOST',
                    help='take this host\'s link down during the run (universe, a, b or c)')
    ap.add_argument('--cut-at-s', type=float, default=None, metavar='T',
                    help='... once the run reaches T simulated seconds (with --cut-host)')
    ap.add_argument('--out', type=Path, metavar='DIR', required=True,
                    help='the run\'s output directory (as scripts/run.sh --out)')
    ap.add_argument('--spacecraft', default=None,
                    help='subset of spacecraft (default: the scenario\'s); a host each')
    return ap


def _sh(*cmd: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(list(cmd), capture_output=True, text=True)
    if check and r.returncode != 0:
        raise RuntimeError(f'{" ".join(cmd)}: {r.stderr.strip() or r.stdout.strip()}')
    return r


class Network:
    """The namespaces, bridge and links of one run, removed by :meth:`teardown`."""

    def __init__(self, spacecraft: list[str], tag: str | None = None):
        self.tag = tag or f'gw{os.getpid() % 100000}'
        self.subnet = 1 + os.getpid() % 250           # 10.231.<subnet>.0/24
        self.hosts = ['universe', *spacecraft]
        self.ns = {h: f'{self.tag}_{h[0] if h != "universe" else "u"}' for h in self.hosts}
        self.veth = {h: f'{self.tag}{h[0] if h != "universe" else "u"}' for h in self.hosts}
        self.addr = {h: f'10.231.{self.subnet}.{i + 1}' for i, h in enumerate(self.hosts)}
        self.bridge = f'{self.tag}br'
        self.made: list[tuple[str, str]] = []
        self.wire = None                              # netwire.Wire when joined by one
        self.tun_fds: list[int] = []
        self.wire_stats: dict | None = None
        self.root_addr = f'10.231.{self.subnet}.254'  # the coordinator's, with ssh hosts only
        self.reach_from_root = False
        self.ssh: dict = {}                           # host -> netns_ssh.SshHost
        self.ssh_join: set[str] = set()               # of those, the hosts whose agent ssh starts
        self.join: dict = {}                          # host -> its agent's Popen
        self.join_port: int | None = None
        self.agent_exits: dict[str, int] = {}
        self.join_key: Path | None = None
        self.hidden_run_dir: Path | None = None

    def describe(self) -> dict:
        return {'tag': self.tag, 'link': 'bridge' if self.wire is None else 'wire',
                'bridge': self.bridge if self.wire is None else None,
                'latency_ms': None if self.wire is None else self.wire.latency_s * 1e3,
                'hosts': {h: {'namespace': self.ns[h], 'address': self.addr[h],
                              'link_in_namespace': 'eth0',
                              'link_in_root': self.veth[h] if self.wire is None else None,
                              'launcher': 'ssh+join' if h in self.ssh_join else 'ssh'
                              if h in self.ssh else 'join' if h in self.join else 'netns'}
                          for h in self.hosts},
                'coordinator_address': self.root_addr if self.reach_from_root else None}

    def create(self, latency_ms: float | None = None, reach_from_root: bool = False) -> None:
        """The namespaces and their links: a bridge and veth pairs, or with ``latency_ms``
        (0 included) a TUN device per namespace on a :class:`netwire.Wire`. With
        ``reach_from_root`` the root namespace (where the coordinator's ssh runs) gets an
        address on that network too (on the bridge, or a TUN device of its own on the wire)."""
        self.reach_from_root = reach_from_root
        if latency_ms is None:
            _sh('ip', 'link', 'add', self.bridge, 'type', 'bridge')
            self.made.append(('link', self.bridge))
            _sh('ip', 'link', 'set', self.bridge, 'up')
            if reach_from_root:
                _sh('ip', 'addr', 'add', f'{self.root_addr}/24', 'dev', self.bridge)
        else:
            from gw_dynamics.runner.netwire import Wire, open_tun
            self.wire = Wire(latency_ms * 1e-3)
            if reach_from_root:
                name = f'{self.tag}o'
                try:
                    fd = open_tun(name)
                except OSError as exc:
                    raise RuntimeError(f'cannot make the TUN device {name}: {exc.strerror}') from exc
                self.tun_fds.append(fd)
                try:
                    Path(f'/proc/sys/net/ipv6/conf/{name}/disable_ipv6').write_text('1')
                except OSError:
                    pass
                _sh('ip', 'addr', 'add', f'{self.root_addr}/24', 'dev', name)
                _sh('ip', 'link', 'set', name, 'up')
                self.wire.attach('coordinator', self.root_addr, fd)
        for h in self.hosts:
            ns, v = self.ns[h], self.veth[h]
            _sh('ip', 'netns', 'add', ns)
            self.made.append(('netns', ns))
            if self.wire is None:
                _sh('ip', 'link', 'add', v, 'type', 'veth', 'peer', 'name', f'{v}p')
                self.made.append(('link', v))
                _sh('ip', 'link', 'set', f'{v}p', 'netns', ns)
                _sh('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', f'{v}p', 'name', 'eth0')
            else:
                from gw_dynamics.runner.netwire import open_tun
                try:
                    fd = open_tun(v)
                except OSError as exc:
                    raise RuntimeError(f'cannot make the TUN device {v}: {exc.strerror}') from exc
                self.tun_fds.append(fd)
                _sh('ip', 'link', 'set', v, 'netns', ns)
                _sh('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', v, 'name', 'eth0')
                # the wire carries IPv4 only: no IPv6 chatter on it
                _sh('ip', 'netns', 'exec', ns, 'sh', '-c',
                    'echo 1 > /proc/sys/net/ipv6/conf/eth0/disable_ipv6', check=False)
                self.wire.attach(h, self.addr[h], fd)
            _sh('ip', 'netns', 'exec', ns, 'ip', 'addr', 'add', f'{self.addr[h]}/24', 'dev', 'eth0')
            _sh('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', 'eth0', 'up')
            _sh('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', 'lo', 'up')
            if self.wire is None:
                _sh('ip', 'link', 'set', v, 'master', self.bridge)
                _sh('ip', 'link', 'set', v, 'up')
        if self.wire is not None:
            self.wire.start()

    def start_ssh(self, hosts: list[str], work: Path, hide: Path | None = None) -> None:
        """An OpenSSH server in each of these hosts' namespaces (RuntimeError if one fails);
        with ``hide``, that directory is an empty private tmpfs for the server's sessions
        (the coordinator's run directory, for hosts whose agent ssh starts)."""
        from gw_dynamics.runner.netns_ssh import SshHost
        if hide is not None:
            self._join_endpoint(work)
            hide.mkdir(parents=True, exist_ok=True)
        for h in hosts:
            self.ssh[h] = SshHost(work, h, self.ns[h], self.addr[h])
            self.ssh[h].start(hide=hide)
            if hide is not None:
                self.ssh_join.add(h)
                self.hidden_run_dir = hide

    def _join_endpoint(self, work: Path) -> None:
        """A free port on the coordinator's address and a key, for the joining hosts."""
        if self.join_port is not None:
            return
        from gw_dynamics.runner.join import make_key
        import socket
        with socket.socket() as sock:
            sock.bind((self.root_addr, 0))
            self.join_port = sock.getsockname()[1]
        self.join_key = work / 'join.key'
        make_key(self.join_key)

    def start_agents(self, hosts: list[str], work: Path, run_dir: Path, quiet: bool) -> None:
        """The agent (scripts/host.sh --join) of each of these hosts, in its namespace and a
        mount namespace of its own where ``run_dir`` is an empty private tmpfs: it sees none
        of the coordinator's files, its own go to ``run_dir/agent_HOST`` there."""
        from gw_dynamics.runner.join import repo_root
        self._join_endpoint(work)
        run_dir.mkdir(parents=True, exist_ok=True)
        host_sh = repo_root() / 'scripts' / 'host.sh'
        for h in hosts:
            script = ('mount -t tmpfs -o mode=700 gw-join "$0" && exec "$1" --join "$2" --host "$3" '
                      '--key-file "$4" --workdir "$0/agent_$3" --timeout 300' +
                      (' --quiet' if quiet else ''))
            log = open(work / f'agent_{h}.log', 'wb')
            self.join[h] = subprocess.Popen(
                ['ip', 'netns', 'exec', self.ns[h], 'unshare', '--mount', '--propagation',
                 'private', 'sh', '-c', script, str(run_dir), str(host_sh),
                 f'{self.root_addr}:{self.join_port}', _host_name(h), str(self.join_key)],
                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True)
            log.close()

    def cut(self, host: str) -> None:
        _sh('ip', 'netns', 'exec', self.ns[host], 'ip', 'link', 'set', 'eth0', 'down')

    def plan(self) -> dict:
        coord = {} if not (self.join or self.ssh_join) else {'coordinator': {
            'address': self.root_addr, 'port': self.join_port, 'key_file': str(self.join_key),
            'timeout_s': 300}}
        return {**coord, 'hosts': {_host_name(h):
                          {'address': self.addr[h], 'runs': [h],
                           'launcher': ({'ssh': self.ssh[h].destination,
                                         'config': str(self.ssh[h].client_config),
                                         **({'join': True, 'tmpdir': str(self.hidden_run_dir)}
                                            if h in self.ssh_join else {})}
                                        if h in self.ssh else 'join' if h in self.join
                                        else {'netns': self.ns[h]})}
                          for h in self.hosts}}

    def teardown(self) -> list[str]:
        """Remove what was made (processes left in a namespace are killed first); returns
        what could not be removed."""
        left = []
        for sshd in self.ssh.values():
            sshd.stop()
        self.ssh = {}
        # the agents end with the run (bye); one that is still there (the run never reached
        # it, or was interrupted) is told to stop, then killed
        for sig, grace in ((None, 15.0), (signal.SIGTERM, 15.0), (signal.SIGKILL, 5.0)):
            alive = [a for a in self.join.values() if a.poll() is None]
            if not alive:
                break
            for a in alive if sig is not None else ():
                try:
                    os.killpg(a.pid, sig)
                except (ProcessLookupError, PermissionError):
                    pass
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline and any(a.poll() is None for a in alive):
                time.sleep(0.05)
        for h, agent in self.join.items():
            self.agent_exits[h] = agent.wait()
        self.join = {}
        if self.wire is not None and self.wire_stats is None:
            self.wire_stats = self.wire.stop()
        for fd in self.tun_fds:              # a TUN device goes with its descriptor
            try:
                os.close(fd)
            except OSError:
                pass
        self.tun_fds = []
        for kind, name in reversed(self.made):
            if kind == 'netns':
                pids = _sh('ip', 'netns', 'pids', name, check=False).stdout.split()
                for pid in pids:
                    try:
                        os.kill(int(pid), signal.SIGKILL)
                    except (OSError, ValueError):
                        pass
                r = _sh('ip', 'netns', 'del', name, check=False)
            else:
                r = _sh('ip', 'link', 'del', name, check=False)
                if r.returncode != 0 and 'Cannot find device' in r.stderr:
                    continue             # a veth goes with its peer's namespace
            if r.returncode != 0:
                left.append(f'{kind} {name}: {r.stderr.strip()}')
        self.made = []
        return left


def _host_name(h: str) -> str:
    """The plan's name of a host: universe, sc_a, sc_b, sc_c."""
    return 'universe' if h == 'universe' else f'sc_{h}'


def _preflight(latency_ms: float | None = None, ssh: bool = False) -> str | None:
    if os.geteuid() != 0:
        return 'network namespaces need root (CI runs as root)'
    if shutil.which('ip') is None:
        return 'iproute2 (ip) is not installed'
    if ssh:
        from gw_dynamics.runner.netns_ssh import missing
        why = missing()
        if why:
            return f'--ssh: {why}'
    if latency_ms is not None and not os.access('/dev/net/tun', os.R_OK | os.W_OK):
        return 'the latency wire needs TUN devices and /dev/net/tun is not there'
    probe = f'gwprobe{os.getpid()}'
    r = _sh('ip', 'netns', 'add', probe, check=False)
    if r.returncode != 0:
        return f'cannot create a network namespace here: {r.stderr.strip()}'
    _sh('ip', 'netns', 'del', probe, check=False)
    return None


def _progress_step(run_dir: Path) -> int:
    """The step every plant of the run has reached (its progress files), 0 before."""
    steps = []
    for p in (run_dir / '.run' / 'progress').glob('*plant*.json'):
        try:
            steps.append(int(json.loads(p.read_text())['next_step']))
        except (OSError, ValueError, KeyError):
            return 0
    return min(steps) if steps else 0


def _report_wire(stats: dict, out: Path, quiet: bool) -> None:
    """The wire's figures on stderr and in the run directory (``.run/wire.json``)."""
    run_dir = out / '.run'
    if run_dir.is_dir():
        try:
            (run_dir / 'wire.json').write_text(json.dumps(stats, indent=1) + '\n')
        except OSError as exc:
            print(f'netns_run: cannot write {run_dir / "wire.json"}: {exc.strerror}', file=sys.stderr)
    if not quiet or stats['error']:
        sent = sum(stats['packets_sent'].values())
        print(f'netns_run: the wire carried {sent} packets ({stats["bytes"] / 1e6:.1f} MB), '
              f'each held {stats["latency_ms"]:g} ms + late p50 {stats["late_p50_ms"]} ms, '
              f'p99 {stats["late_p99_ms"]} ms (max hold {stats["hold_max_ms"]} ms); dropped '
              f'{stats["dropped_link_down"]} to a link down, {stats["dropped_unknown_address"]} '
              f'to unknown addresses{"; error: " + stats["error"] if stats["error"] else ""}',
              file=sys.stderr, flush=True)


def _live_where(host: str, universe_addr: str) -> str:
    """Where the root namespace finds the live view the universe's namespace serves."""
    if host in ('0.0.0.0', universe_addr):
        return f'on {universe_addr} (universe)'
    return f'on {host} inside the universe\'s namespace (not reachable from here)'


def main(argv: list[str] | None = None) -> int:
    args, rest = parse(sys.argv[1:] if argv is None else argv)
    if '--hosts' in rest:
        print('netns_run: --hosts is this script\'s to write (it makes the hosts)', file=sys.stderr)
        return cli.EXIT_USAGE
    why = _preflight(args.latency_ms, bool(args.ssh or args.ssh_join))
    if why:
        print(f'netns_run: {why}', file=sys.stderr)
        return cli.EXIT_USAGE
    from gw_dynamics.framework.constants import spacecraft_list
    from gw_dynamics.framework.params import ConfigError
    from gw_dynamics.runner import spec as S
    try:
        if args.spacecraft:
            sc = spacecraft_list(args.spacecraft)
        else:
            from gw_dynamics.runner import run_cli
            name = run_cli.parse(['--out', str(args.out), *rest]).scenario
            sc = S.scenario_settings(S.config_files() + [S.scenario_file(name)])['spacecraft']
    except (ConfigError, ValueError) as exc:
        print(f'netns_run: configuration error: {exc}', file=sys.stderr)
        return cli.EXIT_USAGE
    net = Network(list(sc))
    absent = sorted({*(args.ssh or []), *(args.join or []), *(args.ssh_join or []),
                     *([args.cut_host] if args.cut_host else [])} - set(net.hosts))
    if absent:
        print(f'netns_run: host {", ".join(absent)} is not in this run (its hosts: '
              f'{", ".join(net.hosts)})', file=sys.stderr)
        return cli.EXIT_USAGE
    # --foxglove: the live view runs in the universe's namespace, on every address there
    # unless told (--foxglove-host), and the root namespace reaches it over the bridge
    # (every spelling argparse takes for --foxglove-host begins --foxglove-h)
    live = any(a == '--foxglove' or a.startswith('--foxglove=') for a in rest)
    if live and not any(a.startswith('--foxglove-h') for a in rest):
        rest = [*rest, '--foxglove-host', '0.0.0.0']
    fox_host = None
    if live:
        from gw_dynamics.runner import run_cli as _run_cli
        fox_host = _run_cli.parse(['--out', str(args.out), *rest]).foxglove_host
    state = Path(f'{args.out}.netns.json')
    try:
        state.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f'netns_run: cannot make {state.parent}: {exc.strerror}', file=sys.stderr)
        return cli.EXIT_USAGE
    tmp = Path(tempfile.mkdtemp(prefix=f'{net.tag}_'))
    plan_file = tmp / 'hosts.yaml'
    proc = None
    stop = {'sig': None}

    def on_signal(signum, frame):
        stop['sig'] = signum
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        try:
            net.create(args.latency_ms, reach_from_root=bool(args.ssh or args.join or args.ssh_join
                                                             or live))
            if args.ssh:
                net.start_ssh(sorted(set(args.ssh), key=HOSTS.index), tmp)
            if args.ssh_join:
                net.start_ssh(sorted(set(args.ssh_join), key=HOSTS.index), tmp,
                              hide=args.out.resolve())
            if args.join:
                net.start_agents(sorted(set(args.join), key=HOSTS.index), tmp, args.out.resolve(),
                                 args.quiet)
        except RuntimeError as exc:          # an `ip` command refused (removed again below)
            print(f'netns_run: cannot make the network: {exc}', file=sys.stderr)
            return cli.EXIT_FAILED
        if stop['sig'] is not None:          # interrupted while the network was being made
            return cli.EXIT_INTERRUPTED
        import yaml
        plan_file.write_text(yaml.safe_dump(net.plan(), sort_keys=False))
        state.write_text(json.dumps({**net.describe(), 'plan': str(plan_file),
                                     'latency_ms': args.latency_ms}, indent=1) + '\n')
        if not args.quiet:
            print(f'netns_run: {len(net.hosts)} hosts in namespaces '
                  f'{", ".join(net.ns[h] for h in net.hosts)} on 10.231.{net.subnet}.0/24'
                  f'{"" if args.latency_ms is None else f", joined by a wire with {args.latency_ms:g} ms latency"}'
                  f'{"" if not net.ssh else "; reached by ssh: " + ", ".join(net.ssh)}'
                  f'{"" if not net.ssh_join else " (their agents: " + ", ".join(sorted(net.ssh_join)) + ")"}'
                  f'{"" if not net.join else "; joining by their agents: " + ", ".join(net.join)}'
                  f'{"" if not live else "; the live view " + _live_where(fox_host, net.addr[HOSTS[0]])}',
                  file=sys.stderr, flush=True)
        cmd = [sys.executable, '-m', 'gw_dynamics.runner.run_cli', '--hosts', str(plan_file),
               '--out', str(args.out), *(['--spacecraft', args.spacecraft] if args.spacecraft else []),
               *(['--quiet'] if args.quiet else []), *rest]
        proc = subprocess.Popen(cmd)
        step_ns = None
        cut_done = args.cut_host is None
        wire_failed = None
        while proc.poll() is None:
            if not cut_done and (args.out / '.run' / 'run.json').is_file():
                if step_ns is None:
                    try:
                        step_ns = json.loads((args.out / '.run' / 'run.json').read_text())['step_ns']
                    except (OSError, ValueError, KeyError):
                        step_ns = None
                if step_ns and _progress_step(args.out) * step_ns >= args.cut_at_s * 1e9:
                    net.cut(args.cut_host)
                    cut_done = True
                    print(f'netns_run: host {args.cut_host}\'s link ({net.ns[args.cut_host]} '
                          f'eth0) taken down at t_sim >= {args.cut_at_s:g} s', file=sys.stderr,
                          flush=True)
            if net.wire is not None and net.wire.error is not None and wire_failed is None:
                wire_failed = net.wire.error
                print(f'netns_run: the wire between the hosts failed ({wire_failed!r}): '
                      'stopping the run', file=sys.stderr, flush=True)
                proc.send_signal(signal.SIGINT)
            time.sleep(0.1)
        rc = proc.returncode
        if wire_failed is not None:
            return cli.EXIT_FAILED
        if stop['sig'] is not None and rc == 0:
            rc = cli.EXIT_INTERRUPTED
        return rc
    finally:
        if proc is not None:
            from gw_dynamics.framework.process import interrupt_and_wait
            interrupt_and_wait(proc, 120)
        left = net.teardown()
        for h, code in net.agent_exits.items():
            bad = code != 0
            if bad or not args.quiet:
                print(f'netns_run: the agent of host {h} ended with {code}', file=sys.stderr)
            if bad:
                try:
                    tail = (tmp / f'agent_{h}.log').read_text(errors='replace')[-1500:]
                    print('\n'.join('  ' + x for x in tail.splitlines()), file=sys.stderr)
                except OSError:
                    pass
        if net.wire_stats is not None:
            _report_wire(net.wire_stats, args.out, args.quiet)
        shutil.rmtree(tmp, ignore_errors=True)
        state.unlink(missing_ok=True)
        for line in left:
            print(f'netns_run: warning: not removed: {line}', file=sys.stderr)
        for s, h in old.items():
            signal.signal(s, h)


if __name__ == '__main__':
    sys.exit(main())
