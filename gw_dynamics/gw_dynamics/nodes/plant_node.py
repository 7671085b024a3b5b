"""Plant node: the spacecraft's truth dynamics (gw_dynamics.plant) and the time master of
its spacecraft.

Step k: publishes ``plant/truth`` stamped t_k (with the beams both benches emit; step 0 when
the start gate opens), waits for ``dfacs/cmd`` of step k, applies it over [t_k, t_k+1) and publishes
step k+1. A command with a non-finite or out-of-range value (thrusters outside 1-100 uN, GRS,
MOSA2 or PAAM beyond their authority) is rejected whole with a logged reason and the last
valid command is held instead (before the first valid one: thrusters on their balanced bias,
everything else idle); the state is never touched by it.
"""
from __future__ import annotations

import time

import numpy as np

from .. import geometry as G
from ..params import ConfigError
from .. import quaternion as Q
from ..plant import Command, CommandError, Plant, PlantParams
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
        self.plant = Plant(self.pp, self.sc, self.eph, self.ctx.seed, self.ctx.clock.dt_s)
        # before the first valid command: GRS and MOSA idle, thrusters on their balanced bias
        bias = 0.5 * (self.pp.thr_min_n + self.pp.thr_max_n)
        self.last_cmd = Command(thrust_n=np.full(len(self.pp.thr_dir_b), bias))
        self.rejected_cmds = 0
        self._t_wall0 = None

    # ------------------------------------------------------------------ lockstep
    def _nominal(self, t_s):
        r = [self.eph.pos(i, t_s) for i in range(3)]
        return G.desired_attitude(r[G.remote_of(self.sc, 1)] - r[self.sc],
                                  r[G.remote_of(self.sc, 2)] - r[self.sc])

    def begin(self) -> None:
        # start on the nominal pointing attitude (plus the configured error), turning with it
        q0, a0 = self._nominal(0.0)
        q1, _ = self._nominal(1.0)
        w_nominal = Q.to_rotvec(Q.mul(Q.conj(q0), q1))
        self.plant.reset(0.0, q0)
        self.plant.x2[15:18] += w_nominal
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
            cmd = Command(
                f_tm_n=np.array([rec['f_tm1_n'], rec['f_tm2_n']], dtype=float),
                t_tm_nm=np.array([rec['t_tm1_nm'], rec['t_tm2_nm']], dtype=float),
                thrust_n=np.array(rec['thrust_n'], dtype=float),
                f_thr_b_n=np.array(rec['f_thr_b_n'], dtype=float),
                t_thr_b_nm=np.array(rec['t_thr_b_nm'], dtype=float),
                t_mosa2_nm=float(rec['t_mosa2_nm']),
                paam_rad=np.array(rec['paam_rad'], dtype=float),
                laser_on=(bool(rec['laser_on'][0]), bool(rec['laser_on'][1])))
            self.plant.check_command(cmd)
        except CommandError as exc:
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
        for i in range(2):
            r, phi, v, w = p.tm_state(i)
            tm = m['tm'][i]
            tm['r_h_m'], tm['phi_h_rad'], tm['v_h_mps'], tm['omega_h_radps'] = r, phi, v, w
        for name, value in p.last.items():
            m[name] = value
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
