"""The evaluation's metrics (gw_navigation.evaluation.analysis) and the report's tables
against independent or analytic values: rotation-vector errors against scipy's Rotation,
eq 44's ERR, NEES of white errors of known covariance, band rms of a sinusoid."""
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gw_navigation.evaluation import analysis as A, report as R


def wxyz(rot: Rotation) -> np.ndarray:
    x = rot.as_quat()                        # scipy: (x, y, z, w)
    return np.c_[x[:, 3], x[:, :3]]


def test_rotvec_errors_match_scipy_for_any_attitude_and_sign():
    rng = np.random.default_rng(3)
    q_true = Rotation.random(200, random_state=4)
    delta = rng.normal(size=(200, 3)) * np.array([1e-6, 1e-3, 0.5])[rng.integers(0, 3, 200)][:, None]
    q_other = q_true * Rotation.from_rotvec(delta)          # body-frame error
    got = A.rotvec_errors(wxyz(q_true), -wxyz(q_other))     # the sign of a quaternion is free
    np.testing.assert_allclose(got, delta, rtol=1e-7, atol=1e-15)
    assert np.all(A.rotvec_errors(wxyz(q_true), wxyz(q_true)) == 0.0)


def test_err_is_eq_44():
    assert A.err_table([2.0, 4.0, 1.0], [1.0, 1.0, 1.0]) == [0.5, 0.75, 0.0]
    assert A.err_table([1.0, 1.0, 1.0], [2.0, 1.0, 0.0]) == [-1.0, 0.0, 1.0]   # worse than the sensor
    out = A.err_table([0.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    assert np.isnan(out[0]) and out[1:] == [0.0, 0.0]


def test_mean_abs_over_the_mask_only():
    e = np.array([[1.0, -2.0, 3.0], [-5.0, 6.0, -7.0], [100.0, 100.0, 100.0]])
    assert A.mean_abs(e, np.array([True, True, False])) == [3.0, 4.0, 5.0]
    assert all(np.isnan(A.mean_abs(e, np.zeros(3, bool))))


@pytest.mark.parametrize('scale,inside', [(1.0, True), (2.0, False), (0.5, False)])
def test_nees_of_white_errors_with_known_covariance(scale, inside):
    """Errors drawn from N(0, P): mean NEES ~3 and in the 95 % band; the same errors against
    a covariance 4x too small or too large (scale 2, 0.5) are outside it."""
    rng = np.random.default_rng(11)
    n = 20000
    sig = np.array([1e-6, 2e-6, 5e-7])
    p = np.diag(sig ** 2)
    e = rng.normal(size=(n, 3)) * sig * scale
    st = A.nees_stats(e, np.broadcast_to(p, (n, 3, 3)).copy(), np.ones(n, bool))
    assert st['mean'] == pytest.approx(3.0 * scale ** 2, rel=0.03)
    assert st['within_band'] is inside
    assert st['n_effective'] == pytest.approx(n, rel=0.1)      # white: no autocorrelation
    lo, hi = st['band_95']
    assert lo < 3.0 < hi and hi - lo < 0.2


def test_nees_counts_the_autocorrelation():
    """A slowly varying error (AR(1) with coefficient a = exp(-1/50)): its NEES has the
    autocorrelation a^(2m), so tau_int = 1/2 + a^2 / (1 - a^2) ~ 25 samples and
    N_eff = N / (2 tau_int) ~ 400 of the 20000 (the sum cut where the autocorrelation
    falls below 0.05 gives ~420); the band is chi2(3 N_eff) / N_eff."""
    rng = np.random.default_rng(5)
    n, a = 20000, np.exp(-1 / 50)
    w = rng.normal(size=(n, 3)) * np.sqrt(1 - a * a)
    e = np.empty_like(w)
    e[0] = rng.normal(size=3)
    for k in range(1, n):
        e[k] = a * e[k - 1] + w[k]
    st = A.nees_stats(e, np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.ones(n, bool))
    assert 330 < st['n_effective'] < 520
    ne = st['n_effective']
    from scipy import stats
    assert st['band_95'][1] == pytest.approx(stats.chi2.ppf(0.975, 3 * ne) / ne, rel=1e-3)


def test_nees_band_from_the_filter_when_given():
    """A band from the filter's error dynamics decides the verdict; the series' own estimate
    is kept beside it; a model that failed is said, and the series' band used."""
    rng = np.random.default_rng(6)
    n = 5000
    e = rng.normal(size=(n, 3))
    p = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    ok = np.ones(n, bool)
    series = A.nees_stats(e, p, ok)
    assert series['band_from'] == 'series' and series['within_band']
    narrow = A.nees_stats(e, p, ok, {'n_effective': 5.7, 'band_95': [3.5, 5.5]})
    assert narrow['band_from'] == 'filter' and narrow['band_95'] == [3.5, 5.5]
    assert narrow['n_effective'] == 5.7 and not narrow['within_band']
    assert narrow['n_effective_series'] == series['n_effective_series'] == series['n_effective']
    assert narrow['mean'] == series['mean']
    failed = A.nees_stats(e, p, ok, {'error': 'a: no model NEES band (why)'})
    assert failed['band_from'] == 'series' and failed['within_band'] == series['within_band']
    assert failed['model_band_error'] == 'a: no model NEES band (why)'


def test_nees_needs_samples_and_skips_singular_covariances():
    p = np.broadcast_to(np.eye(3), (20, 3, 3)).copy()
    p[:15] = 0.0                                               # singular: skipped
    assert A.nees_stats(np.ones((20, 3)), p, np.ones(20, bool)) == {}


def test_band_rms_of_a_sinusoid():
    fs, f0, amp = 10.0, 0.05, 3e-7
    t = np.arange(40000) / fs
    x = (amp * np.sin(2 * np.pi * f0 * t))[:, None]
    assert A.band_rms(x, fs, 0.01, 0.1)[0] == pytest.approx(amp / np.sqrt(2), rel=0.02)
    assert A.band_rms(x, fs, 0.1, 1.0)[0] < 1e-3 * amp


def test_control_stats():
    e = np.array([[1.0], [-3.0], [2.0], [-2.0]])
    st = A.control_stats(e, np.array([True, True, True, False]))
    assert st['mean_abs_rad'] == [2.0]
    assert st['rms_rad'] == [pytest.approx(np.sqrt(14 / 3))]
    assert st['max_abs_rad'] == [3.0]
    assert 'band_rms_rad' not in st                            # too short for a spectrum
    assert A.control_stats(e, np.zeros(4, bool)) == {}


def test_spacecraft_metrics_of_a_synthetic_series():
    """Measurement errors of 2 µrad, estimate errors of 0.5 µrad (after the settle time):
    e_m, e_e and ERR = 75 % per axis; the settle time and invalid samples are left out."""
    n = 4000
    t = np.arange(n) * 0.1
    rng = np.random.default_rng(2)
    q_true = Rotation.random(n, random_state=1)
    sgn = rng.choice([-1.0, 1.0], size=(n, 3))
    q_meas = q_true * Rotation.from_rotvec(2e-6 * sgn)
    q_est = q_true * Rotation.from_rotvec(0.5e-6 * sgn[::-1])
    q_est_arr = wxyz(q_est)
    q_est_arr[t < 100.0] = wxyz(q_true * Rotation.from_rotvec(np.full((1, 3), 1e-3)))[0]  # unsettled
    valid = np.ones(n, bool)
    valid[3000:3100] = False
    q_est_arr[3000:3100] = [1.0, 0.0, 0.0, 0.0]                # invalid: ignored
    s = A.Series(t_s=t, q_true=wxyz(q_true), q_meas=wxyz(q_meas), st_valid=np.ones(n, bool),
                 q_est=q_est_arr, est_valid=valid, q_ref=wxyz(q_true),
                 p_att=np.broadcast_to(np.eye(3) * 0.25e-12, (n, 3, 3)).copy(),
                 alpha_true=np.zeros(n), alpha_ref=np.zeros(n), estimator=0)
    m = A.spacecraft_metrics(s, settle_s=100.0)
    np.testing.assert_allclose(m['e_m_rad'], 2e-6, rtol=1e-6)
    np.testing.assert_allclose(m['e_e_rad'], 0.5e-6, rtol=1e-6)
    np.testing.assert_allclose(m['err'], 0.75, rtol=1e-6)
    assert m['nees_attitude']['mean'] == pytest.approx(3.0, rel=1e-5)
    assert m['control_error']['max_abs_rad'] == [0.0, 0.0, 0.0]


def test_model_band_is_given_only_where_it_is_the_runs():
    """The band from the filter's error dynamics for a series whose recorded covariance is
    the model's; a reason instead where the covariance departs (an outage, a reset...), the
    parameters build another estimator or the run's files are missing; none for the
    star-tracker-only filters or without files."""
    from gw_dynamics.runner.spec import config_files, scenario_file
    from gw_navigation.evaluation import nees_model as NM
    files = config_files() + [scenario_file('paper')]
    ov = {'sim.duration_s': 30.0}
    n = 300
    p_att = NM.run_band(files, ov, 'a', n, 3.0, 0.1)['p_att_rad2']
    one = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))

    def series(p, code=A.ESTIMATORS['mekf']):
        return A.Series(t_s=np.arange(n) * 0.1, q_true=one, q_meas=one, st_valid=np.ones(n, bool),
                        q_est=one, est_valid=np.ones(n, bool), q_ref=one, p_att=p,
                        alpha_true=np.zeros(n), alpha_ref=np.zeros(n), estimator=code)
    b = A.model_band(files, ov, 'a', series(p_att.copy()), 3.0, 0.1)
    assert set(b) == {'n_effective', 'band_95', 'skewness', 'n_samples', 'star_tracker_noise'}
    assert b['n_samples'] == 270 and b['star_tracker_noise'] == 'parameters'
    off = p_att.copy()
    off[100:] *= 1.2
    assert 'from step 100 on' in A.model_band(files, ov, 'a', series(off), 3.0, 0.1)['error']
    assert 'the parameters build estimator mekf, the run ran small_angle' in A.model_band(
        files, ov, 'a', series(p_att, A.ESTIMATORS['small_angle']), 3.0, 0.1)['error']
    assert 'parameter files of the run missing: /gone.yaml' in A.model_band(
        files, ov, 'a', series(p_att), 3.0, 0.1, missing=['/gone.yaml'])['error']
    assert A.model_band(files, ov, 'a', series(p_att, A.ESTIMATORS['st_kf']), 3.0, 0.1) is None
    assert A.model_band([], ov, 'a', series(p_att), 3.0, 0.1) is None
    bad = A.model_band([Path('/no/such/params.yaml')], ov, 'a', series(p_att), 3.0, 0.1)
    assert 'no model NEES band' in bad['error']


