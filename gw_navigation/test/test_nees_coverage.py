"""The per-run NEES band's coverage by simulation (gw_navigation.evaluation.nees_coverage)
against analytic results."""
import json
import math

import numpy as np
import pytest

from gw_navigation.evaluation import analysis as A, monte_carlo as MC, nees_coverage as C


def test_the_fft_autocorrelation_gives_a_runs_effective_sample_count():
    rng = np.random.default_rng(3)
    x = (np.cumsum(rng.normal(size=3000)) * 0.01 + rng.normal(size=3000)) ** 2
    assert A.effective_samples(x, fft=True) == pytest.approx(A.effective_samples(x), rel=1e-9)


@pytest.mark.parametrize('n_eff', [5.0, 40.0, 400.0])
def test_the_ar1_coefficient_gives_the_asked_integrated_autocorrelation(n_eff):
    """For AR(1) errors of coefficient a the NEES autocorrelation is a^(2j): its tau_int,
    1/2 + sum_j a^(2j) summed here term by term, is n / (2 n_eff)."""
    n = 40000
    a = C.ar1_coefficient(n, n_eff)
    j = np.arange(1, 2_000_000)
    tau = 0.5 + float(np.sum(a ** (2 * j)))
    assert tau == pytest.approx(n / (2 * n_eff), rel=1e-6)
    assert C.ar1_coefficient(n, 1e9) == 0.0          # fewer than one sample of correlation: white


def test_a_synthetic_run_has_unit_variance_errors_and_its_true_effective_samples():
    """Many effective samples, where the estimator is unbiased: the NEES averages 3 (three
    unit-variance components) and the estimated N_eff is the true one (median of 40 within
    15 %)."""
    rng = np.random.default_rng(8)
    got, means = [], []
    for _ in range(40):
        nees = C.synthetic_nees(20000, 400.0, rng)
        got.append(A.effective_samples(nees, fft=True))
        means.append(nees.mean())
    assert float(np.median(got)) == pytest.approx(400.0, rel=0.15)
    assert float(np.mean(means)) == pytest.approx(3.0, rel=0.03)


def test_few_effective_samples_are_estimated_too_many_and_the_calibration_inverts_that():
    """A run of 8000 samples with a true N_eff of 4: the estimate is well above 4 (the bias
    the calibration exists for); the true N_eff the calibration gives for the estimates'
    median is 4 again, and fresh series at that N_eff have estimates of that median."""
    n, true = 8000, 4.0
    rng = np.random.default_rng(21)
    est = [A.effective_samples(C.synthetic_nees(n, true, rng), fft=True) for _ in range(60)]
    med = float(np.median(est))
    assert med > 1.3 * true
    back, clamped = C.true_n_eff(n, med, seed=5)
    assert not clamped and back == pytest.approx(true, rel=0.2)
    again = [A.effective_samples(C.synthetic_nees(n, back, rng), fft=True) for _ in range(60)]
    assert float(np.median(again)) == pytest.approx(med, rel=0.15)
    grid, meds = C.calibration(n, 5)
    assert list(meds) == sorted(meds) and len(grid) == len(meds)
    assert C.true_n_eff(n, 1e-3, seed=5) == (grid[0], True)        # below the grid: its end
    assert C.true_n_eff(n, 5000.0, seed=5) == (5000.0, False)      # above: unbiased there


def test_the_batched_estimate_is_a_runs_estimate():
    rng = np.random.default_rng(13)
    x = C.synthetic_nees(6000, 9.0, rng, 7)
    assert x.shape == (7, 6000)
    want = [A.effective_samples(r, fft=True) for r in x]
    assert C.estimated_n_eff(x) == pytest.approx(want, rel=1e-12)


