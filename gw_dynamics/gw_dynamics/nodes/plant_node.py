"""Plant node: the spacecraft's truth dynamics and the time master of its spacecraft.

Step k: publishes ``plant/truth`` stamped t_k (with the beams both benches emit; step 0 when
the start gate opens), waits for ``dfacs/cmd`` of step k, applies it over [t_k, t_k+1) and publishes
step k+1. A command with a non-finite or out-of-range value is rejected with a logged
reason and the last valid command is held instead (zero before the first valid one); the
state is never touched by it.
"""
from __future__ import annotations

import time

import numpy as np

from .. import geometry as G
from ..params import ConfigError
from ..plant import Command, Plant, PlantParams
from .common import ephemeris_for, set_quat, spacecraft_of
from .lockstep import NodeFault, StepNode, main_for


class PlantNode(StepNode):
    ROLE = 'plant'
    TIME_MASTER = True

    def __init__(self, *, cli_args=None):
        super().__init__('plant', cli_args=cli_args)
        try:
            self.sc = spacecraft_of(self)
            self.pp = PlantParams.from_params(self.params)
            self.eph = ephemeris_for(self.params, self.ctx.clock)
        except (ConfigError, ValueError) as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        self.out_truth = self.add_output('plant/truth', 'gw_msgs/SpacecraftTruth', frame_id='J2000')
        self.add_input('dfacs/cmd', 'gw_msgs/ActuatorCommand', name='cmd')
        self.plant = Plant(self.pp, self.sc, self.eph, self.ctx.seed)
        self.last_cmd = Command()
        self.rejected_cmds = 0
        self._t_wall0 = None

    # ------------------------------------------------------------------ lockstep
    def begin(self) -> None:
        r = [self.eph.pos(i, 0.0) for i in range(3)]
        v1 = r[G.remote_of(self.sc, 1)] - r[self.sc]
        v2 = r[G.remote_of(self.sc, 2)] - r[self.sc]
        q_ref, _ = G.desired_attitude(v1, v2)
        self.plant.reset(0.0, q_ref)
        self._t_wall0 = time.monotonic()
        self._publish(0)

    def step(self, k, msgs) -> None:
        cmd = self._command(k, msgs['cmd'])
        self.plant.step(cmd, self.ctx.clock.dt_s)
        if k + 1 < self.ctx.clock.n_steps:
            self._pace(k + 1)
            self._publish(k + 1)

    def _pace(self, k: int) -> None:
        if self.ctx.realtime and self._t_wall0 is not None:
            wait = self._t_wall0 + k * self.ctx.clock.dt_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)

    def _command(self, k, rec) -> Command:
        try:
            vals = {n: np.asarray(rec[n], dtype=float) for n in
                    ('t_thr_b_nm', 'f_thr_b_n', 't_mosa2_nm', 'paam_rad')}
            for n, v in vals.items():
                if not np.all(np.isfinite(v)):
                    raise ValueError(f'{n} is not finite: {v.tolist()}')
            cmd = Command(t_thr_b_nm=vals['t_thr_b_nm'].copy(), f_thr_b_n=vals['f_thr_b_n'].copy(),
                          t_mosa2_nm=float(vals['t_mosa2_nm']), paam_rad=vals['paam_rad'].copy(),
                          laser_on=(bool(rec['laser_on'][0]), bool(rec['laser_on'][1])))
        except ValueError as exc:
            self.rejected_cmds += 1
            self.get_logger().error(f'step {k}: rejected actuator command ({exc}); holding the '
                                    'last valid command')
            return self.last_cmd
        self.last_cmd = cmd
        return cmd

    def _publish(self, k: int) -> None:
        t_ns = self.ctx.clock.t_ns(k)
        p = self.plant
        r_i, v_i = p.position()
        arr = self.out_truth.new()
        m = arr[0]
        m['step'] = k
        m['r_i_m'] = r_i
        m['v_i_mps'] = v_i
        set_quat(m['q_bi'], p.q_bi)
        m['omega_b_radps'] = p.omega_b
        m['alpha_mosa2_rad'] = p.alpha
        m['omega_mosa2_radps'] = p.omega_alpha
        m['t_thr_b_nm'] = p.last_t_thr
        m['f_thr_b_n'] = p.last_f_thr
        m['paam_rad'] = p.paam
        m['laser_on'] = p.laser_on
        for b, (on, k_i, power) in enumerate(p.emissions()):
            e = m['bench_out'][b]
            e['sc'] = self.sc
            e['bench'] = b + 1
            e['laser_on'] = on
            e['r_i_m'] = r_i
            e['v_i_mps'] = v_i
            e['k_i'] = k_i
            e['power_w'] = power
        self.out_truth.publish(t_ns, arr)


main = main_for(PlantNode)
