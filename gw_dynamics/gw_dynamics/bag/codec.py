"""Fast CDR codec for the messages of the per-step loop (no rclpy).

rclpy builds a Python object per message and per nested field; for the ~500-byte messages of
this project that costs ~40 us to receive and ~35 us to build and serialise, several times
what the middleware itself costs in one process. For a message without sequences, once the
lengths of its strings are known (typically the ``frame_id`` of its headers, constant per
publisher), the wire bytes map onto one numpy structured dtype: a message is decoded with one
``np.frombuffer`` (after checking the string lengths at their expected offsets) and encoded
with one ``tobytes``. Layouts are compiled on first use and cached per string-length pattern.

Wire format: XCDR1 little endian as rmw_fastrtps uses for ROS 2: a 4-byte encapsulation
header ``00 01 00 00``, then fields in order, each primitive aligned to its size (at most 8)
relative to the first byte after the encapsulation header; strings are a uint32 length
including the terminating NUL, the bytes and the NUL; there is no padding after the last
field, except that Fast CDR rounds the length of a message without strings up to a multiple
of 4 (this codec does the same, and accepts up to 3 trailing bytes on decoding). Padding is
written as zeros (Fast CDR leaves it uninitialised, so rclpy's own bytes
for the same message differ from run to run in those positions; this codec's do not).
``tests`` check every field byte against ``rclpy.serialization`` for every message type.

A leading ``std_msgs/Header header`` is decoded separately (``stamp_ns``, ``frame_id``) and
the record holds the remaining fields. In records, a string field ``name`` is a bytes field
(``S``) and ``name__len`` its CDR length. Messages with sequences, bounded strings or string
arrays are not ``fast``; they go through rclpy's serialiser.
"""
from __future__ import annotations

import ast
import struct
from dataclasses import dataclass

import numpy as np

from gw_dynamics.bag.msgdefs import MsgRegistry, PRIMITIVES, STRINGS, normalize_type

ENCAPSULATION = b'\x00\x01\x00\x00'
_HDR = struct.Struct('<iII')   # stamp.sec, stamp.nanosec, frame_id length (incl. NUL)
_U32 = struct.Struct('<I')
_MAX_LAYOUTS = 64


class NotFast(Exception):
    """The message type has sequences, bounded strings or string arrays."""


def _align(off: int, a: int) -> int:
    return (off + a - 1) // a * a


@dataclass
class _Struct:
    dtype: np.dtype
    end: int                           # absolute end offset (payload-relative)
    strings: list                      # [(absolute offset of the length field, length)]


