"""Watching a run live: scripts/run.sh --foxglove PORT serves the run over the Foxglove
WebSocket protocol. A client that is not gw-pointing's code (the protocol's own npm packages,
tests/foxglove_client) subscribes to A's navigation solution, decodes each message with the
schema the server advertised and sees the steps go up with their simulated time; a client
that connects, subscribes to everything and never reads breaks nothing; the bag is the one
of the same run without the server."""
import base64
import json
import os
import shutil
import socket
import struct
import subprocess
import time

import pytest

from gwtest.runner import REPO, finish, run, start

CLIENT = REPO / 'tests' / 'foxglove_client'


def _free_port() -> int:
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _wait_listening(port: int, proc, timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if proc.poll() is not None:
            raise AssertionError(f'the run ended before its server listened: {proc.stderr.read()[-3000:]}')
        try:
            socket.create_connection(('127.0.0.1', port), timeout=1.0).close()
            return
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f'nothing listens on {port} after {timeout_s} s')


def _frames(s: socket.socket, buf: bytearray):
    """The server's WebSocket frames (opcode, payload), read as they come."""
    def need(n):
        while len(buf) < n:
            d = s.recv(65536)
            if not d:
                raise EOFError
            buf.extend(d)
        out = bytes(buf[:n])
        del buf[:n]
        return out
    while True:
        b0, b1 = need(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack('>H', need(2))[0]
        elif n == 127:
            n = struct.unpack('>Q', need(8))[0]
        yield b0 & 0x0F, need(n)


def _stalled_client(port: int, n_topics: int = 20) -> socket.socket:
    """A WebSocket client that subscribes to every channel the server advertises (once it
    has seen ``n_topics``) and then never reads again (its kernel receive buffer as small as
    it goes)."""
    s = socket.create_connection(('127.0.0.1', port), timeout=10.0)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f'GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n'
               f'Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n'
               'Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n').encode())
    head = b''
    while b'\r\n\r\n' not in head:
        head += s.recv(1)
    assert head.startswith(b'HTTP/1.1 101'), head
    s.settimeout(180.0)                 # the bridge advertises topics as their nodes come up
    ids = []
    for op, payload in _frames(s, bytearray()):
        if op == 1:
            m = json.loads(payload)
            if m.get('op') == 'advertise':
                ids += [c['id'] for c in m['channels']]
        if len(ids) >= n_topics:
            break
    body = json.dumps({'op': 'subscribe',
                       'subscriptions': [{'id': i, 'channelId': c} for i, c in enumerate(ids)]}).encode()
    mask = os.urandom(4)
    frame = bytes([0x81, 0x80 | 126]) + struct.pack('>H', len(body)) + mask + \
        bytes(b ^ mask[i % 4] for i, b in enumerate(body))
    s.sendall(frame)
    return s


def _client_result(got, n: int) -> dict:
    """The foreign client's report of one topic: it ended well and got ``n`` messages of
    rising steps, each sent with its step's simulated time (0.1 s a step)."""
    assert got.returncode == 0, (got.stdout[-2000:], got.stderr[-2000:])
    c = json.loads(got.stdout.strip().splitlines()[-1])
    steps = c['steps']
    assert len(steps) == n and all(b > a for a, b in zip(steps, steps[1:])), steps
    assert [int(t) for t in c['log_time_ns']] == [k * 100_000_000 for k in steps]
    return c


