"""``scripts/monte_carlo.sh``: the paper's estimator metrics over many run seeds.

Each seed is the scenario's closed loop run by the numeric kernel
(:class:`gw_dynamics.runner.kernel.Kernel`: the same modules, parameters and random streams as the
ROS 2 nodes, bit for bit, without middleware). Per seed and spacecraft the metrics are those
``scripts/run.sh`` computes from its bag (:func:`gw_navigation.evaluation.analysis.spacecraft_metrics`:
ē_m, ē_e, ERR of eq 44, attitude NEES, control error), fed with the same arrays
:func:`gw_navigation.evaluation.analysis.spacecraft_series` reads from a bag, here collected from the
kernel's records (:class:`SeriesRecorder`). The statistics start after the same settling
times as a run's (``scenario.metrics.settle_s`` / ``control_settle_s``, capped at half the run).

The baselines (every other estimator, gw_navigation.evaluation.analysis.BASELINES) run beside the
loop on the very inputs the running estimator gets (:class:`ShadowEstimators`: each step's
sensor frame, the command of the step before, the ground-ephemeris position and the desired
attitude), open loop, as ``scripts/run.sh`` replays them from the bag: their ERR and ē_e
are in each seed's ``baselines``, and the aggregates count the seeds in which the running
estimator is ahead of each on every axis. Companion loops are not computed (a Monte Carlo
of another loop is one of another ``navigation.estimator``: ``-p navigation.estimator:=NAME``).

The per-seed task, its statistics and checks are what ``scripts/campaign.sh`` runs and
aggregates (gw_navigation.evaluation.campaign: each seed one task on Dask distributed);
``scripts/monte_carlo.sh`` is that campaign with the Monte Carlo's defaults (:func:`main`).
"""
from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from gw_dynamics.framework.module import quat

from gw_navigation.evaluation.analysis import (AXES, BASELINES, ESTIMATOR_NAMES, Series,
                                               baseline_metrics, model_band,
                                               spacecraft_metrics)
from gw_navigation.navigation_module import command_of, samples_of

DEFAULT_SEEDS = 20
DEFAULT_DURATION_S = 1000.0
PERCENTILES = (5, 50, 95)
# aggregated quantity -> how it is read from spacecraft_metrics' dictionary (3 axes each)
QUANTITIES = {
    'err': lambda m: m.get('err'),
    'e_e_rad': lambda m: m.get('e_e_rad'),
    'e_m_rad': lambda m: m.get('e_m_rad'),
    'control_rms_rad': lambda m: (m.get('control_error') or {}).get('rms_rad'),
    'err_st_kf': lambda m: ((m.get('baselines') or {}).get('st_kf') or {}).get('err'),
    'err_small_angle': lambda m: ((m.get('baselines') or {}).get('small_angle') or {}).get('err'),
}


# ------------------------------------------------------------------------------ kernel -> Series
class SeriesRecorder:
    """``record`` callback of :meth:`Kernel.run_loop` keeping, per spacecraft, the fields
    :func:`analysis.spacecraft_series` takes from the bag's truth, sensor-frame and
    navigation-solution records (the kernel hands the very records the nodes publish)."""

    def __init__(self, spacecraft):
        self.data = {sc: {'truth': [], 'frame': [], 'nav': []} for sc in spacecraft}

    def __call__(self, topic: str, t_ns: int, arr, typ: str) -> None:
        parts = topic.split('/')
        if len(parts) != 4 or not parts[1].startswith('sc_'):
            return
        d = self.data.get(parts[1][3:])
        if d is None:
            return
        leaf = f'{parts[2]}/{parts[3]}'
        r = arr[0]
        if leaf == 'plant/truth':
            d['truth'].append((int(r['step']), quat(r['q_bi']), float(r['alpha_mosa2_rad'])))
        elif leaf == 'sensors/frame':
            st = r['star_tracker']
            d['frame'].append((quat(st['q_bi_meas']), bool(st['valid'])))
        elif leaf == 'navigation/solution':
            d['nav'].append((quat(r['q_bi_est']), bool(r['valid']), quat(r['q_bi_ref']),
                             np.asarray(r['p_att_rad2'], dtype=float).reshape(3, 3).copy(),
                             float(r['alpha_mosa2_ref_rad']), int(r['estimator']),
                             float(r['star_tracker_sigma_rad'])))

    def series(self, sc: str, step_s: float) -> Series | None:
        d = self.data[sc]
        n = min(len(d['truth']), len(d['frame']), len(d['nav']))
        if n == 0:
            return None
        tr, fr, nv = d['truth'][:n], d['frame'][:n], d['nav'][:n]
        return Series(
            t_s=np.array([x[0] for x in tr]) * step_s,
            q_true=np.array([x[1] for x in tr]),
            q_meas=np.array([x[0] for x in fr]),
            st_valid=np.array([x[1] for x in fr]),
            q_est=np.array([x[0] for x in nv]),
            est_valid=np.array([x[1] for x in nv]),
            q_ref=np.array([x[2] for x in nv]),
            p_att=np.array([x[3] for x in nv]),
            alpha_true=np.array([x[2] for x in tr]),
            alpha_ref=np.array([x[4] for x in nv]),
            estimator=nv[-1][5],
            st_sigma=np.array([x[6] for x in nv]),
        )


