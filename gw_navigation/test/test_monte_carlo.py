"""The Monte Carlo driver (gw_navigation.evaluation.monte_carlo): the statistics over seeds against
numpy by hand, the kernel-to-Series adapter against the arrays analysis reads from a bag,
and a short two-seed run (finite metrics, seeds differ, a repeated seed repeats exactly)."""
import math
from pathlib import Path

import numpy as np
import pytest

from gw_navigation.evaluation import monte_carlo as M
from gw_navigation.evaluation.analysis import AXES, spacecraft_series


def fake_seed(seed, rng, missing=False):
    def three():
        return [float(x) for x in rng.normal(0.8, 0.05, 3)]
    scs = {}
    for sc in ('a', 'b'):
        scs[sc] = {'err': three(), 'e_e_rad': [float(x) for x in rng.uniform(5e-7, 1e-6, 3)],
                   'e_m_rad': [float(x) for x in rng.uniform(4e-6, 6e-6, 3)],
                   'control_error': {'rms_rad': [float(x) for x in rng.uniform(1e-6, 2e-6, 3)]}}
    if missing:
        scs['a']['err'][1] = None              # a NaN turned None by jsonable
        del scs['b']
    return {'seed': seed, 'spacecraft': scs}


def test_aggregate_against_numpy():
    rng = np.random.default_rng(7)
    runs = [fake_seed(s, rng, missing=(s == 3)) for s in range(1, 12)]
    agg = M.aggregate(runs)
    assert set(agg) == {'a', 'b'}
    for sc in ('a', 'b'):
        for q, get in (('err', lambda m: m['err']), ('e_e_rad', lambda m: m['e_e_rad']),
                       ('e_m_rad', lambda m: m['e_m_rad']),
                       ('control_rms_rad', lambda m: m['control_error']['rms_rad'])):
            for i, a in enumerate(AXES):
                vals = [get(r['spacecraft'][sc])[i] for r in runs if sc in r['spacecraft']]
                v = np.array([x for x in vals if x is not None])
                d = agg[sc][q][a]
                assert d['n'] == len(v)
                assert d['n_missing'] == len(runs) - len(v)
                assert d['mean'] == pytest.approx(v.sum() / len(v), rel=1e-12)
                sd = math.sqrt(((v - v.mean()) ** 2).sum() / (len(v) - 1))
                assert d['std'] == pytest.approx(sd, rel=1e-12)
                assert d['min'] == v.min() and d['max'] == v.max()
                s = np.sort(v)
                for p in M.PERCENTILES:
                    # linear interpolation between order statistics at rank p/100 (n - 1)
                    h = p / 100 * (len(s) - 1)
                    lo = math.floor(h)
                    hi = min(lo + 1, len(s) - 1)
                    want = s[lo] + (h - lo) * (s[hi] - s[lo])
                    assert d[f'p{p}'] == pytest.approx(want, rel=1e-12)
    # the value missing on seed 3 (sc a, ERR y) and the absent spacecraft b of seed 3
    assert agg['a']['err']['y']['n'] == 10 and agg['a']['err']['x']['n'] == 11
    assert agg['b']['err']['x']['n'] == 10


def test_describe_edge_cases():
    one = M.describe([0.5])
    assert one['mean'] == 0.5 and one['std'] is None and one['p5'] == one['p95'] == 0.5
    none = M.describe([None, float('nan')])
    assert none['n'] == 0 and none['n_missing'] == 2 and none['mean'] is None
    assert M.jsonable({'x': [np.float64('nan'), np.int64(3), np.bool_(True)]}) == \
        {'x': [None, 3, True]}


