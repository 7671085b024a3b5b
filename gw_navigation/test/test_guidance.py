"""Guidance (gw_navigation.guidance): desired attitude, pointing errors, PAA and PAAM command
against geometry built independently here.

References written for these tests, sharing nothing with the code under test but the frame
definitions of gw_dynamics.models.geometry's docstring and the ephemeris positions: light times by
bisection on |r_i(t) - r_j(t -+ dt)| = c dt, the aberration as a 4x4 Lorentz boost of the
photon's null 4-vector, the desired attitude by TRIAD from the two bench axes, the MOSA
frames and the angles of arrival from explicit rotation matrices (eq 15).
"""
import math

import numpy as np
import pytest

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.module import RunInfo
from gw_dynamics.framework.params import load_node_params
from gw_dynamics.models.orbits.core import ephemeris_for
from gw_dynamics.runner.spec import config_files
from gw_navigation.guidance import Guidance, eq18, slerp
from navkit import bisect, boost, unit

C = 299_792_458.0
X = np.array([1.0, 0.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])
TIMES = (0.0, 37.3, 1234.56, 3999.9)


def params(sc='a', **over):
    return load_node_params(config_files(), f'/sc_{sc}/navigation', over)


def truth(sc='a', **over):
    """The universe's parameters (orbits, payload, link: what the link delay simulates)."""
    return load_node_params(config_files(), f'/sc_{sc}/plant', over)


@pytest.fixture(scope='module')
def eph():
    """The ground's ephemeris navigation guides with, built as the kernel builds it
    (gw_dynamics.models.orbits.core.ephemeris_for of its on-board orbit knowledge)."""
    p = params()
    return ephemeris_for(p, RunInfo(p).clock, 'onboard.orbit')


@pytest.fixture(scope='module')
def guid(eph):
    return {sc: Guidance(sc, eph, 10.0) for sc in range(3)}


# ----------------------------------------------------------------------------- references
def angle(a, b):
    return math.atan2(np.linalg.norm(np.cross(a, b)), float(a @ b))


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot(axis, a):
    """Rotation matrix by angle a about unit axis (Rodrigues)."""
    k = np.asarray(axis, float)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * kx @ kx


def r_bt(bench, alpha=0.0):
    """MOSA frame -> body (geometry docstring): MOSA1 at +30 deg about z_b, MOSA2 at
    -30 deg + alpha."""
    return rz(math.pi / 6) if bench == 1 else rz(-math.pi / 6 + alpha)


def directions(eph, sc, bench, t):
    """Brute-force directions of a bench at t. Returns the apparent direction of the
    incoming beam in the spacecraft's rest frame (where the remote was one light time ago,
    aberrated by the own velocity), the rest-frame emission direction that reaches the
    remote one light time later, and the intermediate (light time only) directions."""
    j = (sc + bench) % 3
    r_i, v_i = eph.pos(sc, t), eph.vel(sc, t)
    dt_r = bisect(lambda dt: np.linalg.norm(r_i - eph.pos(j, t - dt)) - C * dt)
    dt_e = bisect(lambda dt: np.linalg.norm(eph.pos(j, t + dt) - r_i) - C * dt)
    n_lr = unit(eph.pos(j, t - dt_r) - r_i)          # towards where j was when it emitted
    n_ls = unit(eph.pos(j, t + dt_e) - r_i)          # towards where j will be on reception
    return {'lr': -boost(-n_lr, v_i), 'ls': boost(n_ls, v_i), 'lr_inertial': n_lr,
            'ls_inertial': n_ls, 'dt_r': dt_r, 'dt_e': dt_e, 'remote': j,
            'now': unit(eph.pos(j, t) - r_i)}


def triad_attitude(v1, v2):
    """R_ib putting bench 1's axis on v1 and z_b along v2 x v1 (eqs 12-13); alpha putting
    bench 2's axis on v2 (eq 14). TRIAD: body triad (a1, z x a1, z) onto (v1, n x v1, n)."""
    n = unit(np.cross(v2, v1))
    a1 = r_bt(1) @ X
    body = np.c_[a1, np.cross(Z, a1), Z]
    inert = np.c_[unit(v1), np.cross(n, unit(v1)), n]
    r_ib = inert @ body.T
    v2_b = r_ib.T @ v2
    assert abs(v2_b[2]) < 1e-14                     # v2 lies in the benches' plane
    alpha = math.atan2(v2_b[1], v2_b[0]) + math.pi / 6
    return r_ib, alpha


