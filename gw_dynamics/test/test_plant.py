"""The 19-DoF plant (eqs 1-3) against invariants and independent predictions."""
import math

import numpy as np
import pytest

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.params import ConfigError
from gw_dynamics.models.plant.core import ALPHA, Command, CommandError, Plant, PlantParams
import plant_reference as PR
from plantkit import StillOrbit, make, params, plant_params, quiet_params


def total_energy(pl):
    return pl.kinetic_energy() + pl.potential_energy()


def test_public_derivatives_equal_the_readable_equations():
    """Plant.derivatives (the compiled equations, what the plant and the MEKF's model run)
    against M^-1 f of the readable reference forms."""
    pl = make(plant_params())
    rng = np.random.default_rng(0)
    for _ in range(20):
        x1 = pl.x1.copy()
        x2 = rng.normal(size=19) * 1e-3
        x1[:12] = rng.normal(size=12) * 1e-6
        x1[ALPHA] = rng.normal() * 0.01
        ext = {'f_b_n': rng.normal(size=3), 't_b_nm': rng.normal(size=3), 'f_tm_n': rng.normal(size=(2, 3)),
               't_tm_nm': rng.normal(size=(2, 3)), 't_mosa2_nm': rng.normal()}
        acc_ref = np.linalg.solve(PR.mass_matrix_reference(pl, x1), PR.rhs_reference(pl, x1, x2, ext))
        _, acc = pl.derivatives(x1, x2, None, ext)
        np.testing.assert_allclose(acc, acc_ref, rtol=1e-9, atol=1e-12 * np.abs(acc_ref).max())


def test_mass_matrix_is_symmetric_positive_and_matches_total_mass():
    pl = make(plant_params())
    m = pl.mass_matrix(pl.x1)
    np.testing.assert_allclose(m, m.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(m) > 0)
    p = pl.p
    assert m[12, 12] == pytest.approx(p.m_platform_kg + p.m_mosa2_kg + 2 * p.m_tm_kg)


def test_energy_and_momenta_conserved_over_4000_s():
    """Tumbling platform, drifting test masses, no inputs, no noise: 40 000 steps."""
    pl = make(quiet_params(stiffness_pos_s2=np.array([1e-6, 2e-6, 3e-6]),
                           stiffness_ang_s2=np.array([2e-6, 1e-6, 1e-6])))
    pl.x2[15:18] = [2e-5, -3e-5, 4e-5]
    pl.x1[0:3] = [1e-8, -2e-8, 5e-9]
    pl.x2[9:12] = [1e-9, 0.0, -2e-9]
    e0, (l0, h0) = total_energy(pl), pl.momenta()
    for _ in range(40_000):
        pl.step(Command())
    e1, (l1, h1) = total_energy(pl), pl.momenta()
    assert abs(e1 - e0) / e0 < 1e-11
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-11
    assert np.linalg.norm(l1 - l0) / np.linalg.norm(l0) < 1e-10


def test_conservation_with_mosa2_turning_and_fast_test_masses():
    pl = make(quiet_params())
    pl.x2[15:18] = [1e-4, -2e-4, 3e-4]
    pl.x2[18] = 1e-4
    pl.x2[0:3] = [1e-6, 2e-6, -1e-6]
    pl.x2[9:12] = [1e-5, 0.0, 0.0]
    e0, (l0, h0) = pl.kinetic_energy(), pl.momenta()
    for _ in range(2000):
        pl.step(Command())
    e1, (l1, h1) = pl.kinetic_energy(), pl.momenta()
    assert abs(e1 - e0) / e0 < 1e-12
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-12
    assert np.linalg.norm(l1 - l0) / np.linalg.norm(l0) < 1e-12


