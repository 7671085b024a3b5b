"""Link delay (gw_dynamics.models.link.core, link_module) and the light-time helpers of gw_dynamics.models.orbits.core
against independent references.

References written here, independently of the code under test: a direct fixed-point
iteration of the light-time equation on the same ephemeris, the exact special-relativistic
aberration (Lorentz boost of a photon's 4-momentum), and the Gaussian-beam far field
w(z) = w0 sqrt(1 + (z/z_R)^2), I = 2 P / (pi w^2) exp(-2 r^2 / w^2). No timing assertions.
"""
import math

import numpy as np
import pytest

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.framework.constants import C_MPS
from gw_dynamics.framework.module import RunInfo
from gw_dynamics.framework.params import ConfigError, load_node_params
from gw_dynamics.models import geometry as G
from gw_dynamics.models.link.core import (LinkDelay, LinkParams, aberrate, emitted_axis_inertial,
                                          interpolate_direction)
from gw_dynamics.models.orbits import core as orb
from gw_dynamics.runner.spec import config_files
from gw_dynamics.models.link.module import LinkModule

C = 299_792_458.0
LINKS = [(e, r) for e in range(3) for r in range(3) if e != r]
AU = 1.495978707e11


def params(overrides=None):
    return load_node_params(config_files(), '/link_delay', overrides or {})


P0 = params()


def near(x, rel):
    """pytest.approx with a relative tolerance only (its default absolute 1e-12 would swamp the
    small physical values compared here)."""
    return pytest.approx(x, rel=rel, abs=0.0)


@pytest.fixture(scope='module')
def eph():
    """The configured orbits (Sun + planets) over a 4000 s run plus margins (~0.1 s)."""
    return orb.Ephemeris.compute(orb.OrbitConfig.from_params(P0), -60.0, 4100.0)


# ------------------------------------------------------------------ independent references
def fixed_point_receive(eph, e, r, t_r, tol=1e-12):
    """dt with dt = |r_R(t_r) - r_E(t_r - dt)| / c, iterated directly (contraction ~v/c)."""
    rr = eph.pos(r, t_r)
    dt = 0.0
    for _ in range(50):
        new = float(np.linalg.norm(rr - eph.pos(e, t_r - dt))) / C
        if abs(new - dt) < tol:
            return new
        dt = new
    raise AssertionError('fixed point did not converge')


def fixed_point_emit(eph, e, r, t_e, tol=1e-12):
    re_ = eph.pos(e, t_e)
    dt = 0.0
    for _ in range(50):
        new = float(np.linalg.norm(eph.pos(r, t_e + dt) - re_)) / C
        if abs(new - dt) < tol:
            return new
        dt = new
    raise AssertionError('fixed point did not converge')


def boost_direction(n, v):
    """Exact: propagation direction, in a frame moving at velocity v, of light propagating
    along unit n in the rest frame (Lorentz boost of k = (1, n))."""
    b = np.asarray(v, dtype=float) / C
    b2 = b @ b
    if b2 == 0.0:
        return np.asarray(n, dtype=float).copy()
    g = 1.0 / math.sqrt(1.0 - b2)
    p = n + ((g - 1.0) / b2) * (b @ n) * b - g * b
    e = g * (1.0 - b @ n)
    out = p / e
    assert abs(np.linalg.norm(out) - 1.0) < 1e-12       # null vector stays null
    return out


def angle(a, b):
    """Angle between two vectors, accurate for tiny angles (atan2 of |a x b| and a . b)."""
    return math.atan2(np.linalg.norm(np.cross(a, b)), float(a @ b))


def rodrigues(v, axis, ang):
    k = axis / np.linalg.norm(axis)
    return v * math.cos(ang) + np.cross(k, v) * math.sin(ang) + k * (k @ v) * (1 - math.cos(ang))


def unit(v):
    return v / np.linalg.norm(v)