def aoa(r_ib, bench, alpha, v_i):
    """Angles of arrival of a beam coming from v_i (eq 15: the reversed beam is
    [1, -lambda, eta] in the MOSA frame)."""
    v_t = r_bt(bench, alpha).T @ r_ib.T @ v_i
    return -v_t[1] / v_t[0], v_t[2] / v_t[0]


def body_rotation(axis, delta):
    return rot(np.eye(3)[axis], delta)


# ----------------------------------------------------------------------------- directions
@pytest.mark.parametrize('sc', [0, 1, 2])
def test_desired_directions_are_light_time_and_aberration_corrected(eph, guid, sc):
    """The desired axes are the rest-frame apparent directions of the incoming beams: the
    remote where it was one light time ago, aberrated by the own velocity. Brute force
    agrees to the interpolation error between anchors (measured ~6e-13 rad; bound 1e-11).
    Both corrections are really in: without the aberration the direction is off by
    |v_i,perp| / c (1e-6 to 1e-4 rad, depending on how the line of sight lies to the
    30 km/s orbital velocity), and the result is not the instantaneous direction."""
    for t in TIMES:
        ref = guid[sc].reference(t)
        for b in (1, 2):
            d = directions(eph, sc, b, t)
            # where the remote was: the light-time equation holds for the emission point
            r_i = eph.pos(sc, t)
            assert np.linalg.norm(r_i - eph.pos(d['remote'], t - d['dt_r'])) == \
                pytest.approx(C * d['dt_r'], rel=1e-14)
            assert 9.9 < d['dt_r'] < 10.1
            v = ref['v'][b - 1]
            assert abs(np.linalg.norm(v) - 1) < 1e-15
            assert angle(v, d['lr']) < 1e-11, (t, b, angle(v, d['lr']))
            # the aberration: |v_perp| / c with v the spacecraft's heliocentric velocity
            v_i = eph.vel(sc, t)
            v_perp = np.linalg.norm(v_i - (v_i @ d['lr_inertial']) * d['lr_inertial'])
            assert angle(v, d['lr_inertial']) == pytest.approx(v_perp / C, rel=1e-3)
            assert v_perp / C > 5e-7                      # resolved: >> the 1e-11 agreement
            assert angle(v, d['now']) > 1e-7              # not the instantaneous direction


def test_desired_direction_is_where_the_link_model_delivers_the_beam(eph, guid):
    """The direction the beam appears to come from at the receiver, as the link model
    computes it (gw_dynamics.models.link.core: reversed propagation direction, first-order aberration by
    the receiver's velocity), agrees with the guidance direction to second order in v/c:
    (v/c)^2 ~ 1e-8 is the bound, ~2e-9 rad is measured, far below the fine-pointing
    threshold (1e-7 rad)."""
    from gw_dynamics.models.link.core import LinkDelay, LinkParams
    from gw_dynamics.models.orbits.core import light_time_receive
    p = truth()
    # the universe's light (truth orbits; the ground's ephemeris is the same orbit here)
    link = LinkDelay(LinkParams.from_params(p), ephemeris_for(p, RunInfo(p).clock), light_time_receive)
    for t in TIMES[1:]:
        for sc in range(3):
            ref = guid[sc].reference(t)
            for b in (1, 2):
                j = (sc + b) % 3
                t_e = link.emission_time(j, sc, t)
                arr = link.arriving(j, sc, t, t_e, True, np.array([1.0, 0.0, 0.0]), 1.0)
                beta = np.linalg.norm(eph.vel(sc, t)) / C
                assert angle(arr['k_from_i'], ref['v'][b - 1]) < beta ** 2
                assert angle(arr['k_from_i'], directions(eph, sc, b, t)['lr']) < beta ** 2


