"""The latency wire between namespaces (gw_dynamics.runner.netwire), on stand-in devices:
a SOCK_SEQPACKET pair per host keeps packet boundaries as a TUN descriptor does, so the wire
is tested without root. Every packet reaches the host that owns its destination address,
in order, and is never delivered before the latency (a lower bound: the machine's load can
only make it later); what cannot be delivered is counted, not lost silently."""
import socket
import struct
import time

import pytest

from gwtest.guard import until

from gw_dynamics.runner import netwire as W

ADDR = {'u': '10.231.9.1', 'a': '10.231.9.2', 'b': '10.231.9.3'}


def ipv4(src: str, dst: str, payload: bytes) -> bytes:
    """An IPv4 header (no options, checksum left 0: the wire reads only the addresses)."""
    return struct.pack('!BBHHHBBH4s4s', 0x45, 0, 20 + len(payload), 0, 0, 64, 17, 0,
                       socket.inet_aton(src), socket.inet_aton(dst)) + payload


@pytest.fixture
def wire():
    made = []

    def make(latency_s):
        w = W.Wire(latency_s)
        ends = {}
        for host, addr in ADDR.items():
            inside, outside = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            outside.setblocking(False)
            inside.settimeout(5)
            w.attach(host, addr, outside.fileno())
            ends[host] = (inside, outside)
            made.append((inside, outside))
        w.start()
        made.append(w)
        return w, {h: e[0] for h, e in ends.items()}
    yield make
    for x in reversed(made):
        if isinstance(x, W.Wire):
            x.stop()
        else:
            for s in x:
                s.close()


def test_packets_reach_the_owner_of_their_address_in_order_never_early(wire):
    w, host = wire(0.02)
    sent = [ipv4(ADDR['a'], ADDR['b'], b'p%03d' % i + bytes(i * 100)) for i in range(30)]
    back = ipv4(ADDR['b'], ADDR['u'], b'to the universe')
    t0 = time.monotonic()
    for p in sent:
        host['a'].send(p)
    host['b'].send(back)
    got = [host['b'].recv(70000) for _ in sent]
    t_first = time.monotonic() - t0
    assert got == sent
    assert host['u'].recv(70000) == back
    assert t_first >= 0.02
    until(lambda: w.stats()['delivered'] == 31)      # counted just after the hand-over
    s = w.stats()
    assert s['packets_sent'] == {'u': 0, 'a': 30, 'b': 1}
    assert s['delivered'] == 31 and s['bytes'] == sum(map(len, sent)) + len(back)
    assert s['hold_min_ms'] >= 20.0
    assert s['late_p50_ms'] is not None and s['late_p99_ms'] >= s['late_p50_ms']
    assert s['dropped_link_down'] == s['dropped_unknown_address'] == s['not_ipv4'] == 0


def test_a_wire_without_latency_forwards_at_once(wire):
    w, host = wire(0.0)
    p = ipv4(ADDR['u'], ADDR['a'], b'x' * 1400)
    host['u'].send(p)
    assert host['a'].recv(70000) == p
    until(lambda: w.stats()['delivered'] == 1)
    assert w.stats()['hold_min_ms'] >= 0.0


def test_what_cannot_be_delivered_is_counted(wire):
    w, host = wire(0.0)
    host['a'].send(ipv4(ADDR['a'], '10.231.9.77', b'nobody'))        # no host has it
    host['a'].send(b'\x60' + bytes(60))                             # IPv6
    host['a'].send(b'\x45\x00')                                     # too short for IPv4
    host['b'].close()                                               # b's link goes away
    host['a'].send(ipv4(ADDR['a'], ADDR['b'], b'lost'))
    host['a'].send(ipv4(ADDR['a'], ADDR['u'], b'marker'))
    assert host['u'].recv(100).endswith(b'marker')                  # everything before it is handled
    until(lambda: w.stats()['delivered'] == 1)
    s = w.stats()
    assert (s['dropped_unknown_address'], s['not_ipv4'], s['dropped_link_down']) == (1, 2, 1)
    assert s['error'] is None


def test_stop_reports_what_was_still_queued():
    a_in, a_out = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    b_in, b_out = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    a_out.setblocking(False)
    w = W.Wire(60.0)
    w.attach('a', ADDR['a'], a_out.fileno())
    w.attach('b', ADDR['b'], b_out.fileno())
    w.start()
    a_in.send(ipv4(ADDR['a'], ADDR['b'], b'held'))
    deadline = time.monotonic() + 30
    while w.stats()['packets_sent']['a'] == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    s = w.stop()
    assert s['queued_at_stop'] == 1 and s['delivered'] == 0 and s['hold_min_ms'] is None
    for x in (a_in, a_out, b_in, b_out):
        x.close()


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match='latency'):
        W.Wire(float('nan'))
    with pytest.raises(ValueError, match='latency'):
        W.Wire(-1e-3)
    with pytest.raises(ValueError, match='IPv4'):
        W.Wire(0).attach('a', '10.231.300.1', 5)
    with pytest.raises(ValueError, match='15 bytes'):
        W.open_tun('a' * 16)
