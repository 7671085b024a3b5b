"""The host plan of a run split over hosts (gw_dynamics.runner.hosts): parsed and checked,
each host's Fast DDS profile (unicast peers, its own address only, no shared memory) and
the command that starts a process on it."""
import re
import xml.etree.ElementTree as ET

import pytest

from gw_dynamics.framework.params import ConfigError
from gw_dynamics.runner import hosts as H

PLAN = {'domain_id': 17, 'hosts': {
    'universe': {'address': '10.231.7.1', 'runs': ['universe']},
    'sc_a': {'address': '10.231.7.2', 'runs': ['a'], 'launcher': {'netns': 'gw_a'}},
    'sc_bc': {'address': '10.231.7.3', 'runs': ['b', 'c'], 'launcher': {'ssh': 'gw@bench-b'}}}}


def plan(**hosts):
    return {'hosts': dict(PLAN['hosts'], **hosts)}


def test_a_plan_places_every_spacecraft_and_the_universe_once():
    p = H.parse_plan(PLAN, ['a', 'b', 'c'], 'hosts.yaml')
    assert p.domain_id == 17
    assert [(h.name, h.launcher, h.target) for h in p.hosts] == [
        ('universe', 'local', ''), ('sc_a', 'netns', 'gw_a'), ('sc_bc', 'ssh', 'gw@bench-b')]
    assert p.host_of('a').name == 'sc_a' and p.host_of('c').name == 'sc_bc'
    assert p.host_of(None).name == 'universe'
    assert p.describe()['hosts'][1] == {'name': 'sc_a', 'address': '10.231.7.2', 'runs': ['a'],
                                        'launcher': 'netns', 'target': 'gw_a'}