class StaticPair:
    """Ephemeris stand-in: emitter 0 and receiver 1 fixed at distance L (velocities given)."""

    def __init__(self, L, v0=(0.0, 0.0, 0.0), v1=(0.0, 0.0, 0.0)):
        self.r = [np.array([AU, 0.0, 0.0]), np.array([AU, L, 0.0])]
        self.v = [np.array(v0, dtype=float), np.array(v1, dtype=float)]

    def state(self, sc, t):
        return self.r[sc].copy(), self.v[sc].copy()

    def pos(self, sc, t):
        return self.r[sc].copy()


# ================================================================== light time (orbits)
@pytest.mark.parametrize('emitter,receiver', LINKS)
def test_light_time_receive_matches_direct_fixed_point(eph, emitter, receiver):
    """Newton (orbits.light_time_receive) vs the direct iteration, both converged to 1e-12 s;
    the 10 s root is known to ~1e-13 s (positions 1.5e11 m carry ~3e-5 m of rounding), so
    2e-12 s. The Taiji light time (3e9 m arms) lies in 9.9-10.1 s."""
    for t_r in (0.0, 37.3, 1000.0, 2718.28, 4000.0):
        dt, t_e = orb.light_time_receive(eph, emitter, receiver, t_r)
        ref = fixed_point_receive(eph, emitter, receiver, t_r)
        assert abs(dt - ref) < 2e-12
        assert t_e == t_r - dt
        assert 9.9 < dt < 10.1
        dt2, t_r2 = orb.light_time_emit(eph, emitter, receiver, t_r)
        assert abs(dt2 - fixed_point_emit(eph, emitter, receiver, t_r)) < 2e-12
        assert t_r2 == t_r + dt2


def test_light_time_varies_and_differs_between_directions(eph):
    """The light time follows the orbits: over 4000 s the A->B time changes by ~2e-5 s (arm
    rate ~1.4 m/s), far above the 1e-12 s solver precision; and A->B differs from B->A by
    ~1e-3 s, the heliocentric-frame asymmetry (v_sc . R_hat) R / c^2 ~ 1e-3 s the
    light_time_uniform docstring describes (the receiver moves during the flight)."""
    d0 = fixed_point_receive(eph, 0, 1, 0.0)
    d1 = fixed_point_receive(eph, 0, 1, 4000.0)
    assert abs(d1 - d0) > 1e-6
    assert abs(orb.light_time_receive(eph, 0, 1, 4000.0)[0] - d1) < 2e-12
    back = fixed_point_receive(eph, 1, 0, 500.0)
    assert abs(fixed_point_receive(eph, 0, 1, 500.0) - back) > 1e-4
    assert abs(orb.light_time_receive(eph, 1, 0, 500.0)[0] - back) < 2e-12


# ================================================================== aberration
VELOCITIES = [np.array([3.0e4, 0.0, 0.0]), np.array([1.0e4, -2.5e4, 1.1e4]),
              np.array([0.0, 3.0e5, 1.0e5]), np.array([2.0e6, 1.0e6, -1.5e6])]


def test_aberrate_is_first_order_special_relativity():
    """aberrate claims first order in v/c: its difference to the exact boost is O(beta^2)
    (bounded here by 2 beta^2), while the aberration itself is O(beta) (checked within
    2 beta^2 of the exact angle shift, so a sign error, ~2 beta, would fail)."""
    assert C_MPS == C                               # SI value, exact by definition
    rng = np.random.default_rng(51)
    for v in VELOCITIES:
        beta = np.linalg.norm(v) / C
        for _ in range(10):
            n = unit(rng.normal(size=3))
            got = aberrate(n, v)
            exact = boost_direction(n, v)
            assert abs(np.linalg.norm(got) - 1) < 1e-14
            assert np.linalg.norm(got - exact) < 2 * beta**2
            assert abs(angle(got, n) - angle(exact, n)) < 2 * beta**2
    # exact classic case: light crossing the motion at 90 deg is tilted by asin(beta) against v
    v = np.array([0.0, 3.0e4, 0.0])
    got = aberrate(np.array([1.0, 0.0, 0.0]), v)
    # (first order gives atan(beta): relative difference beta^2 / 2 = 5e-9)
    assert got[1] < 0 and angle(got, np.array([1.0, 0.0, 0.0])) == near(math.asin(3e4 / C), 1e-6)