def test_series_recorder_gives_the_bag_arrays(tmp_path):
    """The adapter builds, from the kernel's records, exactly the arrays
    analysis.spacecraft_series reads from a bag of the same records."""
    from gw_dynamics.bag.shards import ShardWriter, merge_shards
    from gw_dynamics.bag.codec import codec_for
    from gw_dynamics.runner.kernel import Kernel
    k = Kernel(M.param_files('paper'), M.kernel_overrides(5, 30.0), ['a'])
    rec = M.SeriesRecorder(['a'])
    shard = ShardWriter(tmp_path / 'shards' / 'kernel.mcap', '/kernel')
    want = ('/sc_a/plant/truth', '/sc_a/sensors/frame', '/sc_a/navigation/solution')

    def record(topic, t_ns, arr, typ):
        rec(topic, t_ns, arr, typ)
        if topic in want:
            shard.add_topic(topic, typ)
            shard.write(topic, t_ns, codec_for(typ).encode(t_ns, arr, 'J2000'))
    k.run_loop(None, record)
    shard.close()
    merge_shards([tmp_path / 'shards' / 'kernel.mcap'], tmp_path / 'bag')
    from_bag = spacecraft_series(tmp_path / 'bag', 'a', k.run.clock.dt_s)
    mine = rec.series('a', k.run.clock.dt_s)
    assert len(mine.t_s) == k.run.clock.n_steps
    for f in from_bag.__dataclass_fields__:
        assert np.array_equal(getattr(mine, f), getattr(from_bag, f)), f


def _metrics(r):
    m = r['spacecraft']['a']
    return [*m['err'], *m['e_e_rad'], *m['e_m_rad']]


def test_short_monte_carlo_is_finite_seeded_and_deterministic():
    r1, r2, r1b = (M.run_seed(s, 30.0, 'paper', ['a']) for s in (1, 2, 1))
    assert [r['seed'] for r in (r1, r2, r1b)] == [1, 2, 1]
    assert r1['n_steps'] == 300 and r1['settle_s'] == 15.0        # min(100 s, half the run)
    for r in (r1, r2):
        v = _metrics(r)
        assert all(x is not None and math.isfinite(x) for x in v)
        assert all(0.0 < x < 1.0 for x in r['spacecraft']['a']['err'])
        assert set(r['spacecraft']['a']['baselines']) >= {'st_kf', 'small_angle'}
    assert _metrics(r1) != _metrics(r2)
    assert all(a != b for a, b in zip(_metrics(r1), _metrics(r2)))
    assert r1b['spacecraft'] == r1['spacecraft']                  # bit for bit
    assert M.aggregate([r1, r2, r1b])['a']['err']['x']['n'] == 3
    # the NEES band of the MEKF from its own error dynamics, the same for both seeds
    n1, n2 = (r['spacecraft']['a']['nees_attitude'] for r in (r1, r2))
    assert n1['band_from'] == n2['band_from'] == 'filter', (n1, n2)
    assert n1['band_95'] == n2['band_95'] and n1['n_samples'] == 150


def test_monte_carlo_sh_is_a_campaign_with_its_defaults():
    argv = M.campaign_argv(['--seeds', '5', '--jobs=3', '--out', 'D'])
    assert argv[:4] == ['--runs', '5', '--workers', '3']
    assert argv[argv.index('--scenario') + 1] == 'paper'
    assert argv[argv.index('--duration') + 1] == '1000'
    assert argv[argv.index('--out') + 1] == 'D' and argv.count('--out') == 1
    d = M.campaign_argv(['--scenario', 'paper_dispersed', '--seed-list', '1,2'])
    assert '--runs' not in d and d[d.index('--workers') + 1] == '2'
    assert Path(d[d.index('--out') + 1]).name.startswith('monte_carlo_paper_dispersed_')
    assert '--workers' not in M.campaign_argv(['--scheduler', 'tcp://h:8786'])


def test_the_settling_rule_of_runs_and_monte_carlo_is_one():
    from gw_navigation.evaluation.analysis import settle_times
    assert settle_times({}, 4000.0) == (100.0, 100.0)
    assert settle_times({}, 300.0) == (30.0, 30.0)            # 10 % of a short run
    p = {'scenario': {'metrics': {'settle_s': 500.0, 'control_settle_s': 50.0}}}
    assert settle_times(p, 600.0) == (300.0, 50.0)            # at most half the run
    # Monte Carlo reads the same rule from the scenario (paper.yaml: 100 s and 1500 s)
    assert M.settle_times(M.param_files('paper'), 4000.0) == (100.0, 1500.0)
    assert M.settle_times(M.param_files('paper'), 2000.0) == (100.0, 1000.0)


