"""Navigation-and-guidance module of one spacecraft.

Step k needs the sensor frame of step k and the actuator command of step k-1 (the estimator
propagates with the commanded inputs); it returns the navigation solution of step k. A
measured quaternion that is not finite or not unit is rejected with a logged reason; a star
tracker flagged invalid (bright body, no solution) is an absent sample, logged when the
outage begins and ends. Either way the estimator propagates on the other sensors and never
outputs a non-finite or non-unit estimate. After ``navigation.mekf.reinit_after_rejections``
star tracker samples in a row beyond the innovation gate the attitude is re-initialised from
the star tracker (logged). Before the estimator, the on-board FDIR (gw_navigation.fdir)
checks the star tracker sample against the predicted attitude and withholds it while the
tracker is isolated, checks each PAAM's readback against its command (a stuck mechanism),
and checks the thrusters' response to the command on TM1's readout: an
isolated thruster goes out with the solution (``thruster_isolated``, ``thruster_out_n``; DFACS
re-allocates) and the estimator restarts the states its wrench moved. The detections,
isolations and recoveries are the ``fdir`` events.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.module import Module, Port, quat
from gw_dynamics.framework.params import get_bool, get_float
from gw_dynamics.models import geometry as G
from gw_dynamics.models.orbits.core import ephemeris_for
from gw_dynamics.models.plant.core import Command

from gw_navigation import acquisition as ACQ
from gw_navigation import fdir as FD
from gw_navigation.estimators import Samples, make_estimator, measurements
from gw_navigation.guidance import Guidance, OffsetShaper, reference_derivatives


POINT_ATTITUDE, POINT_AOA = 0, 1


def samples_of(frame) -> Samples:
    """The estimators' samples of a gw_msgs/SensorFrame record (a sensor flagged invalid
    gives None; values as measured, checked by the estimator)."""
    st, g, mo = frame['star_tracker'], frame['grs'], frame['mosa_angle']
    out = (bool(g['tm_out'][0]), bool(g['tm_out'][1]))
    return Samples(
        step=int(frame['step']),
        q_bi_st=quat(st['q_bi_meas']) if st['valid'] else None,
        # TM1 r, phi, TM2 r, phi (the order of the record's fields)
        tm=np.array(g['tm'].tolist(), dtype=float).reshape(12)
        if g['valid'] and not all(out) else None,
        tm_out=out,
        alpha_mosa2_rad=float(mo['alpha_mosa2_rad']) if mo['valid'] else None)


def command_of(cmd) -> Command | None:
    """The plant command of a gw_msgs/ActuatorCommand record (None: no command yet)."""
    return None if cmd is None else Command.from_record(cmd)


class NavigationModule(Module):
    ROLE = 'navigation'
    INPUTS = (Port('sensors', 'sensors/frame', 'gw_msgs/SensorFrame'),
              Port('cmd', 'dfacs/cmd', 'gw_msgs/ActuatorCommand', offset=-1))
    OUTPUTS = (Port('nav', 'navigation/solution', 'gw_msgs/NavSolution', frame_id='J2000'),
               Port('acq', 'navigation/acquisition', 'gw_msgs/AcquisitionStatus', event=True),
               Port('fdir', 'fdir/events', 'gw_msgs/FdirEvent', event=True))
    EPHEMERIS = 'onboard.orbit'

    def __init__(self, params, sc, run, ephemeris=None):
        super().__init__(params, sc, run)
        # the ground's ephemeris of the constellation (on-board knowledge), not the truth orbit
        self.eph = ephemeris if ephemeris is not None else \
            ephemeris_for(params, run.clock, 'onboard.orbit')
        self.anchor_s = get_float(params, 'navigation.guidance.anchor_s', positive=True)
        self.use_aoa = get_bool(params, 'navigation.pointing.use_aoa')
        self.paam_on = get_bool(params, 'navigation.pointing.compensate_paa')
        self.fdir_on = get_bool(params, 'navigation.fdir.enabled')
        self.st_monitor_params = FD.StMonitorParams.from_params(params)
        # the thruster check's model, from the on-board database once (reset clears its state)
        self.thr_monitor = FD.ThrusterMonitor.from_params(params, run.clock.dt_s)
        self.beam_params = FD.BeamMonitorParams.from_params(params)
        self.paam_params = FD.PaamMonitorParams.from_params(params, run.clock.dt_s)
        self.grs_range_m = get_float(params, 'onboard.sensors.grs.range_m', positive=True)
        self.acq_params = None
        if get_bool(params, 'navigation.acquisition.enabled'):
            self.acq_params = ACQ.AcqParams.from_params(params)
            self.shaping_radps = get_float(params, 'navigation.acquisition.shaping_radps',
                                           positive=True)
        self.reset(run)

    def reset(self, run) -> None:
        super().reset(run)
        self.est = make_estimator(self.params, self.dt)
        self.guid = Guidance(self.sc, self.eph, self.anchor_s)
        # on-board FDIR of the attitude sensors, from what navigation sees
        self.st_monitor = FD.StarTrackerMonitor(self.st_monitor_params, self.dt)
        self.flag_monitors = (FD.FlagMonitor('grs_tm1'), FD.FlagMonitor('grs_tm2'),
                              FD.FlagMonitor('mosa_angle'))
        self.range_monitors = tuple(FD.RangeMonitor(f'grs_tm{i}', self.grs_range_m) for i in (1, 2))
        self.thr_monitor.reset()
        self.beam_monitors = tuple(FD.BeamMonitor(f'laser_link_{b}', self.beam_params, self.dt)
                                   for b in (1, 2))
        self.paam_monitors = tuple(FD.PaamMonitor(f'paam_{b}', self.paam_params) for b in (1, 2))
        self._prev_est = None
        self.acq = None
        if self.acq_params is not None:
            self.acq = [ACQ.LinkEnd(self.acq_params, self.sc, b, run.seed) for b in (1, 2)]
            self.shapers = [OffsetShaper(self.shaping_radps, self.dt) for _ in self.acq]
            self._scan_prev = [None for _ in self.acq]
            self._acq_reported = [None, None]
            self._basis = None

    def prepare(self) -> None:
        # the estimators' model runs the plant's compiled equations; the MEKF its own kernels
        from gw_dynamics.models.plant import jit as plant_jit
        from gw_dynamics.models.plant.core import model_params

        from gw_navigation import mekf_jit, stkf_jit
        plant_jit.warm(plant_jit.pack_constants(model_params(self.params),
                                                G.MOSA1_ANGLE_RAD, G.MOSA2_NOMINAL_RAD))
        mekf_jit.warmup()
        stkf_jit.warmup()

    def step(self, k: int, inputs: dict) -> dict:
        t_s = k * self.dt
        frame = inputs['sensors']
        r_i = self.eph.pos(self.sc, t_s)
        ref = self.guid.reference(t_s)
        if self.acq is not None:
            ref = self._acquisition_reference(t_s, ref)
        samples, fdir_events = self._fdir(k, samples_of(frame), inputs['cmd'])
        if self.fdir_on:
            fdir_events += self._paam_fdir(k, frame, inputs['cmd'])
        e = self.est.step(k, samples, command_of(inputs['cmd']), r_i, self.log, ref['q'])
        if e is not None:
            self._prev_est = e
        for name, n in self.est.rejected.items():
            self.counters[f'rejected_{name}'] = n
        for name, n in self.est.absent.items():
            self.counters[f'absent_{name}'] = n
        self.counters['attitude_reinits'] = self.est.reinits
        self.counters['test_mass_reinits'] = self.est.tm_reinits
        paa = ref['paa']
        m = {'step': k, 'estimator': self.est.code, 'q_bi_ref': Q.to_xyzw(ref['q']),
             'omega_b_ref_radps': ref['omega_b'], 'alpha_mosa2_ref_rad': ref['alpha'],
             'paa_rad': (paa[0][0], paa[1][0]), 'paa_inplane_rad': (paa[0][1], paa[1][1]),
             'paa_outplane_rad': (paa[0][2], paa[1][2]), 'laser_cmd': (True, True)}
        if 'domega_b' in ref:
            m['domega_b_ref_radps2'] = ref['domega_b']
            m['omega_mosa2_ref_radps'] = ref['alpha_dot']
            m['domega_mosa2_ref_radps2'] = ref['alpha_ddot']
        if self.paam_on:
            m['paam_cmd_rad'] = ref['paam']
        if self.fdir_on and not self.thr_monitor.ok.all():
            m['thruster_isolated'] = ~self.thr_monitor.ok
            m['thruster_out_n'] = self.thr_monitor.out_n
        events = []
        if self.acq is not None:
            if e is not None:
                events = self._acquisition_step(k, t_s, frame, ref, e, m)
            for sh in self.shapers:
                sh.advance()
        if self.fdir_on:
            fdir_events += self._beam_fdir(k, frame)
        if e is not None:
            tx, tv = e.tm_x, e.tm_v
            err, a_err, source = self.pointing_error(frame, ref, e)
            m.update({'q_bi_est': Q.to_xyzw(e.q), 'omega_b_est_radps': e.omega,
                      'alpha_mosa2_est_rad': e.alpha, 'omega_mosa2_est_radps': e.omega_alpha,
                      'tm_est': [(tx[0:3], tx[3:6], tv[0:3], tv[3:6]),
                                 (tx[6:9], tx[9:12], tv[6:9], tv[9:12])],
                      'p_att_rad2': e.p_att.ravel(), 'p_diag': e.p_diag, 'valid': True,
                      'f_dist_b_est_n': e.f_dist_n, 't_dist_b_est_nm': e.t_dist_nm,
                      'star_tracker_sigma_rad': e.st_sigma_rad,
                      'att_err_rad': err, 'alpha_mosa2_err_rad': a_err,
                      'pointing_source': source})
        arr = self.record('nav', m)
        out = {'nav': arr}
        if events:
            out['acq'] = events
        if fdir_events:
            out['fdir'] = fdir_events
        return out

    # ------------------------------------------------------------------ FDIR
    def _beam_fdir(self, k, frame) -> list:
        """Each bench's incoming beam as its QPD sees it (gw_navigation.fdir.BeamMonitor):
        an established link lost, and back (with acquisition: back to TRACKING)."""
        qpd = frame['qpd']['detected']
        out = []
        for i, mon in enumerate(self.beam_monitors):
            tracking = self.acq is None or self.acq[i].tracking()
            out += self._fdir_records(mon.check(k, bool(qpd[i]), tracking,
                                                reacquire=self.acq is not None))
        return out

    def _paam_fdir(self, k, frame, cmd) -> list:
        """Each bench's PAAM readback against the command of the step before
        (gw_navigation.fdir.PaamMonitor): a mechanism that does not follow it is stuck."""
        rb = frame['paam']
        meas = rb['paam_meas_rad'] if rb['valid'] else None
        out = []
        for i, mon in enumerate(self.paam_monitors):
            out += self._fdir_records(mon.check(
                k, None if meas is None else meas[2 * i:2 * i + 2],
                None if cmd is None else cmd['paam_rad'][2 * i:2 * i + 2]))
        return out

    def _fdir(self, k, samples: Samples, cmd):
        """The star tracker sample checked against the attitude predicted from the last
        estimate (gw_navigation.fdir), withheld from the estimator while the tracker is
        isolated; the GRS and MOSA2 sensors' own invalid flags watched; the thrusters'
        response to the command of the step before checked on TM1's readout. Returns the
        samples the estimator gets and the event records."""
        if not self.fdir_on:
            return samples, []
        prev = self._prev_est
        q_pred = None if prev is None else FD.predicted(prev.q, prev.omega, self.dt)
        use, events = self.st_monitor.check(k, samples.q_bi_st, q_pred)
        grs1, grs2, mosa = self.flag_monitors
        events += grs1.check(k, samples.tm_available(0))
        events += grs2.check(k, samples.tm_available(1))
        events += mosa.check(k, samples.alpha_mosa2_rad is not None)
        out = list(samples.tm_out)
        for i, mon in enumerate(self.range_monitors):
            pose = samples.tm[6 * i:6 * i + 6] if samples.tm_available(i) else None
            ok, ev = mon.check(k, pose)
            events += ev
            if not ok and samples.tm_available(i):
                out[i] = True                   # withheld from the estimator
        if tuple(out) != samples.tm_out:
            samples = dataclasses.replace(samples, tm_out=tuple(out))
        thr = self.thr_monitor.check(k, samples.tm[0:3] if samples.tm_available(0) else None,
                                     None if cmd is None else cmd['f_thr_b_n'],
                                     None if cmd is None else cmd['t_thr_b_nm'])
        events += thr
        if any(e.kind == FD.ISOLATED for e in thr):
            # the allocation changes at this step: the wrench that pulled the estimate off
            # is gone; the states it moved start again (mekf.Mekf.accommodate), from the
            # readout as checked (a channel out: the other's)
            self.est.accommodate(measurements(samples)[1], self.log)
        if thr:
            # a thruster's error moves the attitude away from what the estimator predicts:
            # a tracker in use is not tested for rearm_s (not to blame it for the
            # estimator's model); an isolated one is still tested for readmission
            self.st_monitor.hold(k * self.dt)
        if not use and samples.q_bi_st is not None:
            samples = dataclasses.replace(samples, q_bi_st=None, st_excluded=True)
            self.counters['excluded_star_tracker'] = \
                self.counters.get('excluded_star_tracker', 0) + 1
        return samples, self._fdir_records(events)

    def _fdir_records(self, events) -> list:
        """The fdir/events records of FDIR events (logged and counted)."""
        out = []
        for ev in events:
            self.log.append(f'FDIR: {ev.unit} {ev.kind} at step {ev.step} by {ev.check} '
                            f'({ev.value:.3g}): {ev.action}')
            self.counters[f'fdir_{ev.unit}_{ev.kind}'] = \
                self.counters.get(f'fdir_{ev.unit}_{ev.kind}', 0) + 1
            arr = self.new('fdir', {'unit': ev.unit, 'kind': ev.kind, 'check': ev.check,
                                    'action': ev.action})
            arr[0]['step'] = ev.step
            arr[0]['value'] = float(ev.value)
            out.append(arr)
        return out

    # ------------------------------------------------------------------ acquisition
    def _acquisition_reference(self, t_s, ref):
        """The desired axes during acquisition: the ground-navigation direction of each
        bench (with its error), plus the spiral offset of a scanning bench, or the direction
        of the beam once seen; the offsets shaped (guidance.OffsetShaper) and the rate and
        acceleration of the resulting desired attitude and MOSA2 angle computed for the
        DFACS feedforward."""
        h = self.dt
        shaped = []
        for i, (sh, end) in enumerate(zip(self.shapers, self.acq)):
            sh.set_target(end.base_offset())
            scan = end.scan_motion(t_s, h)
            prev = self._scan_prev[i]
            if prev is not None and end.state != ACQ.SCANNING:
                sh.shift(*prev)            # the scan ended: its offset decays from where it was
            self._scan_prev[i] = (scan[0], scan[1]) if end.state == ACQ.SCANNING else None
            x, v, a = sh.state()
            shaped.append((x + scan[0], v + scan[1], a + scan[2]))
        q0, a0, v0, basis = self._axes(ref, [x for x, _, _ in shaped])
        self._basis = basis
        samples = []
        for sgn in (-1.0, 1.0):
            off = [x + sgn * h * v + 0.5 * h * h * acc for x, v, acc in shaped]
            q, a, _, _ = self._axes(self.guid.reference(t_s + sgn * h), off)
            samples.append((q, a))
        w, dw, a_dot, a_ddot = reference_derivatives(samples[0][0], q0, samples[1][0],
                                                     samples[0][1], a0, samples[1][1], h)
        return dict(ref, q=q0, alpha=a0, v=tuple(v0), omega_b=w, domega_b=dw,
                    alpha_dot=a_dot, alpha_ddot=a_ddot)

    @staticmethod
    def _axes(ref, offsets):
        """(q_ref, alpha_ref, desired axes, tangent bases) for offsets (in-plane,
        out-of-plane) of both benches from the nominal directions of ``ref``."""
        e_z = Q.cross3(ref['v'][1], ref['v'][0])
        e_z /= Q.norm3(e_z)
        v, basis = [], []
        for off, v_nom in zip(offsets, ref['v']):
            u, w = ACQ.tangent_basis(v_nom, e_z)
            basis.append((v_nom, u, w))
            d = v_nom + off[0] * u + off[1] * w
            v.append(d / Q.norm3(d))
        q, a = G.desired_attitude(v[0], v[1])
        return q, a, v, basis

    def _acquisition_step(self, k, t_s, frame, ref, e, m):
        """Advance both benches' state machines; lasers; returns the status events."""
        ccd, qpd = frame['ccd'], frame['qpd']
        att_err, _ = self.guid.error_from_attitude(ref, e.q, e.alpha)
        errn = Q.norm3(att_err)
        states = {}
        r_ib = Q.dcm(e.q)
        for i, end in enumerate(self.acq):
            other = self.acq[1 - i]
            prev_ok = other.order is None or end.order is None or other.order > end.order \
                or other.tracking()
            det = bool(ccd['detected'][i])
            lam, eta = float(ccd['lambda_rad'][i]), float(ccd['eta_rad'][i])
            offset = None
            if det:
                l_b = G.r_b_t(i + 1, e.alpha if i == 1 else 0.0) @ np.array([1.0, -lam, eta])
                d_i = r_ib @ (l_b / Q.norm3(l_b))
                v_nom, u, w = self._basis[i]
                offset = (float((d_i - v_nom) @ u), float((d_i - v_nom) @ w))
            # the attitude error of this bench's desired axis (the stage's own target)
            end_err = errn
            end.step(t_s, prev_ok, end_err, (det, lam, eta),
                     (bool(qpd['detected'][i]), float(qpd['lambda_rad'][i]), float(qpd['eta_rad'][i])),
                     offset)
            states[i] = end.state
        m['laser_cmd'] = [self.acq[0].laser_on(t_s), self.acq[1].laser_on(t_s)]
        m['link_state'] = [self.acq[0].state, self.acq[1].state]
        events = []
        for i, end in enumerate(self.acq):
            key = (end.state, end.attempt)
            if self._acq_reported[i] != key:
                self._acq_reported[i] = key
                arr = self.new('acq', {'link': end.arm, 'state_name': end.name, 'reason': end.reason})
                a = arr[0]
                a['step'] = k
                a['bench'] = i + 1
                a['role'] = end.role
                a['state'] = end.state
                a['attempt'] = end.attempt
                events.append(arr)
        return events

    def pointing_error(self, frame, ref, e):
        """(attitude error, MOSA2 error, source): from the angles of arrival when enabled and
        seen (QPD before CCD; both benches: eq 18, one bench: the paper's note), else from the
        attitude estimate and the desired axes (eqs 12-14)."""
        if self.acq is not None:
            meas = []
            for i, end in enumerate(self.acq):
                part = 'qpd' if end.uses_qpd() else 'ccd' if end.uses_ccd() else None
                if part is not None and bool(frame[part]['detected'][i]):
                    meas.append((i, float(frame[part]['lambda_rad'][i]), float(frame[part]['eta_rad'][i])))
            if len(meas) == 2:
                err, a_err = self.guid.error_from_aoa([meas[0][1], meas[1][1]],
                                                      [meas[0][2], meas[1][2]], e.alpha)
                return err, a_err, POINT_AOA
            if len(meas) == 1:
                i, lam, eta = meas[0]
                err, a_err = self.guid.error_one_bench(ref, i + 1, lam, eta, e.q, e.alpha)
                return err, a_err, POINT_AOA
            err, a_err = self.guid.error_from_attitude(ref, e.q, e.alpha)
            return err, a_err, POINT_ATTITUDE
        if self.use_aoa:
            for part in ('qpd', 'ccd'):
                a = frame[part]
                det = [bool(a['detected'][0]), bool(a['detected'][1])]
                lam, eta = np.asarray(a['lambda_rad']), np.asarray(a['eta_rad'])
                if all(det):
                    err, a_err = self.guid.error_from_aoa(lam, eta, e.alpha)
                    return err, a_err, POINT_AOA
                if any(det):
                    b = 1 if det[0] else 2
                    err, a_err = self.guid.error_one_bench(ref, b, lam[b - 1], eta[b - 1], e.q, e.alpha)
                    return err, a_err, POINT_AOA
        err, a_err = self.guid.error_from_attitude(ref, e.q, e.alpha)
        return err, a_err, POINT_ATTITUDE
