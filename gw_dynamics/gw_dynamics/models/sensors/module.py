"""Sensors module: star tracker, GRS, MOSA angle, CCD, QPD and PAAM readback of one spacecraft.

Step k needs the truth and the arriving beams of step k and returns the sensor frame of
step k. The models (gw_dynamics.models.sensors.core) do not know whether the truth comes from the live
plant or from a bag (replay).
"""
from __future__ import annotations

import math

import numpy as np

from gw_dynamics.framework import dispersions, faults, quaternion as Q
from gw_dynamics.framework.constants import SPACECRAFT
from gw_dynamics.framework.module import Module, Port, quat
from gw_dynamics.framework.params import get_float
from gw_dynamics.models.sensors.core import (AoaParams, AoaSensor, GrsParams, GrsReadout,
                                             MosaAngleSensor, PaamSensor, StarTracker,
                                             StarTrackerParams)

PARTS = ('star_tracker', 'grs', 'mosa_angle', 'ccd', 'qpd', 'paam')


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
        self.paam = PaamSensor(get_float(params, 'sensors.paam.asd_rad', min=0.0), fs)
        for s in (self.st, self.grs, self.mosa, self.ccd, self.qpd, self.paam):
            s.reset(run.seed, self.sc)
        # the faults the schedule injects into this spacecraft's sensors (truth world)
        sched = faults.schedule(params, SPACECRAFT[self.sc])
        self._st_faults = faults.Injector(sched, 'star_tracker')
        self._mosa_faults = faults.Injector(sched, 'mosa_angle')
        self._grs_faults = faults.Injector(sched, 'grs')
        self._grs_range_m = get_float(params, 'sensors.grs.range_m', positive=True)
        self._st_prev = None                # the tracker's last output (q_m, valid, status)
        self._st_frozen = None              # the output a frozen tracker repeats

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
              ('header', 'step', 'tm', 'valid', 'tm_out'),
              ('header', 'step', 'alpha_mosa2_rad', 'valid'),
              ('header', 'step', 'sensor', 'detected', 'lambda_rad', 'eta_rad', 'power_w'),
              ('header', 'step', 'paam_meas_rad', 'valid'))

    def _check_layout(self) -> None:
        dt = self.new('frame').dtype
        got = (dt['star_tracker'].names, dt['grs'].names, dt['mosa_angle'].names,
               dt['ccd'].names, dt['paam'].names)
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
        t_ns = self.clock.t_ns(k)
        st_faults = self._st_faults.active(t_ns)
        scale = math.prod(f.value[0] for f in st_faults if f.kind == 'noise') if st_faults else 1.0
        q_m, valid, status = self.st.measure(q, -r_i / Q.norm3(r_i), [to_earth / Q.norm3(to_earth)],
                                             scale)
        if st_faults:
            q_m, valid, status = self._st_fault(st_faults, q_m, valid, status)
        else:
            self._st_frozen = None
        self._st_prev = (q_m, valid, status)
        w, x, y, z = q_m.tolist()
        st = (hdr['star_tracker'], k, (x, y, z, w), valid, status, self.st_sigma_datasheet)

        tm = t['tm']
        pose = np.array([np.concatenate([tm[i]['r_h_m'], tm[i]['phi_h_rad']]) for i in range(2)])
        meas = self.grs.measure(pose)
        out = (False, False)
        if self._grs_faults.faults:
            meas, out = self._grs_fault(self._grs_faults.active(t_ns), meas)
        grs = (hdr['grs'], k, [(meas[0, :3], meas[0, 3:]), (meas[1, :3], meas[1, 3:])], True, out)

        alpha = float(t['alpha_mosa2_rad'])
        mosa = (hdr['mosa_angle'], k, self.mosa.measure(alpha),
                not self._mosa_faults.active(t_ns))

        b = bm['bench']
        beams = [(bool(b[i]['present']), np.asarray(b[i]['k_from_i'], dtype=float),
                  float(b[i]['intensity_w_m2'])) for i in range(2)]
        geo = AoaSensor.geometry(q, alpha, beams)
        aoa = [(hdr[part], k, code) + tuple(sensor.measure(q, alpha, beams, geo))
               for sensor, part, code in ((self.ccd, 'ccd', 0), (self.qpd, 'qpd', 1))]
        paam = (hdr['paam'], k, self.paam.measure(t['paam_rad']), True)
        return {'frame': self.record('frame', {'step': k, 'star_tracker': st, 'grs': grs,
                                               'mosa_angle': mosa, 'ccd': aoa[0],
                                               'qpd': aoa[1], 'paam': paam})}

    def _grs_fault(self, active, meas):
        """The GRS readout under the schedule's faults: a test mass's channel dropped out
        reports nothing (zeros, its flag out); a saturated one reads its full scale on its
        position channels (a railed converter: nothing flags it)."""
        out = [False, False]
        if active:
            meas = meas.copy()
            for f in active:
                i = f.channel - 1
                if f.kind == 'dropout':
                    meas[i] = 0.0
                    out[i] = True
                else:                                   # saturation
                    meas[i, :3] = self._grs_range_m
        return meas, (out[0], out[1])

    def _st_fault(self, active, q_m, valid, status):
        """The star tracker's output under the active faults of the schedule (its noise is
        already scaled): frozen repeats the output before the fault began; a bias rotates the
        output in the tracker's frame; an outage reports no solution."""
        kinds = {f.kind: f for f in active}
        if 'frozen' in kinds:
            if self._st_frozen is None:
                self._st_frozen = self._st_prev or (q_m, valid, status)
            q_m, valid, status = self._st_frozen
        else:
            self._st_frozen = None
            if 'bias' in kinds and valid:
                q_m = Q.mul(q_m, Q.from_rotvec(np.array(kinds['bias'].value)))
        if 'outage' in kinds:
            q_m, valid, status = Q.IDENTITY.copy(), False, StarTracker.STATUS_FAULT
        return q_m, valid, status
