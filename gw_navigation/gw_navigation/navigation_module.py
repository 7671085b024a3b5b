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
from gw_dynamics.module import Module, Port, ephemeris_for, set_quat

from .estimators import make_estimator
from .guidance import Guidance


class NavigationModule(Module):
    ROLE = 'navigation'
    INPUTS = (Port('sensors', 'sensors/frame', 'gw_msgs/SensorFrame'),
              Port('cmd', 'dfacs/cmd', 'gw_msgs/ActuatorCommand', offset=-1))
    OUTPUTS = (Port('nav', 'navigation/solution', 'gw_msgs/NavSolution', frame_id='J2000'),)

    def __init__(self, params, sc, run, ephemeris=None):
        super().__init__(params, sc, run)
        self.eph = ephemeris if ephemeris is not None else ephemeris_for(params, run.clock)
        self.est = make_estimator(params, self.dt)
        self.guid = Guidance(sc, self.eph)
        self._q_ref_prev = None

    def step(self, k: int, inputs: dict) -> dict:
        t_s = k * self.dt
        r_i = self.eph.pos(self.sc, t_s)
        q_ref, a_ref = self.guid.reference(t_s)
        e = self.est.step(k, inputs['sensors'], inputs['cmd'], r_i, self.log, q_ref)
        for name, n in self.est.rejected.items():
            self.counters[f'rejected_{name}'] = n
        # rate of the reference: its change over the last step (over the next one at k = 0)
        if self._q_ref_prev is None:
            w_ref = Q.to_rotvec(Q.mul(Q.conj(q_ref), self.guid.reference(t_s + self.dt)[0])) / self.dt
        else:
            w_ref = Q.to_rotvec(Q.mul(Q.conj(self._q_ref_prev), q_ref)) / self.dt
        self._q_ref_prev = q_ref
        arr = self.new('nav')
        m = arr[0]
        m['step'] = k
        m['estimator'] = self.est.code
        set_quat(m['q_bi_ref'], q_ref)
        m['omega_b_radps_ref'] = w_ref
        m['alpha_mosa2_ref_rad'] = a_ref
        if e is not None:
            set_quat(m['q_bi_est'], e.q)
            m['omega_b_radps_est'] = e.omega
            m['alpha_mosa2_rad_est'] = e.alpha
            m['omega_mosa2_radps_est'] = e.omega_alpha
            for i in range(2):
                t = m['tm_est'][i]
                t['r_h_m'], t['phi_h_rad'] = e.tm_x[6 * i:6 * i + 3], e.tm_x[6 * i + 3:6 * i + 6]
                t['v_h_mps'], t['omega_h_radps'] = e.tm_v[6 * i:6 * i + 3], e.tm_v[6 * i + 3:6 * i + 6]
            m['p_att_rad2'] = e.p_att.ravel()
            m['p_diag'] = e.p_diag
            m['valid'] = True
            err, a_err = self.guid.pointing_error(q_ref, a_ref, e.q, e.alpha)
            m['att_err_rad'] = err
            m['alpha_mosa2_err_rad'] = a_err
        m['laser_cmd'] = [True, True]
        return {'nav': arr}