def test_emitted_axis_is_first_order_inverse_boost():
    """A beam emitted along k in the emitter's rest frame propagates in the inertial frame
    along boost(k, -v) (exact); the code's first-order form agrees within 2 beta^2, and
    aberrate undoes it to second order."""
    rng = np.random.default_rng(52)
    for v in VELOCITIES:
        beta = np.linalg.norm(v) / C
        for _ in range(10):
            k = unit(rng.normal(size=3))
            got = emitted_axis_inertial(k, v)
            assert np.linalg.norm(got - boost_direction(k, -v)) < 2 * beta**2
            assert np.linalg.norm(aberrate(got, v) - k) < 4 * beta**2


def test_aberration_is_identity_at_rest():
    rng = np.random.default_rng(53)
    for _ in range(10):
        n = unit(rng.normal(size=3))
        np.testing.assert_allclose(aberrate(n, np.zeros(3)), n, rtol=0, atol=4e-16)   # renormalised: ulps
        np.testing.assert_allclose(emitted_axis_inertial(n, np.zeros(3)), n, rtol=0, atol=4e-16)


def test_compiled_arrival_equals_the_reference_functions():
    """link_jit.arrival (what LinkDelay.arriving runs) against aberrate /
    emitted_axis_inertial and the atan2 offset written out in numpy."""
    from gw_dynamics.models.link.jit import arrival
    rng = np.random.default_rng(11)
    for _ in range(200):
        r_e = rng.normal(size=3) * 1.5e11
        r_r = r_e + rng.normal(size=3) * 3e9
        v_e, v_r = rng.normal(size=3) * 3e4, rng.normal(size=3) * 3e4
        ray = r_r - r_e
        n = ray / np.linalg.norm(ray)
        k = n + rng.normal(size=3) * 10.0 ** rng.uniform(-9, -1)
        k *= rng.uniform(0.5, 2.0)                     # any length
        dist, offset, k_from = arrival(r_e, v_e, r_r, v_r, k, C_MPS)
        axis = emitted_axis_inertial(k / np.linalg.norm(k), v_e)
        ref = math.atan2(np.linalg.norm(np.cross(axis, n)), axis @ n)
        assert dist == pytest.approx(np.linalg.norm(ray), rel=1e-15)
        assert offset == pytest.approx(ref, rel=1e-12, abs=2e-15)   # ulps of a unit cross product
        np.testing.assert_allclose(k_from, -aberrate(n, v_r), rtol=0, atol=1e-15)


def test_interpolate_direction():
    a, b = unit(np.array([1.0, 1e-6, 0.0])), unit(np.array([1.0, 3e-6, 2e-6]))
    np.testing.assert_allclose(interpolate_direction(a, b, 0.0), a, atol=1e-16)
    np.testing.assert_allclose(interpolate_direction(a, b, 1.0), b, atol=1e-16)
    m = interpolate_direction(a, b, 0.25)
    assert abs(np.linalg.norm(m) - 1) < 1e-15
    # for small angles linear interpolation divides the arc proportionally (error ~angle^3)
    assert angle(a, m) == near(0.25 * angle(a, b), 1e-6)


# ================================================================== Gaussian far field
@pytest.fixture(scope='module')
def lp():
    return LinkParams.from_params(P0)