class ShadowEstimators:
    """``record`` callback of :meth:`Kernel.run_loop` running other estimators beside the
    loop, open loop, on what the running one is fed: per spacecraft the sensor frame of step
    k, the actuator command of step k-1, the ground-ephemeris position of t_k and the desired
    attitude of step k (navigation's own). The estimators are deterministic cores, so this is
    what :func:`gw_navigation.evaluation.analysis.replay_estimators` computes from a recorded bag."""

    def __init__(self, kernel, names):
        from gw_navigation.estimators import make_estimator
        from gw_dynamics.framework.constants import SPACECRAFT
        self.dt = kernel.run.clock.dt_s
        self.names = list(names)
        self.est, self.frame, self.cmd, self.q, self.ok, self.isc = {}, {}, {}, {}, {}, {}
        self.eph = {}
        for isc, mods in kernel.mods.items():
            sc = SPACECRAFT[isc]
            p = mods['navigation'].params
            self.est[sc] = {n: make_estimator(p, self.dt, n) for n in self.names}
            self.q[sc] = {n: [] for n in self.names}
            self.ok[sc] = {n: [] for n in self.names}
            self.cmd[sc] = None
            self.isc[sc] = isc
            self.eph[sc] = mods['navigation'].eph        # its navigation's ground ephemeris
        self._log: list[str] = []

    def __call__(self, topic: str, t_ns: int, arr, typ: str) -> None:
        parts = topic.split('/')
        if len(parts) != 4 or not parts[1].startswith('sc_'):
            return
        sc = parts[1][3:]
        if sc not in self.est:
            return
        leaf = f'{parts[2]}/{parts[3]}'
        if leaf == 'sensors/frame':
            self.frame[sc] = samples_of(arr[0])
        elif leaf == 'dfacs/cmd':
            self.cmd[sc] = command_of(arr[0])
        elif leaf == 'navigation/solution':
            r = arr[0]
            k = int(r['step'])
            r_i = self.eph[sc].pos(self.isc[sc], k * self.dt)
            q_ref = quat(r['q_bi_ref'])
            for n, est in self.est[sc].items():
                e = est.step(k, self.frame[sc], self.cmd[sc], r_i, self._log, q_ref)
                self._log.clear()
                self.q[sc][n].append(e.q if e is not None else (1.0, 0.0, 0.0, 0.0))
                self.ok[sc][n].append(e is not None)

    def replays(self, sc: str) -> dict:
        """name -> ((n, 4) q_est, valid mask), as analysis.replay_estimators returns."""
        return {n: (np.array(self.q[sc][n], dtype=float), np.array(self.ok[sc][n], dtype=bool))
                for n in self.names}


def _both(*callbacks):
    def rec(topic, t_ns, arr, typ):
        for c in callbacks:
            c(topic, t_ns, arr, typ)
    return rec


# ------------------------------------------------------------------------------ one seed
def param_files(scenario: str, extra=()) -> list[Path]:
    from gw_dynamics.runner.spec import config_files, scenario_file
    return config_files() + [scenario_file(scenario)] + [Path(p).resolve() for p in extra]


def settle_times(files, sim_s: float, overrides: dict | None = None) -> tuple[float, float]:
    """(estimator, control) settling times of a run of ``sim_s`` seconds: the rule of a
    run's own metrics (:func:`analysis.settle_times`) on these parameter files."""
    from gw_dynamics.framework.params import load_node_params

    from gw_navigation.evaluation.analysis import settle_times as rule
    return rule(load_node_params(files, '/launcher', dict(overrides or {})), sim_s)


