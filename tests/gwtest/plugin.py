"""The gwtest pytest plugin (pytest.ini loads it: ``-p gwtest.plugin``, ``pythonpath = tests``):
the ``gw_run`` fixture for every test."""
from __future__ import annotations

import pytest

from .runner import run


@pytest.fixture(scope='session')
def gw_run(tmp_path_factory):
    """``gw_run(*args, script='run.sh', timeout=900)``: run ``scripts/<script> ARGS`` once per
    session (the same arguments give the same run: runs are deterministic) and return the
    finished :class:`gwtest.Run`; a failed run fails the test that asked for it."""
    cache = {}

    def get(*args: str, script: str = 'run.sh', timeout: float = 900):
        key = (script,) + tuple(str(a) for a in args)
        if key not in cache:
            out = tmp_path_factory.mktemp(script.split('.')[0])
            cache[key] = run(out, *args, script=script, timeout=timeout)
        r = cache[key]
        return r.check_ok()
    return get