# ----------------------------------------------------------------------------- eqs 12-14
@pytest.mark.parametrize('sc', [0, 1, 2])
def test_desired_attitude_points_both_benches_at_the_remotes(eph, guid, sc):
    """eqs 12-14 by TRIAD on the brute-force directions: same attitude and MOSA2 angle, both
    optical axes on their remote, z_b along V_S2 x V_S1, and zero pointing error there."""
    for t in TIMES:
        ref = guid[sc].reference(t)
        v1, v2 = (directions(eph, sc, b, t)['lr'] for b in (1, 2))
        r_ib, alpha = triad_attitude(v1, v2)
        r_ref = Q.dcm(ref['q'])
        assert np.abs(r_ref - r_ib).max() < 2e-11
        assert ref['alpha'] == pytest.approx(alpha, abs=2e-11)
        assert angle(r_ref @ r_bt(1) @ X, v1) < 2e-11
        assert angle(r_ref @ r_bt(2, ref['alpha']) @ X, v2) < 2e-11
        assert angle(r_ref @ Z, unit(np.cross(v2, v1))) < 2e-11
        # eq 14 as printed (arcsin form: the opening angle is ~60 deg, below 90)
        assert ref['alpha'] == pytest.approx(math.pi / 3 - math.asin(np.linalg.norm(np.cross(v2, v1))),
                                             abs=2e-11)
        assert abs(ref['alpha']) < 0.02                   # breathing: ~+-0.4 deg
        err, a_err = Guidance.error_from_attitude(ref, Q.from_dcm(r_ib), alpha)
        assert np.abs(err).max() < 2e-11 and abs(a_err) < 2e-11


@pytest.mark.parametrize('axis', [0, 1, 2])
@pytest.mark.parametrize('delta', [1e-6, -3e-5, 2e-3])
def test_attitude_error_recovers_a_rotation_about_each_body_axis(guid, axis, delta):
    """The true attitude turned by delta about body axis x, y or z (R_ib R_axis(delta)) and
    MOSA2 off by a known angle: the error (theta, phi, psi) is that rotation, to second
    order (the rotation vector of q_ref* q is exact here; the bound delta^2 is generous)."""
    ref = guid[0].reference(321.0)
    r_true = Q.dcm(ref['q']) @ body_rotation(axis, delta)
    d_alpha = -0.7 * delta
    err, a_err = Guidance.error_from_attitude(ref, Q.from_dcm(r_true), ref['alpha'] + d_alpha)
    expected = delta * np.eye(3)[axis]
    assert np.abs(err - expected).max() <= max(delta * delta, 1e-15)
    assert a_err == pytest.approx(d_alpha, abs=1e-15)


# ----------------------------------------------------------------------------- eqs 15-18
def synthetic_ref(alpha, q=(0.8, -0.1, 0.3, 0.5)):
    """A reference of the same form with a chosen MOSA2 angle: the remote directions are
    where the benches point for attitude q and MOSA2 angle alpha."""
    q = Q.normalize(np.array(q, float))
    r = Q.dcm(q)
    return {'q': q, 'alpha': alpha, 'v': (r @ r_bt(1) @ X, r @ r_bt(2, alpha) @ X)}


def offset_case(guid, axis_vec, d_alpha, t=800.0, sc=0, ref=None):
    """True attitude = reference turned by the body rotation vector axis_vec, MOSA2 at the
    reference + d_alpha; the angles of arrival of both beams by brute force."""
    ref = guid[sc].reference(t) if ref is None else ref
    a = np.linalg.norm(axis_vec)
    r_true = Q.dcm(ref['q']) @ (rot(axis_vec / a, a) if a > 0 else np.eye(3))
    alpha = ref['alpha'] + d_alpha
    (l1, e1), (l2, e2) = (aoa(r_true, b, alpha if b == 2 else 0.0, ref['v'][b - 1]) for b in (1, 2))
    return ref, r_true, alpha, (l1, e1, l2, e2)


@pytest.mark.parametrize('axis', [0, 1, 2, 3])
def test_error_from_aoa_recovers_the_offset_exactly(guid, axis):
    """Both benches see their beam: the error from the angles of arrival alone (no star
    tracker) equals the attitude and MOSA2 offsets (the construction is exact, so round-off
    only, ~1e-15 relative to the offsets; a mix of all four for axis 3)."""
    for delta in (1e-7, 4e-5, 1e-3):
        vec = delta * (np.eye(3)[axis] if axis < 3 else np.array([0.6, -0.3, 0.75]))
        d_alpha = 0.0 if axis < 3 else -0.4 * delta
        if axis == 2:
            d_alpha = 0.5 * delta
        ref, _, alpha, (l1, e1, l2, e2) = offset_case(guid, vec, d_alpha)
        err, a_err = Guidance.error_from_aoa([l1, l2], [e1, e2], alpha)
        # the rotation vector of the error: exact up to round-off of the AoA (~1e-16 rad)
        assert np.abs(err - vec).max() < 1e-14 + 1e-9 * delta, (err, vec)
        assert a_err == pytest.approx(d_alpha, abs=1e-14 + 1e-9 * delta)


