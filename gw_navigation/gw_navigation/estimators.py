"""Attitude estimators of the navigation module (no middleware), one interface:
``step(k, samples, cmd_prev, r_i_m, log, q_ref) -> Estimate``, on typed values (the step's
:class:`Samples` and the previous step's plant ``Command``): the navigation module converts
the message records (``navigation_module.samples_of``, ``command_of``).

Every filter is given the same knowledge (the on-board parameters: model, solar-pressure
model, sensor noise, tuning) and every input its design can use (the commanded torques; the
GRS where the design fuses it):

- ``mekf``: the MEKF fused with GRS + star tracker + MOSA angle (mekf.py, paper 3.4), with
  the unknown force and torque and the GRS readout drift as states;
- ``small_angle``: the filter of the paper's ref. [12]: the same filter (model, sensors,
  uncertainty states, tuning) with the attitude as small angles about a fixed attitude (the
  guidance reference at its start) and the pseudo-linear star tracker measurement
  2 vec(q0* (x) q_m) (mekf.SmallAngleFilter): the linearisation is the one difference;
- ``st_kf``: a multiplicative filter on attitude, rate and the unknown torque with the star
  tracker only (rigid body with the whole spacecraft's inertia, commanded and solar-pressure
  torques, the same noise and tuning; TMs and MOSA2 tracked separately): what the inertial
  sensors add;
- ``star_tracker``: no filter (the measured quaternion, its differentiated rate low-passed).

Every estimator validates the star tracker sample (finite, unit, flagged valid) and reports
what it rejected; the state is never built from a rejected sample.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.constants import AU_M
from gw_dynamics.framework.params import ConfigError, get_float, get_int, get_str
from gw_dynamics.models.plant.core import Command, QUAT, WB, model_params, srp_force

from gw_navigation import stkf_jit as SJ
from gw_navigation.fdir import at_full_scale
from gw_navigation.mekf import Mekf, MekfConfig, N_ERR, SmallAngleFilter, SpacecraftModel

ESTIMATORS = {'mekf': 0, 'star_tracker': 1, 'st_kf': 2, 'small_angle': 3}


@dataclass
class Estimate:
    q: np.ndarray
    omega: np.ndarray
    alpha: float
    omega_alpha: float
    tm_x: np.ndarray                 # (12) TM1 r, phi, TM2 r, phi
    tm_v: np.ndarray                 # (12)
    p_att: np.ndarray                # (3, 3) attitude angle covariance [rad^2]
    p_diag: np.ndarray = field(default_factory=lambda: np.zeros(N_ERR))
    f_dist_n: np.ndarray = field(default_factory=lambda: np.zeros(3))   # unknown force, b [N]
    t_dist_nm: np.ndarray = field(default_factory=lambda: np.zeros(3))   # unknown torque, b [N m]
    st_sigma_rad: float = 0.0        # star tracker sigma the filter weighs its next sample with


@dataclass(frozen=True)
class Samples:
    """One step's samples of the attitude sensors, as measured (not yet checked). A sensor
    that flagged its sample invalid (a star tracker blinded, a channel down) gives None."""
    step: int                              # the step the samples belong to
    q_bi_st: np.ndarray | None = None      # star tracker quaternion (w, x, y, z)
    tm: np.ndarray | None = None           # GRS readout (12): TM1 r [m], phi [rad], TM2 r, phi
    alpha_mosa2_rad: float | None = None   # MOSA2 angle sensor
    st_excluded: bool = False              # the star tracker's sample withheld by the FDIR
    tm_out: tuple = (False, False)         # per test mass: its channel out (flagged, or
                                           # excluded by the FDIR); its 6 values unused

    def tm_available(self, i: int) -> bool:
        """Test mass i's (0, 1) readout is there to be used."""
        return self.tm is not None and not self.tm_out[i]


