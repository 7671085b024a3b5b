"""A run split over hosts (``scripts/run.sh --hosts FILE``; no middleware): the host plan,
the Fast DDS discovery configuration each host gets, and how its processes are started.

The plan (YAML)::

    domain_id: 17                  # optional: the ROS domain (default: a free one)
    hosts:
      universe:                    # a host's name (any identifier)
        address: 10.231.7.1        # its IPv4 address on the network the run uses
        runs: [universe]           # the link delay and the recorder
        launcher: local            # started here
      sc_a:
        address: 10.231.7.2
        runs: [a]                  # spacecraft A's plant, sensors, navigation and DFACS
        launcher: {netns: gw_a}    # started with `ip netns exec gw_a ...`
      sc_b:
        address: 192.0.2.12
        runs: [b]
        launcher: {ssh: gw@bench-b}   # started with `ssh gw@bench-b ...` (same paths there)
        # or {ssh: gw@bench-b, config: FILE}: `ssh -F FILE gw@bench-b ...` (keys, port, known hosts)

A host that starts its part itself (``launcher: join``: its operator runs
``scripts/host.sh --join ADDRESS:PORT --host NAME --key-file FILE`` there, with its own
checkout; nothing shared but the network, see :mod:`gw_dynamics.runner.join`) needs the
coordinator's address, its port and the shared key::

    coordinator: {address: 10.231.7.1, port: 7447, key_file: /etc/gw/join.key}

Such a host's agent may also be started by the coordinator over ssh, still with nothing
shared but the network (no shared file system: the agent gets the run's inputs and sends
its files back, as when its operator starts it): ``launcher: {ssh: gw@bench-b, join: true}``
(optional: ``config: FILE``, the ssh client's; ``repo: PATH``, the checkout there, default
this one's path; ``tmpdir: DIR``, where the agent makes its work directory there, a new one
for each run, default the system's temporary directory). The key goes to the agent on its
standard input, never on its command line or its disk; the end of that input (the
coordinator's ssh gone) stops the host as a hang-up does.

Every spacecraft of the run is on exactly one host, the universe on one. The unit a host
carries is the spacecraft process (``--layout spacecraft``: its four nodes hand messages
over inside it), so no per-step round trip crosses the network: a spacecraft hears the
others only through the link delay, which sends its arriving beams one light time (~100
steps) ahead.

Discovery is configured explicitly, never by multicast: each host gets a Fast DDS profile
(UDPv4 only, on its own address; the built-in shared-memory transport off, so that traffic
between hosts really crosses their network even on one machine; the other hosts' addresses
as initial peers, unicast) generated into the run directory (``.run/fastdds/HOST.xml``,
recorded in the bag; ``FASTRTPS_DEFAULT_PROFILES_FILE``), and
``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` so that the RMW takes the profile as it is.
"""
from __future__ import annotations

import ipaddress
import json
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from gw_dynamics.framework.constants import SPACECRAFT
from gw_dynamics.framework.params import ConfigError

UNIVERSE = 'universe'
META = 'gw_pointing.hosts'          # the bag's metadata record: the plan and every profile
# what a forced OpenBLAS kernel needs of the CPU (OPENBLAS_CORETYPE, lower case): a kernel the
# CPU cannot run would die of SIGILL
CORETYPE_NEEDS = {'haswell': ('avx2', 'fma'), 'zen': ('avx2', 'fma'),
                  'skylakex': ('avx512f',), 'cooperlake': ('avx512_bf16',),
                  'sapphirerapids': ('amx_tile',)}
CPUINFO = '/proc/cpuinfo'           # where a host's CPU features are read (both checks)
EXIT_CPU = 2                        # an ssh host whose CPU cannot run the forced kernels
# what selects the numeric kernels (numpy's OpenBLAS picks them by CPU unless told; they
# round differently): every host of a run gets the coordinator's
NUMERIC_ENVS = ('OPENBLAS_CORETYPE', 'OPENBLAS_L2_SIZE', 'OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS')
# where Fast DDS reads its default profile: 2.x (Jazzy's 2.14) reads the first, 3.x the second
PROFILE_ENVS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


