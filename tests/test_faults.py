"""Faults on purpose, end to end through scripts/run.sh: the `faults` scenario injects star
tracker faults (outage, frozen, bias jump, noise x10), GRS channel faults (TM2 dropout, TM1
saturated), a MOSA angle sensor dropout, a PAAM jammed, a thruster stuck open and B's beam to A cut, all
seen by spacecraft A, one after the other (the truth's schedule); the on-board FDIR finds
each from what navigation sees, within its detection latency, excludes or isolates what it
must (DFACS re-allocating on the other thrusters), and recovers; the attitude estimate never
follows the faulty tracker; B and C raise nothing but A's beam lost while A's pointing
settles after its thruster fault (a consequence); the bag holds the events and the
schedule; the kernel gives the same bytes.
`--faults FILE` adds a schedule to any scenario, a bad one is exit 2 before anything
starts. A killed navigation or DFACS process (one process per node) is restarted, rebuilds
its state from its checkpoint and the bag is the unkilled run's."""
import json
import subprocess

import pytest

from gwtest.bagview import text
from gwtest.checks import per_step_topics
from gwtest.kernel import kernel_payloads
from gwtest.runner import REPO, replay, run

DURATION_S = 1200.0
# the check that finds each kind, its latency bound (from the fault's start) and the action
EXPECTED = {'outage': ('flagged_invalid', 0.0, 'coast'),
            'frozen': ('frozen', 0.2, 'exclude'),          # its third identical sample
            'bias': ('innovation_mean', 3.0, 'exclude'),   # 30 urad: ~17 samples of the window
            'noise': ('innovation_variance', 2.0, 'exclude'),
            'dropout': ('flagged_invalid', 0.0, 'coast'),        # MOSA angle, GRS channel
            'saturation': ('at_range_limit', 0.0, 'exclude'),    # a GRS channel at full scale
            # the cut beam reaches A one light time (~10 s) later, then 1 s without it
            'interrupted': ('beam_lost', 12.0, 'attitude_pointing'),
            # the residual's jump for 2 s, the window half past the fault
            'stuck_on': ('force_signature', 6.0, 'reallocate'),
            # its readback off its command for 3 samples (6 sigma: ~90 sigma here)
            'stuck': ('command_response', 0.3, 'none')}


@pytest.fixture(scope='module')
def faults_run(gw_run):
    return gw_run('--scenario', 'faults', timeout=900)


def test_every_fault_is_detected_within_its_latency_and_recovered(faults_run):
    f = faults_run.summary['faults']
    assert [x['name'] for x in f['injected']] == [
        'grs_tm2_dropout', 'link_cut', 'st_outage', 'st_frozen', 'st_bias', 'paam_stuck',
        'st_noise', 'grs_tm1_saturation', 'mosa_dropout', 'thr_stuck_on']
    assert len(f['per_fault']) == 10
    for r in f['per_fault']:
        kind = r['fault']['kind']
        check, latency, action = EXPECTED[kind]
        assert r['check'] == check and r['action'] == action, r
        assert 0.0 <= r['latency_s'] <= latency + 1e-9, r
        # isolated when something is excluded, switched off or pinned; a flag or a lost beam
        # is only detected
        if action in ('exclude', 'reallocate', 'none'):
            assert r['detected_s'] <= r['isolated_s'] <= r['detected_s'] + 15.0, r
        else:
            assert r['isolated_s'] is None, r
        # the true pointing: a few urad at most (the start's transient before 300 s; A's
        # thruster fault: ~6 urad while the loop settles on eleven thrusters)
        assert r['pointing_error']['peak_rad'] < (10e-6 if r['fault']['unit'] == 'thruster' else 5e-6), r
        e = r['estimation_error']
        if r['fault']['unit'] == 'thruster':
            # a thruster fault lasts: recovered once the re-allocated loop is consistent for
            # the hold time (30 s) after the last correction; the estimate, pulled off for
            # the seconds before the isolation, comes back
            assert r['recovered_s'] is not None and r['recovered_s'] - r['detected_s'] <= 60.0, r
            assert e['peak_rad'] < 20e-6, r
            continue
        if r['fault']['unit'] == 'paam':
            # jammed at its zero: the beam to B goes out mispointed by the point-ahead angle
            # (~2.6 urad) and the pointing never notices (the attitude holds the incoming beam)
            assert 2.0e-6 < r['emission_error']['peak_rad'] < 3.5e-6, r
        # recovered at the end of an outage, within a test window (10 s) after the others;
        # a cut beam's end arrives a light time later, then 2 s seen
        late = 13.0 if r['fault']['unit'] == 'laser_link' else 11.0
        assert r['recovered_s'] is not None and 0.0 <= r['recovery_after_end_s'] <= late, r
        # the estimate coasts on the inertial sensors: never near the faulty tracker's error
        # (its noise alone is 5 urad per axis; without FDIR a frozen tracker takes the
        # estimate to ~3.5 urad and the bias to ~9.5 urad)
        assert e['peak_rad'] < 1.5e-6 and e['back_within_s'] is not None, r
    assert f['unexpected'] == {}
    # A's pointing transient after its thruster fault mispoints its beams to B and C for a
    # while: a consequence of that fault, not a fault of theirs
    assert sorted(f['consequences']) == ['b', 'c']
    assert [(x['unit'], x['kind']) for x in f['consequences']['b']] == [('laser_link_2', 'detected')]
    assert [(x['unit'], x['kind']) for x in f['consequences']['c']] == [('laser_link_1', 'detected')]
    assert all(x['t_s'] > 1000.0 for v in f['consequences'].values() for x in v)


