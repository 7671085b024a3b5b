"""Dispersions: the uncertain truth values of a run, drawn from its seed (truth world only).

A scenario declares a table under ``dispersions`` (a truth group: the flight software never
sees it, nor the values drawn)::

    dispersions:
      enabled: true
      groups: [all]               # the groups drawn: 'all' or group names (the error budget
                                  # draws one group at a time)
      mass:                       # an entry; its name keys its own random stream
        param: spacecraft.mass_kg # a truth parameter, a number or a list of numbers
        group: mass_properties
        dist: normal              # normal: sigma is the 1-sigma; uniform: the half-width
        sigma: 0.01               # a number, or one per element of the parameter
        relative: true            # sigma relative to the nominal value (else absolute, additive)
        source: "..."             # where the 1-sigma comes from (README, models table)

The truth orbit's departure from the design, the ground's ephemeris (an orbit-determination
error: ``orbit.od_position_m`` and ``orbit.od_velocity_mps``, each spacecraft's initial state
offset, J2000 equatorial; as a plain value the same for every spacecraft), is drawn per
spacecraft the same way (absolute: its nominal is zero), but applied by the ephemeris itself
(:func:`orbit_offsets`, called by ``OrbitConfig.from_params``): every module that
propagates the truth orbit (the plants, the link delay) gets all three spacecraft's offsets
from the same draws; the plant reports its own spacecraft's.

Every element is drawn independently. Each entry has a stream of its own, keyed by (run
seed, spacecraft, 'dispersions', CRC-32 of the entry's name) (gw_dynamics.framework.seeds): adding,
removing or switching off one entry never changes another's draw, a spacecraft's draws do
not depend on which other spacecraft run, and a group drawn alone (the error budget) has the
values it has with every group drawn. The truth modules (plant, sensors) apply the table to
their own parameters when they are built (:func:`apply`), so every layout, the kernel and a
replay draw the same values from the same parameters; the launcher reports them
(:func:`report`) in ``summary.json`` and in the bag's metadata.
"""
from __future__ import annotations

import copy
import math
import zlib
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from gw_dynamics.framework.params import (ConfigError, TRUTH_GROUPS, get, get_bool, get_str_list,
                                          group_of)
from gw_dynamics.framework.seeds import stream

DISTRIBUTIONS = ('normal', 'uniform')
# what a spacecraft's plant and sensors are built from, the two modules that apply the draws
DISPERSED_GROUPS = frozenset({'spacecraft', 'plant', 'sensors'})
# the truth orbit's per-spacecraft initial-state offsets (the ephemeris applies them)
ORBIT_PARAMS = ('orbit.od_position_m', 'orbit.od_velocity_mps')
_SETTINGS = ('enabled', 'groups')


@dataclass(frozen=True)
class Entry:
    name: str
    param: str
    group: str
    dist: str
    sigma: tuple[float, ...]
    relative: bool
    source: str


def _entry(name: str, d: Any) -> Entry:
    where = f'dispersions.{name}'
    if not isinstance(d, Mapping):
        raise ConfigError(f'{where} must be a mapping (param, group, dist, sigma, relative, source)')
    unknown = set(d) - {'param', 'group', 'dist', 'sigma', 'relative', 'source'}
    if unknown:
        raise ConfigError(f'{where}: unknown keys {sorted(unknown)}')
    param = d.get('param')
    if not isinstance(param, str) or not param:
        raise ConfigError(f'{where}.param must name a truth parameter')
    g = group_of(param, where)
    if g not in TRUTH_GROUPS or g == 'dispersions':
        raise ConfigError(f'{where}.param = {param}: only truth parameters are dispersed '
                          f'(groups {sorted(DISPERSED_GROUPS)})')
    if g not in DISPERSED_GROUPS and param not in ORBIT_PARAMS:
        raise ConfigError(f'{where}.param = {param}: {g}.* is shared by the constellation '
                          f'(orbits, link, payload), not drawn per spacecraft; dispersed '
                          f'groups: {sorted(DISPERSED_GROUPS)}, and the orbit\'s '
                          f'{", ".join(ORBIT_PARAMS)}')
    dist = d.get('dist', 'normal')
    if dist not in DISTRIBUTIONS:
        raise ConfigError(f'{where}.dist must be one of {DISTRIBUTIONS}, got {dist!r}')
    s = d.get('sigma')
    sig = s if isinstance(s, (list, tuple)) else [s]
    if not sig or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                          and math.isfinite(x) and x >= 0 for x in sig):
        raise ConfigError(f'{where}.sigma must be a number >= 0 or a list of them, got {s!r}')
    rel = d.get('relative', False)
    if not isinstance(rel, bool):
        raise ConfigError(f'{where}.relative must be true or false')
    if rel and param in ORBIT_PARAMS:
        raise ConfigError(f'{where}: {param} is an offset from the design (nominal zero): '
                          'its sigma is absolute (relative: false)')
    group = d.get('group', '')
    if not isinstance(group, str) or not group or group == 'all':
        raise ConfigError(f'{where}.group must name a group (not "all")')
    return Entry(name, param, group, dist, tuple(float(x) for x in sig), rel,
                 str(d.get('source', '')))


def table(params: Mapping) -> list[Entry]:
    """The declared entries (every one, whether its group is drawn or not), in name order."""
    d = params.get('dispersions', {}) if isinstance(params, Mapping) else {}
    return [_entry(n, d[n]) for n in sorted(d) if n not in _SETTINGS]


