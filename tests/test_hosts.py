"""A run split over hosts, for real, on one machine: scripts/netns_run.sh puts the universe
(link delay, recorder) and each spacecraft in a network namespace of its own, joined by a
bridge (or a user-space wire that adds latency); the processes discover each other by unicast peers (Fast DDS profiles, no shared
memory) and talk over that network only. The merged bag equals the single-host run's; a
host whose link goes down stops the run with that host named, and its bag still reads;
everything the script made is removed. Needs root (CI is root) and network namespaces."""
import json
import os
import re
import subprocess

import pytest

from gwtest.runner import REPO, run


def _why_not() -> str | None:
    if os.geteuid() != 0:
        return 'network namespaces need root'
    r = subprocess.run(['ip', 'netns', 'add', f'gwtestprobe{os.getpid()}'], capture_output=True,
                       text=True)
    if r.returncode != 0:
        return f'cannot create a network namespace here: {r.stderr.strip()}'
    subprocess.run(['ip', 'netns', 'del', f'gwtestprobe{os.getpid()}'], capture_output=True)
    return None


WHY = _why_not()
pytestmark = pytest.mark.skipif(WHY is not None, reason=WHY or '')


def _left_of(summary: dict) -> list[str]:
    """What is left of the network a netns run made (its namespaces, their links and the
    bridge, named after the run's tag), from the hosts its summary lists."""
    names = [h['target'] for h in summary['hosts']['hosts']]
    tag = names[0].split('_')[0]
    ns = {line.split()[0] for line in subprocess.run(['ip', 'netns', 'list'], capture_output=True,
                                                     text=True).stdout.splitlines() if line.strip()}
    links = set(re.findall(r'^\d+: ([\w-]+)[@:]', subprocess.run(
        ['ip', '-o', 'link', 'show'], capture_output=True, text=True).stdout, re.M))
    return sorted((ns & set(names)) | {x for x in links if x.startswith(tag) and
                                        re.fullmatch(rf'{tag}(u|a|b|c|o|br)', x)})


@pytest.fixture(scope='module')
def split_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('hosts') / 'run'
    r = run(out, '--scenario', 'smoke', '--duration', '30', '--no-report', script='netns_run.sh',
            timeout=600)
    return r, _left_of(r.summary)


def test_the_split_run_is_the_single_host_runs_bag(split_run, tmp_path):
    r, left = split_run
    r.check_ok()
    one = run(tmp_path / 'one', '--scenario', 'smoke', '--duration', '30', '--no-report').check_ok()
    got, want = r.bag().payloads(), one.bag().payloads()
    assert sorted(got) == sorted(want)
    # every topic bit for bit (/gw/status carries each run's own id)
    assert [t for t in want if t != '/gw/status' and got[t] != want[t]] == []
    assert len(got['/gw/status']) == len(want['/gw/status'])
    s = r.summary
    assert [(h['name'], h['runs'], h['launcher']) for h in s['hosts']['hosts']] == [
        ('universe', ['universe'], 'netns'), ('sc_a', ['a'], 'netns'), ('sc_b', ['b'], 'netns'),
        ('sc_c', ['c'], 'netns')]
    assert all(h['address'].startswith('10.231.') for h in s['hosts']['hosts'])
    assert {n['node']: n['host'] for n in s['nodes']}['/sc_b/navigation'] == 'sc_b'
    assert {n['node']: n['host'] for n in s['nodes']}['/link_delay'] == 'universe'
    # the discovery configuration is in the run directory and the bag
    from gw_dynamics.bag.shards import read_metadata
    meta = json.loads(read_metadata(r.bag_dir, 'gw_pointing.hosts')['json'])
    assert sorted(meta['fastdds_profiles']) == ['sc_a', 'sc_b', 'sc_c', 'universe']
    xml = (r.dir / '.run' / 'fastdds' / 'sc_b.xml').read_text()
    assert xml == meta['fastdds_profiles']['sc_b']
    assert '<useBuiltinTransports>false</useBuiltinTransports>' in xml
    # nothing of the network is left
    assert left == []
    assert not r.dir.with_name('run.netns.json').exists()


