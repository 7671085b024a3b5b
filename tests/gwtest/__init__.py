"""gwtest: helpers for integration tests on gw-pointing runs and bags.

- :func:`run` starts ``scripts/run.sh`` (the command users run) and returns a :class:`Run`;
- :class:`Bag` reads a recorded bag into ordered, decoded topic histories;
- assertions on those histories (every step present, in order, no drops) live in
  :mod:`gwtest.checks`.
"""
from .runner import REPO, Run, run, start
from .bagview import Bag, History

__all__ = ['REPO', 'Run', 'run', 'start', 'Bag', 'History']
