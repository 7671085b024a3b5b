"""What a run is made of: the node list of a scenario, their parameter files, command lines.

The same :class:`NodeSpec` list starts the *distributed* layout (one process per node, each
its console script with ``--ros-args``) and the *composed* layout (one ``gw_composed``
process creating every node with the same ROS arguments on one executor), so both layouts
load exactly the same parameters.
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path


from gw_dynamics.framework import params as P, registry
from gw_dynamics.framework.constants import SPACECRAFT, check_spacecraft
from gw_dynamics.framework.outdir import atomic_write_text
from gw_dynamics.framework.params import (ConfigError, dump_params, get_str, get_str_list, load_node_params,
                                          read_params_file, unflatten, world_view, write_params)

# Parameter files, in load order (later files override earlier ones): each registered
# package's (gw_dynamics.framework.registry), the truth's (gw_dynamics: the universe the plant,
# sensors and link delay simulate) first, then the flight software's own (on-board
# knowledge, navigation, control). sim.yaml holds the run-wide settings both read. Each node
# gets its own world's files only (world_files).


def config_file_names() -> dict[str, list[str]]:
    """package -> its parameter files, in load order."""
    return {p.name: list(p.config_files) for p in registry.packages()}


def package_of(role: str) -> str:
    for p in registry.packages():
        if any(r.name == role for r in p.roles):
            return p.name
    raise ConfigError(f'no installed package registers the role {role!r}')


def executable_in(package: str, name: str) -> str:
    """The console script ``name`` of ``package``, where ``ros2 run PACKAGE NAME`` finds it
    (``lib/PACKAGE/`` of its install prefix, setup.cfg's script_dir)."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        exe = Path(prefix) / 'lib' / package / name
        if prefix and exe.is_file():
            return str(exe)
    raise ConfigError(f'executable {name} of {package} not found in lib/{package} of '
                      'AMENT_PREFIX_PATH; run scripts/bootstrap.sh')


def executable(role: str) -> str:
    """The console script of a role's node."""
    return executable_in(package_of(role), registry.roles()[role].executable)


@dataclass
class NodeSpec:
    role: str
    sc: str | None
    name: str
    namespace: str
    executable: str
    entry: str
    ros_args: list[str] = field(default_factory=list)

    @property
    def fqn(self) -> str:
        return f'{self.namespace.rstrip("/")}/{self.name}' if self.namespace != '/' else f'/{self.name}'

    @property
    def label(self) -> str:
        return f'{self.role}[{self.sc}]' if self.sc else self.role

    def command(self) -> list[str]:
        return [self.executable] + self.ros_args


def share_dir(package: str) -> Path:
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        p = Path(prefix) / 'share' / package
        if (p / 'package.xml').is_file():
            return p
    raise ConfigError(f'package {package} not found on AMENT_PREFIX_PATH; run scripts/env.sh')


def config_files() -> list[Path]:
    files = []
    for pkg, names in config_file_names().items():
        d = share_dir(pkg) / 'config'
        for n in names:
            p = d / n
            if p.is_file():
                files.append(p)
    return files


def node_names() -> list[str]:
    """The full name of every node a run or a replay can have (each spacecraft's roles, the
    run-wide ones)."""
    every = registry.roles()
    return [f'/sc_{s}/{r}' for s in SPACECRAFT for r, role in every.items() if role.per_spacecraft] \
        + [f'/{r}' for r, role in every.items() if not role.per_spacecraft]


def check_parameters(files: list[Path], overrides: dict, where_overrides: str = '-p') -> None:
    """Every name the run's files beyond the package config files (the scenario, the user's
    params files) and the command line's overrides set must be declared, and every section
    of those files must address a node: ConfigError otherwise (exit 2 before anything
    starts). The values are checked by building the modules (Kernel(prepare=False))."""
    base = config_files()
    declared = P.declared_names(base)
    fqns = node_names()
    known = {Path(f).resolve() for f in base}
    for f in files:
        if Path(f).resolve() in known:
            continue
        P.check_sections(f, fqns)
        for params in P.read_params_file(f).values():
            P.check_names(params, declared, str(f))
    P.check_names(overrides, declared, where_overrides)


def scenario_file(name: str) -> Path:
    p = Path(name)
    if p.suffix in ('.yaml', '.yml') and p.is_file():
        return p.resolve()
    p = share_dir('gw_dynamics') / 'config' / 'scenarios' / f'{name}.yaml'
    if not p.is_file():
        known = sorted(x.stem for x in p.parent.glob('*.yaml'))
        raise ConfigError(f'unknown scenario {name!r}; known: {", ".join(known)} '
                          '(or give a path to a params file)')
    return p


def scenarios() -> list[str]:
    return sorted(x.stem for x in (share_dir('gw_dynamics') / 'config' / 'scenarios').glob('*.yaml'))


def build_specs(param_files: list[Path], overrides: dict[str, object],
                spacecraft: list[str], overrides_file: Path) -> list[NodeSpec]:
    """Node specs of a run. ``overrides`` (launcher options, ``-p`` of run.sh, the start
    gate) are written to ``overrides_file``, loaded after every other params file: with
    several ``--params-file`` rcl lets a later file win over ``-p`` on the command line, so
    a file last in line is the one reliable way to override."""
    for f in param_files:
        read_params_file(f)                     # clear errors before anything starts
    specs = []
    roles = registry.roles()
    for sc in spacecraft:
        for role in registry.spacecraft_roles():
            specs.append(NodeSpec(role, sc, role, f'/sc_{sc}', executable(role), roles[role].node))
    for role in registry.run_roles():
        specs.append(NodeSpec(role, None, role, '/', executable(role), roles[role].node))
    flat = dict(overrides)
    flat['run.start_gate'] = [s.fqn for s in specs]
    overrides_file.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(overrides_file,
        '# Written by gw_run: the launcher options of this run, loaded after every other file.\n'
        + dump_params({'/**': {'ros__parameters': unflatten(flat)}}, sort_keys=True))
    read_params_file(overrides_file)
    set_ros_args(specs, list(param_files) + [overrides_file], overrides_file.parent / 'params')
    return specs


def world_files(files: list[Path], split_dir: Path) -> dict[str, list[Path]]:
    """The params files each world's nodes are given, in load order: a file that lies wholly
    in a world as it is, the part of a mixed file (a scenario, a user's file, the launcher's
    overrides) that belongs to the world as a filtered copy written to ``split_dir``, nothing
    of a file with nothing for the world. Every parameter's group is checked on the way
    (ConfigError naming the file and the parameter)."""
    out: dict[str, list[Path]] = {w: [] for w in ('truth', 'flight', 'run')}
    for i, f in enumerate(files):
        f = Path(f)
        whole = read_params_file(f)
        for world in out:
            view = world_view(f, world)
            if view is None:
                continue
            if view == whole:
                out[world].append(f)
                continue
            out[world].append(write_params(
                split_dir / f'{i:02d}_{f.stem}.{world}.yaml', view,
                f'# Written by gw_run: the {world} world\'s part of {f}\n'))
    return out


def set_ros_args(specs: list[NodeSpec], files: list[Path], split_dir: Path) -> None:
    """Each spec's ``--ros-args``: its namespace and name, then the params files of its world
    (:func:`world_files`) in order: the flight software's nodes never get a truth file."""
    per_world = world_files(list(files), split_dir)
    for s in specs:
        args = ['--ros-args', '-r', f'__ns:={s.namespace}', '-r', f'__node:={s.name}']
        for f in per_world[registry.role_world(s.role)]:
            args += ['--params-file', str(f)]
        s.ros_args = args


def _ros_value(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(_ros_value(x) for x in v) + ']'
    if isinstance(v, str):
        return v
    if isinstance(v, float):
        return repr(v)
    return str(v)


def scenario_settings(param_files: list[Path], overrides: dict | None = None) -> dict:
    """The launcher's own section of the scenario (``scenario.*`` of the ``/**`` section), with
    the command line's ``-p`` overrides; a spacecraft that is not a, b or c, or one named twice,
    is a ConfigError."""
    p = load_node_params(param_files, '/launcher', overrides)
    sc = get_str_list(p, 'scenario.spacecraft', list(SPACECRAFT))
    try:
        sc = check_spacecraft(sc)
    except ValueError as exc:
        raise ConfigError(f'scenario.spacecraft: {exc}') from None
    if not sc:
        raise ConfigError('scenario.spacecraft: no spacecraft to run')
    return {'name': get_str(p, 'scenario.name', 'custom'), 'spacecraft': list(sc),
            'description': get_str(p, 'scenario.description', '')}


def write_spec(path: Path, specs: list[NodeSpec]) -> None:
    atomic_write_text(path, json.dumps([asdict(s) for s in specs], indent=1))


def read_spec(path: Path) -> list[NodeSpec]:
    return [NodeSpec(**d) for d in json.loads(Path(path).read_text())]