def aoa_jacobian(guid, ref):
    """Brute-force Jacobian of (lambda1, eta1, lambda2, eta2) with respect to
    (theta, phi, psi, d_alpha) about ``ref``."""
    h = 1e-7
    jac = np.zeros((4, 4))
    base = np.array(offset_case(guid, np.zeros(3), 0.0, ref=ref)[3])
    assert np.abs(base).max() < 1e-11                     # on the reference: centred beams
    for i in range(4):
        vec = h * np.eye(4)[i][:3]
        jac[:, i] = (np.array(offset_case(guid, vec, h if i == 3 else 0.0, ref=ref)[3]) - base) / h
    return jac


def test_eq18_is_the_small_angle_linearisation_of_the_aoa_geometry(guid):
    """The paper's eq 18 against the brute-force Jacobian of the angles of arrival, for the
    nominal 60 deg opening (MOSA2 at alpha = 0, which eq 18 assumes). Eq 18 maps the AoA to
    the *correction* (the rotation that brings the beams to the centre, eqs 16-17), i.e.
    minus the offset of the current attitude from the desired one (the code's convention,
    q_ref* (x) q and eq 14's alpha - alpha_ref); its residual is of second order (scales as
    delta^2)."""
    ref = synthetic_ref(0.0)
    jac = aoa_jacobian(guid, ref)
    # eqs 15-17 by hand for bench 1 at +30 deg and bench 2 at -30 deg:
    # lambda1 = psi, eta1 = phi cos30 - theta/2, lambda2 = psi + d_alpha, eta2 = phi cos30 + theta/2
    c = math.sqrt(3) / 2
    np.testing.assert_allclose(jac, [[0, 0, 1, 0], [-0.5, c, 0, 0], [0, 0, 1, 1], [0.5, c, 0, 0]],
                               atol=1e-6)
    m18 = np.array([eq18(*col) for col in np.eye(4)]).T
    np.testing.assert_allclose(m18 @ jac, -np.eye(4), atol=1e-6)
    residual = []
    for delta in (1e-5, 1e-4):
        vec = delta * np.array([0.5, -0.8, 0.3])
        d_alpha = 0.6 * delta
        *_, meas = offset_case(guid, vec, d_alpha, ref=ref)
        residual.append(np.abs(eq18(*meas) + np.r_[vec, d_alpha]).max())
    assert residual[1] / residual[0] == pytest.approx(100.0, rel=0.2)     # second order
    assert residual[0] < 1e-9                              # (1e-5)^2 x O(1)


def test_eq18_is_only_first_order_off_the_nominal_mosa2_angle(guid):
    """With MOSA2 off its nominal position (the breathing angle, here the run's ~4.7 mrad)
    the bench-2 row of eq 18 is off by O(alpha): eta2 = theta sin(30 deg - alpha) +
    phi cos(30 deg - alpha). Hence the code's exact construction (error_from_aoa), which has
    no such error (previous tests); eq 18 itself errs by ~alpha x delta."""
    ref = guid[0].reference(800.0)
    a = ref['alpha']
    assert 1e-3 < abs(a) < 0.02
    jac = aoa_jacobian(guid, ref)
    c = math.sqrt(3) / 2
    np.testing.assert_allclose(jac, [[0, 0, 1, 0], [-0.5, c, 0, 0], [0, 0, 1, 1],
                                     [math.sin(math.pi / 6 - a), math.cos(math.pi / 6 - a), 0, 0]],
                               atol=1e-6)
    delta = 1e-5
    vec = delta * np.array([0.5, -0.8, 0.3])
    *_, meas = offset_case(guid, vec, 0.6 * delta, ref=ref)
    res = np.abs(eq18(*meas) + np.r_[vec, 0.6 * delta]).max()
    assert 0.1 * abs(a) * delta < res < 2 * abs(a) * delta


