"""``gw_replay``: the command behind ``scripts/replay.sh``.

Starts the named flight-software nodes live (the same console scripts and parameter files
as the recorded run, plus what the command line changes) and a player node that feeds them
the bag's recorded inputs on simulated time; records their outputs; then says, per output
topic, whether it is bit-identical to the recording (or where it first differs) and how the
metrics changed.
"""
from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path

import yaml

from gw_dynamics.bag.shards import (BAG_FILE, PARAMS_META, ShardContents, bag_topics, read_bag,
                                    read_metadata)
from gw_dynamics.framework import cli, registry
from gw_dynamics.framework.constants import spacecraft_list
from gw_dynamics.framework.params import (ConfigError, dump_params, get_float, get_int, load_node_params,
                                          parse_override, read_params_file, unflatten,
                                          world_view)
from gw_dynamics.framework.simtime import StepClock
from gw_dynamics.runner import spec as S
from gw_dynamics.framework.outdir import atomic_write_text, prepare_out_dir
from gw_dynamics.runner.supervisor import (DomainInUse, Supervisor, acquire_domain_id, close_run_bag,
                                           own_usage, run_identity)

REPLAYABLE = ('plant', 'sensors', 'navigation', 'dfacs', 'link_delay')
NOT_PLAYED = {'/gw/status', '/rosout', '/parameter_events'}

EPILOG = """\
Output (DIR):
  bag/           rosbag2 bag of the replay: the regenerated outputs of the replayed nodes,
                 the inputs they were fed and every other recorded topic copied unchanged
                 (so scripts/report.sh DIR works on it)
  summary.json   compare: per output topic identical / first difference (step, field,
                 values); metrics (the replay's, as in a run's summary), metrics_recorded (the
                 recording's over the same span) and metric_changes; steps replayed;
                 truncation of the source bag; timing
  logs/          one log per process
A replay that ran is exit 0 whether its outputs are identical or not (summary.json says),
3 when its input was partial: a cut bag, a broken input sequence, recorded inputs that
stop before the run's end (what was replayed is said; summary.json partial_input).
Examples:
  scripts/replay.sh runs/paper/bag --nodes navigation --spacecraft a --out /tmp/rp
  scripts/replay.sh runs/paper --nodes navigation,dfacs -p navigation.mekf.gate_chi2:=25.0 --out /tmp/rp2
"""


class ReplayError(RuntimeError):
    pass


def parse(argv):
    ap = cli.parser('replay', 'Replay a recorded bag into live gw-pointing nodes (open loop: '
                    'the recorded inputs, not the nodes\' outputs, drive them) and compare '
                    'their outputs with the recording.', EPILOG)
    ap.add_argument('bag', type=Path, help='a run directory, its bag/ directory or a .mcap file')
    ap.add_argument('--nodes', required=True,
                    help=f'comma-separated node kinds to run live: {",".join(REPLAYABLE)}')
    ap.add_argument('--spacecraft', default=None,
                    help='spacecraft whose nodes run live, e.g. a,b (default: every recorded one)')
    ap.add_argument('--out', type=Path, required=True, metavar='DIR', help='output directory (new or empty)')
    ap.add_argument('--params-file', action='append', default=[], type=Path, metavar='FILE',
                    help='extra params file(s), loaded after the recorded run\'s (may repeat)')
    ap.add_argument('-p', '--param', action='append', default=[], metavar='NAME:=VALUE',
                    help='override one parameter, ROS syntax (may repeat)')
    ap.add_argument('--duration', type=float, metavar='S', help='replay only the first S simulated seconds')
    ap.add_argument('--realtime', action='store_true', help='pace the replay to wall time')
    ap.add_argument('--window', type=int, default=20, metavar='STEPS',
                    help='how many steps the player may run ahead of the nodes (default 20)')
    ap.add_argument('--baselines', action='store_true',
                    help='also replay the baseline estimators offline in the metrics (slower)')
    ap.add_argument('--no-metrics', action='store_true', help='compare the outputs only')
    ap.add_argument('--timeout', type=float, metavar='S',
                    help='wall-clock seconds a node may wait before the replay stops')
    ap.add_argument('--domain-id', type=cli.domain_id, metavar='ID',
                    help='ROS domain id, 0-232 (default: a free one)')
    ap.add_argument('--keep-shards', action='store_true', help='keep the per-node MCAP shards')
    from gw_dynamics.runner.foxglove import add_arguments
    add_arguments(ap)
    return ap.parse_args(argv)


