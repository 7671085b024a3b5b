"""``scripts/campaign.sh``: dispersion campaigns, one run per task, on Dask distributed.

A campaign is N runs of one scenario with consecutive run seeds (``--seed0``, ``--runs``)
or the seeds of ``--seed-list``. Each run is one Dask task: by default the numeric kernel's
closed loop (:func:`gw_navigation.evaluation.monte_carlo.run_seed`: the same modules,
parameters and random streams as the ROS 2 nodes, bit for bit, and the baselines beside the
loop on the inputs the running estimator gets), or with ``--engine ros`` a real ROS run
(``scripts/run.sh --layout spacecraft`` on a free ROS domain of its own) whose metrics are
computed from its bag as ``scripts/run.sh`` computes them.

The tasks go to a ``distributed.LocalCluster`` of one single-threaded worker process per
usable core (``--workers K``), or with ``--scheduler tcp://HOST:8786`` to an existing cluster
(``scripts/dask.sh scheduler`` / ``scripts/dask.sh worker tcp://HOST:8786`` on the hosts, or
dask-jobqueue on a batch system). A worker must run the same code and configuration as the
client: it checks (:func:`inputs_digest`) before it runs, and a task on a worker of other code
fails with that said.

A run is identified by what its results depend on (:func:`run_id`): scenario, seed, duration,
spacecraft, engine, the parameter files' contents, the overrides and the code version. Its
result is written to ``DIR/runs/<id>.json`` as its task finishes, so a rerun of the same
command (after Ctrl-C, a crashed worker, a lost machine) runs only what is missing, and a
larger ``--runs`` in the same DIR adds runs to those kept. Dask reschedules the task of a
worker that died (``distributed.scheduler.allowed-failures`` times, 3 by default) and a
task's result is taken once; a task that raises is recorded as failed, with its error, and
the campaign goes on (a rerun tries the failed runs again).

``DIR/campaign.json``: the campaign's settings, per run (seed, status, error, the drawn
dispersions, per spacecraft ERR / ē_e / ē_m per axis, NEES, control error, the baselines)
and the aggregates over the runs that succeeded (n, mean, std, min, p5, p50, p95, max per
spacecraft, quantity and axis), the failed runs, the consistency checks, the worst runs and
the dispersed parameters ranked by their rank correlation with the worst axis's ERR. Only
the ``execution`` blocks (per run: wall and CPU seconds, worker, host; for the campaign: the
cluster, this invocation's wall time) depend on where and when the runs ran;
``results_sha256`` is the digest of everything else, the same for the same command whatever
the number of workers, their order or the interruptions. ``DIR/report.md`` with
``err_hist.png`` (ERR per axis over the runs) and ``err_vs_dispersion.png`` (the worst
axis's ERR against each dispersed parameter, the strongest rank correlation first), and the worst runs each with the
``scripts/run.sh`` command that reproduces it as a full ROS run: the kernel's records and
that run's bag are the same bytes.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shlex
import socket
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from gw_dynamics.framework import cli
from gw_dynamics.framework.constants import spacecraft_list
from gw_dynamics.framework.outdir import atomic_write_text
from gw_dynamics.framework.params import ConfigError, parse_override

from gw_navigation.evaluation.analysis import AXES
from gw_navigation.evaluation import monte_carlo as MC

ENGINES = ('kernel', 'ros')
N_WORST = 5
FORMAT = 1                      # campaign.json / runs/<id>.json layout version


class CampaignError(RuntimeError):
    """A campaign that cannot start or go on (said in one line, exit 1 or 2)."""


# ------------------------------------------------------------------------------ run specs
def _file_entries(scenario: str, params_files) -> tuple[str, list[list[str]]]:
    """The scenario as a worker finds it (a shipped scenario's name) and the extra parameter
    files to ship with each task: [name, text] pairs (a scenario given as a file is shipped
    too, first)."""
    from gw_dynamics.runner.spec import scenario_file
    extra = []
    if Path(scenario).suffix in ('.yaml', '.yml'):
        p = scenario_file(scenario)
        extra.append([p.name, p.read_text()])
        scenario = ''
    for f in params_files:
        p = Path(f)
        extra.append([p.name, p.read_text()])
    return scenario, extra


def inputs_digest(scenario: str, extra_files: list[list[str]]) -> str:
    """What a run's numbers depend on besides its own settings: the code version
    (:func:`monte_carlo.code_version`) and the contents of every parameter file it loads
    (the packages' config files, the scenario, the shipped extra files)."""
    from gw_dynamics.runner.spec import config_files, scenario_file
    h = hashlib.sha256(MC.code_version().encode())
    files = config_files() + ([scenario_file(scenario)] if scenario else [])
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    for name, text in extra_files:
        h.update(name.encode())
        h.update(text.encode())
    return h.hexdigest()[:16]


def make_specs(seeds, duration_s: float, scenario: str, spacecraft: list[str], engine: str,
               overrides: dict, params_files=(), baselines: bool = True) -> list[dict]:
    """One task description per seed: everything a worker needs, and nothing of this host
    (the files travel as text)."""
    name, extra = _file_entries(scenario, params_files)
    digest = inputs_digest(name, extra)
    label = name or Path(scenario).stem
    specs = []
    for s in seeds:
        spec = {'format': FORMAT, 'scenario': name, 'scenario_label': label, 'seed': int(s),
                'duration_s': float(duration_s), 'spacecraft': list(spacecraft),
                'engine': engine, 'overrides': {k: overrides[k] for k in sorted(overrides)},
                'extra_files': extra, 'baselines': bool(baselines), 'inputs': digest}
        spec['id'] = run_id(spec)
        specs.append(spec)
    return specs


def run_id(spec: dict) -> str:
    """``LABEL_sSEED_DURs_SC_ENGINE_HASH``: readable, and unique for what the run's results
    depend on (the hash covers every field but the id itself)."""
    body = {k: v for k, v in spec.items() if k != 'id'}
    h = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:10]
    return (f'{spec["scenario_label"]}_s{spec["seed"]}_{spec["duration_s"]:g}s_'
            f'{"".join(spec["spacecraft"])}_{spec["engine"]}_{h}')


def reproduce_command(spec: dict, out: str | None = None) -> list[str]:
    """The ``scripts/run.sh`` command of a full ROS run of this task (``--layout spacecraft``):
    its per-step records are the kernel's, byte for byte."""
    scen = spec['scenario'] or (spec['extra_files'][0][0] if spec['extra_files'] else '')
    cmd = ['scripts/run.sh', '--scenario', scen, '--seed', str(spec['seed']),
           '--duration', f'{spec["duration_s"]:g}', '--spacecraft', ','.join(spec['spacecraft']),
           '--layout', 'spacecraft']
    files = spec['extra_files'][0 if spec['scenario'] else 1:]
    for name, _ in files:
        cmd += ['--params-file', name]
    for k, v in spec['overrides'].items():
        cmd += ['-p', f'{k}:={_ros_value(v)}']
    cmd += ['--out', out or f'runs/{spec["id"]}']
    return cmd


def _ros_value(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(_ros_value(x) for x in v) + ']'
    return str(v)


# ------------------------------------------------------------------------------ the task
def _materialise(extra_files, where: Path) -> list[Path]:
    where.mkdir(parents=True, exist_ok=True)
    out = []
    for i, (name, text) in enumerate(extra_files):
        p = where / f'{i:02d}_{name}'
        p.write_text(text)
        out.append(p)
    return out


def _worker_name() -> str:
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return f'local:{os.getpid()}'


def run_task(spec: dict, ros_root: str | None = None) -> dict:
    """One run, on a worker: its record for ``DIR/runs/<id>.json``. An error of the run is
    the record's ``error`` (status ``failed``), never an exception, so the campaign goes on;
    a worker of other code or configuration than the client's fails the run with that said."""
    import tempfile
    t0, c0 = time.perf_counter(), time.process_time()
    rec = {'format': FORMAT, 'id': spec['id'], 'spec': spec, 'status': 'ok', 'error': None,
           'result': None}
    try:
        with tempfile.TemporaryDirectory(prefix='gw_campaign_') as tmp:
            files = _materialise(spec['extra_files'], Path(tmp))
            scenario = spec['scenario'] or str(files[0])
            extra = files if spec['scenario'] else files[1:]
            here = inputs_digest(spec['scenario'], spec['extra_files'])
            if here != spec['inputs']:
                raise CampaignError(
                    f'this worker ({socket.gethostname()}, {_worker_name()}) runs other code or '
                    f'configuration (inputs {here}) than the campaign (inputs {spec["inputs"]}): '
                    'start the workers from a checkout of the same revision')
            # test hook: these seeds raise, as a run that breaks would (tests/test_campaign.py)
            if str(spec['seed']) in os.environ.get('GW_TEST_CAMPAIGN_FAIL_SEEDS', '').split(','):
                raise RuntimeError(f'seed {spec["seed"]} fails on purpose (GW_TEST_CAMPAIGN_FAIL_SEEDS)')
            if spec['engine'] == 'kernel':
                res = MC.run_seed(spec['seed'], spec['duration_s'], scenario, spec['spacecraft'],
                                  spec['overrides'], extra, spec['baselines'])
            else:
                res = ros_run(spec, scenario, extra, ros_root)
        for k in ('wall_s', 'cpu_s', 'loop_wall_s'):       # where/when: execution, below
            res.pop(k, None)
        rec['result'] = res
    except Exception as exc:  # noqa: BLE001 - a failed run is a result of the campaign
        rec['status'] = 'failed'
        rec['error'] = f'{type(exc).__name__}: {exc}'
        rec['traceback'] = traceback.format_exc(limit=8)
    rec['execution'] = {'wall_s': round(time.perf_counter() - t0, 3),
                        'cpu_s': round(time.process_time() - c0, 3),
                        'worker': _worker_name(), 'host': socket.gethostname(),
                        'pid': os.getpid()}
    return rec


def ros_run(spec: dict, scenario: str, extra: list[Path], ros_root: str | None) -> dict:
    """The run as ``scripts/run.sh`` makes it (``--layout spacecraft``, a free ROS domain, no
    report) and its metrics from the bag (analysis.run_metrics, as the run's own)."""
    import subprocess
    from gw_navigation.evaluation.analysis import run_metrics
    repo = Path(os.environ.get('GW_REPO') or Path(__file__).resolve().parents[3])
    root = Path(ros_root) if ros_root else repo / 'runs' / 'campaign_ros'
    out = root / spec['id']
    if out.exists():                                  # a rescheduled task: its own earlier try
        import shutil
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = reproduce_command(spec, str(out))
    cmd[0] = str(repo / cmd[0])
    cmd[2] = scenario
    names = [n for n, _ in spec['extra_files'][0 if spec['scenario'] else 1:]]
    for name, path in zip(names, extra):
        cmd[cmd.index(name)] = str(path)
    cmd += ['--no-report', '--quiet']
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=repo)
    if p.returncode != 0:
        tail = (p.stderr or p.stdout).strip().splitlines()[-3:]
        raise CampaignError(f'scripts/run.sh exited {p.returncode} ({out}): ' + ' | '.join(tail))
    summary = json.loads((out / 'summary.json').read_text())
    m = run_metrics(out, summary, loops=False, quiet=True, workers=1)
    res = {'seed': int(spec['seed']), 'sim_s': summary['sim_s'], 'n_steps': summary.get('n_steps'),
           'settle_s': m['settle_s'], 'control_settle_s': m['control_settle_s'],
           'dispersions': summary.get('dispersions') or {}, 'spacecraft': {},
           'ros_run_dir': str(out)}
    for sc, sm in m['spacecraft'].items():
        sm = dict(sm)
        from gw_navigation.evaluation.analysis import ESTIMATOR_NAMES
        sm.setdefault('estimator_name', ESTIMATOR_NAMES.get(sm.get('estimator'), str(sm.get('estimator'))))
        res['spacecraft'][sc] = sm
    return MC.jsonable(res)


# ------------------------------------------------------------------------------ kept results
def run_file(out: Path, spec: dict) -> Path:
    return out / 'runs' / f'{spec["id"]}.json'


def load_kept(out: Path, spec: dict) -> dict | None:
    """The kept record of this run if it is there, readable, of these settings and a success
    (a failed run is tried again)."""
    f = run_file(out, spec)
    try:
        rec = json.loads(f.read_text())
    except (OSError, ValueError):
        return None
    if rec.get('spec') != spec or rec.get('status') != 'ok':
        return None
    return rec


def keep(out: Path, rec: dict) -> None:
    f = run_file(out, rec['spec'])
    f.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(f, json.dumps(rec, indent=1) + '\n')


# ------------------------------------------------------------------------------ the cluster
def open_client(scheduler: str | None, workers: int | None, dashboard: str | None):
    """(client, cluster or None): a LocalCluster of ``workers`` single-threaded worker
    processes (default: the usable CPUs), or a client of the scheduler at ``scheduler``."""
    import logging
    from distributed import Client, LocalCluster
    logging.getLogger('distributed').setLevel(logging.ERROR)
    if scheduler:
        try:
            return Client(scheduler, timeout='30s'), None
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f'no Dask scheduler answers at {scheduler}: {exc}') from None
    from gw_navigation.evaluation.analysis import usable_cpus
    n = int(workers or usable_cpus())
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=dashboard or ':8787', silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _running(client) -> int:
    """Tasks executing: those the workers hold, at most their threads each (a worker also
    holds one queued beyond its threads)."""
    try:
        threads = client.nthreads()
        return sum(min(len(keys), threads.get(w, 1)) for w, keys in client.processing().items())
    except Exception:  # noqa: BLE001 - a progress line only
        return -1


