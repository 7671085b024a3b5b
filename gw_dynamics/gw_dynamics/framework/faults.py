"""The fault schedule of a run (truth world only): faults injected on purpose by the truth's
modules, deterministically, the same in every layout, the kernel and a replay.

A scenario (or ``scripts/run.sh --faults FILE``) declares them under ``faults`` (a truth
group: the flight software never sees the schedule, it has to find the faults itself)::

    faults:
      enabled: true
      st_bias_a:                  # a fault's name (any identifier)
        spacecraft: a
        unit: star_tracker        # the unit it strikes (UNITS)
        kind: bias                # what happens to it (KINDS[unit])
        start_s: 600.0            # simulated time it begins
        duration_s: 120.0         # how long it lasts (0: to the end of the run)
        value: [2.0e-5, 0.0, 0.0] # bias: rotation vector in the tracker's frame [rad];
                                  # noise: the factor on its noise; other kinds: none
      stuck_a3:
        spacecraft: a
        unit: thruster
        thruster: 3               # which one, 1-12 (thrust_n[2] of the command)
        kind: stuck_on
        start_s: 500.0
        value: 8.0e-5             # the thrust it delivers whatever it is commanded [N]

Kinds:

- star tracker ``outage``: the unit reports no solution (valid false, status STATUS_FAULT);
  ``frozen``: it repeats its last output as valid (a stuck image pipeline); ``bias``: its
  output rotated by ``value`` (a jump of its mounting or of its catalogue solution);
  ``noise``: its noise multiplied by ``value`` (a degraded detector);
- MOSA angle sensor ``dropout``: the sensor reports invalid;
- PAAM of one bench (``bench``: 1-2) ``stuck``: the mechanism sits at ``value`` = [in-plane,
  out-of-plane] [rad] whatever it is commanded (a jammed mechanism after a jump: a drive
  reset to its zero, a runaway to its end stop); within its range
  (``payload.paam_range_rad``). A PAAM stuck where it stands is not offered: the point-ahead
  angle it follows changes by ~0.4 nrad in 10 minutes, so nothing would show it in a run;
- thruster (``thruster``: 1-12) ``stuck_off``: it delivers nothing (a closed valve);
  ``stuck_on``: it delivers ``value`` [N] whatever it is commanded (a valve stuck open);
  ``gain``: it delivers ``value`` times its command (a partial blockage: 0.5 halves it);
- GRS channel of one test mass (``test_mass``: 1-2) ``dropout``: that test mass's readout
  reports nothing (the unit's other channel goes on); ``saturation``: its position readout
  sits at the full scale (``sensors.grs.range_m``, a railed channel, still flagged valid);
- laser link (``bench``: 1-2, the emitting bench of ``spacecraft``) ``interrupted``: the
  beam it emits over the window never arrives (its laser off, or the path blocked at the
  source: applied by the link at emission time, so the remote bench misses it one light
  time later).

- flight software (``node``: a flight role, ``navigation`` or ``dfacs``) ``killed``: the
  process of that node of ``spacecraft`` is killed (SIGKILL) once it reaches ``start_s``
  (no duration, no value). Carried out by the supervisor of ``scripts/run.sh``, in the
  layout where each node has its own process (``--layout distributed``); the supervisor
  restarts it and it rebuilds its state from its last checkpoint
  (:mod:`gw_dynamics.framework.checkpoint`), so the run's data are those of the run without
  the kill. The kernel and a replay have no processes: there the fault changes nothing.

A fault strikes the steps k with start <= k dt < start + duration, on the step grid of the
run's clock (integer nanoseconds: a start between two steps strikes from the next one).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from gw_dynamics.framework.constants import SPACECRAFT
from gw_dynamics.framework.params import ConfigError, get_bool

UNITS = ('star_tracker', 'mosa_angle', 'paam', 'thruster', 'grs', 'laser_link',
         'flight_software')
KINDS = {'star_tracker': ('outage', 'frozen', 'bias', 'noise'),
         'mosa_angle': ('dropout',),
         'paam': ('stuck',),
         'thruster': ('stuck_off', 'stuck_on', 'gain'),
         'grs': ('dropout', 'saturation'),
         'laser_link': ('interrupted',),
         'flight_software': ('killed',)}
# the key naming the unit's channel (1-based), for units that have several, and how many
CHANNEL_KEY = {'thruster': 'thruster', 'grs': 'test_mass', 'laser_link': 'bench', 'paam': 'bench'}
CHANNELS = {'thruster': 12, 'grs': 2, 'laser_link': 2, 'paam': 2}
_KEYS = {'spacecraft', 'unit', 'kind', 'start_s', 'duration_s', 'value', 'node',
         *CHANNEL_KEY.values()}
_SETTINGS = ('enabled',)


@dataclass(frozen=True)
class Fault:
    name: str
    spacecraft: str                 # 'a', 'b' or 'c'
    unit: str
    kind: str
    start_ns: int
    end_ns: int | None              # None: to the end of the run
    value: tuple[float, ...] = ()
    channel: int = 0                # the thruster (1-12), the test mass or bench (1-2); 0: one channel
    node: str = ''                  # flight_software: the role whose process is killed

    def active(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns and (self.end_ns is None or t_ns < self.end_ns)

    def describe(self) -> dict:
        """The fault as summary.json and the bag's metadata report it."""
        out = {'name': self.name, 'spacecraft': self.spacecraft, 'unit': self.unit,
               'kind': self.kind, 'start_s': self.start_ns / 1e9,
               'end_s': None if self.end_ns is None else self.end_ns / 1e9,
               'value': list(self.value)}
        if self.unit in CHANNEL_KEY:
            out[CHANNEL_KEY[self.unit]] = self.channel
        if self.node:
            out['node'] = self.node
        return out

    @property
    def fqn(self) -> str:
        """flight_software: the full name of the node it kills."""
        return f'/sc_{self.spacecraft}/{self.node}'


