"""Compare the messages of two bags topic by topic (no middleware).

Used by ``scripts/replay.sh`` to tell whether regenerated outputs are bit-identical to the
recorded ones and, if not, where they first differ: the message index, its step and simulated
time, the first field (dotted path, array index) whose value differs, and both values.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.shards import bag_types, read_bag

NS = 1_000_000_000


@dataclass
class TopicDiff:
    topic: str
    identical: bool
    recorded: int                  # messages of the reference within the compared span
    replayed: int
    first_index: int | None = None
    first_step: int | None = None
    first_t_s: float | None = None
    field: str | None = None
    recorded_value: object = None
    replayed_value: object = None
    differing: int = 0             # messages whose bytes differ (over the common length)
    note: str = ''

    def as_dict(self) -> dict:
        d = {'identical': self.identical, 'recorded': self.recorded, 'replayed': self.replayed,
             'differing_messages': self.differing}
        if not self.identical:
            d['first_difference'] = {'index': self.first_index, 'step': self.first_step,
                                     't_s': self.first_t_s, 'field': self.field,
                                     'recorded': _jsonable(self.recorded_value),
                                     'replayed': _jsonable(self.replayed_value)}
        if self.note:
            d['note'] = self.note
        return d

    def line(self) -> str:
        if self.identical:
            return f'{self.topic}: identical ({self.note or f"{self.replayed} messages"})'
        if self.field is None:
            return f'{self.topic}: DIFFERENT: {self.note}'
        return (f'{self.topic}: DIFFERENT from message {self.first_index} (step {self.first_step}, '
                f't={self.first_t_s:.1f} s), field {self.field}: recorded '
                f'{_short(self.recorded_value)}, replayed {_short(self.replayed_value)} '
                f'({self.differing} of {min(self.recorded, self.replayed)} messages differ)')


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.generic,)):
        return v.item()
    if isinstance(v, bytes):
        return v.decode('utf-8', 'replace')
    return v


def _short(v) -> str:
    v = _jsonable(v)
    s = repr(v)
    return s if len(s) <= 80 else s[:77] + '...'


def first_field_difference(a, b, prefix: str = '') -> tuple[str, object, object] | None:
    """The first (in definition order) field of two decoded records whose values differ:
    (dotted path with [i] for array elements, value in a, value in b); None if equal. NaN
    equals NaN here only if the bytes are equal (the caller compares bytes first)."""
    names = a.dtype.names if hasattr(a, 'dtype') and a.dtype.names else None
    if names:
        for n in names:
            r = first_field_difference(a[n], b[n], f'{prefix}.{n}' if prefix else n)
            if r is not None:
                return r
        return None
    x, y = np.asarray(a), np.asarray(b)
    if x.shape != y.shape:
        return prefix, x, y
    if x.dtype.names:
        for i in np.ndindex(x.shape):
            r = first_field_difference(x[i], y[i], f'{prefix}[{",".join(map(str, i))}]')
            if r is not None:
                return r
        return None
    if x.tobytes() == y.tobytes():
        return None
    if x.ndim == 0:
        return prefix, x[()], y[()]
    for i in np.ndindex(x.shape):
        if x[i].tobytes() != y[i].tobytes():
            return f'{prefix}[{",".join(map(str, i))}]', x[i], y[i]
    return prefix, x, y


def _messages(bag, topics, t_end_ns):
    out = {t: [] for t in topics}
    for topic, log_ns, data in read_bag(bag, set(topics)):
        if t_end_ns is None or log_ns < t_end_ns:
            out[topic].append((log_ns, bytes(data)))
    return out


def compare_bags(reference: str | Path, replayed: str | Path, topics: list[str],
                 t_end_ns: int | None = None, reference_complete: bool = True
                 ) -> dict[str, TopicDiff]:
    """Per topic: are the messages of ``replayed`` the same bytes, in the same order, as
    those of ``reference`` logged before ``t_end_ns``? A reference that is not complete (a
    truncated or recovered bag: its publishers' last messages are missing) is compared over
    the messages it has: replayed messages beyond them are reported, not a difference."""
    types = bag_types(reference)
    ref = _messages(reference, topics, t_end_ns)
    new = _messages(replayed, topics, t_end_ns)
    out = {}
    for t in topics:
        a, b = ref[t], new[t]
        d = TopicDiff(t, False, len(a), len(b))
        n = min(len(a), len(b))
        bad = [i for i in range(n) if a[i][1] != b[i][1] or a[i][0] != b[i][0]]
        d.differing = len(bad)
        if not bad and len(a) == len(b):
            d.identical = True
            out[t] = d
            continue
        if not bad and not reference_complete and len(b) > len(a):
            d.identical = True
            d.note = (f'the recording has {len(a)} of the {len(b)} replayed messages; those '
                      'are identical')
            out[t] = d
            continue
        if not bad:
            i = n
            d.first_index = i
            d.note = (f'{len(a)} messages recorded, {len(b)} replayed; the first {n} are '
                      'identical')
            out[t] = d
            continue
        i = bad[0]
        d.first_index = i
        d.first_t_s = a[i][0] / NS
        d.first_step = None
        if a[i][0] != b[i][0]:
            d.field = '(log time)'
            d.recorded_value, d.replayed_value = a[i][0], b[i][0]
        else:
            typ = types.get(t, '')
            codec = codec_for(typ) if typ else None
            if codec is not None and codec.fast:
                _, _, ra = codec.decode(a[i][1])
                _, _, rb = codec.decode(b[i][1])
                if 'step' in (ra.dtype.names or ()):
                    d.first_step = int(ra['step'])
                r = first_field_difference(ra, rb)
                if r is None:
                    d.field, d.recorded_value, d.replayed_value = '(bytes)', len(a[i][1]), len(b[i][1])
                else:
                    d.field, d.recorded_value, d.replayed_value = r
            else:
                d.field = '(bytes)'
                d.recorded_value, d.replayed_value = a[i][1][:16].hex(), b[i][1][:16].hex()
        out[t] = d
    return out


__all__ = ['compare_bags', 'first_field_difference', 'TopicDiff']