def _workers(client) -> int:
    try:
        return sum(w.get('nthreads', 1) for w in client.scheduler_info()['workers'].values())
    except Exception:  # noqa: BLE001
        return -1


def execute(specs: list[dict], out: Path, scheduler: str | None = None,
            workers: int | None = None, dashboard: str | None = None, ros_root: str | None = None,
            progress=None, interval_s: float = 10.0) -> dict:
    """Run the specs not kept in ``out/runs`` yet and return id -> record for all of them.
    ``progress(line)`` gets a line as runs finish and every ``interval_s`` of wall time."""
    from distributed import wait
    say = progress or (lambda line: None)
    records: dict[str, dict] = {}
    todo = []
    for spec in specs:
        rec = load_kept(out, spec)
        if rec is not None:
            records[spec['id']] = rec
        else:
            todo.append(spec)
    info = {'scheduler': scheduler or 'LocalCluster', 'kept': len(records), 'ran': len(todo),
            'workers': 0, 'dashboard': None}
    if len(records):
        say(f'{len(records)} of {len(specs)} runs kept from an earlier invocation in {out / "runs"}')
    if not todo:
        return {'records': records, 'info': info}
    client, cluster = open_client(scheduler, workers, dashboard)
    try:
        info['workers'] = _workers(client)
        info['dashboard'] = client.dashboard_link if (scheduler is None or _has_dashboard(client)) else None
        say(f'{len(todo)} run(s) to go on {info["workers"]} worker(s) of '
            f'{scheduler or "a LocalCluster"}; dashboard {info["dashboard"] or "none"}')
        futs = {client.submit(run_task, spec, ros_root, key=f'gw-run-{spec["id"]}', pure=False):
                spec for spec in todo}
        pending = set(futs)
        t0 = time.monotonic()
        done = failed = 0
        last = time.monotonic()
        while pending:
            try:
                res = wait(list(pending), timeout=interval_s, return_when='FIRST_COMPLETED')
                finished, pending = set(res.done), set(res.not_done)
            except TimeoutError:
                finished = set()
            for f in finished:
                spec = futs[f]
                try:
                    rec = f.result()
                except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the run failed
                    rec = {'format': FORMAT, 'id': spec['id'], 'spec': spec, 'status': 'failed',
                           'error': f'{type(exc).__name__}: {exc}', 'result': None,
                           'execution': {'wall_s': None, 'cpu_s': None, 'worker': None,
                                         'host': None, 'pid': None}}
                f.release()
                keep(out, rec)
                records[spec['id']] = rec
                done += 1
                failed += rec['status'] != 'ok'
                tail = (f' (failed: {rec["error"]})' if rec['status'] != 'ok'
                        else f' ({rec["execution"]["wall_s"]:.1f} s on {rec["execution"]["worker"]})')
                say(f'run {spec["id"]}{tail}')
            now = time.monotonic()
            if finished or now - last >= interval_s:
                last = now
                el = now - t0
                eta = (f'ETA {_dur(el / done * (len(todo) - done))}' if done else 'ETA —')
                say(f'{done}/{len(todo)} done, {_running(client)} running, {failed} failed, {eta}'
                    + (f'; dashboard {info["dashboard"]}' if info['dashboard'] else ''))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return {'records': records, 'info': info}