def test_the_isotonic_fit_pools_adjacent_violators():
    assert C._isotonic(np.array([1.0, 3.0, 2.0, 4.0])).tolist() == [1.0, 2.5, 2.5, 4.0]
    assert C._isotonic(np.array([5.0, 4.0, 3.0])).tolist() == [4.0, 4.0, 4.0]
    y = np.random.default_rng(2).normal(size=50)
    f = C._isotonic(y)
    assert (np.diff(f) >= 0).all() and f.sum() == pytest.approx(y.sum())


def test_the_pooled_test_of_consistent_campaigns():
    """Many effective samples: a consistent campaign's pooled mean is inside its pooled band
    about 95 % of the time; with few (runs of 8000 samples estimated at ~8), the estimated
    weights and the too-narrow summed band fail it far more often."""
    white = C.expected_within([(2000, 300.0)] * 20, trials=40, seed=7)
    assert white['pooled_within_fraction'] >= 0.85
    few = C.expected_within([(8000, 8.0)] * 30, trials=40, seed=7, cal_seed=5)
    assert few['pooled_within_fraction'] <= 0.8
    assert few['within_fraction'] < white['within_fraction']


def test_white_consistent_runs_are_inside_95_percent_of_the_time():
    """Many effective samples: the chi-square band is exact, 95 % of the runs inside
    (binomial 1-sigma of 400 runs: 1.1 %), with or without the calibration."""
    for cal in (True, False):
        res = C.expected_within([(2000, 300.0)] * 100, trials=4, seed=1, calibrate=cal)
        assert res['runs'] == 400
        assert res['within_fraction'] == pytest.approx(0.95, abs=0.04)
        assert res['below'] + res['above'] == 400 - round(400 * res['within_fraction'])
        assert res['with_factor'] == res['within_fraction']      # no spread given


def test_an_unknown_noise_spread_takes_runs_out_of_a_narrow_band_as_predicted():
    """White runs of 20000 samples have a band of +-1.96 sqrt(2 / (3 n)) = +-1.1 % in log;
    a 10 % spread of the noise moves log NEES by 2 * 0.1 z: inside is then
    P(|N(0, sqrt(0.2^2 + (2 / (3 n))))| < 0.0113) = 4.5 % (binomial 1-sigma of 400: 1 %)."""
    n = 20000
    res = C.expected_within([(n, float(n))] * 100, trials=4, rel_sigma=0.1, seed=2,
                            calibrate=False)
    s_band = math.sqrt(2.0 / (3 * n))
    p = math.erf(1.96 * s_band / math.sqrt(2.0 * (0.2 ** 2 + s_band ** 2)))
    assert p == pytest.approx(0.045, abs=0.005)
    assert res['with_factor'] == pytest.approx(p, abs=0.03)
    assert res['within_fraction'] == pytest.approx(0.95, abs=0.04)


def test_a_runs_own_factor_scales_its_nees():
    """Each run's factor f scales its NEES by f^2: f = 1 changes nothing, f = 2 (NEES x4,
    far above a band of 2000 samples) takes every run out."""
    runs = [(2000, 2000.0)] * 50
    ones = C.expected_within([r + (1.0,) for r in runs], trials=2, seed=3)
    assert ones['with_factor'] == ones['within_fraction'] > 0.85
    twos = C.expected_within([r + (2.0,) for r in runs], trials=2, seed=3)
    assert twos['with_factor'] == 0.0 and twos['within_fraction'] == ones['within_fraction']


def test_the_simulation_is_deterministic_in_its_seed():
    runs = [(3000, 20.0, 1.1), (3000, 8.0, 0.9)]
    assert C.expected_within(runs, 3, seed=4) == C.expected_within(runs, 3, seed=4)
    assert C.expected_within(runs, 3, seed=4) != C.expected_within(runs, 3, seed=6)


def _campaign(tmp_path, runs, settings=None):
    doc = {'settings': settings if settings is not None else {'scenario': 'paper_dispersed'},
           'runs': runs}
    p = tmp_path / 'campaign.json'
    p.write_text(json.dumps(doc))
    return p