@dataclass(frozen=True)
class Host:
    name: str
    address: str
    runs: tuple[str, ...]           # spacecraft letters and/or 'universe'
    launcher: str                   # 'local', 'netns', 'ssh' or 'join'
    target: str = ''                # the namespace or the ssh destination
    ssh_config: str = ''            # ssh: the client configuration file (ssh -F), '' = ssh's own
    repo: str = ''                  # join over ssh: the checkout there ('' = this one's path)
    tmpdir: str = ''                # join over ssh: where the agent makes its work directories

    @property
    def started_by_ssh(self) -> bool:
        """A joining host whose agent the coordinator starts over ssh (``{ssh: DEST, join: true}``)."""
        return self.launcher == 'join' and bool(self.target)

    def agent_command(self, coordinator: 'Coordinator', repo: str, quiet: bool = False) -> list[str]:
        """The ssh command that starts this joining host's agent there (``repo``: the
        coordinator's checkout, the one used there unless the plan names another). The key
        is the first line of the agent's standard input (``--key-file -``)."""
        if not self.started_by_ssh:
            raise ValueError(f'host {self.name}: its agent is not started over ssh')
        words = ['exec', 'scripts/host.sh', '--join', f'{coordinator.address}:{coordinator.port}',
                 '--host', self.name, '--key-file', '-', '--timeout', f'{coordinator.timeout_s:g}',
                 *(['--tmpdir', self.tmpdir] if self.tmpdir else []),
                 *(['--quiet'] if quiet else [])]
        remote = f'cd {shlex.quote(self.repo or repo)} && ' + ' '.join(shlex.quote(w) for w in words)
        # -T: no terminal whatever the user's ssh configuration says (it would echo the key
        # and no end of input would reach the agent)
        return [*self.ssh(), '-T', '-o', 'ConnectTimeout=30', self.target, remote]

    def prefix(self) -> list[str]:
        """What a process of this host is started with, before its own command (netns:
        ``ip netns exec``, which keeps the environment; ssh: see :meth:`command`)."""
        if self.launcher == 'netns':
            return ['ip', 'netns', 'exec', self.target]
        return []

    def command(self, cmd: list[str], env: Mapping[str, str], base_env: Mapping[str, str]) -> list[str]:
        """The full command line that starts ``cmd`` on this host with ``env``: ssh passes
        no environment, so what differs from the coordinator's is set with ``env`` there
        (the same repository path and run directory on a shared file system)."""
        if self.launcher == 'join':
            raise ValueError(f'host {self.name} starts its processes itself (launcher: join)')
        if self.launcher != 'ssh':
            return self.prefix() + list(cmd)
        keep = ('PATH', 'PYTHONPATH', 'LD_LIBRARY_PATH', 'AMENT_PREFIX_PATH', 'GW_REPO',
                'VIRTUAL_ENV', 'CMAKE_PREFIX_PATH', 'NUMBA_CACHE_DIR', 'PYTHONDONTWRITEBYTECODE',
                *NUMERIC_ENVS,
                'ROS_DISTRO', 'ROS_VERSION', 'ROS_PYTHON_VERSION', 'COLCON_PREFIX_PATH',
                'ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', *PROFILE_ENVS,
                'RMW_IMPLEMENTATION', 'PYTHONUNBUFFERED', 'RCUTILS_COLORIZED_OUTPUT')
        sets = [f'{k}={env[k]}' for k in keep if k in env]
        remote = 'exec env ' + ' '.join(shlex.quote(s) for s in sets + list(cmd))
        return [*self.ssh(), '-tt', self.target, cpu_check(env.get('OPENBLAS_CORETYPE')) + remote]

    def ssh(self) -> list[str]:
        """The ssh client's command and options for this host (never asks for a password)."""
        return ['ssh', *(['-F', self.ssh_config] if self.ssh_config else []), '-o', 'BatchMode=yes']

    def unreachable(self, timeout_s: float = 5.0) -> str | None:
        """Why this host cannot be reached now (None: it can): a namespace that is gone or
        whose interface with the host's address is down; an ssh destination that does not
        answer. A local host is always reachable."""
        import subprocess
        try:
            if self.launcher == 'netns':
                r = subprocess.run(['ip', '-n', self.target, '-o', 'addr', 'show', 'to',
                                    f'{self.address}/32'], capture_output=True, text=True,
                                   timeout=timeout_s)
                if r.returncode != 0:
                    return f'its namespace {self.target} is gone ({r.stderr.strip()})'
                if not r.stdout.split():
                    return f'no interface of namespace {self.target} has {self.address}'
                dev = r.stdout.split()[1]
                r = subprocess.run(['ip', '-n', self.target, '-o', 'link', 'show', 'dev', dev],
                                   capture_output=True, text=True, timeout=timeout_s)
                flags = r.stdout.split('<', 1)[-1].split('>', 1)[0].split(',')
                if r.returncode != 0 or 'UP' not in flags or 'LOWER_UP' not in flags:
                    return f'its network link {dev} ({self.address}) is down'
            elif self.launcher == 'ssh':
                r = subprocess.run([*self.ssh(), '-o', f'ConnectTimeout={max(1, int(timeout_s))}',
                                    self.target, 'true'],
                                   capture_output=True, text=True, timeout=timeout_s + 5)
                if r.returncode != 0:
                    return f'ssh {self.target} does not answer ({r.stderr.strip()[-200:]})'
        except (OSError, subprocess.TimeoutExpired) as exc:
            return f'cannot be checked ({exc})'
        return None


