"""``scripts/netns_run.sh``: a run split over four "hosts" on one machine, each a Linux
network namespace: the universe (link delay, recorder) and spacecraft A, B and C.

It creates one namespace per host, a bridge in the root namespace without an address and a
veth pair per host (its end inside the namespace named ``eth0``, with an address of a
private test range, 10.231.X.0/24, that exists inside the namespaces only), optionally
``tc netem`` latency on each host's link, writes the host plan and starts
``scripts/run.sh --hosts PLAN`` with every process inside its host's namespace. Traffic
stays inside these namespaces (the processes' Fast DDS profiles bind their host's address
only, no shared memory). Everything it created is removed on exit, also on failure, Ctrl-C
or SIGTERM. ``--cut-host NAME --cut-at-s T`` takes that host's link down once the run
reaches T simulated seconds (a host that goes away).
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
    if (args.cut_host is None) != (args.cut_at_s is None):
        own.error('--cut-host and --cut-at-s go together')
    if args.latency_ms < 0:
        own.error('--latency-ms must be >= 0')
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
    ap.add_argument('--latency-ms', type=float, default=0.0, metavar='N',
                    help='one-way latency added on every host\'s link with tc netem (default 0; '
                    'needs the kernel\'s sch_netem)')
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

    def describe(self) -> dict:
        return {'tag': self.tag, 'bridge': self.bridge,
                'hosts': {h: {'namespace': self.ns[h], 'address': self.addr[h],
                              'link_in_namespace': 'eth0', 'link_in_root': self.veth[h]}
                          for h in self.hosts}}

    def create(self, latency_ms: float = 0.0) -> None:
        _sh('ip', 'link', 'add', self.bridge, 'type', 'bridge')
        self.made.append(('link', self.bridge))
        _sh('ip', 'link', 'set', self.bridge, 'up')
        for h in self.hosts:
            ns, v = self.ns[h], self.veth[h]
            _sh('ip', 'netns', 'add', ns)
            self.made.append(('netns', ns))
            _sh('ip', 'link', 'add', v, 'type', 'veth', 'peer', 'name', f'{v}p')
            self.made.append(('link', v))
            _sh('ip', 'link', 'set', f'{v}p', 'netns', ns)
            _sh('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', f'{v}p', 'name', 'eth0')
            _sh('ip', 'netns', 'exec', ns, 'ip', 'addr', 'add', f'{self.addr[h]}/24', 'dev', 'eth0')
            _sh('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', 'eth0', 'up')
            _sh('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', 'lo', 'up')
            _sh('ip', 'link', 'set', v, 'master', self.bridge)
            _sh('ip', 'link', 'set', v, 'up')
            if latency_ms > 0:
                r = _sh('ip', 'netns', 'exec', ns, 'tc', 'qdisc', 'add', 'dev', 'eth0', 'root',
                        'netem', 'delay', f'{latency_ms:g}ms', check=False)
                if r.returncode != 0:
                    raise NetemMissing(f'tc netem is not available here ({r.stderr.strip()}): '
                                       'this kernel has no sch_netem, so no latency can be added')

    def cut(self, host: str) -> None:
        _sh('ip', 'netns', 'exec', self.ns[host], 'ip', 'link', 'set', 'eth0', 'down')

    def plan(self) -> dict:
        return {'hosts': {('universe' if h == 'universe' else f'sc_{h}'):
                          {'address': self.addr[h], 'runs': [h],
                           'launcher': {'netns': self.ns[h]}} for h in self.hosts}}

    def teardown(self) -> list[str]:
        """Remove what was made (processes left in a namespace are killed first); returns
        what could not be removed."""
        left = []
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


class NetemMissing(RuntimeError):
    pass


def _preflight(latency_ms: float = 0.0) -> str | None:
    if os.geteuid() != 0:
        return 'network namespaces need root (CI runs as root)'
    if shutil.which('ip') is None:
        return 'iproute2 (ip) is not installed'
    probe = f'gwprobe{os.getpid()}'
    r = _sh('ip', 'netns', 'add', probe, check=False)
    if r.returncode != 0:
        return f'cannot create a network namespace here: {r.stderr.strip()}'
    try:
        if latency_ms > 0:
            _sh('ip', '-n', probe, 'link', 'set', 'lo', 'up', check=False)
            r = _sh('ip', 'netns', 'exec', probe, 'tc', 'qdisc', 'add', 'dev', 'lo', 'root',
                    'netem', 'delay', f'{latency_ms:g}ms', check=False)
            if r.returncode != 0:
                return (f'tc netem is not available here ({r.stderr.strip()}): this kernel has '
                        'no sch_netem, so no latency can be added')
    finally:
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


def main(argv: list[str] | None = None) -> int:
    args, rest = parse(sys.argv[1:] if argv is None else argv)
    if '--hosts' in rest:
        print('netns_run: --hosts is this script\'s to write (it makes the hosts)', file=sys.stderr)
        return cli.EXIT_USAGE
    why = _preflight(args.latency_ms)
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
            net.create(args.latency_ms)
        except NetemMissing as exc:
            print(f'netns_run: {exc}', file=sys.stderr)
            return cli.EXIT_USAGE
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
                  f'{f", {args.latency_ms:g} ms latency" if args.latency_ms else ""}',
                  file=sys.stderr, flush=True)
        cmd = [sys.executable, '-m', 'gw_dynamics.runner.run_cli', '--hosts', str(plan_file),
               '--out', str(args.out), *(['--spacecraft', args.spacecraft] if args.spacecraft else []),
               *(['--quiet'] if args.quiet else []), *rest]
        proc = subprocess.Popen(cmd)
        step_ns = None
        cut_done = args.cut_host is None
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
            time.sleep(0.1)
        rc = proc.returncode
        if stop['sig'] is not None and rc == 0:
            rc = cli.EXIT_INTERRUPTED
        return rc
    finally:
        if proc is not None:
            from gw_dynamics.framework.process import interrupt_and_wait
            interrupt_and_wait(proc, 120)
        left = net.teardown()
        shutil.rmtree(tmp, ignore_errors=True)
        state.unlink(missing_ok=True)
        for line in left:
            print(f'netns_run: warning: not removed: {line}', file=sys.stderr)
        for s, h in old.items():
            signal.signal(s, h)


if __name__ == '__main__':
    sys.exit(main())
