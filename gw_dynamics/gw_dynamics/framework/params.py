"""Parameter files: the ROS 2 ``--params-file`` YAML format, read without ROS.

The same files are given to the nodes with ``--params-file`` and to the numeric kernel and
tools through :func:`load_node_params`, which applies the ROS rules: sections keyed by node
name patterns (``/**``, ``/**/plant``, ``/sc_a/plant``), each with ``ros__parameters``;
nested mappings are parameter name prefixes joined by ``.``; later files override earlier
ones. :func:`validate_params_file` checks a file before any node is started so that a
malformed file is reported with its name and the offending key instead of an opaque rcl
error inside twelve processes.
"""
from __future__ import annotations

import contextlib
import math
import re
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml


class ConfigError(ValueError):
    """A parameter file or value is malformed or non-physical."""


class _Loader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):
    """SafeLoader (libyaml's parser where PyYAML has it: ~6x faster, the same documents)
    that reads floats as YAML 1.2 (and rcl) do: ``3.0e9`` and ``1e-5`` are floats, not the
    strings PyYAML's YAML 1.1 rules make of them."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$''', re.X),
    list('-+0123456789.'))


class _Dumper(yaml.SafeDumper):
    """SafeDumper that quotes every string :class:`_Loader` would read as something else
    (a hex run id such as ``272e80107489`` is a float to YAML 1.2's rules, and to rcl)."""


_Dumper.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeDumper.yaml_implicit_resolvers.items()}
for _first, _res in _Loader.yaml_implicit_resolvers.items():
    for _tag, _regexp in _res:
        if _tag == 'tag:yaml.org,2002:float' and (_tag, _regexp) not in _Dumper.yaml_implicit_resolvers.get(_first, []):
            _Dumper.yaml_implicit_resolvers.setdefault(_first, []).insert(0, (_tag, _regexp))
# and every string YAML 1.2 or rcl reads as an integer: digits with leading zeros (a hex run id
# such as 040619260858, which YAML 1.1 leaves a string and rcl read as 40619260858.0), hex, octal
_INT_LIKE = re.compile(r'^(?:[-+]?[0-9][0-9_]*|0x[0-9a-fA-F_]+|0o[0-7_]+)$')
for _first in '-+0123456789':
    _Dumper.yaml_implicit_resolvers.setdefault(_first, []).insert(0, ('tag:yaml.org,2002:int',
                                                                      _INT_LIKE))


def dump_params(doc, sort_keys: bool = False) -> str:
    """YAML text of a params document that :func:`read_params_file` (and rcl) read back as
    written: strings that look like numbers are quoted."""
    return yaml.dump(doc, Dumper=_Dumper, sort_keys=sort_keys)


def _pattern_to_regex(pattern: str) -> re.Pattern:
    if not pattern.startswith('/'):
        pattern = '/' + pattern
    out = ''
    for part in pattern.strip('/').split('/'):
        if part == '**':
            out += r'(?:/[^/]+)*'
        else:
            out += '/' + re.escape(part).replace(r'\*', '[^/]*')
    return re.compile('^' + out + '$')


def node_matches(pattern: str, fqn: str) -> bool:
    """Whether a params-file section key applies to the node with full name ``fqn``."""
    return bool(_pattern_to_regex(pattern).match(fqn))


def _is_scalar(v: Any) -> bool:
    return isinstance(v, (bool, int, float, str))


def _check_value(file: str, name: str, v: Any) -> None:
    if _is_scalar(v):
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f'{file}: parameter {name} is {v}; parameters must be finite')
        return
    if isinstance(v, list):
        if not v:
            raise ConfigError(f'{file}: parameter {name} is an empty list (ROS parameters '
                              'cannot hold an empty array of unknown type)')
        kinds = {type(x) for x in v}
        if not all(_is_scalar(x) for x in v):
            raise ConfigError(f'{file}: parameter {name}: lists must hold scalars only')
        if kinds == {int, float}:
            raise ConfigError(f'{file}: parameter {name} mixes integers and floats; write '
                              'every element as a float (e.g. 1.0)')
        if len(kinds) > 1:
            raise ConfigError(f'{file}: parameter {name} mixes element types {sorted(k.__name__ for k in kinds)}')
        for i, x in enumerate(v):
            _check_value(file, f'{name}[{i}]', x)
        return
    raise ConfigError(f'{file}: parameter {name} has unsupported type {type(v).__name__}')


