"""How many runs a consistent filter would have inside their per-run NEES bands.

A campaign checks each run's time-averaged attitude NEES against the 95 % band
chi-square(3 N_eff) / N_eff, N_eff estimated from the run's own NEES series
(:func:`gw_navigation.evaluation.analysis.nees_stats`). With N_eff of a few to a few tens,
as in a 4000 s run whose attitude error wanders over hundreds of seconds, that band is an
approximation, and the fraction of runs inside it is not 95 % even for a filter that is
consistent by construction. This module measures that fraction by simulation, so a campaign's
measured fraction can be read against what it can be:

- *consistent*: each run's whitened attitude error is three independent stationary
  Gauss-Markov (AR(1)) series of unit variance, the time constant chosen so the NEES series
  has the run's own sample count and N_eff (for AR(1) errors of coefficient a the NEES has
  the autocorrelation a^(2j), so tau_int = (1 + a^2) / (2 (1 - a^2)));
  N_eff is then estimated from the synthetic series exactly as a run's is;
- *with the star tracker's unit-to-unit spread*: the truth's star tracker noise a relative
  ``rel_sigma`` (1-sigma) away from the datasheet value the filter assumes, drawn per run: the
  estimation error scales with that noise (the error budget: 95-99 % of it is star tracker
  noise), the filter's covariance does not, so the run's NEES scales by (1 + rel_sigma z)^2;
- *and biased*: the NEES further scaled by the campaign's own pooled mean over 3 (a filter
  that is conservative, or optimistic, on average by that factor).

``python -m gw_navigation.evaluation.nees_coverage CAMPAIGN_JSON`` prints the three beside
the measured fraction for every spacecraft of a campaign (``campaign.json``, or
``docs/results/monte_carlo_paper_dispersed.json``), and the slope of log NEES against the
log of the star tracker noise factor each run drew (its seed's dispersions, drawn again):
2 if the NEES follows the star tracker's noise squared, as above.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from gw_navigation.evaluation.analysis import effective_samples, nees_band

ST_NOISE_PARAM = 'sensors.star_tracker.mean_abs_error_rad'


def ar1_coefficient(n_samples: int, n_eff: float) -> float:
    """The AR(1) coefficient a whose errors' NEES series of ``n_samples`` samples has
    ``n_eff`` effective samples: tau_int = n / (2 n_eff) = (1 + a^2) / (2 (1 - a^2))."""
    tau = max(n_samples / (2.0 * n_eff), 0.5)
    return math.sqrt((2.0 * tau - 1.0) / (2.0 * tau + 1.0))


def synthetic_nees(n_samples: int, n_eff: float, rng: np.random.Generator) -> np.ndarray:
    """The NEES series (3 dof) of a consistent filter whose whitened errors are stationary
    AR(1) series with the coefficient of :func:`ar1_coefficient`."""
    from scipy import signal
    a = ar1_coefficient(n_samples, n_eff)
    w = rng.standard_normal((n_samples, 3))
    w[1:] *= math.sqrt(1.0 - a * a)             # e_0 = w_0: stationary from the start
    e = signal.lfilter([1.0], [1.0, -a], w, axis=0)
    return (e * e).sum(axis=1)


def expected_within(runs, trials: int = 10, rel_sigma: float = 0.0, scale: float = 1.0,
                    seed: int = 0) -> dict:
    """The fraction of synthetic runs inside their per-run band: ``runs`` (n_samples, n_eff)
    of the runs a campaign made, each simulated ``trials`` times; the NEES mean scaled by
    ``scale`` (1 + ``rel_sigma`` z)^2, z drawn per synthetic run. Deterministic in ``seed``."""
    rng = np.random.default_rng(seed)
    inside = below = above = 0
    for _ in range(trials):
        for n, n_eff in runs:
            nees = synthetic_nees(int(n), float(n_eff), rng)
            s = scale * (1.0 + rel_sigma * rng.standard_normal()) ** 2
            m = float(nees.mean()) * s
            lo, hi = nees_band(effective_samples(nees, fft=True))
            inside += lo <= m <= hi
            below += m < lo
            above += m > hi
    total = trials * len(runs)
    return {'runs': total, 'within_fraction': inside / total if total else float('nan'),
            'below': below, 'above': above}


def _star_tracker_factor(params: dict, seed: int, sc: int) -> float | None:
    """The star tracker noise factor (truth over datasheet) the run of ``seed`` drew for
    spacecraft ``sc``, None where the scenario does not disperse it."""
    from gw_dynamics.framework import dispersions as D
    for d in D.draw(params, seed, sc).values():
        if d['param'] == ST_NOISE_PARAM:
            return float(d['value']) / float(d['nominal'])
    return None


def _rel_sigma(params: dict) -> float:
    from gw_dynamics.framework import dispersions as D
    for e in D.selected(params):
        if e.param == ST_NOISE_PARAM:
            if not e.relative or e.dist != 'normal':
                raise ValueError(f'dispersions.{e.name}: only a relative normal spread is modelled')
            return float(e.sigma[0])
    return 0.0


def analyse(doc: dict, trials: int = 10, seed: int = 0) -> dict:
    """Per spacecraft of a campaign document: the measured fraction of runs inside their
    NEES band, the three expected fractions (module docstring), and the slope of log NEES
    against the log of each run's drawn star tracker noise factor."""
    from gw_dynamics.framework.params import load_node_params

    from gw_navigation.evaluation import monte_carlo as MC
    settings = doc.get('settings', {})
    scenario = settings.get('scenario') or 'paper_dispersed'
    params = load_node_params(MC.param_files(scenario), '/sc_a/sensors', {})
    rel = _rel_sigma(params)
    per_sc: dict[str, list] = {}
    for r in doc.get('runs', []):
        for sc, m in ((r.get('spacecraft') or {}).items()):
            n = (m or {}).get('nees_attitude') or {}
            if n.get('n_effective') and n.get('n_samples'):
                per_sc.setdefault(sc, []).append((int(r['seed']), n))
    out = {'scenario': scenario, 'star_tracker_rel_sigma': rel, 'trials': trials, 'seed': seed,
           'spacecraft': {}}
    for sc, got in sorted(per_sc.items()):
        runs = [(n['n_samples'], n['n_effective']) for _, n in got]
        means = np.array([n['mean'] for _, n in got], dtype=float)
        pooled_w = np.array([n['n_effective'] for _, n in got], dtype=float)
        bias = float((means * pooled_w).sum() / pooled_w.sum()) / 3.0
        k = 'abc'.index(sc)
        fac = [_star_tracker_factor(params, s, k) for s, _ in got]
        slope = None
        if all(f is not None for f in fac) and len(fac) > 2 and (means > 0).all():
            x = np.log(np.array(fac))
            if x.std() > 0:
                slope = float(np.polyfit(x, np.log(means), 1)[0])
        out['spacecraft'][sc] = {
            'runs': len(got),
            'measured_within_fraction': sum(bool(n.get('within_band')) for _, n in got) / len(got),
            'n_effective_range': [float(min(r[1] for r in runs)), float(max(r[1] for r in runs))],
            'expected_consistent': expected_within(runs, trials, 0.0, 1.0, seed)['within_fraction'],
            'expected_star_tracker_spread': expected_within(runs, trials, rel, 1.0, seed)['within_fraction'],
            'pooled_bias': bias,
            'expected_spread_and_bias': expected_within(runs, trials, rel, bias, seed)['within_fraction'],
            'log_nees_vs_log_star_tracker_factor_slope': slope}
    out['all'] = _pooled(params, per_sc)
    return out


