"""DFACS node of one spacecraft: step k needs ``navigation/solution`` of step k and
publishes ``dfacs/cmd`` of step k (applied by the plant over [t_k, t_k+1))."""
from __future__ import annotations

import numpy as np

from gw_dynamics.nodes.lockstep import NodeFault, StepNode, main_for
from gw_dynamics.params import ConfigError

from .controllers import PdController, PdParams


class DfacsNode(StepNode):
    ROLE = 'dfacs'

    def __init__(self, *, cli_args=None):
        super().__init__('dfacs', cli_args=cli_args)
        try:
            self.ctrl = PdController(PdParams.from_params(self.params))
        except (ConfigError, ValueError) as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        self.add_input('navigation/solution', 'gw_msgs/NavSolution', name='nav')
        self.out = self.add_output('dfacs/cmd', 'gw_msgs/ActuatorCommand')

    def step(self, k, msgs) -> None:
        nav = msgs['nav']
        arr = self.out.new()
        m = arr[0]
        m['step'] = k
        if nav['valid']:
            m['t_thr_b_nm'] = self.ctrl.torque(nav['att_err_rad'], nav['omega_b_radps_est'])
            m['t_mosa2_nm'] = self.ctrl.mosa_torque(float(nav['alpha_mosa2_err_rad']),
                                                    float(nav['omega_mosa2_radps_est']))
        m['paam_rad'] = nav['paam_cmd_rad']
        m['laser_on'] = nav['laser_cmd']
        self.out.publish(self.ctx.clock.t_ns(k), arr)


main = main_for(DfacsNode)
