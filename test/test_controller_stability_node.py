"""
Controller node: an unstable setting warned about (/rosout) or refused over the parameter service.

The parameter service is called as ``ros2 param set`` calls it (``RosClient``); the warning is
read from ``/rosout``; the diagnostics from ``/diagnostics``.
"""
import contextlib
import threading

from diagnostic_msgs.msg import DiagnosticStatus
from gear_ros import topics
from gear_ros.bringup import RosClient
from gear_ros.core import ControllerParams, PlantParams
from gear_ros.core import stability as st
from gear_ros.nodes.controller import ControllerNode
import pytest
from rcl_interfaces.msg import Log
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from support import wait_until

pytestmark = pytest.mark.ros
NODE = 'gear_controller'
POOR = {'g1': -0.2, 'g2': 0.2, 'tau_d_T': 0.05, 'tau_v_T': 0.05}     # unstable equilibrium


@contextlib.contextmanager
def running(context, **params):
    node = ControllerNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    watcher = rclpy.create_node('rosout_watcher', context=context)
    logs = []
    watcher.create_subscription(Log, '/rosout', lambda m: logs.append(m), QoSProfile(
        depth=1000, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(watcher)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield node, logs
    finally:
        executor.shutdown(timeout_sec=2.0)
        thread.join(timeout=5.0)
        node.destroy_node()
        watcher.destroy_node()


def warnings(logs):
    return [m.msg for m in list(logs) if m.level == Log.WARN and m.name == NODE]


def poor_root():
    ctrl = ControllerParams(**POOR)
    return st.equilibrium_stability(PlantParams(), ctrl).spectrum.rightmost


def test_unstable_setting_is_accepted_with_a_warning_naming_the_root(ros_context, domain_id):
    z = poor_root()
    with running(ros_context) as (node, logs), RosClient(domain_id) as client:
        got = client.set_parameters(NODE, **POOR)
        assert all(ok for ok, _ in got.values()), got
        assert client.get_parameters(NODE, ['g1'])['g1'] == -0.2
        want = f'rightmost root {z.real:.6g} {z.imag:+.6g}i'
        assert wait_until(lambda: any(want in w for w in warnings(logs)), 30.0)
        text = [w for w in warnings(logs) if want in w][-1]
        assert 'equilibrium UNSTABLE' in text
        assert '2 root(s) right of the imaginary axis' in text
        assert 'g1 = -0.2' in text


def test_refuse_unstable_refuses_with_one_line_and_changes_nothing(ros_context, domain_id):
    z = poor_root()
    with running(ros_context, refuse_unstable=True) as (node, logs), \
            RosClient(domain_id) as client:
        steps = client.set_parameters(NODE, g2=0.2, tau_d_T=0.05, tau_v_T=0.05)
        assert all(ok for ok, _ in steps.values()), steps      # each of these is stable
        snapshot, version = node._gate.snapshot, node._gate.version
        ok, reason = client.set_parameters(NODE, g1=-0.2)['g1']   # now it would be 'poor'
        assert not ok
        assert reason.startswith('refused (refuse_unstable is true): equilibrium UNSTABLE')
        assert f'rightmost root {z.real:.6g} {z.imag:+.6g}i' in reason
        assert '\n' not in reason
        assert client.get_parameters(NODE, ['g1'])['g1'] == 0.1        # unchanged
        assert node._gate.snapshot is snapshot and node._gate.version == version
        assert node.loop._pending[1] == snapshot['ctrl'] and node.loop.ctrl.g1 == 0.1
        # A stable change still goes through; so does the unstable one once allowed.
        assert client.set_parameters(NODE, g1=0.2)['g1'][0]
        assert client.set_parameters(NODE, refuse_unstable=False)['refuse_unstable'][0]
        assert client.set_parameters(NODE, g1=-0.2)['g1'][0]
        assert node._gate.snapshot['ctrl'] == ControllerParams(**POOR)
        assert wait_until(lambda: any(f'{z.real:.6g}' in w for w in warnings(logs)), 30.0)


def test_diagnostics_carry_the_root_and_the_margins(ros_context, domain_id):
    with running(ros_context, **POOR) as (node, logs), RosClient(domain_id) as client:
        diag = client.subscribe(topics.DIAGNOSTICS)

        def values():
            for _, msg in reversed(list(diag)):
                for status in msg.status:
                    if status.name == 'gear_controller: feedback':
                        return {kv.key: kv.value for kv in status.values}, status.level
            return None, None

        assert wait_until(lambda: (values()[0] or {}).get('margins') == 'ready', 120.0)
        got, level = values()
    z = poor_root()
    assert got['stability'] == 'UNSTABLE' and level == DiagnosticStatus.WARN
    assert float(got['rightmost_root_real']) == pytest.approx(z.real, rel=1e-5)
    assert float(got['rightmost_root_imag']) == pytest.approx(z.imag, rel=1e-5)
    assert got['n_unstable_roots'] == '2'
    margins = st.margins(PlantParams(), ControllerParams(**POOR), ('g1',), samples=401)
    assert float(got['margin_g1']) == pytest.approx(margins['g1'].distance, rel=1e-5)