def flatten(d: Mapping[str, Any], prefix: str = '', file: str = '<params>') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if not isinstance(k, str):
            raise ConfigError(f'{file}: key {k!r} under {prefix or "ros__parameters"} is not a string')
        name = f'{prefix}.{k}' if prefix else k
        if isinstance(v, Mapping):
            out.update(flatten(v, name, file))
        else:
            _check_value(file, name, v)
            out[name] = v
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    root: dict[str, Any] = {}
    for name, v in flat.items():
        parts = name.split('.')
        d = root
        for p in parts[:-1]:
            nxt = d.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f'parameter {name}: {p} is both a value and a group')
            d = nxt
        d[parts[-1]] = v
    return root


def read_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Parse and validate one params file: {section pattern: flat parameters}."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f'cannot read params file {path}: {exc.strerror}') from None
    try:
        doc = yaml.load(text, Loader=_Loader)  # noqa: S506 - safe loader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
        raise ConfigError(f'params file {path} is not valid YAML{where}: '
                          f'{getattr(exc, "problem", exc)}') from None
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ConfigError(f'params file {path}: top level must be a mapping of node names')
    out: dict[str, dict[str, Any]] = {}
    for section, body in doc.items():
        if not isinstance(section, str):
            raise ConfigError(f'params file {path}: node key {section!r} is not a string')
        if not isinstance(body, dict) or set(body) != {'ros__parameters'}:
            raise ConfigError(f'params file {path}: section {section!r} must contain exactly '
                              "one key 'ros__parameters'")
        params = body['ros__parameters']
        if params is None:
            params = {}
        if not isinstance(params, dict):
            raise ConfigError(f'params file {path}: {section}.ros__parameters must be a mapping')
        out[section] = flatten(params, file=str(path))
    return out


def parse_override(text: str) -> tuple[str, Any]:
    """One ``-p NAME:=VALUE`` of a command line (ROS syntax; the value read as YAML) ->
    (name, value). ConfigError (a ValueError: argparse reports it) on anything else."""
    if ':=' not in text:
        raise ConfigError(f'-p expects NAME:=VALUE, got {text!r}')
    k, v = text.split(':=', 1)
    try:
        return k.strip(), yaml.safe_load(v)
    except yaml.YAMLError as exc:
        why = str(getattr(exc, 'problem', None) or exc).strip()
        raise ConfigError(f'-p {text!r}: the value is not YAML ({why})') from None


def validate_params_file(path: str | Path) -> None:
    read_params_file(path)


# ------------------------------------------------------------------ two worlds
# Every parameter belongs to one group, named by its first component; each group belongs to
# a world. The *truth* (plant, sensors, link delay: what the universe is) and the *flight*
# software (navigation, DFACS: what the spacecraft believes, its on-board knowledge and
# tuning) never share a parameter; both read the run-wide groups (time step, seed, run
# directory, scenario). A node is given the files (or the filtered views of mixed files,
# :func:`world_view`) of its own world only, so the flight software cannot read the truth.
RUN_GROUPS = frozenset({'sim', 'run', 'scenario', 'replay', 'spacecraft_id'})
TRUTH_GROUPS = frozenset({'spacecraft', 'payload', 'plant', 'sensors', 'link', 'orbit',
                          'dispersions', 'faults'})
FLIGHT_GROUPS = frozenset({'onboard', 'navigation', 'dfacs'})
WORLDS = {'run': RUN_GROUPS, 'truth': RUN_GROUPS | TRUTH_GROUPS,
          'flight': RUN_GROUPS | FLIGHT_GROUPS,
          'all': RUN_GROUPS | TRUTH_GROUPS | FLIGHT_GROUPS}
# a node's world is its role's (the last component of its name), as the package that
# registers the role declares it (gw_dynamics.framework.registry); every other node (recorder,
# player, the launcher itself) reads the run-wide groups only


def group_of(name: str, where: str = '<params>') -> str:
    """The group of parameter ``name`` (its first component); ConfigError if no world knows it."""
    g = name.split('.', 1)[0]
    if g not in WORLDS['all']:
        raise ConfigError(f'{where}: parameter {name}: unknown group {g!r}; known groups: '
                          f'truth {sorted(TRUTH_GROUPS)}, flight software '
                          f'{sorted(FLIGHT_GROUPS)}, run-wide {sorted(RUN_GROUPS)}')
    return g