def test_divergence_is_the_gaussian_beam_formula(lp):
    """theta = lambda / (pi w0) (1/e^2 intensity half-angle of a Gaussian beam), with the
    configured 1.064 um and w0 = 0.17 m: 1.99 µrad, the paper's "about 2 µrad". The waist fits
    the 0.4 m telescope: w0 / (D/2) = 0.85, close to the 0.89 that maximises the far-field
    on-axis intensity of a truncated Gaussian (Degnan & Klein 1974)."""
    pay = P0['payload']
    lam, w0, d = pay['wavelength_m'], pay['beam_waist_m'], pay['telescope_diameter_m']
    assert lp.divergence_rad == near(lam / (math.pi * w0), 1e-15)
    assert 1.8e-6 < lp.divergence_rad < 2.2e-6
    assert 0.7 < w0 / (d / 2) < 1.0


def test_far_field_intensity_is_a_gaussian_beam(lp):
    """Static geometry, L = 3e9 m, beam tilted by theta from the ray: the intensity equals the
    exact Gaussian-beam field 2 P / (pi w(L)^2) exp(-2 (L tan theta)^2 / w(L)^2), i.e.
    I(theta)/I(0) = exp(-2 theta^2 / theta_d^2); and the arriving power integrates to P over
    the receiver plane (numerical quadrature to 5 theta_d: 1e-3).
    Tolerance 1e-3: the far-field form itself differs from the exact field by (z_R/L)^2 ~ 1e-9,
    but the code's offset = acos(axis . n) is resolved only to a few ulp / theta rad, i.e. a
    relative intensity error 4 theta dtheta / theta_d^2 ~ 4 x (few 1e-16) / 4e-12 ~ 1e-4 at any
    offset (seen: 3e-5 at 0.3, 1e-4 at 4.5 theta_d; see the xfail test below). A wrong
    exponent, divergence definition or normalisation is an O(1) error."""
    L, P = 3.0e9, 2.0
    ld = LinkDelay(lp, StaticPair(L))
    lam, w0 = P0['payload']['wavelength_m'], P0['payload']['beam_waist_m']
    z_r = math.pi * w0**2 / lam
    w_l = w0 * math.sqrt(1 + (L / z_r) ** 2)
    ray = np.array([0.0, 1.0, 0.0])
    th_d = lp.divergence_rad
    i0 = ld.arriving(0, 1, 10.0, 0.0, True, ray, P)['intensity_w_m2']
    for f in (0.0, 0.3, 0.5, 1.0, 2.0, 3.0, 4.5):
        th = f * th_d
        k = rodrigues(ray, np.array([0.3, 0.0, 1.0]), th)
        res = ld.arriving(0, 1, 10.0, 0.0, True, k, P)
        exact = 2 * P / (math.pi * w_l**2) * math.exp(-2 * (L * math.tan(th)) ** 2 / w_l**2)
        assert res['present']
        assert res['intensity_w_m2'] == near(exact, 1e-3)
        assert res['intensity_w_m2'] / i0 == near(math.exp(-2 * f * f), 1e-3)
        assert res['distance_m'] == near(L, 1e-15)
        np.testing.assert_allclose(res['k_from_i'], -ray, atol=1e-15)   # receiver at rest
    # power through the receiver plane: int I(r) 2 pi r dr with r = L theta
    th = np.linspace(0.0, 5 * th_d, 2001)[:-1] + 2.5 * th_d / 2000
    ints = [ld.arriving(0, 1, 10.0, 0.0, True, rodrigues(ray, np.array([1.0, 0, 0]), t), P)
            ['intensity_w_m2'] for t in th]
    power = float(np.sum(np.array(ints) * 2 * math.pi * (L * th) * L * (th[1] - th[0])))
    assert power == near(P, 1e-3)


def test_beam_pointed_too_far_or_laser_off_does_not_arrive(lp):
    """link.max_offset_divergences = 5: present at 4.99 theta_d, not at 5.01 (intensity 0);
    laser off: not present whatever the pointing."""
    assert lp.max_offset_div == 5.0
    ld = LinkDelay(lp, StaticPair(3.0e9))
    ray = np.array([0.0, 1.0, 0.0])
    for f, present in ((4.99, True), (5.01, False), (20.0, False)):
        k = rodrigues(ray, np.array([0, 0, 1.0]), f * lp.divergence_rad)
        res = ld.arriving(0, 1, 10.0, 0.0, True, k, 2.0)
        assert res['present'] is present
        assert res['offset_rad'] == near(f * lp.divergence_rad, 1e-5)    # acos: ~1e-11 rad at 1e-5
        assert (res['intensity_w_m2'] > 0) is present
    res = ld.arriving(0, 1, 10.0, 0.0, False, ray, 2.0)
    assert res['present'] is False and res['intensity_w_m2'] == 0.0


