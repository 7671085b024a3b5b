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

Output: DIR/monte_carlo.json (per-seed results and per-spacecraft aggregates: mean, sample
std, min, max and the 5/50/95 % percentiles of ERR, ē_e, ē_m and the control rms per axis)
and DIR/monte_carlo.md.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from gw_dynamics.framework import cli
from gw_dynamics.framework.constants import spacecraft_list
from gw_dynamics.framework.module import quat
from gw_dynamics.framework.params import parse_override

from gw_navigation.evaluation.analysis import (AXES, BASELINES, ESTIMATOR_NAMES, Series,
                                               baseline_metrics, spacecraft_metrics)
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
                             float(r['alpha_mosa2_ref_rad']), int(r['estimator'])))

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
    sc = list(spacecraft) if spacecraft else scenario_settings(files)['spacecraft']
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
        m = spacecraft_metrics(series, settle, c_settle)
        m['estimator_name'] = ESTIMATOR_NAMES.get(series.estimator, str(series.estimator))
        if shadow is not None:
            m['baselines'] = baseline_metrics(series, shadow.replays(s), settle)
        out['spacecraft'][s] = m
    out['wall_s'] = round(time.perf_counter() - t0, 3)
    out['cpu_s'] = round(time.process_time() - c0, 3)
    return jsonable(out)


def _run_seed_kw(kw: dict) -> dict:
    return run_seed(**kw)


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
    return dict(sorted(out.items()))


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
    from the cache instead of each computing it."""
    from gw_dynamics.framework.module import RunInfo
    from gw_dynamics.models.orbits.core import ephemeris_for
    from gw_dynamics.framework.params import load_node_params
    ov = kernel_overrides(0, duration_s, overrides)
    p = load_node_params(files, '/link_delay', ov)
    ephemeris_for(p, RunInfo(p).clock)                                  # the truth's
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


def run_monte_carlo(seeds, duration_s: float = DEFAULT_DURATION_S, scenario: str = 'paper',
                    spacecraft: list[str] | None = None, jobs: int = 2,
                    overrides: dict | None = None, params_files=(), progress=None,
                    keep_dir: Path | None = None) -> dict:
    """Run every seed (``jobs`` worker processes) and aggregate. ``progress(i, n, result)``
    is called as seeds finish. Results are in the order of ``seeds`` (a repeated seed is run
    again and counted again). With ``keep_dir`` each seed's result is written to
    ``keep_dir/seed_N.json`` as it finishes, and a seed whose file is there already, of the
    same settings, is not run again (an interrupted Monte Carlo resumes)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from gw_dynamics.runner.spec import scenario_settings
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError('no seeds')
    files = param_files(scenario, params_files)
    sc = list(spacecraft) if spacecraft else scenario_settings(files)['spacecraft']
    kws = [{'seed': s, 'duration_s': float(duration_s), 'scenario': scenario, 'spacecraft': sc,
            'overrides': dict(overrides or {}), 'params_files': [str(p) for p in params_files]}
           for s in seeds]
    t0 = time.perf_counter()
    results: list[dict | None] = [None] * len(seeds)
    settings = {k: v for k, v in kws[0].items() if k != 'seed'}
    settings['files'] = [f.read_text() for f in files]        # what the results depend on
    settings['code'] = code_version()

    def kept(kw):
        return None if keep_dir is None else Path(keep_dir) / f'seed_{kw["seed"]}.json'

    def finished(i, r):
        results[i] = r
        f = kept(kws[i])
        if f is not None:
            f.parent.mkdir(parents=True, exist_ok=True)
            tmp = f.with_suffix('.tmp')
            tmp.write_text(json.dumps({'settings': settings, 'result': r}) + '\n')
            tmp.replace(f)
    todo = []
    for i, kw in enumerate(kws):
        f = kept(kw)
        if f is not None and f.exists():
            d = json.loads(f.read_text())
            if d.get('settings') == settings:
                results[i] = d['result']
                continue
        todo.append(i)
    jobs = max(1, min(int(jobs), len(todo) or 1))
    done = len(seeds) - len(todo)
    if jobs == 1:
        for i in todo:
            finished(i, run_seed(**kws[i]))
            done += 1
            if progress:
                progress(done, len(seeds), results[i])
    else:
        from gw_navigation.evaluation import monte_carlo as mod  # noqa: PLW0406 - workers import it by name
        warm_ephemeris(files, duration_s, overrides)
        with ProcessPoolExecutor(jobs, mp_context=mp.get_context('spawn'),
                                 initializer=mod._die_with_parent) as ex:
            futs = {ex.submit(mod._run_seed_kw, kws[i]): i for i in todo}
            for f in as_completed(futs):
                finished(futs[f], f.result())
                done += 1
                if progress:
                    progress(done, len(seeds), results[futs[f]])
    first = results[0]
    return jsonable({
        'scenario': scenario,
        'duration_s': float(duration_s),
        'spacecraft': sc,
        'seeds': seeds,
        'jobs': jobs,
        'overrides': dict(overrides or {}),
        'settle_s': first['settle_s'],
        'control_settle_s': first['control_settle_s'],
        'wall_s': round(time.perf_counter() - t0, 3),
        'per_seed': results,
        'aggregate': aggregate(results),
        'checks': checks(results),
    })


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


