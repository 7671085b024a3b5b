"""Sensors module: star tracker, GRS, MOSA angle, CCD and QPD of one spacecraft.

Step k needs the truth and the arriving beams of step k and returns the sensor frame of
step k. The models (gw_dynamics.sensors) do not know whether the truth comes from the live
plant or from a bag (replay).
"""
from __future__ import annotations

import numpy as np

from . import quaternion as Q
from .module import Module, Port, quat, set_quat, set_stamp
from .params import get_float
from .sensors import (AoaParams, AoaSensor, GrsParams, GrsReadout, MosaAngleSensor,
                      StarTracker, StarTrackerParams)

PARTS = ('star_tracker', 'grs', 'mosa_angle', 'ccd', 'qpd')


class SensorsModule(Module):
    ROLE = 'sensors'
    INPUTS = (Port('truth', 'plant/truth', 'gw_msgs/SpacecraftTruth'),
              Port('beams', 'link/beams_in', 'gw_msgs/ArrivingBeams'))
    OUTPUTS = (Port('frame', 'sensors/frame', 'gw_msgs/SensorFrame', frame_id='J2000'),)

    def __init__(self, params, sc, run):
        super().__init__(params, sc, run)
        fs = 1.0 / self.dt
        self.st = StarTracker(StarTrackerParams.from_params(params))
        self.grs = GrsReadout(GrsParams.from_params(params), fs)
        self.mosa = MosaAngleSensor(get_float(params, 'sensors.mosa_angle.asd_rad'), fs)
        self.ccd = AoaSensor(AoaParams.from_params(params, 'ccd'), 'ccd')
        self.qpd = AoaSensor(AoaParams.from_params(params, 'qpd'), 'qpd')
        for s in (self.st, self.grs, self.mosa, self.ccd, self.qpd):
            s.reset(run.seed, sc)
        # the Earth-Moon system as the star tracker's bright body (its direction from the SC
        # turns by ~1e-7 rad/s: evaluated once a minute of simulated time)
        self.epoch_jd = get_float(params, 'orbit.epoch_tdb_jd', positive=True)
        self._earth_cache = (None, None)

    def prepare(self) -> None:
        self._earth_m(0)           # imports the ephemeris models (erfa, scipy) once

    def _earth_m(self, k: int) -> np.ndarray:
        slot = int(k * self.dt // 60.0)
        if self._earth_cache[0] != slot:
            from .orbits import earth_state
            self._earth_cache = (slot, np.asarray(earth_state(self.epoch_jd, slot * 60.0)[0]))
        return self._earth_cache[1]

    def step(self, k: int, inputs: dict) -> dict:
        t = inputs['truth']
        bm = inputs['beams']
        t_ns = self.clock.t_ns(k)
        arr = self.new('frame')
        m = arr[0]
        m['step'] = k
        for part in PARTS:
            set_stamp(m[part]['header'], t_ns)
            m[part]['step'] = k
        q = quat(t['q_bi'])
        r_i = np.asarray(t['r_i_m'], dtype=float)
        to_earth = self._earth_m(k) - r_i
        q_m, valid, status = self.st.measure(q, -r_i / Q.norm3(r_i), [to_earth / Q.norm3(to_earth)])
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
        return {'frame': arr}
