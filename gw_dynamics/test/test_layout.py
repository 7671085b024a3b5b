"""The house rules of the code layout (docs/architecture.md section 1), checked on the sources:
numeric cores never import rclpy, the runtime names no flight package (it discovers them
through the registry), the layers of gw_dynamics import downwards only, and the installed
packages register what the runner needs."""
import ast
import re
from pathlib import Path

import pytest

from gw_dynamics.framework import registry

REPO = Path(__file__).resolve().parents[2]
DYN = REPO / 'gw_dynamics' / 'gw_dynamics'
FLIGHT = ('gw_navigation', 'gw_dfacs')


def sources(root: Path):
    return sorted(p for p in root.rglob('*.py') if '__pycache__' not in p.parts)


def imports(path: Path) -> set[str]:
    """Every module a source file imports (absolute names; the code has no relative imports)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f'{path}: relative import'
            out.add(node.module)
            out.update(f'{node.module}.{a.name}' for a in node.names)
    return out


def strings(path: Path) -> list[str]:
    return [n.value for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)]


def rel(p: Path) -> str:
    return str(p.relative_to(REPO))


def test_only_node_files_import_rclpy():
    """rclpy (the middleware) is imported only in files named *_node.py: the ROS layer's node
    files, the bag's transport nodes, the flight node adapters. Every other file (the numeric
    cores, the framework, bag storage, the runner) is free of it, and a file's name says
    which kind it is."""
    offenders, node_files = [], []
    for pkg in ('gw_dynamics', 'gw_navigation', 'gw_dfacs'):
        for f in sources(REPO / pkg / pkg):
            if any(m == 'rclpy' or m.startswith('rclpy.') for m in imports(f)):
                (node_files if f.name.endswith('_node.py') else offenders).append(rel(f))
    assert offenders == []
    # and the node files live in the ROS layer, the bag's transport or a flight package's top
    # level (its node adapter), never among the models, the framework or the evaluation
    places = ('gw_dynamics/gw_dynamics/ros/', 'gw_dynamics/gw_dynamics/bag/transport/')
    assert [f for f in node_files if not f.startswith(places)
            and not re.fullmatch(r'gw_(navigation|dfacs)/gw_\1/\w+_node\.py', f)] == []
    # the rule has something to bite on: the middleware is where the names say it is
    assert {'gw_dynamics/gw_dynamics/ros/executor_node.py',
            'gw_dynamics/gw_dynamics/ros/ports_node.py',
            'gw_dynamics/gw_dynamics/ros/step_node.py',
            'gw_dynamics/gw_dynamics/bag/transport/recorder_node.py'} <= set(node_files)


def test_the_runtime_names_no_flight_package():
    """gw_dynamics neither imports nor names gw_navigation / gw_dfacs (a package name, a module
    path, an entry 'module:name' in a string): the runner finds them through their
    registration, so the arrows point down."""
    ref = re.compile(r'^(gw_navigation|gw_dfacs)(\.\w+)*(:\w+)?$')
    offenders = []
    for f in sources(DYN):
        offenders += [f'{rel(f)}: imports {m}' for m in imports(f) if m.split('.')[0] in FLIGHT]
        offenders += [f'{rel(f)}: names {s!r}' for s in strings(f) if ref.match(s)]
    assert offenders == []


# layer -> the gw_dynamics layers it may import (framework is the floor; the message codec
# of bag/ is the contract's records, so framework/module.py may use it)
ALLOWED = {
    'framework': {'framework', 'bag.codec', 'bag.msgdefs'},
    'bag': {'framework', 'bag'},                       # storage: never its transport
    'models': {'framework', 'models'},
    'ros': {'framework', 'bag', 'models', 'ros'},
    'bag.transport': {'framework', 'bag', 'bag.transport', 'ros'},
    'runner': {'framework', 'bag', 'bag.transport', 'models', 'ros', 'runner'},
}


def layer_of(f: Path) -> str:
    parts = f.relative_to(DYN).parts
    if parts[:2] == ('bag', 'transport'):
        return 'bag.transport'
    return parts[0] if len(parts) > 1 else ''


@pytest.mark.parametrize('layer', sorted(ALLOWED))
def test_layers_import_downwards(layer):
    bad = []
    for f in sources(DYN):
        if layer_of(f) != layer:
            continue
        for m in imports(f):
            if not m.startswith('gw_dynamics.'):
                continue
            parts = m.split('.')
            target = 'bag.transport' if parts[1:3] == ['bag', 'transport'] else parts[1]
            if target == 'bag' and len(parts) > 2 and parts[2] in ('codec', 'msgdefs'):
                target = f'bag.{parts[2]}'
            allowed = ALLOWED[layer] | ({'bag.codec', 'bag.msgdefs'} if 'bag' in ALLOWED[layer]
                                        else set())
            if target not in allowed:
                bad.append((rel(f), m))
    assert bad == []


def test_every_model_folder_has_its_readme():
    for d in sorted((DYN / 'models').iterdir()):
        if d.is_dir() and d.name != '__pycache__':
            assert (d / 'README.md').is_file(), d
            assert (d / 'core.py').is_file(), d


def test_the_registry_knows_every_role_of_a_run():
    roles = registry.roles()
    assert registry.spacecraft_roles() == ('plant', 'sensors', 'navigation', 'dfacs')
    assert registry.run_roles() == ('link_delay', 'recorder')
    assert {r: roles[r].world for r in roles} == {
        'plant': 'truth', 'sensors': 'truth', 'link_delay': 'truth', 'navigation': 'flight',
        'dfacs': 'flight', 'recorder': 'run', 'player': 'run'}
    for r in roles.values():                     # every entry loads
        assert registry.load_entry(r.node).__name__ == r.node.rsplit(':', 1)[1]
        if r.module:
            assert registry.module_class(r.name).ROLE == r.name
    assert [p.name for p in registry.packages()] == ['gw_dynamics', 'gw_navigation', 'gw_dfacs']
    assert registry.hook('metrics') is not None and registry.hook('report') is not None
    assert registry.hook('no such hook') is None
    assert registry.role_world('launcher') == 'run'


def test_a_role_registered_twice_is_an_error(monkeypatch):
    dup = registry.Package('gw_other', 30, roles=(registry.Role(
        'plant', 'truth', 'x', 'x:X'),))
    real = registry.packages()
    monkeypatch.setattr(registry, 'packages', lambda: (*real, dup))
    registry.roles.cache_clear()
    try:
        with pytest.raises(registry.RegistryError, match='role plant is registered twice'):
            registry.roles()
    finally:
        monkeypatch.undo()
        registry.roles.cache_clear()


def test_a_bad_world_is_refused():
    with pytest.raises(registry.RegistryError, match="world 'universe'"):
        registry.Role('x', 'universe', 'x', 'x:X')