def test_the_events_are_recorded_in_order_on_a_and_the_consequences_on_b_and_c(faults_run):
    bag = faults_run.bag()
    ev = bag.history('/sc_a/fdir/events')
    got = [(text(r['unit']), text(r['kind']), text(r['check'])) for r in ev.records]
    assert got == [('grs_tm2', 'detected', 'flagged_invalid'),
                   ('grs_tm2', 'recovered', 'flagged_invalid'),
                   ('laser_link_1', 'detected', 'beam_lost'),
                   ('laser_link_1', 'recovered', 'beam_seen'),
                   ('star_tracker', 'detected', 'flagged_invalid'),
                   ('star_tracker', 'recovered', 'flagged_invalid'),
                   ('star_tracker', 'isolated', 'frozen'),
                   ('star_tracker', 'recovered', 'frozen'),
                   ('star_tracker', 'isolated', 'innovation_mean'),
                   ('star_tracker', 'recovered', 'consistent'),
                   ('paam_1', 'isolated', 'command_response'),
                   ('paam_1', 'recovered', 'command_followed'),
                   ('star_tracker', 'isolated', 'innovation_variance'),
                   ('star_tracker', 'recovered', 'consistent'),
                   ('grs_tm1', 'isolated', 'at_range_limit'),
                   ('grs_tm1', 'recovered', 'in_range'),
                   ('mosa_angle', 'detected', 'flagged_invalid'),
                   ('mosa_angle', 'recovered', 'flagged_invalid'),
                   ('thruster_11', 'isolated', 'force_signature'),
                   ('thruster_11', 'isolated', 'output_estimate'),     # it gives 20 uN anyway
                   ('thruster_11', 'recovered', 'force_consistent')]
    assert ev.steps == sorted(ev.steps)
    # DFACS switched the isolated thruster off; navigation believes it still gives ~20 uN
    cmd = bag.history('/sc_a/dfacs/cmd')
    nav = bag.history('/sc_a/navigation/solution')
    iso = {}
    for k, r in zip(ev.steps, ev.records):
        if text(r['kind']) == 'isolated':
            iso.setdefault(text(r['unit']), k)        # its first isolation
    assert cmd.records[-1]['thrust_n'][10] == 0.0
    assert cmd.records[iso['thruster_11'] - 1]['thrust_n'][10] > 0.0
    assert list(nav.records[-1]['thruster_isolated']) == [i == 10 for i in range(12)]
    assert abs(nav.records[-1]['thruster_out_n'][10] - 2e-5) < 1e-6
    # stamped with their step's simulated time
    assert all(s == k * 100_000_000 for s, k in zip(ev.stamp_ns, ev.steps))
    # B and C: only A's beam lost for a while after A's thruster fault (A's pointing
    # transient), and back
    for sc, bench in (('b', 2), ('c', 1)):
        e = bag.history(f'/sc_{sc}/fdir/events')
        assert [(text(r['unit']), text(r['kind'])) for r in e.records] == \
            [(f'laser_link_{bench}', 'detected'), (f'laser_link_{bench}', 'recovered')], sc
        assert all(k > 10000 for k in e.steps)
    # the excluded samples are counted by navigation; the schedule is in the bag
    from gw_dynamics.bag.shards import read_metadata
    from gw_dynamics.framework.faults import META
    assert json.loads(read_metadata(faults_run.bag_dir, META)['json']) == \
        faults_run.summary['faults']['injected']


