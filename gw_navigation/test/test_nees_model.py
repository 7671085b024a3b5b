"""The NEES band from a filter's own error dynamics (gw_navigation.evaluation.nees_model):
its variance against a closed form, against the double sum written out, and against Monte
Carlo runs of a filter consistent by construction; the recursion against the covariance a
real run recorded."""
import numpy as np
import pytest

from gw_navigation.evaluation import nees_model as NM
from gw_navigation.evaluation.analysis import nees_band


def _random_spd(rng, n):
    a = rng.standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


def test_independent_samples_count_whole():
    # no correlation between steps (phi = 0): the variance of the mean is 2 dof / n
    rng = np.random.default_rng(1)
    steps = [(None if k == 0 else np.zeros((5, 5)), _random_spd(rng, 5), True) for k in range(40)]
    mom = NM.mean_nees_moments(steps, att=slice(1, 4))
    assert mom['n_samples'] == 40
    assert mom['variance'] == pytest.approx(6.0 / 40, rel=1e-12)
    assert mom['n_effective'] == pytest.approx(40.0, rel=1e-12)


def test_ar1_closed_form():
    # stationary AR(1) whitened errors, e_k+1 = a e_k + sqrt(1 - a^2) w: Cov(eps_k, eps_k+j)
    # = 6 a^(2j), so Var(mean) = (6 n + 12 sum_j (n - j) a^(2j)) / n^2
    n, a = 300, 0.97
    steps = [(None if k == 0 else a * np.eye(3), np.eye(3), True) for k in range(n)]
    mom = NM.mean_nees_moments(steps, att=slice(0, 3))
    j = np.arange(1, n)
    want = (6.0 * n + 12.0 * np.sum((n - j) * a ** (2 * j))) / n ** 2
    assert mom['variance'] == pytest.approx(want, rel=1e-12)
    # long-run limit: n_eff -> n / (2 tau_int), tau_int = (1 + a^2) / (2 (1 - a^2))
    long = NM.mean_nees_moments([(None if k == 0 else a * np.eye(3), np.eye(3), True)
                                 for k in range(20000)], att=slice(0, 3))
    tau = (1 + a * a) / (2 * (1 - a * a))
    assert long['n_effective'] == pytest.approx(20000 / (2 * tau), rel=0.01)


def _list_steps(phis, ps, inside):
    """steps_from of :func:`NM.mean_nees_cumulants` over given lists (the token: the index)."""
    def steps_from(k0, _tok):
        for k in range(k0, len(ps)):
            yield phis[k], ps[k], inside[k], k
    return steps_from


def test_recursion_equals_the_sums_written_out():
    # the O(n) recursions against the sums over every pair and triple of the window:
    # kappa_2 = 2 sum_kl tr(A_k C_kl A_l C_lk), kappa_3 = 8 sum_klm tr(A_k C_kl A_l C_lm A_m C_mk),
    # C_kl the attitude block of E[e_k e_l'] (P_k Phi_{l<-k}' for k <= l)
    rng = np.random.default_rng(2)
    n_x, n, att = 5, 14, slice(1, 4)
    ps = [_random_spd(rng, n_x) for _ in range(n)]
    phis = [None] + [0.3 * rng.standard_normal((n_x, n_x)) for _ in range(n - 1)]
    inside = [k >= 3 and k != 8 for k in range(n)]
    w = [k for k in range(n) if inside[k]]

    def c(k, l):
        lo, hi = min(k, l), max(k, l)
        tr = np.eye(n_x)
        for i in range(lo + 1, hi + 1):
            tr = phis[i] @ tr                              # Phi_{hi <- lo}
        full = ps[lo] @ tr.T                               # E[e_lo e_hi']
        return (full if k <= l else full.T)[att, att]
    a = {k: np.linalg.inv(ps[k][att, att]) for k in w}
    k2 = sum(2.0 * np.trace(a[k] @ c(k, l) @ a[l] @ c(l, k)) for k in w for l in w)
    k3 = sum(8.0 * np.trace(a[k] @ c(k, l) @ a[l] @ c(l, m) @ a[m] @ c(m, k))
             for k in w for l in w for m in w)
    mom = NM.mean_nees_moments(zip(phis, ps, inside), att=att)
    assert mom['n_samples'] == len(w)
    assert mom['variance'] == pytest.approx(k2 / len(w) ** 2, rel=1e-10)
    for segment in (1, 4, 100):                        # the backward pass's checkpoints
        cum = NM.mean_nees_cumulants(_list_steps(phis, ps, inside), n, att=att, segment=segment)
        assert cum['variance'] == pytest.approx(k2 / len(w) ** 2, rel=1e-10)
        assert cum['third'] == pytest.approx(k3 / len(w) ** 3, rel=1e-10)