@dataclass(frozen=True)
class Coordinator:
    """Where joining hosts find the coordinator, and the key they must hold."""
    address: str
    port: int
    key_file: str
    timeout_s: float = 120.0        # how long the start waits for the joining hosts


def _cannot(coretype: str, cpu: str, missing: str) -> str:
    return (f"the run uses OpenBLAS's {coretype} kernels (OPENBLAS_CORETYPE, the coordinator's) "
            f'and {cpu} lacks {missing}: they would not run here')


def cpu_cannot(coretype: str | None, cpuinfo: str | None = None) -> str | None:
    """Why this CPU (``cpuinfo``: the text of CPUINFO, read if not given) cannot run the
    OpenBLAS kernels ``coretype`` (None: it can, or unknown). A joined host's agent asks."""
    need = CORETYPE_NEEDS.get((coretype or '').lower())
    if not need:
        return None
    if cpuinfo is None:
        try:
            cpuinfo = Path(CPUINFO).read_text()
        except OSError:
            return None
    flags = set()
    for line in cpuinfo.splitlines():
        if line.startswith(('flags', 'Features')):
            flags.update(line.split(':', 1)[-1].split())
    missing = [f for f in need if f not in flags]
    return _cannot(coretype, 'this CPU', ', '.join(missing)) if missing else None


def cpu_check(coretype: str | None) -> str:
    """The same question as :func:`cpu_cannot`, as the shell words an ssh host runs before
    its process: a feature its CPU lacks ends it with EXIT_CPU and the reason in its log,
    instead of a SIGILL in the middle of a step ('' where nothing is forced or the kernels
    are unknown)."""
    need = CORETYPE_NEEDS.get((coretype or '').lower())
    if not need:
        return ''
    why = _cannot(coretype, 'this CPU ($(hostname))', '$f')
    return (f'for f in {" ".join(need)}; do grep -qw "$f" {shlex.quote(CPUINFO)} || '
            f'{{ echo "gw-pointing: {why}" >&2; exit {EXIT_CPU}; }}; done; ')


@dataclass
class HostPlan:
    hosts: list[Host]
    domain_id: int | None = None
    source: str = ''                # the file it came from
    profiles: dict[str, str] = field(default_factory=dict)    # host -> profile XML
    coordinator: Coordinator | None = None

    def joining(self) -> list[Host]:
        return [h for h in self.hosts if h.launcher == 'join']

    def host_of(self, sc: str | None) -> Host:
        """The host that runs spacecraft ``sc`` (None: a universe node)."""
        key = sc if sc else UNIVERSE
        return next(h for h in self.hosts if key in h.runs)

    def describe(self) -> dict:
        return {'source': self.source, 'domain_id': self.domain_id,
                'coordinator': None if self.coordinator is None else {
                    'address': self.coordinator.address, 'port': self.coordinator.port,
                    'timeout_s': self.coordinator.timeout_s},
                'hosts': [{'name': h.name, 'address': h.address, 'runs': list(h.runs),
                           'launcher': h.launcher, 'target': h.target,
                           **({'ssh_config': h.ssh_config} if h.ssh_config else {}),
                           **({'started_by': 'ssh'} if h.started_by_ssh else {}),
                           **({'repo': h.repo} if h.repo else {}),
                           **({'tmpdir': h.tmpdir} if h.tmpdir else {})}
                          for h in self.hosts]}

    def metadata(self) -> dict[str, str]:
        """The bag's record of the split: the plan and each host's Fast DDS profile."""
        return {'json': json.dumps({**self.describe(), 'fastdds_profiles': self.profiles},
                                   sort_keys=True)}

    def write_profiles(self, run_dir: Path) -> dict[str, Path]:
        """Each host's Fast DDS profile into RUN/.run/fastdds/HOST.xml; host -> path."""
        from gw_dynamics.framework.outdir import atomic_write_text
        out = {}
        for h in self.hosts:
            xml = fastdds_profile(h, [o.address for o in self.hosts if o is not h])
            self.profiles[h.name] = xml
            p = run_dir / '.run' / 'fastdds' / f'{h.name}.xml'
            p.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(p, xml)
            out[h.name] = p
        return out


