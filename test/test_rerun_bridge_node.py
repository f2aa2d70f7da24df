"""
RerunBridgeNode: real rclpy publishers -> bridge -> .rrd, read back with Rerun's reader.

Private Context and ROS_DOMAIN_ID per test (``conftest.py``), localhost discovery.
"""
import os
import signal
import subprocess
import sys
import time
import warnings

from gear_ros import rosenv, topics
from gear_ros.core import ControllerParams
from gear_ros.io.rerun_sink import close_recording, open_recording
from gear_ros.nodes.qos import GEAR_QOS
from gear_ros.nodes.rerun_bridge import RerunBridgeNode
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rerun.chunk import RrdReader
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros

NS = 1_000_000_000
TIMEOUT = 30.0


def joint_state(t_ns, x=None, v=None, u=None):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t_ns), NS)
    msg.name = [topics.JOINT_NAME]
    msg.position = [] if x is None else [float(x)]
    msg.velocity = [] if v is None else [float(v)]
    msg.effort = [] if u is None else [float(u)]
    return msg


def samples(n, t0_ns=2 * NS + 7):
    k = np.arange(n)
    t = t0_ns + k * 10_000_000
    x = 0.46 + 0.7 * np.sin(0.68 * k * 0.01)
    return t, x, 0.48 * np.cos(0.68 * k * 0.01), 0.1 * x


def read_scalars(path, entity):
    sims, walls, values = [], [], []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if 'Scalars:scalars' not in batch.schema.names:
            continue
        sims.append(batch.column('sim_time').cast('int64').to_numpy())
        walls.append(batch.column('wall_time').cast('int64').to_numpy())
        values.extend(v[0] for v in batch.column('Scalars:scalars').to_pylist())
    if not sims:
        return np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0)
    sim, wall = np.concatenate(sims), np.concatenate(walls)
    order = np.argsort(sim, kind='stable')
    return sim[order], wall[order], np.array(values)[order]


def rows_so_far(path, entity):
    """Count the temporal rows of ``entity`` in an .rrd that may still be being written."""
    if not path.exists():
        return 0
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')          # "RRD file has no footer" while it is open
        try:
            return sum(c.num_rows for c in RrdReader(path).stream()
                       if c.entity_path == entity and not c.is_static)
        except (RuntimeError, ValueError, OSError):   # a chunk half written right now
            return 0


def spin_until(executor, predicate, timeout=TIMEOUT):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, 'timed out'
        executor.spin_once(timeout_sec=0.02)


def handshake(executor, bridge, pub, probe):
    """Publish ``probe`` until the bridge has it: its reader has matched the writer."""
    dropped = bridge.dropped
    deadline = time.monotonic() + TIMEOUT
    while bridge.dropped == dropped:
        assert time.monotonic() < deadline, 'the bridge never received a probe'
        pub.publish(probe)
        for _ in range(5):
            executor.spin_once(timeout_sec=0.01)