def _has_dashboard(client) -> bool:
    try:
        return bool(client.scheduler_info().get('services', {}).get('dashboard'))
    except Exception:  # noqa: BLE001
        return False


def _dur(s: float) -> str:
    s = max(0, int(round(s)))
    return f'{s // 3600}h{s % 3600 // 60:02d}m' if s >= 3600 else f'{s // 60}m{s % 60:02d}s'


# ------------------------------------------------------------------------------ the summary
def flatten_dispersions(d: dict) -> dict[str, float]:
    """entry -> drawn value (a dispersion record's ``value``), vectors as entry[i];
    non-numbers left out."""
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, dict):
            v = v.get('value')
        if isinstance(v, bool):
            continue
        if isinstance(v, (int, float)) and v is not None:
            out[k] = float(v)
        elif isinstance(v, (list, tuple)):
            flat = np.asarray(v, dtype=object).ravel()
            for i, x in enumerate(flat):
                if isinstance(x, (int, float)) and not isinstance(x, bool):
                    out[f'{k}[{i}]'] = float(x)
    return out


def worst_err(m: dict) -> float | None:
    vals = [x for x in (m.get('err') or []) if x is not None and math.isfinite(x)]
    return min(vals) if vals else None


def drivers(ok: list[dict]) -> dict:
    """Per spacecraft, the dispersed parameters ranked by |Spearman rank correlation| of their
    drawn value with the run's worst-axis ERR (over the runs that succeeded; parameters that
    do not vary left out)."""
    out = {}
    scs = sorted({sc for r in ok for sc in r['result']['spacecraft']})
    for sc in scs:
        rows = []
        for r in ok:
            m = r['result']['spacecraft'].get(sc)
            w = worst_err(m) if m else None
            if w is None:
                continue
            rows.append((w, flatten_dispersions(r['result'].get('dispersions', {}).get(sc, {}))))
        out[sc] = rank_by_spearman(rows)
    return out


