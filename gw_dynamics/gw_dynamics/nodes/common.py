"""Helpers the node adapters share (rclpy-free, but only used by nodes)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .. import quaternion as Q
from ..params import ConfigError, get_str
from ..seeds import sc_index


def spacecraft_of(node) -> int:
    """Spacecraft index of a node: parameter ``spacecraft_id`` or its namespace ``/sc_x``."""
    sc = get_str(node.params, 'spacecraft_id', '')
    if not sc:
        ns = node.get_namespace().strip('/')
        if not ns.startswith('sc_'):
            raise ConfigError(f'{node.fqn}: cannot tell the spacecraft: set parameter '
                              "'spacecraft_id' or run it in namespace /sc_a, /sc_b or /sc_c")
        sc = ns[3:]
    return sc_index(sc)


def cache_dir(params) -> Path:
    d = get_str(params, 'run.cache_dir', '')
    if d:
        return Path(d)
    repo = os.environ.get('GW_REPO')
    return Path(repo) / '.cache' / 'ephemeris' if repo else Path.home() / '.cache' / 'gw_pointing'


def ephemeris_for(params, clock):
    """The run's ephemeris (computed once per configuration, cached on disk)."""
    from ..orbits import Ephemeris, OrbitConfig
    cfg = OrbitConfig.from_params(params)
    span = clock.duration_ns / 1e9
    return Ephemeris.load_or_compute(cfg, -60.0, span + 60.0, cache_dir(params))


def quat(rec) -> np.ndarray:
    """geometry_msgs/Quaternion record -> [w, x, y, z]."""
    return np.array([rec['w'], rec['x'], rec['y'], rec['z']], dtype=float)


def set_quat(rec, q) -> None:
    rec['x'], rec['y'], rec['z'], rec['w'] = float(q[1]), float(q[2]), float(q[3]), float(q[0])


def check_quat(rec, what: str) -> np.ndarray:
    return Q.check_unit(quat(rec), what=what)