def _applied_factor(seed, sc):
    """The star tracker noise the sensors of (seed, sc) are built with, over the nominal:
    what dispersions.apply gives the truth modules (the sensors' own path)."""
    from gw_dynamics.framework import dispersions as D
    from gw_dynamics.framework.params import get, load_node_params
    p = load_node_params(MC.param_files('paper_dispersed'), f'/sc_{sc}/sensors', {})
    applied, _ = D.apply(p, seed, 'abc'.index(sc))
    return get(applied, C.ST_NOISE_PARAM) / get(p, C.ST_NOISE_PARAM)


def _runs_without_dispersions(within=lambda seed: seed % 2 == 0):
    runs = []
    for seed in range(1, 9):
        sc = {}
        for name in 'ab':
            f = _applied_factor(seed, name)
            assert 0.5 < f < 1.5 and f != 1.0
            sc[name] = {'nees_attitude': {'mean': 3.0 * f * f, 'n_samples': 1500,
                                          'n_effective': 30.0, 'within_band': within(seed)}}
        runs.append({'seed': seed, 'status': 'ok', 'spacecraft': sc})
    return runs


def test_the_cli_draws_each_runs_star_tracker_factor_again_as_the_sensors_apply_it(tmp_path, capsys):
    """No dispersions recorded: each run's factor drawn again from its seed; each run's NEES
    mean made 3 f^2 with f as the sensors applied it, so the slope is exactly 2 (R^2 1); the
    measured share is the campaign's own check's; a failed run is left out."""
    runs = _runs_without_dispersions()
    runs.append({'seed': 9, 'status': 'failed', 'spacecraft': None})
    assert C.main([str(_campaign(tmp_path, runs)), '--trials', '2', '--json']) == 0
    res = json.loads(capsys.readouterr().out)
    checks = MC.checks([r for r in runs if r['status'] == 'ok'])
    for name in 'ab':
        s = res['spacecraft'][name]
        assert s['runs'] == 8 and s['runs_without_nees'] == 0
        assert s['measured_within_fraction'] == checks[name]['nees_within_band_fraction'] == 0.5
        reg = s['log_nees_on_log_star_tracker_factor']
        assert reg['slope'] == pytest.approx(2.0, abs=1e-9) and reg['r2'] == pytest.approx(1.0)
        assert s['expected_consistent'] > 0.5 and s['expected_with_star_tracker_factor'] is not None
    assert res['all']['runs'] == 16
    assert res['all']['log_nees_on_log_star_tracker_factor']['slope'] == pytest.approx(2.0, abs=1e-9)
    assert res['all']['others'] and all(o['parameter'] != 'star_tracker_noise[0]' and
                                        not o['parameter'].startswith('star_tracker_noise')
                                        for o in res['all']['others'])
    assert C.main([str(_campaign(tmp_path, runs)), '--trials', '1']) == 0
    assert '| A | 8 | 30-30 | 50 % |' in capsys.readouterr().out


def test_recorded_dispersions_are_used_and_a_run_without_nees_counts_outside(tmp_path, capsys):
    """A campaign whose runs record their dispersions: those factors are used (here made
    up, 1.2 for every run: the slope cannot be fitted, the shares are still given); a run
    without NEES counts as outside, as the campaign's check counts it, and is not simulated."""
    runs = []
    for seed in range(1, 5):
        d = {'star_tracker_noise': {'param': C.ST_NOISE_PARAM, 'value': 1.2e-6, 'nominal': 1e-6}}
        nees = {'mean': 3.0, 'n_samples': 1000, 'n_effective': 200.0, 'within_band': True}
        runs.append({'seed': seed, 'status': 'ok', 'dispersions': {'a': d},
                     'spacecraft': {'a': {'nees_attitude': nees if seed < 4 else {}}}})
    path = _campaign(tmp_path, runs, settings={'scenario': 'no_such_scenario'})  # never redrawn
    assert C.main([str(path), '--trials', '4', '--json', '--model-runs', '0']) == 0
    cap = capsys.readouterr()
    assert 'no model band' not in cap.err
    s = json.loads(cap.out)['spacecraft']['a']
    assert s['runs'] == 4 and s['runs_without_nees'] == 1 and s['measured_within_fraction'] == 0.75
    assert s['log_nees_on_log_star_tracker_factor'] is None
    # NEES x 1.44 against a band of ~+-13 %: every synthetic run out with the factor
    assert s['expected_with_star_tracker_factor'] == 0.0 and s['expected_consistent'] > 0.8
    # the model band needs the scenario: said, and the rest given
    assert C.main([str(path), '--trials', '4', '--json']) == 0
    cap = capsys.readouterr()
    assert 'no model band (the model band needs the campaign' in cap.err
    assert json.loads(cap.out)['spacecraft']['a'] == s and 'model' not in json.loads(cap.out)