def selected(params: Mapping) -> list[Entry]:
    """The entries drawn in this run: none unless ``dispersions.enabled``; those of
    ``dispersions.groups`` (default all)."""
    entries = table(params)
    if not get_bool(params, 'dispersions.enabled', False):
        return []
    groups = get_str_list(params, 'dispersions.groups', ['all'])
    known = {e.group for e in entries}
    bad = [g for g in groups if g != 'all' and g not in known]
    if bad:
        raise ConfigError(f'dispersions.groups names unknown groups {bad}; declared: {sorted(known)}')
    return [e for e in entries if 'all' in groups or e.group in groups]


def _draw(e: Entry, nominal, seed: int, sc: int):
    vec = isinstance(nominal, (list, tuple))
    x = np.array(nominal if vec else [nominal], dtype=float)
    if len(e.sigma) not in (1, len(x)):
        raise ConfigError(f'dispersions.{e.name}.sigma has {len(e.sigma)} elements, '
                          f'{e.param} has {len(x)}')
    sig = np.broadcast_to(np.array(e.sigma), x.shape)
    rng = stream(seed, sc, 'dispersions', key=zlib.crc32(e.name.encode()))
    u = rng.standard_normal(len(x)) if e.dist == 'normal' else rng.uniform(-1.0, 1.0, len(x))
    y = x * (1.0 + sig * u) if e.relative else x + sig * u
    out = [float(v) for v in y]
    return out if vec else out[0]


def draw(params: Mapping, seed: int, sc: int, orbit: bool | None = None) -> dict[str, dict]:
    """The values drawn for spacecraft ``sc``: entry name -> {param, group, nominal, value,
    dist, sigma, relative, source} (``orbit``: True, only the orbit's entries; False, all
    but those; None, every entry)."""
    out = {}
    for e in selected(params):
        if orbit is not None and (e.param in ORBIT_PARAMS) != orbit:
            continue
        nominal = get(params, e.param, None)
        if nominal is None:
            raise ConfigError(f'dispersions.{e.name}: parameter {e.param} does not exist')
        if isinstance(nominal, bool) or not (isinstance(nominal, (int, float)) or (
                isinstance(nominal, (list, tuple)) and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in nominal))):
            raise ConfigError(f'dispersions.{e.name}: {e.param} is not a number or a list of numbers')
        out[e.name] = {'param': e.param, 'group': e.group, 'nominal': nominal,
                       'value': _draw(e, nominal, seed, sc), 'dist': e.dist,
                       'sigma': list(e.sigma) if len(e.sigma) > 1 else e.sigma[0],
                       'relative': e.relative, 'source': e.source}
    return out


def apply(params: Mapping, seed: int, sc: int) -> tuple[dict, dict[str, dict]]:
    """(params with the drawn values in place of the nominal ones, the draws): what a truth
    module of spacecraft ``sc`` is built from. The input is not changed."""
    drawn = draw(params, seed, sc, orbit=False)     # the orbit's: the ephemeris applies them
    if not drawn:
        return params, {}
    out = copy.deepcopy(dict(params))
    for d in drawn.values():
        node = out
        *path, leaf = d['param'].split('.')
        for p in path:
            node = node[p]
        node[leaf] = d['value']
    return out, drawn


def report(files, overrides: Mapping | None, spacecraft, seed: int) -> dict:
    """The draws of a run for its summary and its bag: spacecraft name -> entry -> draw, as
    the spacecraft's plant and sensors draw them from these parameter files, its orbit's
    offset included (ConfigError on a malformed table, before anything starts). Only the
    run's spacecraft are listed; the truth orbit has all three's offsets."""
    from gw_dynamics.framework.params import load_node_params
    from gw_dynamics.framework.constants import sc_index
    out = {}
    for sc in spacecraft:
        d = {}
        for role in ('plant', 'sensors'):
            for name, v in draw(load_node_params(files, f'/sc_{sc}/{role}', overrides),
                                seed, sc_index(sc)).items():
                d.setdefault(name, v)
        out[sc] = d
    return out


def orbit_offsets(params: Mapping) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The truth orbit's initial-state offsets of A, B, C (9 position values [m], 9 velocity
    values [m/s], J2000 equatorial): each spacecraft's ``orbit.od_*`` as drawn for it from the
    run seed (``sim.seed``), else as configured; ((), ()) where all are zero."""
    from gw_dynamics.framework.params import get_int, get_vector
    seed = get_int(params, 'sim.seed', 0, min=0)
    parts = ([], [])
    for sc in range(3):
        drawn = {d['param']: d['value'] for d in draw(params, seed, sc, orbit=True).values()}
        for out, name in zip(parts, ORBIT_PARAMS):
            # the configured value checked as 3 finite numbers (run.sh --list-params says so)
            configured = get_vector(params, name, 3, [0.0, 0.0, 0.0])
            v = drawn.get(name, configured)
            if not (isinstance(v, (list, tuple)) and len(v) == 3 and all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                    for x in v)):
                raise ConfigError(f'{name} must be 3 finite numbers (x, y, z), got {v!r}')
            out.extend(float(x) for x in v)
    return tuple(tuple(p) if any(p) else () for p in parts)


META = 'gw_pointing.dispersions'      # the bag's metadata record of the draws (JSON)


__all__ = ['Entry', 'table', 'selected', 'draw', 'apply', 'report', 'orbit_offsets',
           'DISTRIBUTIONS', 'ORBIT_PARAMS', 'META']
