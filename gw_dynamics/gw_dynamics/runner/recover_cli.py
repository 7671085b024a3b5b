"""``gw_bag_recover``: the command behind ``scripts/bag_recover.sh RUN_DIR``.

After a run was killed hard (SIGKILL of the launcher, a crash, a power cut) its nodes'
shards stay in ``RUN_DIR/.shards``; each is written unchunked and flushed as it goes, so all
but its last few kB are readable. This merges the readable part of every shard into
``RUN_DIR/bag`` (an unfinished ``bag/`` is moved aside first, an interrupted merge's
``.bag.partial-*`` removed), writes ``RUN_DIR/summary.json`` if the run left none or a cut
one (status ``recovered``: what a replay and ``scripts/report.sh`` need), keeps the shards,
and prints what was recovered: messages per topic, the last complete step, the shards that
were cut. A run still in progress (its launcher alive) is
left alone: the launcher merges its bag itself when it ends.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

from gw_dynamics.bag.shards import complete_steps, partial_bag_dirs, per_step_topics
from gw_dynamics.framework import checkpoint as CK, cli
from gw_dynamics.framework.constants import publisher_of
from gw_dynamics.framework.outdir import atomic_write_text
from gw_dynamics.framework.process import interruptible
from gw_dynamics.runner.supervisor import (RUN_LOCK, RunDirInUse, finalize_bag, hold_run_lock,
                                           live_processes, process_alive, run_lock_holder)

TOOL = 'gw_bag_recover'

EPILOG = """\
--force: rebuild the bag even if the run finished one (that bag is moved aside, and put
  back if the rebuild fails); and recover a run whose launcher is gone while some of its
  processes still run (they are closing their shards, or hang): the bag then has what they
  had written so far. It never acts on a run whose launcher is alive (that launcher merges
  the bag when it ends; a second merge would break it).
Here: 0 recovered (or nothing to do: the run has its finished bag); 1 the recovery failed
(the message names the file and the reason, e.g. no space left on device; the shards are
untouched and a bag that was there is kept); 2 not a run directory, no shards, or the run
still in progress; 3 the bag was recovered but summary.json could not be written; 130
interrupted (no bag written, shards untouched).
"""


def parse(argv):
    ap = cli.parser('bag_recover', 'After a run was killed hard (SIGKILL of the launcher, a '
                    'crash, a power cut): merge the readable part of its nodes\' shards '
                    '(RUN_DIR/.shards, all but the last second of each) into RUN_DIR/bag, write '
                    'RUN_DIR/summary.json if the run left none (status recovered), keep the '
                    'shards, and say what was recovered: messages per topic, the last complete '
                    'step, the shards that were cut. A run still in progress is left alone.',
                    EPILOG, quiet_help='print only errors and warnings, not what was recovered')
    ap.add_argument('run_dir', type=Path, help='the run directory (with .shards/)')
    ap.add_argument('--force', action='store_true',
                    help='rebuild the bag even if the run finished one (it is moved aside); '
                    'also recover while orphaned processes of a killed run still run (see below)')
    return ap.parse_args(argv)


# ------------------------------------------------------------------------- output
def _silence(stream) -> None:
    """Point ``stream``'s descriptor at /dev/null (its reader went away: a closed pipe), so
    that no later write, nor the interpreter's flush at exit, fails."""
    try:
        fd = stream.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, fd)
        os.close(null)
    except (OSError, ValueError, AttributeError):
        pass


def say(*lines: str, stream=None) -> None:
    """Print lines (to stderr); a reader that went away (``| head -1``) never stops the
    recovery: the rest of the output is dropped, the work goes on."""
    stream = stream or sys.stderr
    for line in lines:
        try:
            print(line, file=stream, flush=True)
        except BrokenPipeError:
            _silence(stream)
            return
        except OSError:
            return


def _free_name(path: Path) -> Path:
    """``path``, or ``path-1``, ``path-2``, ... : the first that does not exist."""
    n, p = 0, path
    while os.path.lexists(p):
        n += 1
        p = path.with_name(f'{path.name}-{n}')
    return p


def _readable_json(path: Path) -> bool:
    try:
        json.loads(path.read_text())
        return True
    except (OSError, ValueError):
        return False