def rank_by_spearman(rows: list[tuple[float, dict]]) -> list[dict]:
    """The dispersed parameters of ``rows`` (value, {parameter: drawn value}) ranked by the
    |Spearman rank correlation| of their drawn value with the value (parameters or values
    that do not vary left out; fewer than 3 rows: none)."""
    from scipy.stats import spearmanr
    ranked = []
    if len(rows) >= 3:
        names = sorted(set().union(*(set(d) for _, d in rows)))
        y = np.array([w for w, _ in rows])
        for n in names:
            x = np.array([d.get(n, np.nan) for _, d in rows])
            good = np.isfinite(x)
            if good.sum() < 3 or np.ptp(x[good]) == 0 or np.ptp(y[good]) == 0:
                continue
            rho, pval = spearmanr(x[good], y[good])
            if math.isfinite(rho):
                ranked.append({'parameter': n, 'spearman_rho': float(rho),
                               'p_value': float(pval), 'n': int(good.sum())})
    ranked.sort(key=lambda e: (-abs(e['spearman_rho']), e['parameter']))
    return ranked


def summarise(specs: list[dict], records: dict[str, dict], info: dict | None = None,
              settings: dict | None = None) -> dict:
    """The campaign.json document (see the module's text)."""
    ordered = sorted(specs, key=lambda s: (s['seed'], s['id']))
    runs, ok = [], []
    for spec in ordered:
        rec = records.get(spec['id'])
        if rec is None:
            runs.append({'id': spec['id'], 'seed': spec['seed'], 'status': 'not run',
                         'error': None, 'execution': None})
            continue
        res = rec.get('result') or {}
        entry = {'id': spec['id'], 'seed': spec['seed'], 'status': rec['status'],
                 'error': rec.get('error'),
                 'dispersions': res.get('dispersions'),
                 'settle_s': res.get('settle_s'), 'control_settle_s': res.get('control_settle_s'),
                 'sim_s': res.get('sim_s'),
                 'spacecraft': res.get('spacecraft'),
                 'command': shlex.join(reproduce_command(spec)),
                 'execution': rec.get('execution')}
        runs.append(entry)
        if rec['status'] == 'ok':
            ok.append(rec)
    results = [r['result'] for r in ok]
    worst = []
    for r in runs:
        if r['status'] != 'ok':
            continue
        for sc, m in (r['spacecraft'] or {}).items():
            w = worst_err(m)
            if w is not None:
                axis = AXES[[x for x in m['err']].index(w)]
                worst.append({'id': r['id'], 'seed': r['seed'], 'spacecraft': sc, 'axis': axis,
                              'err': w, 'e_e_rad': m['e_e_rad'], 'command': r['command']})
    worst.sort(key=lambda e: (e['err'], e['seed'], e['spacecraft']))
    doc = {
        'format': FORMAT,
        'settings': settings or {},
        'n_runs': len(specs),
        'n_ok': len(ok),
        'n_failed': sum(r['status'] == 'failed' for r in runs),
        'n_not_run': sum(r['status'] == 'not run' for r in runs),
        'failed': [{'id': r['id'], 'seed': r['seed'], 'error': r['error']}
                   for r in runs if r['status'] == 'failed'],
        'aggregate': MC.aggregate(results) if results else {},
        'checks': MC.checks(results) if results else {},
        'worst': worst[:N_WORST],
        'drivers': drivers(ok),
        'runs': runs,
    }
    doc = MC.jsonable(doc)
    doc['results_sha256'] = results_digest(doc)
    doc['execution'] = MC.jsonable(info or {})
    return doc