def measurements(samples: Samples):
    """(q_meas or None, tm_pose or None, alpha or None, rejection reasons) of a step's samples:
    a star tracker quaternion must be finite and unit (then normalised), the GRS readout and
    the MOSA2 angle finite. With one test mass's channel out, tm_pose holds NaN in its six
    rows (the estimators use the other's)."""
    reasons = {}
    q_meas = None
    if samples.q_bi_st is not None:
        try:
            q_meas = Q.normalize(Q.check_unit(samples.q_bi_st, what='star tracker quaternion'))
        except Q.QuaternionError as exc:
            reasons['star_tracker'] = str(exc)
    tm = samples.tm
    if tm is not None:
        out = samples.tm_out
        used = tm if not any(out) else tm[6:12] if out[0] else tm[0:6]
        if not np.isfinite(used).all():
            reasons['grs'] = f'GRS readout not finite: {tm.tolist()}'
            tm = None
        elif out[0] and out[1]:
            tm = None
        elif any(out):                     # one test mass's channel out: its rows NaN
            tm = tm.copy()
            if out[0]:
                tm[0:6] = np.nan
            if out[1]:
                tm[6:12] = np.nan
    alpha = samples.alpha_mosa2_rad
    if alpha is not None and not math.isfinite(alpha):
        reasons['mosa_angle'] = f'MOSA2 angle not finite: {alpha}'
        alpha = None
    return q_meas, tm, alpha, reasons


class Tracker:
    """Alpha-beta tracker of a vector (TM poses, MOSA2 angle for the baselines)."""

    def __init__(self, alpha: float, beta: float, dt: float, n: int):
        self.a, self.b, self.dt = alpha, beta, dt
        self.x = None
        self.v = np.zeros(n)

    def update(self, z):
        if z is None:
            if self.x is not None:
                self.x = self.x + self.v * self.dt
            return
        z = np.asarray(z, dtype=float)
        if self.x is None:
            if np.isnan(z).any():                  # not started on a partial readout
                return
            self.x = z.copy()
            return
        pred = self.x + self.v * self.dt
        r = z - pred
        if np.isnan(r).any():                      # rows without a sample coast
            r = np.where(np.isnan(r), 0.0, r)
        self.x = pred + self.a * r
        self.v = self.v + self.b * r / self.dt


class Streak:
    """Consecutive refusals of one measurement: :meth:`count` says True at the ``n``-th in a
    row (and starts counting again); an accepted sample ends the streak."""

    def __init__(self, n: int):
        self.n, self.k = int(n), 0

    def count(self, refused: bool) -> bool:
        self.k = self.k + 1 if refused else 0
        if self.k >= self.n:
            self.k = 0
            return True
        return False

    def clear(self) -> None:
        self.k = 0


class _Base:
    code = 0

    def __init__(self, params, dt):
        self.dt = dt
        a = get_float(params, 'navigation.tracker.alpha', min=1e-6, max=1.0)
        b = get_float(params, 'navigation.tracker.beta', min=0.0, max=2.0)
        self.tm = Tracker(a, b, dt, 12)
        self.mosa = Tracker(a, b, dt, 1)
        self.rejected: dict[str, int] = {}
        self.absent: dict[str, int] = {}        # samples the sensor itself flagged invalid
        self._st_invalid_from = None            # step the star tracker's outage began
        self.reinit_after = get_int(params, 'navigation.mekf.reinit_after_rejections', min=1)
        self._st_gated = Streak(self.reinit_after)   # star tracker gate rejections in a row
        self.reinits = 0
        self.tm_reinits = 0
        self._k_last = None
        self._last = None
        self._blank = False

    def step(self, k, samples: Samples, cmd: Command | None, r_i, log,
             q_ref=None) -> 'Estimate | None':
        """The estimate of step k from its samples and the command of step k-1 (None before
        the first). Samples of another step than k are rejected, and the step propagated on
        the command alone; a step not after the last one processed (repeated, out of order) is
        rejected with a logged reason and the last estimate is returned."""
        fk = samples.step
        if self._k_last is not None and k <= self._k_last:
            self.rejected['frame'] = self.rejected.get('frame', 0) + 1
            log.append(f'rejected sensor frame for step {k}: step {self._k_last} was processed '
                       'already (repeated or out of order)')
            return self._last
        self._k_last = k
        self._blank = fk != k
        if self._blank:
            # a frame of another step (a stuck bus): none of its samples is used, the
            # estimator propagates over the step on the commands alone
            self.rejected['frame'] = self.rejected.get('frame', 0) + 1
            log.append(f'rejected sensor frame for step {k}: its step field is {fk}; '
                       'propagating without measurements')
            samples = Samples(fk)
        try:
            q_m, tm, alpha, reasons = measurements(samples)
            # each test mass channel out by its flag (the whole unit's too), for the restart
            # when it is back
            self._channels_out = None if self._blank else \
                (samples.tm is None or samples.tm_out[0], samples.tm is None or samples.tm_out[1])
            self._flags(k, samples, log)
            self._reject(reasons, log)
            self._last = self._step(k, q_m, tm, alpha, cmd, r_i, log, q_ref)
        finally:
            self._blank = False
        return self._last

    def _reject(self, reasons, log):
        for name, why in reasons.items():
            self.rejected[name] = self.rejected.get(name, 0) + 1
            log.append(f'rejected {name} sample: {why}')

    def _flags(self, k, samples: Samples, log):
        """A star tracker flagged invalid (bright body in a baffle, no solution) is an
        absent sample, not bad data: counted in ``absent``, logged once when the outage
        begins and once when it ends (not at 10 Hz)."""
        if self._blank:
            return
        if samples.st_excluded:                # withheld by the FDIR (it logs that itself)
            return
        if samples.q_bi_st is None:
            self.absent['star_tracker'] = self.absent.get('star_tracker', 0) + 1
            if self._st_invalid_from is None:
                self._st_invalid_from = k
                log.append(f'star_tracker flagged invalid from step {k}: propagating on the '
                           'other sensors')
        elif self._st_invalid_from is not None:
            log.append(f'star_tracker valid again at step {k} after '
                       f'{k - self._st_invalid_from} invalid samples')
            self._st_invalid_from = None

    def _gated(self, rejected: bool, log) -> bool:
        """Count consecutive star tracker gate rejections; True when there were
        ``reinit_after`` in a row: the attitude estimate has lost the star tracker (a false
        first identification, a divergence) and must be re-initialised from it."""
        if self._st_gated.count(rejected):
            self.reinits += 1
            log.append(f'star_tracker rejected {self.reinit_after} times in a row: attitude '
                       're-initialised from the star tracker')
            return True
        return False

    def accommodate(self, tm, log) -> None:
        """The FDIR has removed an unmodelled wrench (a thruster isolated): the states it
        moved start again (mekf.Mekf.accommodate; ``tm``: the checked readout, NaN rows for a
        channel out, None for none); nothing for an estimator without them."""

    def _aux(self, tm, alpha):
        self.tm.update(tm)
        self.mosa.update(None if alpha is None else [alpha])