class _Compiler:
    def __init__(self, reg: MsgRegistry):
        self.reg = reg
        self._first_align: dict[str, int] = {}
        self._leaves: dict[str, list] = {}

    def check(self, typename: str, fields=None) -> None:
        for f in (self.reg.get(typename).fields if fields is None else fields):
            if f.array in ('unbounded', 'bounded'):
                raise NotFast(f'{typename}.{f.name} is a sequence')
            if f.type in STRINGS and (f.array or f.type == 'wstring'):
                raise NotFast(f'{typename}.{f.name}: string arrays / wstrings are not supported')
            if f.is_nested:
                self.check(f.type)

    def first_align(self, typename: str) -> int:
        if typename not in self._first_align:
            md = self.reg.get(typename)
            if not md.fields:
                raise NotFast(f'{typename} has no fields')
            f = md.fields[0]
            if f.type in STRINGS:
                a = 4
            elif f.is_nested:
                a = self.first_align(f.type)
            else:
                a = PRIMITIVES[f.type][1]
            self._first_align[typename] = a
        return self._first_align[typename]

    def leaves(self, typename: str, fields=None) -> list:
        """Flattened (size, count) primitives and ('s',) strings, in wire order."""
        key = typename if fields is None else None
        if key is not None and key in self._leaves:
            return self._leaves[key]
        out = []
        for f in (self.reg.get(typename).fields if fields is None else fields):
            n = f.size if f.array == 'fixed' else 1
            if f.type in STRINGS:
                out.append(('s', 0))
            elif f.is_nested:
                sub = self.leaves(f.type)
                out.extend(sub * n)
            else:
                out.append((PRIMITIVES[f.type][1], n))
        if key is not None:
            self._leaves[key] = out
        return out

    def struct(self, typename: str, start: int, lengths, fields=None) -> _Struct:
        """Layout of ``typename``'s fields placed at absolute payload offset ``start``;
        ``lengths`` yields the CDR lengths of its strings in order."""
        md = self.reg.get(typename)
        fields = md.fields if fields is None else fields
        names, formats, offsets, strings = [], [], [], []
        cur = start
        span = start
        for f in fields:
            if f.type in STRINGS:
                off = _align(cur, 4)
                n = next(lengths)
                names += [f'{f.name}__len', f.name]
                formats += ['<u4', f'S{n}']
                offsets += [off - start, off + 4 - start]
                strings.append((off, n))
                cur = off + 4 + n
            elif f.is_nested:
                count = f.size if f.array == 'fixed' else 1
                elems = []
                for _ in range(count):
                    s0 = _align(cur, self.first_align(f.type))
                    st = self.struct(f.type, s0, lengths)
                    elems.append((s0, st))
                    strings += st.strings
                    cur = st.end
                s0, st0 = elems[0]
                names.append(f.name)
                offsets.append(s0 - start)
                if count > 1:
                    # CDR puts element i+1 right after element i, at the alignment of its first
                    # field: the stride may exceed the element's data (trailing padding). Such
                    # an element dtype spans the stride; the padding of the last element may
                    # overlap the next field, which numpy allows (padding is never written).
                    stride = elems[1][0] - elems[0][0]
                    rel = [(n_, st0.dtype.fields[n_][1]) for n_ in st0.dtype.names]
                    ok = stride >= st0.end - s0 and all(
                        si - s0 == i * stride and
                        [(n_, sti.dtype.fields[n_][1]) for n_ in sti.dtype.names] == rel and
                        sti.dtype == st0.dtype for i, (si, sti) in enumerate(elems))
                    if not ok:
                        raise NotFast(f'{typename}.{f.name}: array elements differ in layout '
                                      '(start the element type with its widest field)')
                    el = np.dtype({'names': st0.dtype.names,
                                   'formats': [st0.dtype.fields[n_][0] for n_ in st0.dtype.names],
                                   'offsets': [st0.dtype.fields[n_][1] for n_ in st0.dtype.names],
                                   'itemsize': stride})
                    formats.append((el, (count,)))
                    span = max(span, elems[-1][0] + stride)
                else:
                    formats.append(st0.dtype)
                    span = max(span, s0 + st0.dtype.itemsize)
            else:
                code, size = PRIMITIVES[f.type]
                off = _align(cur, size)
                names.append(f.name)
                offsets.append(off - start)
                if f.array == 'fixed':
                    formats.append((code, (f.size,)))
                    cur = off + size * f.size
                else:
                    formats.append(code)
                    cur = off + size
        dt = np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                       'itemsize': max(cur, span) - start})
        return _Struct(dt, cur, strings)


@dataclass
class _Layout:
    dtype: np.dtype
    size: int                      # bytes after the body start
    checks: list                   # [(offset of the length field from the body start, length)]
    phase: int                     # body start offset modulo 8