def strip_execution(doc):
    """The document without its ``execution`` blocks (what is the same for the same
    command)."""
    if isinstance(doc, dict):
        return {k: strip_execution(v) for k, v in doc.items() if k != 'execution'}
    if isinstance(doc, list):
        return [strip_execution(v) for v in doc]
    return doc


def results_digest(doc: dict) -> str:
    body = strip_execution({k: v for k, v in doc.items() if k != 'results_sha256'})
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


# ------------------------------------------------------------------------------ the report
_pct = MC._pct                 # the Monte Carlo's number formats


def _e(x, p: int = 2) -> str:
    return MC._e(x, p)


def figures(doc: dict, out: Path) -> list[str]:
    """err_hist.png and err_vs_dispersion.png; the names of those made."""
    from gw_navigation.evaluation.report import _plt
    made = []
    ok = [r for r in doc['runs'] if r['status'] == 'ok' and r.get('spacecraft')]
    if not ok:
        return made
    plt = _plt()
    scs = sorted({sc for r in ok for sc in r['spacecraft']})
    fig, axs = plt.subplots(len(scs), 3, figsize=(12, 2.8 * len(scs)), squeeze=False)
    for i, sc in enumerate(scs):
        for j, a in enumerate(AXES):
            v = [100 * r['spacecraft'][sc]['err'][j] for r in ok
                 if sc in r['spacecraft'] and r['spacecraft'][sc]['err'][j] is not None]
            ax = axs[i][j]
            ax.hist(v, bins=max(5, min(30, len(v) // 2 or 1)), color='#3182bd', alpha=0.85)
            ax.set_title(f'SC {sc.upper()}, {a} axis: ERR over {len(v)} runs', fontsize=9)
            ax.set_xlabel('ERR (eq 44) [%]')
            if v:
                ax.axvline(np.median(v), color='k', lw=1, ls='--', label=f'median {np.median(v):.2f} %')
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / 'err_hist.png', dpi=110)
    plt.close(fig)
    made.append('err_hist.png')
    # every dispersed entry once (a vector by its component of the largest |rho|), per
    # spacecraft, the strongest first
    pairs = []
    for sc in scs:
        seen = set()
        for d in doc['drivers'].get(sc, []):          # ranked: the first of an entry is its best
            base = d['parameter'].split('[')[0]
            if base not in seen:
                seen.add(base)
                pairs.append((sc, d))
    pairs = sorted(pairs, key=lambda p: (-abs(p[1]['spearman_rho']), p[0], p[1]['parameter']))
    if pairs:
        ncol = min(4, len(pairs))
        nrow = int(math.ceil(len(pairs) / ncol))
        fig, axs = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
        for ax in axs.ravel()[len(pairs):]:
            ax.axis('off')
        for ax, (sc, d) in zip(axs.ravel(), pairs):
            xs, ys = [], []
            for r in ok:
                m = r['spacecraft'].get(sc)
                x = flatten_dispersions((r.get('dispersions') or {}).get(sc, {})).get(d['parameter'])
                w = worst_err(m) if m else None
                if x is not None and w is not None:
                    xs.append(x)
                    ys.append(100 * w)
            ax.scatter(xs, ys, s=12, color='#e6550d')
            ax.set_title(f'SC {sc.upper()}: {d["parameter"]}\nSpearman ρ {d["spearman_rho"]:+.2f}',
                         fontsize=8)
            ax.set_xlabel('drawn value (SI)', fontsize=8)
            ax.set_ylabel('worst-axis ERR [%]', fontsize=8)
        fig.tight_layout()
        fig.savefig(out / 'err_vs_dispersion.png', dpi=110)
        plt.close(fig)
        made.append('err_vs_dispersion.png')
    return made


def to_markdown(doc: dict, figs: list[str]) -> str:
    s = doc['settings']
    md = [f'# gw-pointing campaign: {s.get("scenario")}, {doc["n_runs"]} runs', '',
          (f'- {s.get("duration_s", 0):g} s simulated per run, engine {s.get("engine")}, '
           f'spacecraft {", ".join(x.upper() for x in s.get("spacecraft", []))}, seeds '
           f'{MC._seed_text(s.get("seeds", []))}'),
          f'- {doc["n_ok"]} succeeded, {doc["n_failed"]} failed, {doc["n_not_run"]} not run',
          f'- results digest (everything but the execution blocks) `{doc["results_sha256"][:16]}`']
    ex = doc.get('execution') or {}
    if ex:
        md.append(f'- this invocation: {ex.get("ran", 0)} run(s) on {ex.get("workers")} worker(s) '
                  f'of {ex.get("scheduler")}, {ex.get("kept", 0)} kept from before, '
                  f'{ex.get("wall_s", 0):.0f} s wall'
                  + (f', {ex["runs_per_hour"]:.0f} runs/hour' if ex.get('runs_per_hour') else ''))
    if s.get('overrides'):
        md.append(f'- overrides: {s["overrides"]}')
    for f in figs:
        md += ['', f'![{f}]({f})']
    md += ['', '## Over the runs', '',
           '| SC | quantity | axis | mean | std | min | p5 | p50 | p95 | max | n |',
           '|---|---|---|---|---|---|---|---|---|---|---|']
    for sc, qs in doc['aggregate'].items():
        for q, axes in qs.items():
            f = MC.FMT[q]
            for a, d in axes.items():
                if d['n']:
                    md.append(f'| {sc.upper()} | {MC.LABEL[q]} | {a} | ' + ' | '.join(
                        f(d[k]) for k in ('mean', 'std', 'min', 'p5', 'p50', 'p95', 'max'))
                        + f' | {d["n"]} |')
    if doc['checks']:
        md += ['', '## Consistency and the baselines', '',
               '| SC | runs | NEES inside its 95 % band | ahead of st_kf on every axis | '
               'ahead of small-angle [12] on every axis |', '|---|---|---|---|---|']
        for sc, c in doc['checks'].items():
            a = c.get('ahead', {})
            md.append(f'| {sc.upper()} | {c["n"]} | {c["nees_within_band"]} '
                      f'({_pct(c["nees_within_band_fraction"])}) | '
                      + ' | '.join(f'{a[b]} ({_pct(c["ahead_fraction"][b])})' if b in a else '—'
                                   for b in ('st_kf', 'small_angle')) + ' |')
        ens = {sc: c.get('nees_ensemble') for sc, c in doc['checks'].items() if c.get('nees_ensemble')}
        if ens:
            md += ['', 'Each run\'s band is that of its effective sample count: from its '
                   'filter\'s own error dynamics where the runs say `band_from: filter` (what the '
                   'gains and covariances of a consistent filter make of its NEES\'s '
                   'autocorrelation: gw_navigation.evaluation.nees_model), else estimated from '
                   'its NEES series. The runs\' attitude NEES taken together: the pooled mean '
                   '(weighted by each run\'s effective sample count) against the pooled band '
                   '(Bar-Shalom\'s Monte Carlo test); the spread of the runs\' means (std of '
                   'their logarithm) beside the one the per-run bands assume.', '',
                   '| SC | runs | mean / median of the runs\' means | pooled mean | pooled 95 % band '
                   '| spread of the means: measured / assumed by the bands |',
                   '|---|---|---|---|---|---|']
            for sc, e in ens.items():
                lo, hi = e['pooled_band_95']
                spread = (f'{e["log_spread"]:.3f} / {e["log_spread_assumed"]:.3f}'
                          if 'log_spread' in e else '—')
                md.append(f'| {sc.upper()} | {e["runs"]} | {e["mean_of_means"]:.2f} / '
                          f'{e["median_of_means"]:.2f} | {e["pooled_mean"]:.2f} '
                          f'({"inside" if e["pooled_within_band"] else "outside"}) | '
                          f'{lo:.2f}-{hi:.2f} | {spread} |')
            md += ['', 'Where a band is estimated from the series, with a few to a few tens of '
                   'effective samples per run, the estimated counts are too high, so a filter '
                   'consistent by construction has fewer than 95 % of its runs inside their '
                   'per-run bands and fails the pooled test more often than 1 in 20. How often, '
                   'and how many runs fall inside the filter\'s own band, with a simulated '
                   'consistent filter\'s share beside it: `python -m '
                   'gw_navigation.evaluation.nees_coverage DIR/campaign.json`.']
    md += ['', f'## The {N_WORST} worst runs (lowest ERR on any axis)', '',
           'Each command reruns it as a full ROS run; its per-step records are the ones this '
           'campaign computed, byte for byte.', '']
    for w in doc['worst']:
        md += [f'- seed {w["seed"]}, SC {w["spacecraft"].upper()}, {w["axis"]} axis: ERR '
               f'{_pct(w["err"])}, ē_e ' + ' / '.join(_e(x) for x in w['e_e_rad']) + ' rad',
               f'  `{w["command"]}`']
    md += ['', '## What drives the worst axis', '',
           'Spearman rank correlation of each dispersed value with the run\'s worst-axis ERR '
           '(negative: larger values, lower ERR).', '',
           '| SC | parameter | ρ | p | runs |', '|---|---|---|---|---|']
    for sc, ranked in doc['drivers'].items():
        for d in ranked[:10]:
            md.append(f'| {sc.upper()} | {d["parameter"]} | {d["spearman_rho"]:+.3f} | '
                      f'{d["p_value"]:.3g} | {d["n"]} |')
    if doc['failed']:
        md += ['', '## Failed runs', '']
        md += [f'- seed {f["seed"]} ({f["id"]}): {f["error"]}' for f in doc['failed']]
    md += ['', '## Per run', '',
           '| seed | SC | status | ERR x / y / z | ē_e x / y / z [rad] | NEES (within 95 %) | wall [s] | worker |',
           '|---|---|---|---|---|---|---|---|']
    for r in doc['runs']:
        ex = r.get('execution') or {}
        wall = f'{ex["wall_s"]:.1f}' if ex.get('wall_s') is not None else '—'
        if r['status'] != 'ok':
            md.append(f'| {r["seed"]} | — | {r["status"]} | — | — | — | {wall} | {ex.get("worker") or "—"} |')
            continue
        for sc, m in r['spacecraft'].items():
            n = m.get('nees_attitude') or {}
            nees = f'{n["mean"]:.2f} ({"yes" if n.get("within_band") else "no"})' if n else '—'
            md.append(f'| {r["seed"]} | {sc.upper()} | ok | ' + ' / '.join(_pct(v) for v in m['err'])
                      + ' | ' + ' / '.join(_e(v) for v in m['e_e_rad'])
                      + f' | {nees} | {wall} | {ex.get("worker") or "—"} |')
    return '\n'.join(md) + '\n'


def write_outputs(doc: dict, out: Path) -> None:
    figs = figures(doc, out)
    atomic_write_text(out / 'campaign.json', json.dumps(doc, indent=1) + '\n')
    atomic_write_text(out / 'report.md', to_markdown(doc, figs))


def summary_lines(doc: dict) -> list[str]:
    s = doc['settings']
    lines = [f'campaign: {s.get("scenario")}, {doc["n_runs"]} runs x {s.get("duration_s", 0):g} s '
             f'({s.get("engine")}): {doc["n_ok"]} ok, {doc["n_failed"]} failed']
    for sc, qs in doc['aggregate'].items():
        d = qs['err']
        lines.append(f'  SC {sc.upper()} ERR p5/p50/p95: ' + '; '.join(
            f'{a} {_pct(d[a]["p5"])} / {_pct(d[a]["p50"])} / {_pct(d[a]["p95"])}' for a in AXES))
    for w in doc['worst'][:1]:
        lines.append(f'  worst: seed {w["seed"]} SC {w["spacecraft"].upper()} {w["axis"]} ERR '
                     f'{_pct(w["err"])}: {w["command"]}')
    return lines


# ------------------------------------------------------------------------------ campaign
def run_campaign(out: Path, seeds, duration_s: float, scenario: str = 'paper',
                 spacecraft: list[str] | None = None, engine: str = 'kernel',
                 overrides: dict | None = None, params_files=(), baselines: bool = True,
                 scheduler: str | None = None, workers: int | None = None,
                 dashboard: str | None = None, progress=None) -> dict:
    """Run (or resume) a campaign into ``out`` and write its campaign.json and report.md;
    returns the campaign.json document."""
    from gw_dynamics.runner.spec import scenario_settings
    out = Path(out)
    overrides = dict(overrides or {})
    files = MC.param_files(scenario, params_files)
    sc = list(spacecraft) if spacecraft else scenario_settings(files, overrides)['spacecraft']
    specs = make_specs(seeds, duration_s, scenario, sc, engine, overrides, params_files, baselines)
    (out / 'runs').mkdir(parents=True, exist_ok=True)
    if engine == 'kernel' and any(load_kept(out, s) is None for s in specs):
        MC.warm_ephemeris(files, duration_s, overrides)     # once, before the workers
    t0 = time.perf_counter()
    res = execute(specs, out, scheduler, workers, dashboard, str(out / 'ros'), progress)
    wall = time.perf_counter() - t0
    info = dict(res['info'])
    info['wall_s'] = round(wall, 3)
    if info['ran'] and wall > 0:
        info['runs_per_hour'] = round(3600 * info['ran'] / wall, 1)
    settings = {'scenario': specs[0]['scenario_label'], 'seeds': [s['seed'] for s in specs],
                'duration_s': float(duration_s), 'spacecraft': sc, 'engine': engine,
                'overrides': specs[0]['overrides'],
                'params_files': [n for n, _ in specs[0]['extra_files']],
                'baselines': bool(baselines), 'inputs': specs[0]['inputs']}
    doc = summarise(specs, res['records'], info, settings)
    write_outputs(doc, out)
    return doc


# ------------------------------------------------------------------------------ CLI
def _override(text: str):
    try:
        return parse_override(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


# what the help says of the defaults that a wrapping script (monte_carlo.sh) sets otherwise
HELP_DEFAULTS = {'scenario': 'paper_dispersed', 'runs': '20', 'duration': "the scenario's",
                 'workers': 'the usable cores', 'out': None}


def parse(argv: list[str], script: str = 'campaign', intro: str = '',
          help_defaults: dict | None = None) -> argparse.Namespace:
    """The campaign's options; ``help_defaults`` (HELP_DEFAULTS' keys) is what the help
    says of the defaults when a wrapping script gives its own (``out``: None = required)."""
    hd = {**HELP_DEFAULTS, **(help_defaults or {})}
    ap = cli.parser(script, intro + 'A dispersion campaign: N runs of a scenario with consecutive '
                    'run seeds, each run one task on Dask distributed (a LocalCluster of one '
                    'worker per core, or an existing cluster with --scheduler), resumable, the '
                    'same campaign.json results whatever the workers.',
                    'Output (DIR): runs/<id>.json (one per run, as it finishes; a rerun of the '
                    'same command runs only what is missing), campaign.json (settings, per run, '
                    'aggregates, worst runs, dispersion drivers), report.md + err_hist.png + '
                    'err_vs_dispersion.png (the worst runs each with the scripts/run.sh command '
                    'that reproduces it).\n'
                    'A cluster by hand: scripts/dask.sh scheduler (prints tcp://HOST:8786), then '
                    'scripts/dask.sh worker tcp://HOST:8786 --nworkers 2 --nthreads 1 on each host '
                    '(a checkout of the same revision), then --scheduler tcp://HOST:8786.',
                    quiet_help='no progress lines')
    ap.add_argument('--scenario', default='paper_dispersed', help=cli.scenario_help(hd['scenario']))
    g = ap.add_mutually_exclusive_group()
    g.add_argument('--runs', type=int, metavar='N', help=f'number of runs (default {hd["runs"]})')
    g.add_argument('--seed-list', metavar='S1,S2,...', help='explicit seeds instead of --runs')
    ap.add_argument('--seed0', type=cli.seed, default=1, metavar='S', help='first seed (default 1)')
    ap.add_argument('--duration', type=float, default=None, metavar='S',
                    help=f'simulated seconds per run (default: {hd["duration"]})')
    ap.add_argument('--spacecraft', default=None, help="subset, e.g. a (default: the scenario's)")
    ap.add_argument('--engine', choices=ENGINES, default='kernel',
                    help='kernel: the numeric kernel (default); ros: a real ROS run per task '
                         '(scripts/run.sh --layout spacecraft, its own ROS domain)')
    ap.add_argument('--scheduler', metavar='ADDRESS', help='an existing Dask scheduler, e.g. '
                    'tcp://HOST:8786 (default: a LocalCluster on this machine)')
    ap.add_argument('--workers', type=int, metavar='K',
                    help=f'LocalCluster worker processes (default: {hd["workers"]})')
    ap.add_argument('--dashboard', default=':8787', metavar='[HOST]:PORT',
                    help="the LocalCluster's dashboard address (default :8787; :0 any free port)")
    ap.add_argument('--no-baselines', action='store_true',
                    help='skip the baselines beside the loop (faster)')
    ap.add_argument('--out', type=Path, metavar='DIR', required=hd['out'] is None,
                    help='output directory (a rerun into it resumes)' +
                    (f'; default {hd["out"]}' if hd['out'] else ''))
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
        if not seeds:
            ap.error('--seed-list: no seed')
    else:
        n = 20 if a.runs is None else a.runs
        if n < 1:
            ap.error('--runs must be >= 1')
        seeds = list(range(a.seed0, a.seed0 + n))
    if any(not 0 <= s < 2**63 for s in seeds):
        ap.error('seeds must be 0 to 2^63-1')
    if a.duration is not None and not 0 < a.duration < float('inf'):
        ap.error('--duration must be a finite number > 0')
    if a.workers is not None and a.workers < 1:
        ap.error('--workers must be >= 1')
    import re
    if a.scheduler and not re.fullmatch(r'((tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+):\d{1,5}',
                                        a.scheduler):
        ap.error(f'--scheduler: a Dask scheduler address such as tcp://HOST:8786 expected, '
                 f'got {a.scheduler!r}')
    if not re.fullmatch(r'[^\s:/]*:\d{1,5}', a.dashboard or ''):
        ap.error(f'--dashboard: [HOST]:PORT expected (e.g. :8787, or :0 for any free port), '
                 f'got {a.dashboard!r}')
    if a.workers is not None and a.scheduler:
        ap.error('--workers sizes the LocalCluster; with --scheduler the cluster has its own workers')
    a.seed_values = seeds
    try:
        a.spacecraft = spacecraft_list(a.spacecraft) if a.spacecraft else None
    except ValueError as exc:
        ap.error(f'--spacecraft: {exc}')
    return a


def _check_out(out: Path) -> str | None:
    """None if ``out`` can hold this campaign (missing, empty, or a campaign's directory),
    else why not."""
    if out.exists() and not out.is_dir():
        return f'--out {out} is a file'
    if out.is_dir():
        names = {p.name for p in out.iterdir()}
        if names and not names & {'runs', 'campaign.json'}:
            return (f'--out {out} is not empty and holds no campaign (no runs/ or campaign.json); '
                    'choose another directory')
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / '.gw_campaign_probe'
        probe.write_text('')
        probe.unlink()
    except OSError as exc:
        return f'--out {out} cannot be written: {exc.strerror or exc}'
    return None


def scenario_duration(files, overrides: dict) -> float:
    """The run length these parameter files (and overrides) give, as scripts/run.sh reads it."""
    from gw_dynamics.framework.params import get_float, load_node_params
    return get_float(load_node_params(files, '/sc_a/plant', overrides), 'sim.duration_s',
                     positive=True)


def main(argv: list[str] | None = None, script: str = 'campaign', intro: str = '',
         help_defaults: dict | None = None) -> int:
    from gw_dynamics.runner.spec import check_parameters
    a = parse(sys.argv[1:] if argv is None else argv, script, intro, help_defaults)
    prog = script
    say = (lambda line: None) if a.quiet else (lambda line: cli.progress(False, prog, line))
    try:
        files = MC.param_files(a.scenario, a.params_file)
        check_parameters(files, dict(a.param))
        duration = a.duration if a.duration is not None else scenario_duration(files, dict(a.param))
        # every value too, as the first run's modules check it (run.sh does the same)
        MC.check_config(files, dict(a.param), duration, a.spacecraft, a.seed_values[0])
    except (ConfigError, OSError) as exc:
        print(f'{prog}: configuration error: {exc}', file=sys.stderr)
        return 2
    out = a.out.resolve()
    why = _check_out(out)
    if why:
        print(f'{prog}: {why}', file=sys.stderr)
        return 2
    say(f'{a.scenario}, {len(a.seed_values)} runs x {duration:g} s, engine {a.engine}, '
        f'output {out}')

    # SIGINT (whatever this process inherited) and SIGTERM end the cluster as Ctrl-C does
    from gw_dynamics.framework.process import interruptible
    interruptible()
    try:
        doc = run_campaign(out, a.seed_values, duration, a.scenario, a.spacecraft, a.engine,
                           dict(a.param), a.params_file, not a.no_baselines, a.scheduler,
                           a.workers, a.dashboard, say)
    except KeyboardInterrupt:
        print(f'{prog}: interrupted; the runs finished so far are kept in {out / "runs"} '
              '(the same command resumes)', file=sys.stderr)
        return 130
    except CampaignError as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return 1
    except OSError as exc:                      # e.g. a full disk under DIR: what is kept stays
        print(f'{prog}: {exc}; the runs kept so far are in {out / "runs"}', file=sys.stderr)
        return 1
    for line in summary_lines(doc):
        print(line)
    print(f'{prog}: {out / "campaign.json"}, {out / "report.md"}', file=sys.stderr)
    return 0 if doc['n_failed'] == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
