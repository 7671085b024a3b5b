"""What a live viewer of a run gets (no middleware, no viewer library): which topics, at what
rate, with which time stamp, and the counts that say what it did not get.

The Foxglove bridge (``gw_dynamics.bag.transport.foxglove_node``) feeds every message it
receives through a :class:`Stream` per topic: a message passes if the topic is selected and
its last passed message is at least ``1 / max_rate_hz`` of wall time old (0: every message);
the others are *decimated* (counted). Besides the run's topics the viewer gets, per
spacecraft, ``/gw/live/sc_X/attitude_errors`` (:class:`ErrorPairs`): the attitude estimation
and measurement errors against the truth, computed in the bridge (ground side, as the
report does; the flight software never sees them; JSON, only while a viewer subscribes), and
``/gw/live/constellation`` (:class:`Constellation`): a Foxglove 3D scene of the spacecraft, the
arms coloured by their acquisition state and the Sun direction. An event topic (published transient local: FDIR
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
from gw_dynamics.framework.constants import bench_towards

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


# ------------------------------------------------------------------------------ 3D scene
CONSTELLATION_TOPIC = f'{LIVE_PREFIX}constellation'
SCENE_FRAME = 'constellation'          # axes of frame i (J2000), origin the spacecraft's centroid
SCENE_UNIT_M = 1e9                     # one scene unit = 1e6 km (an arm is ~3 units)
# the part of Foxglove's foxglove.SceneUpdate JSON schema these scenes use (the app knows the
# schema by its name; the WebSocket protocol wants a JSON schema with it)
_VEC3 = {'type': 'object', 'properties': {k: {'type': 'number'} for k in 'xyz'}}
_QUAT = {'type': 'object', 'properties': {k: {'type': 'number'} for k in 'xyzw'}}
_COLOR = {'type': 'object', 'properties': {k: {'type': 'number'} for k in 'rgba'}}
_TIME = {'type': 'object', 'properties': {'sec': {'type': 'integer'}, 'nsec': {'type': 'integer'}}}
_POSE = {'type': 'object', 'properties': {'position': _VEC3, 'orientation': _QUAT}}
SCENE_SCHEMA = {
    'title': 'foxglove.SceneUpdate',
    'description': 'gw-pointing: the constellation (spacecraft, laser links and their '
                   'acquisition state, the Sun direction), ground side, live; 1 unit = 1e6 km',
    'type': 'object',
    'properties': {
        'deletions': {'type': 'array', 'items': {'type': 'object', 'properties': {
            'timestamp': _TIME, 'type': {'type': 'integer'}, 'id': {'type': 'string'}}}},
        'entities': {'type': 'array', 'items': {'type': 'object', 'properties': {
            'timestamp': _TIME, 'frame_id': {'type': 'string'}, 'id': {'type': 'string'},
            'lifetime': _TIME, 'frame_locked': {'type': 'boolean'},
            'metadata': {'type': 'array', 'items': {'type': 'object', 'properties': {
                'key': {'type': 'string'}, 'value': {'type': 'string'}}}},
            'spheres': {'type': 'array', 'items': {'type': 'object', 'properties': {
                'pose': _POSE, 'size': _VEC3, 'color': _COLOR}}},
            'lines': {'type': 'array', 'items': {'type': 'object', 'properties': {
                'type': {'type': 'integer'}, 'pose': _POSE, 'thickness': {'type': 'number'},
                'scale_invariant': {'type': 'boolean'}, 'points': {'type': 'array', 'items': _VEC3},
                'color': _COLOR}}},
            'arrows': {'type': 'array', 'items': {'type': 'object', 'properties': {
                'pose': _POSE, 'shaft_length': {'type': 'number'}, 'shaft_diameter': {'type': 'number'},
                'head_length': {'type': 'number'}, 'head_diameter': {'type': 'number'},
                'color': _COLOR}}},
            'texts': {'type': 'array', 'items': {'type': 'object', 'properties': {
                'pose': _POSE, 'billboard': {'type': 'boolean'}, 'font_size': {'type': 'number'},
                'scale_invariant': {'type': 'boolean'}, 'color': _COLOR, 'text': {'type': 'string'}}}},
        }}},
    },
}
# a link's colour by its acquisition state (the worse of its two ends)
_LINK_COLOURS = {'tracking': (0.2, 0.8, 0.3), 'acquiring': (1.0, 0.7, 0.1),
                 'failed': (0.9, 0.2, 0.2), 'idle': (0.5, 0.5, 0.5)}
_SC_COLOUR = (0.35, 0.6, 1.0)
_SUN_COLOUR = (1.0, 0.85, 0.2)
TRACKING, FAILED, IDLE = 7, 8, 0           # gw_msgs/AcquisitionStatus states


def _v(p) -> dict:
    return {'x': float(p[0]), 'y': float(p[1]), 'z': float(p[2])}


def _rgba(c, a: float = 1.0) -> dict:
    return {'r': c[0], 'g': c[1], 'b': c[2], 'a': a}


def _pose(p=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0)) -> dict:
    return {'position': _v(p), 'orientation': {'x': q[0], 'y': q[1], 'z': q[2], 'w': q[3]}}


def _x_to(d) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation that takes the x axis onto the unit vector ``d``."""
    import math
    w = 1.0 + d[0]
    if w < 1e-9:                                   # d = -x: half a turn about z
        return (0.0, 0.0, 1.0, 0.0)
    x, y, z = 0.0, -d[2], d[1]
    n = math.sqrt(w * w + y * y + z * z)
    return (x / n, y / n, z / n, w / n)


