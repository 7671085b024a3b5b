"""The viewers' outboxes in front of the Foxglove SDK's server (bag.transport.ws_outbox): the
outbox's drop rule on its own, and the relay between a stand-in server and two viewers over
loopback: one that reads everything gets every frame in order and loses nothing; one that
never reads loses messages, counted per topic, never a control frame, and every message that
came for it is accounted for (sent + dropped + unsent)."""
import asyncio
import base64
import contextlib
import json
import os
import socket
import struct
import threading
import time

import pytest

from gw_dynamics.bag.transport.ws_outbox import ClientBox, Outbox, is_message

websockets = pytest.importorskip('websockets', reason='scripts/bootstrap.sh installs websockets')


def _msg(sub: int, k: int, size: int = 8) -> bytes:
    return bytes([1]) + struct.pack('<IQ', sub, k) + bytes(size)


def test_a_full_outbox_drops_its_oldest_message_never_a_control_frame():
    box = ClientBox(1, 'x', 'foxglove.sdk.v1', backlog=3)
    box.from_client(json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 7, 'channelId': 2}]}))
    assert box.offer('{"op":"serverInfo"}')
    assert box.offer(_msg(7, 0)) and box.offer(_msg(7, 1))
    assert box.offer(bytes([2]) + struct.pack('<Q', 5))          # Time: control
    assert list(box.q) == ['{"op":"serverInfo"}', _msg(7, 1), bytes([2]) + struct.pack('<Q', 5)]
    assert box.offer(_msg(9, 2))                                 # a subscription it never named
    assert box.offer('{"op":"status"}')                          # the last message goes
    assert [is_message(f) for f in box.q] == [False, False, False]
    assert box.dropped == 3 and box.messages == 3
    rep = box.report({2: '/sc_a/navigation/solution'})
    assert rep['dropped_per_topic'] == {'/sc_a/navigation/solution': 2, 'subscription 9': 1}
    # full of control frames: a message coming is dropped, a control frame cannot be queued
    assert box.offer(_msg(7, 3)) and box.dropped == 4
    assert not box.offer('{"op":"advertise"}')
    box.left('outbox full of control frames')
    rep = box.report({})
    assert rep['messages'] == rep['sent'] + rep['dropped'] + rep['unsent'] == 4
    assert rep['closed'] == 'outbox full of control frames'
    with pytest.raises(ValueError):
        ClientBox(1, 'x', '', backlog=0)


class StandIn:
    """A server speaking like the SDK's to whoever connects: advertises two channels, waits
    for a subscription, then sends ``n`` messages on each subscription (``size`` bytes), a
    Time frame after every tenth, and a status message at the end."""

    def __init__(self, n: int, size: int):
        self.n, self.size = n, size
        self.first = None                  # the size of the first message, if another
        self.done = 0
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.port = asyncio.run_coroutine_threadsafe(self._serve(), self.loop).result(10)

    async def _serve(self):
        from websockets.asyncio.server import serve
        self.server = await serve(self._handle, '127.0.0.1', 0, subprotocols=['foxglove.sdk.v1'],
                                  compression=None, ping_interval=None, max_size=None)
        return self.server.sockets[0].getsockname()[1]

    async def _handle(self, ws):
        await ws.send(json.dumps({'op': 'serverInfo', 'name': 'stand-in'}))
        await ws.send(json.dumps({'op': 'advertise', 'channels': [
            {'id': 1, 'topic': '/a'}, {'id': 2, 'topic': '/b'}]}))
        sub = json.loads(await ws.recv())
        assert sub['op'] == 'subscribe'
        ids = [s['id'] for s in sub['subscriptions']]
        for k in range(self.n):
            for i in ids:
                await ws.send(_msg(i, k, self.first if k == 0 and self.first else self.size))
            if k % 10 == 9:
                await ws.send(bytes([2]) + struct.pack('<Q', k))
        await ws.send(json.dumps({'op': 'status', 'message': 'end'}))
        self.done += 1
        await ws.wait_closed()

    def close(self):
        async def stop():
            self.server.close()
            await self.server.wait_closed()
        asyncio.run_coroutine_threadsafe(stop(), self.loop).result(60)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)