def test_shadow_estimators_are_fed_what_the_running_one_is():
    """A shadow of the running estimator itself (the MEKF beside the MEKF) reproduces its
    estimates bit for bit: each step's frame, the command of the step before, the ground
    ephemeris position and the desired attitude are handed over as navigation gets them. The
    other baselines run on the same inputs (valid, finite, different)."""
    from gw_dynamics.runner.kernel import Kernel
    k = Kernel(M.param_files('paper_dispersed'), M.kernel_overrides(4, 40.0), ['a', 'c'])
    rec = M.SeriesRecorder(['a', 'c'])
    sh = M.ShadowEstimators(k, ['mekf', 'st_kf', 'small_angle'])
    k.run_loop(None, M._both(rec, sh))
    for sc in ('a', 'c'):
        s = rec.series(sc, k.run.clock.dt_s)
        rep = sh.replays(sc)
        q, ok = rep['mekf']
        assert ok.all() and len(q) == len(s.q_est)
        np.testing.assert_array_equal(q, s.q_est)
        for n in ('st_kf', 'small_angle'):
            qb, okb = rep[n]
            assert okb[5:].all() and np.isfinite(qb).all() and not np.array_equal(qb, q)


def test_checks_count_nees_and_the_baselines_axis_by_axis():
    def seed(err, sa, st, nees_ok):
        return {'spacecraft': {'a': {'err': err, 'nees_attitude': {'within_band': nees_ok},
                                     'baselines': {'small_angle': {'err': sa}, 'st_kf': {'err': st},
                                                   'star_tracker': {'err': [0.0] * 3}}}}}
    runs = [seed([0.97, 0.97, 0.97], [0.96, 0.96, 0.96], [0.95, 0.95, 0.95], True),
            seed([0.97, 0.97, 0.97], [0.96, 0.98, 0.96], [0.95, 0.95, 0.95], False),
            seed([0.97, 0.97, None], [0.96, 0.96, 0.96], [0.99, 0.95, 0.95], True)]
    c = M.checks(runs)['a']
    assert c['n'] == 3 and c['nees_within_band'] == 2
    # one axis behind (seed 2: small-angle y, seed 3: st_kf x) or missing (seed 3 z) is behind
    assert c['ahead'] == {'small_angle': 1, 'st_kf': 2}
    assert c['ahead_fraction']['small_angle'] == pytest.approx(1 / 3)
    assert 'star_tracker' not in c['ahead']


def test_nees_ensemble_pools_the_runs_and_compares_their_spread():
    import math
    stats = [{'mean': 3.0, 'n_effective': 10.0}, {'mean': 1.5, 'n_effective': 30.0},
             {'mean': 6.0, 'n_effective': 10.0}, {}]          # a run without NEES is left out
    e = M.nees_ensemble(stats)
    assert e['runs'] == 3 and e['mean_of_means'] == pytest.approx(3.5)
    assert e['median_of_means'] == 3.0
    assert e['pooled_mean'] == pytest.approx((30 + 45 + 60) / 50)          # weighted by n_eff
    lo, hi = e['pooled_band_95']
    assert lo < 3.0 < hi and hi - lo < 1.5 and e['pooled_n_effective'] == 50.0
    assert e['pooled_within_band'] == (lo <= 2.7 <= hi)
    logs = [math.log(3.0), math.log(1.5), math.log(6.0)]
    mu = sum(logs) / 3
    assert e['log_spread'] == pytest.approx(math.sqrt(sum((x - mu) ** 2 for x in logs) / 2))
    assert e['log_spread_assumed'] == pytest.approx(
        (2 * math.sqrt(2 / 30) + math.sqrt(2 / 90)) / 3)
    assert M.nees_ensemble([{}, {'mean': None}]) == {}
    # consistent runs: chi-square means of their effective samples land near 3, inside the
    # pooled band (a 95 % band: 1 draw in 20 falls outside; this seed's does not) and with
    # the spread the per-run bands assume
    import numpy as np
    rng = np.random.default_rng(9)
    runs = [{'mean': float(rng.chisquare(3 * 12) / 12), 'n_effective': 12.0} for _ in range(200)]
    e = M.nees_ensemble(runs)
    assert e['pooled_within_band'] and e['log_spread'] == pytest.approx(e['log_spread_assumed'], rel=0.2)
