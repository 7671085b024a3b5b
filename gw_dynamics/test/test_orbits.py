"""Orbits: Keplerian accuracy, one-year constellation geometry, light times, ephemeris, cache.

The reference solutions here (two-body Kepler propagation, bisection light times) are written
independently of gw_dynamics.models.orbits.core: they share only the ephemeris under test and constants.
"""
import copy
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gw_dynamics.framework.params import ConfigError, load_node_params
from gw_dynamics.models.orbits import core as orb

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'orbits.yaml'
YEAR_S = 365.25 * 86400.0
MARGIN_S = 60.0          # ephemeris margin around [0, YEAR] for light times
C = orb.C_MPS
GM = orb.GM_SUN_M3PS2


def node_params():
    return load_node_params([CONFIG], '/sc_a/plant')


@pytest.fixture(scope='module')
def cfg():
    return orb.OrbitConfig.from_params(node_params())


@pytest.fixture(scope='module')
def cfg_kepler(cfg):
    p = node_params()
    p['orbit']['planets'] = False
    return orb.OrbitConfig.from_params(p)


@pytest.fixture(scope='module')
def eph(cfg):
    """One year with the Sun and the eight planets (computed once, ~1 s)."""
    return orb.Ephemeris.compute(cfg, -MARGIN_S, YEAR_S + MARGIN_S)


@pytest.fixture(scope='module')
def eph_kepler(cfg_kepler):
    return orb.Ephemeris.compute(cfg_kepler, -MARGIN_S, YEAR_S + MARGIN_S)


# ------------------------------------------------------------------ independent references
def rv_to_orbit(r, v, mu=GM):
    """Two-body orbit from one state: (a, e, i_vec data...) for `kepler_propagate`."""
    h = np.cross(r, v)
    rn = np.linalg.norm(r)
    e_vec = np.cross(v, h) / mu - r / rn
    e = np.linalg.norm(e_vec)
    a = 1.0 / (2.0 / rn - v @ v / mu)
    p_hat = e_vec / e
    q_hat = np.cross(h / np.linalg.norm(h), p_hat)
    cos_e0 = (1.0 - rn / a) / e
    sin_e0 = (r @ v) / (e * math.sqrt(mu * a))
    ecc0 = math.atan2(sin_e0, cos_e0)
    return dict(a=a, e=e, p=p_hat, q=q_hat, m0=ecc0 - e * math.sin(ecc0), n=math.sqrt(mu / a ** 3),
                h=h)


def kepler_propagate(orbit, t_s):
    """Analytic two-body state at times t_s (Kepler's equation by bisection + Newton)."""
    a, e, n = orbit['a'], orbit['e'], orbit['n']
    m = orbit['m0'] + n * np.asarray(t_s)
    m_red = np.mod(m + np.pi, 2 * np.pi) - np.pi
    lo, hi = m_red - 1.0, m_red + 1.0          # |E - M| <= e < 1
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        g = mid - e * np.sin(mid) - m_red
        lo, hi = np.where(g < 0, mid, lo), np.where(g < 0, hi, mid)
    ecc = 0.5 * (lo + hi)
    for _ in range(3):
        ecc -= (ecc - e * np.sin(ecc) - m_red) / (1 - e * np.cos(ecc))
    b = math.sqrt(1 - e * e)
    r = (a * (np.cos(ecc) - e))[:, None] * orbit['p'] + (a * b * np.sin(ecc))[:, None] * orbit['q']
    rate = n / (1 - e * np.cos(ecc))
    v = ((-a * np.sin(ecc) * rate)[:, None] * orbit['p']
         + (a * b * np.cos(ecc) * rate)[:, None] * orbit['q'])
    return r, v


def bisect(f, lo, hi, n=200):
    flo = f(lo)
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


def ecl_lon(r_eq):
    x, y, _ = orb.ecliptic_from_equatorial(r_eq)
    return math.atan2(y, x)