@contextlib.contextmanager
def _relay(n: int, size: int, backlog: int = 4096, first: int | None = None):
    """A stand-in server (:class:`StandIn`) and a relay in front of it, both stopped after."""
    up = StandIn(n, size)
    up.first = first
    box = Outbox('127.0.0.1', 0, up.port, backlog=backlog)
    box.start()
    try:
        yield up, box
    finally:
        box.stop()
        up.close()


def _stalled(port: int) -> socket.socket:
    """A viewer that subscribes to both channels and then never reads (a tiny receive
    buffer)."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(('127.0.0.1', port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f'GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n'
               f'Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n'
               'Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n').encode())
    head = b''
    while b'\r\n\r\n' not in head:
        head += s.recv(1)
    assert head.startswith(b'HTTP/1.1 101') and b'foxglove.sdk.v1' in head, head
    body = json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 10, 'channelId': 1},
                                                            {'id': 11, 'channelId': 2}]}).encode()
    mask = os.urandom(4)
    s.sendall(bytes([0x81, 0x80 | 126]) + struct.pack('>H', len(body)) + mask +
              bytes(b ^ mask[i % 4] for i, b in enumerate(body)))
    return s


def _stalled_until_cut_off(box: Outbox) -> socket.socket:
    """The first viewer of ``box``, stalled (:func:`_stalled`), once the relay has
    disconnected it."""
    s = _stalled(box.port)
    _until(lambda: box.clients and box.clients[0].closed is not None,
           'the stalled viewer to be disconnected')
    return s


def _until(cond, what: str, limit_s: float = 120.0):
    """Wait for ``cond`` (a hang guard, not a speed requirement)."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > limit_s:
            raise AssertionError(f'still waiting for {what} after {limit_s} s')
        time.sleep(0.05)


def _reader(port: int, n: int) -> list:
    """A viewer that subscribes to channel 2 and reads until the stand-in's last status."""
    from websockets.sync.client import connect
    with connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'],
                 max_size=None, compression=None) as ws:
        assert ws.subprotocol == 'foxglove.sdk.v1'
        assert json.loads(ws.recv())['op'] == 'serverInfo'
        assert json.loads(ws.recv())['op'] == 'advertise'
        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 3, 'channelId': 2}]}))
        got = []
        while True:
            f = ws.recv()
            if isinstance(f, str):
                assert json.loads(f)['op'] == 'status'
                return got
            got.append(f)


