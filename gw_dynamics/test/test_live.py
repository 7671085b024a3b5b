"""What a live viewer gets (gw_dynamics.bag.live): topics selected by pattern, at most the
rate asked per topic in wall time (event topics whole), each with its simulated time stamp,
and counts of what was held back."""
import json
import struct

from gw_dynamics.bag import live


def cdr(sec, nsec, body=b'\x00' * 8):
    return b'\x00\x01\x00\x00' + struct.pack('<iI', sec, nsec) + body


def test_the_stamp_is_the_header_or_time_first_in_the_cdr():
    assert live.stamp_ns(cdr(12, 300_000_000)) == 12_300_000_000
    assert live.stamp_ns(b'\x00\x01\x00\x00\x01') is None


def test_topics_are_picked_by_shell_patterns_and_the_middlewares_own_never():
    assert live.selected('/sc_a/plant/truth', ['all']) and live.selected('/clock', [])
    assert live.selected('/sc_a/plant/truth', ['/sc_a/*'])
    assert not live.selected('/sc_b/plant/truth', ['/sc_a/*', '/clock'])
    assert live.selected('/sc_c/navigation/solution', ['*/navigation/*'])
    assert not live.selected('/rosout', ['all']) and not live.selected('/parameter_events', ['*'])


def test_a_topic_is_sent_at_most_at_its_rate_and_the_rest_is_counted():
    s = live.Stream('/sc_a/navigation/solution', max_rate_hz=16.0)
    # 1/64 s apart in wall time (exact in binary): one message in every four passes
    got = [s.offer(cdr(k // 10, (k % 10) * 100_000_000), k / 64, 0) for k in range(100)]
    sent = [t for t in got if t is not None]
    assert len(sent) == 25 and s.received == 100 and s.sent == 25 and s.decimated == 75
    assert sent[:3] == [0, 400_000_000, 800_000_000]             # their own simulated stamps
    assert s.report() == {'received': 100, 'sent': 25, 'decimated': 75, 'whole': False}


def test_rate_zero_and_event_topics_send_everything_and_an_unstamped_type_takes_the_clock():
    every = live.Stream('/x', max_rate_hz=0.0)
    assert all(every.offer(cdr(1, 0), 0.0, 0) is not None for _ in range(50))
    events = live.Stream('/sc_a/fdir/events', max_rate_hz=1.0, whole=True)
    assert all(events.offer(cdr(2, 0), 0.0, 0) == 2_000_000_000 for _ in range(50))
    assert events.decimated == 0
    plain = live.Stream('/y', max_rate_hz=0.0, stamped=False)
    assert plain.offer(b'\x00\x01\x00\x00abcdefgh', 0.0, 7_000) == 7_000


def test_the_time_is_told_at_most_every_period():
    t = live.TimeThrottle(0.05)
    assert [t.due(w) for w in (0.0, 0.01, 0.049, 0.05, 0.06, 0.2)] == [True, False, False, True,
                                                                       False, True]


def test_the_errors_against_the_truth_are_the_reports():
    """q_est = q_true (x) exp(e): the estimation error is e, the measurement error likewise,
    once the estimate of that step arrives; a step without truth or without a valid estimate
    gives nothing; old steps are let go."""
    import numpy as np

    from gw_dynamics.framework import quaternion as Q
    pairs = live.ErrorPairs(keep=3)
    q_true = Q.from_rotvec(np.array([0.3, -1.2, 2.0]))
    e_est, e_meas = np.array([1e-7, -2e-7, 3e-7]), np.array([5e-6, 4e-6, -6e-6])
    pairs.truth_at(7, q_true)
    pairs.measured_at(7, Q.mul(q_true, Q.from_rotvec(e_meas)))
    out = pairs.estimate_at(7, Q.mul(q_true, Q.from_rotvec(e_est)))
    assert out['step'] == 7
    np.testing.assert_allclose(out['estimation_error_rad'], e_est, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out['measurement_error_rad'], e_meas, rtol=0, atol=1e-15)
    assert pairs.estimate_at(8, q_true) is None and pairs.estimate_at(7, None) is None
    pairs.measured_at(7, None)                       # no sample: the one held stays
    for k in range(8, 12):
        pairs.truth_at(k, q_true)
    assert sorted(pairs.truth) == [9, 10, 11] and pairs.estimate_at(7, q_true) is None
    assert 'measurement_error_rad' not in pairs.estimate_at(10, q_true)
    assert live.ErrorPairs.encode({'step': 1}) == b'{"step":1}'
    assert live.errors_topic('b') == '/gw/live/sc_b/attitude_errors'


def _pos(e):
    p = e['spheres'][0]['pose']['position']
    return [p['x'], p['y'], p['z']]


def test_the_constellation_scene_is_the_spacecraft_about_their_centroid_in_1e6_km():
    import numpy as np
    c = live.Constellation(['a', 'b', 'c'])
    au = 1.496e11
    r = {'a': [au, 0.0, 0.0], 'b': [au + 3e9, 0.0, 0.0], 'c': [au + 1.5e9, 2.598e9, 0.0]}
    assert c.truth_at('a', 7, r['a'], [True, True]) is None     # not complete yet
    assert c.truth_at('b', 7, r['b'], [True, True]) is None
    scene = c.scene(7, 700_000_000, c.truth_at('c', 7, r['c'], [True, False]))
    ents = {e['id']: e for e in scene['entities']}
    assert sorted(ents) == ['link_A-B', 'link_B-C', 'link_C-A', 'sc_a', 'sc_b', 'sc_c', 'sun']
    assert scene['deletions'][0]['type'] == 1               # each scene replaces the last
    e = ents['sc_a']
    assert e['frame_id'] == 'constellation' and e['timestamp'] == {'sec': 0, 'nsec': 700_000_000}
    assert {'key': 'step', 'value': '7'} in e['metadata']
    centroid = np.mean([r[s] for s in 'abc'], axis=0)
    for s in 'abc':
        assert np.allclose(_pos(ents[f'sc_{s}']), (np.array(r[s]) - centroid) / 1e9, atol=1e-12)
    ab = np.array(_pos(ents['sc_b'])) - np.array(_pos(ents['sc_a']))
    assert abs(np.linalg.norm(ab) - 3.0) < 1e-9                # an arm: 3e6 km = 3 units
    line = ents['link_A-B']['lines'][0]
    assert [list(p.values()) for p in line['points']] == [_pos(ents['sc_a']), _pos(ents['sc_b'])]
    # no acquisition reports: an arm is up while both its ends' lasers are on. C's bench 1
    # points at A ((c + 1) % 3), bench 2 at B: C's bench 2 is off, so B-C is down
    state = {k[5:]: {m['key']: m['value'] for m in e['metadata']}['state']
             for k, e in ents.items() if k.startswith('link_')}
    assert state == {'A-B': 'tracking', 'B-C': 'idle', 'C-A': 'tracking'}
    # the arrow (along its pose's x axis) points from the centroid to the Sun
    from gw_dynamics.framework import quaternion as Q
    q = ents['sun']['arrows'][0]['pose']['orientation']
    x_rot = Q.rotate(np.array([q['w'], q['x'], q['y'], q['z']]), np.array([1.0, 0.0, 0.0]))
    assert np.allclose(x_rot, -centroid / np.linalg.norm(centroid), atol=1e-12)
    assert json.loads(live.Constellation.encode(scene)) == scene


def test_an_arm_takes_the_worse_acquisition_state_of_its_two_ends():
    c = live.Constellation(['a', 'b'])
    r = {'a': [1.5e11, 0.0, 0.0], 'b': [1.5e11, 3e9, 0.0]}

    def arm():
        c.truth_at('a', 1, r['a'], [False, False])
        scene = c.scene(1, 100_000_000, c.truth_at('b', 1, r['b'], [False, False]))
        e = {x['id']: x for x in scene['entities']}
        assert sorted(e) == ['link_A-B', 'sc_a', 'sc_b', 'sun']   # only the arms of the run
        return ({m['key']: m['value'] for m in e['link_A-B']['metadata']}['state'],
                e['link_A-B']['texts'][0]['text'])
    assert arm() == ('idle', 'A-B: lasers off')
    c.acquisition('a', 'A-B', 2, 'SCANNING')
    assert arm() == ('acquiring', 'A-B: scanning / -')
    c.acquisition('b', 'A-B', 7, 'TRACKING')
    c.acquisition('a', 'A-B', 7, 'TRACKING')
    assert arm() == ('tracking', 'A-B: tracking / tracking')
    c.acquisition('b', 'A-B', 8, 'FAILED')
    assert arm() == ('failed', 'A-B: tracking / failed')
    c.acquisition('b', 'B-A', 7, 'TRACKING')       # the sequence may name it the other way round
    assert arm() == ('tracking', 'A-B: tracking / tracking')
    c.acquisition('c', 'C-A', 2, 'SCANNING')       # a spacecraft the scene does not show yet
    assert arm() == ('tracking', 'A-B: tracking / tracking')
