"""Random streams: every stream is derived from (run seed, spacecraft, stream id).

Streams are created at ``reset`` of a core, never at import or in constructors shared across
spacecraft (cf. Basilisk issue #411). Stream ids are fixed integers so a renamed variable
never changes the data; ``tests`` check that equal keys repeat and different keys differ.
"""
from __future__ import annotations

import numpy as np

from gw_dynamics.framework.constants import sc_index

# Fixed ids: never renumber (recorded data depends on them).
STREAM_IDS = {
    'star_tracker': 1,
    'grs_readout': 2,
    'mosa_angle': 3,
    'ccd': 4,
    'qpd': 5,
    'paam': 6,
    'srp': 10,
    'thrusters': 11,
    'grs_actuation': 12,
    'mosa_actuation': 13,
    'initial_state': 20,
    'ground_navigation': 21,
    'link': 30,
    'dispersions': 40,
    'grs_readout_lf': 41,
}


def stream(run_seed: int, sc: str | int, name: str, key: int | None = None) -> np.random.Generator:
    """The generator of stream ``name`` of spacecraft ``sc`` for run seed ``run_seed``;
    ``key`` (an integer >= 0) splits a stream into independent sub-streams (one per
    dispersion entry: gw_dynamics.framework.dispersions)."""
    if name not in STREAM_IDS:
        raise KeyError(f'unknown random stream {name!r}; known: {sorted(STREAM_IDS)}')
    if int(run_seed) < 0:
        raise ValueError(f'run seed must be >= 0, got {run_seed}')
    sci = sc if isinstance(sc, int) else sc_index(sc)
    words = [int(run_seed), 1000 + int(sci), STREAM_IDS[name]]
    if key is not None:
        if int(key) < 0:
            raise ValueError(f'stream key must be >= 0, got {key}')
        words.append(int(key))
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(words)))