def lead_deg(r_ahead, r_behind):
    """Ecliptic longitude of r_ahead minus that of r_behind, deg in (-180, 180]."""
    d = math.degrees(ecl_lon(r_ahead) - ecl_lon(r_behind))
    return d - 360.0 * math.floor((d + 180.0) / 360.0)


def test_module_does_not_import_rclpy():
    code = 'import sys, gw_dynamics.models.orbits.core; sys.exit(int("rclpy" in sys.modules))'
    assert subprocess.run([sys.executable, '-c', code]).returncode == 0


# ------------------------------------------------------------------ configuration
def test_config_file_values_and_types(cfg):
    raw = node_params()['orbit']
    for key, value in raw.items():
        if key.startswith('od_'):         # each SC's offset from the design: 3 floats, zero
            assert value == [0.0, 0.0, 0.0] and all(isinstance(x, float) for x in value), key
            continue
        assert isinstance(value, bool if key == 'planets' else float), key
    assert cfg.offset_r_m == () and cfg.offset_v_mps == ()
    assert cfg.arm_m == 3.0e9 and cfg.lead_angle_deg == 20.0 and cfg.inclination_deg == 60.0
    assert cfg.planets is True and cfg.sample_s == 600.0
    assert cfg.epoch_tdb_jd == 2400000.5 + 64042.0        # 2034-03-21 0h TDB


@pytest.mark.parametrize('key', ['epoch_tdb_jd', 'arm_m', 'lead_angle_deg', 'inclination_deg',
                                 'phase_deg', 'planets', 'sample_s'])
def test_config_missing_value(key):
    p = node_params()
    del p['orbit'][key]
    with pytest.raises(ConfigError, match=f'orbit.{key}'):
        orb.OrbitConfig.from_params(p)


def test_config_missing_group():
    with pytest.raises(ConfigError, match='orbit'):
        orb.OrbitConfig.from_params({'sim': {'step_ns': 1}})


@pytest.mark.parametrize('key,value', [
    ('arm_m', -3.0e9), ('arm_m', 0.0), ('arm_m', 3.0e12), ('arm_m', 'far'),
    ('sample_s', 0.0), ('sample_s', 86400.0), ('inclination_deg', 30.0),
    ('epoch_tdb_jd', 2.0e6), ('lead_angle_deg', 400.0), ('planets', 'yes'), ('planets', 1),
    ('phase_deg', float('nan')),
])
def test_config_nonphysical_value(key, value):
    p = copy.deepcopy(node_params())
    p['orbit'][key] = value
    with pytest.raises(ConfigError, match=f'orbit.{key}'):
        orb.OrbitConfig.from_params(p)


def test_config_int_and_float_hash_alike(cfg):
    d = cfg.to_dict()
    d['sample_s'] = 600
    assert orb.cache_key(orb.OrbitConfig(**d), 0.0, 10.0) == orb.cache_key(cfg, 0.0, 10.0)


# ------------------------------------------------------------------ design / initial state
def test_initial_elements_are_the_equal_arm_design(cfg):
    r0, v0 = orb.initial_state(cfg)
    e_design = cfg.arm_m / (2 * math.sqrt(3) * orb.AU_M)
    for k in range(3):
        o = rv_to_orbit(r0[k], v0[k])
        assert o['a'] == pytest.approx(orb.AU_M, rel=1e-12)
        assert o['e'] == pytest.approx(e_design, rel=1e-9)
        h_ecl = orb.ecliptic_from_equatorial(o['h'])
        inc = math.acos(h_ecl[2] / np.linalg.norm(h_ecl))
        assert inc == pytest.approx(cfg.arm_m / (2 * orb.AU_M), rel=1e-9)   # i = sqrt(3) e