def test_three_moment_band_of_independent_samples_is_the_chi_square():
    from scipy import stats
    n = 40
    lo, hi = NM.band_three_moments(3.0, 6.0 / n, 24.0 / n ** 2)
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 3 * n) / n, rel=1e-9)
    assert hi == pytest.approx(stats.chi2.ppf(0.975, 3 * n) / n, rel=1e-9)
    assert (lo, hi) == pytest.approx(nees_band(n), rel=1e-9)
    with pytest.raises(ValueError, match='third cumulant'):
        NM.band_three_moments(3.0, 0.1, 0.0)


def _toy_filter(dt=0.1):
    """Three axes of angle and rate, the rate a random walk, the angle measured (a star
    tracker): 6 states, attitude rows 0:3."""
    fs = np.eye(6)
    fs[0:3, 3:6] = dt * np.eye(3)
    noise = np.zeros((6, 6))
    noise[3:6, 3:6] = (1e-7) ** 2 * dt * np.eye(3)
    h = np.hstack([np.eye(3), np.zeros((3, 3))])
    r = np.full(3, (6e-6) ** 2)
    p0 = np.diag([3e-5 ** 2] * 3 + [1e-6 ** 2] * 3)
    return fs, noise, h, r, p0


def test_band_holds_its_level_for_a_consistent_filter():
    # Monte Carlo runs of a filter consistent by construction, with a strongly correlated
    # NEES (a few tens of effective samples): the analytic cumulants and the band's coverage
    from scipy import stats
    mats = _toy_filter()
    n, start = 1500, 100
    cum = NM.mean_nees_cumulants(NM.kalman_steps(*mats, n, start), n, att=slice(0, 3),
                                 segment=170)
    mom = NM.mean_nees_moments(NM.kalman_recursion(*mats, n, start), att=slice(0, 3))
    assert cum['variance'] == pytest.approx(mom['variance'], rel=1e-12)
    # the backward pass restarted from checkpoints (kalman_steps' tokens) = one segment
    whole = NM.mean_nees_cumulants(NM.kalman_steps(*mats, n, start), n, att=slice(0, 3),
                                   segment=n)
    assert cum['third'] == pytest.approx(whole['third'], rel=1e-12)
    assert 5.0 < cum['n_effective'] < 200.0       # far below the 1400 samples
    x = NM.simulate_mean_nees(*mats, n, start, 8000, np.random.default_rng(3), att=slice(0, 3))
    assert x.mean() == pytest.approx(3.0, abs=4.0 * np.sqrt(cum['variance'] / len(x)))
    assert x.var(ddof=1) == pytest.approx(cum['variance'], rel=0.06)
    assert stats.skew(x) == pytest.approx(cum['skewness'], abs=0.1)
    lo, hi = NM.band_three_moments(3.0, cum['variance'], cum['third'])
    assert 0.015 <= np.mean(x < lo) <= 0.035
    assert 0.015 <= np.mean(x > hi) <= 0.035
    # the band of the same runs taken as independent samples misses most of them
    lo_i, hi_i = nees_band(n - start)
    assert np.mean((x >= lo_i) & (x <= hi_i)) < 0.6