class MekfEstimator(_Base):
    code = ESTIMATORS['mekf']

    def __init__(self, params, dt):
        super().__init__(params, dt)
        self._model = SpacecraftModel(model_params(params), dt)
        self._cfg = MekfConfig.from_params(params, dt)
        self.f = self._make_filter(None)
        self._tm_was_out = [False, False]     # a test mass channel out at the last step
        self._tm_gated = [Streak(self.reinit_after) for _ in (0, 1)]   # per channel
        self._grs_range_m = get_float(params, 'onboard.sensors.grs.range_m', positive=True)

    def _restart_channel(self, i: int, pose, log, why: str) -> None:
        """Test mass i's states from its readout ``pose`` (6), rates uncertain by
        ``accommodation.tm_velocity`` (logged, counted)."""
        part = np.full(12, np.nan)
        part[6 * i:6 * i + 6] = pose
        self.f.reset_test_masses(part, self._cfg.accommodate_tm_vel)
        self.tm_reinits += 1
        log.append(f'TM{i + 1} {why}')

    def _readmit_channels(self, tm, log) -> None:
        """A test mass channel back after an outage its flag reported (or the FDIR's
        exclusion; the whole unit's outage counts for both): its states, coasted on the
        model meanwhile, start again from its readout, since the channel's own flag says it
        is good again; a channel the gate keeps refusing without a flag is
        :meth:`_lost_channels`'."""
        if self._channels_out is None:       # a frame of another step: no news of them
            return
        for i in (0, 1):
            out = bool(self._channels_out[i]) or tm is None
            if self._tm_was_out[i] and not out and not np.isnan(tm[6 * i]):
                self._restart_channel(i, tm[6 * i:6 * i + 6], log,
                                      're-initialised from its readout: its channel is back')
            self._tm_was_out[i] = bool(self._channels_out[i])

    def _lost_channels(self, tm, gated, log) -> None:
        """A test mass channel whose samples the gate refused ``reinit_after`` times in a
        row: its estimate has lost the readout (an unmodelled force moved it); it starts
        again from the readout, unless the readout sits at its full scale (a saturated
        channel is refused, not adopted: fdir.at_full_scale on the on-board range)."""
        for i in (0, 1):
            pose = tm[6 * i:6 * i + 6]
            refused = 'grs' in gated or f'grs_tm{i + 1}' in gated
            if not self._tm_gated[i].count(refused and not np.isnan(pose[0])):
                continue
            if at_full_scale(pose, self._grs_range_m) >= 1.0:
                log.append(f'TM{i + 1} readout refused {self.reinit_after} times in a row at '
                           'its full scale: not adopted')
                continue
            self._restart_channel(i, pose, log, f'readout refused {self.reinit_after} times in '
                                  'a row: its estimate re-initialised from it')

    def accommodate(self, tm, log) -> None:
        if self.f.initialised:
            self.f.accommodate(tm)
            self.tm_reinits += 1
            which = 'none' if tm is None else ', '.join(
                f'TM{i + 1}' for i in (0, 1) if not np.isnan(tm[6 * i:6 * i + 6]).any())
            log.append(f'test masses re-initialised from the readout ({which}), attitude and '
                       'rate uncertainty reset (FDIR: a thruster isolated)')

    def _make_filter(self, q_ref):
        """The filter, made at the first complete set of measurements (``q_ref``: the
        desired attitude then, which the small-angle filter linearises about)."""
        return Mekf(self._model, self._cfg, self.dt)

    def _step(self, k, q_m, tm, alpha, cmd, r_i, log, q_ref=None) -> Estimate | None:
        f = self.f
        if not f.initialised:
            if q_m is None or tm is None or alpha is None or np.isnan(tm).any():
                return None
            f = self.f = self._make_filter(q_ref)
            f.initialise(q_m, tm, alpha)
        else:
            f.predict(cmd, r_i)
            self._readmit_channels(tm, log)
            gated = f.update(tm, q_m, alpha)
            self._reject(gated, log)
            if q_m is None:
                self._st_gated.clear()         # an outage ends a run of rejections
            elif self._gated('star_tracker' in gated, log):
                f.reset_attitude(q_m)
            if tm is not None:
                self._lost_channels(tm, gated, log)
        if not f.state_ok():
            raise FloatingPointError('MEKF state became non-finite')
        x1, x2 = f.x1, f.x2
        return Estimate(q=x1[QUAT].copy(), omega=x2[WB].copy(), alpha=float(x1[19]),
                        omega_alpha=float(x2[18]), tm_x=x1[:12].copy(), tm_v=x2[:12].copy(),
                        p_att=f.attitude_cov_rad2(), p_diag=np.diag(f.P).copy(),
                        f_dist_n=f.force_b_n.copy(), t_dist_nm=f.torque_b_nm.copy(),
                        st_sigma_rad=f.star_tracker_sigma_rad())


