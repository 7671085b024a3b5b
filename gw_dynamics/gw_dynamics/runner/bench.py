"""``scripts/bench.sh``: the real-time factor, CPU time and memory of one scenario run in
each layout:

- ``spacecraft``: one process per spacecraft, the link delay and the recorder in their own
  (``scripts/run.sh``'s default layout);
- ``distributed``: one process per node (``scripts/run.sh --layout distributed``);
- ``composed``: every node in one process on one executor (``scripts/run.sh --layout composed``);
- ``kernel``: the numeric kernel without middleware (:class:`gw_dynamics.runner.kernel.Kernel`, run
  in a fresh interpreter so its CPU time and peak RSS are its own).

The ROS layouts are run through ``scripts/run.sh --no-report --quiet`` in a temporary
directory; their numbers are those of the run's ``summary.json`` (``real_time_factor`` counts
the whole run, node start-up and bag merge included; ``loop_real_time_factor`` only the
stepping, from the first plant step to the last). The kernel's "loop" is ``run_loop``; its
"total" adds the imports and the construction (parameters, ephemeris, modules). The kernel records nothing
(no serialisation, no bag), the ROS layouts record every topic: the difference between
``kernel`` and ``composed`` is middleware *and* recording.

With ``--null`` the ROS layouts run once more with ``run.null_modules`` (every module answers
with default records, no numeric work): ``null_distributed`` / ``null_composed`` are the
ceiling the middleware, the lockstep and the recording leave, whatever the models cost.

With ``--baseline REV`` the kernel of git revision REV runs beside the working tree's:
REV is exported (``git archive``) into ``.cache/baseline/<sha>/`` and set up there by its own
``scripts/bootstrap.sh`` (once: its venv from the shared uv cache, its colcon build, its
numba cache), then the two kernels run alternately (``--repeat`` rounds, the first in each
round swapped from one round to the next), each in a fresh interpreter started from its own
tree's ``scripts/env.sh`` in an environment cleared of this tree's, after one short warm-up
run each. The ratio of their loop real-time factors (this tree / REV, median over the
rounds, and per round) is printed: a speed-up measured side by side in one run, as the
machine's speed drifts from hour to hour. ``--baseline-dir DIR`` does the same with a tree
that is already set up.

With ``--no-split`` unset the kernel also reports the time spent in each module role (the
modules' ``step`` methods wrapped with a timer on the instances; about two clock reads per
module call, well under 0.1 % of a step).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gw_dynamics.framework import cli
from gw_dynamics.framework.constants import spacecraft_list

LAYOUTS = ('distributed', 'composed', 'spacecraft', 'kernel')
ROS_LAYOUTS = ('distributed', 'composed', 'spacecraft')
DEFAULT_LAYOUTS = ('spacecraft', 'distributed', 'composed', 'kernel')
DEFAULT_DURATION_S = 200.0
ROLES = ('plant', 'sensors', 'navigation', 'dfacs', 'link_delay')


def parse(argv: list[str]) -> argparse.Namespace:
    ap = cli.parser('bench', 'Real-time factor, CPU time and peak memory of one scenario in the '
                    'ROS 2 layouts (one process per spacecraft, per node, one for all) and in '
                    'the middleware-free numeric kernel. The table (or --json) goes to stdout.',
                    'scripts/bench.sh --mcap-writer [--help]: the MCAP writer benchmark instead.\n'
                    'Here exit status 1 means: a layout did not run to the end (the table says which).')
    ap.add_argument('--duration', type=float, default=DEFAULT_DURATION_S, metavar='S',
                    help=f'simulated seconds per layout (default {DEFAULT_DURATION_S:g})')
    ap.add_argument('--json', nargs='?', const='-', default=None, metavar='FILE',
                    help='print the results as one JSON line instead of the table (or, with '
                    'FILE, write them there as well)')
    ap.add_argument('--layouts', default=','.join(DEFAULT_LAYOUTS),
                    help='comma-separated subset of ' + ','.join(LAYOUTS) + ' (default: '
                    + ','.join(DEFAULT_LAYOUTS) + '; spacecraft: one process per spacecraft)')
    ap.add_argument('--spacecraft', default=None,
                    help="subset of spacecraft, e.g. a,b (default: the scenario's)")
    ap.add_argument('--scenario', default='paper', help=cli.scenario_help('paper'))
    ap.add_argument('--seed', type=cli.seed, default=1, metavar='N', help='run seed (default 1)')
    ap.add_argument('--keep', type=Path, metavar='DIR',
                    help='keep the ROS runs in DIR/LAYOUT (default: a temporary directory, removed)')
    ap.add_argument('--no-split', action='store_true',
                    help='do not time the kernel per module role')
    ap.add_argument('--baseline', metavar='REV',
                    help='also run the kernel of git revision REV (exported and set up in '
                    '.cache/baseline/SHA the first time), alternating with this tree\'s, and '
                    'print the ratio of their real-time factors')
    ap.add_argument('--baseline-dir', type=Path, metavar='DIR',
                    help='as --baseline, with a gw-pointing tree already set up in DIR')
    ap.add_argument('--repeat', type=int, default=3, metavar='N',
                    help='alternating rounds of the baseline comparison (default 3)')
    ap.add_argument('--null', action='store_true',
                    help='also run the ROS layouts with run.null_modules (modules answer with '
                    'default records): the ceiling of middleware, lockstep and recording')
    a = ap.parse_args(argv)
    a.layouts = [x.strip() for x in a.layouts.split(',') if x.strip()]
    bad = [x for x in a.layouts if x not in LAYOUTS]
    if bad or not a.layouts:
        ap.error(f'--layouts: unknown {bad}; expected a subset of {",".join(LAYOUTS)}')
    if a.duration <= 0:
        ap.error('--duration must be > 0')
    if a.baseline and a.baseline_dir:
        ap.error('--baseline and --baseline-dir exclude each other')
    if a.repeat < 1:
        ap.error('--repeat must be >= 1')
    if a.baseline_dir is not None:
        a.baseline_dir = a.baseline_dir.resolve()
        if not (a.baseline_dir / 'scripts' / 'env.sh').is_file():
            ap.error(f'--baseline-dir: {a.baseline_dir} is not a gw-pointing tree '
                     '(no scripts/env.sh)')
    try:
        a.spacecraft = spacecraft_list(a.spacecraft) if a.spacecraft else None
    except ValueError as exc:
        ap.error(f'--spacecraft: {exc}')
    return a


# ------------------------------------------------------------------------------ machine
def cpu_model() -> str:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.lower().startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {'nproc': usable, 'cpu_count': os.cpu_count(), 'cpu_model': cpu_model(),
            'python': platform.python_version(), 'platform': platform.platform(),
            'loadavg_at_start': load}


def repo_dir() -> Path:
    env = os.environ.get('GW_REPO')
    if env and (Path(env) / 'scripts' / 'run.sh').is_file():
        return Path(env)
    for p in Path(__file__).resolve().parents:
        if (p / 'scripts' / 'run.sh').is_file():
            return p
    raise FileNotFoundError('scripts/run.sh not found (source scripts/env.sh, or set GW_REPO)')


# ------------------------------------------------------------------------------ results
def _sum_lost(lost) -> int | None:
    if lost is None:
        return None
    return int(sum(int(v) for v in lost.values()))


def ros_result(summary: dict, outer_wall_s: float | None = None) -> dict:
    """The benchmark numbers of one ROS run from its ``summary.json``."""
    bag = summary.get('bag') or {}
    procs = summary.get('processes') or []
    sim_s = summary.get('sim_s')
    return {
        'layout': summary.get('layout'),
        'status': summary.get('status'),
        'errors': summary.get('errors', []),
        'sim_s': sim_s,
        'n_steps': summary.get('n_steps'),
        'steps_done': summary.get('steps_done'),
        'rtf': summary.get('real_time_factor'),
        'loop_rtf': summary.get('loop_real_time_factor'),
        'wall_s': summary.get('wall_s'),
        'loop_wall_s': summary.get('loop_wall_s'),
        'outer_wall_s': None if outer_wall_s is None else round(outer_wall_s, 3),
        'cpu_s': summary.get('cpu_s'),
        'peak_rss_kb': summary.get('peak_rss_kb'),
        'sum_rss_kb': int(sum(int(p.get('max_rss_kb') or 0) for p in procs)) if procs else None,
        'processes': len(procs),
        'message_count': bag.get('message_count'),
        'lost_messages': _sum_lost(bag.get('lost')),
        'lost_topics': dict(bag.get('lost') or {}),
    }


def kernel_result(sim_s: float, n_steps: int, setup_s: float, loop_wall_s: float,
                  cpu_s: float, peak_rss_kb: int, split_s: dict | None = None) -> dict:
    wall = setup_s + loop_wall_s
    out = {
        'layout': 'kernel', 'status': 'ok', 'errors': [],
        'sim_s': sim_s, 'n_steps': n_steps, 'steps_done': n_steps,
        'rtf': round(sim_s / wall, 3) if wall > 0 else None,
        'loop_rtf': round(sim_s / loop_wall_s, 3) if loop_wall_s > 0 else None,
        'wall_s': round(wall, 3), 'loop_wall_s': round(loop_wall_s, 3),
        'setup_s': round(setup_s, 3), 'outer_wall_s': None,
        'cpu_s': round(cpu_s, 3), 'peak_rss_kb': int(peak_rss_kb), 'sum_rss_kb': int(peak_rss_kb),
        'processes': 1, 'message_count': None, 'lost_messages': 0, 'lost_topics': {},
    }
    if split_s:
        other = max(0.0, loop_wall_s - sum(split_s.values()))
        sp = dict(split_s, kernel_loop=other)
        out['step_split'] = {
            r: {'s': round(v, 4),
                'us_per_step': round(1e6 * v / n_steps, 2) if n_steps else None,
                'fraction': round(v / loop_wall_s, 4) if loop_wall_s > 0 else None}
            for r, v in sp.items()}
    return out


def assemble(results: dict[str, dict], duration_s: float, machine: dict, *,
             scenario: str = 'paper', seed: int = 1, spacecraft=None) -> dict:
    """The JSON object of a benchmark from the per-layout results (``ros_result`` /
    ``kernel_result``)."""
    def get(layout, key):
        r = results.get(layout)
        return None if r is None else r.get(key)
    out = {
        'distributed_rtf': get('distributed', 'rtf'),
        'distributed_loop_rtf': get('distributed', 'loop_rtf'),
        'composed_rtf': get('composed', 'rtf'),
        'composed_loop_rtf': get('composed', 'loop_rtf'),
        'kernel_rtf': get('kernel', 'loop_rtf'),
        'kernel_total_rtf': get('kernel', 'rtf'),
        'spacecraft_rtf': get('spacecraft', 'rtf'),
        'spacecraft_loop_rtf': get('spacecraft', 'loop_rtf'),
        'null_distributed_loop_rtf': get('null_distributed', 'loop_rtf'),
        'null_composed_loop_rtf': get('null_composed', 'loop_rtf'),
        'null_spacecraft_loop_rtf': get('null_spacecraft', 'loop_rtf'),
        'wall_s': {k: v['wall_s'] for k, v in results.items()},
        'loop_wall_s': {k: v['loop_wall_s'] for k, v in results.items()},
        'cpu_s': {k: v['cpu_s'] for k, v in results.items()},
        'peak_rss_kb': {k: v['peak_rss_kb'] for k, v in results.items()},
        'sum_rss_kb': {k: v.get('sum_rss_kb') for k, v in results.items()},
        'lost_messages': {k: v.get('lost_messages') for k, v in results.items()},
        'status': {k: v.get('status') for k, v in results.items()},
        'duration_s': duration_s,
        'scenario': scenario,
        'seed': seed,
        'spacecraft': list(spacecraft) if spacecraft else None,
        'machine': machine,
        'layouts': results,
    }
    ratios = layout_ratios(results)
    if ratios:
        out['wall_over_kernel'] = ratios
    if 'kernel' in results and results['kernel'].get('step_split'):
        out['kernel_step_split'] = results['kernel']['step_split']
    return out


def _f(x, spec: str) -> str:
    if x is None:
        return '—'
    try:
        return format(x, spec)
    except (TypeError, ValueError):
        return str(x)


def format_table(report: dict) -> str:
    """Plain-text table of a benchmark (``assemble``'s object)."""
    res = report.get('layouts', {})
    head = ('layout', 'status', 'RTF total', 'RTF loop', 'wall [s]', 'loop [s]', 'CPU [s]',
            'CPU/wall', 'peak RSS [MB]', 'sum RSS [MB]', 'procs', 'lost msgs')
    rows = []
    for name in [n for n in LAYOUTS if n in res] + [n for n in res if n not in LAYOUTS]:
        r = res[name]
        cpu, wall = r.get('cpu_s'), r.get('wall_s')
        rows.append((name, str(r.get('status')), _f(r.get('rtf'), '.2f'), _f(r.get('loop_rtf'), '.2f'),
                     _f(wall, '.1f'), _f(r.get('loop_wall_s'), '.1f'), _f(cpu, '.1f'),
                     _f(cpu / wall if cpu is not None and wall else None, '.2f'),
                     _f(r['peak_rss_kb'] / 1024 if r.get('peak_rss_kb') is not None else None, '.0f'),
                     _f(r['sum_rss_kb'] / 1024 if r.get('sum_rss_kb') is not None else None, '.0f'),
                     str(r.get('processes', '—')), _f(r.get('lost_messages'), 'd')))
    w = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h) for i, h in enumerate(head)]

    def line(cells):
        return '  '.join(c.rjust(w[i]) if i >= 2 else c.ljust(w[i]) for i, c in enumerate(cells))
    m = report.get('machine') or {}
    sc = report.get('spacecraft')
    out = [(f'gw-pointing benchmark: scenario {report.get("scenario")}, '
            f'{report.get("duration_s"):g} s simulated, seed {report.get("seed")}, '
            f'spacecraft {",".join(sc) if sc else "(scenario default)"}'),
           (f'machine: {m.get("nproc")} CPU(s) usable, {m.get("cpu_model")}, load average '
            f'at start {m.get("loadavg_at_start")}, at end {m.get("loadavg_at_end")}'), '',
           line(head), line(['-' * x for x in w])]
    out += [line(r) for r in rows]
    split = report.get('kernel_step_split')
    if split:
        out += ['', 'kernel time per step by module role (all spacecraft):']
        for role, v in split.items():
            out.append(f'  {role:<12} {_f(v.get("us_per_step"), "10.1f")} us/step  '
                       f'{_f(100 * v["fraction"] if v.get("fraction") is not None else None, "5.1f")} %')
    ratios = report.get('wall_over_kernel')
    if ratios:
        out += ['', 'wall time over the kernel\'s (total / loop): ' + '; '.join(
            f'{n} {_f(v["total"], ".2f")}x / {_f(v["loop"], ".2f")}x' for n, v in ratios.items())]
    if report.get('baseline'):
        out += format_comparison(report['baseline'])
    errs = [(n, e) for n, r in res.items() for e in r.get('errors', [])]
    if errs:
        out += ['', 'errors:'] + [f'  {n}: {e}' for n, e in errs]
    out.append('')
    out.append('RTF total: simulated s / wall s of the whole run (start-up, bag merge; kernel: '
               'construction); RTF loop: of the stepping only.')
    return '\n'.join(out)