# ----------------------------------------------------------------------------- the source
def locate_bag(path: Path) -> tuple[Path, Path | None]:
    """(bag path for read_bag, the recorded run's directory if there is one)."""
    path = path.resolve()
    if path.is_dir() and (path / 'bag').is_dir():
        return path / 'bag', path
    if path.is_dir() and (path / BAG_FILE).is_file():
        return path, path.parent if (path.parent / 'summary.json').exists() else None
    if path.is_file() and path.suffix == '.mcap':
        return path, None
    raise ReplayError(f'{path} is not a run directory, a bag directory or an .mcap file')


def recorded_param_files(bag: Path, run_dir: Path | None, into: Path,
                         given: list[Path] = ()) -> list[Path]:
    """The recorded run's parameter files, in load order: from the bag itself (metadata
    written by gw_run), else from the run's summary.json, else (a bag from elsewhere) only
    the files given on the command line."""
    meta = read_metadata(bag, PARAMS_META)
    if meta is not None:
        into.mkdir(parents=True, exist_ok=True)
        files = []
        for i in range(int(meta['count'])):
            name = Path(meta[f'{i}.path']).name
            f = into / f'{i:02d}_{name}'
            f.write_text(meta[f'{i}.text'])
            files.append(f)
        return files
    if run_dir is not None and (run_dir / 'summary.json').exists():
        files = [Path(f) for f in json.loads((run_dir / 'summary.json').read_text()).get('param_files', [])]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise ReplayError(f'the bag carries no parameters and files of its summary are gone: {missing}')
        return files
    if given:
        return []
    rep = ShardContents(bag)
    for _ in read_bag(bag, set(), report=rep):
        pass
    why = f' (the bag is damaged or cut short: {rep.error})' if rep.truncated else ' (not written by gw_run?)'
    raise ReplayError(f'{bag} carries no parameters{why} and has no run summary next to it; '
                      'give the run\'s files with --params-file')


def scan_steps(bag: Path, topics: list[str], step_ns: int) -> tuple[int, ShardContents, list[str]]:
    """How many complete steps (0..n-1, one message each, in order) every topic has, the
    read report, and a description of each topic whose sequence breaks before its end (a
    gap, a repeated or out-of-order step)."""
    rep = ShardContents(bag)
    nxt = {t: 0 for t in topics}
    broken: dict[str, str] = {}
    for topic, log_ns, _ in read_bag(bag, set(topics), report=rep):
        if topic in broken:
            continue
        k = log_ns // step_ns
        if log_ns == nxt[topic] * step_ns:
            nxt[topic] += 1
        else:
            what = 'missing' if k > nxt[topic] else 'repeated or out of order'
            broken[topic] = f'{topic}: step {nxt[topic]} {what} (next message is step {k})'
    return (min(nxt.values()) if nxt else 0), rep, list(broken.values())


# ----------------------------------------------------------------------------- the plan
def module_ports(role: str):
    cls = registry.module_class(role)
    return cls.INPUTS, cls.OUTPUTS


def resolve(topic: str, ns: str) -> str:
    return topic if topic.startswith('/') else f'{ns.rstrip("/")}/{topic}'


def plan(roles: list[str], spacecraft: list[str], recorded: set[str],
         run_spacecraft: list[str] | None = None):
    """Node specs (role, sc) to start, topics to play, per-step outputs to watch, outputs to
    compare. The link-delay node's ports are those of the recorded run's spacecraft
    (``run_spacecraft``), as the node itself declares them."""
    run_sc = set(run_spacecraft or spacecraft)

    def in_run(topic: str) -> bool:
        head = topic.strip('/').split('/', 1)[0]
        return not head.startswith('sc_') or head[3:] in run_sc
    nodes = []
    for role in roles:
        if not registry.roles()[role].per_spacecraft:
            nodes.append((role, None))
        else:
            nodes += [(role, sc) for sc in spacecraft]
    inputs, outputs, monitor = [], [], []
    for role, sc in nodes:
        ins, outs = module_ports(role)
        if sc is None:                  # run-wide (the link delay): the run's spacecraft
            ins = [p for p in ins if in_run(p.topic)]
            outs = [p for p in outs if in_run(p.topic)]
        ns = f'/sc_{sc}' if sc else '/'
        inputs += [resolve(p.topic, ns) for p in ins]
        outputs += [resolve(p.topic, ns) for p in outs]
        monitor += [resolve(p.topic, ns) for p in outs if not p.event]
    made = set(outputs)
    played = sorted({t for t in inputs if t not in made})
    missing = [t for t in played if t not in recorded]
    if missing:
        raise ReplayError(f'the bag lacks the input topics {missing} of the replayed nodes')
    return nodes, played, sorted(set(monitor)), sorted(set(outputs))