def test_initial_triangle_geometry(cfg):
    r0, _ = orb.initial_state(cfg)
    arms = [np.linalg.norm(r0[j] - r0[i]) for i, j in orb.ARMS]
    np.testing.assert_allclose(arms, cfg.arm_m, rtol=5e-3)
    centre = r0.mean(axis=0)
    r_earth, _ = orb.earth_state(cfg.epoch_tdb_jd, 0.0)
    assert lead_deg(centre, r_earth) == pytest.approx(cfg.lead_angle_deg, abs=0.01)
    assert np.linalg.norm(centre) == pytest.approx(orb.AU_M, rel=1e-4)
    n = np.cross(r0[1] - r0[0], r0[2] - r0[0])
    n /= np.linalg.norm(n)
    # Plane 60 deg to the ecliptic; normal on the north side and tilted towards the Sun.
    assert math.degrees(math.acos(n @ orb.Z_ECL_EQ)) == pytest.approx(60.0, abs=0.05)
    sun_dir = -centre / np.linalg.norm(centre)
    assert n @ sun_dir == pytest.approx(math.sin(math.radians(60)), abs=1e-3)
    # phase 0: A is the sunward, ecliptic-south vertex.
    u_a = (r0[0] - centre) / np.linalg.norm(r0[0] - centre)
    assert u_a @ orb.Z_ECL_EQ == pytest.approx(-math.sqrt(3) / 2, abs=1e-3)
    assert u_a @ (centre / np.linalg.norm(centre)) == pytest.approx(-0.5, abs=1e-3)


def test_lead_angle_parameter_is_honoured():
    p = node_params()
    p['orbit']['lead_angle_deg'] = -20.0
    c = orb.OrbitConfig.from_params(p)
    centre = orb.initial_state(c)[0].mean(axis=0)
    r_earth, _ = orb.earth_state(c.epoch_tdb_jd, 0.0)
    assert lead_deg(centre, r_earth) == pytest.approx(-20.0, abs=0.01)


# ------------------------------------------------------------------ dynamics
def test_sun_only_matches_analytic_kepler_over_a_year(cfg_kepler, eph_kepler):
    """Tolerance 0.1 m / 1e-6 m/s over a year (measured: ~1 cm, ~2e-7 m/s)."""
    r0, v0 = orb.initial_state(cfg_kepler)
    t = np.linspace(0.0, YEAR_S, 733) + 123.4            # off the sample grid
    t[-1] = YEAR_S
    for k in range(3):
        r_ref, v_ref = kepler_propagate(rv_to_orbit(r0[k], v0[k]), t)
        r, v = eph_kepler.state(k, t)
        assert np.abs(r - r_ref).max() < 0.1
        assert np.abs(v - v_ref).max() < 1e-6


def test_planets_perturb_the_orbits(eph, eph_kepler):
    d = np.linalg.norm(eph.positions(YEAR_S) - eph_kepler.positions(YEAR_S), axis=-1)
    assert np.all(d > 1e6)      # the Earth alone moves the spacecraft by > 1000 km in a year


def test_planet_acceleration_near_earth_and_indirect_term(cfg):
    epoch = cfg.epoch_tdb_jd
    r_emb = orb.planet_positions(epoch, 0.0)[2]
    sun_only = lambda r: orb.heliocentric_acceleration(0.0, r[None], epoch, planets=False)[0]
    full = lambda r: orb.heliocentric_acceleration(0.0, r[None], epoch, planets=True)[0]
    # 1e7 m from the Earth-Moon barycentre its pull dominates: GM_EMB / d^2 towards it.
    off = np.array([1e7, 0.0, 0.0])
    pert = full(r_emb + off) - sun_only(r_emb + off)
    g = orb.GM_PLANETS_M3PS2[2] / 1e14
    np.testing.assert_allclose(pert, -g * off / 1e7, rtol=1e-3, atol=1e-3 * g)
    # At the Sun the direct pulls equal the Sun's own acceleration: the indirect term cancels.
    r = np.array([1e3, 0.0, 0.0])
    pert = full(r) - sun_only(r)
    jupiter_scale = orb.GM_PLANETS_M3PS2[4] / (5.2 * orb.AU_M) ** 2
    assert np.linalg.norm(pert) < 1e-6 * jupiter_scale