# Parameters no package config file declares, set by the launchers (run.dir, run.id, the
# start gate...), by a scenario (its name, spacecraft and metrics settings) or by replay.sh;
# the dispersion table (dispersions.*) is checked entry by entry by framework.dispersions,
# the fault schedule (faults.*) by framework.faults.
LAUNCHER_PARAMS: dict[str, str] = {
    'run.dir': 'the run directory (scripts/run.sh --out)',
    'run.id': "the run's identity, drawn per run: a node that sees another run's stops",
    'run.start_gate': 'the nodes the time master waits for before step 0 (the launcher)',
    'run.cache_dir': 'where the orbit propagation is cached (the launcher: .cache/)',
    'run.record_exclude': 'topics the recorder leaves out (default: none of the run\'s)',
    'spacecraft_id': "the node's spacecraft (the launcher, from its namespace)",
    'scenario.name': "the scenario's name (its file)",
    'scenario.description': "the scenario's one-line description (its file)",
    'scenario.spacecraft': 'the spacecraft of the run (the scenario; run.sh --spacecraft)',
    'scenario.compare_loops': 'estimators whose closed loop the metrics also run (companion loops)',
    'scenario.metrics.settle_s': 'estimator metrics start after this many seconds',
    'scenario.metrics.control_settle_s': 'control-error metrics start after this many seconds',
    'scenario.metrics.baselines': 'replay the baseline estimators in the metrics (true/false)',
    'replay.bag': 'the bag replay.sh plays (the launcher)',
    'replay.topics': 'the topics the player feeds to the replayed nodes',
    'replay.passthrough': 'topics copied from the bag into the replay\'s bag, not played',
    'replay.monitor': "the replayed nodes' per-step outputs (the player's flow control)",
    'replay.window_steps': 'how many steps the player may run ahead (replay.sh --window)',
}
CHECKED_ELSEWHERE = ('dispersions.', 'faults.')


def declared_names(files: Iterable[str | Path]) -> frozenset[str]:
    """Every parameter name the given (package config) files declare, with LAUNCHER_PARAMS."""
    out = set(LAUNCHER_PARAMS)
    for f in files:
        for params in read_params_file(f).values():
            out.update(params)
    return frozenset(out)


def check_names(names: Iterable[str], declared: frozenset[str], where: str) -> None:
    """ConfigError for the first name that is not declared: a misspelt parameter would
    otherwise be ignored silently. The message names the closest declared names."""
    import difflib
    for name in names:
        if name in declared or name.startswith(CHECKED_ELSEWHERE):
            continue
        close = difflib.get_close_matches(name, sorted(declared), n=3, cutoff=0.8)
        group = name.split('.', 1)[0] + '.'
        hint = (f'; did you mean {" or ".join(close)}?' if close else
                f'; the declared {group}* parameters are in the package config files '
                '(<package>/config/*.yaml)' if any(d.startswith(group) for d in declared)
                else '')
        raise ConfigError(f'{where}: unknown parameter {name}{hint}')


def check_sections(path: str | Path, fqns: Iterable[str]) -> None:
    """ConfigError when a section of a params file addresses no node a run can have (a
    misspelt node name would otherwise leave its parameters unused)."""
    import difflib
    fqns = sorted(fqns)
    for section in read_params_file(path):
        if not any(node_matches(section, f) for f in fqns):
            close = difflib.get_close_matches(section, fqns, n=3, cutoff=0.6)
            raise ConfigError(f'{path}: section {section!r} addresses no node of a run'
                              + (f'; did you mean {" or ".join(close)}?' if close else
                                 f'; the nodes are {", ".join(fqns)} (or /** for all)'))


def world_of_fqn(fqn: str) -> str:
    """The world of a node from its full name: ``/sc_a/navigation`` -> 'flight'."""
    from gw_dynamics.framework.registry import role_world
    return role_world(fqn.rstrip('/').rsplit('/', 1)[-1])


def in_world(flat: Mapping[str, Any], world: str, where: str = '<params>') -> dict[str, Any]:
    """The parameters of ``flat`` (flat names) that belong to ``world``."""
    groups = WORLDS[world]
    return {k: v for k, v in flat.items() if group_of(k, where) in groups}


def world_view(path: str | Path, world: str) -> dict[str, dict[str, Any]] | None:
    """A params file seen from ``world``: {section: flat parameters} with the other world's
    parameters left out (sections left empty dropped); None when nothing of it is in the
    world. ``read_params_file(path)`` itself when all of it is."""
    doc = read_params_file(path)
    out = {}
    for section, params in doc.items():
        kept = in_world(params, world, str(path))
        if kept:
            out[section] = kept
    return out or None