def test_an_overconfident_filter_falls_outside():
    # the truth's star tracker noise 1.5x what the filter assumes: its NEES ~2x, outside
    mats = _toy_filter()
    n, start = 1500, 100
    cum = NM.mean_nees_cumulants(NM.kalman_steps(*mats, n, start), n, att=slice(0, 3))
    lo, hi = NM.band_three_moments(3.0, cum['variance'], cum['third'])
    x = NM.simulate_mean_nees(*mats, n, start, 400, np.random.default_rng(4), att=slice(0, 3),
                              r_true=mats[3] * 2.25)
    assert 1.6 * 3 < np.median(x) < 2.25 * 3
    assert np.mean((x >= lo) & (x <= hi)) < 0.5
    # one truth per run: half the runs as the filter assumes, half 1.5x
    r_true = np.vstack([np.tile(mats[3], (200, 1)), np.tile(mats[3] * 2.25, (200, 1))])
    y = NM.simulate_mean_nees(*mats, n, start, 400, np.random.default_rng(5), att=slice(0, 3),
                              r_true=r_true)
    assert np.median(y[:200]) == pytest.approx(3.0, rel=0.1)
    assert np.median(y[200:]) > 1.6 * 3


def test_recursion_reproduces_the_runs_recorded_covariance():
    # the on-board filter of a real kernel run: its recorded attitude covariance, step by
    # step, against the recursion on the matrices of its second step
    from gw_dynamics.runner.kernel import Kernel
    from gw_dynamics.runner.spec import config_files, scenario_file
    files = config_files() + [scenario_file('paper')]
    ov = {'sim.duration_s': 150.0, 'sim.seed': 1}
    got = []

    def rec(topic, t_ns, arr, typ):
        if topic == '/sc_b/navigation/solution':
            got.append(np.asarray(arr['p_att_rad2'], float).reshape(3, 3).copy())
    Kernel(files, ov, ['b']).run_loop(None, record=rec)
    f, dt = NM.onboard_filter(files, ov, 'b')
    assert dt == pytest.approx(0.1)
    mine = [4.0 * p[NM.ATT, NM.ATT] for _, p, _ in NM.filter_recursion(f, len(got), 0)]
    assert len(got) == 1500
    for k in (0, 1, 10, 200, 1499):
        np.testing.assert_allclose(mine[k], got[k], rtol=1e-4, atol=1e-4 * got[k][0, 0])


def test_run_band_of_a_scenario():
    from gw_dynamics.runner.spec import config_files, scenario_file
    files = config_files() + [scenario_file('paper')]
    b = NM.run_band(files, {'sim.duration_s': 300.0, 'sim.seed': 4}, 'c', 3000, 30.0, 0.1)
    assert b['n_samples'] == 2700 and b['estimator'] == 0          # the MEKF
    assert b['p_att_rad2'].shape == (3000, 3, 3)
    # the band of another seed's filter, computed here without the cache: the seed is not
    # the band's (the knowledge is the same; the linearisation point differs by ~1e-10)
    f, dt = NM.onboard_filter(files, {'sim.duration_s': 300.0, 'sim.seed': 9}, 'c')
    c = NM.mean_nees_cumulants(NM.kalman_steps(*NM.filter_matrices(f), 3000, 300), 3000)
    lo, hi = NM.band_three_moments(3.0, c['variance'], c['third'])
    assert b['band_95'] == pytest.approx([lo, hi], abs=2e-5)
    assert b['n_effective'] == pytest.approx(c['n_effective'], abs=2e-3)
    # a changed parameter file is another band (cached on the contents, not the path)
    NM._BANDS.clear()
    assert NM.run_band(files, {'sim.duration_s': 300.0}, 'c', 3000, 30.0, 0.1)['band_95'] == \
        b['band_95']
    wide = NM.run_band(files, {'sim.duration_s': 300.0,
                               'onboard.sensors.star_tracker.mean_abs_error_rad': 2e-5},
                       'c', 3000, 30.0, 0.1)
    assert wide['band_95'] != b['band_95']


