"""Navigation-and-guidance module of one spacecraft.

Step k needs the sensor frame of step k and the actuator command of step k-1 (the estimator
propagates with the commanded inputs); it returns the navigation solution of step k. A
measured quaternion that is not finite or not unit, or a star tracker flagged invalid, is
rejected with a logged reason: the estimator then propagates on the other sensors and never
outputs a non-finite or non-unit estimate.
"""
from __future__ import annotations

import numpy as np

from gw_dynamics import quaternion as Q
from gw_dynamics.module import Module, Port, ephemeris_for, quat, set_quat

from .estimators import AlphaBetaEstimator, AlphaBetaParams, AlphaBetaVector
from .guidance import Guidance


class NavigationModule(Module):
    ROLE = 'navigation'
    INPUTS = (Port('sensors', 'sensors/frame', 'gw_msgs/SensorFrame'),
              Port('cmd', 'dfacs/cmd', 'gw_msgs/ActuatorCommand', offset=-1))
    OUTPUTS = (Port('nav', 'navigation/solution', 'gw_msgs/NavSolution', frame_id='J2000'),)

    def __init__(self, params, sc, run, ephemeris=None):
        super().__init__(params, sc, run)
        self.eph = ephemeris if ephemeris is not None else ephemeris_for(params, run.clock)
        abp = AlphaBetaParams.from_params(params)
        self.est = AlphaBetaEstimator(abp, self.dt)
        self.tm_est = AlphaBetaVector(abp, self.dt, 12)
        self.guid = Guidance(sc, self.eph)
        self._q_ref_prev = None

    def step(self, k: int, inputs: dict) -> dict:
        frame = inputs['sensors']
        st = frame['star_tracker']
        q_meas = None
        if st['valid']:
            try:
                q_meas = Q.normalize(Q.check_unit(quat(st['q_bi_meas']),
                                                  what='star tracker quaternion'))
            except Q.QuaternionError as exc:
                self.note('rejected_star_tracker', f'step {k}: rejected star tracker sample: {exc}')
        mosa = frame['mosa_angle']
        a_meas = float(mosa['alpha_mosa2_rad']) if mosa['valid'] and np.isfinite(
            mosa['alpha_mosa2_rad']) else None
        state = self.est.update(q_meas, a_meas)
        grs = frame['grs']
        tm_x, tm_v = self.tm_est.update(np.concatenate(
            [grs['tm'][0]['r_h_m'], grs['tm'][0]['phi_h_rad'], grs['tm'][1]['r_h_m'],
             grs['tm'][1]['phi_h_rad']]))
        t_s = k * self.dt
        q_ref, a_ref = self.guid.reference(t_s)
        # rate of the reference: its change over the last step (over the next one at k = 0)
        if self._q_ref_prev is None:
            w_ref = Q.to_rotvec(Q.mul(Q.conj(q_ref), self.guid.reference(t_s + self.dt)[0])) / self.dt
        else:
            w_ref = Q.to_rotvec(Q.mul(Q.conj(self._q_ref_prev), q_ref)) / self.dt
        self._q_ref_prev = q_ref
        arr = self.new('nav')
        m = arr[0]
        m['step'] = k
        m['estimator'] = 4
        set_quat(m['q_bi_ref'], q_ref)
        m['omega_b_radps_ref'] = w_ref
        m['alpha_mosa2_ref_rad'] = a_ref
        for i in range(2):
            t = m['tm_est'][i]
            t['r_h_m'], t['phi_h_rad'] = tm_x[6 * i:6 * i + 3], tm_x[6 * i + 3:6 * i + 6]
            t['v_h_mps'], t['omega_h_radps'] = tm_v[6 * i:6 * i + 3], tm_v[6 * i + 3:6 * i + 6]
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
        return {'nav': arr}