# (the wire's side of a link that goes down, its packets dropped and counted, is
# gw_dynamics/test/test_netwire.py's)
@pytest.mark.parametrize('link', [[], ['--ssh', 'b'], ['--join', 'b']], ids=['bridge', 'ssh', 'join'])
def test_a_host_whose_link_goes_down_stops_the_run_named_and_the_bag_reads(tmp_path, link):
    if '--ssh' in link and _no_sshd():
        pytest.skip(f'the ssh launcher test: {_no_sshd()}')
    # long enough that the run cannot end before the cut stalls it, whatever the machine's pace
    r = run(tmp_path / 'cut', '--scenario', 'smoke', '--duration', '600', '--no-report',
            '--cut-host', 'b', '--cut-at-s', '30', *link, script='netns_run.sh', timeout=600)
    assert r.returncode == 1, r.stderr[-3000:]
    s = r.summary
    assert s['status'] == 'failed' and s['steps_done'] < s['n_steps']
    first = s['errors'][0]
    why = (r'ssh root@10\.231\.\d+\.3 does not answer' if '--ssh' in link else
           r'its agent was not heard for \d+ s' if '--join' in link else r'its network link eth0 ')
    assert re.match(r'host sc_b \(10\.231\.\d+\.3\) is lost: ' + why, first), s['errors']
    assert '/sc_b/plant' in first
    # the other hosts' nodes are named with their host when they report what they waited on
    assert any(re.match(r'/sc_[ac]/\w+ \(host sc_[ac], 10\.231\.', e) for e in s['errors'][1:])
    # every host's shards merged into a bag that reads, B's own topics up to the cut at least
    bag = r.bag()
    if '--join' in link:
        # B shares no file system: its shards stay on B, which says where, and the run says
        # they are missing
        assert 'host sc_b: its files could not be collected' in ' '.join(s['errors'])
        assert 'this host\'s files are kept in' in r.stderr
        assert '/sc_b/plant/truth' not in bag.topics()
        assert sorted(p.name for p in (r.dir / '.shards').glob('sc_a*.mcap'))   # kept for it
    else:
        assert max(bag.history('/sc_b/plant/truth').steps) >= 300
    assert max(bag.history('/sc_a/plant/truth').steps) >= 300
    assert s['bag']['truncated_shards'] == []
    assert _left_of(s) == []


def test_hosts_joined_by_a_wire_with_5_ms_latency_give_the_same_bag(split_run, tmp_path):
    """--latency-ms: the hosts talk through the user-space wire (a TUN device per namespace),
    every packet held at least 5 ms one way; the run's bag is the bridge run's."""
    r = run(tmp_path / 'lat', '--scenario', 'smoke', '--duration', '30', '--no-report',
            '--latency-ms', '5', script='netns_run.sh', timeout=600).check_ok()
    a, b = r.bag().payloads(), split_run[0].bag().payloads()
    assert sorted(a) == sorted(b)
    assert [t for t in a if t != '/gw/status' and a[t] != b[t]] == []
    w = json.loads((r.dir / '.run' / 'wire.json').read_text())
    assert w['latency_ms'] == 5.0 and w['hold_min_ms'] >= 5.0 and w['error'] is None
    # every host sent over the wire (DDS discovery and data), nothing was lost on it
    assert set(w['packets_sent']) == {'universe', 'a', 'b', 'c'}
    assert min(w['packets_sent'].values()) > 100
    assert w['delivered'] == sum(w['packets_sent'].values())
    assert w['dropped_link_down'] == w['dropped_unknown_address'] == 0
    assert _left_of(r.summary) == []


def _no_sshd() -> str | None:
    from gw_dynamics.runner.netns_ssh import missing
    return missing()