def build_specs(nodes) -> list[S.NodeSpec]:
    """The replayed nodes and the player (their ROS arguments: S.set_ros_args)."""
    specs = []
    roles = registry.roles()
    for role, sc in nodes:
        specs.append(S.NodeSpec(role, sc, role, f'/sc_{sc}' if sc else '/', S.executable(role),
                                roles[role].node))
    specs.append(S.NodeSpec('player', None, 'player', '/', S.executable('player'),
                            roles['player'].node))
    return specs


class ReplaySupervisor(Supervisor):
    """Progress is the player's: the steps every replayed node has answered."""

    LABEL = 'gw_replay'

    def __init__(self, *a, played: list[str], **kw):
        super().__init__(*a, **kw)
        self.played = set(played)

    def loop_times(self):
        p = self.progress().get('/player')
        if not p:
            return 0, None, None
        return p['next_step'], p.get('wall_started'), p.get('wall_done')

    def publisher_of(self, topic):
        return '/player' if topic in self.played else super().publisher_of(topic)


# ----------------------------------------------------------------------------- metrics
def flat_numbers(d, prefix=''):
    out = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(flat_numbers(v, f'{prefix}.{k}' if prefix else str(k)))
    elif isinstance(d, (list, tuple)):
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in d) and len(d) <= 8:
            for i, x in enumerate(d):
                out[f'{prefix}[{i}]'] = float(x)
    elif isinstance(d, (int, float)) and not isinstance(d, bool):
        out[prefix] = float(d)
    return out


def metric_changes(before: dict, after: dict, rel_tol: float = 0.0) -> dict:
    """name -> {before, after, delta, relative} for every numeric leaf that differs."""
    fb, fa = flat_numbers(before), flat_numbers(after)
    out = {}
    for k in sorted(set(fb) & set(fa)):
        b, a = fb[k], fa[k]
        if a == b or (math.isnan(a) and math.isnan(b)):
            continue
        rel = (a - b) / abs(b) if b not in (0.0,) and math.isfinite(b) else None
        if rel is not None and abs(rel) <= rel_tol:
            continue
        out[k] = {'before': b, 'after': a, 'delta': a - b, 'relative': rel}
    return out


KEY_METRICS = ('err', 'e_e_rad', 'e_m_rad', 'control.rms_rad', 'nees.mean')