def test_stiffness_gives_the_predicted_oscillation_frequency():
    k = 1e-3                                   # s^-2 on TM1 x only: ~199 s period
    pl = make(quiet_params(stiffness_pos_s2=np.array([k, 0.0, 0.0])))
    pl.x1[0] = 1e-6
    minv = np.linalg.inv(pl.mass_matrix(pl.x1))
    # the coordinate r1x is driven by the spring force -m k r1x through the inverse inertia
    omega_pred = math.sqrt(k * pl.p.m_tm_kg * minv[0, 0])
    xs, ts = [], []
    for i in range(12_000):
        pl.step(Command())
        xs.append(pl.x1[0])
        ts.append((i + 1) * 0.1)
    xs = np.array(xs)
    ts = np.array(ts)
    up = np.where((xs[:-1] < 0) & (xs[1:] >= 0))[0]
    tc = ts[up] - xs[up] * 0.1 / (xs[up + 1] - xs[up])      # interpolated upward crossings
    omega_meas = 2 * math.pi / np.mean(np.diff(tc))
    assert len(tc) >= 4
    assert omega_meas == pytest.approx(omega_pred, rel=1e-5)
    assert omega_pred == pytest.approx(math.sqrt(k), rel=0.02)   # the platform barely recoils


def test_negative_stiffness_diverges_at_its_rate():
    k = -1e-4
    pl = make(quiet_params(stiffness_pos_s2=np.array([0.0, k, 0.0])))
    pl.x1[1] = 1e-9
    minv = np.linalg.inv(pl.mass_matrix(pl.x1))
    lam = math.sqrt(-k * pl.p.m_tm_kg * minv[1, 1])
    for _ in range(3000):
        pl.step(Command())
    assert pl.x1[1] == pytest.approx(1e-9 * math.cosh(lam * 300.0), rel=1e-4)


def test_mosa2_rotation_reaction_conserves_momentum():
    """Driving MOSA2 turns the platform the other way and moves it so that the system's
    centre of mass stays put and its angular momentum stays zero."""
    pl = make(quiet_params())

    def system_com(pl):
        p = pl.p
        r2m, s_m, e2, s1, s2 = pl._bodies(pl.x1, pl.x2)
        r = Q.dcm(pl.q_bi)
        m = np.array([p.m_platform_kg, p.m_mosa2_kg, p.m_tm_kg, p.m_tm_kg])
        pts = np.array([np.zeros(3), s_m, s1, s2])
        return pl.x1[12:15] + r @ (m @ pts) / m.sum()

    c0 = system_com(pl)
    for t_mosa2_nm in (2e-5, -2e-5):
        for _ in range(1000):
            pl.step(Command(t_mosa2_nm=t_mosa2_nm))
    lin, ang = pl.momenta()
    assert pl.alpha == pytest.approx(2e-5 / 2.6 * 100.0 ** 2, rel=0.05)    # ~J_pivot 2.6 kg m^2
    # |H| of MOSA2 alone reached ~5e-3 N m s: zero to ~1e-14 of that
    assert np.linalg.norm(ang) < 5e-17 and np.linalg.norm(lin) < 1e-16
    np.testing.assert_allclose(system_com(pl), c0, atol=1e-14)
    # the platform counter-rotated as zero momentum in every other coordinate predicts:
    # u_rest = -M_rr^-1 M_ra alpha_dot (M at rest; it barely changes over 0.04 rad)
    m = pl.mass_matrix(np.r_[np.zeros(15), 1.0, 0.0, 0.0, 0.0, 0.0])
    rest = [i for i in range(19) if i != 18]
    ratio = -np.linalg.solve(m[np.ix_(rest, rest)], m[rest, 18])[17]     # omega_z per alpha_dot
    yaw = Q.to_rotvec(pl.q_bi)[2]
    assert yaw < 0 and yaw == pytest.approx(ratio * pl.alpha, rel=0.01)
    assert abs(np.linalg.norm(pl.x1[12:15])) > 1e-6                 # the platform moved


