"""Link-delay module: carries every bench's emitted beam to the remote spacecraft with the
light time of the orbits (~10 s, time varying): the unit behind the link-delay node.

It takes the truth of every spacecraft of the run (its ``bench_out``) as it is produced and
returns, as soon as they can be computed, the arriving beams of every receiver step and the
``/clock`` steps. The beam that arrives at receiver step k was emitted around t_k - dt
(dt >= 9.9 s >> one step), so it is available ~100 steps ahead of the receiver: spacecraft
only wait for each other when one is ~10 s of simulated time behind another (the light-time
lookahead). The physics is in :mod:`gw_dynamics.models.link.core`.
"""
from __future__ import annotations

import math

import numpy as np

from gw_dynamics.framework.constants import SPACECRAFT, sc_index
from gw_dynamics.framework.module import Module, Port
from gw_dynamics.framework.params import get_str_list
from gw_dynamics.framework.simtime import s_to_ns
from gw_dynamics.models import geometry as G
from gw_dynamics.models.link.core import LinkDelay, LinkParams, interpolate_direction
from gw_dynamics.models.orbits.core import ephemeris_for


# gw_msgs/ArrivingBeam's fields, in definition order (_arriving writes them as one tuple)
BEAM_FIELDS = ('present', 'from_sc', 'from_bench', 't_emit', 'light_time_s', 'k_from_i',
               'offset_rad', 'intensity_w_m2')


