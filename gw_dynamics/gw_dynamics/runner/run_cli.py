"""``gw_run``: the command behind ``scripts/run.sh``."""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from gw_dynamics.framework import cli, dispersions, faults, registry
from gw_dynamics.framework.constants import spacecraft_list
from gw_dynamics.framework.params import (ConfigError, get_bool, get_float, get_int, in_world,
                                          load_node_params, parse_override, world_view)
from gw_dynamics.framework.module import RunInfo
from gw_dynamics.framework.simtime import StepClock, s_to_ns
from gw_dynamics.runner import spec as S
from gw_dynamics.framework.outdir import OutDirError, atomic_write_text, prepare_out_dir
from gw_dynamics.runner.join import JoinError
from gw_dynamics.runner.supervisor import (DomainInUse, RunDirInUse, Supervisor, acquire_domain_id,
                                           close_run_bag, own_usage, run_identity)

EPILOG = """\
Output (DIR):
  bag/            rosbag2 directory (metadata.yaml + bag_0.mcap) with every topic of the run
  summary.json    machine-readable results: sim_s, wall_s, real_time_factor, seed, layout,
                  nodes, per-topic published/recorded counts, metrics (estimators, baselines,
                  NEES, control errors, companion loops), links (acquisition), errors
  report/         figures (paper Figs 9-11, estimators, PAA, acquisition timeline), report.md
  logs/           one log per process
At the end the key results (Table 2 rows, NEES, control error, lost messages) are printed.
Parameters: --list-params prints every parameter a node declares (default, unit, range, file).
"""