def test_step_agrees_with_a_ten_times_finer_step():
    def run(dt):
        pl = make(quiet_params(stiffness_pos_s2=np.array([-1e-6] * 3),
                               stiffness_ang_s2=np.array([-1e-6] * 3)), dt=dt)
        pl.x1[0:3] = [1e-8, 2e-8, -1e-8]
        bias = 5e-5
        thrust = np.full(12, bias)
        thrust[0] += 2e-6
        cmd = Command(thrust_n=thrust, f_tm_n=np.array([[1e-12, 0, 0], [0, -1e-12, 0]]),
                      t_mosa2_nm=1e-7)
        for _ in range(int(round(200.0 / dt))):
            pl.step(cmd)
        return pl.x1.copy(), pl.x2.copy()
    (a1, a2), (b1, b2) = run(0.1), run(0.01)
    att = Q.angle_between(a1[15:19], b1[15:19])
    assert att < 1e-12                                     # the attitude (it moved ~1e-3 rad)
    np.testing.assert_allclose(a1[:12], b1[:12], rtol=1e-8, atol=1e-18)
    np.testing.assert_allclose(a2, b2, rtol=1e-8, atol=1e-16)


def test_thrusters_are_quantised_and_balanced():
    pl = make(quiet_params())
    t = np.full(12, 5.004e-5)
    f, tq = pl._thrust(Command(thrust_n=t))
    assert np.linalg.norm(f) < 1e-18 and np.linalg.norm(tq) < 1e-18      # balanced bias
    t[3] = 5.0051e-5                      # rounds one 0.1 uN step above the others
    f, _ = pl._thrust(Command(thrust_n=t))
    d = pl.p.thr_dir_b[3]
    np.testing.assert_allclose(f, 1e-7 * d, atol=1e-18)                    # 0.1 uN steps


def test_srp_at_one_au():
    pl = make(plant_params(noise=False))
    f, t = pl._srp(np.array([1.495978707e11, 0.0, 0.0]))   # 1 au (IAU 2012), independent of the code
    assert np.linalg.norm(f) == pytest.approx(1361 / 299792458 * 3.0 * 1.3, rel=1e-9)
    assert f[0] > 0                                                          # away from the Sun
    np.testing.assert_allclose(t, np.cross(pl.p.srp_cop_b_m, f))


@pytest.mark.parametrize('cmd,match', [
    (Command(t_mosa2_nm=float('nan')), 'not finite'),
    (Command(f_thr_b_n=np.array([0.0, np.inf, 0.0])), 'not finite'),
    (Command(thrust_n=np.full(12, 2e-4)), 'outside'),
    (Command(thrust_n=np.full(12, 0.5e-6)), 'outside'),
    (Command(thrust_n=np.full(11, 5e-5)), '12 elements'),
    (Command(thrust_n=np.full(11, 5e-5), paam_rad=np.zeros(5)), '12 elements'),   # same total
    (Command(f_tm_n=np.array([[2e-6, 0, 0], [0, 0, 0]])), 'GRS force'),
    (Command(t_mosa2_nm=1.0), 'MOSA2 torque'),
    (Command(paam_rad=np.array([1e-3, 0, 0, 0])), 'PAAM'),
])
def test_bad_commands_are_rejected_before_they_touch_the_state(cmd, match):
    pl = make(plant_params())
    x1 = pl.x1.copy()
    with pytest.raises(CommandError, match=match):
        pl.check_command(cmd)
    np.testing.assert_array_equal(pl.x1, x1)


def test_command_check_fast_path_agrees_with_the_full_check():
    """check_command's one-comparison path accepts exactly what the itemised check accepts,
    also within a tolerance of every limit."""
    pl = make(plant_params())
    p = pl.p
    rng = np.random.default_rng(2)

    def near(limit, size):
        return limit * (1 + rng.choice([-1e-9, 0.0, 1e-9, 2e-9, -0.5], size)) * \
            rng.choice([-1.0, 1.0], size)

    def verdict(fn, cmd):
        try:
            fn(cmd)
            return True
        except CommandError:
            return False
    n_thr = len(p.thr_dir_b)
    seen = set()
    for _ in range(400):
        thrust = rng.uniform(p.thr_min_n, p.thr_max_n, n_thr)
        i = rng.integers(n_thr)
        thrust[i] = rng.choice([p.thr_min_n, p.thr_max_n]) + rng.choice([-2e-12, -5e-13, 0.0, 5e-13, 2e-12])
        cmd = Command(f_tm_n=near(p.grs_force_max_n, (2, 3)), t_tm_nm=near(p.grs_torque_max_nm, (2, 3)),
                      thrust_n=thrust if rng.random() < 0.7 else None,
                      t_mosa2_nm=float(near(p.mosa_torque_max_nm, 1)[0]),
                      paam_rad=near(p.paam_range_rad, 4))
        ok = verdict(pl.check_command, cmd)
        assert ok == verdict(pl._check_command_slow, cmd)
        seen.add(ok)
    assert seen == {True, False}