def write_params(path: Path, doc: Mapping[str, Mapping[str, Any]], header: str = '') -> Path:
    """Write {section: flat parameters} as a ROS 2 params file (floats exactly: repr)."""
    body = {s: {'ros__parameters': unflatten(p)} for s, p in doc.items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(header + dump_params(body))
    return path


def load_node_params(files: Iterable[str | Path], fqn: str,
                     overrides: Mapping[str, Any] | None = None,
                     world: str | None = None) -> dict[str, Any]:
    """Nested parameters that node ``fqn`` sees when started with these params files: its
    world's parameters only (``world``, default that of its role: :func:`world_of_fqn`), as
    the launcher gives it only its world's files (:func:`world_view`)."""
    world = world or world_of_fqn(fqn)
    flat: dict[str, Any] = {}
    for f in files:
        for section, params in read_params_file(f).items():
            if node_matches(section, fqn):
                flat.update(in_world(params, world, str(f)))
    if overrides:
        flat.update(in_world(overrides, world, '-p'))
    return unflatten(flat)


# ------------------------------------------------------------------ typed access helpers
_MISSING = object()
# While recording_checks() is active, each typed getter below notes the check it applies to
# a parameter (its type, range or allowed values): scripts/run.sh --list-params shows them.
_CHECKS: dict[str, str] | None = None


@contextlib.contextmanager
def recording_checks():
    """Collect {parameter name: the check its getter applies} while the block runs."""
    global _CHECKS
    prev, _CHECKS = _CHECKS, {}
    try:
        yield _CHECKS
    finally:
        _CHECKS = prev


def _note(name: str, text: str) -> None:
    if _CHECKS is not None:
        _CHECKS.setdefault(name, text)


def _range_text(kind: str, min=None, max=None, positive=False) -> str:
    parts = ['> 0'] if positive else []
    if min is not None:
        parts.append(f'>= {min:g}' if isinstance(min, float) else f'>= {min}')
    if max is not None:
        parts.append(f'<= {max:g}' if isinstance(max, float) else f'<= {max}')
    return kind + (', ' + ', '.join(parts) if parts else '')


def get(params: Mapping[str, Any], name: str, default: Any = _MISSING) -> Any:
    """Dotted lookup in nested parameters; raises ConfigError naming the parameter."""
    d: Any = params
    for p in name.split('.'):
        if not isinstance(d, Mapping) or p not in d:
            if default is _MISSING:
                raise ConfigError(f'missing parameter {name}')
            return default
        d = d[p]
    return d


def get_float(params, name, default=_MISSING, *, min=None, max=None, positive=False) -> float:
    _note(name, _range_text('finite number', min, max, positive))
    v = get(params, name, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f'parameter {name} must be a number, got {v!r}')
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f'parameter {name} must be finite, got {v}')
    if positive and not v > 0:
        raise ConfigError(f'parameter {name} must be > 0, got {v}')
    return _in_range(name, v, min, max)


def _in_range(name, v, min, max):
    if min is not None and v < min:
        raise ConfigError(f'parameter {name} must be >= {min}, got {v}')
    if max is not None and v > max:
        raise ConfigError(f'parameter {name} must be <= {max}, got {v}')
    return v


def get_int(params, name, default=_MISSING, *, min=None, max=None) -> int:
    _note(name, _range_text('integer', min, max))
    v = get(params, name, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(f'parameter {name} must be an integer, got {v!r}')
    return _in_range(name, v, min, max)


def get_bool(params, name, default=_MISSING) -> bool:
    _note(name, 'true or false')
    v = get(params, name, default)
    if not isinstance(v, bool):
        raise ConfigError(f'parameter {name} must be true or false, got {v!r}')
    return v


def get_str(params, name, default=_MISSING, *, choices=None) -> str:
    _note(name, f'one of {", ".join(map(str, choices))}' if choices is not None else 'string')
    v = get(params, name, default)
    if not isinstance(v, str):
        raise ConfigError(f'parameter {name} must be a string, got {v!r}')
    if choices is not None and v not in choices:
        raise ConfigError(f'parameter {name} must be one of {list(choices)}, got {v!r}')
    return v


def get_vector(params, name, n=None, default=_MISSING, *, finite=True) -> list[float]:
    _note(name, (f'{n} ' if n is not None else 'list of ') + ('finite ' if finite else '') + 'numbers')
    v = get(params, name, default)
    if not isinstance(v, (list, tuple)) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise ConfigError(f'parameter {name} must be a list of numbers, got {v!r}')
    if n is not None and len(v) != n:
        raise ConfigError(f'parameter {name} must have {n} elements, got {len(v)}')
    out = [float(x) for x in v]
    if finite and not all(math.isfinite(x) for x in out):
        raise ConfigError(f'parameter {name} must be finite, got {out}')
    return out


def get_str_list(params, name, default=_MISSING) -> list[str]:
    _note(name, 'list of strings')
    v = get(params, name, default)
    if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
        raise ConfigError(f'parameter {name} must be a list of strings, got {v!r}')
    return list(v)


def load_yaml_file(path, what: str):
    """The YAML document of a user's file (a host plan, a faults file), or ConfigError
    naming ``what`` and the file: unreadable, or not YAML."""
    import yaml
    p = Path(path)
    try:
        return yaml.safe_load(p.read_text())
    except OSError as exc:
        raise ConfigError(f'cannot read {what} {p}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ConfigError(f'{what} {p} is not valid YAML: {exc}') from None