def _key_lines(changes: dict) -> list[str]:
    lines = []
    for k, v in changes.items():
        if not any(f'.{m}' in k for m in KEY_METRICS):
            continue
        rel = f' ({100 * v["relative"]:+.1f} %)' if v['relative'] is not None else ''
        lines.append(f'  {k}: {v["before"]:.6g} -> {v["after"]:.6g}{rel}')
    return lines


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    out = args.out.resolve()
    try:
        existed = out.exists()
    except OSError:                 # a name too long: prepare_out_dir says so
        existed = True
    try:
        # a new or empty, writable directory (not a file, not read-only, a name that fits);
        # removed again if the replay cannot start (OutDirError is a ValueError)
        out = prepare_out_dir(out, 'gw_replay')
        if args.duration is not None and not args.duration > 0:
            raise ReplayError(f'--duration must be > 0, got {args.duration:g}')
        roles = [r.strip() for r in args.nodes.split(',') if r.strip()]
        bad = [r for r in roles if r not in REPLAYABLE]
        if bad or not roles:
            raise ReplayError(f'unknown node kind(s) {bad}; expected some of {", ".join(REPLAYABLE)}')
        user_files = [p.resolve() for p in args.params_file]
        for f in user_files:
            if not f.is_file():
                raise ConfigError(f'params file {f} does not exist')
        # every name the command line sets declared, every section a node (a misspelt one
        # would be ignored, and the replay would report 'identical' for a change not made)
        user = dict(parse_override(s) for s in args.param)
        S.check_parameters(user_files, user)
        bag, src_run = locate_bag(args.bag)
        files = recorded_param_files(bag, src_run, out / '.run' / 'recorded_params', args.params_file)
        files += [p.resolve() for p in args.params_file]
        for f in files:
            if not Path(f).is_file():
                raise ConfigError(f'params file {f} does not exist')
            world_view(f, 'all')                  # readable, every parameter in a known group
        base = load_node_params(files, '/sc_a/plant', {})
        step_ns = get_int(base, 'sim.step_ns', min=1)
        clock0 = StepClock.from_duration(step_ns, get_float(base, 'sim.duration_s', positive=True))
        recorded_sc = S.scenario_settings(files)['spacecraft']
        lp = load_node_params(files, '/launcher', {})
        recorded_sc = lp.get('scenario', {}).get('spacecraft', recorded_sc)
        sc = spacecraft_list(args.spacecraft) if args.spacecraft else list(recorded_sc)
        for s in sc:
            if s not in recorded_sc:
                raise ReplayError(f'spacecraft {s!r} is not in the recording (it has {recorded_sc})')
        # every value, as the replayed nodes will check it (the modules built, not prepared)
        from gw_dynamics.runner.kernel import Kernel
        Kernel(files, user, list(sc), prepare=False)
        topics = bag_topics(bag)
        nodes, played, monitor, outputs = plan(roles, sc, set(topics), list(recorded_sc))
        if not played:
            raise ReplayError('the named nodes make all of their own inputs: nothing to play '
                              '(that is a run: scripts/run.sh)')
        n_avail, rep, breaks = scan_steps(bag, played, step_ns)
        if args.foxglove is not None:
            from gw_dynamics.runner.foxglove import check_server
            check_server(args.foxglove_host, args.foxglove, args.foxglove_rate, args.foxglove_backlog)
    except (ReplayError, ConfigError, ValueError, KeyError, OSError) as exc:
        print(f'gw_replay: {exc}', file=sys.stderr)
        if not existed and out.is_dir():
            shutil.rmtree(out, ignore_errors=True)      # what this call made of it
        return 2

    n = min(n_avail, clock0.n_steps)
    notes = []
    if rep.truncated:
        notes.append(f'the bag is damaged or cut short ({rep.error}); replaying its complete steps: '
                     f'{n} complete steps ({n * step_ns / 1e9:.1f} s) of {clock0.n_steps}')
    elif n < clock0.n_steps:
        notes.append(f'the recorded inputs stop after {n} complete steps of {clock0.n_steps}')
    for b in breaks:
        notes.append(f'input sequence broken: {b}; replaying the steps before it')
    if args.duration is not None:
        n = min(n, StepClock.from_duration(step_ns, args.duration).n_steps)
    if n <= 1:
        why = f' (the bag is damaged or cut short: {rep.error})' if rep.truncated else ''
        print(f'gw_replay: {bag} holds no complete step of the inputs {played}{why}', file=sys.stderr)
        return 2
    for line in notes:
        print(f'gw_replay: {line}', file=sys.stderr)

    passthrough = sorted(t for t in topics if t not in NOT_PLAYED and t not in set(outputs)
                         and t not in set(played))
    flat = {'run.dir': str(out), 'run.record': True, 'run.id': run_identity(),
            'replay.bag': str(bag), 'replay.topics': played, 'replay.monitor': monitor,
            'replay.window_steps': int(args.window)}
    if passthrough:
        flat['replay.passthrough'] = passthrough
    if n != clock0.n_steps:
        flat['sim.duration_s'] = n * step_ns / 1e9
    if args.timeout is not None:
        flat['run.watchdog_timeout_s'] = float(args.timeout)
    flat['run.realtime'] = bool(args.realtime)
    flat.update(user)
    overrides_file = out / '.run' / 'replay_overrides.yaml'
    specs = build_specs(nodes)
    flat['run.start_gate'] = [s.fqn for s in specs]
    overrides_file.parent.mkdir(parents=True, exist_ok=True)
    overrides_file.write_text('# Written by gw_replay: loaded after the recorded run\'s files.\n'
                              + dump_params({'/**': {'ros__parameters': unflatten(flat)}},
                                            sort_keys=True))
    try:
        read_params_file(overrides_file)
        S.set_ros_args(specs, list(files) + [overrides_file], overrides_file.parent / 'params')
        player_params = load_node_params(files + [overrides_file], '/player', {})
        clock = StepClock.from_duration(step_ns, get_float(player_params, 'sim.duration_s'))
        watchdog = get_float(player_params, 'run.watchdog_timeout_s', 10.0, positive=True)
        startup = get_float(player_params, 'run.startup_timeout_s', 120.0, positive=True)
    except (ConfigError, ValueError) as exc:
        print(f'gw_replay: configuration error: {exc}', file=sys.stderr)
        return 2
    if clock.n_steps != n:
        print(f'gw_replay: internal error: {clock.n_steps} steps planned, {n} expected', file=sys.stderr)
        return 2

    try:
        domain_id, lock_fd = acquire_domain_id(args.domain_id)
    except DomainInUse as exc:
        print(f'gw_replay: {exc}', file=sys.stderr)
        return 2
    sup = ReplaySupervisor(out, specs, layout='distributed', domain_id=domain_id, n_steps=n,
                           step_ns=step_ns, watchdog_s=watchdog, startup_s=startup,
                           quiet=args.quiet, played=played)

    print(f'gw_replay: {bag} -> {out}: {", ".join(s.fqn for s in specs[:-1])} live, '
          f'{len(played)} topics played, {n} steps of {step_ns / 1e9} s, ROS domain {domain_id}',
          file=sys.stderr, flush=True)
    viewer = None
    if args.foxglove is not None:
        from gw_dynamics.runner.foxglove import Viewer
        sup.start()
        viewer = Viewer(out, sup.env, args.foxglove_host, args.foxglove, args.foxglove_topics,
                        args.foxglove_rate, label='gw_replay', backlog=args.foxglove_backlog)
        viewer.start()
    outcome = sup.run()
    viewer_report = viewer.stop() if viewer is not None else None
    if viewer_report and viewer_report.get('error'):
        outcome.warnings.append(f'the Foxglove server: {viewer_report["error"]}')

    custom = {'gw_pointing.replay_of': str(bag), 'gw_pointing.step_ns': step_ns,
              'gw_pointing.run_id': flat['run.id']}
    bag_info = close_run_bag(out, custom, files + [overrides_file], outcome, args.keep_shards)

    k_done, t_first, t_last = sup.loop_times()
    cpu_self, rss_self = own_usage()
    summary = {
        'status': outcome.status, 'run_id': flat['run.id'], 'errors': outcome.errors,
        'warnings': outcome.warnings, 'kind': 'replay',
        'scenario': f'replay of {lp.get("scenario", {}).get("name", "a run")} ({",".join(roles)})',
        'seed': base.get('sim', {}).get('seed'), 'layout': 'replay',
        'source_bag': str(bag), 'source_run': str(src_run) if src_run else None,
        'source_truncated': rep.truncated, 'source_error': rep.error, 'notes': notes,
        'partial_input': bool(notes),
        'nodes': [s.fqn for s in specs[:-1]], 'played_topics': played,
        'passthrough_topics': passthrough, 'overrides': {k: v for k, v in user.items()},
        'param_files': [str(f) for f in files] + [str(overrides_file)],
        'step_ns': step_ns, 'n_steps': n, 'steps_done': k_done, 'sim_s': k_done * step_ns / 1e9,
        'recorded_n_steps': clock0.n_steps, 'spacecraft': list(recorded_sc),
        'replayed_spacecraft': sc,
        'wall_s': round(outcome.wall_s, 3),
        'loop_wall_s': round(t_last - t_first, 3) if (t_first and t_last) else None,
        'real_time_factor': round(k_done * step_ns / 1e9 / outcome.wall_s, 3) if outcome.wall_s else None,
        'cpu_s': round(outcome.cpu_s + cpu_self, 3), 'peak_rss_kb': max(outcome.peak_rss_kb, rss_self),
        'sum_rss_kb': outcome.sum_rss_kb + rss_self,
        'bag': bag_info, 'compare': {}, 'identical': None, 'metrics': {},
        'faults': {'injected': _injected_faults(bag)},
    }
    if viewer_report is not None:
        summary['foxglove'] = viewer_report
    if outcome.status == 'ok':
        from gw_dynamics.bag.diff import compare_bags
        complete = not rep.truncated and n_avail >= clock0.n_steps and not _recovered(bag)
        diffs = compare_bags(bag, out / 'bag', outputs, n * step_ns, reference_complete=complete)
        summary['compare'] = {t: d.as_dict() for t, d in diffs.items()}
        summary['identical'] = all(d.identical for d in diffs.values())
        for d in diffs.values():
            print(f'gw_replay: {d.line()}', file=sys.stderr)
        if not args.no_metrics:
            m = _metrics(bag, out, summary, n, args.baselines, args.quiet)
            summary['metrics'] = m.get('after', m)          # the replay's, as a run's summary
            summary['metrics_recorded'] = m.get('before', {})
            summary['metric_changes'] = ch = m.get('changes', {})
            if 'links' in summary['metrics']:
                summary['links'] = summary['metrics'].pop('links')
            if 'faults' in summary['metrics']:
                summary['faults'] = dict(summary.get('faults') or {}, **summary['metrics'].pop('faults'))
            if ch:
                print(f'gw_replay: metrics changed ({len(ch)} values; all in summary.json):',
                      file=sys.stderr)
                for line in _key_lines(ch)[:40]:
                    print(line, file=sys.stderr)
            elif 'error' not in m:
                print('gw_replay: metrics unchanged', file=sys.stderr)
    try:
        atomic_write_text(out / 'summary.json', json.dumps(summary, indent=1) + '\n')
    except OSError as exc:
        print(f'gw_replay: {exc}', file=sys.stderr)
        return 1
    finally:
        if lock_fd is not None:
            import os
            os.close(lock_fd)
    for w in outcome.warnings:
        print(f'gw_replay: warning: {w}', file=sys.stderr)
    if outcome.status == 'ok':
        print(f'gw_replay: done: {summary["sim_s"]:.1f} s replayed in {outcome.wall_s:.1f} s; '
              f'outputs {"identical" if summary["identical"] else "DIFFERENT"}; {out / "summary.json"}'
              + ('; from partial input (above)' if notes else ''), file=sys.stderr)
        # a replay of a cut, broken or short recording is a partial result (exit 3)
        return cli.EXIT_PARTIAL if notes else 0
    print(f'gw_replay: replay {outcome.status}:', file=sys.stderr)
    for e in outcome.errors:
        print(f'  - {e}', file=sys.stderr)
    return 130 if outcome.status == 'interrupted' else 1