def test_one_year_constellation_within_design_range(cfg, eph):
    """One year, Sun + eight planets, asserted ranges and sources:

    * arm lengths 3e9 m +- 1 % (the first-order Keplerian design flexes by ~+-0.3 % and the
      Earth adds the rest, Wu, Huang & Qiao 2019 PRD 100 122001 / Zhang, Li & Wen 2024
      Universe 10 219; LISA's requirement is only +-10 %, Martens & Joffre 2021);
    * one-way light times 9.9 .. 10.1 s;
    * interior angles 60 +- 1 deg and |arm rate| <= 10 m/s (LISA constellation requirements,
      Martens & Joffre 2021, J. Astronaut. Sci. 68, 402);
    * plane at 60 +- 0.5 deg to the ecliptic all year.
    """
    t = np.arange(0.0, YEAR_S, 3600.0)
    arms = orb.arm_lengths(eph, t)
    assert arms.shape == t.shape + (3,)
    assert np.all(np.abs(arms / 3.0e9 - 1.0) < 0.01)
    angles = np.degrees(orb.interior_angles(eph, t))
    assert np.all(np.abs(angles - 60.0) < 1.0)
    np.testing.assert_allclose(angles.sum(axis=-1), 180.0, atol=1e-9)
    np.testing.assert_allclose(orb.breathing_angles(eph, t), np.radians(angles - 60.0), atol=1e-12)
    assert np.all(np.abs(orb.arm_rates(eph, t)) <= 10.0)
    tilt = np.degrees(np.arccos(orb.constellation_normal(eph, t) @ orb.Z_ECL_EQ))
    assert np.all(np.abs(tilt - 60.0) < 0.5)
    tl = t[::24][1:]
    for em in range(3):
        for rec in range(3):
            if em != rec:
                dt, _ = orb.light_time_receive(eph, em, rec, tl)
                assert np.all((dt > 9.9) & (dt < 10.1))


def test_centre_leads_earth_at_epoch(cfg, eph):
    centre = orb.constellation_centre(eph, 0.0)
    r_earth, _ = orb.earth_state(cfg.epoch_tdb_jd, 0.0)
    assert lead_deg(centre, r_earth) == pytest.approx(20.0, abs=0.01)
    assert math.degrees(math.acos(orb.constellation_normal(eph, 0.0) @ orb.Z_ECL_EQ)) == \
        pytest.approx(60.0, abs=0.05)


def test_triangle_rotates_once_a_year_clockwise_about_its_normal(eph):
    """In the frame co-rotating with the Sun-centre line (x radial, z orbit normal)."""
    t = np.arange(5) * YEAR_S / 4
    r = eph.positions(t)
    v = eph.velocities(t)
    c, vc = r.mean(axis=1), v.mean(axis=1)
    x = c / np.linalg.norm(c, axis=-1, keepdims=True)
    z = np.cross(c, vc)
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    frames = np.stack([x, np.cross(z, x), z], axis=1)           # rows: co-rotating axes
    u = np.einsum('tij,tj->ti', frames, r[:, 0] - c)            # A about the centre
    n = np.einsum('tij,tj->ti', frames, orb.constellation_normal(eph, t))
    np.testing.assert_allclose(n, np.broadcast_to(n[0], n.shape), atol=0.01)  # fixed plane there
    turn = [math.atan2(np.cross(u[i], u[i + 1]) @ n[i], u[i] @ u[i + 1]) for i in range(4)]
    np.testing.assert_allclose(turn, -math.pi / 2, atol=0.03)   # a quarter turn per quarter


# ------------------------------------------------------------------ light time
LINKS = [(e, r) for e in range(3) for r in range(3) if e != r]


@pytest.mark.parametrize('emitter,receiver', LINKS)
def test_light_time_receive_matches_bisection(eph, emitter, receiver):
    for t_r in (20.0, 1234.56, 0.37 * YEAR_S, YEAR_S):
        dt, t_e = orb.light_time_receive(eph, emitter, receiver, t_r)
        r_rec = eph.pos(receiver, t_r)
        ref = bisect(lambda x: np.linalg.norm(r_rec - eph.pos(emitter, t_r - x)) - C * x, 5.0, 15.0)
        assert abs(dt - ref) < 1e-12
        assert t_e == t_r - dt