def test_the_model_band_rescores_the_runs(tmp_path, capsys):
    """The filter's own band: the runs inside it counted from their means alone (whatever
    band they were made with), a consistent filter's simulated runs mostly inside, the band
    the filter's (computed here from its matrices), and each run's star tracker factor in
    the truth: 1 as consistent, 2 mostly outside."""
    from gw_navigation.evaluation import nees_model as NM
    means = [3.0, 2.5, 3.6, 0.05, 80.0, 2.9]

    def runs(factor=None):
        out = []
        for i, m in enumerate(means):
            r = {'seed': i + 1, 'status': 'ok', 'sim_s': 60.0, 'settle_s': 6.0,
                 'spacecraft': {'a': {'nees_attitude': {'mean': m, 'n_samples': 540,
                                                        'n_effective': 50.0,
                                                        'within_band': True}}}}
            if factor is not None:
                r['dispersions'] = {'a': {'st': {'param': C.ST_NOISE_PARAM,
                                                 'value': factor * 5e-6, 'nominal': 5e-6}}}
            out.append(r)
        return out
    path = _campaign(tmp_path, runs(), settings={'scenario': 'paper'})
    assert C.main([str(path), '--trials', '1', '--model-runs', '200', '--json']) == 0
    m = json.loads(capsys.readouterr().out)['model']['spacecraft']['a']
    f, dt = NM.onboard_filter(MC.param_files('paper'), {'sim.duration_s': 60.0}, 'a')
    c = NM.mean_nees_cumulants(NM.kalman_steps(*NM.filter_matrices(f), 600, 60), 600)
    assert m['band_95'] == pytest.approx(NM.band_three_moments(3.0, c['variance'], c['third']),
                                         abs=2e-5)
    assert m['runs'] == 6 and m['measured_within'] == 4
    assert m['measured_below'] == 1 and m['measured_above'] == 1
    assert 0.88 <= m['consistent_within_fraction'] <= 1.0
    assert m['consistent_with_star_tracker_factor'] is None      # paper: nothing dispersed
    assert C.main([str(path), '--trials', '1', '--model-runs', '50']) == 0
    assert 'All spacecraft: 4 of 6 runs inside' in capsys.readouterr().out
    def rescored_with(key, value):
        """The re-scoring's text with the fifth run's NEES block given ``key: value``."""
        rs = runs()
        rs[4]['spacecraft']['a']['nees_attitude'][key] = value
        path = _campaign(tmp_path, rs, settings={'scenario': 'paper'})
        assert C.main([str(path), '--trials', '1', '--model-runs', '50']) == 0
        return capsys.readouterr().out
    # a run whose metrics found the model not its own is left out, and said
    out = rescored_with('model_band_error', 'a: no model NEES band (x)')
    assert 'All spacecraft: 4 of 5 runs inside' in out and '1 runs left out' in out
    # a run whose filter estimated its star tracker noise has its own band: not re-scored
    out = rescored_with('band_star_tracker_noise', 'recorded')
    assert 'All spacecraft: 4 of 5 runs inside' in out and '1 runs not re-scored' in out
    assert 'runs left out' not in out
    for factor, lo, hi in ((1.0, 0.85, 1.0), (2.0, 0.0, 0.3)):
        path = _campaign(tmp_path, runs(factor), settings={'scenario': 'paper'})
        assert C.main([str(path), '--trials', '30', '--model-runs', '10', '--json']) == 0
        got = json.loads(capsys.readouterr().out)['model']['spacecraft']['a']
        assert lo <= got['consistent_with_star_tracker_factor'] <= hi, (factor, got)