def check_config(files, overrides: dict | None, duration_s: float, spacecraft, seed: int = 1,
                 where_overrides: str = '-p') -> None:
    """What ``scripts/run.sh`` checks before anything starts, for a kernel run of these
    files: every name declared (runner.spec.check_parameters) and every value, as the
    modules check it when they are built (for ``seed``'s dispersions; not prepared, ~0.1 s).
    ConfigError otherwise."""
    from gw_dynamics.runner.kernel import Kernel
    from gw_dynamics.runner.spec import check_parameters
    check_parameters(files, dict(overrides or {}), where_overrides)
    Kernel(files, kernel_overrides(seed, duration_s, overrides),
           list(spacecraft) if spacecraft else None, prepare=False)


def kernel_overrides(seed: int, duration_s: float, overrides: dict | None = None) -> dict:
    o = dict(overrides or {})
    o.update({'sim.duration_s': float(duration_s), 'sim.seed': int(seed),
              'run.dir': '', 'run.record': False})
    return o


def run_seed(seed: int, duration_s: float, scenario: str = 'paper',
             spacecraft: list[str] | None = None, overrides: dict | None = None,
             params_files=(), baselines: bool = True) -> dict:
    """The closed loop of one seed (numeric kernel) and its metrics per spacecraft, with the
    baselines beside it (``baselines``)."""
    from gw_dynamics.runner.kernel import Kernel
    from gw_dynamics.runner.spec import scenario_settings
    t0, c0 = time.perf_counter(), time.process_time()
    files = param_files(scenario, params_files)
    sc = list(spacecraft) if spacecraft else scenario_settings(files, overrides)['spacecraft']
    ov = kernel_overrides(seed, duration_s, overrides)
    k = Kernel(files, ov, sc)
    rec = SeriesRecorder(sc)
    running = ESTIMATOR_NAMES.get(k.mods[min(k.mods)]['navigation'].est.code)
    shadow = ShadowEstimators(k, [b for b in BASELINES if b != running]) if baselines else None
    res = k.run_loop(None, rec if shadow is None else _both(rec, shadow))
    step_s = k.run.clock.dt_s
    sim_s = res.n_steps * step_s
    settle, c_settle = settle_times(files, sim_s, ov)
    out = {'seed': int(seed), 'sim_s': sim_s, 'n_steps': res.n_steps, 'settle_s': settle,
           'control_settle_s': c_settle, 'loop_wall_s': round(res.wall_s, 3),
           'counters': res.counters, 'dispersions': k.dispersions(), 'spacecraft': {}}
    for s in sc:
        series = rec.series(s, step_s)
        if series is None:
            continue
        m = spacecraft_metrics(series, settle, c_settle,
                               model_band(files, ov, s, series, settle, step_s))
        m['estimator_name'] = ESTIMATOR_NAMES.get(series.estimator, str(series.estimator))
        if shadow is not None:
            m['baselines'] = baseline_metrics(series, shadow.replays(s), settle)
        out['spacecraft'][s] = m
    out['wall_s'] = round(time.perf_counter() - t0, 3)
    out['cpu_s'] = round(time.process_time() - c0, 3)
    return jsonable(out)