class Codec:
    """Encoder/decoder of one message type. Obtain through :func:`codec_for`."""

    def __reduce__(self):
        # a pickled module (a checkpoint) gets the process's own codec back: the record
        # layouts it makes are the ones the node's outputs know
        return codec_for, (self.type,)

    def __init__(self, typename: str, reg: MsgRegistry | None = None):
        self.reg = reg or MsgRegistry()
        self.type = normalize_type(typename)
        md = self.reg.get(self.type)
        f0 = md.fields[0] if md.fields else None
        self.has_header = f0 is not None and f0.type == 'std_msgs/Header' and \
            f0.name == 'header' and f0.array == ''
        self._body_fields = md.fields[1:] if self.has_header else md.fields
        self._comp = _Compiler(self.reg)
        self._layouts: dict[tuple, _Layout] = {}
        self._recent: list[_Layout] = []
        self._templates: dict[tuple, tuple] = {}
        self._sizes: dict[np.dtype, int] = {}
        try:
            self._comp.check(self.type, self._body_fields)
            self._leaves = self._comp.leaves(self.type, self._body_fields)
            self.string_paths = self._string_paths(self.type, self._body_fields, '')
            self._layout(12 if self.has_header else 0, (1,) * len(self.string_paths))
            self.fast = True
            self._pad4 = not self.has_header and not self.string_paths
        except NotFast as exc:
            self.fast = False
            self.why_not_fast = str(exc)

    # -------------------------------------------------------------- layout
    def _string_paths(self, typename, fields, prefix) -> list[str]:
        out = []
        for f in fields:
            if f.type in STRINGS:
                out.append(prefix + f.name)
            elif f.is_nested:
                sub = self.reg.get(f.type).fields
                if f.array == 'fixed':
                    for i in range(f.size):
                        out += self._string_paths(f.type, sub, f'{prefix}{f.name}[{i}].')
                else:
                    out += self._string_paths(f.type, sub, f'{prefix}{f.name}.')
        return out

    def _layout(self, start: int, lengths: tuple) -> _Layout:
        key = (start % 8, lengths)
        lay = self._layouts.get(key)
        if lay is None:
            if self._body_fields:
                st = self._comp.struct(self.type, start, iter(lengths), self._body_fields)
            else:
                st = _Struct(np.dtype({'names': [], 'formats': [], 'itemsize': 0}), start, [])
            lay = _Layout(st.dtype, st.end - start, [(o - start, n) for o, n in st.strings], start % 8)
            if len(self._layouts) >= _MAX_LAYOUTS:
                self._layouts.pop(next(iter(self._layouts)))
            self._layouts[key] = lay
        return lay

    def _walk(self, buf, base: int, start: int) -> tuple:
        """String lengths of a body starting at payload offset ``start`` (slow path)."""
        o = start
        lengths = []
        for size, count in self._leaves:
            if size == 's':
                o = _align(o, 4)
                if base + o + 4 > len(buf):
                    raise ValueError(f'{self.type}: message truncated')
                (n,) = _U32.unpack_from(buf, base + o)
                if n < 1:
                    raise ValueError(f'{self.type}: bad string length {n}')
                lengths.append(n)
                o += 4 + n
            else:
                o = _align(o, size) + size * count
        return tuple(lengths)

    def body_dtype(self, frame_id: str = '', strings: dict | None = None) -> np.dtype:
        return self._layout(self._body_start(frame_id), self._lengths(strings)).dtype

    def _body_start(self, frame_id: str) -> int:
        return 12 + len(frame_id.encode()) + 1 if self.has_header else 0

    def _lengths(self, strings: dict | None) -> tuple:
        strings = strings or {}
        unknown = set(strings) - set(self.string_paths)
        if unknown:
            raise KeyError(f'{self.type} has no string fields {sorted(unknown)}')
        return tuple(len(strings.get(p, '').encode()) + 1 for p in self.string_paths)

    # -------------------------------------------------------------- encoding
    def template(self, frame_id: str = '', strings: dict | None = None) -> np.ndarray:
        """A (1,) structured array with the definition's defaults (zeros otherwise) and the
        given body strings (dotted paths as in :attr:`string_paths`, default '')."""
        start = self._body_start(frame_id)
        key = (start % 8, tuple(sorted((strings or {}).items())))
        if key not in self._templates:
            lay = self._layout(start, self._lengths(strings))
            arr = np.zeros(1, dtype=lay.dtype)
            self._apply_defaults(arr[0], self._body_fields)
            for path in self.string_paths:
                value = (strings or {}).get(path, '').encode()
                rec, name = self._resolve(arr[0], path)
                rec[name] = value
                rec[name + '__len'] = len(value) + 1
            self._templates[key] = (arr.dtype, arr.tobytes())
        dt, raw = self._templates[key]
        # Copy the raw bytes: ndarray.copy() leaves the padding between fields uninitialised,
        # and the wire bytes must not depend on stale memory (bit-identical bags).
        return np.frombuffer(bytearray(raw), dtype=dt)

    @staticmethod
    def _resolve(rec, path):
        parts = path.split('.')
        for p in parts[:-1]:
            if p.endswith(']'):
                name, idx = p[:-1].split('[')
                rec = rec[name][int(idx)]
            else:
                rec = rec[p]
        return rec, parts[-1]

    def _apply_defaults(self, rec, fields):
        for f in fields:
            if f.is_nested:
                sub = self.reg.get(f.type).fields
                if f.array == 'fixed':
                    for i in range(f.size):
                        self._apply_defaults(rec[f.name][i], sub)
                else:
                    self._apply_defaults(rec[f.name], sub)
            elif f.default is not None and f.type not in STRINGS:
                rec[f.name] = ast.literal_eval(f.default.replace('true', 'True').replace('false', 'False'))

    def padding_mask(self, frame_id: str = '', strings: dict | None = None) -> np.ndarray:
        """Boolean mask over the encoded bytes, True where a byte is alignment padding."""
        start = self._body_start(frame_id)
        lay = self._layout(start, self._lengths(strings))
        used = np.zeros(max(lay.size, lay.dtype.itemsize), dtype=bool)

        def mark(dt, base):
            for name in dt.names:
                sub, off = dt.fields[name][:2]
                if sub.names:
                    mark(sub, base + off)
                elif sub.subdtype is not None and sub.subdtype[0].names:
                    el, shape = sub.subdtype
                    for i in range(int(np.prod(shape))):
                        mark(el, base + off + i * el.itemsize)
                else:
                    used[base + off: base + off + sub.itemsize] = True
        mark(lay.dtype, 0)
        head = np.zeros(4 + start, dtype=bool)     # encapsulation + header: no padding
        tail = np.ones((-(4 + lay.size)) % 4 if self._pad4 else 0, dtype=bool)
        return np.concatenate([head, ~used[:lay.size], tail])

    def encode(self, stamp_ns: int, body: np.ndarray, frame_id: str = '') -> bytes:
        """CDR bytes of a message: header from ``stamp_ns``/``frame_id``, fields from ``body``
        (a (1,) array from :meth:`template`)."""
        raw = body.tobytes()
        size = self._sizes.get(body.dtype)
        if size is None:
            size = next((lay.size for lay in self._layouts.values() if lay.dtype == body.dtype),
                        None)
            if size is None:
                raise ValueError(f'{self.type}: the record to encode is not of a layout this '
                                 'codec made (an array from another process\'s template?)')
            self._sizes[body.dtype] = size
        if size != len(raw):
            raw = raw[:size]
        if not self.has_header:
            if self._pad4 and size % 4:
                raw += bytes(4 - size % 4)
            return ENCAPSULATION + raw
        fb = frame_id.encode()
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        return b''.join((ENCAPSULATION, _HDR.pack(sec, nsec, len(fb) + 1), fb, b'\x00', raw))

    # -------------------------------------------------------------- decoding
    def decode(self, data) -> tuple[int, str, np.void]:
        """(stamp_ns, frame_id, record) of CDR bytes; the record is a read-only view."""
        buf = memoryview(data)
        nb = len(buf)
        if nb < 4 or buf[0] != 0 or buf[1] != 1:
            raise ValueError(f'{self.type}: not little-endian plain CDR '
                             f'(encapsulation {bytes(buf[:4]).hex()})')
        if self.has_header:
            if nb < 16:
                raise ValueError(f'{self.type}: message truncated ({nb} bytes)')
            sec, nsec, n = _HDR.unpack_from(buf, 4)
            if n < 1 or 16 + n > nb:
                raise ValueError(f'{self.type}: bad frame_id length {n}')
            frame_id = bytes(buf[16:16 + n - 1]).decode()
            start = 12 + n
            stamp = sec * 1_000_000_000 + nsec
        else:
            start, stamp, frame_id = 0, 0, ''
        base = 4 + start
        lay = None
        phase = start % 8
        for cand in self._recent:
            if cand.phase == phase and 0 <= nb - base - cand.size < 4 and all(
                    _U32.unpack_from(buf, base + o)[0] == n for o, n in cand.checks):
                lay = cand
                break
        if lay is None:
            lay = self._layout(start, self._walk(buf, 4, start))
            if not 0 <= nb - base - lay.size < 4:
                raise ValueError(f'{self.type}: message truncated or malformed '
                                 f'({nb} bytes, layout needs {base + lay.size})')
            self._recent.insert(0, lay)
            del self._recent[4:]
        if lay.dtype.itemsize > lay.size:         # trailing element padding past the data
            padded = bytes(buf[base:]) + bytes(lay.dtype.itemsize - lay.size)
            rec = np.frombuffer(padded, dtype=lay.dtype, count=1)[0]
        else:
            rec = np.frombuffer(buf, dtype=lay.dtype, count=1, offset=base)[0]
        return stamp, frame_id, rec


_CODECS: dict[str, Codec] = {}


def codec_for(typename: str, reg: MsgRegistry | None = None) -> Codec:
    """Cached codec for 'pkg/Type' or 'pkg/msg/Type'."""
    key = normalize_type(typename)
    c = _CODECS.get(key)
    if c is None:
        c = _CODECS[key] = Codec(key, reg)
    return c
