"""Heliocentric orbits of the three spacecraft, their ephemeris and inter-spacecraft light times.

Pure numpy / scipy / pyerfa: this module never imports rclpy.

Conventions
-----------
* Frame: heliocentric, J2000 mean *equatorial* axes (ICRS axes; the ~23 mas frame bias
  between the J2000 mean equator/equinox of :func:`erfa.plan94` and the ICRS axes of
  :func:`erfa.epv00` is ignored, it is far below plan94's own error of ~1000 km).
  Positions in metres, velocities in m/s, accelerations in m/s^2. The J2000 *ecliptic*
  frame (rotation about x by the IAU 2006 obliquity :data:`OBLIQUITY_J2000_RAD`) is used
  only to design the initial conditions; see :data:`R_EQ_FROM_ECL`.
* Time: ``t_s`` = TDB seconds since the scenario epoch ``orbit.epoch_tdb_jd`` (t = 0), the
  same zero as the simulated clock (``simtime``: step k at ``k * step_ns``). The dynamics is
  Newtonian; TDB is used as Newtonian time.
* Spacecraft: index 0, 1, 2 = 'a', 'b', 'c' (:data:`gw_dynamics.framework.constants.SPACECRAFT`).
* Triangle orientation: the unit normal ``n = (r_B - r_A) x (r_C - r_A) / |...|``
  (:func:`constellation_normal`) points to the ecliptic north side
  (``n . z_ecl = cos(inclination)``, +0.5 for 60 deg) and towards the Sun (its component
  along the Sun->centre direction is ``-sin(inclination)``): seen from the Sun-facing, north
  side, A -> B -> C runs counter-clockwise. In the frame co-rotating with the Sun->centre
  line the plane is fixed and the triangle turns in it once per year, *clockwise* about
  ``n`` (A moves towards where C was, C towards B, B towards A); in inertial axes the plane
  itself precesses about the ecliptic pole once a year.
* Arms are listed as AB, BC, CA (:data:`ARMS`); interior angles at A, B, C.

Constellation design (``design_elements``)
------------------------------------------
The standard first-order equal-arm Keplerian constellation (Dhurandhar, Nayak, Koshti &
Vinet 2005, CQG 22, 481; the same design as LISA and Taiji): every spacecraft is on a
heliocentric Kepler orbit with semi-major axis ``a`` = 1 au (period one year), eccentricity
``e = L / (2 sqrt(3) a)`` and inclination ``i = e tan(beta)`` to the ecliptic
(``beta`` = ``orbit.inclination_deg``; ``i = L / (2 a)`` for beta = 60 deg), argument of
perihelion -90 deg (perihelion at the southernmost point), mean anomalies
``M_k(0) = phase - k * 120 deg`` and ascending nodes ``Omega_k = lambda_c - M_k(0) + 90 deg``
so that all three mean longitudes equal ``lambda_c``, the centre's ecliptic longitude,
``lead_angle_deg`` ahead of the Earth's heliocentric ecliptic longitude at the epoch (erfa
epv00). To first order in ``e`` each spacecraft moves on a circle of radius ``L / sqrt(3)``
about the centre in a plane inclined ``beta`` to the ecliptic, so the triangle is equilateral
with side ``L`` and rotates once a year; only beta = 60 deg gives a circle (others make the
arms flex at first order). This first-order choice is also the optimum of the exact Kepler
problem found by Yang (2025, arXiv:2501.00936, e* = alpha/sqrt 3, i* = alpha for LISA).
Without planets the arms stay within -0.29 % .. +0.28 % of ``L`` (second-order flexing,
measured).
``phase_deg`` = 0 puts A at its perihelion at t = 0: A is then the vertex on the sunward,
ecliptic-south side of the centre, in the plane of the Sun-centre line and the ecliptic pole.

Dynamics (``propagate``)
------------------------
Test particles in the heliocentric frame under the Sun and, with ``orbit.planets``, the eight
planets (direct term plus the indirect term, i.e. minus the Sun's acceleration towards each
planet). Planet positions from :func:`erfa.plan94` (Simon et al. 1994; J2000 mean equator and
equinox; the Earth enters as the Earth-Moon barycentre with GM(Earth) + GM(Moon)). scipy
``solve_ivp`` DOP853 with rtol 3e-14 (near its floor of 100 eps), evaluated on the sample grid
through its dense output.
Light propagation is Newtonian (straight line at c in this frame, no Shapiro delay, no
relativistic aberration beyond the light-time effect itself).

Ephemeris (``Ephemeris``)
-------------------------
Samples of position, velocity and acceleration every ``orbit.sample_s`` on a grid aligned to
t = 0, one quintic Hermite polynomial per interval (position, velocity and acceleration are
continuous). The interpolation error for 600 s samples is at the round-off level of the
positions (~1e-4 m); the ephemeris agrees with direct integration (dense output, or an
integration ending at the query time) to a few mm.

Measured on the 2-core development machine (Python 3.11, numpy 2.4, scipy 1.17, pyerfa 2.0.1.5):

* one year (t = -60 s .. 365.25 d + 60 s, Sun + planets, 600 s samples): 0.41-0.46 s to
  compute (the DOP853 integration itself ~0.05 s, ~90 steps; sampling the dense output,
  accelerations and Hermite coefficients the rest); the cache file is 11.4 MB and loads in
  ~0.035 s. Sun only: 0.05 s;
* a 4000 s span (-60 s .. 4060 s): ~0.01 s (a 4000 s span one year after the epoch: ~0.05 s);
* scalar queries: ``pos`` 2.3 us, ``vel`` 2.9 us, ``state`` 3.5 us, ``positions`` (all three)
  2.1 us, ``arm_lengths`` 10 us; vectorised ``pos`` 0.05 us per time (1e5 times);
* ``light_time_receive`` / ``light_time_emit``: 19 us scalar (Newton, 2-3 iterations),
  0.33 us per time vectorised; ``light_time_uniform``: 13 us for one pair;
* accuracy: Sun only vs the analytic two-body solution over a year 1.0 cm / 2.7e-7 m/s;
  ephemeris vs direct integration at off-grid times 3e-5 m (position round-off).

One-year geometry of ``config/orbits.yaml`` (epoch 2034-03-21 0h TDB, Sun + eight planets),
sampled every 600 s: arm lengths 2.98677e9 .. 3.01386e9 m (-0.44 % .. +0.46 %; Sun only:
-0.29 % .. +0.28 %), one-way light times 9.9618 .. 10.0541 s, interior angles 59.60 .. 60.42
deg, arm rates (line-of-sight relative velocity) -2.73 .. +2.09 m/s, relative speeds
|v_j - v_i| 299 .. 601 m/s (dominated by the in-plane rotation, ~L * 2 pi / yr), plane at
59.94 .. 60.04 deg to the ecliptic, centre 20.0 deg ahead of the Earth at t = 0 and
19.94 .. 23.79 deg during the year (the Earth's own eccentric motion), 0.35 .. 0.41 au from it.
In this frame the light times of the two directions of one arm differ by up to 2.0 ms
(~2 (v . R_hat) L / c^2 with the 30 km/s orbital velocity), and eq. 8 evaluated with the
relative velocity (the paper's form) differs from the exact heliocentric light time by up to
1.0 ms: see :func:`light_time_uniform`.
"""
from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Union

