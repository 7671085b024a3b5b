"""Spacecraft plant core (no middleware): the 19-DoF coupled dynamics of the reference paper
(eqs 1-3) with Basilisk-style ``reset`` / ``step``.

Bodies: the SC platform (with MOSA1, fixed), MOSA2 (a rigid body turning about z_b on a
pivot, its centre of mass off the pivot, so that its rotation moves the system's centre of
mass and changes its inertia), and the two test masses TM1 (in MOSA1's housing) and TM2 (in
MOSA2's housing).

Generalised coordinates x1 (20) and speeds x2 (19), in the paper's order::

    x1 = [r1, phi1, r2, phi2 (TM poses relative to their housings, housing frames),
          delta_i (platform CoM offset from the free-fall ephemeris trajectory, frame i),
          q_bi, alpha_mosa2]
    x2 = [v1, w1, v2, w2 (their rates), V_b (platform CoM velocity, frame b),
          omega_b, omega_mosa2]

All motion is written in the freely falling, non-rotating frame that follows the orbit
ephemeris (the Sun's and planets' gravity acts alike on every body and cancels; what remains
is the non-gravitational forces plus the TM-housing coupling stiffness, which also carries
the gravity gradient). The position published for the SC is the ephemeris plus delta_i.
Heliocentric positions (1e11 m) are never added to nanometre TM displacements, which keep
full precision.

Dynamics by Kane's method: with the partial velocities P_v,k (3x19) and partial angular
velocities P_w,k of the four bodies (all in b coordinates), the inertia matrix is
M = sum_k m_k P_v,k' P_v,k + P_w,k' J_k P_w,k and

    M x2' = sum_k P_v,k' (F_k - m_k a0_k) + P_w,k' (T_k - J_k W0_k - W_k x J_k W_k)

(a0, W0: the accelerations at x2' = 0, i.e. centripetal/Coriolis terms). Forces between a TM
and its housing (electrostatic actuation and the coupling stiffness, the paper's Omega) act
on both; their partial velocities cancel on every speed but the TM's relative ones, which is
why the paper's B matrix feeds them straight into the TM rows. M is evaluated once per step
(it depends on alpha and on the nanometre TM offsets only): it is held over a step while they
barely move (recomputed when they have moved enough to change it by ~1e-8 relative), and
evaluated at every RK4 stage while MOSA2 turns or a TM moves fast and the step is integrated with classical RK4; the quaternion is renormalised.

Disturbances (all from the run seed, per spacecraft): solar radiation pressure with a
fluctuating intensity (force and torque through a centre-of-pressure offset), thruster force
noise per thruster, GRS actuation force/torque noise, MOSA2 drive torque noise. Thruster
commands are quantised to the thruster resolution; a thruster commanded exactly 0 is off (its
valve closed: the on-board FDIR switches off a thruster it isolated). The thruster faults of
the run's schedule (``Plant.thruster_faults``, set by the plant module for each step) change
what the struck thrusters deliver (per-thruster commands only: a wrench-only command with
faults active is refused); its PAAM faults (``Plant.paam_faults``) hold a bench's mechanism
at the fault's angles whatever it is commanded. The PAAM otherwise sits at the angles
commanded for the step (its settling, milliseconds, is far inside a step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.constants import AU_M, C_MPS
from gw_dynamics.framework.params import ConfigError, get_bool, get_float, get_vector
from gw_dynamics.framework.seeds import stream
from gw_dynamics.models import geometry as G
from gw_dynamics.models.plant import jit as plant_jit

N_POS, N_VEL = 20, 19
# index slices of x2 (speeds) and x1 (coordinates)
V1, W1, V2, W2, VB, WB, WA = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12),
                              slice(12, 15), slice(15, 18), 18)
R1, PHI1, R2, PHI2, DELTA, QUAT, ALPHA = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12),
                                          slice(12, 15), slice(15, 19), 19)
EZ = np.array([0.0, 0.0, 1.0])
SOLAR_FLUX_1AU_W_M2 = 1361.0          # total solar irradiance (Kopp & Lean 2011)


def _bools(p, name, n):
    v = p.get('plant', {}).get('initial', {}).get('laser_on', [True] * n) if name.endswith('laser_on') else None
    if not isinstance(v, (list, tuple)) or len(v) != n or not all(isinstance(x, bool) for x in v):
        raise ConfigError(f'parameter {name} must be a list of {n} booleans, got {v!r}')
    return tuple(v)


def _vec(p, name, n=3):
    return np.array(get_vector(p, name, n))


def _moved(r, r0, tol: float) -> bool:
    """np.max(np.abs(r - r0)) > tol on lists of floats (the same IEEE differences; a NaN
    difference makes np.max NaN, and the comparison false)."""
    d = [abs(x - y) for x, y in zip(r, r0)]
    return max(d) > tol and all(v == v for v in d)


@dataclass
class Command:
    """Actuator command applied over one step (names as in gw_msgs/ActuatorCommand)."""
    f_tm_n: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))    # housing frames
    t_tm_nm: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    thrust_n: np.ndarray | None = None       # per thruster; None: ideal net f/t below
    f_thr_b_n: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t_thr_b_nm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t_mosa2_nm: float = 0.0
    paam_rad: np.ndarray = field(default_factory=lambda: np.zeros(4))
    laser_on: tuple = (True, True)

    @classmethod
    def from_record(cls, rec) -> 'Command':
        """From a gw_msgs/ActuatorCommand record (values copied, not validated)."""
        # the record's float64 fields copied (aligned, contiguous) row by row: the same values
        # as np.array([...], dtype=float), with fewer temporaries
        f_tm = np.empty((2, 3))
        f_tm[0], f_tm[1] = rec['f_tm1_n'], rec['f_tm2_n']
        t_tm = np.empty((2, 3))
        t_tm[0], t_tm[1] = rec['t_tm1_nm'], rec['t_tm2_nm']
        on = rec['laser_on'].tolist()
        return cls(f_tm_n=f_tm, t_tm_nm=t_tm,
                   thrust_n=rec['thrust_n'].astype(float),
                   f_thr_b_n=rec['f_thr_b_n'].astype(float),
                   t_thr_b_nm=rec['t_thr_b_nm'].astype(float),
                   t_mosa2_nm=float(rec['t_mosa2_nm']),
                   paam_rad=rec['paam_rad'].astype(float),
                   laser_on=(bool(on[0]), bool(on[1])))


@dataclass
class PlantParams:
    m_platform_kg: float
    j_platform_b: np.ndarray            # 3x3, about the platform CoM, frame b
    m_mosa2_kg: float
    j_mosa2_t2: np.ndarray              # 3x3, about MOSA2's CoM, frame T2
    pivot_b_m: np.ndarray               # MOSA2 pivot, frame b
    mosa2_com_t2_m: np.ndarray          # MOSA2 CoM from the pivot, frame T2
    housing1_b_m: np.ndarray            # TM1 housing centre, frame b
    housing2_t2_m: np.ndarray           # TM2 housing centre from the pivot, frame T2
    m_tm_kg: float
    j_tm_kgm2: float                    # TM inertia (a cube: isotropic)
    stiffness_pos_s2: np.ndarray        # per axis, TM-housing coupling (omega^2: F = -m k r)
    stiffness_ang_s2: np.ndarray        # per axis (T = -J k phi)
    thr_pos_b_m: np.ndarray             # (n, 3), from the platform CoM
    thr_dir_b: np.ndarray               # (n, 3) unit force directions on the SC (as mounted)
    thr_min_n: float
    thr_max_n: float
    thr_resolution_n: float
    thr_noise_asd_n: float
    grs_force_noise_asd_n: float
    grs_torque_noise_asd_nm: float
    grs_force_max_n: float
    grs_torque_max_nm: float
    mosa_torque_max_nm: float
    mosa_torque_noise_asd_nm: float
    paam_range_rad: float
    srp_area_m2: float
    srp_reflectivity: float
    srp_cop_b_m: np.ndarray
    srp_noise_asd_rel: float
    laser_power_w: float
    init_att_error_rad: np.ndarray
    init_rate_b_radps: np.ndarray
    init_alpha_mosa2_rad: float
    init_tm_offset_m: np.ndarray        # (2, 3)
    init_tm_angle_rad: np.ndarray       # (2, 3)
    init_laser_on: tuple = (True, True)
    noise: bool = True
    thr_gain: np.ndarray | None = None  # (n,) delivered / commanded thrust (None: 1)

    @classmethod
    def from_params(cls, p: dict, root: str = '') -> 'PlantParams':
        """The plant's constants from nested parameters: the truth (``spacecraft.*``,
        ``payload.*``, the initial state ``plant.initial.*``), or with ``root='onboard'`` the
        flight software's knowledge of the same quantities (``onboard.spacecraft.*``,
        ``onboard.payload.*``; a model has no initial state and no noise of its own)."""
        r = f'{root}.' if root else ''

        def pos(name):
            return get_float(p, r + name, positive=True)
        j = _vec(p, r + 'spacecraft.inertia_diag_kgm2')
        jm = _vec(p, r + 'spacecraft.mosa2.inertia_diag_kgm2')
        if np.any(j <= 0) or np.any(jm <= 0):
            raise ConfigError('inertias must be positive')
        jxy, jxz, jyz = _vec(p, r + 'spacecraft.inertia_products_kgm2')
        jp = np.array([[j[0], jxy, jxz], [jxy, j[1], jyz], [jxz, jyz, j[2]]])
        ev = np.linalg.eigvalsh(jp)
        if ev.min() <= 0 or 2 * ev.max() > ev.sum() * (1 + 1e-12):
            raise ConfigError(f'{r}spacecraft inertia {jp.tolist()} kg m^2 is not a rigid body\'s '
                              f'(principal moments {ev.tolist()}: positive, each at most the sum '
                              'of the other two)')
        # every body-fixed point is given from the design's CoM; the true CoM is com_offset away
        com = _vec(p, r + 'spacecraft.com_offset_b_m')
        n_thr = len(get_vector(p, r + 'spacecraft.thrusters.positions_b_m')) // 3
        tp = np.array(get_vector(p, r + 'spacecraft.thrusters.positions_b_m', 3 * n_thr)).reshape(n_thr, 3)
        td = np.array(get_vector(p, r + 'spacecraft.thrusters.directions_b', 3 * n_thr)).reshape(n_thr, 3)
        if np.any(np.linalg.norm(td, axis=1) == 0):
            raise ConfigError(f'{r}spacecraft.thrusters.directions_b has a zero direction')
        td = td / np.linalg.norm(td, axis=1)[:, None]
        mis = np.array(get_vector(p, r + 'spacecraft.thrusters.misalignment_rad', 3 * n_thr)).reshape(n_thr, 3)
        if np.any(mis):                  # each thruster's mounting error: a small rotation
            td = np.array([Q.dcm(Q.from_rotvec(m)) @ d for m, d in zip(mis, td)])
        gain = np.array(get_vector(p, r + 'spacecraft.thrusters.gain', n_thr))
        if np.any(gain <= 0):
            raise ConfigError(f'{r}spacecraft.thrusters.gain must be positive, got {gain.tolist()}')
        tmin = get_float(p, r + 'spacecraft.thrusters.min_n', min=0.0)
        tmax = get_float(p, r + 'spacecraft.thrusters.max_n', positive=True)
        if not tmax > tmin:
            raise ConfigError(f'{r}spacecraft.thrusters.max_n must exceed min_n')
        if root:
            init = dict(init_att_error_rad=np.zeros(3), init_rate_b_radps=np.zeros(3),
                        init_alpha_mosa2_rad=0.0, init_tm_offset_m=np.zeros((2, 3)),
                        init_tm_angle_rad=np.zeros((2, 3)), init_laser_on=(True, True), noise=False)
        else:
            init = dict(
                init_att_error_rad=_vec(p, 'plant.initial.attitude_error_rad'),
                init_rate_b_radps=_vec(p, 'plant.initial.rate_b_radps'),
                init_alpha_mosa2_rad=get_float(p, 'plant.initial.alpha_mosa2_rad', min=-0.05, max=0.05),
                init_tm_offset_m=np.array(get_vector(p, 'plant.initial.tm_offset_m', 6)).reshape(2, 3),
                init_tm_angle_rad=np.array(get_vector(p, 'plant.initial.tm_angle_rad', 6)).reshape(2, 3),
                init_laser_on=_bools(p, 'plant.initial.laser_on', 2),
                noise=get_bool(p, 'plant.noise', True))
        return cls(
            m_platform_kg=pos('spacecraft.mass_kg'),
            j_platform_b=jp,
            m_mosa2_kg=pos('spacecraft.mosa2.mass_kg'),
            j_mosa2_t2=np.diag(jm),
            pivot_b_m=_vec(p, r + 'spacecraft.mosa2.pivot_b_m') - com,
            mosa2_com_t2_m=_vec(p, r + 'spacecraft.mosa2.com_from_pivot_t2_m'),
            housing1_b_m=G.r_b_t(1) @ _vec(p, r + 'spacecraft.grs.housing1_t1_m') - com,
            housing2_t2_m=_vec(p, r + 'spacecraft.grs.housing2_from_pivot_t2_m'),
            m_tm_kg=pos('spacecraft.tm.mass_kg'),
            j_tm_kgm2=pos('spacecraft.tm.inertia_kgm2'),
            stiffness_pos_s2=_vec(p, r + 'spacecraft.tm.stiffness_position_s2'),
            stiffness_ang_s2=_vec(p, r + 'spacecraft.tm.stiffness_angle_s2'),
            thr_pos_b_m=tp - com, thr_dir_b=td, thr_min_n=tmin, thr_max_n=tmax,
            thr_gain=None if np.all(gain == 1.0) else gain,
            thr_resolution_n=get_float(p, r + 'spacecraft.thrusters.resolution_n', min=0.0),
            thr_noise_asd_n=get_float(p, r + 'spacecraft.thrusters.noise_asd_n', min=0.0),
            grs_force_noise_asd_n=get_float(p, r + 'spacecraft.grs.force_noise_asd_n', min=0.0),
            grs_torque_noise_asd_nm=get_float(p, r + 'spacecraft.grs.torque_noise_asd_nm', min=0.0),
            grs_force_max_n=pos('spacecraft.grs.force_max_n'),
            grs_torque_max_nm=pos('spacecraft.grs.torque_max_nm'),
            mosa_torque_max_nm=pos('spacecraft.mosa2.torque_max_nm'),
            mosa_torque_noise_asd_nm=get_float(p, r + 'spacecraft.mosa2.torque_noise_asd_nm', min=0.0),
            paam_range_rad=pos('payload.paam_range_rad'),
            srp_area_m2=get_float(p, r + 'spacecraft.srp.area_m2', min=0.0),
            srp_reflectivity=get_float(p, r + 'spacecraft.srp.reflectivity', min=0.0, max=1.0),
            srp_cop_b_m=_vec(p, r + 'spacecraft.srp.cop_offset_b_m') - com,
            srp_noise_asd_rel=get_float(p, r + 'spacecraft.srp.intensity_noise_asd_rel', min=0.0),
            laser_power_w=pos('payload.laser_power_w'),
            **init,
        )

    @property
    def thruster_matrix(self) -> np.ndarray:
        """6 x n: [net force; net torque about the platform CoM] per unit thrust."""
        f = self.thr_dir_b.T
        t = np.cross(self.thr_pos_b_m, self.thr_dir_b).T
        return np.vstack([f, t])


def model_params(p: dict, root: str = 'onboard') -> PlantParams:
    """The plant's equations' constants as the flight software knows them (its on-board
    parameters under ``root``): what an estimator's or controller's model evaluates the
    plant's equations with. Never the truth's parameters."""
    return PlantParams.from_params(p, root)


def srp_force(p: PlantParams, q_bi: np.ndarray, r_i: np.ndarray, scale: float = 1.0):
    """Mean solar radiation pressure force and torque (frame b) on a flat sun-facing area
    with reflectivity rho: F = S/c A (1 + rho) along Sun -> SC, times ``scale``."""
    if p.srp_area_m2 <= 0:
        return np.zeros(3), np.zeros(3)
    d = Q.norm3(r_i)
    flux = SOLAR_FLUX_1AU_W_M2 * (AU_M / d) ** 2 * scale
    u_b = Q.dcm(q_bi).T @ (r_i / d)
    f = flux / C_MPS * p.srp_area_m2 * (1.0 + p.srp_reflectivity) * u_b
    return f, Q.cross3(p.srp_cop_b_m, f)


class CommandError(ValueError):
    """An actuator command outside the actuators' range or not finite."""