# ------------------------------------------------------------------------------ runs
def run_ros_layout(layout: str, duration_s: float, scenario: str, seed: int,
                   spacecraft: list[str] | None, out_dir: Path, null: bool = False) -> dict:
    cmd = [str(repo_dir() / 'scripts' / 'run.sh'), '--no-report', '--quiet', '--out', str(out_dir),
           '--duration', repr(float(duration_s)), '--layout', layout, '--scenario', scenario,
           '--seed', str(seed)]
    label = f'null_{layout}' if null else layout
    if null:
        cmd += ['-p', 'run.null_modules:=true']
    if spacecraft:
        cmd += ['--spacecraft', ','.join(spacecraft)]
    env = dict(os.environ)
    if env.get('GW_REPO'):                      # bench.sh has run the bootstrap already
        env.setdefault('GW_SKIP_BOOTSTRAP', '1')
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, check=False, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    outer = time.perf_counter() - t0
    summ = out_dir / 'summary.json'
    if not summ.is_file():
        tail = '\n'.join(proc.stdout.splitlines()[-15:])
        return {'layout': label, 'status': 'failed', 'sim_s': None, 'rtf': None, 'loop_rtf': None,
                'wall_s': None, 'loop_wall_s': None, 'cpu_s': None, 'peak_rss_kb': None,
                'outer_wall_s': round(outer, 3), 'lost_messages': None,
                'errors': [f'scripts/run.sh exited {proc.returncode} without a summary: {tail}']}
    r = ros_result(json.loads(summ.read_text()), outer)
    if proc.returncode != 0 and r['status'] == 'ok':
        r['status'] = f'exit {proc.returncode}'
    r['layout'] = label
    return r