import erfa
import numpy as np
import scipy

from gw_dynamics.framework.constants import ARMS, AU_M, C_MPS, sc_index
from gw_dynamics.framework.params import ConfigError, get_bool, get_float, get_str
from gw_dynamics.models.orbits import jit as _ej

_log = logging.getLogger(__name__)

# ----------------------------------------------------------------------------- constants
#: Seconds per day (TDB day of the erfa ephemerides).
DAY_S = 86_400.0
#: Obliquity of the ecliptic at J2000, IAU 2006 precession (Capitaine et al. 2003): 84381.406".
OBLIQUITY_J2000_RAD = math.radians(84381.406 / 3600.0)
#: Heliocentric gravitational constant, m^3/s^2 (JPL DE440, Park et al. 2021, AJ 161, 105).
GM_SUN_M3PS2 = 1.32712440041279419e20
#: Planet names in :func:`erfa.plan94` order (planet numbers 1..8).
PLANETS = ('mercury', 'venus', 'earth_moon_barycentre', 'mars', 'jupiter', 'saturn', 'uranus',
           'neptune')
_PLAN94_IDS = np.arange(1, 9)
#: GM of the planets (systems, i.e. with their satellites), m^3/s^2, JPL DE440 (Park et al.
#: 2021). The Earth is the Earth-Moon barycentre with GM(Earth) + GM(Moon) =
#: 398600.435507 + 4902.800118 km^3/s^2 (DE440), since erfa.plan94 gives the EMB.
GM_PLANETS_M3PS2 = np.array([
    22_031.868551e9,           # Mercury
    324_858.592000e9,          # Venus
    (398_600.435507 + 4_902.800118) * 1e9,   # Earth + Moon (at the EMB)
    42_828.375816e9,           # Mars system
    126_712_764.100000e9,      # Jupiter system
    37_940_584.841800e9,       # Saturn system
    5_794_556.400000e9,        # Uranus system
    6_836_527.100580e9,        # Neptune system
])
#: Semi-major axis of every spacecraft orbit: 1 au (one-year period, co-orbiting the Earth).
SEMI_MAJOR_AXIS_M = AU_M

_CE, _SE = math.cos(OBLIQUITY_J2000_RAD), math.sin(OBLIQUITY_J2000_RAD)
#: Rotation matrix ecliptic J2000 -> equatorial J2000: ``v_eq = R_EQ_FROM_ECL @ v_ecl``.
R_EQ_FROM_ECL = np.array([[1.0, 0.0, 0.0], [0.0, _CE, -_SE], [0.0, _SE, _CE]])
#: Ecliptic north pole in equatorial coordinates.
Z_ECL_EQ = R_EQ_FROM_ECL[:, 2].copy()


#: Integrator settings (part of the cache key).
RTOL = 3e-14
ATOL_POS_M = 1e-4
ATOL_VEL_MPS = 1e-11
#: Light-time iterations stop when the Newton step is below this, s.
LIGHT_TIME_TOL_S = 1e-12
_LIGHT_TIME_MAX_ITER = 10
#: Bump when the dynamics, the design or the cache layout changes (invalidates caches).
MODEL_VERSION = 'orbits-1'

# Validity ranges of the configuration.
_JD_1900 = 2415020.5    # 1900-01-01 (erfa.epv00 quoted accuracy range 1900-2100)
_JD_2100 = 2488069.5    # 2100-01-01
_MAX_SAMPLE_S = 3600.0  # quintic Hermite error stays at round-off level (< 1 mm) up to here

ScLike = Union[int, str]


class EphemerisRangeError(ValueError):
    """A time outside the span an :class:`Ephemeris` was computed for."""