def _address(v: Any, where: str) -> str:
    try:
        a = ipaddress.IPv4Address(v)
    except (ipaddress.AddressValueError, ValueError, TypeError):
        raise ConfigError(f'{where}: an IPv4 address, got {v!r}') from None
    if a.is_multicast or a.is_unspecified:
        raise ConfigError(f'{where}: a unicast address of the host, got {v}')
    return str(a)


def _file(v: Any, base: Path, where: str, what: str) -> str:
    """A file the plan names (relative: to the plan's own directory), resolved; ConfigError
    if it is not a name of an existing file."""
    if not isinstance(v, str) or not v.strip():
        raise ConfigError(f'{where}: {what} (a file name), got {v!r}')
    p = (base / Path(v).expanduser()).resolve()
    if not p.is_file():
        raise ConfigError(f'{where}: {what}, got {v!r} (no such file: {p})')
    return str(p)


def _launcher(v: Any, where: str, base: Path) -> dict[str, str]:
    """The Host fields of a launcher: launcher (kind), target, ssh_config, repo, tmpdir."""
    if v in (None, 'local'):
        return {'launcher': 'local'}
    if v == 'join':
        return {'launcher': 'join'}
    if isinstance(v, Mapping) and v:
        kinds = [k for k in v if k in ('netns', 'ssh')]
        kind = kinds[0] if len(kinds) == 1 else None
        target = v.get(kind)
        joins = kind == 'ssh' and v.get('join') is True
        allowed = {kind} | ({'config', 'join'} if kind == 'ssh' else set()) | \
            ({'repo', 'tmpdir'} if joins else set())
        if kind and not set(v) - allowed and isinstance(target, str) and \
                target.strip() and not any(c.isspace() for c in target) and \
                isinstance(v.get('join', False), bool) and \
                all(isinstance(v.get(k, '/'), str) and v.get(k, '/').startswith('/')
                    for k in ('repo', 'tmpdir')):
            cfg = v.get('config')
            if kind == 'ssh' and cfg is not None:
                cfg = _file(cfg, base, f'{where}.config', 'an ssh client configuration file')
            return {'launcher': 'join' if joins else kind, 'target': target,
                    'ssh_config': cfg or '', 'repo': v.get('repo', ''),
                    'tmpdir': v.get('tmpdir', '')}
    raise ConfigError(f'{where}: local, join, {{netns: NAME}}, {{ssh: [USER@]HOST[, config: FILE]}} '
                      'or {ssh: [USER@]HOST, join: true[, config: FILE][, repo: /PATH]'
                      f'[, tmpdir: /PATH]}} (its agent started over ssh), got {v!r}')


