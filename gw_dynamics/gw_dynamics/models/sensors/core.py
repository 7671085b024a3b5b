"""Sensor models (no middleware): star tracker (eqs 4-5), GRS readout (eq 6), MOSA2 angle
(eq 7), CCD and QPD/DWS angle of arrival (eq 15), PAAM position readback.

Each model is built from the nested parameters and seeded at ``reset`` from
(run seed, spacecraft, sensor) through :mod:`gw_dynamics.framework.seeds`; ``measure`` maps the truth
of one step to one measurement. White noise of amplitude spectral density ``asd`` sampled
at ``fs`` has a per-sample standard deviation ``asd * sqrt(fs / 2)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.params import ConfigError, get_bool, get_float, get_int, get_vector
from gw_dynamics.framework.seeds import stream
from gw_dynamics.models import geometry as G


def white_sigma(asd: float, fs_hz: float) -> float:
    """Per-sample standard deviation of white noise of one-sided ASD ``asd`` sampled at fs."""
    return asd * math.sqrt(fs_hz / 2.0)


# ---------------------------------------------------------------------------- star tracker
@dataclass
class StarTrackerParams:
    mean_abs_error_rad: float      # per-axis mean |error| (reference paper Table 2: 5.0e-6)
    boresight_b: np.ndarray
    sun_exclusion_rad: float
    body_exclusion_rad: float
    fov_half_rad: tuple[float, float]
    misalignment_rad: np.ndarray | None = None   # rotation b -> tracker frame (None: aligned)

    @property
    def sigma_rad(self) -> float:
        # mean |N(0, s)| = s sqrt(2/pi)
        return self.mean_abs_error_rad * math.sqrt(math.pi / 2.0)

    @classmethod
    def from_params(cls, p) -> 'StarTrackerParams':
        b = np.array(get_vector(p, 'sensors.star_tracker.boresight_b', 3))
        if not np.linalg.norm(b) > 0:
            raise ConfigError('sensors.star_tracker.boresight_b must be non-zero')
        fov = get_vector(p, 'sensors.star_tracker.fov_deg', 2)
        if not all(0 < f < 90 for f in fov):
            raise ConfigError(f'sensors.star_tracker.fov_deg must be two angles in (0, 90) deg, got {fov}')
        mis = np.array(get_vector(p, 'sensors.star_tracker.misalignment_rad', 3))
        out = cls(
            mean_abs_error_rad=get_float(p, 'sensors.star_tracker.mean_abs_error_rad', min=0.0),
            boresight_b=b / np.linalg.norm(b),
            sun_exclusion_rad=math.radians(get_float(p, 'sensors.star_tracker.sun_exclusion_deg', min=0.0, max=180.0)),
            body_exclusion_rad=math.radians(get_float(p, 'sensors.star_tracker.body_exclusion_deg', min=0.0, max=180.0)),
            fov_half_rad=(math.radians(fov[0]) / 2, math.radians(fov[1]) / 2),
            misalignment_rad=mis if np.any(mis) else None,
        )
        # a bright body anywhere in the field of view blinds the tracker: the exclusion cones
        # (about the boresight) must contain the whole rectangular field
        diag = out.fov_half_diagonal_rad
        for name, ang in (('sun', out.sun_exclusion_rad), ('body', out.body_exclusion_rad)):
            if ang < diag:
                raise ConfigError(
                    f'sensors.star_tracker.{name}_exclusion_deg = {math.degrees(ang):.2f} deg is '
                    f'smaller than the half-diagonal of the field of view {fov} deg '
                    f'({math.degrees(diag):.2f} deg): a body inside the field would not blind it')
        return out

    @property
    def fov_half_diagonal_rad(self) -> float:
        tx, ty = (math.tan(a) for a in self.fov_half_rad)
        return math.atan(math.hypot(tx, ty))


class StarTracker:
    STATUS_OK, STATUS_SUN, STATUS_BODY, STATUS_FAULT = 0, 1, 2, 3

    def __init__(self, params: StarTrackerParams):
        self.p = params

    def reset(self, seed: int, sc: int) -> None:
        self.rng = stream(seed, sc, 'star_tracker')
        m = self.p.misalignment_rad
        self._q_mis = None if m is None else Q.from_rotvec(m)

    def measure(self, q_bi: np.ndarray, sun_dir_i: np.ndarray | None = None,
                bright_dirs_i: list[np.ndarray] = (), noise_scale: float = 1.0
                ) -> tuple[np.ndarray, bool, int]:
        """(q_bi_meas, valid, status). ``sun_dir_i``: unit vector SC -> Sun (inertial);
        ``bright_dirs_i``: unit vectors SC -> bright bodies (the Earth-Moon system). Invalid
        (identity quaternion) when the Sun or a body is inside its exclusion cone about the
        boresight, which contains the field of view. A misaligned tracker (its mounting
        rotation ``misalignment_rad`` from b) reports the attitude of its own frame,
        q_bi (x) q_mis (x) q_noise: a constant error the flight software does not know.
        ``noise_scale`` multiplies the noise (a degraded detector: a fault of the schedule);
        the stream draws the same numbers either way."""
        noise = self.rng.normal(0.0, self.p.sigma_rad, 3)      # drawn every step: the stream
        r_ib = Q.dcm(q_bi)                                      # does not depend on validity
        bore_i = r_ib @ self.p.boresight_b
        if sun_dir_i is not None and math.acos(max(-1.0, min(1.0, float(bore_i @ sun_dir_i)))) \
                < self.p.sun_exclusion_rad:
            return Q.IDENTITY.copy(), False, self.STATUS_SUN
        for d in bright_dirs_i:
            if math.acos(max(-1.0, min(1.0, float(bore_i @ d)))) < self.p.body_exclusion_rad:
                return Q.IDENTITY.copy(), False, self.STATUS_BODY
        if self._q_mis is not None:
            q_bi = Q.mul(q_bi, self._q_mis)
        if noise_scale != 1.0:                                 # a degraded detector (a fault)
            noise = noise * noise_scale
        return Q.mul(q_bi, Q.from_rotvec(noise)), True, self.STATUS_OK


# ---------------------------------------------------------------------------- GRS readout
@dataclass
class GrsParams:
    """Readout noise of the capacitive GRS (paper eq 6, Fig. 3): white at ``pos_asd_m`` /
    ``ang_asd_rad`` above ``corner_hz``, rising below it as f^-``low_slope`` in amplitude:

        S^1/2(f) = A sqrt(1 + (f_c / f)^(2 n))

    (LISA Pathfinder measured a 1/f tail below 1 mHz in flight, n = 1: Armano et al. 2017,
    PRD 96, 062004; the paper: "white noise in the frequency range above 1 mHz")."""
    pos_asd_m: np.ndarray          # per axis [m/sqrt(Hz)], white level
    ang_asd_rad: np.ndarray        # per axis [rad/sqrt(Hz)], white level
    corner_hz: float = 0.0         # below it the noise rises (0: white to DC)
    low_slope: int = 0             # 0 white, 1: ASD ~ 1/f (random walk), 2: ~ 1/f^2 (integrated)

    @classmethod
    def from_params(cls, p) -> 'GrsParams':
        pos = np.array(get_vector(p, 'sensors.grs.position_asd_m', 3))
        ang = np.array(get_vector(p, 'sensors.grs.angle_asd_rad', 3))
        if np.any(pos < 0) or np.any(ang < 0):
            raise ConfigError('sensors.grs noise levels must be >= 0')
        fc = get_float(p, 'sensors.grs.corner_hz', min=0.0)
        n = get_int(p, 'sensors.grs.low_slope', min=0, max=2)
        return cls(pos, ang, fc, n if fc > 0 else 0)

    def asd(self, f_hz) -> np.ndarray:
        """The model ASD at f (12 channels x len(f)): TM1 r, phi, TM2 r, phi."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        a = np.concatenate([self.pos_asd_m, self.ang_asd_rad] * 2)
        shape = np.ones_like(f) if self.low_slope == 0 else \
            np.sqrt(1.0 + (self.corner_hz / f) ** (2 * self.low_slope))
        return a[:, None] * shape[None, :]


