"""Constants every part of gw-pointing shares, defined once: physical constants, the
spacecraft and the arms of the constellation."""
from __future__ import annotations

import numpy as np

#: Speed of light in vacuum, m/s (exact, SI definition of the metre).
C_MPS = 299_792_458.0
#: Astronomical unit, m (exact, IAU 2012 Resolution B2).
AU_M = 149_597_870_700.0

#: The spacecraft, by name; index 0, 1, 2 in every array of the constellation.
SPACECRAFT = ('a', 'b', 'c')
#: Arms as (from, to) spacecraft indices: AB, BC, CA.
ARMS = ((0, 1), (1, 2), (2, 0))
#: Arm names, in the order of :data:`ARMS`.
ARM_NAMES = ('A-B', 'B-C', 'C-A')


def remote_of(sc: int, bench: int) -> int:
    """Index of the spacecraft bench ``bench`` (1 or 2) of spacecraft ``sc`` points to."""
    return (sc + bench) % 3


def bench_towards(sc: int, remote: int) -> int:
    """The bench of ``sc`` that points at ``remote``."""
    for b in (1, 2):
        if remote_of(sc, b) == remote:
            return b
    raise ValueError(f'spacecraft {sc} has no bench towards {remote}')


def sc_index(sc) -> int:
    """0, 1, 2 or 'a', 'b', 'c' (any case) -> 0, 1, 2; ValueError for anything else."""
    if type(sc) is int and 0 <= sc <= 2:          # the per-step callers' case, first
        return sc
    if isinstance(sc, str):
        try:
            return SPACECRAFT.index(sc.lower())
        except ValueError:
            pass
    elif isinstance(sc, (int, np.integer)) and not isinstance(sc, bool) and 0 <= sc <= 2:
        return int(sc)
    raise ValueError(f'unknown spacecraft {sc!r}; expected 0, 1, 2 or one of {SPACECRAFT}')


def spacecraft_list(text: str) -> list[str]:
    """A command line's spacecraft subset, 'a,b' or 'a, b' -> ['a', 'b']; ValueError for a
    name that is no spacecraft or one named twice (a run would start its nodes twice)."""
    return check_spacecraft([s.strip() for s in text.split(',') if s.strip()], repr(text))


def check_spacecraft(names, where: str = '') -> list[str]:
    """``names`` as a list, each a, b or c and named once; ValueError otherwise (``where``:
    what held them, for the message)."""
    out = list(names)
    at = f' in {where}' if where else ''
    for s in out:
        if s not in SPACECRAFT:
            raise ValueError(f'unknown spacecraft {s!r}{at}; expected a, b or c')
    twice = sorted({s for s in out if out.count(s) > 1})
    if twice:
        raise ValueError(f'spacecraft {", ".join(twice)} named twice{at}')
    return out


def publisher_of(topic: str) -> str | None:
    """The node that publishes a run topic (topic naming of docs/architecture.md)."""
    parts = topic.strip('/').split('/')
    if not topic:
        return None
    if topic == '/clock' or (len(parts) >= 2 and parts[1] == 'link'):
        return '/link_delay'
    if len(parts) >= 3 and parts[0].startswith('sc_'):
        return f'/{parts[0]}/{parts[1]}'
    return None
