"""What the runner finds installed: every gw-pointing package registers itself (its node
roles, parameter files, compiled kernels and evaluation hooks) under the setuptools entry
point group ``gw_pointing.packages``, the way rosbag2 finds its storage plugins. The runner
and the kernel discover the flight software here instead of naming it: gw_dynamics depends on
no flight package, the flight packages depend on it.

A package's entry point names a :class:`Package` object (``gw_navigation.plugin:PACKAGE``).
"""
from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass, field

GROUP = 'gw_pointing.packages'
WORLDS = ('truth', 'flight', 'run')


class RegistryError(RuntimeError):
    """The installed packages do not make a consistent set (none, a role twice...)."""


@dataclass(frozen=True)
class Role:
    """One kind of node of a run."""
    name: str                 # the node's name, and its role ('plant', 'navigation')
    world: str                # whose parameters it reads: 'truth', 'flight' or 'run' (params)
    executable: str           # console script of its process (distributed layout)
    node: str                 # 'module:Class' of its rclpy node
    module: str = ''          # 'module:Class' of its middleware-free module (kernel, replay)
    per_spacecraft: bool = True   # one per spacecraft (namespace /sc_x) or one per run
    sequence: int = 0         # order of the nodes in a run's node list (and the start gate)
    in_run: bool = True       # started by scripts/run.sh (the player only by replay.sh)

    def __post_init__(self):
        if self.world not in WORLDS:
            raise RegistryError(f'role {self.name}: world {self.world!r} is not one of {WORLDS}')


@dataclass(frozen=True)
class Package:
    name: str
    order: int                                  # parameter files load in this order
    roles: tuple[Role, ...] = ()
    config_files: tuple[str, ...] = ()          # share/<name>/config/..., in load order
    jit_modules: tuple[str, ...] = ()           # modules with a warmup() of numba kernels
    hooks: dict[str, str] = field(default_factory=dict)   # 'metrics', 'report', 'key_results' -> 'mod:fn'


def load_entry(entry: str):
    """``'package.module:name'`` -> the object."""
    module, _, name = entry.partition(':')
    return getattr(importlib.import_module(module), name)


@functools.cache
def packages() -> tuple[Package, ...]:
    """The registered packages, in parameter load order."""
    from importlib.metadata import entry_points
    found = []
    for ep in entry_points(group=GROUP):
        try:
            pkg = ep.load()
        except Exception as exc:  # noqa: BLE001 - named, with the entry point
            raise RegistryError(f'entry point {ep.name} = {ep.value} of group {GROUP} does not '
                                f'load: {type(exc).__name__}: {exc}') from exc
        if not isinstance(pkg, Package) or pkg.name != ep.name:
            raise RegistryError(f'entry point {ep.name} = {ep.value} of group {GROUP} is not '
                                f'the Package {ep.name!r}')
        found.append(pkg)
    if not any(p.name == 'gw_dynamics' for p in found):
        raise RegistryError(f'no gw-pointing packages registered (entry point group {GROUP}): '
                            'run scripts/bootstrap.sh, or source scripts/env.sh')
    return tuple(sorted(found, key=lambda p: (p.order, p.name)))


@functools.cache
def roles() -> dict[str, Role]:
    """Every role of the installed packages, by name."""
    out: dict[str, Role] = {}
    for pkg in packages():
        for r in pkg.roles:
            if r.name in out:
                raise RegistryError(f'role {r.name} is registered twice (by {pkg.name} too)')
            out[r.name] = r
    return out


def spacecraft_roles() -> tuple[str, ...]:
    """The roles a spacecraft is made of, in node-list order (plant, sensors, ...)."""
    return tuple(r.name for r in sorted(roles().values(), key=lambda r: r.sequence)
                 if r.per_spacecraft and r.in_run)


def run_roles() -> tuple[str, ...]:
    """The run-wide roles scripts/run.sh starts beside the spacecraft (link delay, recorder)."""
    return tuple(r.name for r in sorted(roles().values(), key=lambda r: r.sequence)
                 if not r.per_spacecraft and r.in_run)


def flight_roles() -> tuple[str, ...]:
    """The per-spacecraft roles of the flight software (world 'flight': navigation, DFACS):
    the nodes that checkpoint, and that the supervisor restarts when killed."""
    return tuple(r.name for r in sorted(roles().values(), key=lambda r: r.sequence)
                 if r.world == 'flight' and r.per_spacecraft)


def role_world(role: str) -> str:
    """The world of a role's parameters; 'run' for anything else (the launcher, a tool)."""
    r = roles().get(role)
    return r.world if r is not None else 'run'


def module_class(role: str):
    """The middleware-free module class of a role (KeyError naming the known ones)."""
    r = roles().get(role)
    if r is None or not r.module:
        known = sorted(n for n, x in roles().items() if x.module)
        raise KeyError(f'no module registered for role {role!r}; known: {", ".join(known)}')
    return load_entry(r.module)


def hook(name: str):
    """The one registered function of an evaluation hook ('metrics', 'report'), or None when
    no installed package provides it."""
    entries = [(p.name, p.hooks[name]) for p in packages() if name in p.hooks]
    if len(entries) > 1:
        raise RegistryError(f'hook {name!r} is registered by several packages: {entries}')
    return load_entry(entries[0][1]) if entries else None
