"""Process-level helpers every long-running gw-pointing process shares."""
from __future__ import annotations

import signal


def set_parent_death_signal() -> None:
    """Ask Linux to SIGTERM this process when its parent (a launcher, a campaign) dies, so
    that no orphan keeps running (prctl PR_SET_PDEATHSIG; nothing elsewhere)."""
    try:
        import ctypes
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)       # PR_SET_PDEATHSIG
    except OSError:
        pass