class Constellation:
    """The constellation as a Foxglove 3D scene, step by step, from the spacecraft's truth
    (positions, lasers) and their acquisition reports: a sphere per spacecraft, a line per
    arm coloured by the state of its acquisition (tracking, acquiring, failed, idle: the
    worse of its two ends; without any report, tracking while both ends' lasers are on), and
    an arrow towards the Sun. Positions are relative to the centroid, in 1e6 km, on frame i's
    axes. A scene is made once every spacecraft's truth of a step is there."""

    def __init__(self, spacecraft=(), keep: int = 50):
        self.set_spacecraft(spacecraft)
        self.keep = keep
        self.truth: dict[int, dict[int, tuple]] = {}     # step -> sc index -> (r_i_m, laser_on)
        self.acq: dict[tuple[str, int], tuple[int, str]] = {}   # (link, sc index) -> state

    def acquisition(self, sc: str, link: str, state: int, state_name: str) -> None:
        """A spacecraft's report on one arm (named either way round, 'A-C' or 'C-A': the
        acquisition sequence names an arm by its transmitter first)."""
        ends = frozenset(link.upper().split('-'))
        if len(ends) == 2 and ends <= set('ABC') and sc in 'abc':
            self.acq[(ends, 'abc'.index(sc))] = (int(state), state_name)

    def set_spacecraft(self, spacecraft) -> None:
        """The run's spacecraft (the bridge learns them from the topics it discovers)."""
        from gw_dynamics.framework.constants import ARM_NAMES, ARMS
        self.sc = sorted(set(spacecraft))
        self.idx = {s: 'abc'.index(s) for s in self.sc}
        self.arms = [(a, b, name) for (a, b), name in zip(ARMS, ARM_NAMES)
                     if 'abc'[a] in self.idx and 'abc'[b] in self.idx]

    def truth_at(self, sc: str, step: int, r_i_m, laser_on) -> dict | None:
        """Records a spacecraft's truth; what :meth:`scene` needs of ``step`` once every
        spacecraft's is there (None before)."""
        at = self.truth.setdefault(step, {})
        at[self.idx[sc]] = (tuple(float(x) for x in r_i_m), tuple(bool(x) for x in laser_on))
        if len(self.truth) > self.keep:
            for k in sorted(self.truth)[:len(self.truth) - self.keep]:
                del self.truth[k]
        if len(at) < len(self.sc):
            return None
        del self.truth[step]
        return at

    def link_state(self, a: int, b: int, name: str, at: dict) -> tuple[str, str]:
        """(colour key, label) of an arm."""
        arm = frozenset(('ABC'[a], 'ABC'[b]))
        ends = [self.acq.get((arm, s)) for s in (a, b)]
        if all(e is None for e in ends):
            on = at[a][1][bench_towards(a, b) - 1] and at[b][1][bench_towards(b, a) - 1]
            return ('tracking', f'{name}: lasers on') if on else ('idle', f'{name}: lasers off')
        states = [e[0] for e in ends if e is not None]
        names = ' / '.join(e[1].lower() if e is not None else '-' for e in ends)
        if FAILED in states:
            key = 'failed'
        elif all(s == TRACKING for s in states) and None not in ends:
            key = 'tracking'
        elif all(s == IDLE for s in states):
            key = 'idle'
        else:
            key = 'acquiring'
        return key, f'{name}: {names}'

    def scene(self, step: int, t_ns: int, at: dict) -> dict:
        import numpy as np
        r = {s: np.array(at[s][0]) for s in at}
        centroid = sum(r.values()) / len(r)
        p = {s: (r[s] - centroid) / SCENE_UNIT_M for s in r}
        ts = {'sec': t_ns // 1_000_000_000, 'nsec': t_ns % 1_000_000_000}
        meta = [{'key': 'step', 'value': str(step)}]

        def entity(eid: str, **prims) -> dict:
            return {'timestamp': ts, 'frame_id': SCENE_FRAME, 'id': eid,
                    'lifetime': {'sec': 0, 'nsec': 0}, 'frame_locked': False,
                    'metadata': meta, **prims}
        ents = []
        for s in sorted(p):
            name = 'ABC'[s]
            ents.append(entity(f'sc_{name.lower()}', spheres=[{
                'pose': _pose(p[s]), 'size': _v((0.12, 0.12, 0.12)), 'color': _rgba(_SC_COLOUR)}],
                texts=[{'pose': _pose(p[s] + np.array([0.0, 0.0, 0.15])), 'billboard': True,
                        'font_size': 16.0, 'scale_invariant': True,
                        'color': _rgba((1.0, 1.0, 1.0)), 'text': name}]))
        for a, b, name in self.arms:
            key, label = self.link_state(a, b, name, at)
            mid = (p[a] + p[b]) / 2
            ents.append(entity(f'link_{name}', lines=[{
                'type': 0, 'pose': _pose(), 'thickness': 3.0, 'scale_invariant': True,
                'points': [_v(p[a]), _v(p[b])], 'color': _rgba(_LINK_COLOURS[key])}],
                texts=[{'pose': _pose(mid), 'billboard': True, 'font_size': 12.0,
                        'scale_invariant': True, 'color': _rgba(_LINK_COLOURS[key]), 'text': label}],
                metadata=meta + [{'key': 'state', 'value': key}]))
        to_sun = -centroid / np.linalg.norm(centroid)
        ents.append(entity('sun', arrows=[{
            'pose': _pose((0.0, 0.0, 0.0), _x_to(to_sun)), 'shaft_length': 1.0,
            'shaft_diameter': 0.02, 'head_length': 0.2, 'head_diameter': 0.07,
            'color': _rgba(_SUN_COLOUR)}],
            texts=[{'pose': _pose(to_sun * 1.3), 'billboard': True, 'font_size': 12.0,
                    'scale_invariant': True, 'color': _rgba(_SUN_COLOUR), 'text': 'Sun'}]))
        return {'deletions': [{'timestamp': ts, 'type': 1, 'id': ''}], 'entities': ents}

    @staticmethod
    def encode(scene: dict) -> bytes:
        return json.dumps(scene, separators=(',', ':')).encode()
