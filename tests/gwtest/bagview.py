"""Ordered, decoded topic histories of a bag (fast codec; rosbags for variable types)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.shards import ShardContents, bag_types, read_bag


def text(v) -> str:
    """A decoded string field (bytes from the fast codec, str from rclpy)."""
    if isinstance(v, (bytes, bytearray)) or hasattr(v, 'tobytes'):
        v = bytes(v).split(b'\0', 1)[0].decode()
    return str(v)


@dataclass
class History:
    """Messages of one topic in bag order: log times, header stamps and decoded records."""
    topic: str
    type: str
    log_ns: list[int] = field(default_factory=list)
    stamp_ns: list[int] = field(default_factory=list)
    records: list = field(default_factory=list)
    raw: list[bytes] = field(default_factory=list)

    def __len__(self):
        return len(self.records)

    def field(self, name: str) -> np.ndarray:
        """Stack one (possibly dotted, e.g. ``q_bi.w`` or ``tm.r_h_m``) field over time."""
        out = []
        for r in self.records:
            v = r
            for part in name.split('.'):
                v = v[part] if not isinstance(v, list) else [x[part] for x in v]
            out.append(np.array(v))
        return np.array(out)

    @property
    def steps(self) -> list[int]:
        return [int(r['step']) for r in self.records]

    @property
    def t_s(self) -> np.ndarray:
        """Log times (simulated) in seconds."""
        return np.array(self.log_ns, dtype=float) / 1e9

    def at_step(self, k: int):
        """The record of step k (KeyError if the history has none)."""
        for r in self.records:
            if int(r['step']) == k:
                return r
        raise KeyError(f'{self.topic} has no message for step {k}')


class Bag:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.types = bag_types(self.path)
        self._cache: dict[str, History] = {}
        self.report = ShardContents(self.path)

    def topics(self) -> list[str]:
        return sorted(self.types)

    def history(self, topic: str) -> History:
        if topic not in self._cache:
            self.load([topic])
        return self._cache[topic]

    def load(self, topics=None) -> dict[str, History]:
        want = set(topics) if topics is not None else set(self.types)
        want -= set(self._cache)
        hs = {t: History(t, self.types[t]) for t in want if t in self.types}
        for t in want:
            if t not in self.types:
                raise KeyError(f'topic {t} is not in {self.path}')
        codecs = {t: codec_for(h.type) for t, h in hs.items()}
        for topic, log_ns, data in read_bag(self.path, set(hs), report=self.report):
            h = hs[topic]
            c = codecs[topic]
            h.log_ns.append(log_ns)
            h.raw.append(bytes(data))
            if c.fast:
                stamp, _, rec = c.decode(data)
            else:
                rec, stamp = self._deserialize(h.type, data)
            h.stamp_ns.append(stamp)
            h.records.append(rec)
        self._cache.update(hs)
        return hs

    @staticmethod
    def _deserialize(typ: str, data: bytes):
        import importlib

        from rclpy.serialization import deserialize_message
        pkg, _, name = typ.split('/')
        cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
        m = deserialize_message(data, cls)
        st = getattr(m, 'header', None)
        stamp = st.stamp.sec * 10**9 + st.stamp.nanosec if st is not None else 0
        fields = {k: getattr(m, k) for k in m.get_fields_and_field_types()}
        return fields, stamp

    def payloads(self) -> dict[str, list[bytes]]:
        """topic -> list of raw CDR payloads (for identity comparisons)."""
        out: dict[str, list[bytes]] = {}
        for topic, _, data in read_bag(self.path):
            out.setdefault(topic, []).append(bytes(data))
        return out