def test_one_bench_fallback_with_a_perfect_estimate_recovers_the_offset(guid):
    """One bench sees its beam, the estimate is the truth: the error is the offset."""
    for bench in (1, 2):
        vec = np.array([2e-6, -5e-6, 3e-6])
        ref, r_true, alpha, (l1, e1, l2, e2) = offset_case(guid, vec, 1.5e-6)
        lam, eta = (l1, e1) if bench == 1 else (l2, e2)
        err, a_err = Guidance.error_one_bench(ref, bench, lam, eta, Q.from_dcm(r_true), alpha)
        assert np.abs(err - vec).max() < 1e-13
        assert a_err == pytest.approx(1.5e-6, abs=1e-13)


@pytest.mark.parametrize('bench', [1, 2])
def test_one_bench_fallback_replaces_that_bench_direction_by_the_measured_one(guid, bench):
    """The remote is not where the ephemeris says (a ground-navigation error eps across the
    line of sight) and the estimate is off the truth (star tracker error): the error equals
    eqs 12-14 (TRIAD here) with that bench's ephemeris direction replaced by its measured
    direction taken to inertial with the estimate. And the two angles this bench measures
    are carried exactly whatever the estimate error: the error rotation maps the measured
    direction onto the bench's axis."""
    ref = guid[1].reference(1500.0)
    v = list(ref['v'])
    v_true = rot(unit(np.cross(v[bench - 1], [0.3, 0.2, 0.9])), 4e-6) @ v[bench - 1]
    r_true = Q.dcm(ref['q']) @ rot(unit([1.0, 2.0, -1.0]), 7e-6)
    alpha_true = ref['alpha'] + 2e-6
    lam, eta = aoa(r_true, bench, alpha_true if bench == 2 else 0.0, v_true)
    r_est = r_true @ rot(unit([-0.5, 0.1, 0.4]), 6e-6)      # the estimate's error
    alpha_est = alpha_true + 3e-7
    q_est = Q.from_dcm(r_est)
    err, a_err = Guidance.error_one_bench(ref, bench, lam, eta, q_est, alpha_est)
    # brute force: measured direction in the body, to inertial with the estimate
    l_b = unit(r_bt(bench, alpha_est if bench == 2 else 0.0) @ np.array([1.0, -lam, eta]))
    v[bench - 1] = r_est @ l_b
    r_des, alpha_des = triad_attitude(v[0], v[1])
    e = r_des.T @ r_est                                    # body -> desired
    expected = Q.to_rotvec(Q.from_dcm(e))
    assert np.abs(err - expected).max() < 1e-12
    assert a_err == pytest.approx(alpha_est - alpha_des, abs=1e-12)
    # the bench's measurement, independent of the estimate error
    axis_des = r_bt(bench, alpha_des if bench == 2 else 0.0) @ X
    e_code = Q.dcm(Q.from_rotvec(err))
    assert angle(e_code @ l_b, axis_des) < 1e-12
    # and the physical pointing error of that bench is the measured angle
    assert angle(l_b, r_bt(bench, alpha_est if bench == 2 else 0.0) @ X) == \
        pytest.approx(math.hypot(lam, eta), rel=1e-6)


# ----------------------------------------------------------------------------- rates, PAA
def test_reference_rate_is_the_derivative_of_the_reference_attitude(eph, guid):
    """omega_b_ref_radps (body frame, dq/dt = q (x) [0, w] / 2) against a central difference
    of the exact desired attitude built by brute force (+-1 s): it is the mean rate over the
    10 s anchor interval, which differs from the instantaneous one by ~|w| x 10 s x 2 pi /
    yr ~ 1e-12 relative; the difference of directions known to ~1e-13 rad over 2 s limits
    the check to ~1e-6 relative: bound 1e-4 |w|. The inertial-frame rate is different (the
    body and inertial axes differ by tens of degrees), so the frame is tested too."""
    for sc in (0, 2):
        for t in (55.0, 2222.2):
            ref = guid[sc].reference(t)
            h = 1.0
            r_m = triad_attitude(*(directions(eph, sc, b, t - h)['lr'] for b in (1, 2)))[0]
            r_p = triad_attitude(*(directions(eph, sc, b, t + h)['lr'] for b in (1, 2)))[0]
            w_fd = Q.to_rotvec(Q.from_dcm(r_m.T @ r_p)) / (2 * h)
            w = ref['omega_b']
            assert 1e-7 < np.linalg.norm(w) < 1e-6              # ~ the triangle's rotation
            assert np.linalg.norm(w - w_fd) < 1e-4 * np.linalg.norm(w), (w, w_fd)
            w_inertial = Q.dcm(ref['q']) @ w
            assert np.linalg.norm(w_inertial - w_fd) > 0.1 * np.linalg.norm(w)