def test_table2_lines():
    metrics = {'spacecraft': {'a': {
        'estimator_name': 'mekf', 'e_m_rad': [2e-6, 2e-6, 2e-6], 'e_e_rad': [5e-7, 5e-7, float('nan')],
        'err': [0.75, 0.75, float('nan')],
        'baselines': {'star_tracker': {}, 'st_kf': {'e_e_rad': [1e-6] * 3, 'err': [0.5] * 3}}}}}
    lines = R.table2(metrics)
    assert lines[2] == '| A | star tracker | ē_m [rad] | 2.000e-06 | 2.000e-06 | 2.000e-06 |'
    assert lines[3] == '| A | **mekf** (in the loop) | ē_e [rad] | 5.000e-07 | 5.000e-07 | — |'
    assert lines[4] == '| A | **mekf** (in the loop) | ERR | 75.00 % | 75.00 % | — |'
    assert lines[5:] == ['| A | st_kf (replayed) | ē_e [rad] | 1.000e-06 | 1.000e-06 | 1.000e-06 |',
                         '| A | st_kf (replayed) | ERR | 50.00 % | 50.00 % | 50.00 % |']


def test_nees_of_no_sample_is_empty_not_an_error():
    """A bag cut before the settling time leaves no sample after it: no NEES, no IndexError
    (the mask of an empty selection was a float array)."""
    assert A.nees_stats(np.ones((5, 3)), np.broadcast_to(np.eye(3), (5, 3, 3)).copy(),
                        np.zeros(5, bool)) == {}
