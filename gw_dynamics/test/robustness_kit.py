"""Helpers of the robustness tests (disk full, --out checks, recovery of a run in progress):
fake run directories with real shards, a tiny tmpfs when the tests run as root."""
from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path


from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.shards import ShardWriter
from gwtest.fs import tmpfs  # noqa: F401 -- the tests' own tmpfs (tests/gwtest/fs.py)

TYPE = 'gw_msgs/msg/MosaAngle'
STEP_NS = 100_000_000


def msg(k: int, value: float) -> bytes:
    c = codec_for(TYPE)
    arr = c.template()
    arr[0]['step'] = k
    arr[0]['alpha_mosa2_rad'] = value
    arr[0]['valid'] = True
    return c.encode(k * STEP_NS, arr)


def write_shards(shard_dir: Path, n: int = 300, kill_second: bool = True) -> list[Path]:
    """Two node shards as a run leaves them: the plant's closed, the sensors' cut (its
    process killed) unless ``kill_second`` is False."""
    shard_dir.mkdir(parents=True, exist_ok=True)
    a = ShardWriter(shard_dir / 'sc_a__plant.mcap', '/sc_a/plant', flush_bytes=4096)
    b = ShardWriter(shard_dir / 'sc_a__sensors.mcap', '/sc_a/sensors', flush_bytes=4096)
    a.add_topic('/sc_a/plant/truth', TYPE)
    b.add_topic('/sc_a/sensors/frame', TYPE)
    for k in range(n):
        a.write('/sc_a/plant/truth', k * STEP_NS, msg(k, 1.0 * k))
        b.write('/sc_a/sensors/frame', k * STEP_NS, msg(k, -1.0 * k))
        a.advance(k * STEP_NS)
        b.advance(k * STEP_NS)
    a.close()
    b.abandon() if kill_second else b.close()
    return sorted(shard_dir.glob('*.mcap'))


def make_run(run_dir: Path, n: int = 300) -> Path:
    """A killed run's directory: .shards/ and .run/run.json, no bag, no summary.json."""
    write_shards(run_dir / '.shards', n)
    (run_dir / '.run').mkdir(parents=True, exist_ok=True)
    (run_dir / '.run' / 'run.json').write_text(json.dumps({
        'scenario': 'fake', 'seed': 1, 'layout': 'distributed', 'step_ns': STEP_NS,
        'n_steps': 1000, 'spacecraft': ['a'], 'param_files': []}))
    return run_dir


def snapshot(d: Path) -> dict[str, bytes]:
    """Every file under ``d`` (relative path -> bytes)."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob('*')) if p.is_file()}


def recover_cmd(run_dir: Path, *extra: str) -> list[str]:
    return [sys.executable, '-m', 'gw_dynamics.runner.recover_cli', str(run_dir), *extra]


def recover(run_dir: Path, *extra: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(recover_cmd(run_dir, *extra), capture_output=True, text=True,
                          timeout=120, **kw)


def fill(fs_dir: Path, leave: int = 0) -> Path:
    """Fill the file system of ``fs_dir`` up to ``leave`` bytes free; returns the filler."""
    filler = fs_dir / 'filler'
    chunk = b'\0' * 4096
    with open(filler, 'wb', buffering=0) as f:
        while True:
            st = os.statvfs(fs_dir)
            free = st.f_bavail * st.f_frsize
            if free <= leave:
                break
            try:
                f.write(chunk[:max(1, min(4096, free - leave))])
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
                break
    return filler