@pytest.mark.parametrize('emitter,receiver', LINKS)
def test_light_time_emit_matches_bisection_and_inverts_receive(eph, emitter, receiver):
    for t_e in (0.0, 98765.4, 0.81 * YEAR_S):
        dt, t_r = orb.light_time_emit(eph, emitter, receiver, t_e)
        r_em = eph.pos(emitter, t_e)
        ref = bisect(lambda x: np.linalg.norm(eph.pos(receiver, t_e + x) - r_em) - C * x, 5.0, 15.0)
        assert abs(dt - ref) < 1e-12
        back, t_e2 = orb.light_time_receive(eph, emitter, receiver, t_r)
        assert abs(t_e2 - t_e) < 1e-11 and abs(back - dt) < 1e-11


def test_light_time_vectorised_equals_scalar(eph):
    t = np.linspace(100.0, YEAR_S - 100.0, 7).reshape(7, 1) + np.array([0.0, 0.05])
    dt, t_e = orb.light_time_receive(eph, 'c', 'a', t)
    assert dt.shape == t.shape and t_e.shape == t.shape
    for idx in np.ndindex(t.shape):
        assert abs(dt[idx] - orb.light_time_receive(eph, 2, 0, float(t[idx]))[0]) < 1e-12


def test_light_time_uniform_exact_for_uniform_motion():
    rng = np.random.default_rng(8)
    for _ in range(20):
        r_e0 = rng.normal(size=3) * 1.5e11
        r_r0 = r_e0 + rng.normal(size=3) * 1e9 * rng.uniform(0.1, 5)
        v_e = rng.normal(size=3) * 3e4
        v_r = rng.normal(size=3)                   # any direction, up to half the speed of light
        v_r *= rng.uniform(0.0, 0.5 * C) / np.linalg.norm(v_r)
        t_e = rng.uniform(-100, 100)
        pos_r = lambda t: r_r0 + v_r * t
        pos_e = lambda t: r_e0 + v_e * t
        ref = bisect(lambda x: np.linalg.norm(pos_r(t_e + x) - pos_e(t_e)) - C * x, 0.0, 1e4)
        dt = orb.light_time_uniform(pos_r(t_e) - pos_e(t_e), v_r)
        assert abs(dt - ref) < 1e-12 * max(1.0, ref)
        # reception form: R = r_R(t_r) - r_E(t_r), V = v_E
        t_r = t_e
        ref = bisect(lambda x: np.linalg.norm(pos_r(t_r) - pos_e(t_r - x)) - C * x, 0.0, 1e4)
        dt = orb.light_time_uniform(pos_r(t_r) - pos_e(t_r), v_e)
        assert abs(dt - ref) < 1e-12 * max(1.0, ref)


def test_light_time_uniform_vectorised_and_limits():
    r = np.array([[3e9, 0, 0], [0, 3e9, 0], [1.0, 0, 0]])
    v = np.array([[1e4, 0, 0], [-1e4, 0, 0], [0, 0, 0]])
    dt = orb.light_time_uniform(r, v)
    assert dt.shape == (3,)
    assert dt[0] == pytest.approx(3e9 / (C - 1e4), rel=1e-14)     # receding along R
    assert dt[1] == pytest.approx(3e9 / math.sqrt(C ** 2 - 1e8), rel=1e-14)  # transverse
    assert dt[2] == pytest.approx(1.0 / C, rel=1e-14)
    with pytest.raises(ValueError):
        orb.light_time_uniform(r[0], np.array([C, 0, 0]))