def _number(x, where: str, min_value: float | None = None) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise ConfigError(f'{where} must be a finite number, got {x!r}')
    if min_value is not None and x < min_value:
        raise ConfigError(f'{where} must be >= {min_value:g}, got {x!r}')
    return float(x)


def _fault(name: str, d: Any) -> Fault:
    where = f'faults.{name}'
    if not isinstance(d, Mapping):
        raise ConfigError(f'{where} must be a mapping ({", ".join(sorted(_KEYS))})')
    unknown = set(d) - _KEYS
    if unknown:
        raise ConfigError(f'{where}: unknown keys {sorted(unknown)}; known: {sorted(_KEYS)}')
    sc = d.get('spacecraft')
    if sc not in SPACECRAFT:
        raise ConfigError(f'{where}.spacecraft must be one of {list(SPACECRAFT)}, got {sc!r}')
    unit = d.get('unit')
    if unit not in UNITS:
        raise ConfigError(f'{where}.unit must be one of {list(UNITS)}, got {unit!r}')
    kind = d.get('kind')
    if kind not in KINDS[unit]:
        raise ConfigError(f'{where}.kind: a {unit} fault is one of {list(KINDS[unit])}, '
                          f'got {kind!r}')
    channel = 0
    extra = set(d) & (set(CHANNEL_KEY.values()) - {CHANNEL_KEY.get(unit)})
    if extra:
        raise ConfigError(f'{where}: a {unit} fault has no {sorted(extra)[0]} key')
    if unit in CHANNEL_KEY:
        key = CHANNEL_KEY[unit]
        channel = d.get(key)
        if isinstance(channel, bool) or not isinstance(channel, int) or \
                not 1 <= channel <= CHANNELS[unit]:
            raise ConfigError(f'{where}.{key}: which {key.replace("_", " ")}, '
                              f'1-{CHANNELS[unit]}, got {channel!r}')
    node = ''
    if unit == 'flight_software':
        from gw_dynamics.framework import registry
        flight = sorted(registry.flight_roles())
        node = d.get('node')
        if node not in flight:
            raise ConfigError(f'{where}.node: the flight node whose process is killed, one of '
                              f'{flight}, got {node!r}')
        if d.get('duration_s', 0.0) not in (0, 0.0):
            raise ConfigError(f'{where}: a killed process has no duration_s')
    elif 'node' in d:
        raise ConfigError(f'{where}: a {unit} fault has no node key')
    start = _number(d.get('start_s'), f'{where}.start_s', 0.0)
    dur = _number(d.get('duration_s', 0.0), f'{where}.duration_s', 0.0)
    v = d.get('value')
    if kind == 'bias':
        if not isinstance(v, (list, tuple)) or len(v) != 3:
            raise ConfigError(f'{where}.value: a bias is a rotation vector [rad] of 3 numbers, '
                              f'got {v!r}')
        value = tuple(_number(x, f'{where}.value') for x in v)
    elif kind == 'stuck':
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ConfigError(f'{where}.value: a stuck PAAM sits at [in-plane, out-of-plane] '
                              f'[rad], 2 numbers, got {v!r}')
        value = tuple(_number(x, f'{where}.value') for x in v)
    elif kind in ('noise', 'gain'):
        value = (_number(v, f'{where}.value', 0.0),)
    elif kind == 'stuck_on':
        value = (_number(v, f'{where}.value (the thrust [N])', 0.0),)
    else:
        if v is not None:
            raise ConfigError(f'{where}.value: a {kind} fault takes no value')
        value = ()
    start_ns = int(round(start * 1e9))
    return Fault(name, sc, unit, kind, start_ns,
                 None if dur == 0 else start_ns + int(round(dur * 1e9)), value, channel, node)