def test_a_viewer_that_reads_gets_every_frame_in_order():
    """An outbox that can hold all the stand-in sends: nothing dropped, whatever the pace."""
    n = 200
    with _relay(n, 1024, backlog=n + n // 10 + 3) as (up, box):
        got = _reader(box.port, n)
        _until(lambda: box.clients[0].closed is not None, 'the relay to see the viewer leave')
    msgs = [f for f in got if f[0] == 1]
    assert [struct.unpack_from('<IQ', f, 1) for f in msgs] == [(3, k) for k in range(n)]
    assert [struct.unpack('<Q', f[1:])[0] for f in got if f[0] == 2] == list(range(9, n, 10))
    rep = box.report()
    c = rep['clients'][0]
    assert c['dropped'] == 0 and c['sent'] == c['messages'] == n and c['unsent'] == 0
    assert c['closed'] == 'left' and rep['errors'] == [] and rep['dropped'] == 0


def test_the_relay_counts_what_a_stalled_viewer_loses():
    n, size = 200, 64 * 1024          # 2 x 12.8 MB: far beyond any socket's buffers
    with _relay(n, size, backlog=64) as (up, box):
        stalled = _stalled(box.port)
        here = '127.0.0.1:%d' % stalled.getsockname()[1]
        _until(lambda: up.done == 1, 'the stand-in to send everything')
        stalled_box = next(c for c in box.clients if c.address == here)
        _until(lambda: stalled_box.messages == 2 * n and stalled_box.control == 3 + n // 10,
               'the relay to take all of it')
        # the stalled viewer still connected: its counts so far (its writer is stuck)
        rep = box.report()
        s = rep['clients'][0]
        assert s['dropped'] > 0 and s['messages'] == 2 * n
        assert s['messages'] == s['sent'] + s['dropped'] + s['unsent']
        assert set(s['dropped_per_topic']) == {'/a', '/b'}
        assert sum(s['dropped_per_topic'].values()) == s['dropped']
        assert s['control_frames'] == 3 + n // 10 and s['max_queued'] <= 64
        assert s['closed'] is None
        # a second viewer meanwhile is served (the stalled one holds up no one)
        assert len([f for f in _reader(box.port, n) if f[0] == 1]) > 0
        stalled.close()
    rep = box.report()
    s = rep['clients'][0]
    assert s['messages'] == s['sent'] + s['dropped'] + s['unsent'] and s['closed'] is not None
    r = rep['clients'][1]
    assert r['messages'] == r['sent'] + r['dropped'] + r['unsent'] == n
    assert rep['dropped'] == s['dropped'] + r['dropped'] and rep['errors'] == []


def test_a_viewer_that_stopped_reading_is_disconnected_once_its_control_frames_fill_it():
    """Control frames are never dropped: with the outbox full of them the viewer goes
    (1008), counted, and the relay serves the next viewer."""
    from websockets.sync.client import connect
    n = 2000                           # 200 Time frames and 4000 messages of 8 kB
    with _relay(n, 8 * 1024, backlog=8) as (up, box):
        stalled = _stalled_until_cut_off(box)
        assert box.clients[0].closed == 'outbox full of control frames'
        stalled.close()
        with connect(f'ws://127.0.0.1:{box.port}', subprotocols=['foxglove.sdk.v1']) as ws:
            assert json.loads(ws.recv())['op'] == 'serverInfo'
    rep = box.report()
    assert rep['disconnected_queue_full'] == 1
    s = rep['clients'][0]
    assert s['messages'] == s['sent'] + s['dropped'] + s['unsent'] and s['dropped'] > 0


def test_a_port_in_use_is_an_oserror_and_an_absent_server_is_said():
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    held = socket.socket()
    held.bind(('127.0.0.1', 0))
    held.listen(1)
    try:
        with pytest.raises(OSError):
            Outbox('127.0.0.1', held.getsockname()[1], 1).start()
    finally:
        held.close()
    free = socket.socket()
    free.bind(('127.0.0.1', 0))
    dead = free.getsockname()[1]
    free.close()
    box = Outbox('127.0.0.1', 0, dead)
    box.start()
    try:
        with pytest.raises(InvalidStatus) as ei:
            connect(f'ws://127.0.0.1:{box.port}', subprotocols=['foxglove.sdk.v1'])
        assert ei.value.response.status_code == 503
    finally:
        box.stop()
    rep = box.report()
    assert 'not available' in rep['errors'][0] and rep['clients'] == []


def test_the_viewer_gets_the_servers_own_answer_to_its_subprotocols():
    """The relay asks the server with what the viewer offered: an old name offered first
    still gets the one the server speaks; a viewer offering only what the server refuses gets
    the server's refusal (HTTP 400), which is not the server's failure."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    with _relay(3, 8) as (up, box):
        with connect(f'ws://127.0.0.1:{box.port}',
                     subprotocols=['foxglove.websocket.v1', 'foxglove.sdk.v1']) as ws:
            assert ws.subprotocol == 'foxglove.sdk.v1'
            assert json.loads(ws.recv())['op'] == 'serverInfo'
        with pytest.raises(InvalidStatus) as ei:
            connect(f'ws://127.0.0.1:{box.port}', subprotocols=['foxglove.websocket.v1'])
        assert ei.value.response.status_code == 400
        _until(lambda: box.clients and box.clients[0].closed is not None, 'the viewer to leave')
    rep = box.report()
    assert rep['errors'] == [] and len(rep['clients']) == 1
    assert rep['clients'][0]['subprotocol'] == 'foxglove.sdk.v1'


def test_a_disconnected_viewer_that_reads_again_is_counted_once():
    """A viewer disconnected for an outbox full of control frames while a message was being
    written to it, which then reads again: that message is sent or unsent, never both."""
    import select
    # one 4 MB message first, then small ones
    with _relay(300, 8, backlog=4, first=4 * 2**20) as (up, box):
        s = _stalled_until_cut_off(box)
        s.settimeout(30.0)
        while True:                        # now it reads everything, to the end
            r, _, _ = select.select([s], [], [], 30.0)
            if not r or not s.recv(1 << 20):
                break
        s.close()
    c = box.report()['clients'][0]
    assert c['closed'] == 'outbox full of control frames'
    assert c['messages'] == c['sent'] + c['dropped'] + c['unsent'], c