def parse(argv: list[str]) -> argparse.Namespace:
    ap = cli.parser('run', 'Run a gw-pointing scenario: the three-spacecraft closed loop '
                    '(plant, sensors, navigation, DFACS per spacecraft, link delay, recorder), '
                    'recorded to an MCAP bag.', EPILOG)
    ap.add_argument('--scenario', default='paper',
                    help=cli.scenario_help('paper, the reference paper\'s closed loop, 4000 s'))
    ap.add_argument('--list-params', nargs='?', const='text', choices=('text', 'md'),
                    metavar='md',
                    help='print every declared parameter (default, the value the scenario, '
                    'params files and -p give, unit, allowed values, file, note) and exit; '
                    '"md": a Markdown table (docs/parameters.md)')
    ap.add_argument('--duration', type=float, metavar='S', help='simulated seconds (default: the scenario\'s)')
    ap.add_argument('--seed', type=cli.seed, default=1, metavar='N',
                    help='run seed, 0 to 2^63-1 (default 1)')
    ap.add_argument('--out', type=Path, metavar='DIR', help='output directory (default runs/SCENARIO_TIME_sSEED)')
    ap.add_argument('--layout', choices=('distributed', 'composed', 'spacecraft'),
                    default='spacecraft',
                    help='spacecraft: one process per spacecraft (its four nodes), the link '
                    'delay and the recorder in their own (default: the unit a host carries, '
                    'the fastest); distributed: one process per node (fault isolation: a '
                    'crashed node is named alone); composed: every node in one process on one '
                    'executor')
    ap.add_argument('--realtime', action='store_true',
                    help='pace simulated time to wall time (hardware-in-the-loop style)')
    ap.add_argument('--domain-id', type=cli.domain_id, metavar='ID',
                    help='ROS domain id, 0-232 (default: a free one)')
    ap.add_argument('--timeout', type=float, metavar='S',
                    help='wall-clock seconds a node may wait for an input before the run stops '
                    '(default: run.watchdog_timeout_s of sim.yaml)')
    ap.add_argument('--params-file', action='append', default=[], type=Path, metavar='FILE',
                    help='extra params file(s), loaded after the scenario (may repeat)')
    ap.add_argument('-p', '--param', action='append', default=[], metavar='NAME:=VALUE',
                    help='override one parameter on every node, ROS syntax (may repeat)')
    ap.add_argument('--spacecraft', default=None, help='subset of spacecraft, e.g. a,b (default: the scenario\'s)')
    ap.add_argument('--faults', type=Path, metavar='FILE',
                    help='inject the faults FILE lists (YAML: faults: {NAME: {spacecraft, unit, '
                    'kind, start_s, duration_s, value}}, the block a scenario holds; README, '
                    '"Faults"), in addition to the scenario\'s')
    ap.add_argument('--no-report', action='store_true',
                    help='skip the metrics and the report at the end (scripts/report.sh RUN_DIR '
                    '--recompute makes them later)')
    ap.add_argument('--keep-shards', action='store_true', help='keep the per-node MCAP shards')
    from gw_dynamics.runner.foxglove import add_arguments
    add_arguments(ap)
    ap.add_argument('--hosts', type=Path, metavar='FILE',
                    help='split the run over hosts (YAML: hosts: {NAME: {address, runs: [a | b '
                    '| c | universe], launcher: local | {netns: NAME} | {ssh: HOST} | {ssh: HOST, join: true} | join}}; README, '
                    '"Over several hosts"): each spacecraft process on its host, discovery by '
                    'unicast peers (a Fast DDS profile per host, in the run directory and the bag)')
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    try:
        scen = S.scenario_file(args.scenario)
        files = S.config_files() + [scen] + [p.resolve() for p in args.params_file]
        for f in files:
            if not Path(f).is_file():
                raise ConfigError(f'params file {f} ' + ('is a directory, not a file'
                                  if Path(f).is_dir() else 'does not exist'))
            world_view(f, 'all')                  # every parameter in a known group
        overrides: dict[str, object] = dict(parse_override(s) for s in args.param)
        in_world(overrides, 'all', '-p')
        if args.faults is not None:
            overrides = {**faults.file_overrides(args.faults), **overrides}
        S.check_parameters(files, overrides)      # every name declared, every section a node
        overrides['sim.seed'] = args.seed
        if args.duration is not None:
            overrides['sim.duration_s'] = float(args.duration)
        if args.timeout is not None:
            overrides['run.watchdog_timeout_s'] = float(args.timeout)
        if args.realtime:
            overrides['run.realtime'] = True
        settings = S.scenario_settings(files, overrides)
        sc = spacecraft_list(args.spacecraft) if args.spacecraft else settings['spacecraft']
        if args.list_params:
            from gw_dynamics.runner import param_list
            entries = param_list.reference(files, overrides, list(sc))
            print(param_list.format_text(entries) if args.list_params == 'text' else
                  param_list.format_markdown(entries, 'gw-pointing parameters'), end='')
            return 0
        base = load_node_params(files, '/sc_a/plant', overrides)
        clock = StepClock.from_duration(get_int(base, 'sim.step_ns', min=1),
                                        get_float(base, 'sim.duration_s', positive=True))
        watchdog = get_float(base, 'run.watchdog_timeout_s', 10.0, positive=True)
        startup = get_float(base, 'run.startup_timeout_s', 120.0, positive=True)
        recorded = get_bool(base, 'run.record', True)
        # the truth's dispersed values (what the plants and sensors will draw), for the summary
        # and the bag; a malformed table stops here
        drawn = dispersions.report(files, overrides, sc, args.seed)
        # the fault schedule (truth), without the faults that would never act (said)
        last_step_ns = (clock.n_steps - 1) * clock.step_ns
        injected = faults.report(files, overrides, sc, last_step_ns)
        idle_faults = faults.idle(files, overrides, sc, last_step_ns)
        # every value, as each node will check it: the modules built (not prepared) here
        from gw_dynamics.runner.kernel import Kernel
        Kernel(files, overrides, list(sc), prepare=False)
        # every process's executable installed (lib/<package>), before anything is written
        for role in registry.spacecraft_roles() + registry.run_roles():
            S.executable(role)
        if args.layout != 'distributed':
            S.executable_in('gw_dynamics', 'gw_composed')
        # the schedule's process kills (the supervisor's to carry out) and the restarts
        kills = [f for f in injected if f['unit'] == 'flight_software']
        if kills and args.layout != 'distributed':
            raise ConfigError(
                f'fault {kills[0]["name"]} kills the process of /sc_{kills[0]["spacecraft"]}/'
                f'{kills[0]["node"]}: that needs --layout distributed (one process per node); '
                f'in the {args.layout} layout the flight nodes share their process with the plant')
        run_info = RunInfo(base)
        restart = run_info.restart and recorded and args.layout == 'distributed'
        window_steps = int(round(run_info.restart_window_s / clock.dt_s))
        if run_info.generation:
            raise ConfigError('run.restart_generation is the supervisor\'s to set (a restarted '
                              'node\'s life), not a run\'s')
        plan = None
        if args.hosts is not None:
            from gw_dynamics.runner.hosts import load_plan
            plan = load_plan(args.hosts, list(sc))
            if args.layout == 'composed':
                raise ConfigError('--hosts places each spacecraft\'s process on its host: '
                                  'the composed layout has one process for all')
            if plan.domain_id is not None and args.domain_id is None:
                args.domain_id = plan.domain_id
            if args.foxglove is not None and plan.host_of(None).launcher == 'join':
                raise ConfigError(f'--foxglove: the live view runs on the universe\'s host '
                                  f'({plan.host_of(None).name}), started from here: not on a '
                                  'host that starts its part itself (launcher: join)')
        if args.foxglove is not None:
            from gw_dynamics.runner.foxglove import check_server
            # the port is probed where the bridge listens: here, unless the universe's host
            # is another (its own bridge then says what went wrong)
            local = plan is None or plan.host_of(None).launcher == 'local'
            check_server(args.foxglove_host, args.foxglove, args.foxglove_rate,
                         args.foxglove_backlog, probe_port=local)
    except (ConfigError, ValueError) as exc:
        print(f'gw_run: configuration error: {exc}', file=sys.stderr)
        return 2

    name = settings['name']
    run_dir = args.out or (Path(os.environ.get('GW_REPO', '.')) / 'runs' /
                           f'{name}_{time.strftime("%Y%m%d-%H%M%S")}_s{args.seed}')
    try:
        domain_id, lock_fd = acquire_domain_id(args.domain_id)
    except DomainInUse as exc:
        print(f'gw_run: {exc}', file=sys.stderr)
        return 2
    try:
        # a new or empty, writable directory (not a file, not read-only, a name that fits)
        run_dir = prepare_out_dir(run_dir, 'gw_run')
    except OutDirError as exc:
        if lock_fd is not None:
            os.close(lock_fd)
        print(f'gw_run: {exc}', file=sys.stderr)
        return 2
    overrides['run.dir'] = str(run_dir)
    overrides['run.id'] = run_identity()
    overrides['scenario.spacecraft'] = list(sc)
    sup = None
    try:
        # the run directory's own files, then the processes' logs: a disk that fills here (the
        # out-dir probe is small) is a clear error with nothing started
        specs = S.build_specs(files, overrides, sc, run_dir / '.run' / 'overrides.yaml')
        # what scripts/bag_recover.sh needs if this process is killed before the end
        atomic_write_text(run_dir / '.run' / 'run.json', json.dumps({
            'scenario': name, 'seed': args.seed, 'layout': args.layout, 'step_ns': clock.step_ns,
            'run_id': overrides['run.id'], 'n_steps': clock.n_steps, 'spacecraft': list(sc),
            'param_files': [str(f) for f in files] + [str(run_dir / '.run' / 'overrides.yaml')]},
            indent=1))
        sup = Supervisor(run_dir, specs, layout=args.layout, domain_id=domain_id,
                         n_steps=clock.n_steps, step_ns=clock.step_ns, watchdog_s=watchdog,
                         startup_s=startup, quiet=args.quiet,
                         restartable={s.fqn for s in specs
                                      if s.role in registry.flight_roles()} if restart else set(),
                         restart_window_steps=window_steps,
                         kills=[{'name': f['name'], 'node': f'/sc_{f["spacecraft"]}/{f["node"]}',
                                 'step': -(-s_to_ns(f['start_s']) // clock.step_ns)}
                                for f in kills], hosts=plan)
        sup.start()
    except (OSError, RunDirInUse, JoinError) as exc:
        if lock_fd is not None:
            os.close(lock_fd)
        started = sup is not None and any(c.proc is not None for c in sup.children)
        print(f'gw_run: cannot start the run in {run_dir}: {exc}; '
              f'{"the processes started were stopped" if started else "nothing was started"}',
              file=sys.stderr)
        if getattr(exc, 'interrupted', False):
            return cli.EXIT_INTERRUPTED
        return 2 if isinstance(exc, RunDirInUse) else 1

    print(f'gw_run: scenario {name}, {clock.n_steps} steps of {clock.dt_s} s, seed {args.seed}, '
          f'layout {args.layout}, {len(specs)} nodes, ROS domain {domain_id}, output {run_dir}',
          file=sys.stderr, flush=True)
    for f in idle_faults:
        print(f'gw_run: warning: fault {f["name"]} never acts: {f["reason"]}', file=sys.stderr,
              flush=True)
    viewer = None
    if args.foxglove is not None:
        from gw_dynamics.runner.foxglove import Viewer
        viewer = Viewer(run_dir, sup.env, args.foxglove_host, args.foxglove,
                        args.foxglove_topics, args.foxglove_rate,
                        backlog=args.foxglove_backlog)
        if plan is not None:
            # on the universe's host, with its DDS profile, the way its processes start there
            uni = next(c for c in sup.children if c.host is plan.host_of(None))
            viewer.place(uni.host, uni.env, sup.env)
        viewer.start()
    outcome = sup.run()
    if viewer is not None:
        viewer_report = viewer.stop()
        if viewer_report.get('error'):
            outcome.warnings.append(f'the Foxglove server: {viewer_report["error"]}')

    custom = {'gw_pointing.scenario': name, 'gw_pointing.seed': args.seed,
              'gw_pointing.layout': args.layout, 'gw_pointing.step_ns': clock.step_ns,
              'gw_pointing.run_id': overrides['run.id']}
    meta = {dispersions.META: {'json': json.dumps(drawn, sort_keys=True)}} if any(drawn.values()) else {}
    if injected:
        meta[faults.META] = {'json': json.dumps(injected, sort_keys=True)}
    if plan is not None:
        from gw_dynamics.runner.hosts import META as HOSTS_META
        meta[HOSTS_META] = plan.metadata()
    # a joined host whose files could not be collected keeps its shards: the others' stay
    # here too, so that the bag can be rebuilt with them (bag_recover.sh --force)
    bag = close_run_bag(run_dir, custom, files + [run_dir / '.run' / 'overrides.yaml'], outcome,
                        args.keep_shards or bool(sup.join_problems), meta)

    k_done, wall_first, wall_last = sup.loop_times()
    if outcome.status != 'ok' and recorded and 'error' not in bag:
        # the plants' progress files lag the loop: a run that stopped early says the steps
        # its bag holds whole (every spacecraft's per-step topics), what a report can use
        from gw_dynamics.bag.shards import complete_steps, per_step_topics
        k_done = complete_steps(run_dir / 'bag', clock.step_ns, per_step_topics(sc))
    sim_s = k_done * clock.step_ns / 1e9
    wall_loop = (wall_last - wall_first) if (wall_first and wall_last) else outcome.wall_s
    cpu_self, rss_self = own_usage()
    summary = {
        'status': outcome.status,
        'run_id': overrides['run.id'],       # the bag's too (report.sh checks they match)
        'errors': outcome.errors,
        'warnings': outcome.warnings,
        'scenario': name,
        'scenario_file': str(scen),
        'param_files': [str(f) for f in files] + [str(run_dir / '.run' / 'overrides.yaml')],
        'seed': args.seed,
        'layout': args.layout,
        'realtime': bool(args.realtime),
        'step_ns': clock.step_ns,
        'n_steps': clock.n_steps,
        'steps_done': k_done,
        'sim_s': sim_s,
        'wall_s': round(outcome.wall_s, 3),
        'loop_wall_s': round(wall_loop, 3),
        'real_time_factor': round(sim_s / outcome.wall_s, 3) if outcome.wall_s > 0 else None,
        'loop_real_time_factor': round(sim_s / wall_loop, 3) if wall_loop > 0 else None,
        'cpu_s': round(outcome.cpu_s + cpu_self, 3),
        'peak_rss_kb': max(outcome.peak_rss_kb, rss_self),
        'sum_rss_kb': outcome.sum_rss_kb + rss_self,
        'domain_id': domain_id,
        'spacecraft': sc,
        'nodes': [{'node': s.fqn, 'role': s.role, 'spacecraft': s.sc,
                   'process': next(c.label for c in sup.children if s.fqn in c.fqns),
                   'pid': next(c.proc.pid for c in sup.children if s.fqn in c.fqns)}
                  for s in specs],
        'processes': [{'process': c.label, 'pid': c.proc.pid, 'exit_code': c.exit_code,
                       'signal': c.signal, 'cpu_s': round(c.cpu_s, 3), 'max_rss_kb': c.maxrss_kb,
                       'log': str(c.log.relative_to(run_dir))} for c in sup.children],
        'bag': bag,
        'dispersions': drawn,
        'faults': {'injected': injected, 'restarts': sup.restart_report(),
                   **({'never_acting': idle_faults} if idle_faults else {})},
        'metrics': {},
    }
    if viewer is not None:
        summary['foxglove'] = viewer_report
    if plan is not None:
        summary['hosts'] = plan.describe()
        if sup.join is not None:
            summary['hosts']['joined'] = sup.join.describe()
            for name, code in sup.agent_ssh_exits.items():       # agents started over ssh
                summary['hosts']['joined'].setdefault(name, {})['agent_exit_over_ssh'] = code
        for n in summary['nodes']:
            n['host'] = plan.host_of(n['spacecraft']).name
    summary_path = run_dir / 'summary.json'
    # the run's own record first: an interrupted evaluation loses nothing of the run; written
    # whole or not at all (a full disk leaves no 0-byte summary.json)
    try:
        atomic_write_text(summary_path, json.dumps(summary, indent=1) + '\n')
    except OSError as exc:
        if lock_fd is not None:
            os.close(lock_fd)
        print(f'gw_run: {exc}', file=sys.stderr)
        for e in outcome.errors:
            print(f'  - {e}', file=sys.stderr)
        print(f'gw_run: the shards are in {run_dir / ".shards"} unless the bag was merged '
              f'({run_dir / "bag"}); scripts/bag_recover.sh {run_dir} rebuilds both once there '
              'is room', file=sys.stderr)
        return 1
    if outcome.status == 'ok' and not args.no_report and not recorded:
        print('gw_run: run.record is false: nothing was recorded, so no metrics and no report',
              file=sys.stderr)
    if outcome.status == 'ok' and not args.no_report and recorded:
        # the bag is finished: SIGINT/SIGTERM may stop the metrics and the report again
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, _interrupt)
        saved = False
        try:
            if sup.deferred_signal:      # it came while the bag was being finished: now
                raise KeyboardInterrupt(sup.deferred_signal)
            # tests only (a hook for the signal tests, no effect unless set): hold the
            # process in this phase, so that a signal surely lands in it
            hold_s = float(os.environ.get('GW_TEST_HOLD_BEFORE_METRICS_S') or 0)
            if hold_s > 0:
                time.sleep(hold_s)
            summary['metrics'] = _metrics(run_dir, summary, args.quiet)
            if 'links' in summary['metrics']:
                summary['links'] = summary['metrics'].pop('links')
            if 'faults' in summary['metrics']:
                summary['faults'].update(summary['metrics'].pop('faults'))
            atomic_write_text(summary_path, json.dumps(summary, indent=1) + '\n')
            saved = True
            _report(run_dir, args.quiet)
        except KeyboardInterrupt:
            if saved:       # the metrics are kept (the report may have added report_input)
                try:
                    summary = json.loads(summary_path.read_text())
                except (OSError, ValueError):
                    pass
            else:
                summary['metrics'] = {}
            summary['report'] = 'interrupted'
            try:
                atomic_write_text(summary_path, json.dumps(summary, indent=1) + '\n')
            except OSError as exc:
                print(f'gw_run: {exc}', file=sys.stderr)
            print(f'gw_run: interrupted while computing the {"report" if saved else "metrics and the report"}: '
                  f'the run and its bag are complete ({run_dir / "bag"}); scripts/report.sh '
                  f'{run_dir} makes the report', file=sys.stderr)
            return 130
        except OSError as exc:            # summary.json with the metrics, or the report
            print(f'gw_run: {exc}; the run and its bag are complete ({run_dir / "bag"}): '
                  f'scripts/report.sh {run_dir} --recompute once that is fixed', file=sys.stderr)
            return 1
        finally:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            if lock_fd is not None:
                os.close(lock_fd)
                lock_fd = None
    if lock_fd is not None:
        os.close(lock_fd)

    for w in outcome.warnings:
        print(f'gw_run: warning: {w}', file=sys.stderr)
    if outcome.status == 'ok':
        _print_key_results(summary)        # without metrics (--no-report): the messages
    if outcome.status == 'ok':
        print(f'gw_run: done: {sim_s:.1f} s simulated in {outcome.wall_s:.1f} s '
              f'(real-time factor {summary["real_time_factor"]}x, loop '
              f'{summary["loop_real_time_factor"]}x); {bag.get("message_count", 0)} messages '
              f'in {run_dir / "bag"}', file=sys.stderr)
        return 0
    print(f'gw_run: run {outcome.status}:', file=sys.stderr)
    for e in outcome.errors:
        print(f'  - {e}', file=sys.stderr)
    print(f'gw_run: bag (readable) in {run_dir / "bag"}; logs in {run_dir / "logs"}', file=sys.stderr)
    return 130 if outcome.status == 'interrupted' else 1


def _print_key_results(summary: dict) -> None:
    """The registered 'key_results' lines of the run (Table 2 rows, NEES, control error,
    lost messages) on stdout: what a user looks at first."""
    try:
        lines = registry.hook('key_results')
        for line in (lines(summary) if lines is not None else []):
            print(line)
        sys.stdout.flush()
    except Exception as exc:  # noqa: BLE001 -- the run's record is already complete
        print(f'gw_run: key results not printed: {type(exc).__name__}: {exc}', file=sys.stderr)


def _interrupt(signum, frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _report(run_dir: Path, quiet: bool = False) -> None:
    """Figures and report.md from the bag (the registered 'report' hook); a failure is
    printed, it does not fail the run (scripts/report.sh RUN_DIR redoes it)."""
    try:
        make_report = registry.hook('report')
        if make_report is None:
            print('gw_run: no installed package provides a report', file=sys.stderr)
            return
        rep = make_report(run_dir, quiet=quiet)
        print(f'gw_run: report {rep}', file=sys.stderr)
    except Exception as exc:  # noqa: BLE001
        print(f'gw_run: report failed: {type(exc).__name__}: {exc} (retry: scripts/report.sh '
              f'{run_dir})', file=sys.stderr)


def _metrics(run_dir: Path, summary: dict, quiet: bool = False) -> dict:
    """Metrics computed from the recorded bag (the registered 'metrics' hook); a failure
    there is reported in the summary, it does not fail the run."""
    try:
        run_metrics = registry.hook('metrics')
        if run_metrics is None:
            return {'error': 'no installed package provides the metrics hook'}
        return run_metrics(run_dir, summary, quiet=quiet)
    except Exception as exc:  # noqa: BLE001
        import traceback
        traceback.print_exc()
        return {'error': f'{type(exc).__name__}: {exc}'}


if __name__ == '__main__':
    sys.exit(main())