def table(params: Mapping) -> list[Fault]:
    """Every declared fault (enabled or not), in name order; ConfigError names a bad one."""
    d = params.get('faults', {}) if isinstance(params, Mapping) else {}
    if not isinstance(d, Mapping):
        raise ConfigError('faults must be a mapping of named faults')
    out = [_fault(n, d[n]) for n in sorted(d) if n not in _SETTINGS]
    paam_range = params.get('payload', {}).get('paam_range_rad') \
        if isinstance(params.get('payload'), Mapping) else None
    for f in out:
        if f.unit == 'paam' and paam_range is not None and max(map(abs, f.value)) > paam_range:
            raise ConfigError(f'faults.{f.name}.value: a PAAM sits within its range, '
                              f'+-{paam_range:g} rad (payload.paam_range_rad), got {list(f.value)}')
    return out


def schedule(params: Mapping, spacecraft: str | None = None) -> list[Fault]:
    """The faults of this run (none unless ``faults.enabled``), those of ``spacecraft`` if
    given, by start time (then name)."""
    faults = table(params)
    if not get_bool(params, 'faults.enabled', False):
        return []
    if spacecraft is not None:
        faults = [f for f in faults if f.spacecraft == spacecraft]
    return sorted(faults, key=lambda f: (f.start_ns, f.name))


class Injector:
    """The faults of one unit of one spacecraft, looked up by step time."""

    def __init__(self, faults: list[Fault], unit: str):
        self.faults = [f for f in faults if f.unit == unit]

    def active(self, t_ns: int) -> list[Fault]:
        return [f for f in self.faults if f.active(t_ns)] if self.faults else []


def report(files, overrides: Mapping | None, spacecraft,
           last_step_ns: int | None = None) -> list[dict]:
    """The faults of a run for its summary and its bag, as the spacecraft's sensors read
    them from these parameter files (ConfigError on a malformed schedule, before anything
    starts); those that start after the run's last step (at ``last_step_ns``) are left out
    (they never act: :func:`idle` says so)."""
    from gw_dynamics.framework.params import load_node_params
    out = []
    for sc in spacecraft:
        out += [f.describe() for f in schedule(load_node_params(files, f'/sc_{sc}/sensors',
                                                                overrides), sc)
                if last_step_ns is None or f.start_ns <= last_step_ns]
    return sorted(out, key=lambda f: (f['start_s'], f['spacecraft'], f['name']))


def idle(files, overrides: Mapping | None, spacecraft, last_step_ns: int) -> list[dict]:
    """Each enabled fault of these parameter files that would never act in a run of these
    spacecraft whose last step is at ``last_step_ns``: on a spacecraft the run leaves out, or
    starting after that step. ``{name, spacecraft, start_s, reason}`` (a warning for the
    launcher: such a fault is not in the run's :func:`report`, and nothing else shows it)."""
    from gw_dynamics.framework.constants import SPACECRAFT
    from gw_dynamics.framework.params import load_node_params
    seen: dict[str, Fault] = {}
    for sc in SPACECRAFT:
        for f in schedule(load_node_params(files, f'/sc_{sc}/sensors', overrides)):
            if f.spacecraft == sc:          # as that spacecraft's sensors read it
                seen.setdefault(f.name, f)
    out = []
    for name in sorted(seen):
        f = seen[name]
        if f.spacecraft not in spacecraft:
            why = (f'it is on spacecraft {f.spacecraft}, which this run leaves out (it runs '
                   f'{", ".join(spacecraft)})')
        elif f.start_ns > last_step_ns:
            why = (f'it starts at {f.start_ns / 1e9:g} s, after the run\'s last step (at '
                   f'{last_step_ns / 1e9:g} s)')
        else:
            continue
        out.append({'name': name, 'spacecraft': f.spacecraft, 'start_s': f.start_ns / 1e9,
                    'reason': why})
    return out


META = 'gw_pointing.faults'           # the bag's metadata record of the schedule (JSON)


def file_overrides(path) -> dict[str, Any]:
    """The parameters of a faults file (``scripts/run.sh --faults FILE``): a YAML mapping
    ``faults: {NAME: {spacecraft, unit, kind, start_s, duration_s, value[, thruster |
    test_mass | bench | node]}, ...}``
    (the block a scenario holds), as flat ``faults.*`` overrides with ``faults.enabled`` true
    unless the file says otherwise; each entry checked (ConfigError names the file and the entry)."""
    from pathlib import Path

    from gw_dynamics.framework.params import load_yaml_file
    p = Path(path)
    doc = load_yaml_file(p, 'the faults file')
    if not isinstance(doc, Mapping) or set(doc) != {'faults'} or not isinstance(doc['faults'], Mapping):
        raise ConfigError(f'the faults file {p} must hold one mapping, faults: {{NAME: {{...}}}}')
    body = dict(doc['faults'])
    body.setdefault('enabled', True)
    try:
        table({'faults': body})
    except ConfigError as exc:
        raise ConfigError(f'{p}: {exc}') from None
    out = {}
    for name, entry in body.items():
        if name in _SETTINGS:
            out[f'faults.{name}'] = entry
        else:
            for key, v in entry.items():
                out[f'faults.{name}.{key}'] = v
    return out