@pytest.fixture(scope='module')
def live_run(tmp_path_factory):
    if shutil.which('node') is None or not (CLIENT / 'node_modules').is_dir():
        pytest.fail('the Foxglove test client needs node and tests/foxglove_client/node_modules '
                    '(scripts/bootstrap.sh installs it with npm ci)')
    out = tmp_path_factory.mktemp('fox') / 'live'
    port = _free_port()
    t0 = time.monotonic()
    proc = start(out, '--scenario', 'smoke', '--duration', '20', '--realtime', '--no-report',
                 '--foxglove', str(port), '--foxglove-backlog', '512')
    _wait_listening(port, proc)
    stalled = _stalled_client(port)
    got = subprocess.run(['node', str(CLIENT / 'client.mjs'), str(port), '/sc_a/navigation/solution',
                          '30', '60000'], capture_output=True, text=True, timeout=120, cwd=CLIENT)
    errors = subprocess.run(['node', str(CLIENT / 'client.mjs'), str(port),
                             '/gw/live/sc_a/attitude_errors', '10', '60000'], capture_output=True,
                            text=True, timeout=120, cwd=CLIENT)
    got.errors = errors
    got.scene = subprocess.run(['node', str(CLIENT / 'client.mjs'), str(port),
                                '/gw/live/constellation', '5', '60000'], capture_output=True,
                               text=True, timeout=120, cwd=CLIENT)
    # mid-run (paced: 20 s of wall time): the plant's progress file says how far it is
    mid = json.loads((out / '.run' / 'progress' / 'sc_a__plant.json').read_text())
    r = finish(proc, out, t0, timeout=600)
    got.mid_progress = mid
    got.stalled_address = '127.0.0.1:%d' % stalled.getsockname()[1]
    stalled.close()
    return r, got


def test_a_foreign_client_decodes_the_navigation_solution_live(live_run):
    r, got = live_run
    # each message carries its simulated time: step k at k * 0.1 s, as published
    c = _client_result(got, 30)
    assert c['schemaName'] == 'gw_msgs/msg/NavSolution' and c['encoding'] == 'cdr'
    assert c['schemaEncoding'] == 'ros2msg' and c['server']['capabilities'] == ['time']
    assert {'/sc_a/plant/truth', '/sc_b/sensors/frame', '/clock', '/gw/status'} <= set(c['advertised'])
    assert '/rosout' not in c['advertised']
    steps = c['steps']
    assert c['first']['valid'] is True and c['server_time_ns'] is not None
    # a paced run reports its progress while it runs (its nodes' periodic work is not held
    # off by the pacing)
    assert got.mid_progress['started'] and got.mid_progress['next_step'] >= steps[-1] - 5, \
        got.mid_progress


def test_the_viewer_gets_the_attitude_errors_against_the_truth(live_run):
    """The bridge's ground-side channel: A's estimation and measurement errors per step,
    JSON, as the report defines them (q_true* (x) q): finite, the estimate's far below the
    star tracker's ~6 urad noise and both within a few tens of urad after the start."""
    r, got = live_run
    c = _client_result(got.errors, 10)
    assert c['encoding'] == 'json' and c['schemaEncoding'] == 'jsonschema'
    for err in c['errors']:
        assert len(err) == 3 and all(abs(x) < 5e-5 for x in err), err
    assert r.summary['foxglove']['derived']['/gw/live/sc_a/attitude_errors']['sent'] >= 10


def test_the_viewer_gets_the_constellation_as_a_3d_scene(live_run):
    """/gw/live/constellation: a foxglove.SceneUpdate (JSON) per step the viewer takes: the
    three spacecraft about their centroid in 1e6 km (their true positions of that step), the
    arms with their state, the Sun's direction."""
    import numpy as np
    r, got = live_run
    c = _client_result(got.scene, 5)
    assert c['schemaName'] == 'foxglove.SceneUpdate' and c['encoding'] == 'json'
    steps = c['steps']
    ents = {x['id']: x for x in c['scene']['entities']}
    assert sorted(ents) == ['link_A-B', 'link_B-C', 'link_C-A', 'sc_a', 'sc_b', 'sc_c', 'sun']
    k = steps[-1]
    truth = {s: np.array(r.history(f'/sc_{s}/plant/truth').at_step(k)['r_i_m']) for s in 'abc'}
    centroid = sum(truth.values()) / 3
    for s in 'abc':
        p = ents[f'sc_{s}']['spheres'][0]['pose']['position']
        assert np.allclose([p['x'], p['y'], p['z']], (truth[s] - centroid) / 1e9, rtol=0, atol=1e-9)
    for arm in ('A-B', 'B-C', 'C-A'):
        meta = {m['key']: m['value'] for m in ents[f'link_{arm}']['metadata']}
        assert meta['state'] in ('tracking', 'acquiring', 'idle', 'failed') and meta['step'] == str(k)
    assert r.summary['foxglove']['derived']['/gw/live/constellation']['sent'] >= 5


