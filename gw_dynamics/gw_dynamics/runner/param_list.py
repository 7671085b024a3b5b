"""Every parameter a run has, as ``scripts/run.sh --list-params`` prints it and
``docs/parameters.md`` holds it: name, value (the package default, and the scenario's or the
user's when they set another), unit, the check its module applies, the file that declares it
and the comment written beside it there.

It comes from the same declarations the parameter check uses (runner.spec.check_parameters):
the names are those of the package config files (params.declared_names) plus the launchers'
own (params.LAUNCHER_PARAMS); the checks are recorded while the modules of the run are built
exactly as the run would build them (Kernel(prepare=False), params.recording_checks).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from gw_dynamics.framework import params as P

# the unit of a name's last word (names carry their unit: README "Names")
UNITS = {
    'rad': 'rad', 'radps': 'rad/s', 'deg': 'deg', 's': 's', 'ns': 'ns', 's2': 's^-2',
    'm': 'm', 'mps': 'm/s', 'm2': 'm^2', 'kg': 'kg', 'kgm2': 'kg m^2', 'n': 'N',
    'nm': 'N m', 'w': 'W', 'hz': 'Hz', 'db': 'dB', 'jd': 'd (Julian date)', 'rel': '1 (relative)',
}


def unit_of(name: str) -> str:
    """The unit a parameter's name carries (``..._asd_nm`` -> 'N m/sqrt(Hz)'), or its group's
    (``dfacs.bandwidth_hz.attitude`` -> 'Hz'); '' if none."""
    for part in reversed(name.split('.')):
        words = part.split('_')
        if len(words) >= 2 and words[-1] in UNITS:
            break
    else:
        return ''
    unit = UNITS[words[-1]]
    if 'asd' in words[:-1]:
        return f'{unit}/sqrt(Hz)'
    if words[-2:-1] == ['rw']:
        return f'{unit}/sqrt(s)'
    return unit


@dataclass
class Entry:
    name: str
    default: object = None               # the package config files' value ('/**' or first section)
    declared_in: str = ''                # that file, relative to its package
    comment: str = ''                    # the comment beside it there
    check: str = ''                      # the check its module applies (params getters)
    run_value: object = None             # the value this scenario/params files/-p give, if other
    set_by: str = ''                     # where that value comes from
    sections: list[str] = field(default_factory=list)   # node sections that set it, if not /**

    @property
    def unit(self) -> str:
        return unit_of(self.name)


_KEY = re.compile(r'^(\s*)([^:#\s\-][^:#]*?):(?:\s+(.*?))?\s*$')


def yaml_comments(path: Path) -> dict[str, str]:
    """{flat parameter name: its comment} of a ROS params file, read line by line: the
    comment on a key's line, continued by comment-only lines indented past the key."""
    out: dict[str, str] = {}
    groups: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    last: str | None = None
    last_col = 0
    for raw in Path(path).read_text().splitlines():
        body, _, comment = raw.partition('#')
        if not body.strip():
            if comment and last is not None and len(raw) - len(raw.lstrip()) > last_col:
                out[last] = (out.get(last, '') + ' ' + comment.strip()).strip()
            else:
                last = None
            continue
        m = _KEY.match(body)
        if not m:
            continue                        # a list continued on the next line
        col, key, value = len(m.group(1)), m.group(2).strip('\'"'), m.group(3) or ''
        while stack and stack[-1][0] >= col:
            stack.pop()
        stack.append((col, key))
        names = [k for _, k in stack]
        if len(names) < 2 or names[1] != 'ros__parameters':
            last = None
            continue
        flat = '.'.join(names[2:])
        if value:                           # a leaf (a mapping key has no value)
            out[flat] = comment.strip()
        else:
            groups[flat] = comment.strip()
        last, last_col = (flat, col) if value else (None, 0)
    for name, text in out.items():          # a leaf without a comment: its group's
        prefix = name
        while not text and '.' in prefix:
            prefix = prefix.rsplit('.', 1)[0]
            text = groups.get(prefix, '')
        out[name] = text
    return out


def _rel(path: Path) -> str:
    """<package>/config/... for a package's file (installed or in the source tree)."""
    parts = Path(path).parts
    if 'config' in parts[1:]:
        i = len(parts) - 1 - parts[::-1].index('config')
        return '/'.join(parts[i - 1:])
    return str(path)


