"""Controller node on a real ROS graph: forces from the delay buffer, restarts, parameters."""
import contextlib
import math
import threading
import time

from gear_ros import topics
from gear_ros.core import ControllerParams, DelayBuffer, PlantParams
from gear_ros.nodes import conversions
from gear_ros.nodes.controller import ControllerNode
from gear_ros.nodes.qos import GEAR_QOS
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from support import wait_until

pytestmark = pytest.mark.ros
DT = 0.01
PERIOD = PlantParams().period


def sample(k):
    """Return a smooth synthetic measurement (x, v) at step k."""
    t = k * DT
    return 0.4 + 0.8 * math.sin(0.7 * t) + 0.1 * math.cos(2.3 * t), \
        0.56 * math.cos(0.7 * t) - 0.23 * math.sin(2.3 * t)


class Feeder:
    """Publish states one by one and collect the forces (waits for each answer)."""

    def __init__(self, context):
        self.node = rclpy.create_node('feeder', context=context)
        self.forces = []                         # (step, u, x_delayed, v_delayed)
        self._msgs = conversions.PlantMessages()
        self._pub = self.node.create_publisher(conversions.STATE_MSG, topics.STATE, GEAR_QOS)
        self.node.create_subscription(conversions.FORCE_MSG, topics.FEEDBACK_FORCE,
                                      self._on_force, GEAR_QOS)

    def _on_force(self, msg):
        k = conversions.step_index(conversions.ns_of(msg.header.stamp), DT)
        self.forces.append((k, msg.effort[0], msg.position[0], msg.velocity[0]))

    def send(self, k, x, v, expect=None, timeout=10.0):
        """Publish the state of step k; wait until a force for step ``expect`` arrived."""
        n0 = len(self.forces)
        end = time.monotonic() + timeout
        while True:
            self._msgs.fill(conversions.stamp_ns(k, DT), x, v, 0.0, x, v, 0.0, 0.0)
            self._pub.publish(self._msgs.state)
            until = min(end, time.monotonic() + 0.5)
            while time.monotonic() < until:
                if expect is None or any(f[0] == expect for f in self.forces[n0:]):
                    return
                time.sleep(0.002)
            if time.monotonic() >= end:
                raise TimeoutError(f'no force for step {expect}')


@contextlib.contextmanager
def running(context, **params):
    node = ControllerNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    feeder = Feeder(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(feeder.node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield node, feeder
    finally:
        executor.shutdown(timeout_sec=2.0)
        thread.join(timeout=5.0)
        node.destroy_node()
        feeder.node.destroy_node()


def expected_forces(ctrl, k0, k_last, n):
    """Return forces for steps k0 .. k_last + n from a separate buffer of samples k0 .. k_last."""
    tau_d, tau_v = ctrl.tau_d(PlantParams()), ctrl.tau_v(PlantParams())
    buf = DelayBuffer.for_delay(ctrl.max_delay_T * PERIOD, DT, k0 * DT, *sample(k0))
    for k in range(k0 + 1, k_last + 1):
        buf.push(k * DT, *sample(k))
    out = {}
    for j in range(k0, k_last + n + 1):
        t = j * DT
        xd, vd = buf.lookup(t - tau_d)[0], buf.lookup(t - tau_v)[1]
        out[j] = (ctrl.feedback(xd, vd), xd, vd)
    return out


def test_forces_are_the_buffer_lookups_ahead_by_the_lookahead(ros_context):
    ctrl = ControllerParams(g1=0.3, g2=-0.2, tau_d_T=0.25, tau_v_T=0.5)
    la = 0.07
    with running(ros_context, g1=0.3, g2=-0.2, tau_d_T=0.25, tau_v_T=0.5,
                 lookahead=la) as (node, feeder):
        n = node.lookahead_steps
        assert n == 7
        for k in range(300):
            feeder.send(k, *sample(k), expect=k + n)
        forces = list(feeder.forces)
    steps = [f[0] for f in forces]
    assert sorted(set(steps)) == list(range(0, 300 + n))    # 0 .. n at once, then one each
    assert len(steps) == 300 + n + (n + 1) * node.stats['resends']   # resends: discovery
    want = expected_forces(ctrl, 0, 299, n)
    for j, u, xd, vd in forces:
        assert abs(u - want[j][0]) <= 1e-12, j
        assert abs(xd - want[j][1]) <= 1e-12 and abs(vd - want[j][2]) <= 1e-12, j
    assert want[0][0] == pytest.approx(ctrl.feedback(*sample(0)))    # constant history


def test_repeats_resend_and_older_stamps_restart(ros_context):
    ctrl = ControllerParams()
    with running(ros_context, lookahead=0.03) as (node, feeder):
        n = node.lookahead_steps
        for k in range(100, 150):
            feeder.send(k, *sample(k), expect=k + n)
        before = len(feeder.forces)
        feeder.send(149, *sample(149), expect=None)   # the lockstep plant re-sending
        assert _wait(lambda: len(feeder.forces) >= before + n + 1)
        resent = feeder.forces[before:]
        assert [f[0] for f in resent] == list(range(149, 150 + n))
        assert node.stats['resends'] == 1
        # The plant was reset: stamps go back to 0, constant history from that state.
        feeder.send(0, *sample(0), expect=n)
        assert node.stats['restarts'] == 1
        after = list(feeder.forces[before + n + 1:])
        assert [f[0] for f in after] == list(range(0, n + 1))
    want = expected_forces(ctrl, 0, 0, n)
    assert all(abs(u - want[j][0]) <= 1e-12 for j, u, _, _ in after)
    assert expected_forces(ctrl, 100, 149, n)[149 + n][0] == pytest.approx(
        resent[-1][1], abs=1e-12)


def test_rejected_set_keeps_forces_accepted_set_applies_next_force(ros_context):
    with running(ros_context, lookahead=0.05) as (node, feeder):
        n = node.lookahead_steps
        for k in range(60):
            feeder.send(k, *sample(k), expect=k + n)
        for name, value in [('tau_d_T', 1.5), ('lookahead', 1.5), ('g2', math.nan),
                            ('u_max', -1.0), ('enabled', 0.0)]:
            (res,) = node.set_parameters([Parameter(name, value=value)])
            assert not res.successful, name
        for k in range(60, 80):
            feeder.send(k, *sample(k), expect=k + n)
        (res,) = node.set_parameters([Parameter('g1', value=0.5)])
        assert res.successful
        for k in range(80, 120):
            feeder.send(k, *sample(k), expect=k + n)
        forces = list(feeder.forces)
        changes = list(node.changes)
    assert len(changes) == 1 and changes[0][0] == 80 + n and changes[0][1].g1 == 0.5
    old = expected_forces(ControllerParams(), 0, 119, n)
    new = expected_forces(ControllerParams(g1=0.5), 0, 119, n)
    for j, u, _, _ in forces:
        assert abs(u - (old if j < 80 + n else new)[j][0]) <= 1e-12, j


def _wait(cond, timeout=10.0):
    return wait_until(cond, timeout, poll=0.005)
