"""What a live viewer of a run gets (no middleware, no viewer library): which topics, at what
rate, with which time stamp, and the counts that say what it did not get.

The Foxglove bridge (``gw_dynamics.bag.transport.foxglove_node``) feeds every message it
receives through a :class:`Stream` per topic: a message passes if the topic is selected and
its last passed message is at least ``1 / max_rate_hz`` of wall time old (0: every message);
the others are *decimated* (counted). An event topic (published transient local: FDIR
events, acquisition states, ``/gw/status``) is sent whole. A passed message is sent with the simulated time of
its header stamp (bytes 4-12 of its CDR: ``std_msgs/Header`` or ``builtin_interfaces/Time``
first), or the latest ``/clock`` for a type without one.
"""
from __future__ import annotations

import fnmatch
import struct
from dataclasses import dataclass, field

DEFAULT_RATE_HZ = 20.0        # per topic, in wall time: a person reads plots at that rate
CLOCK_TOPIC = '/clock'
EXCLUDED = ('/rosout', '/parameter_events')     # the middleware's own, never streamed


def stamp_ns(cdr: bytes) -> int | None:
    """The time stamp of a CDR message whose first field is a header or a time (sec int32,
    nanosec uint32 after the 4-byte encapsulation header), None if it is too short."""
    if len(cdr) < 12:
        return None
    sec, nsec = struct.unpack_from('<iI', cdr, 4)
    return sec * 1_000_000_000 + nsec


def selected(topic: str, patterns: list[str]) -> bool:
    """Whether ``topic`` is streamed: ``patterns`` are shell-style (``/sc_a/*``, ``*/truth``);
    empty or ``['all']``: every topic."""
    if topic in EXCLUDED:
        return False
    if not patterns or patterns == ['all']:
        return True
    return any(fnmatch.fnmatchcase(topic, p) for p in patterns)


@dataclass
class Stream:
    topic: str
    max_rate_hz: float = DEFAULT_RATE_HZ
    stamped: bool = True            # its type starts with a header / time
    whole: bool = False             # an event topic: never decimated
    received: int = 0
    sent: int = 0
    decimated: int = 0
    _last_wall: float | None = field(default=None, repr=False)

    def offer(self, cdr: bytes, wall_s: float, clock_ns: int) -> int | None:
        """The log time [ns, simulated] to send this message with, or None: decimated."""
        self.received += 1
        if not self.whole and self.max_rate_hz > 0 and self._last_wall is not None and \
                wall_s - self._last_wall < 1.0 / self.max_rate_hz:
            self.decimated += 1
            return None
        self._last_wall = wall_s
        self.sent += 1
        t = stamp_ns(cdr) if self.stamped else None
        return clock_ns if t is None else t

    def report(self) -> dict:
        return {'received': self.received, 'sent': self.sent, 'decimated': self.decimated,
                'whole': self.whole}


class TimeThrottle:
    """The simulated time told to the viewers at most every ``period_s`` of wall time (a
    viewer that falls behind on it is disconnected by the server: it is never dropped)."""

    def __init__(self, period_s: float = 0.05):
        self.period_s = period_s
        self._last: float | None = None

    def due(self, wall_s: float) -> bool:
        if self._last is not None and wall_s - self._last < self.period_s:
            return False
        self._last = wall_s
        return True