def test_the_kernel_gives_the_same_bytes(faults_run):
    got = kernel_payloads('faults', DURATION_S, 1)
    bag = faults_run.bag().payloads()
    for topic in per_step_topics('abc') + ['/sc_a/fdir/events']:
        assert got[topic] == bag[topic], f'{topic}: kernel and nodes differ'


def test_navigation_replayed_on_the_faulty_frames_finds_the_same_faults(faults_run, tmp_path):
    """The FDIR is navigation's own: fed the recorded frames and commands, a replayed
    navigation of A publishes the same events and solutions, bit for bit."""
    r = replay(tmp_path / 'rp', faults_run.bag_dir, '--nodes', 'navigation', '--spacecraft', 'a',
               timeout=600).check_ok()
    c = r.summary['compare']
    assert r.summary['identical'] is True, c
    assert c['/sc_a/fdir/events']['identical'] and c['/sc_a/navigation/solution']['identical']
    assert len(r.bag().history('/sc_a/fdir/events')) == 21
    # its metrics match the events with the run's schedule (from the bag), as the run's did
    f = r.summary['faults']
    assert f['injected'] == faults_run.summary['faults']['injected']
    assert [x['detected_s'] for x in f['per_fault']] == \
        [x['detected_s'] for x in faults_run.summary['faults']['per_fault']]
    assert f['unexpected'] == {}


def test_a_faults_file_adds_a_schedule_and_a_bad_one_is_refused(tmp_path):
    good = tmp_path / 'faults.yaml'
    good.write_text('faults:\n  b_out:\n    spacecraft: b\n    unit: star_tracker\n'
                    '    kind: outage\n    start_s: 10.0\n    duration_s: 5.0\n'
                    '  too_late:\n    spacecraft: a\n    unit: star_tracker\n'
                    '    kind: outage\n    start_s: 1.0e+6\n')
    r = run(tmp_path / 'good', '--scenario', 'smoke', '--faults', str(good), '--no-report',
            timeout=300).check_ok()
    assert r.summary['faults']['injected'] == [
        {'name': 'b_out', 'spacecraft': 'b', 'unit': 'star_tracker', 'kind': 'outage',
         'start_s': 10.0, 'end_s': 15.0, 'value': []}]
    # a fault that would never act is said at the start, and in the summary beside the
    # faults injected (not among them)
    late = "fault too_late never acts: it starts at 1e+06 s, after the run's last step (at "
    assert f'gw_run: warning: {late}' in r.stderr
    assert [(f['name'], f['start_s']) for f in r.summary['faults']['never_acting']] == \
        [('too_late', 1e6)]
    ev = r.bag().history('/sc_b/fdir/events')
    assert [(k, text(x['kind'])) for k, x in zip(ev.steps, ev.records)] == [(100, 'detected'), (150, 'recovered')]
    # the tracker really reported nothing valid in between (the truth side applied it)
    st = r.bag().history('/sc_b/sensors/frame')
    assert [bool(x['star_tracker']['valid']) for x in st.records[95:155]] == \
        [True] * 5 + [False] * 50 + [True] * 5
    bad = tmp_path / 'bad.yaml'
    bad.write_text('faults:\n  x:\n    spacecraft: a\n    unit: star_tracker\n    kind: melt\n'
                   '    start_s: 1.0\n')
    r = subprocess.run([str(REPO / 'scripts' / 'run.sh'), '--scenario', 'smoke', '--faults', str(bad),
                        '--out', str(tmp_path / 'bad')], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and 'faults.x.kind' in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / 'bad').exists()


