"""Sensors module: star tracker, GRS, MOSA angle, CCD and QPD of one spacecraft.

Step k needs the truth and the arriving beams of step k and returns the sensor frame of
step k. The models (gw_dynamics.models.sensors.core) do not know whether the truth comes from the live
plant or from a bag (replay).
"""
from __future__ import annotations

import numpy as np

from gw_dynamics.framework import dispersions, quaternion as Q
from gw_dynamics.framework.module import Module, Port, quat
from gw_dynamics.framework.params import get_float
from gw_dynamics.models.sensors.core import (AoaParams, AoaSensor, GrsParams, GrsReadout,
                                             MosaAngleSensor, StarTracker, StarTrackerParams)

PARTS = ('star_tracker', 'grs', 'mosa_angle', 'ccd', 'qpd')


class SensorsModule(Module):
    ROLE = 'sensors'
    INPUTS = (Port('truth', 'plant/truth', 'gw_msgs/SpacecraftTruth'),
              Port('beams', 'link/beams_in', 'gw_msgs/ArrivingBeams'))
    OUTPUTS = (Port('frame', 'sensors/frame', 'gw_msgs/SensorFrame', frame_id='J2000'),)

    def __init__(self, params, sc, run):
        super().__init__(params, sc, run)
        self.nominal = params       # the truth's nominal values; reset draws the dispersions
        # the star tracker reports its datasheet accuracy, not its true one
        self.st_sigma_datasheet = StarTrackerParams.from_params(params).sigma_rad
        # the Earth-Moon system as the star tracker's bright body (its direction from the SC
        # turns by ~1e-7 rad/s: evaluated once a minute of simulated time)
        self.epoch_jd = get_float(params, 'orbit.epoch_tdb_jd', positive=True)
        self._earth_cache = (None, None)
        self._check_layout()
        self.reset(run)

    def reset(self, run) -> None:
        super().reset(run)
        # the true sensors of this spacecraft: the run's dispersions drawn (noise levels,
        # mounting), every noise stream and filter state anew
        params, self.dispersed = dispersions.apply(self.nominal, run.seed, self.sc)
        self.params = params
        fs = 1.0 / self.dt
        self.st = StarTracker(StarTrackerParams.from_params(params))
        self.grs = GrsReadout(GrsParams.from_params(params), fs)
        self.mosa = MosaAngleSensor(get_float(params, 'sensors.mosa_angle.asd_rad'), fs)
        self.ccd = AoaSensor(AoaParams.from_params(params, 'ccd'), 'ccd')
        self.qpd = AoaSensor(AoaParams.from_params(params, 'qpd'), 'qpd')
        for s in (self.st, self.grs, self.mosa, self.ccd, self.qpd):
            s.reset(run.seed, self.sc)

    def prepare(self) -> None:
        self._earth_m(0)           # imports the ephemeris models (erfa, scipy) once

    def _earth_m(self, k: int) -> np.ndarray:
        slot = int(k * self.dt // 60.0)
        if self._earth_cache[0] != slot:
            from gw_dynamics.models.orbits.core import earth_state
            self._earth_cache = (slot, np.asarray(earth_state(self.epoch_jd, slot * 60.0)[0]))
        return self._earth_cache[1]

    # the members of gw_msgs/SensorFrame, each in definition order: step writes them as
    # tuples (Module.record takes the frame's own fields by name)
    LAYOUT = (('header', 'step', 'q_bi_meas', 'valid', 'status', 'sigma_rad'),
              ('header', 'step', 'tm', 'valid'),
              ('header', 'step', 'alpha_mosa2_rad', 'valid'),
              ('header', 'step', 'sensor', 'detected', 'lambda_rad', 'eta_rad', 'power_w'))

    def _check_layout(self) -> None:
        dt = self.new('frame').dtype
        got = (dt['star_tracker'].names, dt['grs'].names, dt['mosa_angle'].names,
               dt['ccd'].names)
        if got != self.LAYOUT or dt['qpd'].names != self.LAYOUT[3] or \
                dt['grs']['tm'].base.names != ('r_h_m', 'phi_h_rad') or \
                dt['star_tracker']['q_bi_meas'].names != ('x', 'y', 'z', 'w'):
            raise TypeError(f'gw_msgs/SensorFrame changed: update SensorsModule.LAYOUT (now {got})')
        # the members' header frame_id (length and bytes) as the template has them
        tpl = self.new('frame')[0]
        self._hdr_tail = {part: tpl[part]['header'].item()[1:] for part in PARTS}

    def step(self, k: int, inputs: dict) -> dict:
        t = inputs['truth']
        bm = inputs['beams']
        stamp = divmod(self.clock.t_ns(k), 1_000_000_000)
        hdr = {part: (stamp,) + tail for part, tail in self._hdr_tail.items()}
        q = quat(t['q_bi'])
        r_i = np.asarray(t['r_i_m'], dtype=float)
        to_earth = self._earth_m(k) - r_i
        q_m, valid, status = self.st.measure(q, -r_i / Q.norm3(r_i), [to_earth / Q.norm3(to_earth)])
        w, x, y, z = q_m.tolist()
        st = (hdr['star_tracker'], k, (x, y, z, w), valid, status, self.st_sigma_datasheet)

        tm = t['tm']
        pose = np.array([np.concatenate([tm[i]['r_h_m'], tm[i]['phi_h_rad']]) for i in range(2)])
        meas = self.grs.measure(pose)
        grs = (hdr['grs'], k, [(meas[0, :3], meas[0, 3:]), (meas[1, :3], meas[1, 3:])], True)

        alpha = float(t['alpha_mosa2_rad'])
        mosa = (hdr['mosa_angle'], k, self.mosa.measure(alpha), True)

        b = bm['bench']
        beams = [(bool(b[i]['present']), np.asarray(b[i]['k_from_i'], dtype=float),
                  float(b[i]['intensity_w_m2'])) for i in range(2)]
        geo = AoaSensor.geometry(q, alpha, beams)
        aoa = [(hdr[part], k, code) + tuple(sensor.measure(q, alpha, beams, geo))
               for sensor, part, code in ((self.ccd, 'ccd', 0), (self.qpd, 'qpd', 1))]
        return {'frame': self.record('frame', {'step': k, 'star_tracker': st, 'grs': grs,
                                               'mosa_angle': mosa, 'ccd': aoa[0],
                                               'qpd': aoa[1]})}
