"""DFACS node of one spacecraft: step k needs ``navigation/solution`` of step k and
publishes ``dfacs/cmd`` of step k (applied by the plant over [t_k, t_k+1)).

Loops (gw_dfacs.controllers): SC attitude and MOSA2 pointing, drag-free on TM1 (thrusters),
suspension of TM2 and of both TMs' attitude (GRS); the thruster wrench goes through the
allocation (gw_dfacs.allocation) to 12 thrust commands within range and resolution. The PAAM
angles and laser switches requested by navigation and guidance are forwarded.
"""
from __future__ import annotations

import numpy as np

from gw_dynamics import geometry as G
from gw_dynamics.nodes.lockstep import NodeFault, StepNode, main_for
from gw_dynamics.params import ConfigError

from .allocation import ThrusterAllocator
from .controllers import Dfacs, LoopConfig


class DfacsNode(StepNode):
    ROLE = 'dfacs'

    def __init__(self, *, cli_args=None):
        super().__init__('dfacs', cli_args=cli_args)
        try:
            self.loops = Dfacs(LoopConfig.from_params(self.params), self.params,
                               self.ctx.clock.dt_s)
            self.alloc = ThrusterAllocator.from_params(self.params)
        except (ConfigError, ValueError) as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        self.r_t1 = G.r_b_t(1)
        self.add_input('navigation/solution', 'gw_msgs/NavSolution', name='nav')
        self.out = self.add_output('dfacs/cmd', 'gw_msgs/ActuatorCommand')
        self.saturated = 0

    def step(self, k, msgs) -> None:
        nav = msgs['nav']
        arr = self.out.new()
        m = arr[0]
        m['step'] = k
        L = self.loops
        force_b = np.zeros(3)
        torque_b = np.zeros(3)
        if nav['valid']:
            rate_err = np.asarray(nav['omega_b_radps_est']) - np.asarray(nav['omega_b_radps_ref'])
            torque_b = L.att(nav['att_err_rad'], rate_err)
            m['t_mosa2_nm'] = float(L.mosa([nav['alpha_mosa2_err_rad']],
                                           [nav['omega_mosa2_radps_est']])[0])
            tm1, tm2 = nav['tm_est'][0], nav['tm_est'][1]
            # drag-free: the SC follows TM1 (a TM displaced +x in its housing asks for +x force)
            force_b = -(self.r_t1 @ L.dragfree(tm1['r_h_m'], tm1['v_h_mps']))
            m['f_tm2_n'] = L.susp(tm2['r_h_m'], tm2['v_h_mps'])
            t = L.tm_att(np.concatenate([tm1['phi_h_rad'], tm2['phi_h_rad']]),
                         np.concatenate([tm1['omega_h_radps'], tm2['omega_h_radps']]))
            m['t_tm1_nm'] = t[:3]
            m['t_tm2_nm'] = t[3:]
        a = self.alloc.allocate(force_b, torque_b)
        if a.scale < 1.0:
            self.saturated += 1
        m['thrust_n'] = a.thrust_n
        m['f_thr_b_n'] = a.wrench[:3]
        m['t_thr_b_nm'] = a.wrench[3:]
        m['paam_rad'] = nav['paam_cmd_rad']
        m['laser_on'] = nav['laser_cmd']
        self.out.publish(self.ctx.clock.t_ns(k), arr)


main = main_for(DfacsNode)