def test_offset_is_resolved_at_nanoradian_level(lp):
    """The emitter pointing error is the quantity fine pointing drives to the ~nrad level
    (QPD noise 10 nrad/sample): it must be reported to better than 1 % there."""
    ld = LinkDelay(lp, StaticPair(3.0e9))
    ray = np.array([0.0, 1.0, 0.0])
    for th in (1e-9, 5e-9, 1e-8, 3e-8, 1e-7):
        res = ld.arriving(0, 1, 10.0, 0.0, True, rodrigues(ray, np.array([0, 0, 1.0]), th), 2.0)
        assert res['offset_rad'] == near(th, 1e-2)


def test_moving_ends_point_ahead_and_apparent_direction(lp):
    """Emitter and receiver moving at 30 km/s across the ray: a beam emitted, in the emitter's
    frame, along the exact boost of the ray (i.e. with the point-ahead the aberration needs)
    arrives on axis (offset < 2 beta^2); emitted naively along the ray it misses by ~beta
    (1e-4 rad = 50 divergences) and does not arrive. The receiver sees the light coming from
    the emitter direction tilted towards its own velocity by beta (exact within 2 beta^2)."""
    v = np.array([3.0e4, 0.0, 0.0])
    beta = 3.0e4 / C
    ld = LinkDelay(lp, StaticPair(3.0e9, v0=v, v1=-v))
    ray = np.array([0.0, 1.0, 0.0])
    k_rest = boost_direction(ray, v)            # what the emitter must aim at in its frame
    res = ld.arriving(0, 1, 10.0, 0.0, True, k_rest, 2.0)
    assert res['present'] and res['offset_rad'] < 2 * beta**2
    naive = ld.arriving(0, 1, 10.0, 0.0, True, ray, 2.0)
    assert not naive['present'] and naive['offset_rad'] == near(beta, 1e-3)
    apparent = -boost_direction(ray, -v)        # receiver velocity -v
    assert np.linalg.norm(res['k_from_i'] - apparent) < 2 * beta**2
    assert res['k_from_i'][0] < 0                # towards the receiver's motion (-x)
    assert angle(res['k_from_i'], -ray) == near(beta, 1e-3)


def test_link_params_validation():
    with pytest.raises(ConfigError):
        LinkParams.from_params(params({'link.delay_mode': 'instant'}))
    with pytest.raises(ConfigError):
        LinkParams.from_params(params({'payload.beam_waist_m': 0.0}))
    fixed = LinkDelay(LinkParams.from_params(params({'link.delay_mode': 'fixed'})), None,
                      orb.light_time_receive)
    assert fixed.emission_time(0, 1, 123.4) == pytest.approx(123.4 - 10.0, abs=1e-12)


def test_link_delay_emission_time_from_the_ephemeris(eph, lp):
    ld = LinkDelay(lp, eph, orb.light_time_receive)
    for e, r in LINKS:
        for t_r in (15.0, 3000.0):
            assert abs(ld.emission_time(e, r, t_r) - (t_r - fixed_point_receive(eph, e, r, t_r))) < 2e-12


# ================================================================== LinkModule
N_STEPS = 300                  # 30 s: receiver steps with t_e > 0 from k = 101 on
DT = 0.1
D0, D1 = 1.0e-6, 2.0e-8        # pointing error of every bench: D0 + D1 * step [rad]: 1-7 µrad,
                               # inside 5 theta_d = 10 µrad and away from 0 (where acos is coarse)
LASER_WINDOW = (120, 180)      # A1 (A -> B) emits only in these steps