def reference(files: list[Path], overrides: dict, spacecraft: list[str]) -> list[Entry]:
    """The entries of every declared parameter, sorted by name, for a run given these
    params files (package config files first, as runner.spec.config_files gives them, then the
    scenario and the user's files) and -p overrides."""
    from gw_dynamics.runner import spec as S
    from gw_dynamics.runner.kernel import Kernel
    base = [Path(f).resolve() for f in S.config_files()]
    entries: dict[str, Entry] = {}
    for f in base:
        comments = yaml_comments(f)
        for section, flat in P.read_params_file(f).items():
            for name, v in flat.items():
                e = entries.setdefault(name, Entry(name, v, _rel(f), comments.get(name, '')))
                if section != '/**' and section not in e.sections:
                    e.sections.append(section)
    for name, what in P.LAUNCHER_PARAMS.items():
        entries.setdefault(name, Entry(name, None, 'set by the launcher or a scenario', what))
    for f in files:
        if Path(f).resolve() in base:
            continue
        for section, flat in P.read_params_file(f).items():
            for name, v in flat.items():
                if name in entries and v != entries[name].default:
                    entries[name].run_value, entries[name].set_by = v, _rel(Path(f))
    for name, v in overrides.items():
        if name in entries:
            entries[name].run_value, entries[name].set_by = v, '-p'
    with P.recording_checks() as checks:
        Kernel(files, overrides, list(spacecraft), prepare=False)
        # a parameter read only in another scenario (acquisition, large angles...) shows its
        # check too: every shipped scenario's modules are built as well (checks only)
        for name in S.scenarios():
            try:
                Kernel(S.config_files() + [S.scenario_file(name)], {}, list(spacecraft),
                       prepare=False)
            except Exception:  # noqa: BLE001 -- a reference, not a run: keep what was seen
                continue
    for name, text in checks.items():
        if name in entries:
            entries[name].check = text
    return [entries[n] for n in sorted(entries)]


def _v(x) -> str:
    if x is None:
        return '—'
    if isinstance(x, bool):
        return 'true' if x else 'false'
    if isinstance(x, list) and len(x) > 6:
        return '[' + ', '.join(_v(y) for y in x[:3]) + f', ... ({len(x)} values)]'
    if isinstance(x, list):
        return '[' + ', '.join(_v(y) for y in x) + ']'
    if isinstance(x, float):
        return f'{x:g}'
    return str(x)


def format_text(entries: list[Entry]) -> str:
    """Two lines per parameter: name = value [unit] (check), then source and comment."""
    lines = []
    for e in entries:
        value = _v(e.default)
        if e.set_by:
            value = f'{_v(e.run_value)} (set by {e.set_by}; package default {value})'
        unit = f' [{e.unit}]' if e.unit else ''
        check = f'  ({e.check})' if e.check else ''
        lines.append(f'{e.name} = {value}{unit}{check}')
        where = e.declared_in + (f', sections {", ".join(e.sections)}' if e.sections else '')
        lines.append(f'    {where}' + (f': {e.comment}' if e.comment else ''))
    return '\n'.join(lines) + '\n'


def format_markdown(entries: list[Entry], title: str) -> str:
    out = [f'# {title}', '',
           'Generated by `scripts/run.sh --list-params md` (package defaults; '
           '`--scenario NAME` shows what a scenario changes). The check is the one the module '
           'applies through its typed getter when a run is built (a value outside it is exit 2 '
           'before anything starts); a blank check means the value is checked by hand in its '
           'module (a choice among laws, a list layout) or only by its type. A test keeps this '
           'file current.', '',
           '| parameter | default | unit | check | declared in | note |',
           '|---|---|---|---|---|---|']
    for e in entries:
        cell = lambda s: str(s).replace('|', '\\|')  # noqa: E731
        where = e.declared_in + (f' ({", ".join(e.sections)})' if e.sections else '')
        out.append(f'| `{e.name}` | {cell(_v(e.default))} | {e.unit} | {cell(e.check)} | '
                   f'{where} | {cell(e.comment)} |')
    return '\n'.join(out) + '\n'
