"""Multiplicative extended Kalman filter fused with the inertial sensors (reference paper
section 3.4, eqs 19-43), with the model uncertainty a flight filter must carry. No middleware.

Error state (44): the paper's 32 in its order, then the filter's uncertainty states::

    dX1 = [dx_im (12: TM1 r, phi, TM2 r, phi), dq_v (3), d_alpha (1)]
    dX2 = [dv_im (12), d_omega_b (3), d_omega_mosa2 (1)]
    dD  = [d_f (3): unknown force on the platform, frame b [N]
           d_t (3): unknown torque on the platform, frame b [N m]
           d_g (6): GRS angle readout drift, TM1 phi, TM2 phi [rad]]

with the attitude error as the vector part of the error quaternion, q = q_hat (x) [1, dq_v]
(eq 24): three unconstrained parameters, small whatever the attitude, so the filter is global
(no small-angle assumption on the attitude itself, large slews included).

- Model: the plant's equations (gw_dynamics.models.plant.core, the *model code*) evaluated with the
  flight software's own knowledge of the spacecraft (``onboard.*``: nominal mass
  properties, thruster layout, solar-pressure model; never the truth's parameters), on the
  estimate, with the *commanded* inputs (thrusters, GRS, MOSA2 drive), the modelled mean
  solar radiation pressure and the estimated unknown force and torque, without noise. The
  platform translation (r_b, v_b) is not estimated (unobservable, eq 19's reduction): the
  inertia matrix is solved with it and its acceleration discarded, which is the exact
  elimination of those rows and columns.
- What the model does not know: the true mass properties, solar-pressure coefficients and
  centre of pressure, thruster mounting and gains differ from the on-board values. Their
  effect is a force and a torque on the platform that change slowly (with the attitude, the
  commands): estimated as random walks d_f, d_t, which enter eq 29 through the inverse
  inertia as any generalised force. The GRS readout is white only above ~1 mHz (paper Fig. 3;
  LISA Pathfinder's 1/f tail): its angle channels carry a random-walk drift d_g with the
  intensity of that tail (``onboard.sensors.grs``), so the filter knows the test masses are
  not a perfect attitude reference at low frequency. The paper's eta_q is noise on the
  kinematic rows dX1 (``navigation.mekf.kinematic_noise``).
- Prediction (eq 37): one model evaluation per step, integrated as a constant acceleration
  over the step (second order; the inputs are held over the step), the quaternion by
  q (x) exp(omega_mid dt / 2).
- Covariance (eq 38): P = F_step P F_step' + G_step Q_k G_step' + Q_direct with
  F_step = E + F dt + F^2 dt^2 / 2 (eq 38's first order, plus the second-order term the
  constant-acceleration state step has too: an unknown torque moves the attitude by
  dt^2 / 2 J^-1 t in a step), G_step = G dt + F G dt^2 / 2, F of eq 29 (kinematics, -[omega x] on
  dq_v, the stiffness Omega mapped through the inverse inertia, the unknown force and torque
  likewise), G the inverse inertia applied to the disturbance sources (thruster noise
  through the thruster geometry, solar intensity fluctuation, GRS actuation noise, MOSA2
  drive noise); Q_k the per-step variances of those zero-order-held noises; Q_direct eta_q on
  dX1 and the random walks' increments.
- Update (eqs 39-41): z - H X with H = [E16, 0] (eq 36) plus the drift on the GRS angle rows:
  GRS poses, star tracker (dq_v^m = vec(q_hat^-1 (x) q_m), eq 35), MOSA2 angle; any subset
  (a missing or rejected sensor drops its rows). Joseph form (eq 40). Innovations beyond a
  chi-square gate are rejected and reported.
- Reset (eqs 42-43): additive for every state but the attitude, q_hat <- q_hat (x) [1, dq_v].

:class:`SmallAngleFilter` is the same filter with the attitude linearised as small angles
about a fixed attitude (the paper's ref. [12]): the one difference between the two.

The covariance arithmetic (F, G, the prediction, the gate and the Joseph update) runs compiled
in :mod:`gw_navigation.mekf_jit`; :meth:`Mekf.matrices` is its Python reference (tests).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.constants import AU_M
from gw_dynamics.framework.params import ConfigError, get_float, get_int, get_vector
from gw_dynamics.models import geometry as G_
from gw_dynamics.models.plant.core import (ALPHA, DELTA, N_POS, N_VEL, PHI1, PHI2, QUAT, R1, R2,
                                           V1, V2, VB, W1, W2, WA, WB, Command, Plant, srp_force)

from gw_navigation import mekf_jit as J

N_ERR = 44
I_XIM, I_QV, I_ALPHA = slice(0, 12), slice(12, 15), 15
I_VIM, I_W, I_WA = slice(16, 28), slice(28, 31), 31
I_DF, I_DT, I_DG = slice(32, 35), slice(35, 38), slice(38, 44)
SPEEDS16 = np.r_[0:12, 15:19]          # x2 indices kept (V_b removed)
MEAS_TM, MEAS_QV, MEAS_ALPHA = slice(0, 12), slice(12, 15), 15
GRS_ANGLE_ROWS = np.r_[3:6, 9:12]      # the GRS rows the readout drift adds to
SENSOR_ROWS = {'grs': np.arange(0, 12), 'grs_tm1': np.arange(0, 6), 'grs_tm2': np.arange(6, 12),
               'star_tracker': np.arange(12, 15),
               'mosa_angle': np.arange(15, 16)}


def _h_full() -> np.ndarray:
    """H (16 x 44): eq 36's [E16, 0] plus the readout drift on the GRS angle rows."""
    h = np.zeros((16, N_ERR))
    h[:, :16] = np.eye(16)
    h[GRS_ANGLE_ROWS, np.arange(38, 44)] = 1.0
    return h