class SmallAngle(MekfEstimator):
    """Ref. [12]: the MEKF's filter with the attitude as small angles about the desired
    attitude at its start (mekf.SmallAngleFilter); exact only near it."""
    code = ESTIMATORS['small_angle']

    def _make_filter(self, q_ref):
        return SmallAngleFilter(self._model, self._cfg, self.dt, q0=q_ref)


class StarTrackerOnly(_Base):
    """No filter: the last valid measurement; the rate differentiated and low-passed."""
    code = ESTIMATORS['star_tracker']

    def __init__(self, params, dt):
        super().__init__(params, dt)
        self.tau = get_float(params, 'navigation.star_tracker.rate_filter_s', positive=True)
        self.q = None
        self.w = np.zeros(3)
        self.sigma = MekfConfig.from_params(params, dt).sigma_st_rad   # the datasheet's

    def _step(self, k, q_m, tm, alpha, cmd, r_i, log, q_ref=None):
        self._aux(tm, alpha)
        if q_m is not None:
            if self.q is not None:
                raw = Q.to_rotvec(Q.mul(Q.conj(self.q), q_m)) / self.dt
                g = self.dt / (self.tau + self.dt)
                self.w = self.w + g * (raw - self.w)
            self.q = q_m
        if self.q is None or self.tm.x is None or self.mosa.x is None:
            return None
        return Estimate(q=self.q.copy(), omega=self.w.copy(), alpha=float(self.mosa.x[0]),
                        omega_alpha=float(self.mosa.v[0]), tm_x=self.tm.x.copy(),
                        tm_v=self.tm.v.copy(), p_att=np.eye(3) * self.sigma ** 2)