def test_light_time_uniform_approximates_ephemeris(eph):
    """Local uniform motion of the receiver reproduces the exact solution to ~1e-9 s."""
    for t_e in (500.0, 0.5 * YEAR_S):
        r_e = eph.pos('a', t_e)
        r_r, v_r = eph.state('b', t_e)
        exact, _ = orb.light_time_emit(eph, 'a', 'b', t_e)
        assert abs(orb.light_time_uniform(r_r - r_e, v_r) - exact) < 1e-8


# ------------------------------------------------------------------ ephemeris
def test_ephemeris_matches_direct_integration_off_grid(cfg, eph):
    t = np.array([-37.3, 1234.567, 3.3 * 86400 + 17.1, 100.7 * 86400 + 299.9, YEAR_S - 333.3,
                  YEAR_S + 41.0])
    r_d, v_d = orb.propagate(cfg, t)
    assert np.abs(eph.positions(t) - r_d).max() < 1.0          # measured ~1e-3 m
    assert np.abs(eph.velocities(t) - v_d).max() < 1e-6
    for ti in t[[1, 3]]:                                        # integration ending exactly at ti
        r_end, _ = orb.propagate(cfg, np.array([ti]))
        assert np.abs(eph.positions(ti) - r_end[0]).max() < 1.0


def test_ephemeris_reproduces_samples_and_is_continuous(eph):
    tg = eph.sample_times_s()[5:8]
    for i in range(3):
        r, v = eph.state(i, tg)
        np.testing.assert_array_equal(tg % eph.sample_s, 0.0)
        r_d, v_d = orb.propagate(eph.config, tg)
        assert np.abs(r - r_d[:, i]).max() < 1e-2 and np.abs(v - v_d[:, i]).max() < 1e-8
        eps = 1e-3                                  # either side of the sample
        jump = eph.pos(i, tg + eps) - eph.pos(i, tg - eps) - 2 * eps * v
        assert np.abs(jump).max() < 1e-4
        eps = 1e-6
        assert np.abs(eph.vel(i, tg + eps) - eph.vel(i, tg - eps)).max() < 1e-7
        # velocity is the derivative of position
        h = 1.0
        fd = (eph.pos(i, tg + h) - eph.pos(i, tg - h)) / (2 * h)
        np.testing.assert_allclose(fd, v, rtol=0, atol=1e-4)


def test_compiled_scalar_queries_equal_the_vectorised_ones(eph):
    """Scalar times go through ephem_jit, arrays through numpy: the same polynomial."""
    rng = np.random.default_rng(3)
    t0, t1 = eph.span_s
    t = np.concatenate([[t0, t1], rng.uniform(t0, t1, 200), eph.sample_times_s()[1:4]])
    t = t[(t >= t0) & (t <= t1)]
    for i in range(3):
        r_v, v_v = eph.state(i, t)
        for j, tj in enumerate(t):
            r, v = eph.state(i, float(tj))
            np.testing.assert_allclose(r, r_v[j], rtol=1e-15, atol=0)
            np.testing.assert_allclose(v, v_v[j], rtol=1e-13, atol=1e-12)
            np.testing.assert_array_equal(eph.pos(i, float(tj)), r)
            np.testing.assert_array_equal(eph.vel(i, float(tj)), v)


def test_spacecraft_selection_and_shapes(eph):
    t = np.linspace(0.0, 1000.0, 10).reshape(2, 5)
    assert eph.pos(0, t).shape == (2, 5, 3)
    assert eph.positions(t).shape == (2, 5, 3, 3)
    assert orb.arm_lengths(eph, t).shape == (2, 5, 3)
    np.testing.assert_array_equal(eph.pos('B', t), eph.pos(1, t))
    np.testing.assert_array_equal(eph.positions(t)[..., 2, :], eph.pos('c', t))
    np.testing.assert_allclose(eph.state(2, 3.0)[1], eph.vel(2, 3.0), rtol=1e-15)
    np.testing.assert_allclose(eph.state(2, t)[0], eph.pos(2, t), rtol=1e-15)
    assert eph.pos(1, 17.0).shape == (3,)
    np.testing.assert_allclose(eph.pos(1, np.float64(17.0)), eph.pos(1, np.array([17.0]))[0],
                               rtol=0, atol=1e-6)
    for bad in (3, -1, 'd', None, True):
        with pytest.raises(ValueError):
            eph.pos(bad, 0.0)


