"""How many runs a consistent filter would have inside their per-run NEES bands.

A campaign checks each run's time-averaged attitude NEES against the 95 % band
chi-square(3 N_eff) / N_eff, N_eff estimated from the run's own NEES series
(:func:`gw_navigation.evaluation.analysis.nees_stats`, :func:`~gw_navigation.evaluation.
analysis.effective_samples`). In a 4000 s run whose attitude error wanders over hundreds of
seconds there are only a few to a few tens of effective samples, and there that estimate is
biased high (the autocorrelation of a short series, cut where it first falls below 0.05,
misses its tail): the band is too narrow, and even a filter consistent by construction has
fewer than 95 % of its runs inside. This module measures by simulation what fraction such a
filter would have, so a campaign's measured fraction can be read against what it can be:

- *consistent*: each run's whitened attitude error is three independent stationary
  Gauss-Markov (AR(1)) series of unit variance (for AR(1) errors of coefficient a the NEES
  has the autocorrelation a^(2j), so tau_int = (1 + a^2) / (2 (1 - a^2)) and
  N_eff = n / (2 tau_int)); the true N_eff of each synthetic run is the one for which the
  estimator's median gives the run's own *estimated* N_eff (:func:`calibration`), and the
  band is then built from the synthetic series exactly as a run's is. One error shape
  (exponentially correlated): the real error's axes mix contributors of other time constants;
- *with the star tracker's drawn noise*: each run's NEES further scaled by f^2, f the run's
  own drawn star tracker noise factor (truth over the datasheet value the filter assumes): the
  estimation error scales with that noise while the filter's covariance does not. An upper
  bound of its effect: the star tracker is 95-99 % of the mean error (error budget, A, seeds
  1-3), less of its variance on the y axis, where the GRS readout takes ~18 %.

It also simulates the campaign's pooled test (the runs' NEES means weighted by their
estimated N_eff against the chi-square band of the summed N_eff): a share of consistent
synthetic campaigns fail it too.

That is the band of the runs made before the metrics took the band from the filter's own
error dynamics (:mod:`gw_navigation.evaluation.nees_model`, ``band_from: filter``). The model
section (:func:`model_coverage`, ``--model-runs``) re-scores a campaign's runs against that
band and simulates a filter consistent by construction with the filter's own matrices,
alone and with each run's star tracker factor in its truth.

``python -m gw_navigation.evaluation.nees_coverage CAMPAIGN_JSON`` prints all of it beside the
measured fraction for every spacecraft of a campaign (``campaign.json``, or
``docs/results/monte_carlo_paper_dispersed.json``), and the regression of log NEES on the log
of each run's star tracker factor (slope 2 if the NEES follows that noise squared) with its
standard error and R^2, and the other dispersed values most correlated with the NEES. The
factors are the runs' recorded dispersions, or (a campaign file without them) drawn again
from each run's seed with the campaign's scenario, params files and overrides.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

from gw_navigation.evaluation.analysis import (effective_samples, effective_samples_rows,
                                               nees_band)

ST_NOISE_PARAM = 'sensors.star_tracker.mean_abs_error_rad'
# true N_eff of the calibration grid (per run length): below 1 a run is one correlated
# stretch; above 400 the estimator is unbiased to a few per cent
CAL_GRID = (0.25, 0.35, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0,
            48.0, 64.0, 100.0, 160.0, 250.0, 400.0)
CAL_SERIES = 200           # synthetic series per grid point
CHUNK = 25                 # series generated at once (memory: CHUNK x n x 3 doubles)


class CoverageError(ValueError):
    """A campaign document this tool cannot read (said, exit 2)."""


def ar1_coefficient(n_samples: int, n_eff: float) -> float:
    """The AR(1) coefficient a whose errors' NEES series of ``n_samples`` samples has
    ``n_eff`` effective samples: tau_int = n / (2 n_eff) = (1 + a^2) / (2 (1 - a^2))."""
    tau = max(n_samples / (2.0 * n_eff), 0.5)
    return math.sqrt((2.0 * tau - 1.0) / (2.0 * tau + 1.0))


def synthetic_nees(n_samples: int, n_eff: float, rng: np.random.Generator,
                   k: int | None = None) -> np.ndarray:
    """The NEES series (3 dof) of a consistent filter whose whitened errors are stationary
    AR(1) series with the coefficient of :func:`ar1_coefficient`: (n,), or (k, n) for ``k``
    independent series."""
    from scipy import signal
    a = ar1_coefficient(n_samples, n_eff)
    w = rng.standard_normal((n_samples, 3 * (k or 1)))
    w[1:] *= math.sqrt(1.0 - a * a)             # e_0 = w_0: stationary from the start
    e = signal.lfilter([1.0], [1.0, -a], w, axis=0)
    nees = (e * e).reshape(n_samples, k or 1, 3).sum(axis=2).T
    return nees if k else nees[0]


def estimated_n_eff(nees: np.ndarray) -> np.ndarray:
    """The estimated N_eff of each row of ``nees`` (k, n), as a run's is estimated."""
    return effective_samples_rows(nees)


