"""Per-client outboxes in front of the Foxglove SDK's WebSocket server: what a slow viewer
loses is counted, per client and per topic.

The SDK's server (``foxglove.start_server``) speaks the protocol and keeps a queue per
client that drops a slow client's oldest messages, but it reports no number (its Rust
``send_lossy`` keeps the count to itself; the log line "outbox for client ... full" is
throttled to one every 30 s). So the SDK's server listens on a loopback port of its own and
this relay is what viewers connect to: one upstream connection to the SDK per viewer, opened
before the viewer's handshake is answered with what the viewer offered, so the viewer gets
the SDK's own answer (its subprotocol, or its refusal with the SDK's HTTP status); then every
frame passed on unchanged both ways (the protocol is the SDK's; the relay reads only the
frames' kinds and, to name topics, the advertise and subscribe messages). It reads the SDK's
side as fast as it comes (the SDK's own queue never fills), and each viewer's frames wait in
that viewer's outbox until its socket takes them:

- a message (binary opcode 1, ``MessageData``) is dropped from a full outbox oldest first,
  and counted (``dropped``, ``dropped_per_topic``);
- a control frame (the JSON messages, the server's time, service and asset replies) is never
  dropped; a viewer whose outbox is full of them has stopped reading and is disconnected
  (close code 1008), as the SDK does;
- per viewer, every message that came for it is sent (handed to its socket), dropped, or
  still unsent when it left (queued, or being written when the connection was cut):
  ``messages == sent + dropped + unsent`` (tested).

No rclpy: the bridge (:mod:`gw_dynamics.bag.transport.foxglove_node`) starts it in a thread
of its own with :meth:`Outbox.start` and reads :meth:`Outbox.report` at the end.
"""
from __future__ import annotations

import asyncio
import collections
import json
import socket
import struct
import threading
from typing import Any

OP_MESSAGE_DATA = 0x01
QUEUE_FULL = 'outbox full of control frames'
CLOSE_QUEUE_FULL = 1008           # policy violation: the viewer stopped reading
CLOSE_GOING_AWAY = 1001
CLOSE_UPSTREAM = 1011
# each viewer's kernel send buffer (Linux doubles it): what a slow viewer has not taken waits
# in its outbox, where it is counted, not by the megabyte in an autotuned socket buffer
# (seconds late); 512 kB in flight still carries ~5 MB/s to a viewer 100 ms away
SNDBUF_BYTES = 256 * 1024


def is_message(frame) -> bool:
    """A frame the outbox may drop: a binary ``MessageData`` (opcode 1)."""
    return isinstance(frame, (bytes, bytearray)) and len(frame) >= 5 and frame[0] == OP_MESSAGE_DATA


class ClientBox:
    """One viewer's outbox and counts (no I/O: :class:`Outbox` feeds it)."""

    def __init__(self, number: int, address: str, subprotocol: str, backlog: int):
        if backlog < 1:
            raise ValueError(f'the outbox must hold at least one frame, got {backlog}')
        self.number, self.address, self.subprotocol = number, address, subprotocol
        self.backlog = backlog
        self.q: collections.deque = collections.deque()
        self.messages = 0            # MessageData frames that came for this viewer
        self.sent = 0                # ... its socket took
        self.dropped = 0             # ... dropped from its full outbox
        self.unsent = 0              # ... still queued (or in flight) when it left
        self.in_flight = 0           # 1 while a message is being written to its socket
        self.control = 0             # control frames that came for it (never dropped)
        self.max_queued = 0
        self.closed: str | None = None
        self._sub_channel: dict[int, int] = {}      # its subscription id -> channel id
        self._dropped_sub: collections.Counter = collections.Counter()
        self._dropped_channel: collections.Counter = collections.Counter()

    def offer(self, frame) -> bool:
        """Queue a frame from the server; False if it cannot be queued (the outbox is full of
        control frames: the viewer has stopped reading and is to be disconnected)."""
        msg = is_message(frame)
        if msg:
            self.messages += 1
        else:
            self.control += 1
        if len(self.q) >= self.backlog:
            for i, old in enumerate(self.q):
                if is_message(old):
                    del self.q[i]
                    self._count_drop(old)
                    break
            else:
                if msg:                # nothing older to drop: this one goes
                    self._count_drop(frame)
                    return True
                return False
        self.q.append(frame)
        self.max_queued = max(self.max_queued, len(self.q))
        return True

    def _count_drop(self, frame) -> None:
        self.dropped += 1
        sub = struct.unpack_from('<I', frame, 1)[0]
        ch = self._sub_channel.get(sub)
        if ch is None:
            self._dropped_sub[sub] += 1
        else:
            self._dropped_channel[ch] += 1

    def from_client(self, frame) -> None:
        """Note the viewer's subscriptions (which channel each subscription id is), for the
        per-topic counts."""
        if not isinstance(frame, str):
            return
        try:
            m = json.loads(frame)
        except ValueError:
            return
        if not isinstance(m, dict):
            return
        if m.get('op') == 'subscribe':
            for s in m.get('subscriptions') or []:
                try:
                    self._sub_channel[int(s['id'])] = int(s['channelId'])
                except (KeyError, TypeError, ValueError):
                    pass
        # an unsubscribed id keeps its channel: its frames still queued are counted by name

    def left(self, reason: str) -> None:
        """The viewer left (or was disconnected): what was queued for it, or being written,
        is unsent."""
        if self.closed is None:
            self.closed = reason
        self.unsent += self.in_flight + sum(1 for f in self.q if is_message(f))
        self.in_flight = 0
        self.q.clear()

    def report(self, topics: dict[int, str]) -> dict[str, Any]:
        per: collections.Counter = collections.Counter()
        for ch, n in self._dropped_channel.items():
            per[topics.get(ch, f'channel {ch}')] += n
        for sub, n in self._dropped_sub.items():
            per[f'subscription {sub}'] += n
        return {'client': self.number, 'address': self.address, 'subprotocol': self.subprotocol,
                'messages': self.messages, 'sent': self.sent, 'dropped': self.dropped,
                'unsent': self.unsent + self.in_flight + sum(1 for f in self.q if is_message(f)),
                'dropped_per_topic': dict(sorted(per.items())), 'control_frames': self.control,
                'max_queued': self.max_queued, 'closed': self.closed}