def test_the_run_with_its_viewers_is_the_run_without(live_run, tmp_path):
    r, got = live_run
    r.check_ok()
    seen = _client_result(got, 30)
    f = r.summary['foxglove']
    assert f['subscriptions'] >= 2 and 'error' not in f, f
    nav = f['streams']['/sc_a/navigation/solution']
    assert nav['sent'] >= 30 and nav['received'] == nav['sent'] + nav['decimated']
    assert f['streams']['/gw/status']['whole'] is True
    # what each viewer lost is counted: the stalled one its oldest messages (its outbox of 512
    # frames and its socket's buffers far smaller than 20 s of 20 topics), per topic; every
    # message that came for a viewer was sent, dropped, or unsent when it left
    v = f['viewers']
    assert v['backlog_per_client'] == 512 and len(v['clients']) >= 4 and v['errors'] == []
    for v_ in v['clients']:
        assert v_['messages'] == v_['sent'] + v_['dropped'] + v_['unsent'], v_
        assert v_['closed'] is not None and v_['max_queued'] <= 512, v_
    st = next(v_ for v_ in v['clients'] if v_['address'] == got.stalled_address)
    assert st['dropped'] > 0 and sum(st['dropped_per_topic'].values()) == st['dropped'], st
    assert set(st['dropped_per_topic']) <= set(seen['advertised']), st
    assert f['dropped'] == sum(c['dropped'] for c in v['clients'])
    plain = run(tmp_path / 'plain', '--scenario', 'smoke', '--duration', '20', '--no-report').check_ok()
    a, b = r.bag().payloads(), plain.bag().payloads()
    assert sorted(a) == sorted(b)
    assert [t for t in b if t != '/gw/status' and a[t] != b[t]] == []


def test_a_port_in_use_is_refused_before_anything_starts(tmp_path):
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    s.listen(1)
    port = s.getsockname()[1]
    try:
        r = subprocess.run([str(REPO / 'scripts' / 'run.sh'), '--scenario', 'smoke', '--foxglove',
                            str(port), '--out', str(tmp_path / 'x')], capture_output=True, text=True,
                           timeout=120)
    finally:
        s.close()
    assert r.returncode == 2 and f'cannot listen on 127.0.0.1:{port} (in use)' in r.stderr, r.stderr
    assert not (tmp_path / 'x').exists()


def test_a_replay_is_served_live_too(live_run, tmp_path):
    """replay.sh --foxglove: the replayed navigation's solution reaches the same foreign
    client, decoded, and the replay still reproduces the recording."""
    r, _ = live_run
    port = _free_port()
    t0 = time.monotonic()
    proc = start(tmp_path / 'rp', str(r.bag_dir), '--nodes', 'navigation', '--spacecraft', 'a',
                 '--realtime', '--duration', '12', '--no-metrics', '--foxglove', str(port),
                 script='replay.sh')
    _wait_listening(port, proc)
    got = subprocess.run(['node', str(CLIENT / 'client.mjs'), str(port), '/sc_a/navigation/solution',
                          '10', '60000'], capture_output=True, text=True, timeout=120, cwd=CLIENT)
    rp = finish(proc, tmp_path / 'rp', t0, timeout=600).check_ok()
    assert got.returncode == 0, got.stdout[-2000:]
    c = json.loads(got.stdout.strip().splitlines()[-1])
    assert len(c['steps']) == 10 and all(b > a for a, b in zip(c['steps'], c['steps'][1:]))
    assert rp.summary['identical'] is True and rp.summary['foxglove']['subscriptions'] >= 1