class LinkModule(Module):
    """A streaming module (:class:`gw_dynamics.framework.module.Module`): ``step(k, {'truth_a':
    rec, ...})`` takes the emissions of step k of the spacecraft given and returns every
    arriving beam and clock step that can now be computed (port -> list of records)."""
    ROLE = 'link_delay'
    LOCKSTEP = False
    INPUTS = tuple(Port(f'truth_{s}', f'/sc_{s}/plant/truth', 'gw_msgs/SpacecraftTruth')
                   for s in SPACECRAFT)
    OUTPUTS = tuple(Port(f'beams_{s}', f'/sc_{s}/link/beams_in', 'gw_msgs/ArrivingBeams',
                         frame_id='J2000') for s in SPACECRAFT) + \
        (Port('clock', '/clock', 'rosgraph_msgs/Clock', required=False),)
    EPHEMERIS = 'orbit'

    def __init__(self, params, sc, run, ephemeris=None):
        super().__init__(params, None, run)
        self.scs = [sc_index(s) for s in get_str_list(params, 'scenario.spacecraft', list(SPACECRAFT))]
        self.lp = LinkParams.from_params(params)
        self.eph = ephemeris if ephemeris is not None else ephemeris_for(params, run.clock)
        self.reset(run)
        # a bench no beam reaches (its remote is not in the run): the definition's defaults
        self._no_beam = self.new(f'beams_{SPACECRAFT[self.scs[0]]}')[0]['bench'][0].item()
        names = self.new(f'beams_{SPACECRAFT[self.scs[0]]}').dtype['bench'].base.names
        if names != BEAM_FIELDS:
            raise TypeError(f'gw_msgs/ArrivingBeam changed: update BEAM_FIELDS of '
                            f'gw_dynamics.models.link.module '
                            f'(now {names})')

    def reset(self, run) -> None:
        super().reset(run)
        from gw_dynamics.framework import faults
        from gw_dynamics.models.orbits.core import light_time_receive
        # the schedule's laser link faults, by (emitter index, bench)
        self._cut = [((SPACECRAFT.index(f.spacecraft), f.channel), f)
                     for f in faults.schedule(self.params) if f.unit == 'laser_link']
        self.link = LinkDelay(self.lp, self.eph, light_time_receive)
        self.emitted: dict[int, dict[int, tuple]] = {s: {} for s in self.scs}
        self.emitted_upto = {s: -1 for s in self.scs}
        self._pruned_to = {s: 0 for s in self.scs}     # emitted[s] holds no step below this
        self.next_out = {s: 0 for s in self.scs}
        self.clock_next = 0
        self._need_cache: dict[tuple[int, int], list] = {}

    def step(self, k: int, inputs: dict) -> dict:
        """Store the emissions of step k of the spacecraft in ``inputs`` (port 'truth_x' ->
        its SpacecraftTruth record), then produce what can be: port -> list of records."""
        accepted = False
        for name, rec in inputs.items():
            accepted |= self._add_emission(sc_index(name[-1]), k, rec)
        out: dict[str, list] = {}
        if accepted:
            for name, arr in self._produce():
                out.setdefault(name, []).append(arr)
        return out

    def inputs(self):
        """The truth of the run's spacecraft only."""
        return tuple(p for p in self.INPUTS if sc_index(p.name[-1]) in self.scs)

    def outputs(self):
        """The arriving beams of the run's spacecraft and the clock."""
        return tuple(p for p in self.OUTPUTS
                     if p.name == 'clock' or sc_index(p.name[-1]) in self.scs)

    def stamp_ns(self, port: str, arr) -> int:
        if port == 'clock':
            c = arr[0]['clock']
            return int(c['sec']) * 1_000_000_000 + int(c['nanosec'])
        return self.clock.t_ns(int(arr[0]['step']))

    # ------------------------------------------------------------------ input
    def _add_emission(self, s: int, k: int, rec) -> bool:
        """Store spacecraft s's emission of step k; False (and a note) if out of order."""
        if k <= self.emitted_upto[s]:
            self.note('rejected_emissions', f'rejected repeated emission of spacecraft '
                      f'{SPACECRAFT[s]} at step {k}')
            return False
        if k != self.emitted_upto[s] + 1:
            self.note('rejected_emissions', f'emission of spacecraft {SPACECRAFT[s]} at step {k} '
                      f'out of order (expected {self.emitted_upto[s] + 1}); ignored')
            return False
        out = rec['bench_out']
        self.emitted[s][k] = tuple(
            (bool(out[b]['laser_on']), np.array(out[b]['k_i'], dtype=float),
             float(out[b]['power_w'])) for b in range(2))
        self.emitted_upto[s] = k
        return True

    # ------------------------------------------------------------------ production
    def _needed(self, r: int, k: int):
        key = (r, k)
        need = self._need_cache.get(key)
        if need is None:
            need = self._need_cache[key] = self._compute_needed(r, k)
        return need

    def _compute_needed(self, r: int, k: int):
        """Per bench of receiver r at step k: (emitter, emitter bench, t_e, s0, f) or None."""
        t_r = k * self.dt
        out = []
        for b in (1, 2):
            e = G.remote_of(r, b)
            if e not in self.emitted:
                out.append(None)
                continue
            t_e = self.link.emission_time(e, r, t_r)
            if t_e <= 0.0:
                out.append((e, G.bench_towards(e, r), t_e, 0, 0.0))
            else:
                s0 = int(math.floor(t_e / self.dt))
                out.append((e, G.bench_towards(e, r), t_e, s0, t_e / self.dt - s0))
        return out

    def _available(self, need) -> bool:
        for n in need:
            if n is not None and self.emitted_upto[n[0]] < n[3] + (1 if n[4] > 0 else 0):
                return False
        return True

    def _produce(self) -> list[tuple[str, object]]:
        """Every (output port, record) that can be computed now, in a fixed order."""
        outs = []
        n_steps = self.clock.n_steps
        for r in self.scs:
            while self.next_out[r] < n_steps:
                k = self.next_out[r]
                need = self._needed(r, k)
                if not self._available(need):
                    break
                outs.append((f'beams_{SPACECRAFT[r]}', self._arriving(r, k, need)))
                self._need_cache.pop((r, k), None)
                self.next_out[r] = k + 1
        while self.clock_next < n_steps and all(self.emitted_upto[s] >= self.clock_next
                                                for s in self.scs):
            arr = self.new('clock')
            t = self.clock.t_ns(self.clock_next)
            arr[0]['clock']['sec'], arr[0]['clock']['nanosec'] = divmod(t, 1_000_000_000)
            outs.append(('clock', arr))
            self.clock_next += 1
        if outs:
            self._prune()
        return outs

    def _arriving(self, r: int, k: int, need):
        t_r = k * self.dt
        port = f'beams_{SPACECRAFT[r]}'
        if self.run.null_modules:          # benchmark mode: no beam physics
            arr = self.new(port)
            arr[0]['step'] = k
            return arr
        benches = []
        for n in need:
            if n is None:
                benches.append(self._no_beam)
                continue
            e, eb, t_e, s0, f = n
            st0 = self.emitted[e][s0][eb - 1]
            k_i = interpolate_direction(st0[1], self.emitted[e][s0 + 1][eb - 1][1], f) if f > 0 else st0[1]
            res = self.link.arriving(e, r, t_r, t_e, st0[0], k_i, st0[2])
            t_e_ns = s_to_ns(t_e)
            if self._cut and any(key == (e, eb) and f.active(t_e_ns) for key, f in self._cut):
                # the beam bench eb of spacecraft e emitted at t_e was cut (a schedule fault)
                res = dict(res, present=False, intensity_w_m2=0.0)
            # before the run's start the emission time is negative (the beam left the emitter
            # on its initial state): builtin_interfaces/Time holds it as sec < 0, 0 <= nanosec
            # (gw_msgs/ArrivingBeam's fields in definition order)
            benches.append((res['present'], e, eb, divmod(t_e_ns, 1_000_000_000),
                            res['light_time_s'], res['k_from_i'], res['offset_rad'],
                            res['intensity_w_m2']))
        return self.record(port, {'step': k, 'bench': benches})

    def _prune(self) -> None:
        """Forget emissions no later reception can need (they are stored in step order:
        delete from the oldest kept step up to the new bound)."""
        keep_from = min(self.next_out[r] for r in self.scs) - int(12.0 / self.dt) - 2
        for e in self.scs:
            em = self.emitted[e]
            for s in range(self._pruned_to[e], keep_from):
                em.pop(s, None)
            self._pruned_to[e] = max(self._pruned_to[e], keep_from)

    # ------------------------------------------------------------------ state
    def finished(self) -> bool:
        n = self.clock.n_steps
        return all(v >= n for v in self.next_out.values()) and self.clock_next >= n

    def watermark_step(self) -> int:
        return min(min(self.next_out.values()), self.clock_next)

    def waiting_for(self) -> list[tuple[str, int]]:
        """(input port, step) the next productions wait for."""
        out = []
        for r in self.scs:
            k = self.next_out[r]
            if k >= self.clock.n_steps:
                continue
            for n in self._needed(r, k):
                if n is not None and self.emitted_upto[n[0]] < n[3] + (1 if n[4] > 0 else 0):
                    out.append((f'truth_{SPACECRAFT[n[0]]}', n[3] + (1 if n[4] > 0 else 0)))
        return out
