"""Navigation and DFACS end to end, through scripts/run.sh (issue 4): a shortened paper closed
loop with its metrics and report, and the large-angle case. The full 4000 s figures belong to
the report / benchmark, not to CI timing: the floors here are well below the targets."""
import json

import numpy as np
import pytest

from gwtest import assert_no_reorder_no_drop, assert_report_matches_summary, wait_for

DURATION = 600.0
STEP_NS = 100_000_000


@pytest.fixture(scope='module')
def paper(gw_run):
    # one process per spacecraft: the layout a host carries, the same bytes as the others
    # (tests/test_backbone.py) at a lower cost
    return gw_run('--scenario', 'paper', '--duration', str(DURATION), '--layout', 'spacecraft',
                  timeout=1200)


def test_paper_loop_metrics_for_every_spacecraft(paper):
    s = paper.summary
    m = s['metrics']
    assert sorted(m['spacecraft']) == ['a', 'b', 'c']
    for sc, x in m['spacecraft'].items():
        assert x['estimator_name'] == 'mekf'
        # the star tracker's mean |error| is the paper's 5e-6 rad (Table 2) per axis
        assert np.allclose(x['e_m_rad'], 5.0e-6, rtol=0.08), (sc, x['e_m_rad'])
        # ERR floor well below the 98 % target (a 600 s run still holds the filter's start)
        assert min(x['err']) > 0.90, (sc, x['err'])
        for b in ('st_kf', 'small_angle', 'star_tracker'):
            assert b in x['baselines'], (sc, b)
        # the raw star tracker compresses nothing; the running MEKF is reproduced offline
        assert np.allclose(x['baselines']['star_tracker']['err'], 0.0, atol=1e-9)
        # the small-angle filter of ref. [12] is the MEKF linearised about the start's
        # attitude: the spacecraft stays within ~1e-4 rad of it here, so the two agree; the
        # MEKF is not behind the star-tracker-only filter (its advantage grows with the run)
        for i in range(3):
            assert x['baselines']['small_angle']['err'][i] == pytest.approx(x['err'][i], abs=0.005), (sc, i)
            assert x['err'][i] > x['baselines']['st_kf']['err'][i] - 0.02, (sc, i)
        n = x['nees_attitude']
        assert 0.5 < n['mean'] < 10.0, (sc, n)
        assert n['dof'] == 3 and n['n_samples'] > 1000
        # the band from the MEKF's own error dynamics (nees_model), its series' estimate beside
        assert n['band_from'] == 'filter', (sc, n)
        assert n['band_95'][0] < 3.0 < n['band_95'][1] and n['n_effective_series'] > 0


def test_estimate_fed_loop_beats_measurement_fed(paper):
    """Fig. 11: in the band where the star tracker noise passes the loop (0.01-0.1 Hz) the
    estimate-fed control error is several times below the measurement-fed one."""
    m = paper.summary['metrics']
    meas = m['loops']['star_tracker']['spacecraft']
    for sc, x in m['spacecraft'].items():
        est_band = x['control_error']['band_rms_rad']['0.01-0.1 Hz']
        meas_band = meas[sc]['control_error']['band_rms_rad']['0.01-0.1 Hz']
        for i in range(3):
            assert est_band[i] < 0.6 * meas_band[i], (sc, i, est_band, meas_band)
        # the MOSA2 loop too
        assert x['mosa2_control_error']['rms_rad'][0] < meas[sc]['mosa2_control_error']['rms_rad'][0]


