"""``scripts/error_budget.sh``: which error source costs how much of the attitude estimate.

The scenario's closed loop (numeric kernel, as ``scripts/monte_carlo.sh`` runs it) with one
error source at a time and all together: per source the mean |estimation error| ē_e per
body axis (over the seeds and spacecraft), its share of the all-sources ē_e, and the
root-sum-square of the single-source rows beside the all-sources row (equal when the sources
add up independently). A source is switched off in the *truth* only (its noise level set to
0, or its dispersion group not drawn): the flight software keeps its knowledge and tuning,
as it would in flight.

Sources: the star tracker noise (eqs 4-5), the GRS readout noise (eq 6, Fig. 3 with its
low-frequency tail), the actuator noise (thrusters, GRS actuation, MOSA2 drive), the solar
radiation pressure noise, and each dispersion group of the scenario's table
(gw_dynamics.framework.dispersions). "No source" is the floor the loop reaches with none of them (the
start transient and the numerics); the MOSA2 angle sensor and the CCD/QPD (not used for the
attitude in the paper scenario) are off except in "all".

Output: DIR/error_budget.json (per configuration the per-seed metrics and the means) and
DIR/error_budget.md (the table).
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from gw_dynamics.framework import cli
from gw_dynamics.framework.constants import spacecraft_list

from gw_navigation.evaluation.monte_carlo import (_die_with_parent, check_config, jsonable,
                                                  param_files,
                                                  run_seed, warm_ephemeris)

# the truth's noise sources: name -> (what it is, its parameters and their "off" values)
NOISE = {
    'star_tracker': ('star tracker noise (eqs 4-5)',
                     {'sensors.star_tracker.mean_abs_error_rad': 0.0}),
    'grs_readout': ('GRS readout noise (eq 6, Fig. 3)',
                    {'sensors.grs.position_asd_m': [0.0, 0.0, 0.0],
                     'sensors.grs.angle_asd_rad': [0.0, 0.0, 0.0]}),
    'actuators': ('actuator noise (thrusters, GRS actuation, MOSA2 drive)',
                  {'spacecraft.thrusters.noise_asd_n': 0.0,
                   'spacecraft.grs.force_noise_asd_n': 0.0,
                   'spacecraft.grs.torque_noise_asd_nm': 0.0,
                   'spacecraft.mosa2.torque_noise_asd_nm': 0.0}),
    'srp_noise': ('solar radiation pressure noise', {'spacecraft.srp.intensity_noise_asd_rel': 0.0}),
}
# not attitude sources in the paper scenario: off in every single-source row
OTHER_OFF = {'sensors.mosa_angle.asd_rad': 0.0, 'sensors.ccd.noise_rad': 0.0,
             'sensors.qpd.noise_rad': 0.0}


def configurations(groups: list[str]) -> list[tuple[str, str, dict]]:
    """(key, label, truth overrides) of every row: all, none, each noise source alone, each
    dispersion group alone."""
    off = dict(OTHER_OFF)
    for _, o in NOISE.values():
        off.update(o)
    rows = [('all', 'all sources together', {}),
            ('none', 'no source (the floor)', {**off, 'dispersions.enabled': False})]
    for key, (label, o) in NOISE.items():
        alone = {k: v for k, v in off.items() if k not in o}
        rows.append((key, f'{label} alone', {**alone, 'dispersions.enabled': False}))
    for g in groups:
        rows.append((f'dispersion:{g}', f'dispersion group {g} alone',
                     {**off, 'dispersions.enabled': True, 'dispersions.groups': [g]}))
    return rows


def noise_parameters() -> set[str]:
    """The truth's noise levels the single-source rows switch (off unless it is the row's own
    source)."""
    return set(OTHER_OFF) | {k for _, o in NOISE.values() for k in o}


def _group_table(scenario: str) -> dict[str, list]:
    """Dispersion group -> its entries with a non-zero sigma (empty when the scenario draws
    none)."""
    from gw_dynamics.framework.dispersions import table
    from gw_dynamics.framework.params import load_node_params
    p = load_node_params(param_files(scenario), '/sc_a/plant')
    if not p.get('dispersions', {}).get('enabled', False):
        return {}
    out: dict[str, list] = {}
    for e in table(p):
        if any(s > 0 for s in e.sigma):
            out.setdefault(e.group, []).append(e)
    return out


def dispersion_groups(scenario: str) -> list[str]:
    """The dispersion groups that get a row of their own: those with a non-zero sigma that
    disperse something besides noise levels. A group that only scales noise levels (e.g. the
    sensors' unit-to-unit spread) is no source alone: with every noise off it changes
    nothing, and its noises have their own rows at the nominal level; it is drawn in "all"
    (:func:`noise_scaling_groups`)."""
    noise = noise_parameters()
    return [g for g, es in _group_table(scenario).items()
            if any(e.param not in noise for e in es)]


def noise_scaling_groups(scenario: str) -> list[str]:
    """The dispersion groups that only scale noise levels (no row of their own)."""
    noise = noise_parameters()
    return [g for g, es in _group_table(scenario).items()
            if all(e.param in noise for e in es)]


def _task(kw: dict) -> dict:
    return run_seed(kw['seed'], kw['duration_s'], kw['scenario'], kw['spacecraft'],
                    kw['overrides'], baselines=False)


def run_budget(scenario: str, seeds, duration_s: float, spacecraft, jobs: int = 2,
               progress=None, only: list[str] | None = None) -> dict:
    """Every configuration (``only``: these keys, 'all' first) over the seeds."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    rows = configurations(dispersion_groups(scenario))
    if only is not None:
        rows = [r for r in rows if r[0] in set(only) | {'all'}]
    tasks = [{'row': key, 'seed': int(s), 'duration_s': float(duration_s), 'scenario': scenario,
              'spacecraft': list(spacecraft), 'overrides': o}
             for key, _, o in rows for s in seeds]
    results: dict[str, list] = {key: [] for key, _, _ in rows}
    t0 = time.perf_counter()
    warm_ephemeris(param_files(scenario), duration_s)
    if jobs <= 1:
        for i, t in enumerate(tasks, 1):
            results[t['row']].append(_task(t))
            if progress:
                progress(i, len(tasks), t['row'], results[t['row']][-1])
    else:
        from gw_navigation.evaluation import error_budget as mod  # noqa: PLW0406 - workers import it by name
        ex = ProcessPoolExecutor(jobs, mp_context=mp.get_context('spawn'),
                                 initializer=_die_with_parent)
        try:
            futs = {ex.submit(mod._task, t): t for t in tasks}
            for i, f in enumerate(as_completed(futs), 1):
                t = futs[f]
                results[t['row']].append(f.result())
                if progress:
                    progress(i, len(tasks), t['row'], results[t['row']][-1])
        except BaseException:
            # interrupted (or a task failed): the runs under way are not waited for
            procs = list((getattr(ex, '_processes', None) or {}).values())
            ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.terminate()
            for p in procs:
                p.join(10)
            raise
        ex.shutdown()
    table = []
    for key, label, o in rows:
        runs = sorted(results[key], key=lambda r: r['seed'])
        e_e = np.array([m['e_e_rad'] for r in runs for m in r['spacecraft'].values()], dtype=float)
        e_m = np.array([m['e_m_rad'] for r in runs for m in r['spacecraft'].values()], dtype=float)
        table.append({'key': key, 'label': label, 'overrides': o,
                      'e_e_rad': e_e.mean(axis=0).tolist(), 'e_e_std_rad': e_e.std(axis=0).tolist(),
                      'e_m_rad': e_m.mean(axis=0).tolist(), 'n': int(len(e_e)),
                      'per_seed': runs})
    allr = table[0]['e_e_rad']
    singles = [r for r in table if r['key'] not in ('all', 'none')]
    rss = np.sqrt(np.sum([np.square(r['e_e_rad']) for r in singles], axis=0)).tolist()
    for r in table:
        r['share'] = [x / a if a else None for x, a in zip(r['e_e_rad'], allr)]
    return jsonable({'scenario': scenario, 'seeds': [int(s) for s in seeds],
                     'noise_scaling_groups': noise_scaling_groups(scenario),
                     'duration_s': float(duration_s), 'spacecraft': list(spacecraft),
                     'wall_s': round(time.perf_counter() - t0, 1), 'rows': table,
                     'rss_of_single_sources_rad': rss})


def to_markdown(res: dict) -> str:
    seeds = res['seeds']
    md = [f'# gw-pointing error budget: {res["scenario"]}', '',
          (f'- numeric kernel, {res["duration_s"]:g} s per run, seeds {", ".join(map(str, seeds))}, '
           f'spacecraft {", ".join(s.upper() for s in res["spacecraft"])}: each row the mean over '
           f'{len(seeds) * len(res["spacecraft"])} runs of the mean |estimation error| ē_e per body '
           'axis (statistics after the scenario\'s settling time), and its share of the '
           'all-sources ē_e'),
          '- a source is switched off in the truth only; the flight software keeps its knowledge',
          '- a dispersion group\'s row has every noise source off: its cost alone, without the '
          'noise it would add to (the "all" row has everything together)',
          *([f'- no row of their own (they only scale noise levels, whose rows use the nominal '
             f'level; drawn in "all"): {", ".join(res["noise_scaling_groups"])}']
            if res.get('noise_scaling_groups') else []),
          f'- {res["wall_s"]:.0f} s wall', '',
          '| error source | ē_e x [rad] | ē_e y [rad] | ē_e z [rad] | share of all (x / y / z) |',
          '|---|---|---|---|---|']
    for r in res['rows']:
        share = ' / '.join('—' if s is None else f'{100 * s:.0f} %' for s in r['share'])
        md.append(f'| {r["label"]} | ' + ' | '.join(f'{x:.2e}' for x in r['e_e_rad'])
                  + f' | {share} |')
    md.append('| root-sum-square of the single sources | '
              + ' | '.join(f'{x:.2e}' for x in res['rss_of_single_sources_rad']) + ' | |')
    return '\n'.join(md) + '\n'


def parse(argv):
    ap = cli.parser('error_budget', 'Attitude estimation error per error source (each alone, '
                    'and all together), numeric kernel, over a few seeds.',
                    'Output (DIR): error_budget.json (per configuration the per-seed metrics '
                    'and the means) and error_budget.md (the table).')
    ap.add_argument('--scenario', default='paper_dispersed', help=cli.scenario_help('paper_dispersed'))
    ap.add_argument('--seeds', type=int, default=3, metavar='N', help='seeds 1..N (default 3)')
    ap.add_argument('--duration', type=float, default=4000.0, metavar='S',
                    help='simulated seconds per run (default 4000)')
    ap.add_argument('--spacecraft', default='a', help='spacecraft (default a)')
    ap.add_argument('--jobs', type=int, default=2, metavar='J', help='worker processes (default 2)')
    ap.add_argument('--out', type=Path, metavar='DIR', help='output directory (default runs/error_budget_TIME)')
    a = ap.parse_args(argv)
    if a.seeds < 1 or not a.duration > 0 or a.duration == float('inf') or a.jobs < 1:
        ap.error('--seeds, --duration and --jobs must be positive (and --duration finite)')
    try:
        a.spacecraft = spacecraft_list(a.spacecraft)
    except ValueError as exc:
        ap.error(f'--spacecraft: {exc}')
    if not a.spacecraft:
        ap.error('--spacecraft: a, b and/or c')
    return a


def main(argv=None) -> int:
    from gw_dynamics.framework.params import ConfigError
    from gw_dynamics.framework.process import interruptible
    from gw_dynamics.framework.outdir import OutDirError, prepare_out_dir
    a = parse(sys.argv[1:] if argv is None else argv)
    try:
        groups = dispersion_groups(a.scenario)
        # names and values as run.sh checks them, before hours of runs
        check_config(param_files(a.scenario), {}, a.duration, a.spacecraft)
    except (ConfigError, OSError) as exc:
        print(f'error_budget: configuration error: {exc}', file=sys.stderr)
        return 2
    want = a.out or Path(os.environ.get('GW_REPO', '.')) / 'runs' / \
        f'error_budget_{time.strftime("%Y%m%d-%H%M%S")}'
    made = not Path(want).exists()
    try:        # a new or empty, writable directory, before anything runs
        out = prepare_out_dir(want, 'error_budget')
    except OutDirError as exc:
        print(f'error_budget: {exc}', file=sys.stderr)
        return 2
    n_rows = len(configurations(groups))
    print(f'error_budget: {a.scenario}, {n_rows} configurations x {a.seeds} seeds x '
          f'{a.duration:g} s, {a.jobs} job(s), output {out}', file=sys.stderr, flush=True)

    def progress(i, n, row, r):
        if not a.quiet:
            e = np.mean([m['e_e_rad'] for m in r['spacecraft'].values()], axis=0)
            print(f'error_budget: [{i}/{n}] {row} seed {r["seed"]}: e_e '
                  + ' / '.join(f'{x:.2e}' for x in e) + f' ({r["wall_s"]:.0f} s)',
                  file=sys.stderr, flush=True)
    interruptible()        # SIGINT (whatever was inherited) and SIGTERM: as Ctrl-C
    try:
        res = run_budget(a.scenario, list(range(1, a.seeds + 1)), a.duration, a.spacecraft,
                         a.jobs, progress)
    except KeyboardInterrupt:
        if made:
            try:
                out.rmdir()                  # made empty above: nothing of it is left
            except OSError:
                pass
        print('error_budget: interrupted: nothing written (the budget is written whole, at '
              'its end)', file=sys.stderr)
        return 130
    (out / 'error_budget.json').write_text(json.dumps(res, indent=1) + '\n')
    (out / 'error_budget.md').write_text(to_markdown(res))
    print(to_markdown(res))
    print(f'error_budget: {out / "error_budget.json"}, {out / "error_budget.md"}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())

