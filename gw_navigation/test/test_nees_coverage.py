"""The per-run NEES band's coverage by simulation (gw_navigation.evaluation.nees_coverage)
against analytic results."""
import json
import math

import numpy as np
import pytest

from gw_navigation.evaluation import analysis as A, nees_coverage as C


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


def test_a_synthetic_run_has_unit_variance_errors_and_the_asked_effective_samples():
    """Its NEES averages 3 (three unit-variance components) and its N_eff, estimated as a
    run's, is near the asked one (the median of 40 runs within 20 %)."""
    rng = np.random.default_rng(8)
    got, means = [], []
    for _ in range(40):
        nees = C.synthetic_nees(20000, 100.0, rng)
        got.append(A.effective_samples(nees, fft=True))
        means.append(nees.mean())
    assert float(np.median(got)) == pytest.approx(100.0, rel=0.2)
    assert float(np.mean(means)) == pytest.approx(3.0, rel=0.03)


def test_white_consistent_runs_are_inside_95_percent_of_the_time():
    """Many effective samples: the chi-square band is exact, 95 % of the runs inside
    (binomial 1-sigma of 400 runs: 1.1 %)."""
    res = C.expected_within([(2000, 2000.0)] * 100, trials=4, seed=1)
    assert res['runs'] == 400
    assert res['within_fraction'] == pytest.approx(0.95, abs=0.04)
    assert res['below'] + res['above'] == 400 - round(400 * res['within_fraction'])


def test_an_unknown_noise_spread_takes_runs_out_of_a_narrow_band_as_predicted():
    """White runs of 20000 samples have a band of +-1.96 sqrt(2 / (3 n)) = +-1.1 % in log;
    a 10 % spread of the noise moves log NEES by 2 * 0.1 z: inside is then
    P(|N(0, sqrt(0.2^2 + (2 / (3 n))))| < 0.0113) = 4.5 % (binomial 1-sigma of 400: 1 %)."""
    n = 20000
    res = C.expected_within([(n, float(n))] * 100, trials=4, rel_sigma=0.1, seed=2)
    s_band = math.sqrt(2.0 / (3 * n))
    p = math.erf(1.96 * s_band / math.sqrt(2.0 * (0.2 ** 2 + s_band ** 2)))
    assert p == pytest.approx(0.045, abs=0.005)
    assert res['within_fraction'] == pytest.approx(p, abs=0.035)


def test_a_biased_filter_falls_below_its_bands():
    res = C.expected_within([(2000, 2000.0)] * 50, trials=2, scale=0.8, seed=3)
    assert res['within_fraction'] < 0.02 and res['below'] >= 98


def test_the_simulation_is_deterministic_in_its_seed():
    runs = [(3000, 20.0), (3000, 8.0)]
    assert C.expected_within(runs, 3, 0.1, 0.9, seed=4) == C.expected_within(runs, 3, 0.1, 0.9, seed=4)


def _campaign(tmp_path, runs):
    doc = {'settings': {'scenario': 'paper_dispersed'}, 'runs': runs}
    p = tmp_path / 'campaign.json'
    p.write_text(json.dumps(doc))
    return p


def test_the_cli_reads_a_campaign_and_draws_each_runs_star_tracker_factor_again(tmp_path, capsys):
    """Two spacecraft, eight seeds: each run's NEES mean made 3 times its drawn star tracker
    factor squared, so the slope of log NEES on log factor is exactly 2."""
    from gw_dynamics.framework.params import load_node_params

    from gw_navigation.evaluation import monte_carlo as MC
    params = load_node_params(MC.param_files('paper_dispersed'), '/sc_a/sensors', {})
    runs = []
    for seed in range(1, 9):
        sc = {}
        for i, name in enumerate('ab'):
            f = C._star_tracker_factor(params, seed, i)
            assert f is not None and 0.5 < f < 1.5 and f != 1.0
            sc[name] = {'nees_attitude': {'mean': 3.0 * f * f, 'n_samples': 1500,
                                          'n_effective': 30.0, 'within_band': seed % 2 == 0}}
        runs.append({'seed': seed, 'spacecraft': sc})
    runs.append({'seed': 9, 'status': 'failed', 'spacecraft': {}})     # a failed run: left out
    assert C.main([str(_campaign(tmp_path, runs)), '--trials', '2', '--json']) == 0
    res = json.loads(capsys.readouterr().out)
    assert res['star_tracker_rel_sigma'] == 0.1
    for name in 'ab':
        s = res['spacecraft'][name]
        assert s['runs'] == 8 and s['measured_within_fraction'] == 0.5
        assert s['log_nees_vs_log_star_tracker_factor_slope'] == pytest.approx(2.0, abs=1e-9)
        assert 0.0 <= s['expected_spread_and_bias'] <= 1.0
    assert res['all']['runs'] == 16
    assert res['all']['log_nees_vs_log_star_tracker_factor_slope'] == pytest.approx(2.0, abs=1e-9)
    assert res['all']['others'] and all(o['parameter'] != 'star_tracker_noise'
                                        for o in res['all']['others'])
    assert C.main([str(_campaign(tmp_path, runs)), '--trials', '1']) == 0
    assert '| A | 8 | 30-30 | 50 % |' in capsys.readouterr().out


def test_the_cli_refuses_what_is_not_a_campaign(tmp_path, capsys):
    bad = tmp_path / 'x.json'
    bad.write_text('[1, 2]')
    assert C.main([str(bad)]) == 2
    assert 'not a campaign document' in capsys.readouterr().err
    assert C.main([str(tmp_path / 'missing.json')]) == 2
    assert C.main([str(_campaign(tmp_path, []))]) == 1
    assert 'no run of' in capsys.readouterr().err