# ----------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class OrbitConfig:
    """Constellation parameters (``orbit.*`` in ``config/orbits.yaml``)."""

    epoch_tdb_jd: float      # scenario epoch t = 0, TDB Julian date
    arm_m: float             # nominal arm length L, m
    lead_angle_deg: float    # centre ahead of the Earth in ecliptic longitude, deg
    inclination_deg: float   # constellation plane to the ecliptic, deg
    phase_deg: float         # mean anomaly of A at t = 0 (rotation phase of the triangle), deg
    planets: bool            # Sun + eight planets (True) or Sun only (False)
    sample_s: float          # ephemeris sample spacing, s
    # the truth's departure of A, B, C's initial state from the design (the ground's
    # ephemeris): 9 values each (A x y z, B ..., C ...), J2000 equatorial; () = none
    offset_r_m: tuple = ()
    offset_v_mps: tuple = ()

    def __post_init__(self):
        def bad(name, value, why):
            raise ConfigError(f'parameter orbit.{name} = {value!r} {why}')
        for name in ('epoch_tdb_jd', 'arm_m', 'lead_angle_deg', 'inclination_deg', 'phase_deg',
                     'sample_s'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                bad(name, v, 'must be a finite number')
            object.__setattr__(self, name, float(v))   # 600 and 600.0 hash alike
        if not isinstance(self.planets, bool):
            bad('planets', self.planets, 'must be true or false')
        if not _JD_1900 <= self.epoch_tdb_jd <= _JD_2100:
            bad('epoch_tdb_jd', self.epoch_tdb_jd,
                f'is outside 1900-2100 (JD {_JD_1900}..{_JD_2100}), the range of the erfa '
                'Earth/planet ephemerides')
        if not 1e6 <= self.arm_m <= 1e10:
            bad('arm_m', self.arm_m, 'must be within 1e6..1e10 m (the design needs '
                'L << 1 au)')
        if not -180.0 <= self.lead_angle_deg <= 180.0:
            bad('lead_angle_deg', self.lead_angle_deg, 'must be within -180..180 deg')
        if not 55.0 <= self.inclination_deg <= 65.0:
            bad('inclination_deg', self.inclination_deg,
                'must be within 55..65 deg: the equal-arm constellation exists only near 60 '
                'deg (each degree off makes the arms flex by ~3 %)')
        if not -360.0 <= self.phase_deg <= 360.0:
            bad('phase_deg', self.phase_deg, 'must be within -360..360 deg')
        if not 1.0 <= self.sample_s <= _MAX_SAMPLE_S:
            bad('sample_s', self.sample_s, f'must be within 1..{_MAX_SAMPLE_S:g} s')
        for name in ('offset_r_m', 'offset_v_mps'):
            v = tuple(float(x) for x in getattr(self, name))
            if v and (len(v) != 9 or not all(math.isfinite(x) for x in v)):
                bad(name, v, 'must be 9 finite numbers (A, B, C: x, y, z) or empty')
            object.__setattr__(self, name, v if any(v) else ())

    @classmethod
    def from_params(cls, params: dict, root: str = 'orbit') -> 'OrbitConfig':
        """Build from the nested parameters of a node (``params['orbit'][...]``: the truth;
        ``root='onboard.orbit'``: the flight software's ground ephemeris).

        Raises :class:`gw_dynamics.framework.params.ConfigError` naming the parameter when a value is
        missing, of the wrong type or non-physical.
        """
        offsets = ((), ())
        if root == 'orbit':                # the truth's: each spacecraft's drawn departure
            from gw_dynamics.framework.dispersions import orbit_offsets
            offsets = orbit_offsets(params)
        return cls(
            offset_r_m=offsets[0], offset_v_mps=offsets[1],
            epoch_tdb_jd=get_float(params, f'{root}.epoch_tdb_jd'),
            arm_m=get_float(params, f'{root}.arm_m', positive=True),
            lead_angle_deg=get_float(params, f'{root}.lead_angle_deg'),
            inclination_deg=get_float(params, f'{root}.inclination_deg'),
            phase_deg=get_float(params, f'{root}.phase_deg'),
            planets=get_bool(params, f'{root}.planets'),
            sample_s=get_float(params, f'{root}.sample_s', positive=True),
        )

    def to_dict(self) -> dict:
        """Its fields (the offsets only where there are some: a nominal orbit's cache key
        is the one it always had)."""
        d = asdict(self)
        for name in ('offset_r_m', 'offset_v_mps'):
            if not d[name]:
                del d[name]
        return d


def default_cache_dir() -> Path:
    """Cache directory: ``$GW_ORBIT_CACHE``, else ``$GW_REPO/.cache/orbits``, else
    ``~/.cache/gw_pointing/orbits``."""
    if os.environ.get('GW_ORBIT_CACHE'):
        return Path(os.environ['GW_ORBIT_CACHE'])
    if os.environ.get('GW_REPO'):
        return Path(os.environ['GW_REPO']) / '.cache' / 'orbits'
    return Path.home() / '.cache' / 'gw_pointing' / 'orbits'


# ----------------------------------------------------------------------------- helpers


def _norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum('...i,...i->...', x, x))


def ecliptic_from_equatorial(v_eq: np.ndarray) -> np.ndarray:
    """J2000 equatorial -> J2000 ecliptic components (last axis)."""
    return np.asarray(v_eq) @ R_EQ_FROM_ECL


def equatorial_from_ecliptic(v_ecl: np.ndarray) -> np.ndarray:
    """J2000 ecliptic -> J2000 equatorial components (last axis)."""
    return np.asarray(v_ecl) @ R_EQ_FROM_ECL.T


def earth_state(epoch_tdb_jd: float, t_s) -> tuple[np.ndarray, np.ndarray]:
    """Heliocentric Earth position (m) and velocity (m/s), erfa.epv00 (VSOP2000, BCRS axes)."""
    pvh, _ = erfa.epv00(epoch_tdb_jd, np.asarray(t_s, dtype=float) / DAY_S)
    return pvh['p'] * AU_M, pvh['v'] * (AU_M / DAY_S)


def planet_positions(epoch_tdb_jd: float, t_s) -> np.ndarray:
    """Heliocentric positions of the eight planets (EMB for the Earth), m, shape (..., 8, 3).

    erfa.plan94, J2000 mean equator and equinox (see the module docstring for the frame).
    """
    t_s = np.asarray(t_s, dtype=float)
    pv = erfa.plan94(epoch_tdb_jd, (t_s / DAY_S)[None, ...],
                     _PLAN94_IDS.reshape((8,) + (1,) * t_s.ndim))
    return np.moveaxis(pv['p'], 0, -2) * AU_M


