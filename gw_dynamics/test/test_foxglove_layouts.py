"""The Foxglove layouts in docs/foxglove are the generator's (gw_dynamics.bag.foxglove_layouts)
and every message path they plot names a topic of the run and a field its message has (a
renamed field fails here, not in the viewer)."""
import json
import re

import pytest

from gw_dynamics.bag.msgdefs import MsgRegistry

foxglove = pytest.importorskip('foxglove.layouts')

from gw_dynamics.bag import foxglove_layouts as FL, live  # noqa: E402
from pathlib import Path  # noqa: E402

DOCS = Path(__file__).resolve().parents[2] / 'docs' / 'foxglove'


def _topic_types() -> dict[str, str]:
    from gw_dfacs.dfacs_module import DfacsModule
    from gw_dynamics.models.plant.module import PlantModule
    from gw_dynamics.models.sensors.module import SensorsModule
    from gw_navigation.navigation_module import NavigationModule
    out = {}
    for m in (PlantModule, SensorsModule, NavigationModule, DfacsModule):
        for port in m.OUTPUTS:
            for sc in 'abc':
                out[f'/sc_{sc}/{port.topic}'] = port.type
    return out


def _paths(node):
    if isinstance(node, dict):
        for k, v in node.items():
            if k in ('value', 'topicPath') and isinstance(v, str) and v.startswith('/'):
                yield v
            else:
                yield from _paths(v)
    elif isinstance(node, list):
        for v in node:
            yield from _paths(v)


def test_the_committed_layouts_are_the_generators(tmp_path):
    FL.write(tmp_path)
    made = sorted(p.name for p in tmp_path.glob('*.json'))
    assert made == sorted(p.name for p in DOCS.glob('*.json'))
    for name in made:
        assert (DOCS / name).read_text() == (tmp_path / name).read_text(), \
            f'docs/foxglove/{name} is stale: python -m gw_dynamics.bag.foxglove_layouts docs/foxglove'


def test_every_plotted_path_is_a_field_of_its_topics_message():
    types = _topic_types()
    reg = MsgRegistry()
    seen = 0
    for p in DOCS.glob('*.json'):
        for path in _paths(json.loads(p.read_text())):
            m = re.match(r'^(/[\w/]+?)(\{[^}]*\})?((?:\.\w+(?:\[\d+\])?)*)$', path)
            assert m, path
            topic, flt, fields = m.groups()
            if topic.startswith(live.LIVE_PREFIX):          # the bridge's own (JSON) channel
                assert topic in {live.errors_topic(sc) for sc in 'abc'}, (p.name, path)
                name = re.match(r'^\.(\w+)\[[0-2]\]$', fields).group(1)
                assert name in live.ERRORS_SCHEMA['properties'], (p.name, path)
                seen += 1
                continue
            assert topic in types, f'{p.name}: {topic} is no topic of the run'
            msg = reg.get(types[topic])
            if flt:
                name = re.match(r'\{(\w+)==', flt).group(1)
                assert name in {f.name for f in msg.fields}, (p.name, path)
            for part in [x for x in fields.split('.') if x]:
                fname, idx = re.match(r'^(\w+)(?:\[(\d+)\])?$', part).groups()
                f = next((f for f in msg.fields if f.name == fname), None)
                assert f is not None, f'{p.name}: {path}: {msg.name} has no field {fname}'
                if idx is not None:
                    assert f.array and (f.array != 'fixed' or int(idx) < f.size), (p.name, path)
                if f.is_nested:
                    msg = reg.get(f.type)
            seen += 1
    assert seen > 40