# ------------------------------------------------------------------------------ statistics
def jsonable(x):
    """Plain JSON values (numpy scalars to Python, NaN/inf to None)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    return x


def describe(values) -> dict:
    """Statistics of one quantity over the seeds (non-finite and missing values left out and
    counted): n, mean, sample std (ddof 1; None below 2 values), min, max, p5/p50/p95
    (numpy's linear interpolation)."""
    v = np.array([np.nan if x is None else float(x) for x in values], dtype=float)
    ok = v[np.isfinite(v)]
    out = {'n': int(ok.size), 'n_missing': int(v.size - ok.size)}
    if ok.size == 0:
        out.update({'mean': None, 'std': None, 'min': None, 'max': None})
        out.update({f'p{p}': None for p in PERCENTILES})
        return out
    out.update({'mean': float(ok.mean()),
                'std': float(ok.std(ddof=1)) if ok.size > 1 else None,
                'min': float(ok.min()), 'max': float(ok.max())})
    out.update({f'p{p}': float(np.percentile(ok, p)) for p in PERCENTILES})
    return out


def checks(per_seed: list[dict]) -> dict:
    """Per spacecraft, over the seeds: the fraction whose attitude NEES lies inside its 95 %
    band, and per baseline the fraction in which the running estimator's ERR is above the
    baseline's on every axis (``ahead``), with the seed counts."""
    out: dict = {}
    for r in per_seed:
        for sc, m in r.get('spacecraft', {}).items():
            c = out.setdefault(sc, {'n': 0, 'nees_within_band': 0, 'ahead': {}})
            c['n'] += 1
            c['nees_within_band'] += bool((m.get('nees_attitude') or {}).get('within_band'))
            for b, bm in (m.get('baselines') or {}).items():
                if b == 'star_tracker':
                    continue
                ok = all(x is not None and y is not None and x > y
                         for x, y in zip(m.get('err') or [], bm.get('err') or []))
                c['ahead'][b] = c['ahead'].get(b, 0) + ok
    for c in out.values():
        n = max(1, c['n'])
        c['nees_within_band_fraction'] = c['nees_within_band'] / n
        c['ahead_fraction'] = {b: v / n for b, v in c['ahead'].items()}
    for sc, c in out.items():
        c['nees_ensemble'] = nees_ensemble(
            [(r.get('spacecraft', {}).get(sc) or {}).get('nees_attitude') or {} for r in per_seed])
    return dict(sorted(out.items()))


def nees_ensemble(stats: list[dict]) -> dict:
    """The runs' time-averaged attitude NEES taken together (analysis.nees_stats of each):
    the mean and median of their means; the pooled mean (weighted by each run's effective
    sample count: its filter's own, nees_model, or the estimate from its series) with its
    95 % chi-square band over all the runs' effective samples (Bar-Shalom's Monte Carlo NEES
    test: a consistent filter's pooled mean is inside it 95 % of the time where the counts
    are right; with counts estimated from series of a few to a few tens of effective
    samples, less: gw_navigation.evaluation.nees_coverage); and
    the spread of the runs' means, std of their logarithm, beside the spread the per-run
    bands assume (sqrt(2 / (3 n_eff)), averaged). A measured spread well above the assumed
    one means the per-run bands are too narrow for these runs (an effective sample count
    estimated too high, or runs that differ in truth), so fewer runs fall inside their band
    than their 95 % says."""
    got = [(float(x['mean']), float(x['n_effective'])) for x in stats
           if x and x.get('mean') is not None and x.get('n_effective')]
    if not got:
        return {}
    means = np.array([m for m, _ in got])
    neff = np.array([n for _, n in got])
    total = float(neff.sum())
    pooled = float((means * neff).sum() / total)
    from scipy import stats as st        # here, not at import: --help stays instant
    dof = 3
    out = {'runs': len(got), 'mean_of_means': float(means.mean()),
           'median_of_means': float(np.median(means)), 'pooled_mean': pooled,
           'pooled_n_effective': round(total, 1),
           'pooled_band_95': [float(st.chi2.ppf(0.025, dof * total) / total),
                              float(st.chi2.ppf(0.975, dof * total) / total)]}
    out['pooled_within_band'] = bool(out['pooled_band_95'][0] <= pooled <= out['pooled_band_95'][1])
    if len(got) > 1 and (means > 0).all():
        out['log_spread'] = float(np.log(means).std(ddof=1))
        out['log_spread_assumed'] = float(np.mean(np.sqrt(2.0 / (dof * neff))))
    return out


def aggregate(per_seed: list[dict]) -> dict:
    """spacecraft -> quantity -> axis -> :func:`describe` of the per-seed values."""
    scs = []
    for r in per_seed:
        for sc in r.get('spacecraft', {}):
            if sc not in scs:
                scs.append(sc)
    out = {}
    for sc in sorted(scs):
        out[sc] = {}
        for q, get in QUANTITIES.items():
            cols = {a: [] for a in AXES}
            for r in per_seed:
                m = r.get('spacecraft', {}).get(sc)
                vals = get(m) if m is not None else None
                for i, a in enumerate(AXES):
                    cols[a].append(vals[i] if vals is not None and i < len(vals) else None)
            out[sc][q] = {a: describe(cols[a]) for a in AXES}
    return out


# ------------------------------------------------------------------------------ driver
def warm_ephemeris(files, duration_s: float, overrides: dict | None = None) -> None:
    """Compute (or load) the run's ephemeris once before the workers start, so they load it
    from the cache instead of each computing it (the truth's only where it does not depend
    on the seed: a scenario that draws the orbit-determination error has one per run)."""
    from gw_dynamics.framework.module import RunInfo
    from gw_dynamics.models.orbits.core import ephemeris_for
    from gw_dynamics.framework.params import load_node_params
    ov = kernel_overrides(0, duration_s, overrides)
    from gw_dynamics.framework.dispersions import ORBIT_PARAMS, selected
    p = load_node_params(files, '/link_delay', ov)
    if not any(e.param in ORBIT_PARAMS for e in selected(p)):
        ephemeris_for(p, RunInfo(p).clock)                              # the truth's
    p = load_node_params(files, '/sc_a/navigation', ov)
    ephemeris_for(p, RunInfo(p).clock, 'onboard.orbit')                 # the ground's


def _die_with_parent() -> None:
    """Worker initializer: Linux sends the worker SIGTERM when the parent dies (an
    interrupted or killed Monte Carlo leaves no orphan seeds running)."""
    from gw_dynamics.framework.process import set_parent_death_signal
    set_parent_death_signal()


def code_version() -> str:
    """A hash of the numeric code (the Python sources of gw_dynamics, gw_navigation, gw_dfacs
    and the message definitions): a kept seed result is reused only by the same code."""
    import hashlib
    import gw_dfacs
    import gw_dynamics
    import gw_navigation
    h = hashlib.sha256()
    for pkg in (gw_dynamics, gw_navigation, gw_dfacs):
        root = Path(pkg.__file__).resolve().parent
        for f in sorted(root.rglob('*.py')):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    from gw_dynamics.runner.spec import share_dir
    for f in sorted((share_dir('gw_msgs') / 'msg').glob('*.msg')):
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


# ------------------------------------------------------------------------------ output
def _e(x, p: int = 3) -> str:
    return '—' if x is None else f'{x:.{p}e}'


def _pct(x) -> str:
    return '—' if x is None else f'{100 * x:.2f} %'


FMT = {'err': _pct, 'e_e_rad': _e, 'e_m_rad': _e, 'control_rms_rad': _e, 'err_st_kf': _pct,
       'err_small_angle': _pct}
LABEL = {'err': 'ERR', 'e_e_rad': 'ē_e [rad]', 'e_m_rad': 'ē_m [rad]',
         'control_rms_rad': 'control rms [rad]', 'err_st_kf': 'ERR st_kf',
         'err_small_angle': 'ERR small-angle [12]'}


def _seed_text(seeds) -> str:
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f'{seeds[0]}–{seeds[-1]}'
    return ', '.join(str(s) for s in seeds)


# ------------------------------------------------------------------------------ CLI
def campaign_argv(argv: list[str]) -> list[str]:
    """``scripts/monte_carlo.sh``'s options as ``scripts/campaign.sh``'s: the Monte Carlo is a
    campaign with its own defaults (the ``paper`` scenario, 20 seeds x 1000 s, 2 workers,
    output runs/monte_carlo_SCENARIO_TIME); ``--seeds N`` is ``--runs N``, ``--jobs J`` is
    ``--workers J``; every other option is the campaign's."""
    out, i = [], 0
    given = set()
    while i < len(argv):
        a = argv[i]
        name, eq, val = a.partition('=')
        if name in ('--seeds', '--jobs'):
            if not eq:
                i += 1
                val = argv[i] if i < len(argv) else ''
            out += ['--runs' if name == '--seeds' else '--workers', val]
            given.add(name)
        else:
            out.append(a)
            given.add(name)
        i += 1
    if '--scenario' not in given:
        out += ['--scenario', 'paper']
    if '--duration' not in given:
        out += ['--duration', f'{DEFAULT_DURATION_S:g}']
    if not given & {'--seeds', '--runs', '--seed-list'}:
        out += ['--runs', str(DEFAULT_SEEDS)]
    if not given & {'--jobs', '--workers', '--scheduler'}:
        out += ['--workers', '2']
    if '--out' not in given:
        scen = 'paper'
        for j, a in enumerate(out):
            if a == '--scenario' and j + 1 < len(out):
                scen = out[j + 1]
            elif a.startswith('--scenario='):
                scen = a.split('=', 1)[1]
        out += ['--out', str(Path(os.environ.get('GW_REPO', '.')) / 'runs' /
                             f'monte_carlo_{Path(scen).stem}_{time.strftime("%Y%m%d-%H%M%S")}')]
    return out


def main(argv: list[str] | None = None) -> int:
    """``scripts/monte_carlo.sh``: a campaign (gw_navigation.evaluation.campaign) with the
    Monte Carlo's defaults."""
    from gw_navigation.evaluation import campaign
    argv = list(sys.argv[1:] if argv is None else argv)
    intro = ("The Monte Carlo: scripts/campaign.sh with the Monte Carlo's defaults "
             '(--scenario paper, --runs 20, --duration 1000, --workers 2, --out '
             'runs/monte_carlo_SCENARIO_TIME); --seeds N is --runs N and --jobs J is --workers '
             'J. The rest is the campaign\'s:\n')
    return campaign.main(campaign_argv(argv), 'monte_carlo', intro, {
        'scenario': 'paper', 'runs': f'{DEFAULT_SEEDS}; --seeds N is the same',
        'duration': f'{DEFAULT_DURATION_S:g}',
        'workers': '2; --jobs J is the same', 'out': 'runs/monte_carlo_SCENARIO_TIME'})

if __name__ == '__main__':
    sys.exit(main())