@pytest.mark.skipif(_no_sshd() is not None, reason=f'the ssh launcher test: {_no_sshd()}')
def test_a_host_reached_by_ssh_runs_its_part_there_and_the_bag_is_the_same(split_run, tmp_path):
    """--ssh b: B's processes are started by the host plan's ssh launcher, through a real
    OpenSSH server in B's namespace (one-run keys, strict host key check), as on a remote
    host; they end at the run's end with their ssh sessions."""
    r = run(tmp_path / 'ssh', '--scenario', 'smoke', '--duration', '30', '--no-report',
            '--ssh', 'b', script='netns_run.sh', timeout=600).check_ok()
    hosts = {h['name']: h for h in r.summary['hosts']['hosts']}
    assert hosts['sc_b']['launcher'] == 'ssh' and hosts['sc_b']['target'].startswith('root@10.231.')
    assert hosts['sc_b']['ssh_config'].endswith('/ssh_b/ssh_config')
    assert hosts['sc_a']['launcher'] == 'netns'
    a, b = r.bag().payloads(), split_run[0].bag().payloads()
    assert sorted(a) == sorted(b)
    assert [t for t in a if t != '/gw/status' and a[t] != b[t]] == []
    # no server, session or node of the run is left, nor any of its network
    assert _left_of(r.summary) == []
    tag = hosts['sc_b']['ssh_config'].split('/')[-3].split('_')[0]
    ps = subprocess.run(['ps', '-eo', 'args'], capture_output=True, text=True).stdout
    assert [p for p in ps.splitlines() if f'/{tag}_' in p and 'sshd' in p] == []


def test_a_host_that_joins_by_its_agent_shares_nothing_but_the_network(split_run, tmp_path):
    """--join b: B's part is started by its own agent (scripts/host.sh --join) in B's
    namespace, where the run directory is a private empty tmpfs: B's processes get the run's
    inputs, send progress and logs over the network while they run, and their shards at the
    end; the bag is the bridge run's."""
    r = run(tmp_path / 'join', '--scenario', 'smoke', '--duration', '30', '--no-report',
            '--join', 'b', script='netns_run.sh', timeout=600).check_ok()
    hosts = {h['name']: h for h in r.summary['hosts']['hosts']}
    assert hosts['sc_b']['launcher'] == 'join'
    joined = r.summary['hosts']['joined']['sc_b']
    assert joined['lost'] is None and joined['files_collected'] >= 1
    # B's files were written where the coordinator cannot see them, and came back
    assert joined['workdir'] == str(r.dir / 'agent_sc_b') and not (r.dir / 'agent_sc_b').exists()
    assert '[sc_b.plant]: start gate open' in (r.dir / 'logs' / 'sc_b.log').read_text()
    a, b = r.bag().payloads(), split_run[0].bag().payloads()
    assert sorted(a) == sorted(b)
    assert [t for t in a if t != '/gw/status' and a[t] != b[t]] == []
    assert _left_of(r.summary) == []


@pytest.mark.skipif(_no_sshd() is not None, reason=f'the ssh launcher test: {_no_sshd()}')
def test_a_host_whose_agent_ssh_starts_shares_nothing_but_the_network(split_run, tmp_path):
    """--ssh-join b (launcher {ssh: DEST, join: true}): the coordinator starts B's agent
    through the real OpenSSH server in B's namespace, whose sessions see the run directory
    as an empty private tmpfs: B's inputs, progress and shards travel over the network; the
    key goes on the agent's input; the bag is the bridge run's; nothing is left."""
    r = run(tmp_path / 'sshjoin', '--scenario', 'smoke', '--duration', '30', '--no-report',
            '--ssh-join', 'b', script='netns_run.sh', timeout=600).check_ok()
    hosts = {h['name']: h for h in r.summary['hosts']['hosts']}
    assert (hosts['sc_b']['launcher'], hosts['sc_b']['started_by']) == ('join', 'ssh')
    assert hosts['sc_b']['target'].startswith('root@10.231.')
    joined = r.summary['hosts']['joined']['sc_b']
    assert joined['lost'] is None and joined['files_collected'] >= 1
    assert joined['agent_exit_over_ssh'] == 0
    # its work directory was made inside the hidden run directory: not here
    assert joined['workdir'].startswith(str(r.dir / 'gw_join_sc_b_'))
    assert not list(r.dir.glob('gw_join_*'))
    agent_log = (r.dir / 'logs' / 'agent_sc_b.log').read_text()
    assert 'joined the run of 10.231.' in agent_log
    assert '[sc_b.plant]: start gate open' in (r.dir / 'logs' / 'sc_b.log').read_text()
    a, b = r.bag().payloads(), split_run[0].bag().payloads()
    assert sorted(a) == sorted(b)
    assert [t for t in a if t != '/gw/status' and a[t] != b[t]] == []
    assert _left_of(r.summary) == []
    subnet = hosts['sc_b']['address'].rsplit('.', 1)[0] + '.'     # no agent of this run is left
    ps = subprocess.run(['ps', '-eo', 'args'], capture_output=True, text=True).stdout
    assert [p for p in ps.splitlines() if f'--join {subnet}' in p] == []   # ssh and agent


