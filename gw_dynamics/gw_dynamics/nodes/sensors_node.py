"""Sensors node: star tracker, GRS, MOSA angle, CCD and QPD of one spacecraft.

Step k needs ``plant/truth`` and ``link/beams_in`` of step k and publishes
``sensors/frame`` of step k: star tracker, GRS, MOSA angle, CCD and QPD outputs. The models (gw_dynamics.sensors) do not know whether the truth comes from
the live plant or from a bag (replay).
"""
from __future__ import annotations

import numpy as np

from .. import quaternion as Q
from ..params import ConfigError, get_float
from ..sensors import (AoaParams, AoaSensor, GrsParams, GrsReadout, MosaAngleSensor,
                       StarTracker, StarTrackerParams)
from .common import quat, set_quat, spacecraft_of
from .lockstep import NodeFault, StepNode, main_for


class SensorsNode(StepNode):
    ROLE = 'sensors'

    def __init__(self, *, cli_args=None):
        super().__init__('sensors', cli_args=cli_args)
        fs = 1.0 / self.ctx.clock.dt_s
        try:
            self.sc = spacecraft_of(self)
            self.st = StarTracker(StarTrackerParams.from_params(self.params))
            self.grs = GrsReadout(GrsParams.from_params(self.params), fs)
            self.mosa = MosaAngleSensor(get_float(self.params, 'sensors.mosa_angle.asd_rad'), fs)
            self.ccd = AoaSensor(AoaParams.from_params(self.params, 'ccd'), 'ccd')
            self.qpd = AoaSensor(AoaParams.from_params(self.params, 'qpd'), 'qpd')
        except (ConfigError, ValueError) as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        for s in (self.st, self.grs, self.mosa, self.ccd, self.qpd):
            s.reset(self.ctx.seed, self.sc)
        self.add_input('plant/truth', 'gw_msgs/SpacecraftTruth', name='truth')
        self.add_input('link/beams_in', 'gw_msgs/ArrivingBeams', name='beams')
        self.out = self.add_output('sensors/frame', 'gw_msgs/SensorFrame', frame_id='J2000')

    def step(self, k, msgs) -> None:
        t = msgs['truth']
        bm = msgs['beams']
        t_ns = self.ctx.clock.t_ns(k)
        sec, nsec = divmod(t_ns, 1_000_000_000)
        arr = self.out.new()
        m = arr[0]
        m['step'] = k
        for part in ('star_tracker', 'grs', 'mosa_angle', 'ccd', 'qpd'):
            m[part]['header']['stamp'] = (sec, nsec)
            m[part]['step'] = k
        q = quat(t['q_bi'])
        r_i = np.asarray(t['r_i_m'], dtype=float)
        q_m, valid, status = self.st.measure(q, -r_i / Q.norm3(r_i))
        st = m['star_tracker']
        set_quat(st['q_bi_meas'], q_m)
        st['valid'] = valid
        st['status'] = status
        st['sigma_rad'] = self.st.p.sigma_rad

        tm = t['tm']
        pose = np.array([np.concatenate([tm[i]['r_h_m'], tm[i]['phi_h_rad']]) for i in range(2)])
        meas = self.grs.measure(pose)
        g = m['grs']
        for i in range(2):
            g['tm'][i]['r_h_m'] = meas[i, :3]
            g['tm'][i]['phi_h_rad'] = meas[i, 3:]
        g['valid'] = True

        alpha = float(t['alpha_mosa2_rad'])
        m['mosa_angle']['alpha_mosa2_rad'] = self.mosa.measure(alpha)
        m['mosa_angle']['valid'] = True

        b = bm['bench']
        beams = [(bool(b[i]['present']), np.asarray(b[i]['k_from_i'], dtype=float),
                  float(b[i]['intensity_w_m2'])) for i in range(2)]
        for sensor, part, code in ((self.ccd, 'ccd', 0), (self.qpd, 'qpd', 1)):
            det, lam, eta, pw = sensor.measure(q, alpha, beams)
            a = m[part]
            a['sensor'] = code
            a['detected'] = det
            a['lambda_rad'] = lam
            a['eta_rad'] = eta
            a['power_w'] = pw
        self.out.publish(t_ns, arr)


main = main_for(SensorsNode)