def test_a_thruster_fault_is_isolated_and_the_allocation_re_solved(tmp_path):
    """A thruster delivering half its command from 400 s (truth: the plant), through
    `run.sh --faults`: the SC's delivered force moves by that thruster's lost half along its
    direction; navigation's command/response check isolates that thruster within 6 s, on A
    (B and C at most lose A's beam for a while: a consequence); DFACS switches it off and the others give the wrench (delivered = intended again),
    navigation publishes it isolated; recovered once the loop has been consistent for the
    hold time; the kernel gives the same bytes."""
    import numpy as np
    sched = tmp_path / 'thruster.yaml'
    sched.write_text('faults:\n  a_half:\n    spacecraft: a\n    unit: thruster\n    thruster: 3\n'
                     '    kind: gain\n    value: 0.5\n    start_s: 400.0\n    duration_s: 20.0\n')
    r = run(tmp_path / 'thr', '--scenario', 'paper', '--duration', '480', '--faults', str(sched),
            '-p', 'scenario.metrics.baselines:=false', timeout=600).check_ok()
    injected = r.summary['faults']['injected']
    assert injected == [{'name': 'a_half', 'spacecraft': 'a', 'unit': 'thruster', 'kind': 'gain',
                         'start_s': 400.0, 'end_s': 420.0, 'value': [0.5], 'thruster': 3}]
    bag = r.bag()
    ev = bag.history('/sc_a/fdir/events')
    got = [(k, text(x['unit']), text(x['kind']), text(x['check']))
           for k, x in zip(ev.steps, ev.records)]
    assert [g[1:] for g in got] == [('thruster_3', 'isolated', 'force_signature'),
                                    ('thruster_3', 'recovered', 'force_consistent')], got
    k_iso = got[0][0]
    assert 4000 < k_iso <= 4060 and got[1][0] > k_iso + 300
    truth, cmd = bag.history('/sc_a/plant/truth'), bag.history('/sc_a/dfacs/cmd')
    nav = bag.history('/sc_a/navigation/solution')
    by_step = dict(zip(cmd.steps, cmd.records))
    d3 = np.array([-0.2032, -0.2032, -0.9578])          # thruster 3's direction (nominal)
    d3 /= np.linalg.norm(d3)
    k = 4005                                             # faulty, not yet isolated
    lost = np.array(truth.records[k]['f_thr_b_n']) - np.array(by_step[k - 1]['f_thr_b_n'])
    half = 0.5 * float(by_step[k - 1]['thrust_n'][2])
    assert abs(lost @ d3 + half) < 0.1 * half, (lost, half)
    for k in (k_iso + 1, k_iso + 100, 4500):             # isolated: off, the others give it
        c = by_step[k]
        assert c['thrust_n'][2] == 0.0 and all(1e-6 <= x <= 1e-4 for i, x in enumerate(c['thrust_n'])
                                                if i != 2)
        err = np.array(truth.records[k + 1]['f_thr_b_n']) - np.array(c['f_thr_b_n'])
        assert np.linalg.norm(err) < 2e-6, (k, err)      # thruster noise and gains only
        assert list(nav.records[k]['thruster_isolated']).index(True) == 2
    assert not any(nav.records[k_iso - 1]['thruster_isolated'])
    # on B and C at most A's beams lost while A's pointing settles: consequences of A's fault
    for sc in 'bc':
        if f'/sc_{sc}/fdir/events' in bag.types:
            units = {text(x['unit']) for x in bag.history(f'/sc_{sc}/fdir/events').records}
            assert units <= {'laser_link_1', 'laser_link_2'}, (sc, units)
    per_fault = r.summary['faults']['per_fault']
    assert per_fault[0]['check'] == 'force_signature' and per_fault[0]['latency_s'] <= 6.0
    assert r.summary['faults']['unexpected'] == {}
    from gw_dynamics.framework.faults import file_overrides
    got = kernel_payloads('paper', 480.0, 1, overrides=file_overrides(sched))
    payloads = bag.payloads()
    for topic in ('/sc_a/plant/truth', '/sc_a/fdir/events', '/sc_a/navigation/solution',
                  '/sc_a/dfacs/cmd'):
        assert got[topic] == payloads[topic], f'{topic}: kernel and nodes differ'


