"""What a live viewer of a run gets (no middleware, no viewer library): which topics, at what
rate, with which time stamp, and the counts that say what it did not get.

The Foxglove bridge (``gw_dynamics.bag.transport.foxglove_node``) feeds every message it
receives through a :class:`Stream` per topic: a message passes if the topic is selected and
its last passed message is at least ``1 / max_rate_hz`` of wall time old (0: every message);
the others are *decimated* (counted). Besides the run's topics the viewer gets, per
spacecraft, ``/gw/live/sc_X/attitude_errors`` (:class:`ErrorPairs`): the attitude estimation
and measurement errors against the truth, computed in the bridge (ground side, as the
report does; the flight software never sees them; JSON, only while a viewer subscribes). An event topic (published transient local: FDIR
events, acquisition states, ``/gw/status``) is sent whole. A passed message is sent with the simulated time of
its header stamp (bytes 4-12 of its CDR: ``std_msgs/Header`` or ``builtin_interfaces/Time``
first), or the latest ``/clock`` for a type without one.
"""
from __future__ import annotations

import fnmatch
import json
import struct
from dataclasses import dataclass, field

from gw_dynamics.framework import quaternion as Q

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


LIVE_PREFIX = '/gw/live/'
ERRORS_SCHEMA = {
    'title': 'gw-pointing attitude errors against the truth (ground side, live)',
    'type': 'object',
    'properties': {
        'step': {'type': 'integer'},
        'estimation_error_rad': {'type': 'array', 'items': {'type': 'number'},
                                 'description': 'rotation vector of q_true* (x) q_est [rad], b frame'},
        'measurement_error_rad': {'type': 'array', 'items': {'type': 'number'},
                                  'description': 'rotation vector of q_true* (x) q_star_tracker [rad]'},
    },
}


def errors_topic(sc: str) -> str:
    return f'{LIVE_PREFIX}sc_{sc}/attitude_errors'


class ErrorPairs:
    """One spacecraft's truth against what its sensors and navigation made of it, step by
    step: the estimation error and the star tracker's measurement error, rotation vectors of
    q_true* (x) q [rad] (the report's definition), once the estimate of a step arrives (the
    truth and the frame of a step come first: they are its inputs). The latest ``keep`` steps
    of truth and measurement are held."""

    def __init__(self, keep: int = 600):
        self.keep = keep
        self.truth: dict[int, object] = {}
        self.meas: dict[int, object] = {}

    def _hold(self, d: dict, step: int, q) -> None:
        d[step] = q
        if len(d) > self.keep:
            for k in sorted(d)[:len(d) - self.keep]:
                del d[k]

    def truth_at(self, step: int, q_bi) -> None:
        self._hold(self.truth, step, q_bi)

    def measured_at(self, step: int, q_bi) -> None:
        """The star tracker's sample of a step (None: it had none)."""
        if q_bi is not None:
            self._hold(self.meas, step, q_bi)

    def estimate_at(self, step: int, q_bi) -> dict | None:
        """The errors of a step once its estimate (None: no valid estimate) arrives."""
        qt = self.truth.get(step)
        if qt is None or q_bi is None:
            return None
        qc = Q.conj(qt)
        out = {'step': step,
               'estimation_error_rad': [float(x) for x in Q.to_rotvec(Q.mul(qc, q_bi))]}
        qm = self.meas.get(step)
        if qm is not None:
            out['measurement_error_rad'] = [float(x) for x in Q.to_rotvec(Q.mul(qc, qm))]
        return out

    @staticmethod
    def encode(errors: dict) -> bytes:
        return json.dumps(errors, separators=(',', ':')).encode()
