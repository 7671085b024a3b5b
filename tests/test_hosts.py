"""A run split over hosts, for real, on one machine: scripts/netns_run.sh puts the universe
(link delay, recorder) and each spacecraft in a network namespace of its own, joined by a
bridge; the processes discover each other by unicast peers (Fast DDS profiles, no shared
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
                                        re.fullmatch(rf'{tag}(u|a|b|c|br)', x)})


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


def test_a_host_whose_link_goes_down_stops_the_run_named_and_the_bag_reads(tmp_path):
    # long enough that the run cannot end before the cut stalls it, whatever the machine's pace
    r = run(tmp_path / 'cut', '--scenario', 'smoke', '--duration', '600', '--no-report',
            '--cut-host', 'b', '--cut-at-s', '30', script='netns_run.sh', timeout=600)
    assert r.returncode == 1, r.stderr[-3000:]
    s = r.summary
    assert s['status'] == 'failed' and s['steps_done'] < s['n_steps']
    first = s['errors'][0]
    assert re.match(r'host sc_b \(10\.231\.\d+\.3\) is lost: its network link eth0 ', first), s['errors']
    assert '/sc_b/plant' in first
    # the other hosts' nodes are named with their host when they report what they waited on
    assert any(re.match(r'/sc_[ac]/\w+ \(host sc_[ac], 10\.231\.', e) for e in s['errors'][1:])
    # every host's shards merged into a bag that reads, B's own topics up to the cut at least
    bag = r.bag()
    assert max(bag.history('/sc_b/plant/truth').steps) >= 300
    assert max(bag.history('/sc_a/plant/truth').steps) >= 300
    assert s['bag']['truncated_shards'] == []
    assert _left_of(s) == []


def test_added_latency_needs_netem_and_a_kernel_without_it_is_told(tmp_path):
    """With `tc netem` (sch_netem) the run with 5 ms on every link gives the same bag as
    without; on a kernel without it the script says so and starts nothing (exit 2)."""
    probe = f'gwnetem{os.getpid()}'
    subprocess.run(['ip', 'netns', 'add', probe], check=True)
    try:
        subprocess.run(['ip', '-n', probe, 'link', 'set', 'lo', 'up'], check=True)
        has_netem = subprocess.run(['ip', 'netns', 'exec', probe, 'tc', 'qdisc', 'add', 'dev', 'lo',
                                    'root', 'netem', 'delay', '5ms'], capture_output=True).returncode == 0
    finally:
        subprocess.run(['ip', 'netns', 'del', probe])
    r = run(tmp_path / 'lat', '--scenario', 'smoke', '--duration', '20', '--no-report',
            '--latency-ms', '5', script='netns_run.sh', timeout=600)
    if not has_netem:
        # found out before any network is made
        assert r.returncode == 2 and 'no sch_netem' in r.stderr, r.stderr[-2000:]
        assert not (tmp_path / 'lat').exists() and not (tmp_path / 'lat.netns.json').exists()
        pytest.skip('this kernel has no sch_netem: the latency run itself cannot be tried here')
    r.check_ok()
    assert _left_of(r.summary) == []
    plain = run(tmp_path / 'plain', '--scenario', 'smoke', '--duration', '20', '--no-report',
                script='netns_run.sh', timeout=600).check_ok()
    a, b = r.bag().payloads(), plain.bag().payloads()
    assert [t for t in a if t != '/gw/status' and a[t] != b[t]] == []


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