def test_reference_attitude_is_the_slerp_of_its_anchors_in_any_query_order(eph):
    """reference() keeps the rotation between two anchors once per interval: the attitude is
    slerp's, bit for bit, whatever the order of the queries (acquisition asks t - h, t + h)."""
    g = Guidance(0, eph, 10.0)
    rng = np.random.default_rng(4)
    for t in np.concatenate([np.arange(0.0, 40.0, 0.7), rng.uniform(0.0, 3000.0, 40)]):
        t = float(t)
        r = g.reference(t)
        i = int(math.floor(t / 10.0))
        a, b = g._anchor(i), g._anchor(i + 1)
        np.testing.assert_array_equal(r['q'], slerp(a['q'], b['q'], t / 10.0 - i))
        d = Q.mul(Q.conj(a['q']), b['q'])
        np.testing.assert_array_equal(r['omega_b'], Q.to_rotvec(d if d[0] >= 0 else -d) / 10.0)


def test_slerp_is_a_constant_rate_rotation_between_its_ends():
    rng = np.random.default_rng(3)
    q0 = Q.normalize(rng.normal(size=4))
    phi = np.array([0.3, -0.2, 0.5])
    q1 = Q.mul(q0, Q.from_rotvec(phi))
    for f in (0.0, 0.25, 0.5, 1.0):
        np.testing.assert_allclose(Q.to_rotvec(Q.mul(Q.conj(q0), slerp(q0, q1, f))), f * phi,
                                   atol=1e-14)
    # the short way round, whatever the sign of the quaternions
    np.testing.assert_allclose(Q.to_rotvec(Q.mul(Q.conj(q0), slerp(q0, -q1, 0.5))), 0.5 * phi,
                               atol=1e-14)


@pytest.mark.parametrize('sc', [0, 1, 2])
def test_paam_command_turns_the_beam_onto_the_point_ahead_direction(eph, guid, sc):
    """With the bench aligned on its incoming beam (the reference attitude) the PAAM command
    (in-plane, out-of-plane) applied as geometry docstring defines the PAAM (Rz(in) Ry(-out)
    on the MOSA axis) emits exactly towards where the remote will be one light time later
    (rest-frame emission direction, brute force): the command is the PAA components
    (eqs 9-11) it compensates. The total PAA is the angle of eq 9."""
    for t in TIMES:
        ref = guid[sc].reference(t)
        r_ib = Q.dcm(ref['q'])
        for b in (1, 2):
            d = directions(eph, sc, b, t)
            p_in, p_out = ref['paam'][2 * (b - 1)], ref['paam'][2 * (b - 1) + 1]
            assert (p_in, p_out) == (ref['paa'][b - 1][1], ref['paa'][b - 1][2])
            beam_t = np.array([math.cos(p_in) * math.cos(p_out), math.sin(p_in) * math.cos(p_out),
                               math.sin(p_out)])
            emitted = r_ib @ r_bt(b, ref['alpha'] if b == 2 else 0.0) @ beam_t
            assert angle(emitted, d['ls']) < 2e-11, angle(emitted, d['ls'])
            total = angle(d['lr'], d['ls'])
            assert ref['paa'][b - 1][0] == pytest.approx(total, abs=2e-12)
            assert 1e-6 < total < 1e-5                    # ~2.6 µrad (Fig. 5 scale)
            # without it the beam would miss by the PAA, > the divergence half-angle
            assert angle(r_ib @ r_bt(b, ref['alpha'] if b == 2 else 0.0) @ X, d['ls']) > 1e-6


