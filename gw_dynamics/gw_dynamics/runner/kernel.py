"""The numeric kernel of a run without middleware: every module of the constellation
(plant, sensors, navigation, DFACS per spacecraft, and the link delay) stepped in one Python
loop, exchanging the same message records the nodes exchange.

It is what ``scripts/bench.sh`` compares the ROS 2 layouts with, and what tests use to run
closed loops of the numeric cores quickly. Given the same parameters it produces the same
records, bit for bit, as the nodes do (a test checks it against a recorded bag).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.framework import registry
from gw_dynamics.framework.constants import SPACECRAFT, check_spacecraft, sc_index, spacecraft_list
from gw_dynamics.framework.module import RunInfo
from gw_dynamics.framework.params import ConfigError, load_node_params
from gw_dynamics.models.orbits.core import OrbitConfig, ephemeris_for
from gw_dynamics.runner import spec as S


@dataclass
class KernelResult:
    n_steps: int
    wall_s: float
    cpu_s: float
    counters: dict = field(default_factory=dict)


class Kernel:
    """Every registered module of a run (the spacecraft roles per spacecraft, the run-wide
    modules once), wired by their ports alone: an input is the record its topic (relative to
    the module's spacecraft namespace unless absolute) carried at step ``k + offset``. Each
    step runs the streaming modules first (given every input of step k there is), then the
    lockstep modules in the order of their step-k dependencies (spacecraft by spacecraft,
    ties by the roles' registered sequence). A time master's outputs open the next step: they
    are recorded when it begins, as its node publishes them then. Which roles exist, what they
    consume and what they need is read from the registry and the ports: the kernel names no
    role."""

    def __init__(self, param_files: list[Path], overrides: dict | None = None,
                 spacecraft: list[str] | None = None, *, prepare: bool = True):
        """Build (and, unless ``prepare`` is false, prepare) every module of the run from its
        own parameters; a bad parameter is a ConfigError naming the node it belongs to (the
        launchers build a kernel unprepared to check a run's values before starting it)."""
        overrides = dict(overrides or {})
        self.files = [Path(f) for f in param_files]
        if spacecraft is None:             # the scenario's own list (or -p's), as run.sh runs it
            spacecraft = S.scenario_settings(self.files, overrides)['spacecraft']
        if isinstance(spacecraft, str):
            spacecraft = spacecraft_list(spacecraft)
        self.spacecraft = list(spacecraft)
        if not self.spacecraft:
            raise ValueError('Kernel: no spacecraft to run')
        check_spacecraft(self.spacecraft)                   # a, b or c, each once (ValueError)
        overrides['scenario.spacecraft'] = list(self.spacecraft)
        # one ephemeris per distinct orbit configuration, shared by the modules that
        # propagate it (Module.EPHEMERIS: the truth's orbits, or the ground's ephemeris the
        # flight software navigates with, built from its own on-board parameters)
        # (a world's ephemeris is never the other's object, even where they are equal)
        ephemerides: dict[tuple[str, OrbitConfig], object] = {}

        def build(role: str, fqn: str, sc: int | None):
            cls = registry.module_class(role)
            try:
                p = load_node_params(self.files, fqn, overrides)   # its own world's parameters
                run = RunInfo(p)
                kw = {}
                if cls.EPHEMERIS:
                    key = (cls.EPHEMERIS, OrbitConfig.from_params(p, cls.EPHEMERIS))
                    if key not in ephemerides:
                        ephemerides[key] = ephemeris_for(p, run.clock, cls.EPHEMERIS)
                    kw['ephemeris'] = ephemerides[key]
                mod = cls(p, sc, run, **kw)
            except (ConfigError, ValueError, KeyError) as exc:
                raise ConfigError(f'{fqn}: {exc}') from None
            if prepare:
                mod.prepare()
            return mod
        every = registry.roles()
        self.mods: dict[int, dict] = {}
        for name in self.spacecraft:
            sc = sc_index(name)
            self.mods[sc] = {role: build(role, f'/sc_{name}/{role}', sc)
                             for role in registry.spacecraft_roles() if every[role].module}
        # run-wide modules (the link delay), one each
        self.shared = {role: build(role, f'/{role}', None)
                       for role in registry.run_roles() if every[role].module}
        self._wire()
        self.run = self._units[0]['mod'].run     # sim.* and run.* are the same in every world

    @property
    def link(self):
        """The link delay module (the run-wide module of the truth)."""
        return self.shared['link_delay']

    def _wire(self) -> None:
        """The step order and every port's absolute topic, from the ports each module
        instance uses (Module.inputs/outputs, as its node declares them)."""
        def topic(port, sc):
            return port.topic if port.topic.startswith('/') else \
                f'/sc_{SPACECRAFT[sc]}/{port.topic}'
        units = [(None, role, mod) for role, mod in self.shared.items()] + \
            [(sc, role, mod) for sc in sorted(self.mods) for role, mod in self.mods[sc].items()]
        seq = {role: r.sequence for role, r in registry.roles().items()}
        self._units = []
        for sc, role, mod in units:
            self._units.append({
                'name': role if sc is None else f'/sc_{SPACECRAFT[sc]}/{role}', 'mod': mod,
                'lockstep': mod.LOCKSTEP, 'master': mod.TIME_MASTER,
                'rank': (-1 if sc is None else sc, seq.get(role, 0)),
                'inputs': [(p.name, topic(p, sc), p.offset) for p in mod.inputs()],
                'outputs': {p.name: (topic(p, sc), p.type, p.event) for p in mod.outputs()}})
        # every lockstep input is made by a module of the run (events are recorded, not
        # handed on: no module steps on an event topic)
        made = {t for u in self._units for t, _, event in u['outputs'].values() if not event}
        for u in self._units:
            for port, t, _ in u['inputs']:
                if u['lockstep'] and t not in made:
                    raise RuntimeError(f'Kernel: {u["name"]} needs {t} (port {port}), which no '
                                       'module of the run makes')
        # lockstep order: Kahn's algorithm over step-k edges (an input of offset 0 made by a
        # module that is not a time master), the lowest (spacecraft, sequence) first
        made_by = {t: u['name'] for u in self._units if u['lockstep'] and not u['master']
                   for t, _, _ in u['outputs'].values()}
        lock = [u for u in self._units if u['lockstep']]
        deps = {u['name']: {made_by[t] for _, t, off in u['inputs'] if off == 0 and t in made_by}
                for u in lock}
        order = []
        while lock:
            ready = [u for u in lock if not deps[u['name']] - {o['name'] for o in order}]
            if not ready:
                raise RuntimeError('Kernel: these modules\' step-k inputs form a cycle or wait on '
                                   'one: ' + ', '.join(f'{u["name"]} (needs '
                                   + ', '.join(sorted(deps[u['name']])) + ')' for u in lock))
            u = min(ready, key=lambda x: x['rank'])
            order.append(u)
            lock.remove(u)
        self._streaming = [u for u in self._units if not u['lockstep']]
        self._order = self._streaming + order
        self._keep = -min([off for u in self._units for _, _, off in u['inputs']] + [0])

    def reset(self) -> None:
        """Every module back to the start of its run (Module.reset), the loop to step 0: the
        next run_loop repeats the run from the beginning."""
        for u in self._units:
            u['mod'].reset(u['mod'].run)
        if hasattr(self, 'k'):
            del self.k

    def dispersions(self) -> dict:
        """The truth's dispersed values of this run: spacecraft -> entry -> draw, as its modules
        drew them (gw_dynamics.framework.dispersions), the first to draw an entry first."""
        out = {}
        for sc in sorted(self.mods):
            d = {}
            for role in sorted(self.mods[sc], key=lambda r: registry.roles()[r].sequence):
                for k, v in getattr(self.mods[sc][role], 'dispersed', {}).items():
                    d.setdefault(k, v)
            out[SPACECRAFT[sc]] = d
        return out

    def _start(self) -> None:
        self.k = 0
        self.store: dict[str, dict[int, object]] = {}   # topic -> step -> record array
        self.last: dict[str, object] = {}               # topic -> its latest record array
        self.pending = []                               # time masters' outputs, next step's
        for u in self._order:
            if u['master']:
                self._outputs(u, u['mod'].begin(), None, self.pending)

    def _outputs(self, u, outs: dict, record, pending) -> None:
        mod = u['mod']
        for name, value in outs.items():
            t, typ, event = u['outputs'][name]
            per_step = self.store.setdefault(t, {})
            for arr in (value if isinstance(value, list) else (value,)):
                # /clock has no step, events are not handed on: recorded only
                if not event and 'step' in arr.dtype.names:
                    per_step[int(arr[0]['step'])] = arr
                self.last[t] = arr
                if pending is not None:
                    pending.append((t, typ, mod.stamp_ns(name, arr), arr))
                elif record is not None:
                    record(t, mod.stamp_ns(name, arr), arr, typ)

    def run_loop(self, n_steps: int | None = None,
                 record: Callable[[str, int, object, str], None] | None = None) -> KernelResult:
        """Run ``n_steps`` more steps (default: to the end of the run).
        ``record(topic, t_ns, arr, type)`` sees every record the nodes would publish."""
        if not hasattr(self, 'k'):
            self._start()
        clock = self.run.clock
        end = clock.n_steps if n_steps is None else min(clock.n_steps, self.k + n_steps)
        t0, c0 = time.perf_counter(), time.process_time()
        store, keep = self.store, self._keep
        for k in range(self.k, end):
            opened, self.pending = self.pending, []
            if record is not None:
                for t, typ, t_ns, arr in opened:
                    record(t, t_ns, arr, typ)
            given = {}
            for u in self._order:
                inputs = {}
                for port, t, off in u['inputs']:
                    rec = store.get(t, {}).get(k + off)
                    if rec is not None:
                        inputs[port] = rec[0]
                    elif u['lockstep'] and k + off >= 0:
                        raise RuntimeError(f'Kernel: {u["name"]} needs {t} of step {k + off}, '
                                           'which no module of the run has made')
                    elif u['lockstep']:
                        inputs[port] = None          # an offset input before the start
                if not u['lockstep']:
                    given[u['name']] = set(inputs)
                outs = u['mod'].step(k, inputs)
                self._outputs(u, outs, record, self.pending if u['master'] else None)
            # a streaming module also gets what the lockstep modules made of step k
            for u in self._streaming:
                late = {port: store[t][k + off][0] for port, t, off in u['inputs']
                        if port not in given[u['name']] and k + off in store.get(t, {})}
                if late:
                    self._outputs(u, u['mod'].step(k, late), record, None)
            for per_step in store.values():
                per_step.pop(k - keep, None)
        n = end - self.k
        self.k = end
        counters = {}
        for sc in sorted(self.mods):
            for role, mod in self.mods[sc].items():
                for c, v in mod.counters.items():
                    counters[f'/sc_{SPACECRAFT[sc]}/{role}.{c}'] = v
        return KernelResult(n, time.perf_counter() - t0, time.process_time() - c0, counters)


def encode(arr, typename: str, t_ns: int, frame_id: str = '') -> bytes:
    """CDR bytes of a kernel record, as the node would publish it."""
    return codec_for(typename).encode(t_ns, arr, frame_id)
