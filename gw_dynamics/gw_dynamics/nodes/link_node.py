"""Link-delay node: carries every bench's emitted beam to the remote spacecraft with the
light time of the orbits (~10 s, time varying).

Inputs: ``/sc_x/plant/truth`` of every spacecraft of the run (its ``bench_out``). Outputs:
``/sc_x/link/beams_in`` (what arrives at both benches of spacecraft x, step by step) and
``/clock``. The arriving beam of receiver step k needs the emitter's steps around
t_k - dt (dt >= 9.9 s >> one step): the node publishes it as soon as those have arrived,
~100 steps ahead of the receiver, so the spacecraft only ever wait for each other when one
is ~10 s of simulated time behind another (the light-time lookahead).
"""
from __future__ import annotations

import math

import numpy as np

from .. import geometry as G
from ..link import LinkDelay, LinkParams, interpolate_direction
from ..params import ConfigError, get_str_list
from ..seeds import SPACECRAFT, sc_index
from .common import ephemeris_for
from .lockstep import NodeFault, StepNode, main_for


class LinkDelayNode(StepNode):
    ROLE = 'link_delay'

    def __init__(self, *, cli_args=None):
        super().__init__('link_delay', cli_args=cli_args)
        try:
            self.scs = [sc_index(s) for s in get_str_list(self.params, 'scenario.spacecraft',
                                                           list(SPACECRAFT))]
            self.lp = LinkParams.from_params(self.params)
            self.eph = ephemeris_for(self.params, self.ctx.clock)
        except (ConfigError, ValueError) as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        from ..orbits import light_time_receive
        self.link = LinkDelay(self.lp, self.eph, light_time_receive)
        self.emitted: dict[int, dict[int, tuple]] = {s: {} for s in self.scs}
        self.emitted_upto = {s: -1 for s in self.scs}
        self.next_out = {s: 0 for s in self.scs}
        self.clock_next = 0
        self._need_cache: dict[tuple[int, int], list] = {}
        self.out = {}
        self.inp = {}
        for s in self.scs:
            name = SPACECRAFT[s]
            self.inp[s] = self.add_input(f'/sc_{name}/plant/truth', 'gw_msgs/SpacecraftTruth',
                                         callback=self._make_cb(s), name=f'beams_{name}')
            self.out[s] = self.add_output(f'/sc_{name}/link/beams_in', 'gw_msgs/ArrivingBeams',
                                          frame_id='J2000')
        self.o_clock = self.add_output('/clock', 'rosgraph_msgs/Clock', required=False)
        self.dt = self.ctx.clock.dt_s

    def _make_cb(self, s):
        def cb(k, rec):
            if k <= self.emitted_upto[s]:
                self.get_logger().error(f'rejected repeated emission of spacecraft '
                                        f'{SPACECRAFT[s]} at step {k}')
                return
            if k != self.emitted_upto[s] + 1:
                self.get_logger().error(f'emission of spacecraft {SPACECRAFT[s]} at step {k} '
                                        f'out of order (expected {self.emitted_upto[s] + 1}); ignored')
                return
            out = rec['bench_out']
            self.emitted[s][k] = tuple(
                (bool(out[b]['laser_on']), np.array(out[b]['k_i'], dtype=float),
                 float(out[b]['power_w'])) for b in range(2))
            self.emitted_upto[s] = k
            self._pump()
        return cb

    # ------------------------------------------------------------------ production
    def _needed(self, r: int, k: int):
        """Per bench of receiver r at step k: (emitter, emitter bench, t_e, s0, f) or None
        (computed once per receiver step)."""
        key = (r, k)
        need = self._need_cache.get(key)
        if need is None:
            need = self._need_cache[key] = self._compute_needed(r, k)
        return need

    def _compute_needed(self, r: int, k: int):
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
            if n is None:
                continue
            e, _, _, s0, f = n
            if self.emitted_upto[e] < s0 + (1 if f > 0 else 0):
                return False
        return True

    def _pump(self) -> None:
        if self.done or self.fault:
            return
        n_steps = self.ctx.clock.n_steps
        progressed = False
        for r in self.scs:
            while self.next_out[r] < n_steps:
                k = self.next_out[r]
                need = self._needed(r, k)
                if not self._available(need):
                    break
                self._publish(r, k, need)
                self._need_cache.pop((r, k), None)
                self.next_out[r] = k + 1
                progressed = True
        while self.clock_next < n_steps and all(self.emitted_upto[s] >= self.clock_next for s in self.scs):
            arr = self.o_clock.new()
            t = self.ctx.clock.t_ns(self.clock_next)
            arr[0]['clock']['sec'], arr[0]['clock']['nanosec'] = divmod(t, 1_000_000_000)
            self.o_clock.publish(t, arr)
            self.clock_next += 1
            progressed = True
        if progressed:
            self._prune()
            self._progress()

    def _publish(self, r: int, k: int, need) -> None:
        t_r = k * self.dt
        arr = self.out[r].new()
        m = arr[0]
        m['step'] = k
        for i, n in enumerate(need):
            a = m['bench'][i]
            if n is None:
                continue
            e, eb, t_e, s0, f = n
            st0 = self.emitted[e][s0][eb - 1]
            if f > 0:
                st1 = self.emitted[e][s0 + 1][eb - 1]
                k_i = interpolate_direction(st0[1], st1[1], f)
            else:
                k_i = st0[1]
            res = self.link.arriving(e, r, t_r, t_e, st0[0], k_i, st0[2])
            a['present'] = res['present']
            a['from_sc'] = e
            a['from_bench'] = eb
            t_e_ns = int(round(t_e * 1e9))
            if t_e_ns >= 0:
                a['t_emit']['sec'], a['t_emit']['nanosec'] = divmod(t_e_ns, 1_000_000_000)
            a['light_time_s'] = res['light_time_s']
            a['k_from_i'] = res['k_from_i']
            a['offset_rad'] = res['offset_rad']
            a['intensity_w_m2'] = res['intensity_w_m2']
        self.out[r].publish(self.ctx.clock.t_ns(k), arr)

    def _prune(self) -> None:
        for e in self.scs:
            keep_from = min(self.next_out[r] for r in self.scs) - int(12.0 / self.dt) - 2
            for s in [s for s in self.emitted[e] if s < keep_from]:
                del self.emitted[e][s]

    # ------------------------------------------------------------------ framework hooks
    def finished(self) -> bool:
        n = self.ctx.clock.n_steps
        return all(v >= n for v in self.next_out.values()) and self.clock_next >= n

    def watermark_ns(self) -> int:
        k = min(min(self.next_out.values()), self.clock_next)
        return self.ctx.clock.t_ns(k)

    def waiting_for(self):
        out = []
        for r in self.scs:
            k = self.next_out[r]
            if k >= self.ctx.clock.n_steps:
                continue
            for n in self._needed(r, k):
                if n is None:
                    continue
                e, _, _, s0, f = n
                need = s0 + (1 if f > 0 else 0)
                if self.emitted_upto[e] < need:
                    out.append((self.inp[e].topic, need))
        return out


main = main_for(LinkDelayNode)