def test_restarts_and_step_counts_are_checked():
    mats = _toy_filter()
    with pytest.raises(ValueError, match='needs the covariance of the step before'):
        next(NM.kalman_steps(*mats, 10, 0)(3, None))
    with pytest.raises(ValueError, match='9 steps, not the 10'):
        NM.mean_nees_cumulants(NM.kalman_steps(*mats, 9, 0), 10, att=slice(0, 3))
    assert NM.measurement_rows('star_tracker') == slice(12, 15)
    assert NM.measurement_rows('mosa_angle') == slice(15, 16)
    with pytest.raises(KeyError):
        NM.measurement_rows('grs_tm1')


def test_check_covariance_names_where_a_run_departs():
    rng = np.random.default_rng(8)
    model = np.array([_random_spd(rng, 3) for _ in range(50)])
    assert NM.check_covariance(model.copy(), model) is None
    assert NM.check_covariance(model * (1 + 1e-5), model) is None
    off = model.copy()
    off[20:] *= 1.3                                   # e.g. an outage from step 20
    why = NM.check_covariance(off, model)
    assert 'from step 20 on' in why
    nan = model.copy()
    nan[7, 0, 0] = np.nan
    assert 'from step 7 on' in NM.check_covariance(nan, model)
    assert '49 steps, the model 50' in NM.check_covariance(model[:49], model)


def test_an_estimator_without_the_model_is_named():
    from gw_dynamics.runner.spec import config_files, scenario_file
    with pytest.raises(ValueError, match='not an initialised MEKF'):
        NM.onboard_filter(config_files() + [scenario_file('paper')],
                          {'sim.duration_s': 10.0, 'navigation.estimator': 'star_tracker'}, 'a')


def test_a_noise_that_changes_step_by_step_is_followed():
    # a filter whose star tracker variance changes from step to step (as one it estimates):
    # the recursion with that sequence against the same filter stepped by hand, and the
    # band against Monte Carlo runs of that filter consistent by construction
    fs, noise, h, r, p0 = _toy_filter()
    n, start = 1500, 100
    scale = 1.0 + 0.8 * np.sin(np.arange(n) / 150.0)        # 0.2x .. 1.8x the datasheet's

    def r_at(k):
        return r * scale[k]
    p = p0.copy()
    hand = [p0]
    for k in range(1, n):                                   # predict, Joseph update by hand
        pm = fs @ p @ fs.T + noise
        s = h @ pm @ h.T + np.diag(r_at(k))
        kg = pm @ h.T @ np.linalg.inv(s)
        ikh = np.eye(6) - kg @ h
        p = ikh @ pm @ ikh.T + kg @ np.diag(r_at(k)) @ kg.T
        hand.append(p)
    rec = [p_ for _, p_, _ in NM.kalman_recursion(fs, noise, h, r, p0, n, start, r_at)]
    for k in (1, 10, 700, n - 1):
        np.testing.assert_allclose(rec[k], hand[k], rtol=1e-9, atol=1e-9 * hand[k][0, 0])
    held = [p_ for _, p_, _ in NM.kalman_recursion(fs, noise, h, r, p0, n, start)]
    assert not np.allclose(held[700], hand[700], rtol=1e-3, atol=0.0)
    cum = NM.mean_nees_cumulants(NM.kalman_steps(fs, noise, h, r, p0, n, start, r_at), n,
                                 att=slice(0, 3), segment=170)
    x = NM.simulate_mean_nees(fs, noise, h, r, p0, n, start, 6000, np.random.default_rng(7),
                              att=slice(0, 3), r_at=r_at)
    assert x.var(ddof=1) == pytest.approx(cum['variance'], rel=0.07)
    lo, hi = NM.band_three_moments(3.0, cum['variance'], cum['third'])
    assert 0.93 <= np.mean((x >= lo) & (x <= hi)) <= 0.97


