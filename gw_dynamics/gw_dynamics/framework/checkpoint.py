"""Checkpoints of a flight module, and what a restarted node rebuilds from (no middleware).

A flight node (navigation, DFACS: the roles of the ``flight`` world) writes a checkpoint of
its module's whole state every ``run.checkpoint_s`` of simulated time: the module pickled
(numpy arrays, random generators and all), the step it would process next, and how many
messages of each topic it had published by then. Before the checkpoint it hands every
message of the steps before it to its shard (``ShardWriter.flush``), so the shard on disk
holds them, whatever happens to the process afterwards.

When the process is killed, the supervisor starts it again (``run.restart_generation`` >
0): the new process loads the last checkpoint (none: its module's fresh state at step 0),
re-runs the inputs of the steps from there (read from their publishers' shards), checks
every output it recomputes against what its previous life's shard holds (a difference is
a failed rebuild: the run stops, naming the node), writes the rest into a shard of its own
(``<node>.r<generation>.mcap``, declared as continuing the earlier ones) and rejoins the
lockstep. The module is deterministic (its random streams are part of its state), so the
rebuilt outputs are the unkilled run's, bit for bit.
"""
from __future__ import annotations

import pickle
import re
import struct
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

from gw_dynamics.framework.outdir import atomic_write_bytes

MAGIC = b'GWCKPT1\n'
_GEN = re.compile(r'^(?P<base>.+)\.r(?P<gen>[0-9]+)$')


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (damaged, of another node or run)."""


@dataclass
class Checkpoint:
    node: str                     # fully qualified node name
    run_id: str                   # the run it belongs to
    next_step: int                # the first step the restored module has not processed
    generation: int               # the life of the node that wrote it (0: the first)
    published: dict[str, int] = field(default_factory=dict)   # topic -> messages so far
    state: bytes = b''            # the pickled module

    def module(self):
        """The module as it was after step ``next_step - 1``."""
        try:
            return pickle.loads(self.state)
        except Exception as exc:  # noqa: BLE001 - named, whatever the unpickler raised
            raise CheckpointError(f'the checkpoint of {self.node} (step {self.next_step}) '
                                  f'does not load: {type(exc).__name__}: {exc}') from None


def snapshot(module) -> bytes:
    """The module's whole state (pickle protocol 5)."""
    return pickle.dumps(module, protocol=5)


def file_name(fqn: str) -> str:
    """A node's file name stem (``/sc_a/navigation`` -> ``sc_a__navigation``)."""
    return fqn.strip('/').replace('/', '__') or 'root'


def checkpoint_path(run_dir: Path, fqn: str) -> Path:
    return Path(run_dir) / '.run' / 'checkpoints' / f'{file_name(fqn)}.ckpt'


def restart_record_path(run_dir: Path, fqn: str) -> Path:
    """The supervisor's record of a node's restarts (its lives), which the restarted node
    completes when it rejoins."""
    return Path(run_dir) / '.run' / 'restarts' / f'{file_name(fqn)}.json'


def restart_under_way(run_dir: Path | None, now_wall: float, startup_s: float,
                      watchdog_s: float) -> bool:
    """A node of the run is being restarted: a supervisor's restart record of a life that
    has not rejoined yet, restarted less than the start-up timeout ago, or one that rejoined
    less than a watchdog time ago (the loop flows again only once the rejoined node has
    caught up and its subscribers have stepped: a neighbour stalled since the kill, for
    about a watchdog time when the restart took that long on a loaded host, must not take
    that moment for a stall). Waits then are the restart's, not a stall. ``now_wall``:
    ``time.time()`` (the records' clock)."""
    import json
    d = Path(run_dir) / '.run' / 'restarts' if run_dir is not None else None
    if d is None or not d.is_dir():
        return False
    for p in d.glob('*.json'):
        try:
            info = json.loads(p.read_text())
            last = info['lives'][-1]
            if info.get('stopped'):
                continue
            if 'rejoined_at_step' in last:
                if now_wall - float(last.get('wall_rejoined', 0.0)) < watchdog_s:
                    return True
                continue
            if now_wall - float(last.get('wall_restarted', 0.0)) < startup_s:
                return True
        except (OSError, ValueError, KeyError, IndexError, TypeError, AttributeError):
            continue
    return False