KILLS = '''faults:
  kill_nav_a:
    spacecraft: a
    unit: flight_software
    node: navigation
    kind: killed
    start_s: 25.0
  kill_dfacs_b:
    spacecraft: b
    unit: flight_software
    node: dfacs
    kind: killed
    start_s: 41.0
'''


def test_killed_flight_processes_restart_and_the_bag_is_the_unkilled_runs(tmp_path):
    """The schedule kills A's navigation and B's DFACS (SIGKILL, one process per node); the
    supervisor restarts each, it rebuilds its state from its last checkpoint on the inputs
    its publishers' shards hold, checks what it recomputes against its earlier life's shard,
    and rejoins: the bag is the unkilled run's, message for message and in the same order,
    but for the status records that report the restarts."""
    import time

    from gwtest.bagview import Bag
    from gwtest.runner import finish, start
    kills = tmp_path / 'kills.yaml'
    kills.write_text(KILLS)
    common = ('--scenario', 'smoke', '--duration', '60', '--layout', 'distributed', '--no-report')
    t0 = time.monotonic()
    p_nominal = start(tmp_path / 'nominal', *common)
    p_killed = start(tmp_path / 'killed', *common, '--faults', str(kills))
    nominal = finish(p_nominal, tmp_path / 'nominal', t0, timeout=600).check_ok()
    killed = finish(p_killed, tmp_path / 'killed', t0, timeout=600).check_ok()
    s = killed.summary
    restarts = s['faults']['restarts']
    assert [(r['node'], r['signal'], r['restarted']) for r in restarts] == [
        ('/sc_a/navigation', 'SIGKILL', True), ('/sc_b/dfacs', 'SIGKILL', True)], restarts
    for r, start_step in zip(restarts, (250, 410)):
        assert r['died_at_step'] >= start_step
        # from its last checkpoint (every 10 s: 100 steps), to where its earlier life's
        # records end
        assert r['rebuilt_from_step'] % 100 == 0 and r['rebuilt_from_step'] <= r['died_at_step']
        assert r['rejoined_at_step'] >= r['rebuilt_from_step']
    assert s['bag']['lost'] == {} and s['bag']['truncated_shards'] == []
    assert s['bag']['restarted_shards'] == ['.shards/sc_a__navigation.mcap',
                                            '.shards/sc_b__dfacs.mcap']
    assert all(t['published'] == t['recorded'] for t in s['bag']['topics'].values())

    def messages(run):
        from gw_dynamics.bag.shards import read_bag
        return [(t, ts, data) for t, ts, data in read_bag(run.bag_dir) if t != '/gw/status']
    a, b = messages(nominal), messages(killed)
    assert len(a) == len(b) and len(a) > 9000
    first = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), None)
    assert first is None, f'the bags differ from message {first}: {a[first][:2]} / {b[first][:2]}'
    status = Bag(killed.bag_dir).history('/gw/status')
    restarted = [(text(x['node']), int(x['step'])) for x in status.records if int(x['state']) == 4]
    assert restarted == [('/sc_a/navigation', 1), ('/sc_b/dfacs', 1)]


