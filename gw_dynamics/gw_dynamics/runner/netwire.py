"""A wire with latency between network namespaces, in user space.

``scripts/netns_run.sh --latency-ms N`` joins its hosts with this instead of a bridge when
latency is asked for: the kernel's delay queue (``tc netem``, sch_netem) is not in every
kernel (not in the one CI runs on), and neither is any other qdisc that holds packets to a
departure time (fq, etf). Each host's namespace gets a TUN device ``eth0`` (a point-to-point
IP interface: no ARP) with its address; every IPv4 packet a host sends comes out of its TUN
file descriptor here, waits ``latency`` on a queue ordered by due time, and is written into
the TUN device of the host that owns its destination address. One-way latency between any
two hosts is then ``latency`` (as netem on each host's egress would give), packets keep
their order, nothing is dropped unless its host's link is down or its address unknown.

A packet is held at least ``latency``; how much longer (the thread's wake-up, the machine's
load) is measured for every packet and reported in :meth:`Wire.stats`. The wire forwards
IPv4 only (the hosts' IPv6 is switched off) and reads its packets whole (up to 64 kB: IP
fragments of larger datagrams travel as they are).

No ROS here: plain file descriptors, ``poll`` and a heap.
"""
from __future__ import annotations

import fcntl
import heapq
import os
import select
import struct
import threading
import time

TUNSETIFF = 0x400454ca
IFF_TUN = 0x0001
IFF_NO_PI = 0x1000
BIN_S = 1e-4                      # lateness histogram: 0.1 ms bins
N_BINS = 2000                     # up to 200 ms, the last bin takes the rest


def open_tun(name: str) -> int:
    """A new TUN device ``name`` (IP packets, no packet-info header), non-blocking; it exists
    while the returned descriptor is open, also after the device is moved to another
    namespace."""
    if len(name.encode()) > 15:
        raise ValueError(f'interface name {name!r} is longer than 15 bytes')
    fd = os.open('/dev/net/tun', os.O_RDWR | os.O_NONBLOCK)
    try:
        fcntl.ioctl(fd, TUNSETIFF, struct.pack('16sH', name.encode(), IFF_TUN | IFF_NO_PI))
    except OSError:
        os.close(fd)
        raise
    return fd


def _ipv4(address: str) -> bytes:
    parts = [int(x) for x in address.split('.')]
    if len(parts) != 4 or not all(0 <= x <= 255 for x in parts):
        raise ValueError(f'not an IPv4 address: {address!r}')
    return bytes(parts)


class Wire:
    """Carries IPv4 packets between attached TUN descriptors, each held ``latency_s``."""

    def __init__(self, latency_s: float):
        if not latency_s >= 0:
            raise ValueError(f'latency must be >= 0 s, not {latency_s!r}')
        self.latency_s = float(latency_s)
        self._fd_of: dict[bytes, int] = {}          # destination address -> its host's TUN
        self._host_of_fd: dict[int, str] = {}
        self._queue: list[tuple[float, int, int, bytes, float]] = []
        self._seq = 0
        self._thread: threading.Thread | None = None
        self._stop_r, self._stop_w = os.pipe()
        self.error: BaseException | None = None
        self.sent = {}                                # host -> packets read from it
        self.bytes = 0
        self.delivered = 0
        self.dropped_down = 0                         # the destination's link was down
        self.dropped_unknown = 0                      # no host has the destination address
        self.not_ipv4 = 0
        self.max_queued = 0
        self.gone: list = []                          # hosts whose descriptor hung up
        self.hold_min_s = float('inf')
        self.hold_max_s = 0.0
        self._late = [0] * N_BINS                     # hold - latency, in BIN_S bins

    def attach(self, host: str, address: str, fd: int) -> None:
        self._fd_of[_ipv4(address)] = fd
        self._host_of_fd[fd] = host
        self.sent[host] = 0

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name='netwire', daemon=True)
        self._thread.start()

    def stop(self) -> dict:
        """Stops the thread (packets still queued are dropped) and returns :meth:`stats`."""
        if self._thread is not None:
            os.write(self._stop_w, b'x')
            self._thread.join(10)
            self._thread = None
        for fd in (self._stop_r, self._stop_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._stop_r = self._stop_w = -1
        return self.stats()

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:          # noqa: BLE001 - reported by stats() and the caller
            self.error = exc

    def _loop(self) -> None:
        poll = select.poll()
        for fd in self._host_of_fd:
            poll.register(fd, select.POLLIN)
        poll.register(self._stop_r, select.POLLIN)
        q = self._queue
        clock = time.monotonic
        while True:
            timeout_ms = None
            if q:
                timeout_ms = max(0.0, (q[0][0] - clock()) * 1e3)
                timeout_ms = int(timeout_ms) + (timeout_ms > int(timeout_ms))   # never early
            for fd, ev in poll.poll(timeout_ms):
                if fd == self._stop_r:
                    return
                if ev & select.POLLIN:
                    self._read_all(fd)
                elif ev & (select.POLLHUP | select.POLLERR | select.POLLNVAL):
                    poll.unregister(fd)          # its device is gone: no more to read there
                    self.gone.append(self._host_of_fd.get(fd, fd))
            now = clock()
            while q and q[0][0] <= now:
                _due, _n, dst, pkt, t_in = heapq.heappop(q)
                try:
                    os.write(dst, pkt)
                except OSError:            # EIO: that host's link is down
                    self.dropped_down += 1
                    continue
                self.delivered += 1
                hold = now - t_in
                self.hold_min_s = min(self.hold_min_s, hold)
                self.hold_max_s = max(self.hold_max_s, hold)
                self._late[min(N_BINS - 1, max(0, int((hold - self.latency_s) / BIN_S)))] += 1

    def _read_all(self, fd: int) -> None:
        host = self._host_of_fd[fd]
        while True:
            try:
                pkt = os.read(fd, 65536)
            except BlockingIOError:
                return
            except OSError:                # the device went away or down
                return
            if not pkt:
                return
            t_in = time.monotonic()
            if len(pkt) < 20 or pkt[0] >> 4 != 4:
                self.not_ipv4 += 1
                continue
            dst = self._fd_of.get(pkt[16:20])
            if dst is None:
                self.dropped_unknown += 1
                continue
            self.sent[host] += 1
            self.bytes += len(pkt)
            self._seq += 1
            heapq.heappush(self._queue, (t_in + self.latency_s, self._seq, dst, pkt, t_in))
            self.max_queued = max(self.max_queued, len(self._queue))

    def stats(self) -> dict:
        """What the wire carried and how long it held each packet (hold = latency + late)."""
        n = sum(self._late)

        def late_pct(p):
            if n == 0:
                return None
            k, acc = 0, 0
            for k, c in enumerate(self._late):
                acc += c
                if acc >= p / 100 * n:
                    break
            return round((k + 1) * BIN_S * 1e3, 3)      # upper edge of its bin, ms
        return {'latency_ms': self.latency_s * 1e3, 'packets_sent': dict(self.sent),
                'bytes': self.bytes, 'delivered': self.delivered,
                'dropped_link_down': self.dropped_down, 'dropped_unknown_address': self.dropped_unknown,
                'not_ipv4': self.not_ipv4, 'queued_at_stop': len(self._queue),
                'max_queued': self.max_queued, 'hung_up': list(self.gone),
                'hold_min_ms': None if n == 0 else round(self.hold_min_s * 1e3, 4),
                'hold_max_ms': None if n == 0 else round(self.hold_max_s * 1e3, 4),
                'late_p50_ms': late_pct(50), 'late_p99_ms': late_pct(99),
                'error': None if self.error is None else repr(self.error)}