def heliocentric_acceleration(t_s, r_m: np.ndarray, epoch_tdb_jd: float,
                              planets: bool = True) -> np.ndarray:
    """Gravitational acceleration (m/s^2) of test particles in the heliocentric frame.

    ``r_m`` has shape (..., N, 3) with ``t_s`` of shape (...): N particles at each time.
    Sun (two-body) plus, with ``planets``, every planet's direct pull and the indirect term
    (the heliocentric frame accelerates with the Sun towards the planets).
    """
    r_m = np.asarray(r_m, dtype=float)
    r = _norm(r_m)
    acc = -GM_SUN_M3PS2 * r_m / (r * r * r)[..., None]
    if planets:
        rp = planet_positions(epoch_tdb_jd, t_s)                  # (..., 8, 3)
        d = rp[..., None, :, :] - r_m[..., :, None, :]            # (..., N, 8, 3)
        dn = _norm(d)
        rpn = _norm(rp)
        direct = np.einsum('...npi,p->...ni', d / (dn * dn * dn)[..., None], GM_PLANETS_M3PS2)
        indirect = np.einsum('...pi,p->...i', rp / (rpn * rpn * rpn)[..., None],
                             GM_PLANETS_M3PS2)
        acc = acc + direct - indirect[..., None, :]
    return acc


# ----------------------------------------------------------------------------- initial state
@dataclass(frozen=True)
class KeplerElements:
    """Osculating elements of the three spacecraft at t = 0 in the J2000 *ecliptic* frame.

    Arrays of shape (3,) (A, B, C); angles in radians.
    """

    a_m: np.ndarray
    e: np.ndarray
    i_rad: np.ndarray
    raan_rad: np.ndarray
    argp_rad: np.ndarray
    mean_anomaly_rad: np.ndarray

    def mean_motion_radps(self, gm_m3ps2: float = GM_SUN_M3PS2) -> np.ndarray:
        return np.sqrt(gm_m3ps2 / self.a_m ** 3)


def earth_ecliptic_longitude_rad(epoch_tdb_jd: float) -> float:
    """Heliocentric ecliptic longitude of the Earth at the epoch (erfa.epv00), rad."""
    r_m, _ = earth_state(epoch_tdb_jd, 0.0)
    x, y, _ = ecliptic_from_equatorial(r_m)
    return math.atan2(y, x)


def design_elements(config: OrbitConfig) -> KeplerElements:
    """Elements of the equal-arm Keplerian design (see the module docstring)."""
    a_m = SEMI_MAJOR_AXIS_M
    e = config.arm_m / (2.0 * math.sqrt(3.0) * a_m)
    inc = e * math.tan(math.radians(config.inclination_deg))
    lam_c = earth_ecliptic_longitude_rad(config.epoch_tdb_jd) + math.radians(config.lead_angle_deg)
    m0 = math.radians(config.phase_deg) - 2.0 * math.pi * np.arange(3) / 3.0
    raan = np.mod(lam_c - m0 + 0.5 * math.pi, 2.0 * math.pi)
    return KeplerElements(
        a_m=np.full(3, a_m), e=np.full(3, e), i_rad=np.full(3, inc), raan_rad=raan,
        argp_rad=np.full(3, -0.5 * math.pi), mean_anomaly_rad=np.mod(m0, 2.0 * math.pi))


def solve_kepler(mean_anomaly_rad, e) -> np.ndarray:
    """Eccentric anomaly E with E - e sin E = M (Newton, e < 0.9), vectorised."""
    m = np.asarray(mean_anomaly_rad, dtype=float)
    e = np.asarray(e, dtype=float)
    ecc = m + e * np.sin(m)
    for _ in range(30):
        step = (ecc - e * np.sin(ecc) - m) / (1.0 - e * np.cos(ecc))
        ecc = ecc - step
        if np.all(np.abs(step) < 1e-15):
            break
    return ecc