# ------------------------------------------------------------------------- live runs
def live_run(run_dir: Path, force: bool) -> str | None:
    """Why ``run_dir`` must not be touched now (a message), or None. Reads only."""
    holder = run_lock_holder(run_dir)
    if holder is not None:
        pid = holder.get('pid')
        who = holder.get('tool') or 'its launcher'
        if who == TOOL:
            return (f'{run_dir} is being recovered by another {TOOL} (pid {pid}): nothing '
                    'done')
        alive = pid is None or process_alive(pid, holder.get('start_time'))
        what = f'its launcher {who} (pid {pid})' if pid else 'its launcher'
        state = 'still running and holds' if alive else 'gone, but a process it started holds'
        return (f'{run_dir} is a run in progress: {what} is {state} '
                f'{run_dir / RUN_LOCK}; it merges the bag and writes summary.json itself '
                'when it ends. Nothing done (--force does not override this). Wait for it, '
                f'or stop it: kill -INT {pid or "PID"} finalises the bag; after a kill -KILL, '
                f'run scripts/bag_recover.sh {run_dir} again')
    procs = live_processes(run_dir)
    if procs and not force:
        names = ', '.join(f'{p.get("process")} (pid {p.get("pid")})' for p in procs)
        return (f'{run_dir}: its launcher is gone but {len(procs)} of its processes still run '
                f'({names}): they are closing their shards and end by themselves within '
                'seconds. Nothing done: run this again when they have ended, or with --force '
                'to recover what they have written so far (or stop them: kill PID)')
    if procs:
        say(f'{TOOL}: --force: recovering while {len(procs)} processes of the run still run '
            f'({", ".join(str(p.get("pid")) for p in procs)}); their last messages may be '
            'missing')
    return None