H_FULL = _h_full()


def star_tracker_sigma_rad(p) -> float:
    """The star tracker's per-axis 1-sigma of one sample as the flight software knows it:
    from the datasheet's mean |error| (mean |N(0, s)| = s sqrt(2/pi))."""
    mean_abs = get_float(p, 'onboard.sensors.star_tracker.mean_abs_error_rad', positive=True)
    return mean_abs * math.sqrt(math.pi / 2.0)


@dataclass
class MekfConfig:
    sigma_grs_pos_m: np.ndarray        # per-sample GRS noise, per axis (3)
    sigma_grs_ang_rad: np.ndarray
    sigma_st_rad: float                # per-axis star tracker error angle, per sample
    sigma_mosa_rad: float
    gate_chi2: float                   # innovation rejection threshold (normalised, per sensor)
    init_att_rad: float
    init_rate_radps: float
    init_tm_vel_mps: float
    # eta_q (eq 29): white noise on the kinematic rows [unit/sqrt(s)]: TM position, TM angle,
    # attitude angle, MOSA2 angle
    kin_tm_pos: float = 0.0
    kin_tm_ang: float = 0.0
    kin_att: float = 0.0
    kin_mosa: float = 0.0
    # unknown force / torque on the platform: random walks [N/sqrt(s)], [N m/sqrt(s)] and
    # their initial 1-sigma [N], [N m]
    dist_force_rw: float = 0.0
    dist_torque_rw: float = 0.0
    init_dist_force_n: float = 0.0
    init_dist_torque_nm: float = 0.0
    # GRS angle readout drift: random-walk intensity [rad^2/s] per channel (the 1/f tail)
    grs_drift_q: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    init_grs_drift_rad: float = 0.0
    # the test masses' relative rates after an unmodelled wrench (accommodate) [m/s, rad/s]
    accommodate_tm_vel: float = 1.0e-5
    # the star tracker's noise estimated from its innovations: the datasheet variance's weight
    # in per-axis samples (0: the datasheet's variance throughout)
    st_noise_prior_samples: float = 0.0

    @classmethod
    def from_params(cls, p, dt_s: float) -> 'MekfConfig':
        """The filter's settings: the sensor noise it assumes is the on-board knowledge
        (``onboard.sensors.*``, datasheet values), never the simulated sensors' own; the
        tuning is ``navigation.mekf.*``."""
        fs = 1.0 / dt_s
        pos = np.array(get_vector(p, 'onboard.sensors.grs.position_asd_m', 3))
        ang = np.array(get_vector(p, 'onboard.sensors.grs.angle_asd_rad', 3))
        if np.any(pos <= 0) or np.any(ang <= 0):
            raise ConfigError('onboard.sensors.grs noise levels must be positive')
        corner = get_float(p, 'onboard.sensors.grs.corner_hz', min=0.0)
        slope = get_int(p, 'onboard.sensors.grs.low_slope', min=0, max=2)
        if corner > 0 and slope == 2:
            raise ConfigError('onboard.sensors.grs.low_slope: the MEKF models a 1/f readout '
                              'tail (1) or none (0), not 2')
        drift_q = ang ** 2 * (2.0 * math.pi * corner) ** 2 / 2.0 if corner > 0 and slope == 1 \
            else np.zeros(3)
        m = 'navigation.mekf.'
        return cls(
            sigma_grs_pos_m=pos * math.sqrt(fs / 2.0),
            sigma_grs_ang_rad=ang * math.sqrt(fs / 2.0),
            sigma_st_rad=star_tracker_sigma_rad(p),
            sigma_mosa_rad=get_float(p, 'onboard.sensors.mosa_angle.asd_rad', positive=True)
            * math.sqrt(fs / 2.0),
            gate_chi2=get_float(p, m + 'gate_chi2', positive=True),
            init_att_rad=get_float(p, m + 'initial_sigma.attitude_rad', positive=True),
            init_rate_radps=get_float(p, m + 'initial_sigma.rate_radps', positive=True),
            init_tm_vel_mps=get_float(p, m + 'initial_sigma.tm_velocity_mps', positive=True),
            kin_tm_pos=get_float(p, m + 'kinematic_noise.tm_position_m', min=0.0),
            kin_tm_ang=get_float(p, m + 'kinematic_noise.tm_angle_rad', min=0.0),
            kin_att=get_float(p, m + 'kinematic_noise.attitude_rad', min=0.0),
            kin_mosa=get_float(p, m + 'kinematic_noise.mosa2_rad', min=0.0),
            dist_force_rw=get_float(p, m + 'disturbance.force_rw_n', min=0.0),
            dist_torque_rw=get_float(p, m + 'disturbance.torque_rw_nm', min=0.0),
            init_dist_force_n=get_float(p, m + 'initial_sigma.force_n', min=0.0),
            init_dist_torque_nm=get_float(p, m + 'initial_sigma.torque_nm', min=0.0),
            grs_drift_q=drift_q,
            init_grs_drift_rad=get_float(p, m + 'initial_sigma.grs_drift_rad', min=0.0),
            accommodate_tm_vel=get_float(p, m + 'accommodation.tm_velocity', positive=True),
            st_noise_prior_samples=get_float(p, m + 'star_tracker_noise.prior_samples', min=0.0),
        )

    def direct_noise(self, dt: float) -> np.ndarray:
        """Per-step variances (44) of the noise entering the error states directly: eta_q on
        dX1 (the attitude row is dq_v = half the angle) and the random-walk increments."""
        q = np.zeros(N_ERR)
        for rows, asd in ((np.r_[0:3, 6:9], self.kin_tm_pos), (np.r_[3:6, 9:12], self.kin_tm_ang),
                          (np.arange(12, 15), 0.5 * self.kin_att), (np.array([15]), self.kin_mosa)):
            q[rows] = asd * asd * dt
        q[I_DF] = self.dist_force_rw ** 2 * dt
        q[I_DT] = self.dist_torque_rw ** 2 * dt
        q[I_DG] = np.tile(self.grs_drift_q, 2) * dt
        return q


