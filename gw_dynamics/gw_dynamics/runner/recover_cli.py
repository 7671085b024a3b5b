"""``gw_bag_recover``: the command behind ``scripts/bag_recover.sh RUN_DIR``.

After a run was killed hard (SIGKILL of the launcher, a crash, a power cut) its nodes'
shards stay in ``RUN_DIR/.shards``; each is written unchunked and flushed as it goes, so all
but its last few kB are readable. This merges the readable part of every shard into
``RUN_DIR/bag`` (an unfinished ``bag/`` from an interrupted merge is moved aside first),
writes ``RUN_DIR/summary.json`` if the run left none (status ``recovered``: what a replay and
``scripts/report.sh`` need), keeps the shards, and prints what was recovered: messages per topic, the last
complete step, the shards that were cut.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from gw_dynamics.bag.shards import read_bag
from gw_dynamics.runner.supervisor import finalize_bag


def parse(argv):
    ap = argparse.ArgumentParser(prog='scripts/bag_recover.sh', description=__doc__.split('\n\n')[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('run_dir', type=Path, help='the run directory (with .shards/)')
    ap.add_argument('--force', action='store_true',
                    help='rebuild the bag even if the run finished one (it is moved aside)')
    return ap.parse_args(argv)


def complete_steps(bag: Path, step_ns: int, topics: list[str]) -> int:
    nxt = {t: 0 for t in topics}
    for topic, log_ns, _ in read_bag(bag, set(topics)):
        if log_ns == nxt[topic] * step_ns:
            nxt[topic] += 1
    return min(nxt.values()) if nxt else 0


def main(argv=None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    run_dir = args.run_dir.resolve()
    shards = sorted((run_dir / '.shards').glob('*.mcap'))
    if not shards:
        if (run_dir / 'bag' / 'metadata.yaml').exists():
            print(f'gw_bag_recover: {run_dir} has no shards left and a finished bag: nothing '
                  'to recover', file=sys.stderr)
            return 0
        print(f'gw_bag_recover: no shards in {run_dir / ".shards"}', file=sys.stderr)
        return 2
    info_path = run_dir / '.run' / 'run.json'
    info = json.loads(info_path.read_text()) if info_path.exists() else {}
    bag_dir = run_dir / 'bag'
    if (bag_dir / 'metadata.yaml').exists() and not args.force:
        print(f'gw_bag_recover: {bag_dir} is a finished bag (it has its metadata.yaml); the shards '
              'left beside it are kept as evidence. Nothing done (--force rebuilds the bag from '
              'them and moves this one aside)', file=sys.stderr)
        return 0
    if bag_dir.exists():
        aside = run_dir / f'bag.unfinished-{time.strftime("%Y%m%d-%H%M%S")}'
        bag_dir.rename(aside)
        print(f'gw_bag_recover: moved the unfinished {bag_dir} to {aside}', file=sys.stderr)
    custom = {'gw_pointing.recovered': 'true'}
    for k in ('scenario', 'seed', 'layout', 'step_ns'):
        if k in info:
            custom[f'gw_pointing.{k}'] = info[k]
    res = finalize_bag(run_dir, custom, [Path(f) for f in info.get('param_files', [])])
    step_ns = int(info.get('step_ns', 0))
    sc = info.get('spacecraft', [])
    per_step = [f'/sc_{s}/{t}' for s in sc for t in ('plant/truth', 'sensors/frame',
                                                     'navigation/solution', 'dfacs/cmd')]
    k = complete_steps(bag_dir, step_ns, [t for t in per_step if t in res['topics']]) if step_ns else 0
    res['complete_steps'] = k
    cut = res['truncated_shards']
    print(f'gw_bag_recover: {res["message_count"]} messages in {bag_dir} from {res["shards"]} '
          f'shards ({len(cut)} cut short: {", ".join(Path(c).stem for c in cut) or "none"})',
          file=sys.stderr)
    if step_ns:
        print(f'gw_bag_recover: every spacecraft topic is complete for steps 0..{k - 1} '
              f'({k * step_ns / 1e9:.1f} s of {info.get("n_steps", 0) * step_ns / 1e9:.1f} s)',
              file=sys.stderr)
    for t, i in res['topics'].items():
        print(f'  {t}: {i["recorded"]} recorded' + ('' if i['published'] is None else
                                                    f' of {i["published"]} published'),
              file=sys.stderr)
    if not (run_dir / 'summary.json').exists():
        summary = {'status': 'recovered', 'errors': ['the run was killed; bag recovered from '
                                                      'its shards by gw_bag_recover'],
                   'scenario': info.get('scenario'), 'seed': info.get('seed'),
                   'layout': info.get('layout'), 'step_ns': step_ns,
                   'n_steps': info.get('n_steps'), 'steps_done': k,
                   'sim_s': k * step_ns / 1e9, 'spacecraft': sc,
                   'param_files': info.get('param_files', []), 'bag': res, 'metrics': {}}
        (run_dir / 'summary.json').write_text(json.dumps(summary, indent=1) + '\n')
    print(f'gw_bag_recover: replay it with scripts/replay.sh {run_dir} --nodes ... --out DIR; '
          f'report: scripts/report.sh {run_dir} --recompute', file=sys.stderr)
    return 0


__all__ = ['main']

if __name__ == '__main__':
    sys.exit(main())