def kepler_state(elements: KeplerElements, t_s, gm_m3ps2: float = GM_SUN_M3PS2,
                 equatorial: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Two-body state of the three spacecraft at ``t_s``: (r_m, v_mps), shape (..., 3, 3)."""
    t_s = np.asarray(t_s, dtype=float)[..., None]
    el = elements
    n = el.mean_motion_radps(gm_m3ps2)
    ecc = solve_kepler(el.mean_anomaly_rad + n * t_s, el.e)
    cos_e, sin_e = np.cos(ecc), np.sin(ecc)
    b = np.sqrt(1.0 - el.e ** 2)
    x_pf = el.a_m * (cos_e - el.e)
    y_pf = el.a_m * b * sin_e
    rate = n / (1.0 - el.e * cos_e)
    vx_pf = -el.a_m * sin_e * rate
    vy_pf = el.a_m * b * cos_e * rate
    co, so = np.cos(el.raan_rad), np.sin(el.raan_rad)
    cw, sw = np.cos(el.argp_rad), np.sin(el.argp_rad)
    ci, si = np.cos(el.i_rad), np.sin(el.i_rad)
    p_hat = np.stack([co * cw - so * sw * ci, so * cw + co * sw * ci, sw * si], axis=-1)
    q_hat = np.stack([-co * sw - so * cw * ci, -so * sw + co * cw * ci, cw * si], axis=-1)
    r = x_pf[..., None] * p_hat + y_pf[..., None] * q_hat
    v = vx_pf[..., None] * p_hat + vy_pf[..., None] * q_hat
    if equatorial:
        r, v = equatorial_from_ecliptic(r), equatorial_from_ecliptic(v)
    return r, v


def initial_state(config: OrbitConfig) -> tuple[np.ndarray, np.ndarray]:
    """Equatorial heliocentric (r_m, v_mps) of A, B, C at t = 0, shape (3, 3) each: the
    design's, plus the configuration's offsets (the truth's orbit-determination error)."""
    r, v = kepler_state(design_elements(config), 0.0)
    if config.offset_r_m:
        r = r + np.reshape(config.offset_r_m, (3, 3))
    if config.offset_v_mps:
        v = v + np.reshape(config.offset_v_mps, (3, 3))
    return r, v


# ----------------------------------------------------------------------------- propagation
def _integrate_leg(config: OrbitConfig, y0: np.ndarray, t_end_s: float,
                   t_eval_s: np.ndarray) -> np.ndarray:
    """States (len(t_eval), 18) from t = 0 to t_end (either direction), dense output."""
    epoch, planets = config.epoch_tdb_jd, config.planets

    def rhs(t_s, y):
        acc = heliocentric_acceleration(t_s, y[:9].reshape(3, 3), epoch, planets)
        return np.concatenate((y[9:], acc.ravel()))

    atol = np.concatenate((np.full(9, ATOL_POS_M), np.full(9, ATOL_VEL_MPS)))
    from scipy.integrate import solve_ivp    # here: a run loading a cached ephemeris never needs it
    sol = solve_ivp(rhs, (0.0, t_end_s), y0, method='DOP853', t_eval=t_eval_s, rtol=RTOL,
                    atol=atol)
    if sol.status != 0:
        raise RuntimeError(f'orbit integration failed: {sol.message}')
    return sol.y.T


def propagate(config: OrbitConfig, t_s) -> tuple[np.ndarray, np.ndarray]:
    """Numerically integrated (r_m, v_mps) of A, B, C at the times ``t_s`` (any order, any sign).

    Returns arrays of shape ``t_s.shape + (3, 3)``. Integrates from the epoch (t = 0) forward
    and/or backward; cost grows with max |t|, not with the number of times.
    """
    t = np.asarray(t_s, dtype=float)
    flat = t.ravel()
    if not np.all(np.isfinite(flat)):
        raise ValueError('propagate: times must be finite')
    r0, v0 = initial_state(config)
    y0 = np.concatenate((r0.ravel(), v0.ravel()))
    out = np.empty((flat.size, 18))
    for sign in (1.0, -1.0):
        sel = np.nonzero(flat >= 0.0)[0] if sign > 0 else np.nonzero(flat < 0.0)[0]
        if sel.size == 0:
            continue
        order = sel[np.argsort(sign * flat[sel], kind='stable')]
        t_leg = flat[order]
        t_end = t_leg[-1]
        if t_end == 0.0:
            out[order] = y0
            continue
        out[order] = _integrate_leg(config, y0, t_end, t_leg)
    return (out[:, :9].reshape(t.shape + (3, 3)), out[:, 9:].reshape(t.shape + (3, 3)))


# ----------------------------------------------------------------------------- ephemeris
def _hermite_coefficients(r_m, v_mps, a_mps2, h_s) -> np.ndarray:
    """Quintic Hermite coefficients in s = (t - t_k)/h: shape (3 sc, n-1, 6, 3)."""
    p0, p1 = r_m[:-1], r_m[1:]
    m0, m1 = v_mps[:-1] * h_s, v_mps[1:] * h_s
    q0, q1 = a_mps2[:-1] * h_s ** 2, a_mps2[1:] * h_s ** 2
    d = p1 - p0
    c = np.empty((3, p0.shape[0], 6, 3))
    for i, coef in enumerate((p0, m0, 0.5 * q0,
                              10.0 * d - 6.0 * m0 - 4.0 * m1 - 1.5 * q0 + 0.5 * q1,
                              -15.0 * d + 8.0 * m0 + 7.0 * m1 + 1.5 * q0 - q1,
                              6.0 * d - 3.0 * m0 - 3.0 * m1 - 0.5 * q0 + 0.5 * q1)):
        c[:, :, i] = coef.transpose(1, 0, 2)
    return c


def cache_key(config: OrbitConfig, t0_s: float, t1_s: float) -> str:
    """sha256 of everything an ephemeris depends on (config, span, model, integrator, libs)."""
    doc = {
        'model': MODEL_VERSION, 'config': config.to_dict(), 't0_s': float(t0_s).hex(),
        't1_s': float(t1_s).hex(), 'rtol': RTOL, 'atol': [ATOL_POS_M, ATOL_VEL_MPS],
        'pyerfa': erfa.__version__, 'scipy': scipy.__version__,
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _checksum(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype='<f8').tobytes())
    return h.hexdigest()


class _CacheInvalid(Exception):
    pass


class Ephemeris:
    """Interpolated orbits of A, B, C over ``[t0_s, t1_s]`` (see the module docstring).

    Build with :meth:`compute` or :meth:`load_or_compute`. All queries take ``t`` in seconds
    since the epoch, scalar or array; results have shape ``t.shape + (3,)`` (or
    ``t.shape + (3, 3)`` for the all-spacecraft queries). Querying outside ``[t0_s, t1_s]``
    raises :class:`EphemerisRangeError`. Remember the light-time margin (~11 s on either
    side of a run) when choosing the span.
    """

    def __init__(self, config: OrbitConfig, t0_s: float, t1_s: float, k0: int,
                 r_m: np.ndarray, v_mps: np.ndarray, a_mps2: np.ndarray, *,
                 from_cache: bool = False):
        n = r_m.shape[0]
        if n < 2 or r_m.shape != (n, 3, 3) or v_mps.shape != r_m.shape or a_mps2.shape != r_m.shape:
            raise ValueError('Ephemeris: samples must have shape (n >= 2, 3, 3)')
        self.config = config
        self.t0_s = float(t0_s)
        self.t1_s = float(t1_s)
        self.sample_s = float(config.sample_s)
        self.from_cache = from_cache
        self._k0 = int(k0)
        self._g0_s = self._k0 * self.sample_s
        self._n = n
        self._r_m, self._v_mps, self._a_mps2 = r_m, v_mps, a_mps2
        self._coef = _hermite_coefficients(r_m, v_mps, a_mps2, self.sample_s)
        self._coef_sc = [self._coef[i] for i in range(3)]     # contiguous per spacecraft

    # -- construction ----------------------------------------------------------------
    @staticmethod
    def _grid(config: OrbitConfig, t0_s: float, t1_s: float) -> tuple[int, np.ndarray]:
        if not (math.isfinite(t0_s) and math.isfinite(t1_s) and t1_s > t0_s):
            raise ValueError(f'Ephemeris span must satisfy t0 < t1 (finite), got [{t0_s}, {t1_s}]')
        h = config.sample_s
        k0 = math.floor(t0_s / h)
        k1 = math.ceil(t1_s / h)
        return k0, np.arange(k0, k1 + 1) * h

    @classmethod
    def compute(cls, config: OrbitConfig, t0_s: float, t1_s: float) -> 'Ephemeris':
        """Integrate the orbits and build the interpolant for ``[t0_s, t1_s]``."""
        k0, t_grid = cls._grid(config, float(t0_s), float(t1_s))
        r, v = propagate(config, t_grid)
        a = heliocentric_acceleration(t_grid, r, config.epoch_tdb_jd, config.planets)
        return cls(config, t0_s, t1_s, k0, r, v, a)

    @classmethod
    def load_or_compute(cls, config: OrbitConfig, t0_s: float, t1_s: float,
                        cache_dir: str | Path | None = None) -> 'Ephemeris':
        """Load from ``cache_dir`` (default :func:`default_cache_dir`) or compute and store.

        The file name carries the :func:`cache_key`; a file that cannot be read, whose key
        or checksum does not match, or whose data are inconsistent is reported in the log
        and recomputed (then overwritten), never used.
        """
        cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        key = cache_key(config, t0_s, t1_s)
        path = cache_dir / f'orbit-ephemeris-{key[:32]}.npz'
        if path.exists():
            try:
                return cls._load(path, config, t0_s, t1_s, key)
            except _CacheInvalid as exc:
                _log.warning('orbit ephemeris cache %s is invalid (%s); recomputing', path, exc)
        eph = cls.compute(config, t0_s, t1_s)
        try:
            eph.save(path, key)
        except OSError as exc:
            _log.warning('cannot write orbit ephemeris cache %s: %s', path, exc)
        return eph

    def save(self, path: str | Path, key: str | None = None) -> None:
        """Write the samples atomically (temporary file + rename) with key and checksum."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            'key': key if key is not None else cache_key(self.config, self.t0_s, self.t1_s),
            'k0': self._k0, 'n': self._n,
            'checksum': _checksum(self._r_m, self._v_mps, self._a_mps2),
        }
        buf = io.BytesIO()
        np.savez(buf, meta=np.array(json.dumps(meta)), r_m=self._r_m, v_mps=self._v_mps,
                 a_mps2=self._a_mps2)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix='.tmp')
        try:
            with os.fdopen(fd, 'wb') as f:
                f.write(buf.getvalue())
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise

    @classmethod
    def _load(cls, path: Path, config: OrbitConfig, t0_s: float, t1_s: float,
              key: str) -> 'Ephemeris':
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z['meta']))
                r, v, a = z['r_m'], z['v_mps'], z['a_mps2']
        except Exception as exc:  # zipfile.BadZipFile, EOFError, ValueError, KeyError, OSError...
            raise _CacheInvalid(f'unreadable: {type(exc).__name__}: {exc}') from None
        if not isinstance(meta, dict) or meta.get('key') != key:
            raise _CacheInvalid('key mismatch')
        k0, t_grid = cls._grid(config, float(t0_s), float(t1_s))
        n = t_grid.size
        if meta.get('k0') != k0 or meta.get('n') != n:
            raise _CacheInvalid('grid mismatch')
        for name, arr in (('r_m', r), ('v_mps', v), ('a_mps2', a)):
            if arr.shape != (n, 3, 3) or arr.dtype != np.float64:
                raise _CacheInvalid(f'{name} has shape {arr.shape} / dtype {arr.dtype}')
        if meta.get('checksum') != _checksum(r, v, a):
            raise _CacheInvalid('checksum mismatch')
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))):
            raise _CacheInvalid('non-finite samples')
        return cls(config, t0_s, t1_s, k0, r, v, a, from_cache=True)

    # -- queries ---------------------------------------------------------------------
    @property
    def span_s(self) -> tuple[float, float]:
        return self.t0_s, self.t1_s

    def contains(self, t_s) -> bool:
        t = np.asarray(t_s, dtype=float)
        return bool(t.size == 0 or (self.t0_s <= t.min() and t.max() <= self.t1_s))

    def _range_error(self, t_s) -> EphemerisRangeError:
        t = np.asarray(t_s, dtype=float)
        bad = t[~((t >= self.t0_s) & (t <= self.t1_s))]
        return EphemerisRangeError(
            f'ephemeris queried at t = {bad.ravel()[0]!r} s, outside its span '
            f'[{self.t0_s}, {self.t1_s}] s (compute a longer Ephemeris)')

    def _locate(self, t_s):
        """Interval index k and local coordinate s in [0, 1] (scalar or array)."""
        if type(t_s) in (float, int) or isinstance(t_s, np.floating):
            t = float(t_s)
            if not self.t0_s <= t <= self.t1_s:
                raise self._range_error(t)
            x = (t - self._g0_s) / self.sample_s
            k = min(int(x), self._n - 2)
            return k, x - k
        t = np.asarray(t_s, dtype=float)
        if t.size and not (self.t0_s <= t.min() and t.max() <= self.t1_s):
            raise self._range_error(t)
        if t.ndim == 0:
            return self._locate(float(t))
        x = (t - self._g0_s) / self.sample_s
        k = np.minimum(x.astype(np.intp), self._n - 2)
        return k, x - k

    @staticmethod
    def _basis(s, deriv: int):
        """Rows of the monomial basis (1, s, .., s^5) or its derivative w.r.t. s."""
        if deriv == 0:
            s2 = s * s
            return np.stack(np.broadcast_arrays(1.0, s, s2, s2 * s, s2 * s2, s2 * s2 * s), -1)
        s2 = s * s
        return np.stack(np.broadcast_arrays(0.0, 1.0, 2.0 * s, 3.0 * s2, 4.0 * s2 * s,
                                            5.0 * s2 * s2), -1)

    def _scalar_time(self, t_s) -> float | None:
        """``t_s`` as a float inside the span if it is a scalar (else None)."""
        if type(t_s) in (float, int) or isinstance(t_s, np.floating):
            t = float(t_s)
            if not self.t0_s <= t <= self.t1_s:
                raise self._range_error(t)
            return t
        return None

    def _eval(self, sc: ScLike, t_s, deriv: int) -> np.ndarray:
        i = sc_index(sc)
        t = self._scalar_time(t_s)
        if t is not None:                  # compiled scalar query (ephem_jit)
            if deriv == 0:
                return _ej.pos(self._coef_sc[i], self._g0_s, self.sample_s, self._n - 2, t)
            return _ej.state(self._coef_sc[i], self._g0_s, self.sample_s, self._n - 2, t)[1]
        k, s = self._locate(t_s)
        coef = self._coef[i]
        if isinstance(k, int):
            if deriv == 0:
                s2 = s * s
                b = np.array((1.0, s, s2, s2 * s, s2 * s2, s2 * s2 * s))
                return b @ coef[k]
            s2 = s * s
            b = np.array((0.0, 1.0, 2.0 * s, 3.0 * s2, 4.0 * s2 * s, 5.0 * s2 * s2))
            return (b @ coef[k]) / self.sample_s
        out = np.einsum('...j,...jk->...k', self._basis(s, deriv), coef[k])
        return out if deriv == 0 else out / self.sample_s

    def pos(self, sc: ScLike, t_s) -> np.ndarray:
        """Heliocentric equatorial position of ``sc`` (0-2 or 'a'-'c') at ``t_s``, m."""
        return self._eval(sc, t_s, 0)

    def vel(self, sc: ScLike, t_s) -> np.ndarray:
        """Velocity of ``sc`` at ``t_s``, m/s."""
        return self._eval(sc, t_s, 1)

    def state(self, sc: ScLike, t_s) -> tuple[np.ndarray, np.ndarray]:
        """(position m, velocity m/s) of ``sc`` at ``t_s``."""
        i = sc_index(sc)
        t = self._scalar_time(t_s)
        if t is not None:                  # compiled scalar query (ephem_jit)
            return _ej.state(self._coef_sc[i], self._g0_s, self.sample_s, self._n - 2, t)
        k, s = self._locate(t_s)
        c = self._coef[i][k]
        return (np.einsum('...j,...jk->...k', self._basis(s, 0), c),
                np.einsum('...j,...jk->...k', self._basis(s, 1), c) / self.sample_s)

    def positions(self, t_s) -> np.ndarray:
        """Positions of A, B, C at ``t_s``: shape ``t.shape + (3, 3)`` [..., sc, xyz], m."""
        k, s = self._locate(t_s)
        if isinstance(k, int):
            s2 = s * s
            return np.array((1.0, s, s2, s2 * s, s2 * s2, s2 * s2 * s)) @ self._coef[:, k]
        return np.einsum('...j,i...jk->...ik', self._basis(np.asarray(s), 0), self._coef[:, k])

    def velocities(self, t_s) -> np.ndarray:
        """Velocities of A, B, C at ``t_s``: shape ``t.shape + (3, 3)``, m/s."""
        k, s = self._locate(t_s)
        if isinstance(k, int):
            s2 = s * s
            b = np.array((0.0, 1.0, 2.0 * s, 3.0 * s2, 4.0 * s2 * s, 5.0 * s2 * s2))
            return (b @ self._coef[:, k]) / self.sample_s
        return np.einsum('...j,i...jk->...ik', self._basis(np.asarray(s), 1),
                         self._coef[:, k]) / self.sample_s

    def sample_times_s(self) -> np.ndarray:
        """The sample grid (covers the span, aligned to multiples of ``sample_s``)."""
        return (self._k0 + np.arange(self._n)) * self.sample_s


# ----------------------------------------------------------------------------- light time
def light_time_uniform(r_m, v_mps):
    """Positive root ``dt`` of ``|R + V dt| = c dt`` (reference paper eq. 8), vectorised.

    ``R`` (..., 3) in m, ``V`` (..., 3) in m/s with |V| < c; returns s (float for a single
    pair). The root is exact when the moving end moves uniformly in the frame where light
    travels at c:

    * reception at ``t_r``: ``R = r_R(t_r) - r_E(t_r)``, ``V = v_E`` (emitter velocity), since
      ``r_R(t_r) - r_E(t_r - dt) = R + v_E dt``;
    * emission at ``t_e``: ``R = r_R(t_e) - r_E(t_e)``, ``V = v_R`` (receiver velocity).

    The paper writes R, V as the position and velocity of one spacecraft *relative* to the
    other, i.e. the light time in a Galilean frame co-moving with the second spacecraft. In
    the heliocentric frame that differs from the exact light time by ~ (v_sc . R_hat) dt / c,
    up to ~1 ms for 30 km/s orbital speeds; the curvature of the orbits adds only
    ~|a| dt^2 / (2c) ~ 1e-9 s.
    """
    r = np.asarray(r_m, dtype=float)
    v = np.asarray(v_mps, dtype=float)
    rr = np.einsum('...i,...i->...', r, r)
    rv = np.einsum('...i,...i->...', r, v)
    a = C_MPS * C_MPS - np.einsum('...i,...i->...', v, v)
    if np.any(a <= 0.0):
        raise ValueError('light_time_uniform: |V| must be below c')
    root = np.sqrt(rv * rv + a * rr)
    # a dt^2 - 2 (R.V) dt - R^2 = 0: take the positive root in its cancellation-free form.
    with np.errstate(divide='ignore', invalid='ignore'):
        dt = np.where(rv >= 0.0, (rv + root) / a, rr / (root - rv))
    return dt if dt.ndim else float(dt)


def _newton_light_time(eph: Ephemeris, fixed_m, moving: int, t_fixed_s, sign: float):
    """Root dt of |r_moving(t_fixed + sign dt) - fixed| = c dt (Newton; see the callers)."""
    if isinstance(t_fixed_s, float):       # scalar: compiled (ephem_jit)
        dt, status, t_bad = _ej.light_time(
            eph._coef_sc[moving], eph._g0_s, eph.sample_s, eph._n - 2, eph.t0_s, eph.t1_s,
            np.asarray(fixed_m, dtype=float), t_fixed_s, sign, C_MPS, LIGHT_TIME_TOL_S,
            _LIGHT_TIME_MAX_ITER)
        if status == _ej.OK:
            return dt
        if status == _ej.OUT_OF_RANGE:
            raise eph._range_error(t_bad)
    else:
        dt = _norm(eph.pos(moving, t_fixed_s) - fixed_m) / C_MPS
        for _ in range(_LIGHT_TIME_MAX_ITER):
            r_mv, v_mv = eph.state(moving, t_fixed_s + sign * dt)
            d = r_mv - fixed_m
            dn = _norm(d)
            step = (dn - C_MPS * dt) / (sign * np.einsum('...i,...i->...', d, v_mv) / dn - C_MPS)
            dt = dt - step
            if np.all(np.abs(step) < LIGHT_TIME_TOL_S):
                return dt
    raise RuntimeError('light-time iteration did not converge')


def _as_time(t_s):
    return float(t_s) if np.ndim(t_s) == 0 else np.asarray(t_s, dtype=float)


def light_time_receive(eph: Ephemeris, emitter: ScLike, receiver: ScLike, t_receive_s):
    """Light time of the beam ``receiver`` receives at ``t_receive_s``: ``(dt_s, t_emit_s)``.

    Solves ``|r_R(t_r) - r_E(t_r - dt)| = c dt`` by Newton iteration on the ephemeris (last
    step < 1e-12 s; 2-3 iterations). Newtonian straight-line propagation at c in the
    heliocentric frame, no Shapiro delay. Vectorised over ``t_receive_s``; the emission time
    must lie inside the ephemeris span (else :class:`EphemerisRangeError`).
    """
    em, rec = sc_index(emitter), sc_index(receiver)
    if em == rec:
        raise ValueError('light_time_receive: emitter and receiver must differ')
    t = _as_time(t_receive_s)
    dt = _newton_light_time(eph, eph.pos(rec, t), em, t, -1.0)
    return dt, t - dt


def light_time_emit(eph: Ephemeris, emitter: ScLike, receiver: ScLike, t_emit_s):
    """Light time of the beam ``emitter`` emits at ``t_emit_s``: ``(dt_s, t_receive_s)``.

    Solves ``|r_R(t_e + dt) - r_E(t_e)| = c dt`` (Newton, < 1e-12 s), vectorised; same
    physics as :func:`light_time_receive`.
    """
    em, rec = sc_index(emitter), sc_index(receiver)
    if em == rec:
        raise ValueError('light_time_emit: emitter and receiver must differ')
    t = _as_time(t_emit_s)
    dt = _newton_light_time(eph, eph.pos(em, t), rec, t, +1.0)
    return dt, t + dt


# ----------------------------------------------------------------------------- geometry
def arm_vectors(eph: Ephemeris, t_s) -> np.ndarray:
    """Instantaneous arm vectors r_B - r_A, r_C - r_B, r_A - r_C: shape (..., 3 arms, 3), m."""
    r = eph.positions(t_s)
    return np.stack([r[..., j, :] - r[..., i, :] for i, j in ARMS], axis=-2)


def arm_lengths(eph: Ephemeris, t_s) -> np.ndarray:
    """Instantaneous (same-time) arm lengths |AB|, |BC|, |CA|: shape (..., 3), m."""
    return _norm(arm_vectors(eph, t_s))


def arm_rates(eph: Ephemeris, t_s) -> np.ndarray:
    """Time derivative of the arm lengths (line-of-sight relative velocity), (..., 3), m/s."""
    r = eph.positions(t_s)
    v = eph.velocities(t_s)
    out = []
    for i, j in ARMS:
        d = r[..., j, :] - r[..., i, :]
        out.append(np.einsum('...i,...i->...', d, v[..., j, :] - v[..., i, :]) / _norm(d))
    return np.stack(out, axis=-1)


def relative_speeds(eph: Ephemeris, t_s) -> np.ndarray:
    """|v_B - v_A|, |v_C - v_B|, |v_A - v_C|: shape (..., 3), m/s."""
    v = eph.velocities(t_s)
    return np.stack([_norm(v[..., j, :] - v[..., i, :]) for i, j in ARMS], axis=-1)


def interior_angles(eph: Ephemeris, t_s) -> np.ndarray:
    """Interior angles of the triangle at A, B, C: shape (..., 3), rad (sum = pi)."""
    r = eph.positions(t_s)
    out = []
    for i in range(3):
        u = r[..., (i + 1) % 3, :] - r[..., i, :]
        w = r[..., (i + 2) % 3, :] - r[..., i, :]
        out.append(np.arctan2(_norm(np.cross(u, w)), np.einsum('...i,...i->...', u, w)))
    return np.stack(out, axis=-1)


def breathing_angles(eph: Ephemeris, t_s) -> np.ndarray:
    """Interior angles minus 60 deg (the 'breathing' of the triangle), (..., 3), rad."""
    return interior_angles(eph, t_s) - math.pi / 3.0


def constellation_centre(eph: Ephemeris, t_s) -> np.ndarray:
    """Centroid of the three spacecraft, (..., 3), m."""
    return eph.positions(t_s).mean(axis=-2)


def constellation_normal(eph: Ephemeris, t_s) -> np.ndarray:
    """Unit normal (r_B - r_A) x (r_C - r_A) / |...| of the triangle, (..., 3)."""
    r = eph.positions(t_s)
    n = np.cross(r[..., 1, :] - r[..., 0, :], r[..., 2, :] - r[..., 0, :])
    return n / _norm(n)[..., None]


def ephemeris_for(params, clock, root: str = 'orbit'):
    """The run's ephemeris (computed once per configuration, cached on disk): the truth
    (``orbit.*``) or, with ``root='onboard.orbit'``, the flight software's ground ephemeris."""
    cfg = OrbitConfig.from_params(params, root)
    d = get_str(params, 'run.cache_dir', '')
    if not d:
        repo = os.environ.get('GW_REPO')
        d = str(Path(repo) / '.cache' / 'orbits') if repo else None
    return Ephemeris.load_or_compute(cfg, -60.0, clock.duration_ns / 1e9 + 60.0, d)