# ------------------------------------------------------------------------- main
def main(argv=None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    interruptible()
    try:
        return _recover(args)
    except KeyboardInterrupt:
        say(f'{TOOL}: interrupted: no bag written by this call; the shards are untouched')
        return 130
    finally:
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            _silence(sys.stdout)
        except (OSError, ValueError):
            pass


def _recover(args) -> int:
    try:
        run_dir = args.run_dir.resolve()
    except OSError as exc:
        say(f'{TOOL}: {args.run_dir}: {exc}')
        return 2
    if not run_dir.is_dir():
        say(f'{TOOL}: {run_dir} is not a run directory (' +
            ('it is a file)' if run_dir.exists() else 'it does not exist)'))
        return 2
    # a run in progress: nothing of it is touched (only read-only looks before this)
    why = live_run(run_dir, args.force)
    if why:
        say(f'{TOOL}: {why}')
        return 2
    # (shards exist only once a launcher started its processes, so a run starting up is
    # never locked out by this)
    if not sorted((run_dir / '.shards').glob('*.mcap')):
        if (run_dir / 'bag' / 'metadata.yaml').exists():
            say(f'{TOOL}: {run_dir} has no shards left and a finished bag: nothing to recover')
            return 0
        say(f'{TOOL}: no shards in {run_dir / ".shards"}: nothing to recover from'
            + ('' if (run_dir / '.run').is_dir() else f' ({run_dir} is not a run directory)'))
        return 2
    lock_fd = None
    if (run_dir / '.run').is_dir():
        try:
            lock_fd = hold_run_lock(run_dir, TOOL)   # no launcher, no second recovery meanwhile
        except RunDirInUse as exc:
            say(f'{TOOL}: {exc}: nothing done')
            return 2
        except OSError as exc:
            say(f'{TOOL}: warning: cannot lock {run_dir / RUN_LOCK} ({exc}); going on')
    try:
        return _merge(run_dir, args)
    finally:
        if lock_fd is not None:
            os.close(lock_fd)


def _merge(run_dir: Path, args) -> int:
    bag_dir = run_dir / 'bag'
    info_path = run_dir / '.run' / 'run.json'
    info = {}
    if info_path.exists():
        try:
            info = json.loads(info_path.read_text())
        except (OSError, ValueError) as exc:
            say(f'{TOOL}: warning: {info_path} is unreadable ({exc}): recovering without the '
                'run\'s settings (no step count, no parameter files in the bag)')
    if (bag_dir / 'metadata.yaml').exists() and not args.force:
        say(f'{TOOL}: {bag_dir} is a finished bag (it has its metadata.yaml); the shards '
            'left beside it are kept as evidence. Nothing done (--force rebuilds the bag from '
            'them and moves this one aside)')
        return 0
    for p in partial_bag_dirs(bag_dir):       # a merge killed before it renamed its bag
        shutil.rmtree(p, ignore_errors=True)
        say(f'{TOOL}: removed {p} (an unfinished merge; the shards are its source)')
    aside = None
    if bag_dir.exists():
        kind = 'finished' if (bag_dir / 'metadata.yaml').exists() else 'unfinished'
        aside = _free_name(run_dir / f'bag.{"replaced" if kind == "finished" else "unfinished"}-'
                                     f'{time.strftime("%Y%m%d-%H%M%S")}')
        try:
            bag_dir.rename(aside)
        except OSError as exc:
            say(f'{TOOL}: cannot move {bag_dir} aside: {exc}')
            return 1
        say(f'{TOOL}: moved the {kind} {bag_dir} to {aside}')
    custom = {'gw_pointing.recovered': 'true'}
    for k in ('scenario', 'seed', 'layout', 'step_ns', 'run_id'):
        if k in info:
            custom[f'gw_pointing.{k}'] = info[k]
    try:
        res = finalize_bag(run_dir, custom, [Path(f) for f in info.get('param_files', [])])
    except (OSError, KeyboardInterrupt) as exc:
        restored = ''
        if aside is not None and not bag_dir.exists():
            try:
                aside.rename(bag_dir)
                restored = f'; {bag_dir} is back in place'
            except OSError:
                restored = f'; the previous bag is in {aside}'
        if isinstance(exc, KeyboardInterrupt):
            say(f'{TOOL}: interrupted: no bag written; the shards are untouched{restored}')
            return 130
        say(f'{TOOL}: recovery failed: {exc}; the shards in {run_dir / ".shards"} are '
            f'untouched{restored}')
        return 1
    step_ns = int(info.get('step_ns', 0) or 0)
    sc = info.get('spacecraft', [])
    per_step = per_step_topics(sc)
    # a per-step topic is expected when its node has a shard (it was part of the run); one
    # with no readable message at all (its shard cut before the first, or empty) is missing
    stems = {CK.shard_key(p)[0] for p in (run_dir / '.shards').glob('*.mcap')}
    expected = [t for t in per_step if t in res['topics'] or
                CK.file_name(publisher_of(t) or '') in stems]
    missing = [t for t in expected if t not in res['topics']]
    k = complete_steps(bag_dir, step_ns, expected) if step_ns and not missing else 0
    res['complete_steps'] = k
    res['missing_topics'] = missing
    # the files first, the report after: a reader that went away (| head -1) changes nothing
    rc = 0
    summary_note = ''
    summary_path = run_dir / 'summary.json'
    if summary_path.exists() and not _readable_json(summary_path):
        # cut short (a full disk at the end of the run; a writer of an older version): it
        # says nothing, the recovered one replaces it (a non-empty one is kept aside)
        if summary_path.stat().st_size:
            broken = _free_name(run_dir / f'summary.json.broken-{time.strftime("%Y%m%d-%H%M%S")}')
            summary_path.rename(broken)
            say(f'{TOOL}: {summary_path} is not valid JSON (cut short?): moved to {broken}')
        else:
            summary_path.unlink()
            say(f'{TOOL}: {summary_path} was empty (0 bytes): replaced')
    if not summary_path.exists():
        summary = {'status': 'recovered', 'errors': ['the run was killed; bag recovered from '
                                                      'its shards by gw_bag_recover'],
                   'scenario': info.get('scenario'), 'seed': info.get('seed'),
                   'layout': info.get('layout'), 'step_ns': step_ns,
                   **({'run_id': info['run_id']} if 'run_id' in info else {}),
                   'n_steps': info.get('n_steps'), 'steps_done': k,
                   'sim_s': k * step_ns / 1e9, 'spacecraft': sc,
                   'param_files': info.get('param_files', []), 'bag': res, 'metrics': {}}
        try:
            atomic_write_text(summary_path, json.dumps(summary, indent=1) + '\n')
        except OSError as exc:
            summary_note = (f'{TOOL}: the bag is recovered, but {exc}: a replay or report '
                            'needs it; run this again once that is fixed (--force)')
            rc = 3
    cut = res['truncated_shards']
    lines = [f'{TOOL}: {res["message_count"]} messages in {bag_dir} from {res["shards"]} '
             f'shards ({len(cut)} cut short or damaged: {", ".join(Path(c).stem for c in cut) or "none"})']
    if missing:
        lines.append(f'{TOOL}: no step is complete: {", ".join(missing)} '
                     f'{"has" if len(missing) == 1 else "have"} no readable message (the '
                     'shard of its node is cut before its first, or empty)')
        rc = rc or cli.EXIT_PARTIAL
    elif step_ns:
        lines.append(f'{TOOL}: every spacecraft topic is complete for steps 0..{k - 1} '
                     f'({k * step_ns / 1e9:.1f} s of {info.get("n_steps", 0) * step_ns / 1e9:.1f} s)')
    for t, i in res['topics'].items():
        lines.append(f'  {t}: {i["recorded"]} recorded' + ('' if i['published'] is None else
                                                           f' of {i["published"]} published'))
    for t in missing:
        lines.append(f'  {t}: 0 recorded')
    lines.append(f'{TOOL}: replay it with scripts/replay.sh {run_dir} --nodes ... --out DIR; '
                 f'report: scripts/report.sh {run_dir} --recompute')
    if not args.quiet:
        say(*lines)
    if summary_note:
        say(summary_note)
    return rc


__all__ = ['main', 'live_run', 'say']

if __name__ == '__main__':
    sys.exit(main())
