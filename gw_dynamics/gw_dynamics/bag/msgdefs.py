"""Message definitions read from the installed ``.msg`` files (no rclpy).

Used for three things: the ``ros2msg`` schema text stored in bags (the layout rosbag2
writes: root definition, then each dependency once, depth first in sorted order, after a
line of 80 ``=`` and ``MSG: pkg/Type``), the RIHS01 type hash stored with each channel (read
from the ``.json`` type description rosidl generates next to the ``.msg``), and the field
layout the fast CDR codec (:mod:`gw_dynamics.bag.codec`) compiles.

Definitions are searched in ``share/<pkg>/msg/`` of every prefix of ``AMENT_PREFIX_PATH``
(the colcon install spaces and the venv), or of explicit ``search_paths``.
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

PRIMITIVES = {
    'bool': ('?', 1), 'byte': ('u1', 1), 'char': ('u1', 1),
    'int8': ('i1', 1), 'uint8': ('u1', 1), 'int16': ('<i2', 2), 'uint16': ('<u2', 2),
    'int32': ('<i4', 4), 'uint32': ('<u4', 4), 'int64': ('<i8', 8), 'uint64': ('<u8', 8),
    'float32': ('<f4', 4), 'float64': ('<f8', 8),
}
STRINGS = {'string', 'wstring'}


@dataclass(frozen=True)
class Field:
    name: str
    type: str            # primitive name, 'string', or 'pkg/Type' for nested messages
    array: str           # '' (scalar), 'fixed', 'unbounded', 'bounded'
    size: int = 0        # element count for fixed arrays / bound for bounded ones
    default: str | None = None

    @property
    def is_nested(self) -> bool:
        return self.type not in PRIMITIVES and self.type not in STRINGS


@dataclass
class MsgDef:
    name: str                      # 'pkg/Type'
    text: str                      # the .msg file verbatim
    fields: list[Field] = field(default_factory=list)
    constants: dict[str, str] = field(default_factory=dict)

    @property
    def package(self) -> str:
        return self.name.split('/')[0]


_FIELD_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_/]*)(?:<=\d+)?(\[(<=)?(\d*)\])?\s+([A-Za-z][A-Za-z0-9_]*)(.*)$')


def _strip_comment(line: str) -> str:
    # '#' starts a comment except inside a string constant's value; our definitions have none.
    i = line.find('#')
    return line if i < 0 else line[:i]


def normalize_type(name: str) -> str:
    """'pkg/msg/Type' or 'pkg/Type' -> 'pkg/Type'."""
    parts = name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return f'{parts[0]}/{parts[2]}'
    if len(parts) == 2:
        return name
    raise ValueError(f'not a message type name: {name!r}')


def full_type(name: str) -> str:
    """'pkg/Type' -> 'pkg/msg/Type' (the name ROS 2 tools show)."""
    pkg, t = normalize_type(name).split('/')
    return f'{pkg}/msg/{t}'


def parse_msg(name: str, text: str) -> MsgDef:
    pkg = name.split('/')[0]
    md = MsgDef(name=name, text=text)
    for raw in text.splitlines():
        line = _strip_comment(raw).strip()
        if not line:
            continue
        m = _FIELD_RE.match(line)
        if not m:
            raise ValueError(f'{name}: cannot parse line {raw!r}')
        typ, arr, bounded, size, fname, rest = m.groups()
        rest = rest.strip()
        if rest.startswith('='):                        # constant
            md.constants[fname] = rest[1:].strip()
            continue
        if typ == 'Header':
            typ = 'std_msgs/Header'
        elif typ not in PRIMITIVES and typ not in STRINGS and '/' not in typ:
            typ = f'{pkg}/{typ}'
        if arr is None:
            kind, n = '', 0
        elif bounded:
            kind, n = 'bounded', int(size)
        elif size:
            kind, n = 'fixed', int(size)
        else:
            kind, n = 'unbounded', 0
        md.fields.append(Field(fname, typ, kind, n, rest or None))
    return md


class MsgRegistry:
    """Finds, parses and caches message definitions."""

    def __init__(self, search_paths: Iterable[str | Path] | None = None):
        if search_paths is None:
            search_paths = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
        self.prefixes = [Path(p) for p in search_paths]
        self._defs: dict[str, MsgDef] = {}

    def _file(self, name: str, ext: str) -> Path:
        pkg, t = normalize_type(name).split('/')
        for prefix in self.prefixes:
            p = prefix / 'share' / pkg / 'msg' / f'{t}{ext}'
            if p.is_file():
                return p
        raise FileNotFoundError(
            f'no definition {pkg}/msg/{t}{ext} under AMENT_PREFIX_PATH '
            f'({", ".join(map(str, self.prefixes)) or "empty"}); source scripts/env.sh')

    def get(self, name: str) -> MsgDef:
        name = normalize_type(name)
        if name not in self._defs:
            self._defs[name] = parse_msg(name, self._file(name, '.msg').read_text())
        return self._defs[name]

    def dependencies(self, name: str) -> list[str]:
        """Direct nested message types of ``name``, sorted, each once."""
        return sorted({f.type for f in self.get(name).fields if f.is_nested})

    def schema_text(self, name: str) -> str:
        """Complete ``ros2msg`` definition as rosbag2 stores it."""
        seen: set[str] = set()

        def rec(n: str) -> str:
            out = self.get(n).text
            for dep in self.dependencies(n):
                if dep not in seen:
                    seen.add(dep)
                    out += '\n' + '=' * 80 + '\n' + f'MSG: {dep}\n' + rec(dep)
            return out

        return rec(normalize_type(name))

    def type_hash(self, name: str) -> str:
        """The RIHS01 type description hash of ``name`` (as rosidl generated it)."""
        doc = json.loads(self._file(name, '.json').read_text())
        want = full_type(name)
        for h in doc.get('type_hashes', []):
            if h.get('type_name') == want:
                return h['hash_string']
        raise KeyError(f'no type hash for {want}')