def rz_t2(alpha: float) -> np.ndarray:
    return G_.r_b_t(2, float(alpha))


class _NoOrbit:
    """The model needs no heliocentric position except for the solar pressure: given by the
    caller each step."""

    def state(self, sc, t):
        return self.r, np.zeros(3)

    def pos(self, sc, t):
        return self.r


class SpacecraftModel:
    """The estimator's model: plant equations on the estimate, commanded inputs, no noise."""

    def __init__(self, plant_params, dt_s: float):
        """``plant_params``: the plant's constants as the flight software knows them
        (gw_dynamics.models.plant.core.model_params of its on-board parameters)."""
        pp = dataclasses.replace(plant_params, noise=False)
        self.orbit = _NoOrbit()
        self.orbit.r = np.array([AU_M, 0.0, 0.0])
        self.plant = Plant(pp, 0, self.orbit, 0, dt_s)
        self.plant.reset(0.0, Q.IDENTITY.copy())
        self.pp = pp
        # noise sources -> generalised forces (19 x 19: platform force, torque, MOSA2, TM f/t)
        self.bthr = pp.thruster_matrix

    def minv(self, x1):
        return self.plant.inverse_mass_matrix(x1)

    def accel(self, x1, x2, ext, minv):
        """Accelerations of the 16 estimated speeds."""
        _, acc = self.plant.derivatives(x1, x2, minv, ext)
        return acc[SPEEDS16]

    def srp(self, q_bi, r_i):
        return srp_force(self.pp, q_bi, r_i)

    def noise_psd(self, q_bi, r_i):
        """One-sided PSD matrix (19 x 19, generalised forces) of the disturbance sources."""
        pp = self.pp
        s = np.zeros((N_VEL, N_VEL))
        wrench = pp.thr_noise_asd_n ** 2 * (self.bthr @ self.bthr.T)      # 6 x 6
        f_srp_n, t_srp_nm = self.srp(q_bi, r_i)
        v = np.concatenate([f_srp_n, t_srp_nm])
        wrench += pp.srp_noise_asd_rel ** 2 * np.outer(v, v)
        idx = np.r_[12:15, 15:18]
        s[np.ix_(idx, idx)] = wrench
        s[WA, WA] = pp.mosa_torque_noise_asd_nm ** 2
        for sl in (V1, V2):
            s[sl, sl] = np.eye(3) * pp.grs_force_noise_asd_n ** 2
        for sl in (W1, W2):
            s[sl, sl] = np.eye(3) * pp.grs_torque_noise_asd_nm ** 2
        return s