def test_runs_with_the_filters_band_are_read_with_their_series_estimate():
    """A run made with the filter's band: the series analysis takes its n_effective_series
    and the chi-square band of it, not the filter's count."""
    from gw_navigation.evaluation.analysis import nees_band
    n = {'mean': 2.0, 'dof': 3, 'n_samples': 39000, 'n_effective': 5.721,
         'band_95': [1.56, 5.48], 'within_band': True, 'band_from': 'filter',
         'n_effective_series': 30.0}
    v = C.series_view(n)
    lo, hi = nees_band(30.0)
    assert v['n_effective'] == 30.0 and v['band_95'] == [lo, hi] and v['band_from'] == 'series'
    assert v['within_band'] is (lo <= 2.0 <= hi) and v['within_band'] is False
    old = dict(n, band_from='series')
    assert C.series_view(old) is old
    assert 'n_effective' not in C.series_view({k: x for k, x in n.items()
                                               if k != 'n_effective_series'})


def test_the_cli_refuses_what_it_cannot_read(tmp_path, capsys):
    bad = tmp_path / 'x.json'
    bad.write_text('[1, 2]')
    assert C.main([str(bad)]) == 2
    assert 'not a campaign document' in capsys.readouterr().err
    assert C.main([str(tmp_path / 'missing.json')]) == 2
    assert 'cannot read' in capsys.readouterr().err
    assert C.main([str(_campaign(tmp_path, []))]) == 1
    assert 'no run of' in capsys.readouterr().err
    # no recorded dispersions, and a scenario this checkout does not have: said, exit 2
    runs = _runs_without_dispersions()
    assert C.main([str(_campaign(tmp_path, runs, {'scenario': 'mine'}))]) == 2
    assert "scenario 'mine' is not one of" in capsys.readouterr().err
    assert C.main([str(_campaign(tmp_path, runs, {'scenario': 'paper_dispersed',
                                                   'params_files': ['/nonexistent.yaml']}))]) == 2
    assert 'params files not found: /nonexistent.yaml' in capsys.readouterr().err
    assert C.main([str(_campaign(tmp_path, runs, {}))]) == 2
    assert 'name no scenario' in capsys.readouterr().err
    del runs[0]['seed']
    assert C.main([str(_campaign(tmp_path, runs))]) == 2
    assert 'records neither its dispersions nor its seed' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        C.main([str(bad), '--trials', '0'])



def test_the_campaigns_overrides_change_the_redrawn_factors(tmp_path, capsys):
    """A campaign run with another star tracker spread (-p on the dispersion's sigma): the
    factors drawn again follow it (twice the sigma: twice the log factor's deviation)."""
    runs = _runs_without_dispersions()
    outs = []
    for sigma in (0.1, 0.2):
        ov = {'dispersions.star_tracker_noise.sigma': sigma}
        assert C.main([str(_campaign(tmp_path, runs, {'scenario': 'paper_dispersed',
                                                      'overrides': ov})), '--trials', '1',
                       '--json']) == 0
        outs.append(json.loads(capsys.readouterr().out))
    r1 = outs[0]['all']['log_nees_on_log_star_tracker_factor']
    r2 = outs[1]['all']['log_nees_on_log_star_tracker_factor']
    # the NEES were made with the sigma-0.1 factors: against the sigma-0.2 ones the slope halves
    assert r1['slope'] == pytest.approx(2.0, abs=1e-9)
    assert r2['slope'] == pytest.approx(1.0, rel=0.05)