def test_a_joining_host_that_never_comes_is_named_and_nothing_starts(tmp_path):
    from gw_dynamics.runner.join import make_key
    make_key(tmp_path / 'join.key')
    plan = tmp_path / 'hosts.yaml'
    plan.write_text(f"""coordinator: {{address: 127.0.0.1, port: {_free_port()}, key_file: {tmp_path / 'join.key'},
              timeout_s: 2}}
hosts:
  universe: {{address: 127.0.0.1, runs: [universe, a, c]}}
  sc_b: {{address: 127.0.0.2, runs: [b], launcher: join}}
""")
    r = subprocess.run([str(REPO / 'scripts' / 'run.sh'), '--scenario', 'smoke', '--hosts', str(plan),
                        '--out', str(tmp_path / 'x')], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr[-2000:]
    assert re.search(r'host sc_b did not join within 2 s \(start `scripts/host.sh --join '
                     r'127\.0\.0\.1:\d+ --host NAME --key-file FILE` there\); nothing was started',
                     r.stderr), r.stderr[-2000:]
    assert not (tmp_path / 'x' / 'logs').exists() or not any((tmp_path / 'x' / 'logs').glob('*.log'))


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_a_host_plan_is_checked_before_anything_starts(tmp_path):
    bad = tmp_path / 'hosts.yaml'
    bad.write_text('hosts:\n  u: {address: 10.231.250.1, runs: [universe]}\n'
                   '  a: {address: 10.231.250.2, runs: [a]}\n')
    r = subprocess.run([str(REPO / 'scripts' / 'run.sh'), '--scenario', 'smoke', '--hosts', str(bad),
                        '--out', str(tmp_path / 'x')], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and 'spacecraft b must run on exactly one host' in r.stderr, r.stderr
    assert not (tmp_path / 'x').exists()
    r = subprocess.run([str(REPO / 'scripts' / 'run.sh'), '--scenario', 'smoke', '--hosts', str(bad),
                        '--spacecraft', 'a', '--layout', 'composed', '--out', str(tmp_path / 'y')],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and 'composed layout' in r.stderr, r.stderr
    assert not (tmp_path / 'y').exists()
    # the live view runs on the universe's host, started from here: not on one that joins
    from gw_dynamics.runner.join import make_key
    make_key(tmp_path / 'join.key')
    joins = tmp_path / 'joins.yaml'
    joins.write_text(f'coordinator: {{address: 127.0.0.1, port: {_free_port()}, '
                     f'key_file: {tmp_path / "join.key"}}}\nhosts:\n'
                     '  u: {address: 127.0.0.1, runs: [universe], launcher: join}\n'
                     '  a: {address: 127.0.0.2, runs: [a, b, c]}\n')
    r = subprocess.run([str(REPO / 'scripts' / 'run.sh'), '--scenario', 'smoke', '--hosts',
                        str(joins), '--foxglove', '--out', str(tmp_path / 'z')],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "runs on the universe's host (u)" in r.stderr, r.stderr
    assert not (tmp_path / 'z').exists()


def test_a_netns_hosts_reachability_is_its_link_state():
    from gw_dynamics.runner.hosts import Host
    ns, v = f'gwtest{os.getpid()}_r', f'gwt{os.getpid()}r'
    subprocess.run(['ip', 'netns', 'add', ns], check=True)
    try:
        subprocess.run(['ip', 'link', 'add', v, 'type', 'veth', 'peer', 'name', 'eth0', 'netns', ns],
                       check=True)
        subprocess.run(['ip', '-n', ns, 'addr', 'add', '10.231.251.2/24', 'dev', 'eth0'], check=True)
        subprocess.run(['ip', '-n', ns, 'link', 'set', 'eth0', 'up'], check=True)
        subprocess.run(['ip', 'link', 'set', v, 'up'], check=True)
        h = Host('sc_a', '10.231.251.2', ('a',), 'netns', ns)
        assert h.unreachable() is None
        subprocess.run(['ip', '-n', ns, 'link', 'set', 'eth0', 'down'], check=True)
        assert h.unreachable() == 'its network link eth0 (10.231.251.2) is down'
        subprocess.run(['ip', '-n', ns, 'link', 'set', 'eth0', 'up'], check=True)
        subprocess.run(['ip', 'link', 'set', v, 'down'], check=True)      # the far end: no carrier
        assert h.unreachable() == 'its network link eth0 (10.231.251.2) is down'
        assert Host('sc_b', '10.231.251.3', ('b',), 'netns', ns).unreachable() == \
            f'no interface of namespace {ns} has 10.231.251.3'
    finally:
        subprocess.run(['ip', 'netns', 'del', ns])
        subprocess.run(['ip', 'link', 'del', v], capture_output=True)
    assert Host('sc_a', '10.231.251.2', ('a',), 'netns', ns).unreachable().startswith(
        f'its namespace {ns} is gone')


def test_a_run_over_hosts_is_served_live_from_the_universes_host(split_run, tmp_path):
    """--foxglove with --hosts: the bridge runs in the universe's namespace with its DDS
    profile (unicast peers, no shared memory), so it hears the spacecraft only over the
    network; a viewer in the root namespace (the protocol's own npm client) decodes A's
    navigation solution from it; the bag is the split run's without the server."""
    import shutil
    import socket
    import time
    from gwtest.runner import finish, start
    client = REPO / 'tests' / 'foxglove_client'
    if shutil.which('node') is None or not (client / 'node_modules').is_dir():
        pytest.fail('the Foxglove test client needs node and tests/foxglove_client/node_modules '
                    '(scripts/bootstrap.sh installs it with npm ci)')
    r, _ = split_run
    out = tmp_path / 'live'
    port = 8765                      # inside the universe's own namespace: free there
    t0 = time.monotonic()
    proc = start(out, '--scenario', 'smoke', '--duration', '30', '--realtime', '--no-report',
                 '--foxglove', str(port), script='netns_run.sh')
    state = out.with_name('live.netns.json')
    addr = None
    while time.monotonic() - t0 < 180 and proc.poll() is None:
        try:
            addr = addr or json.loads(state.read_text())['hosts']['universe']['address']
            socket.create_connection((addr, port), timeout=1.0).close()
            break
        except (OSError, ValueError, KeyError):
            time.sleep(0.3)
    else:
        raise AssertionError(f'no live view on {addr}:{port}: {proc.stderr.read()[-3000:]}'
                             if proc.poll() is not None else f'no live view on {addr}:{port}')
    got = subprocess.run(['node', str(client / 'client.mjs'), f'{addr}:{port}',
                          '/sc_a/navigation/solution', '10', '60000'], capture_output=True,
                         text=True, timeout=120, cwd=client)
    live = finish(proc, out, t0, timeout=600).check_ok()
    assert got.returncode == 0, (got.stdout[-2000:], got.stderr[-2000:])
    c = json.loads(got.stdout.strip().splitlines()[-1])
    assert c['schemaName'] == 'gw_msgs/msg/NavSolution' and len(c['steps']) == 10
    assert all(b > a for a, b in zip(c['steps'], c['steps'][1:]))
    assert {'/sc_b/plant/truth', '/sc_c/navigation/solution'} <= set(c['advertised'])
    f = live.summary['foxglove']
    assert 'error' not in f and f['url'] == f'ws://0.0.0.0:{port}', f
    assert f['viewers']['clients'][0]['sent'] >= 10
    assert f['streams']['/sc_a/navigation/solution']['sent'] >= 10
    got_bag, want = live.bag().payloads(), r.bag().payloads()
    assert sorted(got_bag) == sorted(want)
    assert [t for t in want if t != '/gw/status' and got_bag[t] != want[t]] == []