def test_estimator_converges_and_stays_unit(paper):
    from gw_navigation.evaluation.analysis import rotvec_errors, spacecraft_series
    for sc in 'abc':
        nav = paper.history(f'/sc_{sc}/navigation/solution')
        assert_no_reorder_no_drop(nav, STEP_NS, n_steps=int(DURATION * 10))
        # valid from the first star tracker sample on (step 0 or 1)
        assert wait_for(nav, lambda r: bool(r['valid']), within_steps=1).step <= 1
        s = spacecraft_series(paper.bag_dir, sc, 0.1)
        assert s.est_valid[10:].all()
        assert np.allclose(np.linalg.norm(s.q_est, axis=1), 1.0, atol=1e-12)
        e = rotvec_errors(s.q_true, s.q_est)
        tail = (s.t_s >= DURATION - 100.0) & s.st_valid
        last = np.abs(e[tail]).mean(axis=0)
        meas = np.abs(rotvec_errors(s.q_true, s.q_meas)[tail]).mean(axis=0)
        # converged: in the last 100 s the estimate is well inside the star tracker's noise
        # (measured 4e-7 / 5e-6 on the worst axis: 600 s is short of the paper's settling)
        assert np.all(last < 0.15 * meas), (sc, last, meas)


def test_report_written(paper):
    rep = paper.dir / 'report' / 'report.md'
    text = rep.read_text()
    assert 'Table 2' in text and 'Fig. 11' in text
    for sc in 'abc':
        for f in (f'fig9_attitude_{sc}.png', f'fig10_errors_{sc}.png',
                  f'fig11_control_{sc}.png', f'estimators_{sc}.png'):
            p = paper.dir / 'report' / f
            assert p.stat().st_size > 10_000, f
            assert f in text
    # the summary keeps the parameters the run used (the replay of baselines needs them)
    s = json.loads((paper.dir / 'summary.json').read_text())
    assert s['param_files'][-1].endswith('.run/overrides.yaml')
    # the report's Table 2 is the summary's
    assert_report_matches_summary(text, s)


def test_large_angle_mekf_converges_small_angle_does_not(gw_run):
    r = gw_run('--scenario', 'large_angle', '--duration', '120', '--spacecraft', 'a', timeout=600)
    x = r.summary['metrics']['spacecraft']['a']
    # ~30 deg from the desired attitude: the MEKF is global and converges ...
    assert max(x['e_e_rad']) < 1.5e-6, x['e_e_rad']
    assert min(x['err']) > 0.7
    # ... the small-angle filter, linearised about the desired attitude, does not
    assert min(x['baselines']['small_angle']['e_e_rad']) > 1e-3, x['baselines']['small_angle']
    assert x['baselines']['st_kf']['e_e_rad'][0] < 2e-6


def test_no_fault_is_detected_in_the_nominal_paper_loop(paper):
    """The on-board FDIR's tests run from 200 s on (navigation.fdir): in the nominal loop
    they never fire, on any spacecraft (no event recorded, no sample excluded)."""
    s = paper.summary
    assert s['faults'] == {'injected': [], 'restarts': []}
    bag = paper.bag()
    for sc in 'abc':
        t = f'/sc_{sc}/fdir/events'
        assert t not in bag.topics() or len(bag.history(t)) == 0, t


def test_a_filter_that_learns_its_star_tracker_noise_is_judged_by_what_it_learnt(gw_run):
    """navigation.mekf.star_tracker_noise on: the solution carries the sigma the filter
    weighs with, it moves off the datasheet's, and the metrics' NEES band is the filter's own,
    driven by that recorded sequence (bag -> series -> model)."""
    r = gw_run('--scenario', 'paper_dispersed', '--duration', '300', '--spacecraft', 'a',
               '--seed', '7', '-p', 'navigation.mekf.star_tracker_noise.prior_samples:=30',
               timeout=900)
    sig = r.history('/sc_a/navigation/solution').field('star_tracker_sigma_rad')
    assert len(sig) == 3000 and sig.min() > 0 and np.ptp(sig) > 0.01 * sig[0]
    n = r.summary['metrics']['spacecraft']['a']['nees_attitude']
    assert n['band_from'] == 'filter' and n['band_star_tracker_noise'] == 'recorded', n
    assert 'model_band_error' not in n
