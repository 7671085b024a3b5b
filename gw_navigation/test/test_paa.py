"""Point-ahead angles (gw_navigation.paa, reference paper eqs 9-11).

The references here are written independently of the module: light times by bisection on
|r_R(t) - r_E(t - dt)| = c dt, a two-body Kepler propagation of its own, the aberration as a
4x4 Lorentz boost of the photon's null 4-vector, and the literal eqs 10-11 (projection onto
the plane S) for the magnitudes of the components.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.params import load_node_params
from gw_dynamics.models import geometry as G
from gw_dynamics.models.link import core as link
from gw_dynamics.models.orbits import core as orb
from gw_navigation import paa as PAA
from navkit import bisect, boost, unit

CONFIG = Path(__file__).resolve().parents[2] / 'gw_dynamics' / 'config' / 'orbits.yaml'
C = orb.C_MPS
YEAR_S = 365.25 * 86400.0
RNG = np.random.default_rng(20340321)
#: First-order rest-frame values for the rigid design (Omega = 2 pi / yr).
OMEGA_L_C = math.sqrt(orb.GM_SUN_M3PS2 / orb.AU_M ** 3) * 3.0e9 / C


def config(planets=True):
    p = load_node_params([CONFIG], '/sc_a/plant')        # the truth's orbits
    p['orbit']['planets'] = planets
    return orb.OrbitConfig.from_params(p)


@pytest.fixture(scope='module')
def eph_year():
    """One year, Sun + planets, computed (not cached) once for the module (~0.5 s)."""
    return orb.Ephemeris.compute(config(True), -60.0, YEAR_S + 60.0)


@pytest.fixture(scope='module')
def year(eph_year):
    t = np.arange(0.0, YEAR_S + 1.0, 3600.0)
    return (PAA.constellation_paa(eph_year, t, 'sc'), PAA.constellation_paa(eph_year, t, 'inertial'))


# ----------------------------------------------------------------------------- references
def reference_bench(pos, vel, sc, t, frame='sc'):
    """(paa, |ip|, |op|, signed ip, signed op) of both benches of ``sc`` at ``t`` from
    position/velocity functions pos(k, t), vel(k, t): bisection light times, Lorentz boost,
    literal eqs 9-11 (magnitudes) and explicit signs."""
    r_i = pos(sc, t)
    n_lr, n_ls = {}, {}
    for b in (1, 2):
        j = (sc + b) % 3
        dt_r = bisect(lambda dt: np.linalg.norm(r_i - pos(j, t - dt)) - C * dt)
        dt_e = bisect(lambda dt: np.linalg.norm(pos(j, t + dt) - r_i) - C * dt)
        n_lr[b] = unit(pos(j, t - dt_r) - r_i)
        n_ls[b] = unit(pos(j, t + dt_e) - r_i)
        if frame == 'sc':
            n_lr[b] = -boost(-n_lr[b], vel(sc, t))
            n_ls[b] = boost(n_ls[b], vel(sc, t))
    ez = unit(np.cross(n_lr[2], n_lr[1]))
    out = {}
    for b in (1, 2):
        lr, ls = n_lr[b], n_ls[b]
        paa = math.asin(np.linalg.norm(np.cross(lr, ls)))                       # eq 9
        pro = unit(ls - (ls @ ez) * ez)
        ip_abs = math.asin(np.linalg.norm(np.cross(lr, pro)))                   # eq 10
        op_abs = math.asin(np.linalg.norm(np.cross(ls, pro)))                   # eq 11
        ip = math.copysign(ip_abs, np.cross(lr, pro) @ ez)
        op = math.copysign(op_abs, ls @ ez)
        out[b] = (paa, ip_abs, op_abs, ip, op)
    return out


def kepler_from_state(r0, v0, mu=orb.GM_SUN_M3PS2):
    """Two-body propagator built from one state: returns pos(t), vel(t) (t from the state)."""
    h = np.cross(r0, v0)
    rn = np.linalg.norm(r0)
    e_vec = np.cross(v0, h) / mu - r0 / rn
    e = np.linalg.norm(e_vec)
    a = 1.0 / (2.0 / rn - v0 @ v0 / mu)
    p_hat = e_vec / e
    q_hat = np.cross(h / np.linalg.norm(h), p_hat)
    n = math.sqrt(mu / a ** 3)
    ecc0 = math.atan2((r0 @ v0) / math.sqrt(mu * a), 1.0 - rn / a)
    m0 = ecc0 - e * math.sin(ecc0)
    b = math.sqrt(1.0 - e * e)

    def ecc_anomaly(t):
        m = m0 + n * t
        ecc = m
        for _ in range(50):
            d = (ecc - e * math.sin(ecc) - m) / (1.0 - e * math.cos(ecc))
            ecc -= d
            if abs(d) < 1e-16:
                break
        return ecc

    def pos(t):
        ecc = ecc_anomaly(t)
        return a * (math.cos(ecc) - e) * p_hat + a * b * math.sin(ecc) * q_hat

    def vel(t):
        ecc = ecc_anomaly(t)
        rate = n / (1.0 - e * math.cos(ecc))
        return -a * math.sin(ecc) * rate * p_hat + a * b * math.cos(ecc) * rate * q_hat
    return pos, vel


# ----------------------------------------------------------------------------- aberration
def test_aberration_is_the_exact_lorentz_transformation():
    for speed in (3.0e4, 0.3 * C, 0.9 * C):
        for _ in range(20):
            k = unit(RNG.normal(size=3))
            v = unit(RNG.normal(size=3)) * speed
            np.testing.assert_allclose(PAA.aberrate(k, v), boost(k, v), atol=2e-15)
    # at 30 km/s it agrees with the first-order formula of gw_dynamics.models.link.core to O(beta^2)
    k = unit(RNG.normal(size=3))
    v = unit(RNG.normal(size=3)) * 3.0e4
    d = np.linalg.norm(PAA.aberrate(k, v) - link.aberrate(k, v))
    assert 1e-11 < d < 2e-8
    # vectorised, and the identity at rest
    ks = np.stack([unit(RNG.normal(size=3)) for _ in range(5)])
    np.testing.assert_allclose(PAA.aberrate(ks, np.zeros(3)), ks, atol=1e-16)
    # the apparent source of an incoming photon moves towards the velocity, the rest-frame
    # emission direction away from it
    n = np.array([1.0, 0.0, 0.0])
    v = np.array([0.0, 3.0e4, 0.0])
    n_lr, n_ls = PAA.to_rest_frame(n, n, v)
    assert n_lr[1] == pytest.approx(1e-4, rel=1e-3) and n_ls[1] == pytest.approx(-1e-4, rel=1e-3)


# ----------------------------------------------------------------------------- eqs 9-11
def test_decomposition_of_synthetic_vectors():
    # known answers in a fixed frame
    x, y, z = np.eye(3)
    eps = 2.0e-6
    paa, ip, op = PAA.decompose(x, np.array([math.cos(eps), math.sin(eps), 0.0]), z)
    assert (paa, ip, op) == pytest.approx((eps, eps, 0.0), rel=1e-12, abs=1e-20)
    paa, ip, op = PAA.decompose(x, np.array([math.cos(eps), 0.0, math.sin(eps)]), z)
    assert (paa, ip, op) == pytest.approx((eps, 0.0, eps), rel=1e-12, abs=1e-20)
    paa, ip, op = PAA.decompose(x, np.array([math.cos(eps), -math.sin(eps), 0.0]), z)
    assert ip == pytest.approx(-eps, rel=1e-12)
    paa, ip, op = PAA.decompose(x, np.array([math.cos(eps), 0.0, -math.sin(eps)]), z)
    assert op == pytest.approx(-eps, rel=1e-12)
    # the plane normal is z_b of eq 12: bench 1 at +30 deg, bench 2 at -30 deg about it
    v1 = G.r_b_t(1) @ x
    v2 = G.r_b_t(2) @ x
    np.testing.assert_allclose(PAA.plane_normal(v1, v2), z, atol=1e-15)
    np.testing.assert_allclose(PAA.plane_normal(v1, v2), G.desired_frame(v1, v2)[:, 2], atol=1e-15)
    # random frames, angles from 1e-7 rad to 0.5 rad, vectorised
    n = 400
    ez = np.stack([unit(RNG.normal(size=3)) for _ in range(n)])
    ex = np.stack([unit(np.cross(e, RNG.normal(size=3))) for e in ez])
    ey = np.cross(ez, ex)
    mag = 10.0 ** RNG.uniform(-7, math.log10(0.5), size=(2, n))
    ip_true = mag[0] * RNG.choice([-1, 1], n)
    op_true = mag[1] * RNG.choice([-1, 1], n)
    ls = (np.cos(op_true) * np.cos(ip_true))[:, None] * ex + \
        (np.cos(op_true) * np.sin(ip_true))[:, None] * ey + np.sin(op_true)[:, None] * ez
    paa, ip, op = PAA.decompose(ex, ls, ez)
    np.testing.assert_allclose(ip, ip_true, rtol=1e-9, atol=1e-16)
    np.testing.assert_allclose(op, op_true, rtol=1e-9, atol=1e-16)
    # recombination: cos PAA = cos ip cos op, i.e. sin^2 PAA = sin^2 ip + sin^2 op - sin^2 ip sin^2 op
    s2 = np.sin(paa) ** 2
    np.testing.assert_allclose(s2, np.sin(ip) ** 2 + np.sin(op) ** 2 - np.sin(ip) ** 2 * np.sin(op) ** 2,
                               rtol=1e-9)
    # against the literal eqs 9-11 (magnitudes)
    for k in range(0, n, 37):
        pro = unit(ls[k] - (ls[k] @ ez[k]) * ez[k])
        assert paa[k] == pytest.approx(math.asin(np.linalg.norm(np.cross(ex[k], ls[k]))), rel=1e-9)
        assert abs(ip[k]) == pytest.approx(math.asin(np.linalg.norm(np.cross(ex[k], pro))), rel=1e-8)
        assert abs(op[k]) == pytest.approx(math.asin(np.linalg.norm(np.cross(ls[k], pro))), rel=1e-8)


def test_outward_convention_flips_bench_2_only():
    assert PAA.inplane_outward(1, 2e-6) == 2e-6 and PAA.inplane_outward(2, 2e-6) == -2e-6
    with pytest.raises(ValueError):
        PAA.inplane_outward(3, 1.0)


# ----------------------------------------------------------------------------- ephemeris
def test_against_bisection_on_the_ephemeris():
    """Sun + planets: the module (Newton light times, vectorised) vs bisection and a Lorentz
    boost on the same ephemeris, in both frames. Tolerance 1e-13 rad (5e-8 of the PAA)."""
    t_mid = 200.0 * 86400.0
    eph = orb.Ephemeris.compute(config(True), t_mid - 2000.0, t_mid + 2000.0)
    times = t_mid + np.array([-1500.0, -7.3, 0.0, 911.25, 1500.0])
    for frame in PAA.FRAMES:
        res = PAA.constellation_paa(eph, times, frame)
        for k, t in enumerate(times):
            for sc in range(3):
                ref = reference_bench(eph.pos, eph.vel, sc, float(t), frame)
                for b in (1, 2):
                    row = PAA.BENCHES.index((sc, b))
                    paa, ip_abs, op_abs, ip, op = ref[b]
                    assert res.paa_rad[row, k] == pytest.approx(paa, abs=1e-13)
                    assert res.inplane_rad[row, k] == pytest.approx(ip, abs=1e-13)
                    assert res.outplane_rad[row, k] == pytest.approx(op, abs=1e-13)
                    assert abs(res.inplane_rad[row, k]) == pytest.approx(ip_abs, abs=1e-13)
                    assert abs(res.outplane_rad[row, k]) == pytest.approx(op_abs, abs=1e-13)


def test_against_independent_two_body_orbits():
    """Sun only: the ephemeris-based PAA vs an analytic Kepler propagation started from the
    t = 0 state (their positions agree to ~1 mm over days). Tolerance 1e-11 rad."""
    eph = orb.Ephemeris.compute(config(False), -60.0, 3.0 * 86400.0 + 60.0)
    props = [kepler_from_state(*eph.state(k, 0.0)) for k in range(3)]

    def pos(k, t):
        return props[k][0](t)

    def vel(k, t):
        return props[k][1](t)
    times = np.array([0.0, 1.3 * 86400.0, 3.0 * 86400.0])
    res = PAA.constellation_paa(eph, times)
    for k, t in enumerate(times):
        for sc in range(3):
            ref = reference_bench(pos, vel, sc, float(t))
            for b in (1, 2):
                row = PAA.BENCHES.index((sc, b))
                assert res.paa_rad[row, k] == pytest.approx(ref[b][0], abs=1e-11)
                assert res.inplane_rad[row, k] == pytest.approx(ref[b][3], abs=1e-11)
                assert res.outplane_rad[row, k] == pytest.approx(ref[b][4], abs=1e-11)
    assert np.all((res.paa_rad > 1.9e-6) & (res.paa_rad < 4.1e-6))


def test_result_layout_and_scalar_time(eph_year):
    r = PAA.constellation_paa(eph_year, 1000.0, keep_vectors=True)
    assert r.names == ['A1', 'A2', 'B1', 'B2', 'C1', 'C2']
    assert r.remotes == ['B', 'C', 'C', 'A', 'A', 'B']
    assert r.paa_rad.shape == (6, 1) and r.n_lr.shape == (6, 1, 3) and r.e_z.shape == (3, 1, 3)
    assert [(name, a, b) for name, a, b in r.link_ends()] == [('A-B', 0, 3), ('B-C', 2, 5), ('C-A', 4, 1)]
    assert np.all((r.light_time_lr_s > 9.9) & (r.light_time_lr_s < 10.1))
    assert np.all(np.abs(r.light_time_lr_s - r.light_time_ls_s) < 3e-3)
    assert np.all(np.abs(r.arm_m / 3e9 - 1.0) < 0.01)
    # the plane normal is -n of the triangle on every spacecraft (module docstring)
    n = orb.constellation_normal(eph_year, 1000.0)
    for i in range(3):
        assert r.e_z[i, 0] @ n == pytest.approx(-1.0, abs=1e-9)
    with pytest.raises(ValueError):
        PAA.constellation_paa(eph_year, 1000.0, frame='barycentric')
    with pytest.raises(orb.EphemerisRangeError):
        PAA.constellation_paa(eph_year, -55.0)          # the incident beam left before the span


def test_link_ends_over_a_year(year):
    """The two ends of each link over one year, hourly, rest frame: in-plane PAAs equal with
    the same sign about z_b (equal and opposite in the outward convention), out-of-plane equal
    and opposite; tolerance 1e-12 rad (5e-7 of the in-plane PAA, measured ~1.3e-13)."""
    sc, inertial = year
    for name, ra, rb in sc.link_ends():
        ia, ib = sc.inplane_rad[ra], sc.inplane_rad[rb]
        assert np.max(np.abs(ia - ib)) < 1e-12, name
        ba, bb = sc.benches[ra][1], sc.benches[rb][1]
        assert {ba, bb} == {1, 2}
        assert np.max(np.abs(PAA.inplane_outward(ba, ia) + PAA.inplane_outward(bb, ib))) < 1e-12
        assert np.max(np.abs(sc.outplane_rad[ra] + sc.outplane_rad[rb])) < 1e-12, name
        # heliocentric frame: in-plane nearly opposite (to the ~2-4 µrad rest-frame part) but
        # ~200 µrad large
        ja, jb = inertial.inplane_rad[ra], inertial.inplane_rad[rb]
        assert np.max(np.abs(ja)) > 1.9e-4 and np.max(np.abs(ja + jb)) < 4.5e-6
    # magnitudes against the first-order rigid-rotation values (Omega L / c, 2 sqrt 3 Omega L / c)
    assert np.all(np.abs(sc.inplane_rad.mean(axis=1) / OMEGA_L_C - 1.0) < 2e-3)
    assert np.all(np.ptp(sc.inplane_rad, axis=1) < 6e-8)
    assert np.all(np.abs(np.ptp(sc.outplane_rad, axis=1) / (2 * math.sqrt(3) * OMEGA_L_C) - 1.0) < 2e-3)
    assert np.all(np.abs(sc.outplane_rad.mean(axis=1)) < 5e-8)
    # heliocentric in-plane p-p: 4 v / c with the 29.8 km/s orbital speed
    assert np.all(np.abs(np.ptp(inertial.inplane_rad, axis=1) / 3.974e-4 - 1.0) < 3e-3)
    # recombination on real data
    np.testing.assert_allclose(np.cos(sc.paa_rad), np.cos(sc.inplane_rad) * np.cos(sc.outplane_rad),
                               rtol=0, atol=2e-16)


def test_rest_frame_matches_the_link_model(eph_year):
    """The simulator's link model (gw_dynamics.models.link.core, first-order aberration) agrees: a beam
    emitted along the rest-frame n_ls lands on the heliocentric ray to r_j(t + dt_ls) (offset
    < 5e-9 rad, the O(beta^2) error of the first-order formulas; without point-ahead, i.e.
    along n_lr, the offset is the PAA, 2-4 µrad), the incident beam appears along n_lr (same
    tolerance), and the PAA from link's first-order directions matches to 5e-12 rad (the
    second-order terms are common to both directions)."""
    t = np.array([0.0, 1e6, 2e7])
    r = PAA.constellation_paa(eph_year, t, 'sc', keep_vectors=True)
    for row, (i, b) in enumerate(r.benches):
        j = G.remote_of(i, b)
        for k, tk in enumerate(t):
            r_i, v_i = eph_year.state(i, tk)
            _, t_rec = orb.light_time_emit(eph_year, i, j, tk)
            ray_out = unit(eph_year.pos(j, t_rec) - r_i)
            axis = link.emitted_axis_inertial(r.n_ls[row, k], v_i)
            assert np.linalg.norm(np.cross(axis, ray_out)) < 5e-9
            axis0 = link.emitted_axis_inertial(r.n_lr[row, k], v_i)
            assert np.linalg.norm(np.cross(axis0, ray_out)) > 1.9e-6
            _, t_em = orb.light_time_receive(eph_year, j, i, tk)
            ray_in = unit(r_i - eph_year.pos(j, t_em))
            k_from = -link.aberrate(ray_in, v_i)
            assert np.linalg.norm(k_from - r.n_lr[row, k]) < 5e-9
            k_emit = link.aberrate(ray_out, v_i)
            paa1 = math.atan2(np.linalg.norm(np.cross(k_from, k_emit)), k_from @ k_emit)
            assert paa1 == pytest.approx(r.paa_rad[row, k], abs=5e-12)


# ----------------------------------------------------------------------------- PAAM
def test_paam_helpers_match_geometry_paam_rotation():
    x = np.array([1.0, 0.0, 0.0])
    for _ in range(50):
        a, e = RNG.uniform(-0.5, 0.5, size=2)
        d = G.paam_rotation(a, e) @ x
        np.testing.assert_allclose(PAA.paam_emitted_direction(a, e), d, atol=1e-16)
        assert PAA.paam_angles_for_direction(d) == pytest.approx((a, e), abs=1e-15)
        assert PAA.paam_angles_for_direction(3.0 * d) == pytest.approx((a, e), abs=1e-15)
    # positive out-of-plane tilts towards +z_T, positive in-plane turns towards +y_T
    assert (G.paam_rotation(0.0, 1e-6) @ x)[2] > 0 and (G.paam_rotation(1e-6, 0.0) @ x)[1] > 0
    ip, op = np.array([1e-6, -2e-6]), np.array([3e-6, 0.0])
    pin, pout = PAA.paam_angles(ip, op)
    np.testing.assert_array_equal(pin, ip)
    np.testing.assert_array_equal(pout, op)


def test_paam_command_turns_the_incident_direction_onto_n_ls(year, eph_year):
    """Attitude and MOSA2 angle from eqs 12-14 on the incident beams (geometry.desired_attitude),
    then the PAAM command from paam_angles: the emitted beam (geometry.emission_direction_b)
    is n_ls, the unrotated axis is n_lr. Tolerance 1e-13 rad on 2-4 µrad angles."""
    sc_year, _ = year
    for tk in (0.0, 90.0 * 86400.0, 300.0 * 86400.0 + 1234.5):
        r = PAA.constellation_paa(eph_year, tk, keep_vectors=True)
        for i in range(3):
            rows = {b: PAA.BENCHES.index((i, b)) for b in (1, 2)}
            q, alpha = G.desired_attitude(r.n_lr[rows[1], 0], r.n_lr[rows[2], 0])
            r_ib = Q.dcm(q)
            np.testing.assert_allclose(r_ib[:, 2], r.e_z[i, 0], atol=1e-14)     # z_b = e_z
            for b, row in rows.items():
                n_lr, n_ls = r.n_lr[row, 0], r.n_ls[row, 0]
                axis = r_ib @ G.emission_direction_b(b, alpha)
                assert np.linalg.norm(axis - n_lr) < 1e-13
                lam, eta, _ = G.aoa_of_direction(n_lr, q, b, alpha)
                assert abs(lam) < 1e-13 and abs(eta) < 1e-13
                pin, pout = PAA.paam_angles(r.inplane_rad[row, 0], r.outplane_rad[row, 0])
                k_i = r_ib @ G.emission_direction_b(b, alpha, float(pin), float(pout))
                assert np.linalg.norm(k_i - n_ls) < 1e-13
                # the MOSA frame of the module is the one of geometry for this attitude
                r_it = r_ib @ G.r_b_t(b, alpha)
                np.testing.assert_allclose(PAA.mosa_frame(n_lr, r.e_z[i, 0]), r_it, atol=1e-13)
                # general MOSA frame: the angles recover the direction's azimuth/elevation
                a2, e2 = PAA.paam_angles_for_direction(r_it.T @ n_ls)
                assert float(a2) == pytest.approx(float(pin), abs=1e-13)
                assert float(e2) == pytest.approx(float(pout), abs=1e-13)
