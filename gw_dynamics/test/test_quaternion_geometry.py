"""Quaternion algebra against scipy's Rotation; bench geometry (eqs 12-15)."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as R

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.models import geometry as G

RNG = np.random.default_rng(3)


def rand_q():
    return Q.normalize(RNG.normal(size=4))


def scipy_of(q):
    return R.from_quat([q[1], q[2], q[3], q[0]])


def test_product_dcm_and_rotvec_match_scipy():
    for _ in range(50):
        p, q = rand_q(), rand_q()
        np.testing.assert_allclose(Q.dcm(Q.mul(p, q)), (scipy_of(p) * scipy_of(q)).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(Q.dcm(q), scipy_of(q).as_matrix(), atol=1e-12)
        v = RNG.normal(size=3)
        np.testing.assert_allclose(Q.rotate(q, v), scipy_of(q).apply(v), atol=1e-12)
        np.testing.assert_allclose(Q.to_rotvec(q), scipy_of(q).as_rotvec(), atol=1e-10)
        phi = RNG.normal(size=3)
        np.testing.assert_allclose(Q.dcm(Q.from_rotvec(phi)), R.from_rotvec(phi).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(Q.dcm(Q.from_dcm(Q.dcm(q))), Q.dcm(q), atol=1e-12)


def test_tiny_angles_keep_precision():
    phi = np.array([3e-9, -1e-9, 2e-10])
    np.testing.assert_allclose(Q.to_rotvec(Q.from_rotvec(phi)), phi, rtol=1e-9, atol=0)


def test_kinematics_dq_dt_is_half_q_times_omega():
    q, w, h = rand_q(), RNG.normal(size=3) * 1e-3, 1e-3
    num = (Q.propagate(q, w, h) - Q.propagate(q, w, -h)) / (2 * h)
    np.testing.assert_allclose(num, 0.5 * Q.mul(q, np.r_[0.0, w]), atol=1e-9)
    np.testing.assert_allclose(num, 0.5 * Q.omega_matrix(w) @ q, atol=1e-9)


@pytest.mark.parametrize('bad,match', [([1, 0, 0, np.nan], 'not finite'), ([1.1, 0, 0, 0], 'not unit'),
                                       ([np.inf, 0, 0, 0], 'not finite'), ([1e200, 0, 0, 0], 'not unit'),
                                       ([1, 0, 0], '4 elements')])
def test_check_unit_rejects(bad, match):
    with pytest.raises(Q.QuaternionError, match=match):
        Q.check_unit(bad)


def test_desired_attitude_points_both_benches():
    for _ in range(20):
        v1 = RNG.normal(size=3)
        v1 /= np.linalg.norm(v1)
        # second axis at 58-62 deg from the first
        ang = math.radians(60 + RNG.uniform(-2, 2))
        perp = np.cross(v1, RNG.normal(size=3))
        perp /= np.linalg.norm(perp)
        v2 = math.cos(ang) * v1 + math.sin(ang) * perp
        q, alpha = G.desired_attitude(v1, v2)
        r_ib = Q.dcm(q)
        np.testing.assert_allclose(r_ib @ G.emission_direction_b(1, alpha), v1, atol=1e-12)
        np.testing.assert_allclose(r_ib @ G.emission_direction_b(2, alpha), v2, atol=1e-12)
        assert alpha == pytest.approx(math.pi / 3 - ang, abs=1e-12)      # eq 14


def test_aoa_of_a_direction_in_the_mosa_frame():
    q = rand_q()
    alpha = 1e-3
    lam, eta = 2e-6, -3e-6
    v_t = np.array([1.0, -lam, eta])
    k_i = Q.dcm(q) @ G.r_b_t(2, alpha) @ (v_t / np.linalg.norm(v_t))
    l2, e2, _ = G.aoa_of_direction(k_i, q, 2, alpha)
    assert l2 == pytest.approx(lam, rel=1e-9) and e2 == pytest.approx(eta, rel=1e-9)


def test_bench_topology():
    assert [G.bench_name(s, b) + '->' + G.SC_NAMES[G.remote_of(s, b)] for s in range(3) for b in (1, 2)] == \
        ['A1->B', 'A2->C', 'B1->C', 'B2->A', 'C1->A', 'C2->B']
    for a, b in G.LINKS:
        assert G.remote_of(a, G.bench_towards(a, b)) == b and G.remote_of(b, G.bench_towards(b, a)) == a


def test_emission_direction_is_the_mosa_and_paam_rotations_of_x():
    rng = np.random.default_rng(5)
    ex = np.array([1.0, 0.0, 0.0])
    for _ in range(50):
        alpha, pin, pout = rng.normal(scale=[1e-2, 3e-6, 3e-6])
        for bench in (1, 2):
            ref = G.r_b_t(bench, alpha) @ G.paam_rotation(pin, pout) @ ex
            np.testing.assert_allclose(G.emission_direction_b(bench, alpha, pin, pout), ref,
                                       rtol=0, atol=2e-16)
    # a positive out-of-plane PAAM angle tilts the beam towards +z
    assert G.emission_direction_b(1, 0.0, 0.0, 1e-3)[2] > 0
    with pytest.raises(ValueError):
        G.emission_direction_b(3, 0.0)


def test_small_vector_helpers_take_arrays_lists_and_records():
    q = Q.normalize(np.array([0.9, 0.1, -0.2, 0.3]))
    assert Q.mul(q, Q.conj(q)) == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-16)
    np.testing.assert_array_equal(Q.mul(list(q), q), Q.mul(q, q))
    np.testing.assert_array_equal(Q.dcm(list(q)), Q.dcm(q))
    np.testing.assert_array_equal(Q.cross3([1.0, 0, 0], np.array([0, 1.0, 0])), [0, 0, 1.0])
    rec = np.zeros(1, dtype=[('v', 'f8', 3)])[0]
    rec['v'] = [3.0, 4.0, 12.0]
    assert Q.norm3(rec['v']) == 13.0
    np.testing.assert_allclose(Q.from_rotvec(Q.to_rotvec(q)), q, atol=1e-15)