class StKf(_Base):
    """Multiplicative Kalman filter on attitude, rate and the unknown torque with the star
    tracker only: rigid body with the whole spacecraft's on-board inertia, the commanded
    torque, the modelled mean solar-pressure torque and the estimated unknown torque (a random
    walk), the torque noise, eta_q and tuning the MEKF assumes."""
    code = ESTIMATORS['st_kf']

    def __init__(self, params, dt):
        super().__init__(params, dt)
        pp = model_params(params)
        self.pp = pp
        model = SpacecraftModel(pp, dt)
        m = model.plant.mass_matrix(model.plant.x1)
        # rotational inertia seen by body torques, all other speeds eliminated
        minv = np.linalg.inv(m)
        self.jinv = np.ascontiguousarray(minv[15:18, 15:18])   # the compiled layout
        self.j = np.linalg.inv(self.jinv)
        s = model.noise_psd(Q.IDENTITY, np.array([AU_M, 0.0, 0.0]))
        self.s_acc = minv[15:18] @ s @ minv[15:18].T                               # rad^2/s^4/Hz
        self.s_acc_k = self.s_acc / (2 * dt)                 # per-step variance (zero-order hold)
        cfg = MekfConfig.from_params(params, dt)
        self.sig_q = cfg.sigma_st_rad / 2.0
        self.init_att, self.init_rate = cfg.init_att_rad, cfg.init_rate_radps
        self.init_torque = cfg.init_dist_torque_nm
        self.gate = cfg.gate_chi2
        q = np.zeros(9)
        q[0:3] = (0.5 * cfg.kin_att) ** 2 * dt
        q[6:9] = cfg.dist_torque_rw ** 2 * dt
        self.q_direct = np.diag(q)
        self.q = None
        self.w = np.zeros(3)
        self.t_dist_nm = np.zeros(3)
        self.P = None

    def _p0(self):
        return np.diag([(self.init_att / 2) ** 2] * 3 + [self.init_rate ** 2] * 3
                       + [self.init_torque ** 2] * 3)

    def _step(self, k, q_m, tm, alpha, cmd, r_i, log, q_ref=None):
        self._aux(tm, alpha)
        if self.q is None:
            if q_m is None:
                return None
            self.q = q_m
            self.P = self._p0()
        else:
            t = np.zeros(3) if cmd is None else np.asarray(cmd.t_thr_b_nm, float)
            _, t_srp_nm = srp_force(self.pp, self.q, r_i)
            self.q, self.w, self.P = SJ.predict(self.q, self.w, self.t_dist_nm, self.P, self.jinv,
                                                self.j, t + t_srp_nm, self.s_acc_k, self.q_direct,
                                                self.dt)
            if q_m is None:
                self._st_gated.clear()
            else:
                dq = Q.mul(Q.conj(self.q), q_m)
                e = np.ascontiguousarray((dq if dq[0] >= 0 else -dq)[1:])
                if SJ.gate(self.P, e, self.sig_q ** 2) > self.gate * 3:
                    self._reject({'star_tracker': 'innovation beyond the gate'}, log)
                    if self._gated(True, log):
                        self.q = q_m
                        p0 = self._p0()
                        self.P[0:6, :] = self.P[:, 0:6] = 0.0
                        self.P[0:6, 0:6] = p0[0:6, 0:6]
                else:
                    self._gated(False, log)
                    self.q, self.w, self.t_dist_nm, self.P = SJ.update(
                        self.q, self.w, self.t_dist_nm, self.P, e, self.sig_q ** 2)
        if self.tm.x is None or self.mosa.x is None:
            return None
        pd = np.zeros(N_ERR)
        pd[12:15] = np.diag(self.P)[0:3]
        pd[28:31] = np.diag(self.P)[3:6]
        pd[35:38] = np.diag(self.P)[6:9]
        return Estimate(q=self.q.copy(), omega=self.w.copy(), alpha=float(self.mosa.x[0]),
                        omega_alpha=float(self.mosa.v[0]), tm_x=self.tm.x.copy(),
                        tm_v=self.tm.v.copy(), p_att=4.0 * self.P[0:3, 0:3], p_diag=pd,
                        t_dist_nm=self.t_dist_nm.copy(), st_sigma_rad=2.0 * self.sig_q)


def make_estimator(params, dt, name: str | None = None):
    name = name or get_str(params, 'navigation.estimator', choices=tuple(ESTIMATORS))
    cls = {'mekf': MekfEstimator, 'star_tracker': StarTrackerOnly, 'st_kf': StKf,
           'small_angle': SmallAngle}.get(name)
    if cls is None:
        raise ConfigError(f'unknown estimator {name!r}; known: {sorted(ESTIMATORS)}')
    return cls(params, dt)