def to_markdown(res: dict) -> str:
    seeds = res['seeds']
    md = [f'# gw-pointing Monte Carlo: {res["scenario"]}, {len(seeds)} seeds', '',
          (f'- {res["duration_s"]:g} s simulated per seed (numeric kernel), spacecraft '
           f'{", ".join(s.upper() for s in res["spacecraft"])}; seeds {_seed_text(seeds)}'),
          (f'- estimator statistics after {res["settle_s"]:g} s, control statistics after '
           f'{res["control_settle_s"]:g} s (ē = mean |error| per body axis, '
           'ERR = (ē_m - ē_e) / ē_m, eq 44)'),
          f'- {res["wall_s"]:.1f} s wall with {res["jobs"]} worker(s)']
    if res.get('overrides'):
        md.append(f'- overrides: {res["overrides"]}')
    md += ['', '## Over the seeds', '',
           '| SC | quantity | axis | mean | std | min | p5 | p50 | p95 | max | n |',
           '|---|---|---|---|---|---|---|---|---|---|---|']
    for sc, qs in res['aggregate'].items():
        for q, axes in qs.items():
            f = FMT[q]
            for a, d in axes.items():
                if not d['n']:
                    continue
                md.append(f'| {sc.upper()} | {LABEL[q]} | {a} | ' + ' | '.join(
                    f(d[k]) for k in ('mean', 'std', 'min', 'p5', 'p50', 'p95', 'max'))
                    + f' | {d["n"]} |')
    if res.get('checks'):
        md += ['', '## Consistency and the baselines', '',
               '| SC | seeds | NEES inside its 95 % band | ahead of st_kf on every axis | '
               'ahead of small-angle [12] on every axis |', '|---|---|---|---|---|']
        for sc, c in res['checks'].items():
            a = c.get('ahead', {})
            md.append(f'| {sc.upper()} | {c["n"]} | {c["nees_within_band"]} '
                      f'({_pct(c["nees_within_band_fraction"])}) | '
                      + ' | '.join(f'{a[b]} ({_pct(c["ahead_fraction"][b])})' if b in a else '—'
                                   for b in ('st_kf', 'small_angle')) + ' |')
    md += ['', ('Paper (Table 2, one run of 4000 s): ē_m 4.99/5.02/5.01e-6 rad, '
                'ē_e 8.96/9.57/9.17e-7 rad, ERR 82.04/80.94/81.70 %.'), '',
           '## Per seed', '',
           '| seed | SC | estimator | ERR x / y / z | ē_e x / y / z [rad] | NEES (within 95 %) | wall [s] |',
           '|---|---|---|---|---|---|---|']
    for r in res['per_seed']:
        for sc, m in r['spacecraft'].items():
            n = m.get('nees_attitude') or {}
            nees = f'{n["mean"]:.2f} ({"yes" if n.get("within_band") else "no"})' if n else '—'
            md.append(f'| {r["seed"]} | {sc.upper()} | {m.get("estimator_name")} | '
                      + ' / '.join(_pct(v) for v in m['err']) + ' | '
                      + ' / '.join(_e(v, 2) for v in m['e_e_rad'])
                      + f' | {nees} | {r["wall_s"]:.1f} |')
    return '\n'.join(md) + '\n'


def _seed_text(seeds) -> str:
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f'{seeds[0]}–{seeds[-1]}'
    return ', '.join(str(s) for s in seeds)


def summary_text(res: dict) -> str:
    lines = [(f'monte_carlo: {res["scenario"]}, {len(res["seeds"])} seeds x '
              f'{res["duration_s"]:g} s, {res["wall_s"]:.1f} s wall')]
    for sc, qs in res['aggregate'].items():
        for q in ('err', 'e_e_rad'):
            f = FMT[q]
            cells = []
            for a, d in qs[q].items():
                cells.append(f'{a} {f(d["mean"])} ± {f(d["std"])} [{f(d["min"])}, {f(d["max"])}]')
            lines.append(f'  {sc.upper()} {LABEL[q]:<10} ' + '; '.join(cells))
    return '\n'.join(lines)