def test_the_recorded_star_tracker_sigma_is_the_next_steps_variance():
    # NavSolution.star_tracker_sigma_rad of step k is what the update of step k + 1 weighs
    # with: the variance of dq_v (half the angle) per step, None where it never changed
    sig = np.array([2e-5, 2e-5, 3e-5, 1e-5])
    var = NM.star_tracker_variances(sig, 4)
    assert np.isnan(var[0]) and var[1:] == pytest.approx([1e-10, 1e-10, 2.25e-10], rel=1e-12)
    assert NM.star_tracker_variances(np.full(5, 2e-5), 5) is None
    assert NM.star_tracker_variances(None, 5) is None
    # only the last value changed: no update used it
    assert NM.star_tracker_variances(np.array([2e-5, 2e-5, 7e-5]), 3) is None
    with pytest.raises(ValueError, match='3 steps, the run 4'):
        NM.star_tracker_variances(sig[:3], 4)
    with pytest.raises(ValueError, match='not finite at step 1'):
        NM.star_tracker_variances(np.array([2e-5, np.nan, 2e-5, 1e-5]), 4)
    # a filter that started late (0 before it was initialised) is named as such
    with pytest.raises(ValueError, match='no star tracker sigma recorded at step 0'):
        NM.star_tracker_variances(np.array([0.0, 0.0, 2e-5, 2e-5]), 4)


def test_a_run_that_learns_its_star_tracker_noise_has_the_band_of_what_it_learnt():
    # a kernel run with the on-board estimate of the star tracker noise: its recorded sigma
    # moves, the model driven by it reproduces the run's recorded attitude covariance (the
    # datasheet's held does not), and the band is that of the learnt sequence; the fixed
    # noise of the model is the datasheet's, also where the filter it is built from has
    # begun to learn
    from gw_dynamics.runner.kernel import Kernel
    from gw_dynamics.runner.spec import config_files, scenario_file
    from gw_navigation.evaluation import analysis as A
    files = config_files() + [scenario_file('paper_dispersed')]
    ov = {'sim.duration_s': 300.0, 'sim.seed': 5,
          'navigation.mekf.star_tracker_noise.prior_samples': 30}
    p_att, sig = [], []

    def rec(topic, t_ns, arr, typ):
        if topic == '/sc_a/navigation/solution':
            p_att.append(np.asarray(arr['p_att_rad2'], float).reshape(3, 3).copy())
            sig.append(float(arr['star_tracker_sigma_rad'][0]))
    Kernel(files, ov, ['a']).run_loop(None, record=rec)
    p_att, sig = np.array(p_att), np.array(sig)
    assert len(sig) == 3000 and np.ptp(sig[1000:]) > 0 and abs(sig[-1] / sig[0] - 1) > 0.02
    b = NM.run_band(files, ov, 'a', 3000, 30.0, 0.1, sig)
    assert b['star_tracker_noise'] == 'recorded'
    assert NM.check_covariance(p_att, b['p_att_rad2']) is None
    held = NM.run_band(files, ov, 'a', 3000, 30.0, 0.1)
    assert held['star_tracker_noise'] == 'parameters'
    off = NM.run_band(files, dict(ov, **{'navigation.mekf.star_tracker_noise.prior_samples': 0}),
                      'a', 3000, 30.0, 0.1)
    assert held['band_95'] == off['band_95']
    np.testing.assert_array_equal(held['p_att_rad2'], off['p_att_rad2'])
    assert 'departs' in NM.check_covariance(p_att, held['p_att_rad2'])
    assert b['band_95'] != held['band_95']
    # the metrics take it: the band from the filter, with the noise as recorded
    s = A.Series(t_s=np.arange(3000) * 0.1, q_true=np.tile([1.0, 0, 0, 0], (3000, 1)),
                 q_meas=np.tile([1.0, 0, 0, 0], (3000, 1)), st_valid=np.ones(3000, bool),
                 q_est=np.tile([1.0, 0, 0, 0], (3000, 1)), est_valid=np.ones(3000, bool),
                 q_ref=np.tile([1.0, 0, 0, 0], (3000, 1)), p_att=p_att,
                 alpha_true=np.zeros(3000), alpha_ref=np.zeros(3000), estimator=0, st_sigma=sig)
    m = A.model_band(files, ov, 'a', s, 30.0, 0.1)
    assert m['band_95'] == b['band_95'] and m['star_tracker_noise'] == 'recorded'