class GrsReadout:
    """Readout = truth + white noise + the low-frequency part of Fig. 3: per channel a random
    walk (n = 1; increments sigma = A 2 pi f_c / sqrt(2 fs)) or an integrated random walk
    (n = 2; rate increments sigma = A (2 pi f_c)^2 sqrt(dt / 2)), whose one-sided PSD is
    A^2 (f_c / f)^(2n) well below fs. The shaping state starts at zero and is carried from
    step to step (deterministic: one draw per channel per step from its own stream)."""

    def __init__(self, params: GrsParams, fs_hz: float):
        self.p = params
        a = np.concatenate([params.pos_asd_m, params.ang_asd_rad])
        self.sig = white_sigma(1.0, fs_hz) * a
        dt = 1.0 / fs_hz
        w = 2.0 * math.pi * params.corner_hz
        if params.low_slope == 1:
            self.sig_lf = a * w / math.sqrt(2.0 * fs_hz)
        elif params.low_slope == 2:
            self.sig_lf = a * w * w * math.sqrt(dt / 2.0)
        else:
            self.sig_lf = None
        self.dt = dt

    def reset(self, seed: int, sc: int) -> None:
        self.rng = stream(seed, sc, 'grs_readout')
        self.rng_lf = stream(seed, sc, 'grs_readout_lf')
        self.drift = np.zeros((2, 6))          # the low-frequency readout error now
        self.rate = np.zeros((2, 6))           # its rate (n = 2)

    def measure(self, tm_pose: np.ndarray) -> np.ndarray:
        """tm_pose: (2, 6) [r_h_m, phi_h_rad] of TM1, TM2 -> measured (2, 6)."""
        out = tm_pose + self.rng.normal(0.0, 1.0, (2, 6)) * self.sig
        if self.sig_lf is not None:
            out = out + self.drift
            step = self.rng_lf.normal(0.0, 1.0, (2, 6)) * self.sig_lf
            if self.p.low_slope == 1:
                self.drift = self.drift + step
            else:
                self.drift = self.drift + self.rate * self.dt
                self.rate = self.rate + step
        return out