# ------------------------------------------------------------------------------ CLI
def _override(text: str):
    try:
        return parse_override(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse(argv: list[str]) -> argparse.Namespace:
    ap = cli.parser('monte_carlo', "The paper's estimator metrics (ē_m, ē_e, ERR of eq 44, "
                    'NEES, control error) over many run seeds, each seed the closed loop run by '
                    'the numeric kernel (no ROS), seeds in parallel.',
                    'Output (DIR): monte_carlo.json (per-seed results, per-spacecraft '
                    'aggregates) and monte_carlo.md.',
                    quiet_help='no per-seed progress lines')
    g = ap.add_mutually_exclusive_group()
    g.add_argument('--seeds', type=int, metavar='N',
                   help=f'seeds 1..N (default {DEFAULT_SEEDS})')
    g.add_argument('--seed-list', metavar='S1,S2,...', help='explicit seeds, e.g. 1,2,3')
    ap.add_argument('--duration', type=float, default=DEFAULT_DURATION_S, metavar='S',
                    help=f'simulated seconds per seed (default {DEFAULT_DURATION_S:g}; the paper: 4000)')
    ap.add_argument('--scenario', default='paper', help=cli.scenario_help('paper'))
    ap.add_argument('--spacecraft', default=None, help="subset, e.g. a (default: the scenario's)")
    ap.add_argument('--jobs', type=int, default=2, metavar='J', help='worker processes (default 2)')
    ap.add_argument('--out', type=Path, metavar='DIR',
                    help='output directory (default runs/monte_carlo_SCENARIO_TIME)')
    ap.add_argument('--params-file', action='append', default=[], type=Path, metavar='FILE',
                    help='extra params file(s), loaded after the scenario (may repeat)')
    ap.add_argument('-p', '--param', action='append', default=[], metavar='NAME:=VALUE',
                    type=_override, help='override one parameter (may repeat)')
    a = ap.parse_args(argv)
    if a.seed_list:
        try:
            seeds = [int(x) for x in a.seed_list.split(',') if x.strip()]
        except ValueError:
            ap.error(f'--seed-list: integers expected, got {a.seed_list!r}')
        if len(set(seeds)) != len(seeds):
            ap.error('--seed-list: a seed is repeated')
    else:
        n = DEFAULT_SEEDS if a.seeds is None else a.seeds
        if n < 1:
            ap.error('--seeds must be >= 1')
        seeds = list(range(1, n + 1))
    if any(s < 0 for s in seeds):
        ap.error('seeds must be >= 0')
    if a.duration <= 0:
        ap.error('--duration must be > 0')
    if a.jobs < 1:
        ap.error('--jobs must be >= 1')
    a.seed_values = seeds
    try:
        a.spacecraft = spacecraft_list(a.spacecraft) if a.spacecraft else None
    except ValueError as exc:
        ap.error(f'--spacecraft: {exc}')
    return a


def main(argv: list[str] | None = None) -> int:
    from gw_dynamics.framework.params import ConfigError
    a = parse(sys.argv[1:] if argv is None else argv)
    out = a.out or (Path(os.environ.get('GW_REPO', '.')) / 'runs' /
                    f'monte_carlo_{Path(a.scenario).stem}_{time.strftime("%Y%m%d-%H%M%S")}')
    out = out.resolve()
    for f in ('monte_carlo.json', 'monte_carlo.md'):
        if (out / f).exists():
            print(f'monte_carlo: {out / f} exists; choose another --out', file=sys.stderr)
            return 2

    def progress(i, n, r):
        if a.quiet:
            return
        cells = [f'{sc.upper()} ERR ' + '/'.join(_pct(v) for v in m['err'])
                 for sc, m in r['spacecraft'].items()]
        print(f'monte_carlo: [{i}/{n}] seed {r["seed"]}: {"; ".join(cells)} ({r["wall_s"]:.1f} s)',
              file=sys.stderr, flush=True)
    try:
        from gw_dynamics.runner.spec import check_parameters
        check_parameters(param_files(a.scenario, a.params_file), dict(a.param))
    except ConfigError as exc:
        print(f'monte_carlo: configuration error: {exc}', file=sys.stderr)
        return 2
    print(f'monte_carlo: {a.scenario}, {len(a.seed_values)} seeds x {a.duration:g} s, '
          f'{a.jobs} job(s), output {out}', file=sys.stderr, flush=True)
    res = run_monte_carlo(a.seed_values, a.duration, a.scenario, a.spacecraft, a.jobs,
                          dict(a.param), a.params_file, progress, keep_dir=out / 'seeds')
    out.mkdir(parents=True, exist_ok=True)
    (out / 'monte_carlo.json').write_text(json.dumps(res, indent=1) + '\n')
    (out / 'monte_carlo.md').write_text(to_markdown(res))
    print(summary_text(res))
    print(f'monte_carlo: {out / "monte_carlo.json"}, {out / "monte_carlo.md"}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