LATE_READER = r"""
import sys, time
import rclpy
from gw_msgs.msg import NodeStatus
from gw_dynamics.ros.ports_node import QOS_STATUS, QOS_STATUS_SUB
from gw_dynamics.ros.step_node import STATUS_TOPIC
rclpy.init()
writers = [rclpy.create_node(f'writer_{i}') for i in range(3)]
pubs = [w.create_publisher(NodeStatus, STATUS_TOPIC, QOS_STATUS) for w in writers]
for i, p in enumerate(pubs):
    for j in range(10):
        m = NodeStatus(node=f'/writer_{i}', step=j, state=NodeStatus.STATE_FLUSHED)
        p.publish(m)
reader = rclpy.create_node('late_reader')
got = []
reader.create_subscription(NodeStatus, STATUS_TOPIC, lambda m: got.append((m.node, m.step)),
                           QOS_STATUS_SUB)
deadline = time.monotonic() + 60
while reader.count_publishers(STATUS_TOPIC) < 3 and time.monotonic() < deadline:
    time.sleep(0.1)
time.sleep(2.0)                      # busy elsewhere while the writers' histories arrive
while len(got) < 30 and time.monotonic() < deadline:
    rclpy.spin_once(reader, timeout_sec=0.2)
print(sorted(got))
"""


def test_a_late_status_reader_loses_none_of_the_writers_histories():
    """A restarted node joins late: every node's status writer hands it its history (up to
    20 each) at once, the answers it waits for among them. Its reader keeps them all (a
    reader of depth 20 kept the last 20 of these 30: the restart waited for a lost answer
    until the neighbours' watchdogs stopped the run)."""
    import os
    import sys

    from gw_dynamics.runner.supervisor import acquire_domain_id
    domain, lock = acquire_domain_id(None)       # held: no run of ours shares it meanwhile
    try:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        r = subprocess.run([sys.executable, '-c', LATE_READER], env=env, capture_output=True,
                           text=True, timeout=120)
    finally:
        os.close(lock)
    assert r.returncode == 0, r.stderr[-2000:]
    got = eval(r.stdout.strip().splitlines()[-1])      # noqa: S307 - our own list literal
    assert got == sorted((f'/writer_{i}', j) for i in range(3) for j in range(10))