def test_bridge_logs_published_values_and_parameter_changes(ros_context, tmp_path):
    path = tmp_path / 'bridge.rrd'
    rec = open_recording(save=path, recording_id='bridge')
    bridge = RerunBridgeNode(rec, context=ros_context)
    source = rclpy.create_node('gear_test_source', context=ros_context)
    controller = rclpy.create_node('gear_controller', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (bridge, source, controller):
        executor.add_node(node)
    try:
        state_pub = source.create_publisher(JointState, topics.STATE, GEAR_QOS)
        force_pub = source.create_publisher(JointState, topics.FEEDBACK_FORCE, GEAR_QOS)
        controller.declare_parameter('g1', 0.1)
        for pub, probe in ((state_pub, joint_state(0)), (force_pub, joint_state(0))):
            handshake(executor, bridge, pub, probe)     # dropped by the bridge, not logged
        t, x, v, u = samples(120)
        wall_start = time.time_ns()

        def received():
            return bridge.sink.samples + len(bridge.sink._state[0])

        for i in range(120):
            if i == 80:
                controller.set_parameters([Parameter('g1', value=0.3)])
                spin_until(executor, lambda: bridge.sink.ctrl.g1 == 0.3)
            state_pub.publish(joint_state(t[i], x[i], v[i], u[i]))
            force_pub.publish(joint_state(t[i] + 1, u=-u[i]))
            spin_until(executor, lambda: received() == i + 1
                       and bridge.sink.forces + len(bridge.sink._force[0]) == i + 1)
        wall_end = time.time_ns()
        dropped = bridge.dropped
        state_pub.publish(joint_state(t[-1] + NS, u=1.0))     # no x, x': dropped, not logged
        spin_until(executor, lambda: bridge.dropped == dropped + 1)
    finally:
        bridge.destroy_node()
        close_recording(rec)
        source.destroy_node()
        controller.destroy_node()
        executor.shutdown()
    assert bridge.sink.ctrl == ControllerParams(g1=0.3)
    for entity, expected in (('/gear/x', x), ('/gear/v', v), ('/gear/u', u)):
        sim, wall, values = read_scalars(path, entity)
        np.testing.assert_array_equal(sim, t)
        np.testing.assert_array_equal(values, expected)
        assert wall_start <= wall.min() and wall.max() <= wall_end
        assert np.all(np.diff(wall) >= 0)
    sim, _, values = read_scalars(path, '/gear/u_cmd')
    np.testing.assert_array_equal(sim, t + 1)
    np.testing.assert_array_equal(values, -u)
    sim, _, marks = read_scalars(path, '/gear/param_marks')
    np.testing.assert_array_equal(sim, [t[0], t[80]])     # initial, then the g1 change
    np.testing.assert_array_equal(marks, [x[0], x[80]])


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT])
def test_signal_closes_the_rrd(domain_id, tmp_path, signum):
    path = tmp_path / 'live.rrd'
    env = rosenv.ros_env(domain_id=domain_id)
    env['CI'] = '1'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'gear_ros.nodes.rerun_bridge', '--save', str(path), '--footer',
         '--ros-args', '--log-level', 'warn'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('gear_test_source', context=context)
    try:
        pub = node.create_publisher(JointState, topics.STATE, GEAR_QOS)
        deadline = time.monotonic() + TIMEOUT
        while pub.get_subscription_count() == 0:
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, 'bridge never subscribed'
            time.sleep(0.05)
        # Warm-up samples (x >= 100) until one reaches the file: the bridge's reader matched.
        warm = 0
        while rows_so_far(path, '/gear/x') == 0:
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, 'no warm-up sample reached the file'
            pub.publish(joint_state(warm * 10_000_000, 100.0 + warm, 0.0, 0.0))
            warm += 1
            time.sleep(0.05)
        t, x, v, u = samples(40, t0_ns=(warm + 1) * 10_000_000)
        for i in range(40):
            pub.publish(joint_state(t[i], x[i], v[i], u[i]))
            time.sleep(0.025)
        # Live data reaches the (unfinished) file within the flush latency, before shutdown.
        deadline = time.monotonic() + TIMEOUT
        while rows_so_far(path, '/gear/x') < 41:
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, 'the bridge did not flush its samples'
            time.sleep(0.1)
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert proc.returncode == 0, out
    cli = os.path.join(os.path.dirname(sys.executable), 'rerun')
    verify = subprocess.run([cli, 'rrd', 'verify', str(path)], env=env, capture_output=True,
                            text=True, timeout=60)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    sim, _, values = read_scalars(path, '/gear/x')
    warmup = values >= 100.0
    assert 1 <= warmup.sum() <= warm
    np.testing.assert_array_equal(sim[warmup], (values[warmup] - 100.0).astype(int) * 10_000_000)
    np.testing.assert_array_equal(sim[~warmup], t)
    np.testing.assert_array_equal(values[~warmup], x)