class Plant:
    """Truth dynamics of one spacecraft."""

    def __init__(self, params: PlantParams, sc: int, ephemeris, seed: int, dt_s: float):
        self.p = params
        self.sc = sc
        self.eph = ephemeris
        self.seed = seed
        self.dt = dt_s
        fs = 1.0 / dt_s
        s = math.sqrt(fs / 2.0)
        self._sig_thr = params.thr_noise_asd_n * s
        self._sig_grs_f = params.grs_force_noise_asd_n * s
        self._sig_grs_t = params.grs_torque_noise_asd_nm * s
        self._sig_mosa = params.mosa_torque_noise_asd_nm * s
        self._sig_srp = params.srp_noise_asd_rel * s
        self._bthr = params.thruster_matrix
        self._r_t1 = G.r_b_t(1)
        self._j_tm = params.j_tm_kgm2
        self._m_tm = params.m_tm_kg
        self._kp = params.stiffness_pos_s2
        self._ka = params.stiffness_ang_s2
        # scalar copies for _rhs
        self._kpl, self._kal = params.stiffness_pos_s2.tolist(), params.stiffness_ang_s2.tolist()
        self._c1, self._s1 = math.cos(G.MOSA1_ANGLE_RAD), math.sin(G.MOSA1_ANGLE_RAD)
        self._mp, self._mm = params.m_platform_kg, params.m_mosa2_kg
        self._pivot = params.pivot_b_m.tolist()
        self._com = params.mosa2_com_t2_m.tolist()
        self._h1 = params.housing1_b_m.tolist()
        self._h2 = params.housing2_t2_m.tolist()
        self._jp = params.j_platform_b.tolist()
        self._jm = np.diag(params.j_mosa2_t2).tolist()
        if np.count_nonzero(params.j_mosa2_t2 - np.diag(np.diag(params.j_mosa2_t2))):
            raise ConfigError('the plant takes a diagonal MOSA2 inertia (principal axes along T2)')
        self._m_cache = None
        self._cmd_lim: dict[bool, tuple] = {}
        self._cp = plant_jit.pack_constants(params, G.MOSA1_ANGLE_RAD, G.MOSA2_NOMINAL_RAD)
        self._j_pivot = params.j_mosa2_t2[2, 2] + params.m_mosa2_kg * float(
            params.mosa2_com_t2_m[0] ** 2 + params.mosa2_com_t2_m[1] ** 2)
        self._eye19 = np.eye(N_VEL)
        # constant parts of the stacked partial velocities (see mass_matrix)
        pv = np.zeros((12, N_VEL))
        pw = np.zeros((12, N_VEL))
        for row in (0, 3, 6, 9):
            pv[row:row + 3, VB] = np.eye(3)
            pw[row:row + 3, WB] = np.eye(3)
        pv[6:9, V1] = self._r_t1
        pw[6:9, W1] = self._r_t1
        pw[3:6, WA] = EZ
        pw[9:12, WA] = EZ
        self._pv_template, self._pw_template = pv, pw
        self._mass_weights = np.repeat([params.m_platform_kg, params.m_mosa2_kg, params.m_tm_kg,
                                        params.m_tm_kg], 3)
        jb = np.zeros((12, 12))
        jb[0:3, 0:3] = params.j_platform_b
        jb[6:9, 6:9] = params.j_tm_kgm2 * np.eye(3)
        jb[9:12, 9:12] = params.j_tm_kgm2 * np.eye(3)
        self._j_template = jb

    # ------------------------------------------------------------------ state
    def reset(self, t0_s: float, q_bi0: np.ndarray) -> None:
        p = self.p
        self.t_s = float(t0_s)
        x1 = np.zeros(N_POS)
        x2 = np.zeros(N_VEL)
        x1[R1] = p.init_tm_offset_m[0]
        x1[PHI1] = p.init_tm_angle_rad[0]
        x1[R2] = p.init_tm_offset_m[1]
        x1[PHI2] = p.init_tm_angle_rad[1]
        x1[QUAT] = Q.normalize(Q.mul(q_bi0, Q.from_rotvec(p.init_att_error_rad)))
        x1[ALPHA] = p.init_alpha_mosa2_rad
        x2[WB] = p.init_rate_b_radps
        self.x1, self.x2 = x1, x2
        self.paam = np.zeros(4)
        self.laser_on = list(p.init_laser_on)
        self.rng_srp = stream(self.seed, self.sc, 'srp')
        self.rng_thr = stream(self.seed, self.sc, 'thrusters')
        self.rng_grs = stream(self.seed, self.sc, 'grs_actuation')
        self.rng_mosa = stream(self.seed, self.sc, 'mosa_actuation')
        self.thruster_faults = ()       # the schedule's thruster faults active over the step
        self.paam_faults = ()           # the schedule's PAAM faults active over the step
        self.last = {'f_srp_b_n': np.zeros(3), 't_srp_b_nm': np.zeros(3),
                     'f_thr_b_n': np.zeros(3), 't_thr_b_nm': np.zeros(3)}

    @property
    def q_bi(self) -> np.ndarray:
        return self.x1[QUAT]

    @property
    def omega_b(self) -> np.ndarray:
        return self.x2[WB]

    @property
    def alpha(self) -> float:
        return float(self.x1[ALPHA])

    @property
    def omega_alpha(self) -> float:
        return float(self.x2[WA])

    def tm_state(self, i: int):
        """(r_h_m, phi_h_rad, v_h_mps, omega_h_radps) of TM i (0 or 1)."""
        a = 6 * i
        return (self.x1[a:a + 3], self.x1[a + 3:a + 6], self.x2[a:a + 3], self.x2[a + 3:a + 6])

    # ------------------------------------------------------------------ kinematics
    def _bodies(self, x1, x2):
        """Per-body geometry at (x1, x2): positions (b), partial velocity matrices, inertias."""
        p = self.p
        a = x1[ALPHA]
        r2m = G.rz(G.MOSA2_NOMINAL_RAD + a)          # R_bT2
        r1 = x1[R1]
        r2 = x1[R2]
        s_m = p.pivot_b_m + r2m @ p.mosa2_com_t2_m
        e2 = r2m @ (p.housing2_t2_m + r2)
        s1 = p.housing1_b_m + self._r_t1 @ r1
        s2 = p.pivot_b_m + e2
        return r2m, s_m, e2, s1, s2

    def mass_matrix(self, x1) -> np.ndarray:
        """M(x1) (compiled; the readable form is gw_dynamics/test/plant_reference.py)."""
        return plant_jit.mass_matrix(np.ascontiguousarray(x1, dtype=float), self._cp)

    def derivatives(self, x1, x2, minv, ext):
        """(dx1, dx2) at (x1, x2) for the generalised forces ``ext`` (f_b_n, t_b_nm, f_tm_n,
        t_tm_nm, t_mosa2_nm) with the inverse mass matrix ``minv`` (None: computed at x1): the plant's
        equations for a model (the estimator's) as well as for the truth."""
        if minv is None:
            minv = plant_jit.inverse(self.mass_matrix(x1))
        return plant_jit.deriv(np.ascontiguousarray(x1, dtype=float),
                               np.ascontiguousarray(x2, dtype=float), minv, self._ext(ext), self._cp)

    def _ext(self, ext) -> np.ndarray:
        e = np.empty(19)
        e[0:3] = ext['f_b_n']
        e[3:6] = ext['t_b_nm']
        e[6:12] = np.asarray(ext['f_tm_n']).ravel()
        e[12:18] = np.asarray(ext['t_tm_nm']).ravel()
        e[18] = ext['t_mosa2_nm']
        return e

    def check_command(self, cmd: Command) -> None:
        """Raise CommandError if a value is not finite or outside an actuator's range."""
        # fast path: every value in one vector, every limit in one comparison (NaN fails
        # it); the slow path below finds what is wrong and says so
        try:
            parts = [np.ravel(cmd.f_tm_n), np.ravel(cmd.t_tm_nm), np.ravel(cmd.f_thr_b_n),
                     np.ravel(cmd.t_thr_b_nm), np.ravel(cmd.paam_rad), np.ravel(cmd.t_mosa2_nm)]
            if cmd.thrust_n is not None:
                parts.append(np.ravel(cmd.thrust_n))
            lim = self._cmd_limits(cmd.thrust_n is not None)
            if tuple(a.size for a in parts) == lim[2]:
                v = np.concatenate(parts).astype(float, copy=False)
                if (np.abs(v - lim[0]) <= lim[1]).all():
                    return
        except (TypeError, ValueError):
            pass
        self._check_command_slow(cmd)

    def _cmd_limits(self, with_thrust: bool):
        """(centre, half width) of every value's valid range in check_command's order, and
        the expected size of each part."""
        key = bool(with_thrust)
        if key not in self._cmd_lim:
            p = self.p
            tol = 1e-12
            inf = np.finfo(float).max       # any finite value (inf and NaN fail)
            c = [np.zeros(6), np.zeros(6), np.zeros(3), np.zeros(3), np.zeros(4), np.zeros(1)]
            w = [np.full(6, p.grs_force_max_n * (1 + 1e-9)),
                 np.full(6, p.grs_torque_max_nm * (1 + 1e-9)), np.full(3, inf), np.full(3, inf),
                 np.full(4, p.paam_range_rad * (1 + 1e-9)),
                 np.full(1, p.mosa_torque_max_nm * (1 + 1e-9))]
            if key:
                n = len(p.thr_dir_b)
                c.append(np.full(n, 0.5 * (p.thr_min_n + p.thr_max_n)))
                # half width shrunk by a few ulps so that the fast path never accepts what
                # the slow path's [min - tol, max + tol] test refuses
                w.append(np.full(n, 0.5 * (p.thr_max_n - p.thr_min_n) + tol * (1 - 1e-6)))
            self._cmd_lim[key] = (np.concatenate(c), np.concatenate(w), tuple(a.size for a in c))
        return self._cmd_lim[key]

    def _check_command_slow(self, cmd: Command) -> None:
        p = self.p
        tol = 1e-12
        vals = {'f_tm_n': cmd.f_tm_n, 't_tm_nm': cmd.t_tm_nm, 'f_thr_b_n': cmd.f_thr_b_n,
                't_thr_b_nm': cmd.t_thr_b_nm, 't_mosa2_nm': cmd.t_mosa2_nm, 'paam_rad': cmd.paam_rad}
        if cmd.thrust_n is not None:
            vals['thrust_n'] = cmd.thrust_n
        for n, v in vals.items():
            if not np.isfinite(v).all():
                raise CommandError(f'{n} is not finite: {np.asarray(v).tolist()}')
        if cmd.thrust_n is not None:
            t = np.asarray(cmd.thrust_n)
            if t.shape != (len(p.thr_dir_b),):
                raise CommandError(f'thrust_n must have {len(p.thr_dir_b)} elements')
            bad = np.where(((t < p.thr_min_n - tol) | (t > p.thr_max_n + tol)) & (t != 0.0))[0]
            if len(bad):
                raise CommandError(f'thrusters {bad.tolist()} commanded {t[bad].tolist()} N, '
                                   f'outside [{p.thr_min_n}, {p.thr_max_n}] N (or 0: off)')
        if (np.abs(cmd.f_tm_n) > p.grs_force_max_n * (1 + 1e-9)).any():
            raise CommandError(f'GRS force {np.abs(cmd.f_tm_n).max():.3e} N exceeds {p.grs_force_max_n} N')
        if (np.abs(cmd.t_tm_nm) > p.grs_torque_max_nm * (1 + 1e-9)).any():
            raise CommandError(f'GRS torque {np.abs(cmd.t_tm_nm).max():.3e} N m exceeds {p.grs_torque_max_nm} N m')
        if abs(cmd.t_mosa2_nm) > p.mosa_torque_max_nm * (1 + 1e-9):
            raise CommandError(f'MOSA2 torque {cmd.t_mosa2_nm:.3e} N m exceeds {p.mosa_torque_max_nm} N m')
        if (np.abs(cmd.paam_rad) > p.paam_range_rad * (1 + 1e-9)).any():
            raise CommandError(f'PAAM angle {np.abs(cmd.paam_rad).max():.3e} rad exceeds {p.paam_range_rad} rad')

    def _thrust(self, cmd: Command):
        """Net force and torque the thrusters deliver over the step (quantised, noisy)."""
        p = self.p
        if cmd.thrust_n is None:
            if self.thruster_faults:
                raise ValueError('thruster faults need per-thruster commands (thrust_n)')
            f, t = np.asarray(cmd.f_thr_b_n, float), np.asarray(cmd.t_thr_b_nm, float)
            if p.noise and self._sig_thr > 0:
                n = self.rng_thr.normal(0.0, self._sig_thr, len(p.thr_dir_b))
                w = self._bthr @ n
                f, t = f + w[:3], t + w[3:]
            return f, t
        thrust = np.asarray(cmd.thrust_n, float)
        off = thrust == 0.0
        if p.thr_resolution_n > 0:
            thrust = np.round(thrust / p.thr_resolution_n) * p.thr_resolution_n
        if p.thr_gain is not None:                 # each thruster's true scale factor
            thrust = thrust * p.thr_gain
        if p.noise and self._sig_thr > 0:
            thrust = thrust + self.rng_thr.normal(0.0, self._sig_thr, len(thrust))
        if off.any():                              # switched off: no thrust, no noise
            thrust = np.where(off, 0.0, thrust)
        if self.thruster_faults:
            thrust = np.array(thrust)              # never the caller's command itself
        for f in self.thruster_faults:             # the schedule's (truth) faults
            i = f.channel - 1
            if f.kind == 'stuck_off':
                thrust[i] = 0.0
            elif f.kind == 'stuck_on':
                thrust[i] = f.value[0]
            else:                                  # gain
                thrust[i] *= f.value[0]
        w = self._bthr @ thrust
        return w[:3], w[3:]

    def _srp(self, r_i: np.ndarray):
        """Solar radiation pressure force/torque on the SC (frame b) at heliocentric r_i,
        with the fluctuating solar intensity."""
        scale = 1.0
        if self.p.noise and self._sig_srp > 0:
            scale += self.rng_srp.normal(0.0, self._sig_srp)
        return srp_force(self.p, self.q_bi, r_i, scale)

    # ------------------------------------------------------------------ step
    def step(self, cmd: Command, dt_s: float | None = None, r_i: np.ndarray | None = None) -> None:
        """Apply ``cmd`` (already validated with :meth:`check_command`) over one step.
        ``r_i``: :meth:`position` now, if the caller has it already."""
        dt = self.dt if dt_s is None else dt_s
        p = self.p
        if r_i is None:
            r_i, _ = self.position()
        f_srp_n, t_srp_nm = self._srp(r_i)
        f_thr_n, t_thr_nm = self._thrust(cmd)
        f_tm_n = np.asarray(cmd.f_tm_n, float).copy()
        t_tm_nm = np.asarray(cmd.t_tm_nm, float).copy()
        t_mosa2_nm = float(cmd.t_mosa2_nm)
        if p.noise:
            if self._sig_grs_f > 0:
                f_tm_n += self.rng_grs.normal(0.0, self._sig_grs_f, (2, 3))
            if self._sig_grs_t > 0:
                t_tm_nm += self.rng_grs.normal(0.0, self._sig_grs_t, (2, 3))
            if self._sig_mosa > 0:
                t_mosa2_nm += self.rng_mosa.normal(0.0, self._sig_mosa)
        ext = {'f_b_n': f_srp_n + f_thr_n, 't_b_nm': t_srp_nm + t_thr_nm, 'f_tm_n': f_tm_n,
               't_tm_nm': t_tm_nm, 't_mosa2_nm': t_mosa2_nm}
        x1, x2 = self.x1, self.x2
        # M is held over the step when the configuration barely moves in it (the usual case),
        # else evaluated at every RK4 stage so that the step stays exact to RK4 order
        # (alpha moves by |alpha_dot| dt + |t_mosa2_nm| dt^2 / J, about, within the step)
        moving = abs(x2[WA]) * dt + abs(t_mosa2_nm) * dt * dt / self._j_pivot > 1e-8 or \
            max(abs(v) for v in x2[[0, 1, 2, 6, 7, 8]].tolist()) * dt > 1e-7
        minv = self._eye19 if moving else self.inverse_mass_matrix(self.x1)
        x1, x2 = plant_jit.rk4(x1, x2, self._ext(ext), self._cp, dt, minv, moving)
        if not math.isfinite(float(x1.sum()) + float(x2.sum())) and \
                not (np.isfinite(x1).all() and np.isfinite(x2).all()):
            raise FloatingPointError(f'plant state became non-finite at t={self.t_s + dt:.1f} s')
        self.x1, self.x2 = x1, x2
        self.paam = np.asarray(cmd.paam_rad, dtype=float).copy()
        for f in self.paam_faults:                  # a jammed mechanism (the schedule's)
            self.paam[2 * f.channel - 2:2 * f.channel] = f.value
        self.laser_on = [bool(cmd.laser_on[0]), bool(cmd.laser_on[1])]
        self.last = {'f_srp_b_n': f_srp_n, 't_srp_b_nm': t_srp_nm, 'f_thr_b_n': f_thr_n,
                     't_thr_b_nm': t_thr_nm}
        self.t_s += dt

    def inverse_mass_matrix(self, x1) -> np.ndarray:
        """M(x1)^-1, recomputed when alpha moved by more than 1e-8 rad or a TM offset by more
        than 1e-7 m since it was last computed (it depends on them only, and changes by those
        amounts relative to ~1e-8 and ~3e-7 of its coupling terms)."""
        a = float(x1[ALPHA])
        r = x1[[0, 1, 2, 6, 7, 8]].tolist()
        c = self._m_cache
        if c is None or abs(a - c[0]) > 1e-8 or _moved(r, c[1], 1e-7):
            self._m_cache = c = (a, r, plant_jit.inverse(self.mass_matrix(x1)))
        return c[2]

    # ------------------------------------------------------------------ outputs
    def position(self) -> tuple[np.ndarray, np.ndarray]:
        """Heliocentric position and velocity of the platform CoM: ephemeris + offset."""
        r, v = self.eph.state(self.sc, self.t_s)
        return r + self.x1[DELTA], v + Q.dcm(self.q_bi) @ self.x2[VB]

    def emissions(self):
        """[(laser_on, k_i, power_w)] of bench 1 and 2 at the current time."""
        r_ib = Q.dcm(self.q_bi)
        out = []
        for b in (1, 2):
            k_b = G.emission_direction_b(b, self.alpha, self.paam[2 * b - 2], self.paam[2 * b - 1])
            out.append((self.laser_on[b - 1], r_ib @ k_b, self.p.laser_power_w))
        return out

    # ------------------------------------------------------------------ invariants (tests)
    def kinetic_energy(self) -> float:
        return 0.5 * float(self.x2 @ self.mass_matrix(self.x1) @ self.x2)

    def potential_energy(self) -> float:
        x1 = self.x1
        return 0.5 * float(self._m_tm * (self._kp @ (x1[R1] ** 2) + self._kp @ (x1[R2] ** 2)) +
                           self._j_tm * (self._ka @ (x1[PHI1] ** 2) + self._ka @ (x1[PHI2] ** 2)))

    def momenta(self) -> tuple[np.ndarray, np.ndarray]:
        """Total linear momentum and angular momentum about the free-fall origin, frame i."""
        p = self.p
        x1, x2 = self.x1, self.x2
        r = Q.dcm(x1[QUAT])
        r2m, s_m, e2, s1, s2 = self._bodies(x1, x2)
        w, vb, ad = x2[WB], x2[VB], x2[WA]
        delta = x1[DELTA]
        bodies = [
            (p.m_platform_kg, np.zeros(3), vb, p.j_platform_b, w),
            (p.m_mosa2_kg, s_m, vb + Q.cross3(w, s_m) + ad * Q.cross3(EZ, r2m @ p.mosa2_com_t2_m),
             r2m @ p.j_mosa2_t2 @ r2m.T, w + ad * EZ),
            (self._m_tm, s1, vb + Q.cross3(w, s1) + self._r_t1 @ x2[V1], self._j_tm * np.eye(3),
             w + self._r_t1 @ x2[W1]),
            (self._m_tm, s2, vb + Q.cross3(w, s2) + ad * Q.cross3(EZ, e2) + r2m @ x2[V2],
             self._j_tm * np.eye(3), w + ad * EZ + r2m @ x2[W2]),
        ]
        lin = np.zeros(3)
        ang = np.zeros(3)
        for m, s, v, j, om in bodies:
            p_i = m * (r @ v)
            lin += p_i
            ang += np.cross(delta + r @ s, p_i) + r @ (j @ om)
        return lin, ang


__all__ = ['Plant', 'PlantParams', 'Command', 'CommandError', 'N_POS', 'N_VEL', 'srp_force',
           'model_params']