# ---------------------------------------------------------------------------- angle sensors
class WhiteAngleSensor:
    """An angle (or ``size`` angles) plus white noise of ASD ``asd_rad`` sampled at ``fs_hz``,
    on the random stream ``name`` of its spacecraft (``sensors.NAME.asd_rad``)."""

    def __init__(self, asd_rad: float, fs_hz: float, name: str, size: int | None = None):
        if not asd_rad >= 0:
            raise ConfigError(f'sensors.{name}.asd_rad must be >= 0')
        self.name, self.size = name, size
        self.sigma = white_sigma(asd_rad, fs_hz)

    def reset(self, seed: int, sc: int) -> None:
        self.rng = stream(seed, sc, self.name)

    def measure(self, angle_rad):
        if self.size is None:
            return float(angle_rad + self.rng.normal(0.0, self.sigma))
        return np.asarray(angle_rad, dtype=float) + self.rng.normal(0.0, self.sigma, self.size)


class MosaAngleSensor(WhiteAngleSensor):
    """The MOSA2 angle readout (eq 7)."""

    def __init__(self, asd_rad: float, fs_hz: float):
        super().__init__(asd_rad, fs_hz, 'mosa_angle')


class PaamSensor(WhiteAngleSensor):
    """The PAAM's own position sensor (both benches, in-plane and out-of-plane): the angles
    the mechanisms sit at plus white noise of ASD ``asd_rad`` (not in the paper: the on-board
    command/response check of the mechanism reads it)."""

    def __init__(self, asd_rad: float, fs_hz: float):
        super().__init__(asd_rad, fs_hz, 'paam', 4)


# ---------------------------------------------------------------------------- angle of arrival
@dataclass
class AoaParams:
    fov_half_rad: float            # half width of the square field of view (each axis)
    noise_rad: float               # 1-sigma per axis per sample
    threshold_w: float             # minimum received power for a detection
    aperture_m2: float             # receiving telescope area

    @classmethod
    def from_params(cls, p, which: str) -> 'AoaParams':
        d = get_float(p, 'payload.telescope_diameter_m', positive=True)
        return cls(
            fov_half_rad=get_float(p, f'sensors.{which}.fov_half_rad', positive=True),
            noise_rad=get_float(p, f'sensors.{which}.noise_rad', min=0.0),
            threshold_w=get_float(p, f'sensors.{which}.threshold_w', min=0.0),
            aperture_m2=math.pi * d * d / 4.0)


class AoaSensor:
    """CCD or QPD: measures [lambda, eta] of the beam arriving at each bench."""

    def __init__(self, params: AoaParams, name: str):
        self.p = params
        self.name = name

    def reset(self, seed: int, sc: int) -> None:
        self.rng = stream(seed, sc, self.name)

    @staticmethod
    def geometry(q_bi, alpha_mosa2_rad, beams) -> list:
        """Per bench, (lambda, eta, direction in T_i) of the arriving beam (None if absent):
        the CCD and the QPD see the same beam, computed once for both."""
        return [G.aoa_of_direction(np.asarray(k_from_i), q_bi, i + 1, alpha_mosa2_rad)
                if present else None for i, (present, k_from_i, _) in enumerate(beams)]

    def measure(self, q_bi, alpha_mosa2_rad, beams, geometry=None) -> tuple[list[bool], np.ndarray, np.ndarray, np.ndarray]:
        """beams: per bench (present, k_from_i, intensity_w_m2) -> (detected[2], lambda[2],
        eta[2], power_w[2]). ``geometry``: :meth:`geometry` of the same arguments, if known."""
        if geometry is None:
            geometry = self.geometry(q_bi, alpha_mosa2_rad, beams)
        noise = self.rng.normal(0.0, self.p.noise_rad, (2, 2))
        det = [False, False]
        lam = np.zeros(2)
        eta = np.zeros(2)
        pw = np.zeros(2)
        for i, (present, k_from_i, intensity) in enumerate(beams):
            if not present:
                continue
            power = float(intensity) * self.p.aperture_m2
            l_, e_, v_t = geometry[i]
            if v_t[0] <= 0 or abs(l_) > self.p.fov_half_rad or abs(e_) > self.p.fov_half_rad:
                continue
            pw[i] = power
            if power < self.p.threshold_w:
                continue
            det[i] = True
            lam[i] = l_ + noise[i, 0]
            eta[i] = e_ + noise[i, 1]
        return det, lam, eta, pw


__all__ = ['StarTracker', 'StarTrackerParams', 'GrsReadout', 'GrsParams', 'MosaAngleSensor',
           'PaamSensor', 'AoaSensor', 'AoaParams', 'white_sigma', 'get_bool']