class Mekf:
    ATT_COUPLING = 1.0                 # -[omega x] on dq_v (eq 28); the small-angle filter: 0

    def __init__(self, model: SpacecraftModel, cfg: MekfConfig, dt_s: float):
        self.model = model
        self.cfg = cfg
        self.dt = dt_s
        self.initialised = False
        pp = model.pp
        # stiffness Jacobian d(generalised force)/d(x_im): (19 x 12)
        k = np.zeros((N_VEL, 12))
        k[V1, 0:3] = -pp.m_tm_kg * np.diag(pp.stiffness_pos_s2)
        k[W1, 3:6] = -pp.j_tm_kgm2 * np.diag(pp.stiffness_ang_s2)
        k[V2, 6:9] = -pp.m_tm_kg * np.diag(pp.stiffness_pos_s2)
        k[W2, 9:12] = -pp.j_tm_kgm2 * np.diag(pp.stiffness_ang_s2)
        self._kx = k
        self._r1 = G_.r_b_t(1)
        self._r2 = G_.r_b_t(2)
        self._pp = pp
        self._vel_jac = None
        self._n_pred = 0
        self.vel_jacobian_every = 50
        self.noise_every = 100
        self._qk = None
        self._q_direct = cfg.direct_noise(dt_s)
        r = np.concatenate([cfg.sigma_grs_pos_m, cfg.sigma_grs_ang_rad,
                            cfg.sigma_grs_pos_m, cfg.sigma_grs_ang_rad,
                            np.full(3, cfg.sigma_st_rad / 2.0), [cfg.sigma_mosa_rad]])
        self.r_diag = r ** 2
        self._st_r0 = float(self.r_diag[12])           # the datasheet's (dq_v, per axis)
        self._st_sum = 0.0                             # sum of (innovation^2 - predicted var)
        self._st_n = 0                                 # ... over this many axis samples
        self._h_cache: dict[tuple, tuple] = {}
        self.rejected = {'star_tracker': 0, 'grs': 0, 'mosa_angle': 0}

    # ------------------------------------------------------------------ state
    def initialise(self, q_meas, tm_pose, alpha_meas, omega_b=None) -> None:
        cfg = self.cfg
        self.x1 = np.zeros(N_POS)
        self.x2 = np.zeros(N_VEL)
        self.x1[:12] = tm_pose
        self._set_attitude(Q.normalize(q_meas))
        self.x1[ALPHA] = alpha_meas
        if omega_b is not None:
            self.x2[WB] = omega_b
        self.xd = np.zeros(12)             # d_f, d_t, d_g
        p = np.zeros(N_ERR)
        p[0:3] = p[6:9] = cfg.sigma_grs_pos_m ** 2
        p[3:6] = p[9:12] = cfg.sigma_grs_ang_rad ** 2
        p[I_QV] = (cfg.init_att_rad / 2.0) ** 2
        p[I_ALPHA] = cfg.sigma_mosa_rad ** 2
        p[I_VIM] = cfg.init_tm_vel_mps ** 2
        p[I_W] = cfg.init_rate_radps ** 2
        p[I_WA] = cfg.init_rate_radps ** 2
        p[I_DF] = cfg.init_dist_force_n ** 2
        p[I_DT] = cfg.init_dist_torque_nm ** 2
        p[I_DG] = cfg.init_grs_drift_rad ** 2
        self.P = np.diag(p)
        self.initialised = True

    def _set_attitude(self, q) -> None:
        self.x1[QUAT] = q

    def _restart_cov(self, idx, var) -> None:
        """Error states ``idx`` given the variances ``var`` again, uncorrelated with the rest."""
        idx = np.arange(N_ERR)[idx]          # a slice too: P[idx, idx] is then the diagonal
        self.P[idx, :] = 0.0
        self.P[:, idx] = 0.0
        self.P[idx, idx] = var

    def _reopen_attitude(self) -> None:
        """The attitude and rate errors given their initial covariance again."""
        cfg = self.cfg
        self._restart_cov(I_QV, np.full(3, (cfg.init_att_rad / 2.0) ** 2))
        self._restart_cov(I_W, np.full(3, cfg.init_rate_radps ** 2))
        self._vel_jac = None

    def reset_attitude(self, q_meas) -> None:
        """Re-initialise the attitude from a star tracker sample: the quaternion set, the
        attitude and rate errors given their initial covariance, uncorrelated with the rest
        (the TM, MOSA2 and uncertainty states are kept)."""
        self._set_attitude(Q.normalize(q_meas))
        self._reopen_attitude()

    def reset_test_masses(self, tm_pose, sigma_vel: float) -> None:
        """Re-initialise the test masses' states from a GRS readout: poses set (readout
        variance), relative rates kept with an uncertainty ``sigma_vel`` (the wrench that
        acted gave them an unknown rate: the readout's next samples measure it), both
        uncorrelated with the rest. A test mass whose rows are NaN (its channel out) keeps
        its states."""
        tm_pose = np.asarray(tm_pose, float)
        var = self.r_diag[:6]                   # a test mass's readout variances
        for i in (0, 1):
            pose = tm_pose[6 * i:6 * i + 6]
            if np.isnan(pose).any():
                continue
            rows = np.arange(6 * i, 6 * i + 6)
            self.x1[rows] = pose
            self.x1[rows[3:]] -= self.xd[6 + 3 * i:9 + 3 * i]    # the angle readout's drift
            self._restart_cov(rows, var)
            self._restart_cov(rows + I_VIM.start, np.full(6, sigma_vel ** 2))
        self._vel_jac = None

    def accommodate(self, tm_pose) -> None:
        """An unmodelled wrench (a thruster fault) has acted until the FDIR removed it: the
        test masses restarted from the readout (those it has: ``tm_pose`` NaN rows or None
        keep theirs) with their rates uncertain by ``accommodation.tm_velocity``, and the
        attitude and rate given their initial uncertainty again (estimates kept), so that the
        sensors pull back what the wrench moved; the filter's own confidence in its rates
        would take minutes."""
        if tm_pose is not None:
            self.reset_test_masses(tm_pose, self.cfg.accommodate_tm_vel)
        self._reopen_attitude()

    @property
    def q(self) -> np.ndarray:
        return self.x1[QUAT]

    @property
    def force_b_n(self) -> np.ndarray:
        """Estimated unknown force on the platform, frame b [N]."""
        return self.xd[0:3]

    @property
    def torque_b_nm(self) -> np.ndarray:
        """Estimated unknown torque on the platform, frame b [N m]."""
        return self.xd[3:6]

    # ------------------------------------------------------------------ matrices
    def matrices(self, minv, omega, omega_dot=None, alpha_dot=0.0, alpha_ddot=0.0,
                 vel_jac=None):
        """F (44 x 44) and G (44 x 19) of eq 29 at the current estimate.

        Beyond the paper's blocks (kinematics, -[omega x] on dq_v, the stiffness Omega through
        the inverse inertia) the TM rows get the rotating-housing terms that depend on the
        TM's own offset and rate: -R'([W_dot x] + [W x]^2) R on its position and the
        Coriolis -2 R'[W x] R on its velocity, -R'[W x] R on its angular rate (R: housing to
        body; W the housing's angular velocity: omega for TM1, omega + alpha_dot z for TM2 in
        the turning MOSA2). They are ~1e-9 and ~1e-7 1/s in science mode, but they are the
        Jacobian (tests compare). The unknown force and torque enter the speeds' rows as
        generalised forces on V_b and W_b through the inverse inertia; the random walks have
        no dynamics of their own."""
        F = np.zeros((N_ERR, N_ERR))
        F[I_XIM, I_VIM] = np.eye(12)
        F[I_QV, I_QV] = -self.ATT_COUPLING * Q.skew(omega)
        F[I_QV, I_W] = 0.5 * np.eye(3)
        F[I_ALPHA, I_WA] = 1.0
        mi = minv[SPEEDS16]
        F[16:32, 0:12] = mi @ self._kx
        wd = np.zeros(3) if omega_dot is None else np.asarray(omega_dot)
        ez = np.array([0.0, 0.0, 1.0])
        w2 = omega + alpha_dot * ez
        w2d = wd + alpha_ddot * ez + alpha_dot * Q.cross3(omega, ez)
        for r, rows, w, wdot in ((self._r1, slice(16, 19), omega, wd),
                                 (self._r2, slice(22, 25), w2, w2d)):
            pos = slice(rows.start - 16, rows.stop - 16)
            wx = Q.skew(w)
            F[rows, pos] += -r.T @ (Q.skew(wdot) + wx @ wx) @ r
        if vel_jac is not None:
            F[16:32, 16:32] = vel_jac
        F[16:32, 32:38] = mi[:, 12:18]
        G = np.zeros((N_ERR, N_VEL))
        G[16:32] = mi
        return F, G

    def velocity_jacobian(self, x1, x2, ext, minv, acc0) -> np.ndarray:
        """d(accelerations)/d(speeds) of the model (16 x 16), central differences with steps
        far below the rates (the centripetal terms are quadratic in them)."""
        J = np.zeros((16, 16))
        for j, i in enumerate(SPEEDS16):
            h = 1e-12 if i < 12 else 1e-10
            yp, ym = x2.copy(), x2.copy()
            yp[i] += h
            ym[i] -= h
            J[:, j] = (self.model.accel(x1, yp, ext, minv) - self.model.accel(x1, ym, ext, minv)) / (2 * h)
        return J

    # ------------------------------------------------------------------ prediction
    def predict(self, cmd: Command | None, r_i: np.ndarray) -> None:
        dt = self.dt
        x1, x2 = self.x1, self.x2
        x2[VB] = 0.0
        x1[DELTA] = 0.0
        minv = self.model.minv(x1.copy())
        if cmd is None:
            cmd = Command()
        f_srp_n, t_srp_nm = self.model.srp(x1[QUAT], r_i)
        xd = self.xd
        ext = {'f_b_n': np.asarray(cmd.f_thr_b_n) + f_srp_n + xd[0:3],
               't_b_nm': np.asarray(cmd.t_thr_b_nm) + t_srp_nm + xd[3:6],
               'f_tm_n': np.asarray(cmd.f_tm_n), 't_tm_nm': np.asarray(cmd.t_tm_nm),
               't_mosa2_nm': float(cmd.t_mosa2_nm)}
        acc = self.model.accel(x1, x2, ext, minv)             # 16
        self._r2 = rz_t2(x1[ALPHA])
        if self._vel_jac is None or self._n_pred % self.vel_jacobian_every == 0:
            self._vel_jac = self.velocity_jacobian(x1, x2, ext, minv, acc)
        self._n_pred += 1
        # F, G of eq 29 at the estimate before it moves (the compiled form of self.matrices)
        jac_args = (np.ascontiguousarray(minv[SPEEDS16]), self._kx, x2[WB].copy(),
                    acc[12:15].copy(), float(x2[WA]), float(acc[15]), self._r1,
                    np.ascontiguousarray(self._r2), self._vel_jac)
        self._jac_args = jac_args
        # nominal state: constant acceleration over the step
        v0 = x2[SPEEDS16].copy()
        v1 = v0 + acc * dt
        x1[:12] += v0[:12] * dt + 0.5 * acc[:12] * dt * dt
        x1[ALPHA] += v0[15] * dt + 0.5 * acc[15] * dt * dt
        self._propagate_attitude(v0[12:15], v1[12:15], acc[12:15], dt)
        x2[SPEEDS16] = v1
        # covariance (eq 38); the noise sources depend on the attitude only through the solar
        # pressure direction: refreshed every noise_every steps
        if self._qk is None or (self._n_pred - 1) % self.noise_every == 0:
            self._qk = self.model.noise_psd(x1[QUAT], r_i) / (2.0 * dt)   # per-step variance (ZOH)
        self.P = J.predict_cov(self.P, *jac_args, self._qk, dt, self._q_direct,
                               self.ATT_COUPLING)

    def step_matrices(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(F_step, N) of the last prediction, P -> F_step P F_step' + N (eq 38; N the
        noise terms Gs Qk Gs' + diag(q_direct)), from the same compiled arithmetic; None before
        the first. For the evaluation's model of the filter's own error dynamics
        (gw_navigation.evaluation.nees_model), not used in flight."""
        args = getattr(self, '_jac_args', None)
        if args is None:
            return None
        F, _ = J.jacobians(*args, self.ATT_COUPLING)
        fs = np.eye(N_ERR) + F * self.dt + (0.5 * self.dt * self.dt) * (F @ F)
        noise = J.predict_cov(np.zeros((N_ERR, N_ERR)), *args, self._qk, self.dt,
                              self._q_direct, self.ATT_COUPLING)
        return fs, noise

    def _propagate_attitude(self, w0, w1, wdot, dt) -> None:
        x1 = self.x1
        w_mid = 0.5 * (w0 + w1)
        x1[QUAT] = Q.normalize(Q.mul(x1[QUAT], Q.from_rotvec(w_mid * dt)))

    # ------------------------------------------------------------------ update
    def _attitude_innovation(self, q_meas) -> np.ndarray:
        dq = Q.mul(Q.conj(self.x1[QUAT]), q_meas)
        return (dq if dq[0] >= 0 else -dq)[1:]

    def _attitude_reset(self, dq_v) -> None:
        x1 = self.x1
        x1[QUAT] = Q.normalize(Q.mul(x1[QUAT], np.array([1.0, dq_v[0], dq_v[1], dq_v[2]])))

    def _rows(self, names: tuple) -> tuple:
        """(H rows, measurement variances) of a sensor subset (cached)."""
        hit = self._h_cache.get(names)
        if hit is None:
            idx = np.concatenate([SENSOR_ROWS[n] for n in names])
            hit = self._h_cache[names] = (np.ascontiguousarray(H_FULL[idx]), self.r_diag[idx].copy())
        return hit

    def update(self, tm_pose=None, q_meas=None, alpha_meas=None) -> dict:
        """Fuse whichever measurements are given; returns what was rejected and why."""
        x1 = self.x1
        P = self.P
        sensors = []                                   # (name, innovation)
        if tm_pose is not None:
            e = np.asarray(tm_pose, float) - x1[:12]
            e[GRS_ANGLE_ROWS] -= self.xd[6:12]
            if not np.isnan(e).any():
                sensors.append(('grs', e))
            elif not np.isnan(e[0:6]).any():      # one test mass's channel out: the other's
                sensors.append(('grs_tm1', e[0:6]))
            elif not np.isnan(e[6:12]).any():
                sensors.append(('grs_tm2', e[6:12]))
        if q_meas is not None:
            sensors.append(('star_tracker', self._attitude_innovation(q_meas)))
        if alpha_meas is not None:
            sensors.append(('mosa_angle', np.array([alpha_meas - x1[ALPHA]])))
        rejected = {}
        kept = []

        def gate(name, e):
            h, r = self._rows((name,))
            d2 = self._guard(J.gate_d2, P, h, r, e)
            n = len(e)
            return None if d2 <= self.cfg.gate_chi2 * n else \
                f'innovation {math.sqrt(d2 / n):.1f} sigma beyond the gate'

        for name, e in sensors:                        # gate each sensor on its own innovation
            why = gate(name, e)
            if why is not None and name == 'grs':
                # the whole readout refused: each test mass's channel on its own (one whose
                # estimate has drifted must not take the other's good samples with it)
                parts = [(f'grs_tm{i + 1}', e[6 * i:6 * i + 6]) for i in (0, 1)]
                whys = [gate(n_, e_) for n_, e_ in parts]
                if sum(w is None for w in whys) == 1:      # one channel is the culprit
                    for (n_, e_), w in zip(parts, whys):
                        if w is None:
                            kept.append((n_, e_))
                        else:
                            self.rejected[n_] = self.rejected.get(n_, 0) + 1
                            rejected[n_] = w
                    continue
            if why is not None:
                self.rejected[name] = self.rejected.get(name, 0) + 1
                rejected[name] = why
            else:
                kept.append((name, e))
        if not kept:
            return rejected
        # H = the measured rows of eq 36 (with the drift); gain, state correction and
        # Joseph-form covariance (eqs 39-41) in mekf_jit.kalman_update
        h, r = self._rows(tuple(n for n, _ in kept))
        z = np.concatenate([e for _, e in kept])
        self.P, dx = self._guard(J.kalman_update, P, h, z, r)
        if self.cfg.st_noise_prior_samples > 0:
            for name, e in kept:
                if name == 'star_tracker':
                    self._learn_star_tracker_noise(e, P)
        # reset (eqs 42-43)
        x1[:12] += dx[0:12]
        x1[ALPHA] += dx[15]
        self.x2[SPEEDS16] += dx[16:32]
        self.xd += dx[32:44]
        self._attitude_reset(dx[12:15])
        return rejected

    def _learn_star_tracker_noise(self, e, p_prior) -> None:
        """The star tracker's noise from its fused innovations (covariance matching):
        E[e e'] = H P- H' + R on its rows, so each axis sample gives e_i^2 - P-_ii of R; the
        running mean of those, with the datasheet's variance counted as
        ``st_noise_prior_samples`` samples, is the variance the next updates and the gate use
        (the sample is not used for its own update). Kept within 1/4-4x the datasheet's."""
        self._st_sum += float(e @ e) - float(p_prior[12, 12] + p_prior[13, 13] + p_prior[14, 14])
        self._st_n += 3
        n0 = self.cfg.st_noise_prior_samples
        r = (n0 * self._st_r0 + self._st_sum) / (n0 + self._st_n)
        self._set_star_tracker_variance(min(max(r, 0.25 * self._st_r0), 4.0 * self._st_r0))

    def _set_star_tracker_variance(self, r: float) -> None:
        self.r_diag[12:15] = r
        self._h_cache = {k: v for k, v in self._h_cache.items() if 'star_tracker' not in k}

    def use_datasheet_star_tracker_noise(self) -> None:
        """Weigh the star tracker with its datasheet's noise again (what it learnt, if it
        estimates it, forgotten; its running sums kept)."""
        self._set_star_tracker_variance(self._st_r0)

    def star_tracker_sigma_rad(self) -> float:
        """The per-axis star tracker sigma [rad of angle] the filter uses now: the datasheet's,
        or its estimate (``star_tracker_noise.prior_samples``)."""
        return 2.0 * math.sqrt(float(self.r_diag[12]))

    def _guard(self, fn, *args):
        """A compiled solve refuses non-finite input (LinAlgError, where numpy would let the
        NaN through): a state that went non-finite is reported as such, as before."""
        try:
            return fn(*args)
        except np.linalg.LinAlgError:
            if not self.state_ok():
                raise FloatingPointError('MEKF state became non-finite') from None
            raise

    # ------------------------------------------------------------------ outputs
    def attitude_cov_rad2(self) -> np.ndarray:
        """Covariance of the attitude error angle (2 dq_v) [rad^2], 3 x 3."""
        return 4.0 * self.P[I_QV, I_QV]

    def state_ok(self) -> bool:
        # a finite sum means every element is finite (one pass over each array); only a
        # non-finite sum (a NaN / inf, or an overflow of finite values) needs the full check
        if math.isfinite(float(self.x1.sum()) + float(self.x2.sum()) + float(self.P.sum())
                         + float(self.xd.sum())):
            return True
        return bool(np.isfinite(self.x1).all() and np.isfinite(self.x2).all() and
                    np.isfinite(self.P).all() and np.isfinite(self.xd).all())


class SmallAngleFilter(Mekf):
    """The filter of the paper's ref. [12]: everything as :class:`Mekf` (the same model,
    knowledge, sensors, uncertainty states and tuning) but the attitude, kept as small angles
    theta about a fixed attitude q0 (the desired attitude at the start): q = q0 (x) [1, theta/2]
    normalised, theta' = omega (no -[omega x] coupling: additive small-angle kinematics), and
    the star tracker read through the pseudo-linear map theta_m = 2 vec(q0* (x) q_m), so the
    innovation is theta_m/2 - theta/2 and the correction additive. Exact near q0 only: far
    from it (large angles, or the constellation's slow turn over a long run) the map and the
    kinematics are wrong, the rest is the MEKF's."""
    ATT_COUPLING = 0.0

    def __init__(self, model, cfg, dt_s, q0=None):
        super().__init__(model, cfg, dt_s)
        self.q0 = None if q0 is None else Q.normalize(np.asarray(q0, dtype=float))

    def _set_attitude(self, q) -> None:
        if self.q0 is None:
            self.q0 = q.copy()
        z = Q.mul(Q.conj(self.q0), q)
        self.theta = 2.0 * (z if z[0] >= 0 else -z)[1:]
        self._quat_from_theta()

    def _quat_from_theta(self) -> None:
        th = self.theta
        self.x1[QUAT] = Q.normalize(Q.mul(self.q0, np.array([1.0, 0.5 * th[0], 0.5 * th[1],
                                                               0.5 * th[2]])))

    def _propagate_attitude(self, w0, w1, wdot, dt) -> None:
        self.theta = self.theta + w0 * dt + 0.5 * wdot * dt * dt
        self._quat_from_theta()

    def _attitude_innovation(self, q_meas) -> np.ndarray:
        z = Q.mul(Q.conj(self.q0), q_meas)
        return (z if z[0] >= 0 else -z)[1:] - 0.5 * self.theta

    def _attitude_reset(self, dq_v) -> None:
        self.theta = self.theta + 2.0 * np.asarray(dq_v)
        self._quat_from_theta()


__all__ = ['Mekf', 'SmallAngleFilter', 'MekfConfig', 'SpacecraftModel', 'N_ERR', 'R1', 'R2',
           'PHI1', 'PHI2']