@pytest.mark.parametrize('doc, message', [
    ({'hosts': {}}, 'a mapping with hosts'),
    (dict(PLAN, extra=1), "unknown keys ['extra']"),
    (dict(PLAN, domain_id=300), 'domain_id must be an integer 0-232'),
    (plan(sc_a={'address': '10.231.7.9', 'runs': ['a'], 'launcher': 'telnet'}),
     'hosts.sc_a.launcher: local, join, {netns: NAME}, {ssh: [USER@]HOST[, config: FILE]}'),
    (plan(sc_a={'address': '10.231.7.9', 'runs': ['a'], 'launcher': {'netns': 'x', 'config': 'y'}}),
     'hosts.sc_a.launcher: local, join, {netns: NAME}, {ssh'),
    (plan(sc_a={'address': '10.231.7.9', 'runs': ['a'],
                'launcher': {'ssh': 'gw@x', 'config': '/nonexistent/ssh_config'}}),
     "hosts.sc_a.launcher.config: an ssh client configuration file, got '/nonexistent/ssh_config'"),
    (plan(sc_a={'address': '10.231.7.300', 'runs': ['a']}), 'hosts.sc_a.address: an IPv4 address'),
    (plan(sc_a={'address': '239.255.0.1', 'runs': ['a']}), 'a unicast address'),
    (plan(sc_a={'address': '10.231.7.1', 'runs': ['a']}), 'two hosts share an address'),
    (plan(sc_a={'address': '10.231.7.2', 'runs': ['d']}), 'hosts.sc_a.runs: a list of spacecraft'),
    (plan(sc_a={'address': '10.231.7.2', 'runs': ['a'], 'cpus': 2}), "unknown keys ['cpus']"),
    (plan(sc_a={'address': '10.231.7.2', 'runs': ['b']}), 'spacecraft a must run on exactly one host'),
    (plan(sc_x={'address': '10.231.7.4', 'runs': ['universe']}), 'the universe (link delay, recorder) '
     "must run on exactly one host, got ['universe', 'sc_x']"),
])
def test_a_bad_plan_is_named(doc, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        H.parse_plan(doc, ['a', 'b', 'c'], 'hosts.yaml')


def test_a_plan_with_spacecraft_the_run_does_not_have_is_refused():
    with pytest.raises(ConfigError, match=re.escape("spacecraft ['b', 'c'] are not in this run")):
        H.parse_plan(PLAN, ['a'], 'hosts.yaml')


def test_the_profile_binds_the_host_and_discovers_by_unicast_peers_without_shared_memory():
    p = H.parse_plan(PLAN, ['a', 'b', 'c'])
    h = p.hosts[1]
    root = ET.fromstring(H.fastdds_profile(h, ['10.231.7.1', '10.231.7.3']))
    ns = {'d': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    part = root.find('d:profiles/d:participant', ns)
    assert part.get('is_default_profile') == 'true'
    rtps = part.find('d:rtps', ns)
    assert rtps.find('d:useBuiltinTransports', ns).text == 'false'       # no shared memory
    tid = rtps.find('d:userTransports/d:transport_id', ns).text
    desc = root.find('d:profiles/d:transport_descriptors/d:transport_descriptor', ns)
    assert desc.find('d:transport_id', ns).text == tid and desc.find('d:type', ns).text == 'UDPv4'
    assert [a.text for a in desc.findall('d:interfaceWhiteList/d:address', ns)] == ['10.231.7.2']

    def addresses(path):
        return [a.text for a in rtps.findall(path + '/d:locator/d:udpv4/d:address', ns)]
    assert addresses('d:builtin/d:initialPeersList') == ['10.231.7.2', '10.231.7.1', '10.231.7.3']
    # its own unicast locators only: no multicast discovery locator
    assert addresses('d:builtin/d:metatrafficUnicastLocatorList') == ['10.231.7.2']
    assert rtps.find('d:builtin/d:metatrafficMulticastLocatorList', ns) is None
    assert addresses('d:defaultUnicastLocatorList') == ['10.231.7.2']


def test_profiles_are_written_per_host_and_recorded(tmp_path):
    import json
    p = H.parse_plan(PLAN, ['a', 'b', 'c'], 'hosts.yaml')
    paths = p.write_profiles(tmp_path)
    assert sorted(paths) == ['sc_a', 'sc_bc', 'universe']
    assert paths['sc_a'] == tmp_path / '.run' / 'fastdds' / 'sc_a.xml'
    assert '10.231.7.2' in paths['sc_a'].read_text()
    meta = json.loads(p.metadata()['json'])
    assert meta['fastdds_profiles']['sc_bc'] == paths['sc_bc'].read_text()
    assert [h['name'] for h in meta['hosts']] == ['universe', 'sc_a', 'sc_bc']


def test_each_launcher_starts_the_command_on_its_host():
    p = H.parse_plan(PLAN, ['a', 'b', 'c'])
    cmd = ['/repo/lib/gw_composed', '--spec', '/run/.run/launch_sc_a.json']
    env = {'PATH': '/usr/bin', 'ROS_DOMAIN_ID': '17', 'FASTRTPS_DEFAULT_PROFILES_FILE': '/run/x y.xml',
           'HOME': '/root'}
    assert p.hosts[0].command(cmd, env, env) == cmd
    assert p.hosts[1].command(cmd, env, env) == ['ip', 'netns', 'exec', 'gw_a', *cmd]
    ssh = p.hosts[2].command(cmd, env, env)
    assert ssh[:5] == ['ssh', '-o', 'BatchMode=yes', '-tt', 'gw@bench-b']
    # ssh passes no environment: the run's is set there (quoted), the rest is not sent
    assert ssh[5] == ("exec env PATH=/usr/bin ROS_DOMAIN_ID=17 "
                      "'FASTRTPS_DEFAULT_PROFILES_FILE=/run/x y.xml' "
                      "/repo/lib/gw_composed --spec /run/.run/launch_sc_a.json")
    assert p.hosts[0].unreachable() is None


def test_an_ssh_host_may_name_its_client_configuration(tmp_path):
    cfg = tmp_path / 'ssh_config'
    cfg.write_text('Host bench-b\n  Port 2222\n')
    doc = plan(sc_bc={'address': '10.231.7.3', 'runs': ['b', 'c'],
                      'launcher': {'ssh': 'gw@bench-b', 'config': str(cfg)}})
    h = H.parse_plan(doc, ['a', 'b', 'c']).hosts[2]
    assert h.command(['true'], {}, {})[:6] == ['ssh', '-F', str(cfg), '-o', 'BatchMode=yes', '-tt']
    assert H.parse_plan(doc, ['a', 'b', 'c']).describe()['hosts'][2]['ssh_config'] == str(cfg)


def test_a_plan_with_joining_hosts_names_its_coordinator(tmp_path):
    from gw_dynamics.runner.join import make_key
    key = tmp_path / 'join.key'
    make_key(key)
    doc = plan(sc_bc={'address': '10.231.7.3', 'runs': ['b', 'c'], 'launcher': 'join'})
    with pytest.raises(ConfigError, match=re.escape("hosts ['sc_bc'] join the run (launcher: join, or ssh with join: true): "
                                                    'the plan needs coordinator')):
        H.parse_plan(doc, ['a', 'b', 'c'])
    coord = {'address': '10.231.7.1', 'port': 7447, 'key_file': str(key)}
    p = H.parse_plan({**doc, 'coordinator': coord}, ['a', 'b', 'c'])
    assert [h.name for h in p.joining()] == ['sc_bc']
    assert p.coordinator == H.Coordinator('10.231.7.1', 7447, str(key.resolve()), 120.0)
    assert p.describe()['coordinator'] == {'address': '10.231.7.1', 'port': 7447, 'timeout_s': 120.0}
    with pytest.raises(ValueError, match='starts its processes itself'):
        p.hosts[2].command(['true'], {}, {})
    for bad, message in (({**coord, 'port': 0}, 'coordinator.port: a TCP port'),
                         ({**coord, 'timeout_s': -1}, 'coordinator.timeout_s'),
                         ({**coord, 'key_file': str(tmp_path / 'none')}, 'the join key file'),
                         ({'address': '10.231.7.1'}, 'a mapping {address, port, key_file')):
        with pytest.raises(ConfigError, match=re.escape(message)):
            H.parse_plan({**doc, 'coordinator': bad}, ['a', 'b', 'c'])


def test_files_a_plan_names_are_relative_to_the_plan_and_checked(tmp_path):
    from gw_dynamics.runner.join import make_key
    (tmp_path / 'keys').mkdir()
    make_key(tmp_path / 'keys' / 'join.key')
    (tmp_path / 'ssh_config').write_text('Host *\n')
    doc = plan(sc_a={'address': '10.231.7.2', 'runs': ['a'],
                     'launcher': {'config': 'ssh_config', 'ssh': 'gw@bench-a'}},   # any key order
               sc_bc={'address': '10.231.7.3', 'runs': ['b', 'c'], 'launcher': 'join'})
    doc['coordinator'] = {'address': '10.231.7.1', 'port': 7447, 'key_file': 'keys/join.key'}
    p = H.parse_plan(doc, ['a', 'b', 'c'], str(tmp_path / 'hosts.yaml'))
    assert p.coordinator.key_file == str(tmp_path / 'keys' / 'join.key')
    assert p.hosts[1].ssh_config == str(tmp_path / 'ssh_config')
    doc['coordinator']['key_file'] = 5
    with pytest.raises(ConfigError, match=re.escape('coordinator.key_file: the join key file (a file name), got 5')):
        H.parse_plan(doc, ['a', 'b', 'c'], str(tmp_path / 'hosts.yaml'))


def test_an_ssh_host_whose_cpu_cannot_run_the_forced_kernels_says_so(tmp_path, monkeypatch):
    """OPENBLAS_CORETYPE forced on the coordinator (env.sh pins Haswell's kernels): an ssh
    host checks its CPU before its process starts; lacking a feature, it ends with
    EXIT_CPU and the reason in its log instead of dying of SIGILL in a step. The remote
    words run here through sh on a stand-in cpuinfo."""
    import subprocess
    p = H.parse_plan(PLAN, ['a', 'b', 'c'])
    env = {'PATH': '/usr/bin:/bin', 'OPENBLAS_CORETYPE': 'Haswell'}
    assert H.cpu_check(None) == '' and H.cpu_check('Prescott') == ''
    info = tmp_path / 'cpuinfo'
    monkeypatch.setattr(H, 'CPUINFO', str(info))
    remote = p.hosts[2].command(['echo', 'started'], env, env)[-1]
    assert remote.startswith('for f in avx2 fma; do ') and 'exec env ' in remote
    info.write_text('processor\t: 0\nflags\t\t: fpu sse2 avx avx2\n')
    r = subprocess.run(['sh', '-c', remote], capture_output=True, text=True, timeout=30)
    assert r.returncode == H.EXIT_CPU and r.stdout == ''
    assert "OpenBLAS's Haswell kernels" in r.stderr and 'lacks fma' in r.stderr
    info.write_text('processor\t: 0\nflags\t\t: fpu sse2 avx avx2 fma\n')
    r = subprocess.run(['sh', '-c', remote], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and r.stdout == 'started\n', r.stderr


def test_a_joining_host_may_have_its_agent_started_over_ssh(tmp_path):
    """{ssh: DEST, join: true}: the coordinator starts the host's agent there over ssh; the
    key goes on its standard input (never its command line), nothing else is shared."""
    from gw_dynamics.runner.join import make_key
    make_key(tmp_path / 'join.key')
    coord = {'address': '10.231.7.1', 'port': 7447, 'key_file': str(tmp_path / 'join.key'),
             'timeout_s': 30}
    launcher = {'ssh': 'gw@bench-b', 'join': True, 'repo': '/opt/gw pointing',
                'tmpdir': '/var/tmp/gw_b'}
    doc = {**plan(sc_bc={'address': '10.231.7.3', 'runs': ['b', 'c'], 'launcher': launcher}),
           'coordinator': coord}
    p = H.parse_plan(doc, ['a', 'b', 'c'])
    h = p.hosts[2]
    assert (h.launcher, h.target, h.started_by_ssh) == ('join', 'gw@bench-b', True)
    assert [x.name for x in p.joining()] == ['sc_bc'] and not p.hosts[1].started_by_ssh
    cmd = h.agent_command(p.coordinator, '/work/gw')
    # no terminal, whatever the user's ssh configuration asks (-T wins): it would echo the key
    assert cmd[:7] == ['ssh', '-o', 'BatchMode=yes', '-T', '-o', 'ConnectTimeout=30', 'gw@bench-b']
    assert '-tt' not in cmd
    assert cmd[7] == ("cd '/opt/gw pointing' && exec scripts/host.sh --join 10.231.7.1:7447 "
                      "--host sc_bc --key-file - --timeout 30 --tmpdir /var/tmp/gw_b")
    assert 'join.key' not in ' '.join(cmd)
    # the repository defaults to the coordinator's path, the work directory to the agent's own
    h2 = H.parse_plan({**doc, 'hosts': {**doc['hosts'], 'sc_bc': {
        'address': '10.231.7.3', 'runs': ['b', 'c'], 'launcher': {'ssh': 'gw@bench-b', 'join': True}}}},
        ['a', 'b', 'c']).hosts[2]
    assert h2.agent_command(p.coordinator, '/work/gw', quiet=True)[-1] == (
        'cd /work/gw && exec scripts/host.sh --join 10.231.7.1:7447 --host sc_bc --key-file - '
        '--timeout 30 --quiet')
    assert p.describe()['hosts'][2] == {'name': 'sc_bc', 'address': '10.231.7.3', 'runs': ['b', 'c'],
                                        'launcher': 'join', 'target': 'gw@bench-b',
                                        'started_by': 'ssh', 'repo': '/opt/gw pointing',
                                        'tmpdir': '/var/tmp/gw_b'}
    with pytest.raises(ValueError, match='starts its processes itself'):
        h.command(['true'], {}, {})
    with pytest.raises(ValueError, match='not started over ssh'):
        p.hosts[1].agent_command(p.coordinator, '/work/gw')
    # it joins: the plan needs the coordinator
    with pytest.raises(ConfigError, match=re.escape('join the run (launcher: join, or ssh with join: true)')):
        H.parse_plan({'hosts': doc['hosts']}, ['a', 'b', 'c'])
    for bad in ({'ssh': 'gw@b', 'join': 'yes'}, {'ssh': 'gw@b', 'join': True, 'repo': 'gw'},
                {'ssh': 'gw@b', 'repo': '/gw'}, {'netns': 'gw_b', 'join': True},
                {'ssh': 'gw@b', 'join': True, 'tmpdir': 5}, {'ssh': 'gw@b', 'join': 1},
                {'ssh': 'gw@b', 'join': True, 'workdir': '/w'}):
        with pytest.raises(ConfigError, match=re.escape('{ssh: [USER@]HOST, join: true')):
            H.parse_plan({**doc, 'hosts': {**doc['hosts'], 'sc_bc': {
                'address': '10.231.7.3', 'runs': ['b', 'c'], 'launcher': bad}}}, ['a', 'b', 'c'])