class Outbox:
    """The relay: listens on ``host:port`` (0: any free port, :attr:`port` says which) and
    passes each viewer on to the SDK's server at ``ws://127.0.0.1:upstream_port``."""

    def __init__(self, host: str, port: int, upstream_port: int, backlog: int = 4096,
                 max_client_frame: int = 16 * 2**20, sndbuf_bytes: int | None = SNDBUF_BYTES):
        self.host, self.port, self.upstream_port = host, port, upstream_port
        self.backlog = int(backlog)
        if self.backlog < 1:
            raise ValueError(f'--backlog must be >= 1, got {backlog}')
        self.max_client_frame = max_client_frame
        self.sndbuf_bytes = sndbuf_bytes
        self.clients: list[ClientBox] = []
        self.topics: dict[int, str] = {}             # channel id -> topic (the advertisements)
        self.errors: list[str] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server = None
        self._conns: set = set()
        self._upstream: dict = {}          # a viewer's connection -> its upstream, until handled
        self._stopping = False
        self._final: dict | None = None

    # ---------------------------------------------------------------- lifecycle
    def start(self, timeout_s: float = 30.0) -> None:
        """Listen (in a thread of its own); OSError if the port cannot be had."""
        loop = asyncio.new_event_loop()
        self._loop = loop
        self._thread = threading.Thread(target=loop.run_forever, name='ws_outbox', daemon=True)
        self._thread.start()
        fut = asyncio.run_coroutine_threadsafe(self._listen(), loop)
        try:
            fut.result(timeout_s)
        except BaseException:
            self._halt()
            raise

    def stop(self, timeout_s: float = 15.0) -> None:
        """Disconnect every viewer (1001, going away) and stop listening."""
        if self._loop is None:
            return
        try:
            asyncio.run_coroutine_threadsafe(self._close(), self._loop).result(timeout_s)
        except Exception as exc:  # noqa: BLE001 - stopping must not lose the report
            self.errors.append(f'stopping the relay: {type(exc).__name__}: {exc}')
        self._halt()

    def _halt(self) -> None:
        loop, self._loop = self._loop, None
        if loop is not None:
            loop.call_soon_threadsafe(loop.stop)
            if self._thread is not None:
                self._thread.join(10.0)
            if not loop.is_running():
                loop.close()

    def report(self) -> dict[str, Any]:
        """Per viewer: its messages, sent, dropped (per topic), unsent; and the totals. After
        :meth:`stop`, the counts as the relay's own thread took them when it stopped."""
        if self._final is not None:
            return self._final
        return self._snapshot()

    def _snapshot(self) -> dict[str, Any]:
        clients = [c.report(self.topics) for c in self.clients]
        return {'backlog_per_client': self.backlog, 'clients': clients,
                'dropped': sum(c['dropped'] for c in clients),
                'disconnected_queue_full': sum(1 for c in self.clients
                                               if c.closed == QUEUE_FULL),
                'errors': list(self.errors)}

    # ---------------------------------------------------------------- the relay
    async def _listen(self) -> None:
        from websockets.asyncio.server import serve
        self._server = await serve(self._handle, self.host, self.port,
                                   process_request=self._open_upstream,
                                   process_response=self._handshake_done,
                                   select_subprotocol=self._select, compression=None,
                                   ping_interval=None, max_size=self.max_client_frame,
                                   max_queue=64, server_header=None)
        self.port = self._server.sockets[0].getsockname()[1]

    async def _open_upstream(self, conn, request):
        """Before the viewer's handshake is answered: its connection to the SDK's server,
        offering what the viewer offered, so the viewer gets the SDK's answer (its
        subprotocol, or its refusal: the HTTP status it gave)."""
        from websockets.asyncio.client import connect
        from websockets.exceptions import InvalidStatus
        if self._stopping:
            return conn.respond(503, 'the run is ending\n')
        offered = [p.strip() for h in request.headers.get_all('Sec-WebSocket-Protocol')
                   for p in h.split(',') if p.strip()]
        try:
            up = await connect(f'ws://127.0.0.1:{self.upstream_port}', subprotocols=offered or None,
                               compression=None, ping_interval=None, max_size=None,
                               max_queue=None, open_timeout=10)
        except InvalidStatus as exc:            # the viewer's request, refused by the SDK
            return conn.respond(exc.response.status_code,
                                f'refused by the server: {exc.response.reason_phrase}\n')
        except Exception as exc:  # noqa: BLE001 - the server gone: said to the viewer, reported
            self.errors.append(f'a viewer at {conn.remote_address}: the SDK server is not '
                               f'available: {type(exc).__name__}: {exc}')
            return conn.respond(503, 'the server is not available\n')
        self._upstream[conn] = up
        return None

    def _select(self, conn, offered):
        up = self._upstream.get(conn)
        return None if up is None else up.subprotocol

    async def _handshake_done(self, conn, request, response):
        if response.status_code != 101:         # the viewer's handshake failed after all
            up = self._upstream.pop(conn, None)
            if up is not None:
                await up.close()
        return None

    async def _close(self) -> None:
        self._stopping = True
        if self._server is not None:
            self._server.close(close_connections=False)

        async def close(conn):
            try:
                await asyncio.wait_for(conn.close(CLOSE_GOING_AWAY, 'the run ended'), 3.0)
            except Exception:  # noqa: BLE001 - a viewer that does not read is cut off
                conn.transport.abort()
        await asyncio.gather(*(close(c) for c in list(self._conns)))
        if self._server is not None:
            try:
                await asyncio.wait_for(self._server.wait_closed(), 10.0)
            except asyncio.TimeoutError:
                self.errors.append('stopping the relay: a viewer\'s handler did not end in 10 s')
        for up in list(self._upstream.values()):
            await up.close()
        self._upstream.clear()
        self._final = self._snapshot()           # on the loop's thread: consistent

    async def _handle(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed
        up = self._upstream.pop(ws, None)
        if up is None:                           # (process_request answered otherwise)
            await ws.close(CLOSE_UPSTREAM, 'the server is not available')
            return
        peer = ws.remote_address
        box = ClientBox(len(self.clients) + 1, f'{peer[0]}:{peer[1]}' if peer else '?',
                        ws.subprotocol or '', self.backlog)
        self.clients.append(box)
        if self._stopping:                       # came while the relay stops
            box.left('the run ended')
            await up.close()
            await ws.close(CLOSE_GOING_AWAY, 'the run ended')
            return
        self._conns.add(ws)
        sock = ws.transport.get_extra_info('socket')
        if sock is not None and self.sndbuf_bytes:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, int(self.sndbuf_bytes))
        ready = asyncio.Event()
        try:
            async def server_to_box():
                async for frame in up:
                    if isinstance(frame, str):
                        self._note_advertisement(frame)
                    if not box.offer(frame):
                        box.closed = QUEUE_FULL      # closed below, the writer stopped first
                        return
                    ready.set()

            async def box_to_client():
                while True:
                    await ready.wait()
                    while box.q:
                        frame = box.q.popleft()
                        msg = is_message(frame)
                        box.in_flight = int(msg)
                        await ws.send(frame)
                        if ws.close_code == 1006:    # aborted while it drained: not sent
                            return
                        box.in_flight = 0
                        if msg:
                            box.sent += 1
                    ready.clear()

            async def client_to_server():
                async for frame in ws:
                    box.from_client(frame)
                    await up.send(frame)

            tasks = [asyncio.ensure_future(c()) for c in (server_to_box, box_to_client,
                                                          client_to_server)]
            try:
                done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
            why = 'the run ended' if self._stopping else 'left'
            for t in done:
                exc = t.exception()
                if exc is not None and not isinstance(exc, ConnectionClosed):
                    why = f'{type(exc).__name__}: {exc}'
                    self.errors.append(f'client {box.number}: {why}')
            if up.close_code is not None and ws.close_code is None and box.closed is None:
                why = 'the server closed'
            full = box.closed == QUEUE_FULL
            box.left(why)
            await up.close()
            if full:
                await ws.close(CLOSE_QUEUE_FULL, 'outbox full: the client does not read')
            else:
                await ws.close(CLOSE_GOING_AWAY if why == 'the server closed' else 1000)
        finally:
            box.left('left')
            self._conns.discard(ws)
            await up.close()

    def _note_advertisement(self, frame: str) -> None:
        try:
            m = json.loads(frame)
        except ValueError:
            return
        if isinstance(m, dict) and m.get('op') == 'advertise':
            for c in m.get('channels') or []:
                try:
                    self.topics[int(c['id'])] = str(c['topic'])
                except (KeyError, TypeError, ValueError):
                    pass
