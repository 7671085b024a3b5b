"""A file system of a test's own: a small tmpfs mounted on a directory the test made (root
only, as CI runs; the test is skipped otherwise), unmounted when the block ends. For the
tests of a full or a read-only disk."""
from __future__ import annotations

import contextlib
import os
import subprocess
from pathlib import Path

import pytest


@contextlib.contextmanager
def tmpfs(where: Path, size: str, options: str = ''):
    """A tmpfs of ``size`` (e.g. '1m') with mount ``options`` (e.g. 'ro') on ``where``."""
    where.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip('mounting a small tmpfs needs root (the CI runs as root)')
    opts = f'size={size}' + (f',{options}' if options else '')
    r = subprocess.run(['mount', '-t', 'tmpfs', '-o', opts, 'tmpfs', str(where)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here (no CAP_SYS_ADMIN?): {r.stderr.strip()}')
    try:
        yield where
    finally:
        subprocess.run(['umount', '-l', str(where)], capture_output=True)