def test_noise_streams_follow_the_seed():
    def run(seed):
        pl = Plant(plant_params(), 0, StillOrbit(), seed, 0.1)
        pl.reset(0.0, Q.IDENTITY.copy())
        for _ in range(50):
            pl.step(Command(thrust_n=np.full(12, 5e-5)))
        return pl.x2.copy()
    np.testing.assert_array_equal(run(3), run(3))
    assert not np.allclose(run(3), run(4), rtol=1e-6, atol=0.0)


@pytest.mark.parametrize('name,value,match', [
    ('spacecraft.mass_kg', -700.0, 'must be > 0'),
    ('spacecraft.tm.mass_kg', 0.0, 'must be > 0'),
    ('spacecraft.thrusters.max_n', 0.5e-6, 'must exceed min_n'),
    ('spacecraft.inertia_diag_kgm2', [450.0, -1.0, 450.0], 'positive'),
])
def test_non_physical_parameters_stop_with_a_clear_error(name, value, match):
    p = params({name: value})
    with pytest.raises(ConfigError, match=match):
        PlantParams.from_params(p)


def test_missing_parameter_is_named():
    p = params()
    del p['spacecraft']['tm']['inertia_kgm2']
    with pytest.raises(ConfigError, match='spacecraft.tm.inertia_kgm2'):
        PlantParams.from_params(p)


# ----------------------------------------------------------------------------- truth features
# (what the dispersions act on: products of inertia, CoM offset, thruster mounting and gain)
def with_products(**over):
    jp = np.array([[450.0, 3.0, -2.0], [3.0, 455.0, 1.5], [-2.0, 1.5, 448.0]])
    return quiet_params(j_platform_b=jp, **over)


def test_products_of_inertia_in_the_compiled_and_reference_equations():
    pl = make(with_products(noise=True, srp_area_m2=3.0))
    rng = np.random.default_rng(3)
    for _ in range(10):
        x1 = pl.x1.copy()
        x2 = rng.normal(size=19) * 1e-3
        x1[:12] = rng.normal(size=12) * 1e-6
        x1[ALPHA] = rng.normal() * 0.01
        ext = {'f_b_n': rng.normal(size=3), 't_b_nm': rng.normal(size=3), 'f_tm_n': rng.normal(size=(2, 3)),
               't_tm_nm': rng.normal(size=(2, 3)), 't_mosa2_nm': rng.normal()}
        ref = PR.rhs_reference(pl, x1, x2, ext)
        from gw_dynamics.models.plant import jit as plant_jit
        np.testing.assert_allclose(plant_jit.rhs(x1, x2, pl._ext(ext), pl._cp), ref, rtol=1e-12,
                                   atol=1e-15 * np.abs(ref).max())
        np.testing.assert_allclose(pl.mass_matrix(x1), PR.mass_matrix_reference(pl, x1), rtol=1e-13,
                                   atol=1e-12)