def test_out_of_span_queries_raise(eph):
    t0, t1 = eph.span_s
    for bad in (t0 - 1e-3, t1 + 1.0, float('nan'), np.array([0.0, t1 + 1.0])):
        with pytest.raises(orb.EphemerisRangeError, match='outside its span'):
            eph.pos(0, bad)
        with pytest.raises(orb.EphemerisRangeError):
            eph.positions(bad)
    eph.pos(0, t0), eph.pos(0, t1)                     # the ends are inside
    with pytest.raises(orb.EphemerisRangeError):       # emission before the span
        orb.light_time_receive(eph, 0, 1, t0 + 1.0)
    with pytest.raises(orb.EphemerisRangeError):       # reception after the span
        orb.light_time_emit(eph, 0, 1, t1 - 1.0)
    with pytest.raises(ValueError):
        orb.Ephemeris.compute(eph.config, 10.0, 10.0)


def test_cache_round_trip_and_corruption(cfg, tmp_path):
    t0, t1 = -20.0, 4020.0
    first = orb.Ephemeris.load_or_compute(cfg, t0, t1, tmp_path)
    assert not first.from_cache
    files = list(tmp_path.glob('*.npz'))
    assert len(files) == 1 and orb.cache_key(cfg, t0, t1)[:32] in files[0].name
    again = orb.Ephemeris.load_or_compute(cfg, t0, t1, tmp_path)
    assert again.from_cache
    t = np.linspace(t0, t1, 101)
    np.testing.assert_array_equal(again.positions(t), first.positions(t))
    np.testing.assert_array_equal(again.velocities(t), first.velocities(t))
    # a different span or config is a different file
    other = orb.Ephemeris.load_or_compute(cfg, t0, t1 + 600.0, tmp_path)
    assert not other.from_cache and len(list(tmp_path.glob('*.npz'))) == 2
    # truncated file: detected, recomputed and rewritten
    data = files[0].read_bytes()
    files[0].write_bytes(data[: len(data) // 2])
    redo = orb.Ephemeris.load_or_compute(cfg, t0, t1, tmp_path)
    assert not redo.from_cache
    np.testing.assert_array_equal(redo.positions(t), first.positions(t))
    assert orb.Ephemeris.load_or_compute(cfg, t0, t1, tmp_path).from_cache
    # flipped bytes inside the stored samples: caught (here by the zip CRC), recomputed
    data = bytearray(files[0].read_bytes())
    pos = data.find(b'r_m.npy')
    assert pos > 0
    data[pos + 400] ^= 0xFF
    files[0].write_bytes(bytes(data))
    assert not orb.Ephemeris.load_or_compute(cfg, t0, t1, tmp_path).from_cache
    # a valid npz with the right key but altered samples: only the checksum catches it
    assert orb.Ephemeris.load_or_compute(cfg, t0, t1, tmp_path).from_cache   # (rewritten)
    with np.load(files[0]) as z:
        parts = {k: z[k] for k in z.files}
    parts['r_m'] = parts['r_m'] + 1.0
    with open(files[0], 'wb') as f:
        np.savez(f, **parts)
    assert not orb.Ephemeris.load_or_compute(cfg, t0, t1, tmp_path).from_cache
    # another span's file under this name: the stored key does not match
    other_file = next(f for f in tmp_path.glob('*.npz') if f != files[0])
    files[0].write_bytes(other_file.read_bytes())
    assert not orb.Ephemeris.load_or_compute(cfg, t0, t1, tmp_path).from_cache
    # empty file
    files[0].write_bytes(b'')
    assert not orb.Ephemeris.load_or_compute(cfg, t0, t1, tmp_path).from_cache
    assert not list(tmp_path.glob('*.tmp'))