def _pooled(params: dict, per_sc: dict) -> dict:
    """Over every run of every spacecraft: the slope of log NEES on log star tracker factor,
    and the other dispersed parameters ranked by |Spearman rho| of their drawn value with the
    run's NEES mean (the three strongest)."""
    from scipy.stats import spearmanr

    from gw_dynamics.framework import dispersions as D

    from gw_navigation.evaluation.campaign import flatten_dispersions
    rows = []
    for sc, got in per_sc.items():
        for seed, n in got:
            d = D.draw(params, seed, 'abc'.index(sc))
            st = next((v for v in d.values() if v['param'] == ST_NOISE_PARAM), None)
            rows.append((float(n['mean']), None if st is None else
                         float(st['value']) / float(st['nominal']),
                         flatten_dispersions({k: v for k, v in d.items()
                                              if v['param'] != ST_NOISE_PARAM})))
    out = {'runs': len(rows), 'log_nees_vs_log_star_tracker_factor_slope': None, 'others': []}
    if len(rows) < 3:
        return out
    y = np.array([m for m, _, _ in rows])
    if all(f is not None for _, f, _ in rows) and (y > 0).all():
        x = np.log(np.array([f for _, f, _ in rows]))
        if x.std() > 0:
            out['log_nees_vs_log_star_tracker_factor_slope'] = float(np.polyfit(x, np.log(y), 1)[0])
    ranked = []
    for name in sorted(set().union(*(set(d) for _, _, d in rows))):
        x = np.array([d.get(name, np.nan) for _, _, d in rows])
        good = np.isfinite(x)
        if good.sum() >= 3 and np.ptp(x[good]) > 0:
            rho = float(spearmanr(x[good], y[good])[0])
            if math.isfinite(rho):
                ranked.append({'parameter': name, 'spearman_rho': rho, 'n': int(good.sum())})
    ranked.sort(key=lambda e: (-abs(e['spearman_rho']), e['parameter']))
    out['others'] = ranked[:3]
    out['others_tested'] = len(ranked)
    return out