@pytest.fixture(scope='module')
def link_run(eph):
    """Drive the LinkModule as the kernel does (every spacecraft's truth of step k, then
    produce) with synthetic emissions: each bench aims at its remote spacecraft with the
    exact point-ahead (boost of the emission-time ray), tilted by D0 + D1 k about a fixed axis
    normal to the ray. Returns the module, the emitted directions and the produced records."""
    return drive_link(params({'sim.duration_s': N_STEPS * DT}), eph)


def drive_link(p, eph):
    """link_run's drive with the parameters ``p``."""
    mod = LinkModule(p, None, RunInfo(p), ephemeris=eph)
    codec = codec_for('gw_msgs/SpacecraftTruth')
    k_emit = {}                                  # (e, bench, step) -> k_i
    beams = {s: {} for s in range(3)}
    clocks = []
    for k in range(N_STEPS):
        t = k * DT
        ins = {}
        for e in range(3):
            arr = codec.template('')
            m = arr[0]
            m['step'] = k
            r_e, v_e = eph.state(e, t)
            m['r_i_m'], m['v_i_mps'] = r_e, v_e
            for b in (1, 2):
                r = G.remote_of(e, b)
                dt_emit = fixed_point_emit(eph, e, r, t)
                ray = unit(eph.pos(r, t + dt_emit) - r_e)
                tilt_axis = unit(np.cross(ray, [0.0, 0.0, 1.0]))
                k_i = boost_direction(rodrigues(ray, tilt_axis, D0 + D1 * k), v_e)
                k_emit[(e, b, k)] = k_i
                o = m['bench_out'][b - 1]
                o['sc'], o['bench'] = e, b
                o['r_i_m'], o['v_i_mps'], o['k_i'] = r_e, v_e, k_i
                o['power_w'] = 2.0
                o['laser_on'] = not (e == 0 and b == 1) or LASER_WINDOW[0] <= k < LASER_WINDOW[1]
            ins[f'truth_{"abc"[e]}'] = m
        produced = [(name, arr) for name, arrs in mod.step(k, ins).items() for arr in arrs]
        assert mod.counters.get('rejected_emissions', 0) == 0
        for name, arr in produced:
            if name == 'clock':
                clocks.append(arr[0]['clock'].copy())
                continue
            r = 'abc'.index(name[-1])
            step = int(arr[0]['step'])
            assert step not in beams[r]
            beams[r][step] = arr[0].copy()
        # the kernel consumes the beams of step k right after this step()
        for r in range(3):
            assert k in beams[r], (r, k)
        assert len(clocks) == k + 1
    assert mod.finished()
    return mod, k_emit, beams, clocks


def test_link_module_produces_every_step_in_time(link_run):
    mod, _, beams, clocks = link_run
    for r in range(3):
        assert sorted(beams[r]) == list(range(N_STEPS))
    for k, c in enumerate(clocks):
        assert (int(c['sec']), int(c['nanosec'])) == divmod(k * 100_000_000, 1_000_000_000)