def test_navigation_module_publishes_consistent_paa_and_pointing(eph, guid):
    """One NavigationModule step: paa_rad, paa_inplane_rad, paa_outplane_rad and
    paam_cmd_rad are the guidance values (and the PAAM command the in/out-of-plane PAA of
    each bench); the desired attitude and rate are the reference; with the star tracker
    reading the reference turned by a known rotation the error from the attitude is that
    rotation; with both CCDs seeing their beam the error comes from the angles of arrival;
    compensate_paa off leaves the PAAM at zero."""
    from gw_dynamics.bag.codec import codec_for
    from gw_dynamics.framework.module import quat
    from gw_navigation.navigation_module import POINT_AOA, POINT_ATTITUDE, NavigationModule

    def frame(k, q, alpha, ccd=None):
        fr = codec_for('gw_msgs/SensorFrame').template('J2000')[0]
        fr['step'] = k
        st = fr['star_tracker']
        st['q_bi_meas'] = (q[1], q[2], q[3], q[0])
        st['valid'], st['sigma_rad'] = True, 6.27e-6
        fr['grs']['valid'] = True
        fr['mosa_angle']['alpha_mosa2_rad'], fr['mosa_angle']['valid'] = alpha, True
        if ccd is not None:
            fr['ccd']['detected'] = [True, True]
            fr['ccd']['lambda_rad'] = [ccd[0], ccd[2]]
            fr['ccd']['eta_rad'] = [ccd[1], ccd[3]]
        return fr

    for compensate in (True, False):
        p = params(**{'navigation.pointing.compensate_paa': compensate})
        nav = NavigationModule(p, 0, RunInfo(p), ephemeris=eph)
        k = 1234
        t = k * nav.dt
        ref = guid[0].reference(t)
        vec = np.array([3e-6, -2e-6, 4e-6])
        r_true = Q.dcm(ref['q']) @ rot(unit(vec), np.linalg.norm(vec))
        m = nav.step(k, {'sensors': frame(k, Q.from_dcm(r_true), ref['alpha'] + 1e-6),
                         'cmd': None})['nav'][0]
        np.testing.assert_array_equal(m['paa_rad'], [ref['paa'][0][0], ref['paa'][1][0]])
        np.testing.assert_array_equal(m['paa_inplane_rad'], [ref['paa'][0][1], ref['paa'][1][1]])
        np.testing.assert_array_equal(m['paa_outplane_rad'], [ref['paa'][0][2], ref['paa'][1][2]])
        if compensate:
            ip, op = m['paa_inplane_rad'], m['paa_outplane_rad']
            np.testing.assert_array_equal(m['paam_cmd_rad'], [ip[0], op[0], ip[1], op[1]])
        else:
            np.testing.assert_array_equal(m['paam_cmd_rad'], np.zeros(4))
        assert np.linalg.norm(Q.to_rotvec(Q.mul(Q.conj(ref['q']), quat(m['q_bi_ref'])))) < 1e-15
        np.testing.assert_allclose(m['omega_b_ref_radps'], ref['omega_b'], rtol=1e-12)
        # the MEKF starts on that first sample: the error is the rotation
        assert m['valid'] and m['pointing_source'] == POINT_ATTITUDE
        np.testing.assert_allclose(m['att_err_rad'], vec, atol=1e-13)
        assert m['alpha_mosa2_err_rad'] == pytest.approx(1e-6, abs=1e-13)
    # both CCDs see their beams: the angles of arrival take over
    _, r_true, alpha, meas = offset_case(guid, np.array([1e-6, 2e-6, -1.5e-6]), -1e-6, t=(k + 1) * nav.dt)
    m = nav.step(k + 1, {'sensors': frame(k + 1, Q.from_dcm(r_true), alpha, ccd=meas),
                         'cmd': None})['nav'][0]
    assert m['pointing_source'] == POINT_AOA
    err, a_err = Guidance.error_from_aoa([meas[0], meas[2]], [meas[1], meas[3]], m['alpha_mosa2_est_rad'])
    np.testing.assert_allclose(m['att_err_rad'], err, atol=1e-15)
    np.testing.assert_allclose(m['att_err_rad'], [1e-6, 2e-6, -1.5e-6], atol=2e-8)


@pytest.mark.parametrize('omega,dt', [(0.05, 0.1), (0.3, 0.1), (2.0, 0.5)])
def test_offset_shaper_is_the_exact_discretisation(omega, dt):
    """The shaper's closed-form step is the matrix exponential of its continuous system (a
    critically damped second order driven by a target held over the step)."""
    from scipy.linalg import expm
    from gw_navigation.guidance import OffsetShaper
    s = OffsetShaper(omega, dt)
    m = np.zeros((3, 3))
    m[0, 1] = 1.0
    m[1, 0], m[1, 1], m[1, 2] = -omega ** 2, -2.0 * omega, omega ** 2
    e = expm(m * dt)
    np.testing.assert_allclose(s.ad, e[:2, :2], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(s.bd, e[:2, 2], rtol=1e-13, atol=1e-15)