def shard_path(run_dir: Path, fqn: str, generation: int = 0) -> Path:
    """The shard of a node's life ``generation`` (0: ``<node>.mcap``; then
    ``<node>.r<g>.mcap``)."""
    stem = file_name(fqn) + (f'.r{generation}' if generation else '')
    return Path(run_dir) / '.shards' / f'{stem}.mcap'


def shard_key(path: Path) -> tuple[str, int]:
    """(node stem, generation) of a shard file: the merge orders a node's lives by it."""
    m = _GEN.match(Path(path).stem)
    return (m['base'], int(m['gen'])) if m else (Path(path).stem, 0)


def node_shards(run_dir: Path, fqn: str) -> list[Path]:
    """Every shard of a node's lives that exists, oldest first."""
    base = file_name(fqn)
    found = [p for p in (Path(run_dir) / '.shards').glob(f'{base}*.mcap')
             if shard_key(p)[0] == base]
    return sorted(found, key=lambda p: shard_key(p)[1])


def write(path: Path, ck: Checkpoint) -> None:
    """Write a checkpoint atomically (a file being written never replaces the last one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    head = pickle.dumps({'node': ck.node, 'run_id': ck.run_id, 'next_step': ck.next_step,
                         'generation': ck.generation, 'published': dict(ck.published)},
                        protocol=5)
    atomic_write_bytes(path, MAGIC + struct.pack('<QQ', len(head), len(ck.state)) + head + ck.state)


def read(path: Path, node: str, run_id: str) -> Checkpoint | None:
    """The checkpoint at ``path`` (None if there is none); CheckpointError if it is damaged
    or not this node's of this run."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise CheckpointError(f'cannot read the checkpoint {path}: {exc.strerror}') from None
    n0 = len(MAGIC) + 16
    if len(data) < n0 or not data.startswith(MAGIC):
        raise CheckpointError(f'{path} is not a gw-pointing checkpoint')
    nh, ns = struct.unpack('<QQ', data[len(MAGIC):n0])
    if len(data) != n0 + nh + ns:
        raise CheckpointError(f'{path} is cut short ({len(data)} of {n0 + nh + ns} bytes)')
    try:
        head = pickle.loads(data[n0:n0 + nh])
    except Exception:  # noqa: BLE001
        raise CheckpointError(f'{path}: its header does not load') from None
    if head.get('node') != node or head.get('run_id') != run_id:
        raise CheckpointError(f'{path} is the checkpoint of {head.get("node")} of run '
                              f'{head.get("run_id")}, not of {node} of run {run_id}')
    return Checkpoint(head['node'], head['run_id'], int(head['next_step']),
                      int(head['generation']), dict(head['published']),
                      bytes(data[n0 + nh:]))


class Rebuild:
    """What a restarted node's earlier lives recorded from its checkpoint on: per topic, the
    messages (bytes) in the order they were written. Each output the rebuild recomputes is
    :meth:`match`-ed against it: equal (already in the bag: counted, not written again),
    beyond it (written into the new shard), or different (the rebuild failed)."""

    def __init__(self, recorded: dict[str, Iterable[tuple[int, bytes]]]):
        self.expected = {t: deque(m) for t, m in recorded.items()}
        self.matched = 0

    def match(self, topic: str, stamp_ns: int, data: bytes) -> bool:
        """True if the earlier lives recorded this very message; False if they never got
        that far on this topic. CheckpointError if they recorded something else."""
        q = self.expected.get(topic)
        if not q:
            return False
        t, d = q[0]
        if t != stamp_ns or d != data:
            raise CheckpointError(
                f'the rebuilt message on {topic} at t={stamp_ns / 1e9:.3f} s differs from '
                f'the one its earlier life recorded (at t={t / 1e9:.3f} s): the node did not '
                'rebuild its state exactly')
        q.popleft()
        self.matched += 1
        return True

    def pending(self) -> int:
        """Recorded messages not recomputed yet."""
        return sum(len(q) for q in self.expected.values())


__all__ = ['Checkpoint', 'CheckpointError', 'Rebuild', 'snapshot', 'write', 'read',
           'checkpoint_path', 'restart_record_path', 'shard_path', 'shard_key', 'node_shards', 'file_name']