def parse_plan(doc: Any, spacecraft: list[str], source: str = '') -> HostPlan:
    """The plan of a YAML document, checked against the run's spacecraft (ConfigError
    names what is wrong)."""
    where = source or 'the host plan'
    base = Path(source).resolve().parent if source else Path.cwd()     # relative file names
    if not isinstance(doc, Mapping) or not isinstance(doc.get('hosts'), Mapping) or not doc['hosts']:
        raise ConfigError(f'{where}: a mapping with hosts: {{NAME: {{address, runs, launcher}}}}')
    unknown = set(doc) - {'hosts', 'domain_id', 'coordinator'}
    if unknown:
        raise ConfigError(f'{where}: unknown keys {sorted(unknown)}; known: coordinator, '
                          'domain_id, hosts')
    dom = doc.get('domain_id')
    if dom is not None and (isinstance(dom, bool) or not isinstance(dom, int) or not 0 <= dom <= 232):
        raise ConfigError(f'{where}: domain_id must be an integer 0-232, got {dom!r}')
    hosts = []
    for name, h in doc['hosts'].items():
        w = f'{where}: hosts.{name}'
        if not isinstance(name, str) or not name.replace('_', '').replace('-', '').isalnum():
            raise ConfigError(f'{w}: a host name is letters, digits, _ and -')
        if not isinstance(h, Mapping):
            raise ConfigError(f'{w}: a mapping {{address, runs, launcher}}')
        extra = set(h) - {'address', 'runs', 'launcher'}
        if extra:
            raise ConfigError(f'{w}: unknown keys {sorted(extra)}; known: address, launcher, runs')
        runs = h.get('runs')
        if not isinstance(runs, list) or not runs or \
                any(r not in (*SPACECRAFT, UNIVERSE) for r in runs):
            raise ConfigError(f'{w}.runs: a list of spacecraft (a, b, c) and/or universe, '
                              f'got {runs!r}')
        hosts.append(Host(name, _address(h.get('address'), f'{w}.address'), tuple(runs),
                          **_launcher(h.get('launcher'), f'{w}.launcher', base)))
    addrs = [h.address for h in hosts]
    if len(set(addrs)) != len(addrs):
        raise ConfigError(f'{where}: two hosts share an address ({addrs})')
    for key in [*spacecraft, UNIVERSE]:
        on = [h.name for h in hosts if key in h.runs]
        what = 'the universe (link delay, recorder)' if key == UNIVERSE else f'spacecraft {key}'
        if len(on) != 1:
            raise ConfigError(f'{where}: {what} must run on exactly one host, got '
                              f'{on or "none"}')
    extra = sorted({r for h in hosts for r in h.runs} - {*spacecraft, UNIVERSE})
    if extra:
        raise ConfigError(f'{where}: spacecraft {extra} are not in this run ({spacecraft})')
    coord = _coordinator(doc.get('coordinator'), f'{where}: coordinator', base)
    joining = [h.name for h in hosts if h.launcher == 'join']
    if joining and coord is None:
        raise ConfigError(f'{where}: hosts {joining} join the run (launcher: join, or ssh with '
                          'join: true): the plan needs coordinator: {address, port, key_file}')
    return HostPlan(hosts, dom, source, coordinator=coord)


def _coordinator(v: Any, where: str, base: Path) -> Coordinator | None:
    if v is None:
        return None
    if not isinstance(v, Mapping) or not {'address', 'port', 'key_file'} <= set(v) <= \
            {'address', 'port', 'key_file', 'timeout_s'}:
        raise ConfigError(f'{where}: a mapping {{address, port, key_file[, timeout_s]}}, got {v!r}')
    t = v.get('timeout_s', 120.0)
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 < t <= 86400:
        raise ConfigError(f'{where}.timeout_s: seconds the start waits for joining hosts '
                          f'(> 0, at most 86400), got {t!r}')
    port = v['port']
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ConfigError(f'{where}.port: a TCP port 1-65535, got {port!r}')
    from gw_dynamics.runner.join import read_key
    key_file = _file(v['key_file'], base, f'{where}.key_file', 'the join key file')
    read_key(key_file)                   # readable and long enough, or a ConfigError
    return Coordinator(_address(v['address'], f'{where}.address'), port, key_file, float(t))


def load_plan(path: Path, spacecraft: list[str]) -> HostPlan:
    from gw_dynamics.framework.params import load_yaml_file
    return parse_plan(load_yaml_file(path, 'the host plan'), spacecraft, str(Path(path)))


def fastdds_profile(host: Host, peers: list[str]) -> str:
    """The Fast DDS participant profile of one host (default profile of every participant
    its processes create): UDPv4 on the host's own address only, no shared memory, unicast
    discovery through the other hosts' addresses (and its own, for its other processes)."""
    def loc(a: str, indent: str) -> str:
        return (f'{indent}<locator><udpv4><address>{a}</address></udpv4></locator>\n')
    peers_xml = ''.join(loc(a, '            ') for a in [host.address, *peers])
    return f'''<?xml version="1.0" encoding="UTF-8" ?>
<!-- gw-pointing: the Fast DDS profile of host {host.name} ({host.address}), generated by
     gw_dynamics.runner.hosts for a run over hosts (run.sh with a host plan); every participant of its processes
     uses it (FASTRTPS_DEFAULT_PROFILES_FILE, ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>gw_udp_{host.name}</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>{host.address}</address></interfaceWhiteList>
        <maxInitialPeersRange>16</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="gw_host_{host.name}" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>gw_udp_{host.name}</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
{loc(host.address, '            ')}          </metatrafficUnicastLocatorList>
          <initialPeersList>
{peers_xml}          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
{loc(host.address, '          ')}        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
'''