def _recovered(bag: Path) -> bool:
    """Whether a bag was recovered from a killed run's shards (scripts/bag_recover.sh):
    from its metadata.yaml, or the ``rosbag2`` metadata record of a bare ``.mcap``; a bag
    with neither counts as recovered (incomplete)."""
    meta = bag / 'metadata.yaml' if bag.is_dir() else None
    if meta is not None and meta.exists():
        text = meta.read_text()
    else:
        rec = read_metadata(bag, 'rosbag2')
        if rec is None or 'serialized_metadata' not in rec:
            return True
        text = rec['serialized_metadata']
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    return (info.get('custom_data') or {}).get('gw_pointing.recovered') == 'true'


def _injected_faults(bag: Path) -> list:
    """The fault schedule the replayed run's truth applied (its bag's metadata; the replay
    feeds the frames that carry the faults): what the replayed FDIR's events are matched
    with."""
    import json

    from gw_dynamics.framework.faults import META
    try:
        rec = read_metadata(bag, META)
        return json.loads(rec['json']) if rec else []
    except (OSError, ValueError, KeyError):
        return []


def _metrics(src_bag: Path, out: Path, summary: dict, n: int, baselines: bool,
             quiet: bool = False) -> dict:
    """The metrics of the replayed span, from the recording and from the replay (same
    functions as gw_run's), and what changed."""
    try:
        run_metrics = registry.hook('metrics')
        if run_metrics is None:
            return {'error': 'no installed package provides the metrics hook'}
        base = dict(summary, sim_s=n * summary['step_ns'] / 1e9)
        before = run_metrics(out, base, baselines=baselines, loops=False, max_steps=n, bag=src_bag,
                             quiet=quiet)
        after = run_metrics(out, base, baselines=baselines, loops=False, max_steps=n,
                            quiet=quiet)
        return {'before': before, 'after': after, 'changes': metric_changes(before, after)}
    except Exception as exc:  # noqa: BLE001 - the comparison stands without the metrics
        import traceback
        traceback.print_exc()
        return {'error': f'{type(exc).__name__}: {exc}'}


if __name__ == '__main__':
    sys.exit(main())