def test_link_module_beam_arrives_after_the_light_time(link_run, eph):
    """Receiver r, bench i, step k gets the beam of the bench of e = remote_of(r, i) that
    points at r, emitted at t_k - dt(t_k) with dt from the direct fixed point (time-varying):
    light_time_s within 1e-9 s, t_emit within 1 ns of its rounding, from_sc/from_bench per
    the geometry docstring (A1->B, A2->C, B1->C, B2->A, C1->A, C2->B)."""
    _, _, beams, _ = link_run
    pairs = {(1, 2): (0, 1), (2, 1): (0, 2), (2, 2): (1, 1), (0, 1): (1, 2), (0, 2): (2, 1),
             (1, 1): (2, 2)}                 # (receiver, bench) -> (emitter, emitter bench)
    lts = {}
    for r in range(3):
        for k in range(0, N_STEPS, 7):
            for i in range(2):
                a = beams[r][k]['bench'][i]
                e, eb = pairs[(r, i + 1)]
                assert (int(a['from_sc']), int(a['from_bench'])) == (e, eb)
                dt = fixed_point_receive(eph, e, r, k * DT)
                assert abs(a['light_time_s'] - dt) < 1e-9
                t_e_ns = round((k * DT - dt) * 1e9)
                if t_e_ns >= 0:
                    got = int(a['t_emit']['sec']) * 1_000_000_000 + int(a['t_emit']['nanosec'])
                    assert abs(got - t_e_ns) <= 1
                lts.setdefault((e, r), []).append(float(a['light_time_s']))
    # recomputed every step: A->B lengthens by ~4.5e-9 s per s (arm rate ~1.4 m/s), 1.3e-7 s
    # over the run, 100x the 1e-9 s agreement above
    assert np.ptp(lts[(0, 1)]) > 5e-8
    # and the two directions of one arm differ by ~1e-3 s (moving constellation)
    assert abs(np.mean(lts[(0, 1)]) - np.mean(lts[(1, 0)])) > 1e-4


def test_link_module_carries_the_pointing_error_at_emission_time(link_run, eph):
    """The arriving offset is the emitter's pointing error D0 + D1 * t_e/dt at the emission
    time: the synthetic emitters aim with the exact boost, the link converts to first order,
    which leaves terms of order beta^2 = 1e-8 (seen: 1.8e-9); tolerance 1e-8 = half a step of
    the ramp (no delay would be off by 100 steps = 2e-6). Against the
    direction interpolated between the two emitted steps bracketing t_e (before t = 0: step 0),
    evaluated with the link's first-order emission aberration, it agrees to
    5e-10 + 6e-16 / offset: the code's acos of a rounded dot product (~5 ulp of 1.1e-16)
    resolves 6e-16 / offset rad (5e-10 at 1 µrad; before t_e = 0 the held step-0 direction
    misses the turning ray by only ~0.2 µrad, hence the offset-dependent term). That pins t_e
    to ~0.05 step: the 0.18 step between the ephemeris and a fixed 10 s delay is 3.6e-9."""
    _, k_emit, beams, _ = link_run
    pairs = {(r, i): (G.remote_of(r, i), G.bench_towards(G.remote_of(r, i), r))
             for r in range(3) for i in (1, 2)}
    n_checked = 0
    for r in range(3):
        for k in range(0, N_STEPS, 3):
            t_r = k * DT
            for i in (1, 2):
                e, eb = pairs[(r, i)]
                a = beams[r][k]['bench'][i - 1]
                dt = fixed_point_receive(eph, e, r, t_r)
                t_e = t_r - dt
                x = max(t_e / DT, 0.0)
                s0 = int(math.floor(x))
                f = x - s0
                k0 = k_emit[(e, eb, s0)]
                k_int = unit((1 - f) * k0 + f * k_emit[(e, eb, s0 + 1)]) if f > 0 else k0
                r_e, v_e = eph.state(e, t_e)
                n = unit(eph.pos(r, t_r) - r_e)
                expected = angle(emitted_axis_inertial(k_int, v_e), n)
                assert abs(a['offset_rad'] - expected) < 5e-10 + 6e-16 / expected, (r, i, k)
                if t_e > 0:
                    assert abs(a['offset_rad'] - abs(D0 + D1 * x)) < 1e-8, (r, i, k)
                n_checked += 1
    assert n_checked == 3 * 2 * len(range(0, N_STEPS, 3))