def _runs(n_samples: int, n_eff: float, k: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """(NEES means, estimated N_eff) of ``k`` synthetic consistent runs, made CHUNK at once."""
    means, n_hat = [], []
    for start in range(0, k, CHUNK):
        nees = synthetic_nees(n_samples, n_eff, rng, min(CHUNK, k - start))
        means.append(nees.mean(axis=1))
        n_hat.append(estimated_n_eff(nees))
    return np.concatenate(means), np.concatenate(n_hat)


def _isotonic(y: np.ndarray) -> np.ndarray:
    """The non-decreasing least-squares fit of ``y`` (scipy's pool adjacent violators)."""
    from scipy.optimize import isotonic_regression
    return np.asarray(isotonic_regression(np.asarray(y, dtype=float)).x)


@lru_cache(maxsize=16)
def calibration(n_samples: int, seed: int = 0) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(true N_eff grid, the estimator's median N_eff at each) for runs of ``n_samples``
    samples: :data:`CAL_SERIES` synthetic series per point of :data:`CAL_GRID`, the medians
    made non-decreasing by an isotonic fit. Deterministic in (n_samples, seed)."""
    rng = np.random.default_rng([seed, int(n_samples), 1])
    grid = [g for g in CAL_GRID if g <= n_samples]
    med = [float(np.median(_runs(n_samples, g, CAL_SERIES, rng)[1])) for g in grid]
    return tuple(grid), tuple(_isotonic(np.array(med)).tolist())


def true_n_eff(n_samples: int, n_hat: float, seed: int = 0) -> tuple[float, bool]:
    """(the true N_eff whose estimates have the median ``n_hat``, clamped): log-log
    interpolation in :func:`calibration` (a flat stretch of it, where estimates do not tell
    true values apart, read at its middle); clamped to the grid's ends where ``n_hat`` lies
    outside the medians it spans (True then; above the grid, where the estimator is unbiased,
    ``n_hat`` itself)."""
    grid, med = calibration(int(n_samples), seed)
    lg, lm = np.log(grid), np.log(med)
    x = math.log(max(n_hat, 1e-9))
    if x > lm[-1] and grid[-1] < n_samples:
        return float(min(n_hat, n_samples)), False
    if x < lm[0] or x > lm[-1]:
        return float(grid[0] if x < lm[0] else grid[-1]), True
    # one point per distinct median: a plateau at the mean log of its grid points
    xs, ys = [], []
    for v in np.unique(lm):
        xs.append(float(v))
        ys.append(float(lg[lm == v].mean()))
    return float(math.exp(np.interp(x, xs, ys))), False


def expected_within(runs, trials: int = 10, rel_sigma: float = 0.0, seed: int = 0,
                    calibrate: bool = True, cal_seed: int = 0) -> dict:
    """Consistent synthetic campaigns like one made. ``runs``: one (n_samples, estimated
    N_eff[, star tracker factor f]) per run of it, each simulated ``trials`` times at the true
    N_eff whose estimates have that median (``calibrate``, with :func:`calibration` of
    ``cal_seed``; else the estimate itself). Returns the share of synthetic runs inside their
    per-run band (``within_fraction``), the same with each run's NEES scaled by f^2
    (``with_factor``: f as given, else 1 + ``rel_sigma`` z, z drawn per synthetic run), and
    the share of the ``trials`` synthetic campaigns whose pooled mean NEES (weighted by the
    estimated N_eff, as the campaign's check pools) lies inside its pooled band
    (``pooled_within_fraction``). Deterministic in ``seed``."""
    rng = np.random.default_rng([seed, 2])
    inside = inside_f = below = above = clamped = pooled_in = 0
    for _ in range(trials):
        means, weights = [], []
        for run in runs:
            n, n_hat = int(run[0]), float(run[1])
            f = float(run[2]) if len(run) > 2 and run[2] is not None else None
            if calibrate:
                n_eff, c = true_n_eff(n, n_hat, cal_seed)
                clamped += c
            else:
                n_eff = n_hat
            nees = synthetic_nees(n, n_eff, rng)
            z = rng.standard_normal()               # drawn always: one stream whatever f is
            s = (f if f is not None else 1.0 + rel_sigma * z) ** 2
            m = float(nees.mean())
            ne = effective_samples(nees, fft=True)
            lo, hi = nees_band(ne)
            inside += lo <= m <= hi
            inside_f += lo <= m * s <= hi
            below += m < lo
            above += m > hi
            means.append(m)
            weights.append(ne)
        if runs:
            w = np.array(weights)
            pooled = float((np.array(means) * w).sum() / w.sum())
            lo, hi = nees_band(float(w.sum()))
            pooled_in += lo <= pooled <= hi
    total = trials * len(runs)
    frac = (lambda k: k / total) if total else (lambda k: float('nan'))
    return {'runs': total, 'within_fraction': frac(inside), 'with_factor': frac(inside_f),
            'below': below, 'above': above, 'clamped': clamped,
            'pooled_within_fraction': pooled_in / trials if runs and trials else float('nan')}


def _factor(d: dict | None) -> float | None:
    """The star tracker noise factor (drawn over nominal) of one spacecraft's dispersions
    (entry -> {param, value, nominal, ...}); None if not dispersed or its nominal is 0."""
    for e in (d or {}).values():
        if isinstance(e, dict) and e.get('param') == ST_NOISE_PARAM:
            nom, val = float(e.get('nominal') or 0.0), float(e.get('value') or 0.0)
            return val / nom if nom > 0 and val > 0 else None
    return None


def _redraw(doc: dict):
    """A function (seed, spacecraft) -> that run's dispersions, drawn again with the
    campaign's scenario, params files and overrides (CoverageError if they cannot be found)."""
    from gw_dynamics.framework import dispersions as D
    from gw_dynamics.framework.params import ConfigError, load_node_params
    from gw_dynamics.runner.spec import scenarios as scenario_names

    from gw_navigation.evaluation import monte_carlo as MC
    s = doc.get('settings') or {}
    scenario = s.get('scenario')
    if not scenario:
        raise CoverageError('its settings name no scenario (and its runs record no dispersions)')
    files = [Path(f) for f in s.get('params_files') or []]
    missing = [str(f) for f in files if not f.is_file()]
    if scenario not in scenario_names() or missing:
        raise CoverageError('its runs record no dispersions, and they cannot be drawn again here: '
                            + (f'scenario {scenario!r} is not one of {", ".join(scenario_names())}'
                               if scenario not in scenario_names() else
                               f'params files not found: {", ".join(missing)}'))
    try:
        params = {sc: load_node_params(MC.param_files(scenario, files), f'/sc_{sc}/sensors',
                                       dict(s.get('overrides') or {})) for sc in 'abc'}
    except ConfigError as exc:
        raise CoverageError(f'cannot load its parameters: {exc}') from None
    return lambda seed, sc: D.draw(params[sc], int(seed), 'abc'.index(sc))


def _regression(x: np.ndarray, y: np.ndarray) -> dict | None:
    """Least squares y = a x + b: slope, its standard error, R^2 (None if x does not vary)."""
    if len(x) < 3 or float(np.ptp(x)) == 0.0:
        return None
    xm, ym = x - x.mean(), y - y.mean()
    slope = float((xm * ym).sum() / (xm * xm).sum())
    res = ym - slope * xm
    se = math.sqrt(float((res * res).sum()) / (len(x) - 2) / float((xm * xm).sum()))
    r2 = 1.0 - float((res * res).sum()) / float((ym * ym).sum()) if (ym * ym).sum() > 0 else 0.0
    return {'slope': slope, 'slope_se': se, 'r2': r2, 'n': int(len(x))}


def series_view(n: dict) -> dict:
    """A run's NEES statistics as the band estimated from its series judges them (what this
    module's simulation reproduces): as recorded for a run made so, or, for a run whose band
    came from its filter (``band_from: filter``), its ``n_effective_series`` and the
    chi-square band of it."""
    if n.get('band_from') != 'filter':
        return n
    ne = n.get('n_effective_series')
    if not ne or n.get('mean') is None:
        return {k: v for k, v in n.items() if k not in ('n_effective', 'within_band')}
    lo, hi = nees_band(float(ne))
    return dict(n, n_effective=float(ne), band_95=[lo, hi],
                within_band=bool(lo <= float(n['mean']) <= hi), band_from='series')


def analyse(doc: dict, trials: int = 10, seed: int = 0) -> dict:
    """Per spacecraft of a campaign document: the measured fraction of its runs inside their
    NEES band estimated from the series (:func:`series_view`; a run without NEES is outside,
    as the campaign's checks count it), the
    expected fractions of the module docstring, the regression of log NEES on log star
    tracker factor; over all runs, that regression and the other dispersed values ranked by
    |Spearman rho| with the NEES mean."""
    from gw_navigation.evaluation.campaign import flatten_dispersions, rank_by_spearman
    runs = [r for r in doc.get('runs', []) if r.get('status', 'ok') == 'ok' and r.get('spacecraft')]
    redraw = None
    per_sc: dict[str, dict] = {}
    rows = []                                       # (sc, NEES mean, factor, other draws)
    for r in runs:
        for sc, m in sorted(r['spacecraft'].items()):
            if sc not in ('a', 'b', 'c'):
                raise CoverageError(f'run {r.get("id", r.get("seed"))} has a spacecraft {sc!r}')
            c = per_sc.setdefault(sc, {'runs': 0, 'within': 0, 'sim': [], 'no_nees': 0})
            c['runs'] += 1
            n = series_view((m or {}).get('nees_attitude') or {})
            c['within'] += bool(n.get('within_band'))
            if not (n.get('n_effective') and n.get('n_samples') and n.get('mean')):
                c['no_nees'] += 1
                continue
            d = (r.get('dispersions') or {}).get(sc)
            if d is None:
                if not isinstance(r.get('seed'), int):
                    raise CoverageError(f'run {r.get("id", "?")} records neither its dispersions '
                                        'nor its seed')
                redraw = redraw or _redraw(doc)
                d = redraw(r['seed'], sc)
            f = _factor(d)
            c['sim'].append((int(n['n_samples']), float(n['n_effective']), f))
            rows.append((sc, float(n['mean']), f,
                         flatten_dispersions({k: v for k, v in d.items()
                                              if not (isinstance(v, dict)
                                                      and v.get('param') == ST_NOISE_PARAM)})))
    out = {'trials': trials, 'seed': seed, 'spacecraft': {}}
    for sc, c in sorted(per_sc.items()):
        sim = c['sim']
        mine = [(m, f) for s, m, f, _ in rows if s == sc]
        reg = None
        if mine and all(f is not None for _, f in mine):
            reg = _regression(np.log([f for _, f in mine]), np.log([m for m, _ in mine]))
        res = expected_within(sim, trials, seed=seed + 'abc'.index(sc), cal_seed=seed) if sim else {}
        out['spacecraft'][sc] = {
            'runs': c['runs'], 'runs_without_nees': c['no_nees'],
            'measured_within_fraction': c['within'] / c['runs'],
            'n_effective_range': [min(x[1] for x in sim), max(x[1] for x in sim)] if sim else None,
            'expected_consistent': res.get('within_fraction'),
            'expected_with_star_tracker_factor': res.get('with_factor')
            if sim and all(x[2] is not None for x in sim) else None,
            'expected_pooled_within': res.get('pooled_within_fraction'),
            'runs_outside_calibration': res.get('clamped', 0) // max(1, trials),
            'log_nees_on_log_star_tracker_factor': reg}
    allr = {'runs': len(rows), 'log_nees_on_log_star_tracker_factor': None, 'others': [],
            'others_tested': 0}
    if rows and all(f is not None for _, _, f, _ in rows):
        allr['log_nees_on_log_star_tracker_factor'] = _regression(
            np.log([f for _, _, f, _ in rows]), np.log([m for _, m, _, _ in rows]))
    ranked = rank_by_spearman([(m, d) for _, m, _, d in rows])
    allr['others'], allr['others_tested'] = ranked[:3], len(ranked)
    out['all'] = allr
    # the estimator's bias the simulation corrects for, at each run length of the campaign
    lengths = sorted({x[0] for c in per_sc.values() for x in c['sim']})
    out['calibration'] = {str(n): dict(zip(*calibration(n, seed))) for n in lengths}
    return out


def model_coverage(doc: dict, runs: int = 400, trials: int = 10, seed: int = 0) -> dict:
    """Per spacecraft of a campaign: the band of its runs' mean NEES from their filter's own
    error dynamics (:func:`gw_navigation.evaluation.nees_model.run_band`, the band the
    metrics now use), the share of the campaign's runs inside it, and the share of runs of a
    filter consistent by construction inside it (``runs`` simulated runs of the filter's own
    error dynamics, :func:`~gw_navigation.evaluation.nees_model.simulate_mean_nees`), alone
    and with each run's drawn star tracker noise factor f in the truth (its star tracker's
    measurement variance f^2 times the filter's; ``trials`` simulated runs per run).
    Deterministic in ``seed``. CoverageError if the campaign's scenario cannot be built
    here."""
    from gw_dynamics.framework.params import ConfigError
    from gw_dynamics.runner.spec import scenarios as scenario_names

    from gw_navigation.evaluation import monte_carlo as MC, nees_model as NM
    s = doc.get('settings') or {}
    scenario = s.get('scenario')
    files = [Path(f) for f in s.get('params_files') or []]
    if scenario not in scenario_names() or any(not f.is_file() for f in files):
        raise CoverageError(f'the model band needs the campaign\'s scenario and params files '
                            f'here (scenario {scenario!r}, files {[str(f) for f in files]})')
    files = MC.param_files(scenario, files)
    ok = [r for r in doc.get('runs', []) if r.get('status', 'ok') == 'ok' and r.get('spacecraft')]
    redraw = None
    out = {'runs_simulated': runs, 'trials': trials, 'seed': seed, 'spacecraft': {}}
    for sc in sorted({sc for r in ok for sc in r['spacecraft']}):
        with_nees = [r for r in ok if (r['spacecraft'].get(sc) or {}).get('nees_attitude')]
        # a run whose metrics found the model not its own (its recorded covariance departed
        # from the model's: an outage, a reset) is not re-scored; nor one whose filter
        # estimated its star tracker noise (its band is its own, from the noise it recorded:
        # the campaign's json scores it already, and a consistent filter of fixed noise is
        # not its hypothesis)
        mine = [r for r in with_nees
                if 'model_band_error' not in r['spacecraft'][sc]['nees_attitude'] and
                r['spacecraft'][sc]['nees_attitude'].get('band_star_tracker_noise') != 'recorded']
        own = [r for r in with_nees if r['spacecraft'][sc]['nees_attitude'].get(
            'band_star_tracker_noise') == 'recorded']
        if not mine:
            if own:
                out['spacecraft'][sc] = {'runs': 0, 'runs_own_band': len(own),
                                         'own_band_within': sum(
                                             bool(r['spacecraft'][sc]['nees_attitude'][
                                                 'within_band']) for r in own)}
            continue
        if any(not isinstance(r.get('sim_s'), (int, float)) or
               not isinstance(r.get('settle_s'), (int, float)) for r in mine):
            raise CoverageError(f'SC {sc}: runs without their sim_s and settle_s')
        sim_s, settle = float(mine[0]['sim_s']), float(mine[0]['settle_s'])
        if any(float(r['sim_s']) != sim_s or float(r['settle_s']) != settle for r in mine):
            raise CoverageError(f'SC {sc}: runs of different lengths or settling times')
        ov = dict(s.get('overrides') or {})
        ov.update({'sim.duration_s': sim_s, 'sim.seed': NM.BAND_SEED, 'run.dir': '',
                   'run.record': False})
        try:
            f, dt = NM.onboard_filter(files, ov, sc)
            n_steps = int(round(sim_s / dt))
            b = NM.run_band(files, ov, sc, n_steps, settle, dt)
        except (ConfigError, ValueError) as exc:
            raise CoverageError(f'SC {sc}: {exc}') from None
        lo, hi = b['band_95']
        means = np.array([float(r['spacecraft'][sc]['nees_attitude']['mean']) for r in mine])
        mats = NM.filter_matrices(f)
        start = int(math.ceil(settle / dt - 1e-9))
        rng = np.random.default_rng([seed, 3, 'abc'.index(sc)])
        cons = NM.simulate_mean_nees(*mats, n_steps, start, runs, rng)
        factors = []
        for r in mine:
            d = (r.get('dispersions') or {}).get(sc)
            if d is None:
                redraw = redraw or _redraw(doc)
                d = redraw(r['seed'], sc)
            factors.append(_factor(d))
        with_f = None
        if all(x is not None for x in factors):
            st = np.zeros(len(mats[3]), dtype=bool)
            st[NM.measurement_rows('star_tracker')] = True
            scale = np.where(st[None, :], np.repeat(np.array(factors) ** 2, trials)[:, None], 1.0)
            y = NM.simulate_mean_nees(*mats, n_steps, start, len(scale), rng,
                                      r_true=mats[3][None, :] * scale)
            with_f = float(np.mean((y >= lo) & (y <= hi)))
        out['spacecraft'][sc] = {
            'runs': len(mine), 'runs_not_modelled': len(with_nees) - len(mine) - len(own),
            'runs_own_band': len(own),
            'band_95': [lo, hi], 'n_effective': b['n_effective'],
            'skewness': b['skewness'],
            'measured_within': int(np.sum((means >= lo) & (means <= hi))),
            'measured_below': int(np.sum(means < lo)), 'measured_above': int(np.sum(means > hi)),
            'consistent_within_fraction': float(np.mean((cons >= lo) & (cons <= hi))),
            'consistent_below_fraction': float(np.mean(cons < lo)),
            'consistent_with_star_tracker_factor': with_f}
    return out


def _pct(x) -> str:
    return '—' if x is None else f'{100 * x:.0f} %'


def _reg_text(r) -> str:
    return '—' if not r else f'{r["slope"]:.2f} ± {r["slope_se"]:.2f} (R² {r["r2"]:.2f})'


def model_markdown(res: dict) -> list[str]:
    lines = ['', f'The band from the filter\'s own error dynamics (gw_navigation.evaluation.'
             f'nees_model: the three cumulants of a consistent filter\'s mean NEES, a shifted '
             f'chi-square of them), the runs inside it, and a filter consistent by construction '
             f'({res["runs_simulated"]} simulated runs; with each run\'s star tracker factor, '
             f'{res["trials"]} per run; seed {res["seed"]}):', '',
             '| SC | runs | 95 % band | N_eff | measured inside (below / above) | consistent '
             '(below) | consistent, with each run\'s star tracker noise factor |',
             '|---|---|---|---|---|---|---|']
    for sc, m in res['spacecraft'].items():
        if not m['runs']:
            continue
        lo, hi = m['band_95']
        lines.append(
            f'| {sc.upper()} | {m["runs"]} | {lo:.2f}-{hi:.2f} | {m["n_effective"]:.2f} | '
            f'{m["measured_within"]} ({_pct(m["measured_within"] / m["runs"])}; '
            f'{m["measured_below"]} / {m["measured_above"]}) | '
            f'{100 * m["consistent_within_fraction"]:.1f} % '
            f'({100 * m["consistent_below_fraction"]:.1f} %) | '
            + ('—' if m['consistent_with_star_tracker_factor'] is None else
               f'{100 * m["consistent_with_star_tracker_factor"]:.1f} %') + ' |')
    tot = sum(m['measured_within'] for m in res['spacecraft'].values())
    n = sum(m['runs'] for m in res['spacecraft'].values())
    if n:
        lines += ['', f'All spacecraft: {tot} of {n} runs inside ({100 * tot / n:.1f} %).']
    own = sum(m.get('runs_own_band', 0) for m in res['spacecraft'].values())
    if own:
        lines += ['', f'{own} runs not re-scored: their filter estimated its star tracker noise '
                  'on board, so each run\'s band is its own (from the noise it recorded; '
                  '`band_star_tracker_noise: recorded`), as the campaign\'s json scores it.']
    left = sum(m.get('runs_not_modelled', 0) for m in res['spacecraft'].values())
    if left:
        lines += ['', f'{left} runs left out: their metrics found the model not theirs '
                  '(`model_band_error`: a sensor outage, a reset).']
    return lines


def to_markdown(res: dict, source: str = '') -> str:
    lines = [f'Per-run attitude NEES bands{f" of `{source}`" if source else ""}: the share of '
             'runs inside, measured and as a filter consistent by construction would have it '
             f'with the same estimated effective sample counts ({res["trials"]} synthetic runs '
             f'per run, seed {res["seed"]}; gw_navigation.evaluation.nees_coverage)', '',
             '| SC | runs | N_eff (estimated) | measured | consistent | consistent, with each run\'s '
             'star tracker noise factor | consistent campaigns passing the pooled test '
             '| log NEES on log star tracker factor: slope |',
             '|---|---|---|---|---|---|---|---|']
    for sc, s in res['spacecraft'].items():
        ne = s['n_effective_range']
        lines.append(
            f'| {sc.upper()} | {s["runs"]} | {"—" if ne is None else f"{ne[0]:g}-{ne[1]:g}"} '
            f'| {_pct(s["measured_within_fraction"])} | {_pct(s["expected_consistent"])} '
            f'| {_pct(s["expected_with_star_tracker_factor"])} '
            f'| {_pct(s.get("expected_pooled_within"))} '
            f'| {_reg_text(s["log_nees_on_log_star_tracker_factor"])} |')
    a = res.get('all') or {}
    if a.get('runs'):
        lines += ['', f'Over all {a["runs"]} runs: log NEES on log star tracker factor, slope '
                  f'{_reg_text(a.get("log_nees_on_log_star_tracker_factor"))}; the other '
                  f'dispersed values most correlated with the NEES mean (Spearman rho, of '
                  f'{a.get("others_tested", 0)} tested): '
                  + (', '.join(f'{o["parameter"]} {o["spearman_rho"]:+.2f}'
                               for o in a.get('others', [])) or 'none')]
    for n, cal in (res.get('calibration') or {}).items():
        shown = [(g, m) for g, m in cal.items() if float(g) in (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)]
        if shown:
            lines += ['', f'The estimator on consistent runs of {n} samples (medians of '
                      f'{CAL_SERIES} each, isotonic fit): true N_eff ' + ', '.join(
                          f'{float(g):g} -> {m:.1f}' for g, m in shown)]
    clamped = sum(s.get('runs_outside_calibration', 0) for s in res['spacecraft'].values())
    if clamped:
        lines += ['', f'{clamped} runs have an estimated N_eff outside what the calibration '
                  'spans (no true N_eff gives such estimates as its median): simulated at its '
                  'end.']
    if res.get('model'):
        lines += model_markdown(res['model'])
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog='python -m gw_navigation.evaluation.nees_coverage',
        description='The share of a campaign\'s runs inside their per-run NEES band, beside '
        'the share a filter consistent by construction would have with the same estimated '
        'effective sample counts (and with each run\'s star tracker noise factor, which the '
        'filter does not know).')
    ap.add_argument('campaign', type=Path, help='campaign.json (or the Monte Carlo\'s json in docs/results)')
    ap.add_argument('--trials', type=int, default=10, metavar='N',
                    help='synthetic runs per run of the campaign (default 10)')
    ap.add_argument('--seed', type=int, default=0, metavar='N', help='simulation seed (default 0)')
    ap.add_argument('--model-runs', type=int, default=400, metavar='N',
                    help='simulated runs of the filter\'s own error dynamics for the model '
                    'band (default 400; 0: no model band, e.g. away from the campaign\'s '
                    'scenario files)')
    ap.add_argument('--json', action='store_true', help='print JSON instead of a table')
    a = ap.parse_args(argv)
    if a.trials < 1:
        ap.error('--trials must be at least 1')
    if a.seed < 0:
        ap.error('--seed must be >= 0')
    try:
        doc = json.loads(a.campaign.read_text())
    except (OSError, ValueError) as exc:
        print(f'nees_coverage: cannot read {a.campaign}: {exc}', file=sys.stderr)
        return 2
    if not isinstance(doc, dict) or not isinstance(doc.get('runs'), list):
        print(f'nees_coverage: {a.campaign} is not a campaign document (no "runs" list)',
              file=sys.stderr)
        return 2
    if a.model_runs < 0:
        ap.error('--model-runs must be >= 0')
    try:
        res = analyse(doc, a.trials, a.seed)
    except CoverageError as exc:
        print(f'nees_coverage: {a.campaign}: {exc}', file=sys.stderr)
        return 2
    if a.model_runs:
        try:
            res['model'] = model_coverage(doc, a.model_runs, a.trials, a.seed)
        except CoverageError as exc:
            print(f'nees_coverage: {a.campaign}: no model band ({exc}); the estimated bands '
                  'only', file=sys.stderr)
    if not any(s['n_effective_range'] for s in res['spacecraft'].values()):
        print(f'nees_coverage: no run of {a.campaign} has an attitude NEES', file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(res, indent=1))
    else:
        print(to_markdown(res, str(a.campaign)), end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
