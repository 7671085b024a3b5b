"""Navigation-and-guidance node of one spacecraft.

Step k needs ``sensors/frame`` of step k and the actuator command of step k-1 (the
estimator propagates with the commanded inputs); it publishes ``navigation/solution`` of
step k. A measured quaternion that is not finite or not unit, or a star tracker flagged
invalid, is rejected with a logged reason: the estimator then propagates on the other
sensors and never outputs a non-finite or non-unit estimate.
"""
from __future__ import annotations

import numpy as np

from gw_dynamics import quaternion as Q
from gw_dynamics.nodes.common import check_quat, ephemeris_for, set_quat, spacecraft_of
from gw_dynamics.nodes.lockstep import NodeFault, StepNode, main_for
from gw_dynamics.params import ConfigError

from .estimators import AlphaBetaEstimator, AlphaBetaParams, AlphaBetaVector
from .guidance import Guidance


class NavigationNode(StepNode):
    ROLE = 'navigation'

    def __init__(self, *, cli_args=None):
        super().__init__('navigation', cli_args=cli_args)
        try:
            self.sc = spacecraft_of(self)
            self.eph = ephemeris_for(self.params, self.ctx.clock)
            abp = AlphaBetaParams.from_params(self.params)
            self.est = AlphaBetaEstimator(abp, self.ctx.clock.dt_s)
            self.tm_est = AlphaBetaVector(abp, self.ctx.clock.dt_s, 12)
        except (ConfigError, ValueError) as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        self.guid = Guidance(self.sc, self.eph)
        self.add_input('sensors/frame', 'gw_msgs/SensorFrame', name='sensors')
        self.add_input('dfacs/cmd', 'gw_msgs/ActuatorCommand', name='cmd', offset=-1)
        self.out = self.add_output('navigation/solution', 'gw_msgs/NavSolution', frame_id='J2000')
        self.rejected = 0

    def step(self, k, msgs) -> None:
        frame = msgs['sensors']
        st = frame['star_tracker']
        q_meas = None
        if st['valid']:
            try:
                q_meas = check_quat(st['q_bi_meas'], 'star tracker quaternion')
                q_meas = Q.normalize(q_meas)
            except Q.QuaternionError as exc:
                self.rejected += 1
                self.get_logger().error(f'step {k}: rejected star tracker sample: {exc}')
        mosa = frame['mosa_angle']
        a_meas = float(mosa['alpha_mosa2_rad']) if mosa['valid'] and np.isfinite(
            mosa['alpha_mosa2_rad']) else None
        state = self.est.update(q_meas, a_meas)
        grs = frame['grs']
        tm_x, tm_v = self.tm_est.update(np.concatenate(
            [grs['tm'][0]['r_h_m'], grs['tm'][0]['phi_h_rad'], grs['tm'][1]['r_h_m'],
             grs['tm'][1]['phi_h_rad']]))
        t_s = k * self.ctx.clock.dt_s
        q_ref, a_ref = self.guid.reference(t_s)
        q_ref1, _ = self.guid.reference(t_s + 1.0)
        w_ref = Q.to_rotvec(Q.mul(Q.conj(q_ref), q_ref1))
        arr = self.out.new()
        m = arr[0]
        m['step'] = k
        m['estimator'] = 4
        set_quat(m['q_bi_ref'], q_ref)
        m['omega_b_radps_ref'] = w_ref
        for i in range(2):
            t = m['tm_est'][i]
            t['r_h_m'], t['phi_h_rad'] = tm_x[6 * i:6 * i + 3], tm_x[6 * i + 3:6 * i + 6]
            t['v_h_mps'], t['omega_h_radps'] = tm_v[6 * i:6 * i + 3], tm_v[6 * i + 3:6 * i + 6]
        m['alpha_mosa2_ref_rad'] = a_ref
        if state is not None:
            q, w, a, wa = state
            set_quat(m['q_bi_est'], q)
            m['omega_b_radps_est'] = w
            m['alpha_mosa2_rad_est'] = a
            m['omega_mosa2_radps_est'] = wa
            m['valid'] = True
            err, a_err = self.guid.pointing_error(q_ref, a_ref, q, a)
            m['att_err_rad'] = err
            m['alpha_mosa2_err_rad'] = a_err
        m['laser_cmd'] = [True, True]
        self.out.publish(self.ctx.clock.t_ns(k), arr)


main = main_for(NavigationNode)