def test_link_module_laser_switching_reaches_the_receiver_one_light_time_later(link_run, eph):
    """A1 emits only during steps 120-179. B's bench 2 (towards A) sees it present exactly at
    the receiver steps whose emission step floor((t_k - dt)/dt_step) is in that window:
    k = 221 ... 280 for dt = 10.018 s (a fixed 10 s delay would give 220 ... 279). Other
    benches keep receiving. Present beams carry the Gaussian intensity of their offset and
    distance (rel 1e-6); absent ones intensity 0. The receiver's apparent direction is the
    reversed ray aberrated by its velocity (exact boost within 2 beta^2, beta = 1e-4)."""
    _, _, beams, _ = link_run
    lp = LinkParams.from_params(P0)
    th = lp.divergence_rad
    present_steps = []
    for k in range(N_STEPS):
        t_r = k * DT
        dt = fixed_point_receive(eph, 0, 1, t_r)
        s0 = math.floor((t_r - dt) / DT)
        on = LASER_WINDOW[0] <= s0 < LASER_WINDOW[1]
        a = beams[1][k]['bench'][1]
        assert bool(a['present']) is on, k
        if a['present']:
            present_steps.append(k)
        r_e, _ = eph.state(0, t_r - dt)
        r_r, v_r = eph.state(1, t_r)
        L = np.linalg.norm(r_r - r_e)
        if on:
            exp_i = 2 * 2.0 / (math.pi * (th * L) ** 2) * math.exp(-2 * (a['offset_rad'] / th) ** 2)
            assert a['intensity_w_m2'] == near(exp_i, 1e-6)
        else:
            assert a['intensity_w_m2'] == 0.0
        apparent = -boost_direction(unit(r_r - r_e), v_r)
        beta = np.linalg.norm(v_r) / C
        assert np.linalg.norm(np.asarray(a['k_from_i']) - apparent) < 2 * beta**2
        assert bool(beams[1][k]['bench'][0]['present'])           # C2 -> B always on
    assert present_steps == list(range(221, 281))


def test_link_module_rejects_out_of_order_emissions(eph):
    p = params({'sim.duration_s': 2.0})
    mod = LinkModule(p, None, RunInfo(p), ephemeris=eph)
    rec = codec_for('gw_msgs/SpacecraftTruth').template('')[0]
    assert mod.step(1, {'truth_a': rec}) == {}       # step 0 missing
    assert mod.counters['rejected_emissions'] == 1
    # nothing of step 0 can be produced before every spacecraft emitted it (clock waits)
    assert mod.step(0, {'truth_a': rec}) == {}
    assert mod.counters['rejected_emissions'] == 1
    assert mod.step(0, {'truth_a': rec}) == {}       # repeated
    assert mod.counters['rejected_emissions'] == 2
    assert mod.waiting_for()[0] == ('truth_b', 0)


def test_a_cut_beam_never_arrives_and_the_others_are_untouched(link_run, eph):
    """A laser link fault of the schedule (C's bench 2, towards B, cut for emissions in
    [2 s, 2.5 s): the truth's): B's bench 1 misses exactly the beams emitted in that window,
    one light time later; every other beam record is the nominal run's, value for value."""
    _, _, nominal, _ = link_run
    p = params({'sim.duration_s': N_STEPS * DT, 'faults.enabled': True,
                'faults.cut.spacecraft': 'c', 'faults.cut.unit': 'laser_link',
                'faults.cut.bench': 2, 'faults.cut.kind': 'interrupted',
                'faults.cut.start_s': 2.0, 'faults.cut.duration_s': 0.5})
    _, _, beams, _ = drive_link(p, eph)
    missed = []
    for r in range(3):
        for k in range(N_STEPS):
            a, b = beams[r][k], nominal[r][k]
            if r == 1:
                x = a['bench'][0]
                t_e = int(x['t_emit']['sec']) * 1_000_000_000 + int(x['t_emit']['nanosec'])
                if 2_000_000_000 <= t_e < 2_500_000_000:
                    assert not x['present'] and x['intensity_w_m2'] == 0.0
                    assert bool(b['bench'][0]['present'])
                    missed.append(k)
                    continue
            assert a['step'] == b['step'], (r, k)
            for f in a['bench'].dtype.names:
                np.testing.assert_array_equal(a['bench'][f], b['bench'][f], err_msg=f'{r} {k} {f}')
    assert len(missed) == 5 and missed[0] > 100            # ~10 s later, 5 steps of 0.1 s