def _kernel_child(scenario: str, duration_s: float, seed: int, spacecraft, split: bool) -> dict:
    """Runs in a fresh interpreter (spawn): the kernel's own CPU time and peak RSS."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    from gw_dynamics.runner.kernel import Kernel
    from gw_dynamics.runner.spec import config_files, scenario_file, scenario_settings
    files = config_files() + [scenario_file(scenario)]
    sc = list(spacecraft) if spacecraft else scenario_settings(files)['spacecraft']
    k = Kernel(files, {'sim.duration_s': float(duration_s), 'sim.seed': int(seed)}, sc)
    acc = {r: 0.0 for r in ROLES} if split else None
    if split:
        _instrument(k, acc)
    setup = time.perf_counter() - t0
    res = k.run_loop()
    cpu = time.process_time() - c0
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return kernel_result(res.n_steps * k.run.clock.dt_s, res.n_steps, setup, res.wall_s, cpu,
                         ru.ru_maxrss, acc)


def _instrument(k, acc: dict) -> None:
    """Wrap the step methods of the kernel's module instances with timers (the classes and
    kernel.py are untouched)."""
    pc = time.perf_counter

    def wrap(obj, meth, role):
        f = getattr(obj, meth)

        def timed(*a, **kw):
            t = pc()
            r = f(*a, **kw)
            acc[role] += pc() - t
            return r
        setattr(obj, meth, timed)
    for mods in k.mods.values():
        for role, mod in mods.items():
            wrap(mod, 'step', role)
    wrap(k.link, 'step', 'link_delay')


def run_kernel(duration_s: float, scenario: str, seed: int, spacecraft, split: bool) -> dict:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from gw_dynamics.runner import bench  # noqa: PLW0406 - not __main__: the child imports it by name
    with ProcessPoolExecutor(1, mp_context=mp.get_context('spawn')) as ex:
        return ex.submit(bench._kernel_child, scenario, duration_s, seed, spacecraft,
                         split).result()


# ------------------------------------------------------------------------------ baseline
# The kernel run of one tree, in a fresh interpreter of that tree's environment. It uses only
# the kernel's long-standing interface (Kernel, run_loop, spec.config_files/scenario_file/
# scenario_settings), so it runs against earlier revisions as well.
DRIVER = r"""
import json, resource, sys, time
c0, t0 = time.process_time(), time.perf_counter()
from gw_dynamics.runner.kernel import Kernel
from gw_dynamics.runner.spec import config_files, scenario_file, scenario_settings
scenario, duration_s, seed, sc = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
files = config_files() + [scenario_file(scenario)]
sc = sc.split(',') if sc else scenario_settings(files)['spacecraft']
k = Kernel(files, {'sim.duration_s': duration_s, 'sim.seed': seed}, sc)
setup = time.perf_counter() - t0
res = k.run_loop()
print('GW_BENCH_RESULT ' + json.dumps({
    'sim_s': res.n_steps * k.run.clock.dt_s, 'n_steps': res.n_steps, 'setup_s': setup,
    'loop_wall_s': res.wall_s, 'cpu_s': time.process_time() - c0,
    'peak_rss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}), flush=True)
"""
RESULT_MARK = 'GW_BENCH_RESULT '
_ENV_KEYS = ('AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH',
             'VIRTUAL_ENV', 'GW_REPO', 'NUMBA_CACHE_DIR', 'ROS_LOG_DIR', 'ROS_DISTRO',
             'ROS_VERSION', 'ROS_PYTHON_VERSION', 'PYTHONHOME')


def clean_env(env: dict, repo: Path) -> dict:
    """``env`` without what this tree's scripts/env.sh set: the variables it exports and every
    PATH-like entry inside ``repo`` (another tree's env.sh then sets up its own alone)."""
    # (and the ROS wheels' re-exec guard: a child that has it but not their LD_LIBRARY_PATH
    # cannot import rclpy)
    out = {k: v for k, v in env.items()
           if k not in _ENV_KEYS and not k.startswith('_ROS_WHEELS')}
    root = str(repo.resolve())
    for key in ('PATH', 'LD_LIBRARY_PATH'):
        if key in out:
            kept = [x for x in out[key].split(':')
                    if x and x != root and not x.startswith(root + os.sep)]
            if kept:
                out[key] = ':'.join(kept)
            else:
                del out[key]
    return out


def resolve_revision(repo: Path, rev: str) -> str:
    """The commit sha of ``rev`` in ``repo`` (ValueError: not a commit there)."""
    try:
        return subprocess.run(['git', '-C', str(repo), 'rev-parse', '--verify', '--quiet',
                               f'{rev}^{{commit}}'], check=True, capture_output=True,
                              text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        raise ValueError(f'--baseline: {rev!r} is not a commit of {repo}') from None


def export_revision(repo: Path, rev: str, quiet: bool) -> tuple[Path, str]:
    """(tree, sha) of git revision ``rev`` exported into ``repo/.cache/baseline/SHA`` and set
    up by its own bootstrap, once; a partial export or set-up is redone."""
    sha = resolve_revision(repo, rev)
    tree = repo / '.cache' / 'baseline' / sha[:12]
    ready = tree / '.gw_baseline_ready'
    if ready.is_file():
        return tree, sha
    import shutil
    shutil.rmtree(tree, ignore_errors=True)
    tree.mkdir(parents=True)
    cli.progress(quiet, 'bench', f'exporting {rev} ({sha[:12]}) into {tree}')
    archive = subprocess.Popen(['git', '-C', str(repo), 'archive', sha], stdout=subprocess.PIPE)
    untar = subprocess.run(['tar', '-x', '-C', str(tree)], stdin=archive.stdout)
    archive.stdout.close()
    if archive.wait() != 0 or untar.returncode != 0:
        raise RuntimeError(f'--baseline: git archive {sha[:12]} | tar failed')
    cli.progress(quiet, 'bench', f'setting up {sha[:12]} with its own scripts/bootstrap.sh '
                 '(once; a few minutes)')
    env = clean_env(dict(os.environ), repo)
    log = tree / '.gw_baseline_bootstrap.log'
    with open(log, 'w') as f:
        r = subprocess.run(['bash', str(tree / 'scripts' / 'bootstrap.sh')], env=env,
                           stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        raise RuntimeError(f'--baseline: the set-up of {sha[:12]} failed (log: {log})')
    ready.write_text(sha + '\n')
    return tree, sha


def run_tree_kernel(tree: Path, duration_s: float, scenario: str, seed: int, spacecraft,
                    env: dict) -> dict:
    """One kernel run of ``tree`` in a fresh interpreter of that tree's own environment."""
    cmd = ['bash', '-c', '. "$0/scripts/env.sh" -q >&2 && exec python -c "$1" "${@:2}"',
           str(tree), DRIVER, scenario, repr(float(duration_s)), str(seed),
           ','.join(spacecraft or [])]
    proc = subprocess.run(cmd, env=dict(env, GW_SKIP_BOOTSTRAP='1'), stdin=subprocess.DEVNULL,
                          capture_output=True, text=True)
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith(RESULT_MARK):
            d = json.loads(line[len(RESULT_MARK):])
            return kernel_result(d['sim_s'], d['n_steps'], d['setup_s'], d['loop_wall_s'],
                                 d['cpu_s'], d['peak_rss_kb'])
    tail = '\n'.join((proc.stderr or proc.stdout).splitlines()[-10:])
    raise RuntimeError(f'the kernel of {tree} exited {proc.returncode} without a result: {tail}')


def alternate(run_side, repeat: int) -> dict:
    """``run_side('tree' | 'baseline') -> kernel result``, ``repeat`` rounds, the side that
    goes first swapped every round; returns both sides' results in round order."""
    out = {'tree': [], 'baseline': []}
    for i in range(repeat):
        for side in (('tree', 'baseline') if i % 2 == 0 else ('baseline', 'tree')):
            out[side].append(run_side(side))
    return out


def _median(xs):
    xs = sorted(xs)
    n = len(xs)
    return None if n == 0 else xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def compare(rounds: dict, label: str, sha: str | None) -> dict:
    """The comparison of ``alternate``'s results: loop real-time factors per round and side,
    their medians, the ratio of the medians (this tree / baseline) and the ratio per round."""
    t = [r['loop_rtf'] for r in rounds['tree']]
    b = [r['loop_rtf'] for r in rounds['baseline']]
    mt, mb = _median(t), _median(b)
    return {'baseline': label, 'sha': sha, 'rounds': len(t),
            'tree_loop_rtf': t, 'baseline_loop_rtf': b,
            'tree_cpu_s': [r['cpu_s'] for r in rounds['tree']],
            'baseline_cpu_s': [r['cpu_s'] for r in rounds['baseline']],
            'tree_median_loop_rtf': mt, 'baseline_median_loop_rtf': mb,
            'ratio': round(mt / mb, 3) if mt and mb else None,
            'ratio_per_round': [round(x / y, 3) if x and y else None for x, y in zip(t, b)]}


def format_comparison(c: dict) -> list[str]:
    fx = ' '.join(_f(x, '.1f') + 'x' for x in c['tree_loop_rtf'])
    fb = ' '.join(_f(x, '.1f') + 'x' for x in c['baseline_loop_rtf'])
    sha = f' ({c["sha"][:12]})' if c.get('sha') else ''
    return ['', f'kernel against the baseline {c["baseline"]}{sha}: {c["rounds"]} alternating '
                'rounds, loop real-time factor',
            f'  this tree: {fx}  (median {_f(c["tree_median_loop_rtf"], ".1f")}x)',
            f'  baseline : {fb}  (median {_f(c["baseline_median_loop_rtf"], ".1f")}x)',
            f'  ratio this tree / baseline: {_f(c["ratio"], ".2f")}x (per round: '
            + ' '.join(_f(x, '.2f') for x in c['ratio_per_round']) + ')']


def layout_ratios(results: dict) -> dict:
    """Each ROS layout's wall time over the kernel's, total and loop (the issue's targets:
    spacecraft <= 1.5x, composed <= 2x, distributed <= 4x)."""
    k = results.get('kernel') or {}
    out = {}
    for name, r in results.items():
        if name == 'kernel' or r.get('status') != 'ok' or k.get('status') != 'ok':
            continue
        tot = r['wall_s'] / k['wall_s'] if r.get('wall_s') and k.get('wall_s') else None
        loop = (r['loop_wall_s'] / k['loop_wall_s']
                if r.get('loop_wall_s') and k.get('loop_wall_s') else None)
        out[name] = {'total': None if tot is None else round(tot, 3),
                     'loop': None if loop is None else round(loop, 3)}
    return out


def main(argv: list[str] | None = None) -> int:
    a = parse(sys.argv[1:] if argv is None else argv)
    if a.baseline:                              # a bad revision stops before anything runs
        try:
            resolve_revision(repo_dir(), a.baseline)
        except ValueError as exc:
            print(f'bench: {exc}', file=sys.stderr)
            return 2
    machine = machine_info()
    results: dict[str, dict] = {}
    keep = a.keep.resolve() if a.keep else None
    runs = list(a.layouts)
    if a.null:
        runs += [f'null_{x}' for x in a.layouts if x in ROS_LAYOUTS]
    with tempfile.TemporaryDirectory(prefix='gw_bench_') as tmp:
        base = keep or Path(tmp)
        for layout in runs:
            cli.progress(a.quiet, 'bench', f'{layout}, {a.duration:g} s simulated ...')
            if layout == 'kernel':
                try:
                    r = run_kernel(a.duration, a.scenario, a.seed, a.spacecraft, not a.no_split)
                except Exception as exc:  # noqa: BLE001 - report it with the other layouts
                    r = {'layout': 'kernel', 'status': 'failed', 'rtf': None, 'loop_rtf': None,
                         'wall_s': None, 'loop_wall_s': None, 'cpu_s': None, 'peak_rss_kb': None,
                         'lost_messages': None, 'errors': [f'{type(exc).__name__}: {exc}']}
            else:
                d = base / layout
                if d.exists() and any(d.iterdir()):
                    print(f'bench: {d} exists and is not empty', file=sys.stderr)
                    return 2
                null = layout.startswith('null_')
                r = run_ros_layout(layout.removeprefix('null_'), a.duration, a.scenario,
                                   a.seed, a.spacecraft, d, null=null)
            results[layout] = r
            cli.progress(a.quiet, 'bench', f'{layout}: {r.get("status")}, RTF {r.get("rtf")} '
                         f'(loop {r.get("loop_rtf")})')
    comparison = None
    if a.baseline or a.baseline_dir:
        try:
            comparison = run_baseline(a)
        except (ValueError, RuntimeError) as exc:
            print(f'bench: {exc}', file=sys.stderr)
            return 2 if isinstance(exc, ValueError) else 1
    try:
        machine['loadavg_at_end'] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    report = assemble(results, a.duration, machine, scenario=a.scenario, seed=a.seed,
                      spacecraft=a.spacecraft)
    if comparison is not None:
        report['baseline'] = comparison
    if a.json is None:
        print(format_table(report))
    else:
        print(json.dumps(report, separators=(',', ':')))
        if a.json != '-':
            out = Path(a.json)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(report, indent=1) + '\n')
            print(f'bench: results in {out}', file=sys.stderr)
    return 0 if all(r.get('status') == 'ok' for r in results.values()) else 1


def run_baseline(a) -> dict:
    """The alternating kernel comparison of --baseline / --baseline-dir."""
    repo = repo_dir()
    if a.baseline:
        tree, sha = export_revision(repo, a.baseline, a.quiet)
        label = a.baseline
    else:
        tree, sha, label = a.baseline_dir, None, str(a.baseline_dir)
    env = clean_env(dict(os.environ), repo)
    trees = {'tree': repo, 'baseline': tree}
    for side, t in trees.items():              # warm-up: page cache, numba cache loads
        cli.progress(a.quiet, 'bench', f'baseline comparison: warm-up of {side} ({t})')
        run_tree_kernel(t, min(a.duration, 10.0), a.scenario, a.seed, a.spacecraft, env)

    def side_run(side):
        r = run_tree_kernel(trees[side], a.duration, a.scenario, a.seed, a.spacecraft, env)
        cli.progress(a.quiet, 'bench', f'baseline comparison: {side}: loop RTF {r["loop_rtf"]}')
        return r
    return compare(alternate(side_run, a.repeat), label, sha)


if __name__ == '__main__':
    sys.exit(main())
