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
from gw_dynamics.framework.constants import SPACECRAFT, sc_index, spacecraft_list
from gw_dynamics.framework.module import RunInfo
from gw_dynamics.framework.params import load_node_params
from gw_dynamics.models.orbits.core import OrbitConfig, ephemeris_for
from gw_dynamics.runner import spec as S


@dataclass
class KernelResult:
    n_steps: int
    wall_s: float
    cpu_s: float
    counters: dict = field(default_factory=dict)


class Kernel:
    def __init__(self, param_files: list[Path], overrides: dict | None = None,
                 spacecraft: list[str] | None = None):
        overrides = dict(overrides or {})
        self.files = [Path(f) for f in param_files]
        if spacecraft is None:             # the scenario's own list, as scripts/run.sh runs it
            spacecraft = overrides.get('scenario.spacecraft')
            if spacecraft is None:
                spacecraft = S.scenario_settings(self.files)['spacecraft']
        if isinstance(spacecraft, str):
            spacecraft = spacecraft_list(spacecraft)
        self.spacecraft = list(spacecraft)
        if not self.spacecraft:
            raise ValueError('Kernel: no spacecraft to run')
        overrides['scenario.spacecraft'] = list(self.spacecraft)
        base = load_node_params(self.files, '/link_delay', overrides)
        self.run = RunInfo(base)
        # the truth's orbits (plant, link delay) and the ground's ephemeris the flight
        # software navigates with (navigation's on-board knowledge): two worlds, two objects
        self.eph = ephemeris_for(base, self.run.clock)
        # each spacecraft's navigation builds its ground ephemeris from its own on-board
        # parameters, as its node does; equal sections share one object
        grounds: dict[OrbitConfig, object] = {}
        self.mods: dict[int, dict] = {}
        for name in self.spacecraft:
            sc = sc_index(name)
            self.mods[sc] = {}
            for role in registry.spacecraft_roles():
                # each module sees its own world's parameters only (params.world_of_fqn)
                p = load_node_params(self.files, f'/sc_{name}/{role}', overrides)
                cls = registry.module_class(role)
                if role == 'navigation':
                    key = OrbitConfig.from_params(p, 'onboard.orbit')
                    if key not in grounds:
                        grounds[key] = ephemeris_for(p, self.run.clock, 'onboard.orbit')
                kw = {'ephemeris': self.eph} if role == 'plant' else \
                    {'ephemeris': grounds[key]} if role == 'navigation' else {}
                self.mods[sc][role] = cls(p, sc, RunInfo(p), **kw)
                self.mods[sc][role].prepare()
        link_cls = registry.module_class('link_delay')
        self.link = link_cls(base, None, self.run, ephemeris=self.eph)
        self.link.prepare()

    def reset(self) -> None:
        """Every module back to the start of its run (Module.reset), the loop to step 0: the
        next run_loop repeats the run from the beginning."""
        for mods in self.mods.values():
            for mod in mods.values():
                mod.reset(mod.run)
        self.link.reset(self.link.run)
        if hasattr(self, 'k'):
            del self.k

    def dispersions(self) -> dict:
        """The truth's dispersed values of this run: spacecraft -> entry -> draw, as its plant
        and sensors drew them (gw_dynamics.framework.dispersions)."""
        out = {}
        for sc in sorted(self.mods):
            d = dict(self.mods[sc]['plant'].dispersed)
            for k, v in self.mods[sc]['sensors'].dispersed.items():
                d.setdefault(k, v)
            out[SPACECRAFT[sc]] = d
        return out

    def _start(self) -> None:
        clock = self.run.clock
        self.k = 0
        self.truth = {}
        self.beams: dict[int, dict[int, object]] = {sc: {} for sc in self.mods}
        self.cmd_prev = {sc: None for sc in self.mods}
        self.topic = {}
        for sc in sorted(self.mods):
            ns = f'/sc_{SPACECRAFT[sc]}'
            for role, mod in self.mods[sc].items():
                for port in mod.OUTPUTS:
                    self.topic[(sc, port.name)] = (f'{ns}/{port.topic}', port.type, port.frame_id)
            self.truth[sc] = self.mods[sc]['plant'].begin()['truth']
        self.link_topics = {p.name: (p.topic, p.type, p.frame_id) for p in self.link.OUTPUTS}
        self._clock = clock

    def run_loop(self, n_steps: int | None = None,
                 record: Callable[[str, int, object, str], None] | None = None) -> KernelResult:
        """Run ``n_steps`` more steps (default: to the end of the run).
        ``record(topic, t_ns, arr, type)`` sees every record the nodes would publish."""
        if not hasattr(self, 'k'):
            self._start()
        clock = self._clock
        end = clock.n_steps if n_steps is None else min(clock.n_steps, self.k + n_steps)
        t0, c0 = time.perf_counter(), time.process_time()
        scs = sorted(self.mods)
        truth, beams, cmd_prev, topic = self.truth, self.beams, self.cmd_prev, self.topic
        truth_port = {sc: f'truth_{SPACECRAFT[sc]}' for sc in scs}

        def rec(key, arr, t_ns):
            if record is not None:
                record(key[0], t_ns, arr, key[1])

        for k in range(self.k, end):
            t_ns = clock.t_ns(k)
            for sc in scs:
                rec(topic[(sc, 'truth')], truth[sc], t_ns)
            outs = self.link.step(k, {truth_port[sc]: truth[sc][0] for sc in scs})
            for name, arrs in outs.items():
                for arr in arrs:
                    t_out = self.link.stamp_ns(name, arr)
                    if name != 'clock':
                        beams[sc_index(name[-1])][int(arr[0]['step'])] = arr
                    rec(self.link_topics[name], arr, t_out)
            for sc in scs:
                m = self.mods[sc]
                frame = m['sensors'].step(k, {'truth': truth[sc][0],
                                             'beams': beams[sc].pop(k)[0]})['frame']
                rec(topic[(sc, 'frame')], frame, t_ns)
                prev = cmd_prev[sc][0] if cmd_prev[sc] is not None else None
                nout = m['navigation'].step(k, {'sensors': frame[0], 'cmd': prev})
                nav = nout['nav']
                rec(topic[(sc, 'nav')], nav, t_ns)
                for ev in nout.get('acq', []):
                    rec(topic[(sc, 'acq')], ev, t_ns)
                cmd = m['dfacs'].step(k, {'nav': nav[0]})['cmd']
                rec(topic[(sc, 'cmd')], cmd, t_ns)
                cmd_prev[sc] = cmd
                out = m['plant'].step(k, {'cmd': cmd[0]})
                if 'truth' in out:
                    truth[sc] = out['truth']
        n = end - self.k
        self.k = end
        counters = {}
        for sc in scs:
            for role, mod in self.mods[sc].items():
                for c, v in mod.counters.items():
                    counters[f'/sc_{SPACECRAFT[sc]}/{role}.{c}'] = v
        return KernelResult(n, time.perf_counter() - t0, time.process_time() - c0, counters)


def encode(arr, typename: str, t_ns: int, frame_id: str = '') -> bytes:
    """CDR bytes of a kernel record, as the node would publish it."""
    return codec_for(typename).encode(t_ns, arr, frame_id)