def test_a_process_kill_needs_one_process_per_node(tmp_path):
    kills = tmp_path / 'kills.yaml'
    kills.write_text(KILLS)
    r = subprocess.run([str(REPO / 'scripts' / 'run.sh'), '--scenario', 'smoke', '--faults',
                        str(kills), '--out', str(tmp_path / 'x')], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and '--layout distributed' in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / 'x').exists()
    kills.write_text(KILLS.replace('node: dfacs', 'node: plant'))
    r = subprocess.run([str(REPO / 'scripts' / 'run.sh'), '--scenario', 'smoke', '--faults',
                        str(kills), '--layout', 'distributed', '--out', str(tmp_path / 'y')],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and 'faults.kill_dfacs_b.node' in r.stderr, r.stderr[-2000:]


def test_a_cut_link_goes_back_through_acquisition_to_tracking_the_other_arms_held():
    """The acquisition scenario (section 3.1), A's bench-1 beam to B cut at the source for
    60 s once the A-B arm tracks (~1110 s), while B-C and C-A are still being acquired: B2
    loses it one light time later and its state machine takes it TRACKING -> FINE -> ROUGH
    -> FINE -> TRACKING, recovered (~1490 s: its fine pointing settles while B1's acquisition
    of B-C turns the spacecraft); A1 keeps tracking B2's beam and the other arms' ends go
    on with their acquisition, none restarted. (The middleware-free kernel: the same
    records as a ROS run, test_the_kernel_gives_the_same_bytes.)"""
    from gw_dynamics.runner.kernel import Kernel
    from gw_dynamics.runner.spec import config_files, scenario_file
    cut_s = 1200.0
    ov = {'sim.duration_s': 1700.0, 'faults.enabled': True, 'faults.cut.spacecraft': 'a',
          'faults.cut.unit': 'laser_link', 'faults.cut.bench': 1,
          'faults.cut.kind': 'interrupted', 'faults.cut.start_s': cut_s,
          'faults.cut.duration_s': 60.0}
    k = Kernel(config_files() + [scenario_file('acquisition')], ov, ['a', 'b', 'c'])
    states, fdir = {}, []

    def record(topic, t_ns, arr, typ):
        r = arr[0]
        if topic.endswith('/navigation/acquisition'):
            end = f'{topic.split("/")[1][3:].upper()}{int(r["bench"])}'
            states.setdefault(end, []).append((t_ns / 1e9, text(r['state_name']),
                                               int(r['attempt'])))
        elif topic.endswith('/fdir/events'):
            fdir.append((t_ns / 1e9, topic.split('/')[1], text(r['unit']), text(r['kind']),
                         text(r['check']), text(r['action'])))
    k.run_loop(None, record=record)
    b2 = [s for t, s, _ in states['B2'] if t >= cut_s]
    assert b2 == ['FINE', 'ROUGH', 'FINE', 'TRACKING'], states['B2']
    back_s = states['B2'][-1][0]
    (det, rec), = [fdir[i:i + 2] for i in range(0, len(fdir), 2)]
    assert det[1:] == ('sc_b', 'laser_link_2', 'detected', 'beam_lost', 'reacquire'), fdir
    # the cut beam reaches B one light time (~10 s) later, then 1 s without it
    assert cut_s + 9.0 < det[0] < cut_s + 13.0
    assert rec[1:4] == ('sc_b', 'laser_link_2', 'recovered') and rec[0] == back_s
    # A-B was established before the cut: A1 never left TRACKING
    a1 = states['A1']
    assert a1[-1][1] == 'TRACKING' and a1[-1][0] < cut_s
    # the arms still being acquired go on: no end fails or starts again
    order = ['IDLE', 'PRE_POINTING', 'SCANNING', 'STARING', 'CCD_ALIGN', 'ROUGH', 'FINE',
             'TRACKING']
    for end in ('B1', 'C2'):
        seq = [order.index(s) for _, s, _ in states[end]]
        assert seq == sorted(seq) and all(a == 1 for _, _, a in states[end]), states[end]
    assert not any(s == 'FAILED' for v in states.values() for _, s, _ in v)


def test_a_thruster_stuck_off_is_isolated_and_the_others_take_its_share():
    """Thruster 7 of A closed from 400 s (truth: the plant delivers nothing), in the paper
    loop of A alone: navigation's command/response check isolates thruster 7 (no other)
    within 6 s of the fault, DFACS commands it 0 from the next step on and the other eleven
    deliver the intended force again; nothing is raised before the fault. (The
    middleware-free kernel: the same records as a ROS run, test_the_kernel_gives_the_same_bytes.)"""
    import numpy as np

    from gw_dynamics.runner.kernel import Kernel
    from gw_dynamics.runner.spec import config_files, scenario_file
    ov = {'sim.duration_s': 480.0, 'faults.enabled': True, 'faults.off.spacecraft': 'a',
          'faults.off.unit': 'thruster', 'faults.off.thruster': 7, 'faults.off.kind': 'stuck_off',
          'faults.off.start_s': 400.0, 'scenario.metrics.baselines': False}
    k = Kernel(config_files() + [scenario_file('paper')], ov, ['a'])
    fdir, cmd, truth = [], {}, {}

    def record(topic, t_ns, arr, typ):
        r = arr[0]
        if topic == '/sc_a/fdir/events':
            fdir.append((int(r['step']), text(r['unit']), text(r['kind']), text(r['check'])))
        elif topic == '/sc_a/dfacs/cmd':
            cmd[int(r['step'])] = (np.array(r['thrust_n']), np.array(r['f_thr_b_n']))
        elif topic == '/sc_a/plant/truth':
            truth[int(r['step'])] = np.array(r['f_thr_b_n'])
    k.run_loop(None, record=record)
    assert [f[1:3] for f in fdir][:1] == [('thruster_7', 'isolated')], fdir
    assert all(f[1] == 'thruster_7' for f in fdir), fdir
    k_iso = fdir[0][0]
    assert 4000 < k_iso <= 4060, fdir
    assert cmd[k_iso - 1][0][6] > 0.0 and all(cmd[k][0][6] == 0.0 for k in range(k_iso, 4800))
    for k in (k_iso + 50, 4500, 4790):
        assert np.linalg.norm(truth[k + 1] - cmd[k][1]) < 2e-6, k     # noise and gains only
