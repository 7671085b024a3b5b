"""gwtest: helpers for integration tests on gw-pointing runs, replays and bags.

- :func:`run` starts ``scripts/run.sh`` (the command users run) and returns a :class:`Run`
  (``summary``, ``history(topic)``, ``bag()``); :func:`replay` does the same for
  ``scripts/replay.sh``; the ``gw_run`` pytest fixture (:mod:`gwtest.plugin`) runs a
  scenario once per test session and shares it;
- :class:`Bag` reads a recorded bag into ordered, decoded :class:`History` objects
  (:func:`text`: a decoded string field as str);
- :mod:`gwtest.checks` has the assertions: ``wait_for`` (message satisfying P within N
  steps), ``assert_always`` / ``assert_never``, ``assert_no_reorder_no_drop``,
  ``assert_close_to_reference`` / ``assert_identical_to_reference``.
"""
from .runner import REPO, Run, replay, run, start
from .bagview import Bag, History, text
from .checks import (Match, assert_always, assert_close_to_reference, assert_every_step,
                     assert_identical_to_reference, assert_never, assert_no_reorder_no_drop,
                     assert_report_matches_summary, wait_for)

__all__ = ['REPO', 'Run', 'run', 'replay', 'start', 'Bag', 'History', 'text', 'Match', 'wait_for',
           'assert_always', 'assert_never', 'assert_no_reorder_no_drop', 'assert_every_step',
           'assert_close_to_reference', 'assert_identical_to_reference',
           'assert_report_matches_summary']