def test_products_of_inertia_make_a_free_body_precess_and_keep_its_invariants():
    """A platform spun about x_b whose principal axes are off b: the body rate leaves x_b
    (with a diagonal platform inertia only MOSA2's and the TMs' small offsets move it), energy
    and angular momentum are kept."""
    out = []
    for pp in (with_products(), quiet_params()):
        pl = make(pp)
        pl.x2[15:18] = [1e-3, 0.0, 0.0]
        e0, (_, h0) = pl.kinetic_energy(), pl.momenta()
        for _ in range(3000):
            pl.step(Command())
        e1, (_, h1) = pl.kinetic_energy(), pl.momenta()
        assert abs(e1 - e0) / e0 < 1e-11
        assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-11
        out.append(np.linalg.norm(pl.x2[16:18]))
    assert out[0] > 1e-6 and out[0] > 10 * out[1], out       # precesses away from x_b


@pytest.mark.parametrize('products,match', [([300.0, 0.0, 0.0], 'not a rigid body'),
                                            ([0.0, 0.0, 460.0], 'not a rigid body')])
def test_inertia_that_is_no_rigid_body_is_refused(products, match):
    with pytest.raises(ConfigError, match=match):
        PlantParams.from_params(params({'spacecraft.inertia_products_kgm2': products}))


def test_com_offset_moves_every_lever_arm():
    """A CoM 5 mm off the design: thrusters, solar-pressure centre, MOSA2 pivot and TM1
    housing all seen from the true CoM (design position minus the offset); a balanced thrust
    bias still gives no torque (the net force is zero), a net force now does."""
    c = np.array([0.005, -0.002, 0.003])
    base = PlantParams.from_params(params())
    moved = PlantParams.from_params(params({'spacecraft.com_offset_b_m': c.tolist()}))
    np.testing.assert_allclose(moved.thr_pos_b_m, base.thr_pos_b_m - c, atol=1e-15)
    np.testing.assert_allclose(moved.srp_cop_b_m, base.srp_cop_b_m - c, atol=1e-15)
    np.testing.assert_allclose(moved.pivot_b_m, base.pivot_b_m - c, atol=1e-15)
    np.testing.assert_allclose(moved.housing1_b_m, base.housing1_b_m - c, atol=1e-15)
    b0, b1 = base.thruster_matrix, moved.thruster_matrix
    assert np.linalg.norm(b1[3:] @ np.ones(12)) < 1e-15
    f = np.zeros(12)
    f[0] = 1e-5                                            # one thruster: a net force F
    np.testing.assert_allclose(b1[3:] @ f, b0[3:] @ f - np.cross(c, b0[:3] @ f), atol=1e-20)


def test_thruster_misalignment_and_gain_change_what_is_delivered():
    mis = np.zeros(36)
    mis[0:3] = [0.0, 0.0, 1e-3]                     # thruster 0 turned 1 mrad about z_b
    gain = np.ones(12)
    gain[5] = 1.02
    pp = PlantParams.from_params(params({'spacecraft.thrusters.misalignment_rad': mis.tolist(),
                                         'spacecraft.thrusters.gain': gain.tolist(),
                                         'plant.noise': False}))
    base = PlantParams.from_params(params())
    d0, d1 = base.thr_dir_b[0], pp.thr_dir_b[0]
    assert math.acos(float(d0 @ d1)) == pytest.approx(1e-3, rel=1e-6)
    np.testing.assert_allclose(np.cross(d0, d1) / np.linalg.norm(np.cross(d0, d1)), [0, 0, 1],
                               atol=1e-9)
    np.testing.assert_allclose(pp.thr_dir_b[1:], base.thr_dir_b[1:], atol=0)
    pl = make(pp)
    t = np.full(12, 5e-5)
    f, tq = pl._thrust(Command(thrust_n=t))
    expect = base.thruster_matrix @ t + np.concatenate(
        [(d1 - d0) * 5e-5, np.cross(pp.thr_pos_b_m[0], d1 - d0) * 5e-5]) + \
        np.concatenate([base.thr_dir_b[5], np.cross(base.thr_pos_b_m[5], base.thr_dir_b[5])]) * 0.02 * 5e-5
    np.testing.assert_allclose(np.concatenate([f, tq]), expect, atol=1e-17)
    with pytest.raises(ConfigError, match='gain must be positive'):
        PlantParams.from_params(params({'spacecraft.thrusters.gain': [0.0] + [1.0] * 11}))
