"""The layers of the package: core < loop < nodes, io and cli beside; no cycles (no ROS)."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / 'gear_ros'
ROS = ('rclpy', 'rcl_interfaces', 'sensor_msgs', 'std_msgs', 'std_srvs', 'diagnostic_msgs',
       'rosgraph_msgs', 'builtin_interfaces', 'launch', 'launch_ros')


def _module(path):
    parts = path.relative_to(ROOT.parent).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _imports(path, top_level_only=False):
    """Return the modules imported by ``path`` (module level only if asked)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else ast.walk(tree)
    out = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
            out.update(f'{node.module}.{a.name}' for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


MODULES = {_module(p): p for p in ROOT.rglob('*.py')}


def _internal(path, **kw):
    return {m for m in _imports(path, **kw) if m in MODULES and m != _module(path)}


def test_no_import_cycle():
    graph = {m: _internal(p) for m, p in MODULES.items()}
    state = {}

    def visit(m, stack):
        state[m] = 'open'
        for d in graph[m]:
            if state.get(d) == 'open':
                cycle = stack[stack.index(d):] + [d]
                raise AssertionError('import cycle: ' + ' -> '.join(cycle))
            if d not in state:
                visit(d, stack + [d])
        state[m] = 'done'

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


@pytest.mark.parametrize('layer, allowed', [
    ('gear_ros.core', ('gear_ros.core',)),
    ('gear_ros.loop', ('gear_ros.core', 'gear_ros.loop')),
    ('gear_ros.io', ('gear_ros.core', 'gear_ros.io', 'gear_ros.topics')),
])
def test_lower_layers_import_nothing_above_them(layer, allowed):
    for m, p in MODULES.items():
        if m == layer or m.startswith(layer + '.'):
            bad = {d for d in _internal(p) if not d.startswith(allowed)}
            assert not bad, f'{m} imports {sorted(bad)}'


def test_no_node_imports_another_node():
    nodes = {m for m in MODULES if m.startswith('gear_ros.nodes.')}
    plumbing = {'gear_ros.nodes.runtime', 'gear_ros.nodes.conversions',
                'gear_ros.nodes.parameters', 'gear_ros.nodes.qos'}
    for m in nodes - plumbing:
        bad = {d for d in _internal(MODULES[m]) if d in nodes - plumbing}
        assert not bad, f'{m} imports the node module(s) {sorted(bad)}'


def test_ros_is_imported_at_module_level_only_by_the_node_layer():
    for m, p in MODULES.items():
        if m.startswith(('gear_ros.nodes', 'gear_ros.ros2cli')):
            continue
        ros = {d for d in _imports(p, top_level_only=True) if d.split('.')[0] in ROS}
        assert not ros, f'{m} imports {sorted(ros)} at module level'