def to_markdown(res: dict) -> str:
    lines = [f'Per-run NEES bands of `{res["scenario"]}`: the fraction of runs inside, measured and '
             f'as a consistent filter would have it ({res["trials"]} synthetic runs per run, '
             f'seed {res["seed"]}; star tracker unit-to-unit spread {100 * res["star_tracker_rel_sigma"]:g} %)',
             '',
             '| SC | runs | N_eff | measured | consistent | + star tracker spread | + pooled bias '
             '| slope of log NEES on log star tracker factor |',
             '|---|---|---|---|---|---|---|---|']
    for sc, s in res['spacecraft'].items():
        sl = s['log_nees_vs_log_star_tracker_factor_slope']
        lines.append(
            f'| {sc.upper()} | {s["runs"]} | {s["n_effective_range"][0]:g}-{s["n_effective_range"][1]:g} '
            f'| {100 * s["measured_within_fraction"]:.0f} % | {100 * s["expected_consistent"]:.0f} % '
            f'| {100 * s["expected_star_tracker_spread"]:.0f} % '
            f'| {100 * s["expected_spread_and_bias"]:.0f} % (x{s["pooled_bias"]:.3f}) '
            f'| {"—" if sl is None else f"{sl:.2f}"} |')
    a = res.get('all') or {}
    if a.get('runs'):
        sl = a.get('log_nees_vs_log_star_tracker_factor_slope')
        lines += ['', f'Over all {a["runs"]} runs: slope of log NEES on log star tracker factor '
                  f'{"—" if sl is None else f"{sl:.2f}"}; the other dispersed parameters most '
                  f'correlated with the NEES mean (|Spearman rho|, of {a.get("others_tested", 0)} '
                  'tested): ' + (', '.join(f'{o["parameter"]} {o["spearman_rho"]:+.2f}'
                                          for o in a.get('others', [])) or 'none')]
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog='python -m gw_navigation.evaluation.nees_coverage',
        description='The fraction of a campaign\'s runs inside their per-run NEES band, beside '
        'the fraction a consistent filter would have with the same effective sample counts '
        '(with and without the star tracker\'s unit-to-unit noise spread the filter does not '
        'know, and the campaign\'s pooled bias).')
    ap.add_argument('campaign', type=Path, help='campaign.json (or the Monte Carlo\'s json in docs/results)')
    ap.add_argument('--trials', type=int, default=10, metavar='N',
                    help='synthetic runs per run of the campaign (default 10)')
    ap.add_argument('--seed', type=int, default=0, metavar='N', help='simulation seed (default 0)')
    ap.add_argument('--json', action='store_true', help='print JSON instead of a table')
    a = ap.parse_args(argv)
    if a.trials < 1:
        ap.error('--trials must be at least 1')
    try:
        doc = json.loads(a.campaign.read_text())
    except (OSError, ValueError) as exc:
        print(f'nees_coverage: cannot read {a.campaign}: {exc}', file=sys.stderr)
        return 2
    if not isinstance(doc, dict) or not isinstance(doc.get('runs'), list):
        print(f'nees_coverage: {a.campaign} is not a campaign document (no "runs" list)',
              file=sys.stderr)
        return 2
    res = analyse(doc, a.trials, a.seed)
    if not res['spacecraft']:
        print(f'nees_coverage: no run of {a.campaign} has an attitude NEES', file=sys.stderr)
        return 1
    print(json.dumps(res, indent=1) if a.json else to_markdown(res), end='' if not a.json else '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
