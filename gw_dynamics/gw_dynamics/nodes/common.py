"""Helpers the node adapters share."""
from __future__ import annotations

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
