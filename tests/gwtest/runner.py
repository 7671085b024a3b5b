"""Start runs through the user-facing scripts."""
from __future__ import annotations

import json
import os
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


@dataclass
class Run:
    """A finished (or killed) run: its directory, exit code, console output, summary."""
    dir: Path
    returncode: int
    stdout: str
    stderr: str
    wall_s: float
    _bag: object = field(default=None, repr=False, compare=False)

    @property
    def summary(self) -> dict:
        return json.loads((self.dir / 'summary.json').read_text())

    @property
    def bag_dir(self) -> Path:
        return self.dir / 'bag'

    def bag(self):
        """The run's bag (read once, cached)."""
        from .bagview import Bag
        if getattr(self, '_bag', None) is None:
            self._bag = Bag(self.bag_dir)
        return self._bag

    def history(self, topic: str):
        """Ordered, decoded history of one topic of the run's bag."""
        return self.bag().history(topic)

    def histories(self, *topics: str) -> dict:
        """Several topics in one pass over the bag."""
        b = self.bag()
        b.load(list(topics))
        return {t: b.history(t) for t in topics}

    def check_ok(self) -> 'Run':
        if self.returncode != 0:
            raise AssertionError(f'run failed (rc={self.returncode}):\n{self.stderr[-4000:]}')
        return self


def _env():
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return env


def start(out: Path, *args: str, script: str = 'run.sh') -> subprocess.Popen:
    """Start ``scripts/<script> --out OUT ARGS`` without waiting."""
    cmd = [str(REPO / 'scripts' / script), '--out', str(out), '--quiet', *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(), start_new_session=True)


def finish(proc: subprocess.Popen, out: Path, t0: float, timeout: float = 600) -> Run:
    try:
        so, se = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        so, se = proc.communicate()
        raise AssertionError(f'run did not end within {timeout} s:\n{se[-4000:]}')
    return Run(Path(out), proc.returncode, so, se, time.monotonic() - t0)


def run(out: Path, *args: str, timeout: float = 600, script: str = 'run.sh') -> Run:
    """Run ``scripts/run.sh --out OUT ARGS`` to completion."""
    t0 = time.monotonic()
    return finish(start(out, *args, script=script), out, t0, timeout)


def replay(out: Path, bag: Path, *args: str, timeout: float = 600) -> Run:
    """Run ``scripts/replay.sh BAG --out OUT ARGS`` (e.g. ``'--nodes', 'navigation'``) to
    completion; its summary has ``compare`` (per topic identical / first difference),
    ``metrics``, ``metrics_recorded`` and ``metric_changes``."""
    return run(out, str(bag), *args, timeout=timeout, script='replay.sh')
