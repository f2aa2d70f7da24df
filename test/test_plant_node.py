"""Plant node on a real ROS graph: stepping, command timing, parameters, divergence, reset."""
import contextlib
import math
import threading
import time

from gear_ros import topics
from gear_ros.bringup import RosClient
from gear_ros.core import DDEStepper, NO_CONTROL, PlantParams, with_updates
from gear_ros.nodes import conversions
from gear_ros.nodes.plant import PlantNode
from gear_ros.nodes.qos import GEAR_QOS
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from support import wait_until

pytestmark = pytest.mark.ros


@contextlib.contextmanager
def spinning(context, *nodes):
    """Spin ``nodes`` in a background thread; destroy them afterwards."""
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield executor
    finally:
        executor.shutdown(timeout_sec=2.0)
        thread.join(timeout=5.0)
        for node in nodes:
            node.destroy_node()


def forcing(k):
    """Return a known force for step k (open-loop checks)."""
    return 0.3 * math.sin(0.05 * k) + 0.01 * (k % 7)


class Commander:
    """Test node: answers the state stamped t_k with ``law(k)`` stamped t_k (lockstep-style)."""

    def __init__(self, context, law, dt=0.01, stop_at=None):
        self.node = rclpy.create_node('commander', context=context)
        self.law, self.dt, self.stop_at = law, dt, stop_at
        self._msg = conversions.ForceMessage()
        self._pub = self.node.create_publisher(conversions.FORCE_MSG, topics.FEEDBACK_FORCE,
                                               GEAR_QOS)
        self.node.create_subscription(conversions.STATE_MSG, topics.STATE, self._on_state,
                                      GEAR_QOS)

    def _on_state(self, msg):
        ns = conversions.ns_of(msg.header.stamp)
        k = conversions.step_index(ns, self.dt)
        if self.stop_at is None or k < self.stop_at:
            self._pub.publish(self._msg.fill(ns, self.law(k), 0.0, 0.0))


def offline(plant, forces, changes=None):
    """Return (x, v) after each external-force step, with ``changes = {step: plant}``."""
    s = DDEStepper(plant, NO_CONTROL, control='sampled')
    xs, vs = [s.x], [s.v]
    for k, u in enumerate(forces):
        if changes and k in changes:
            s.set_params(plant=changes[k])
        s.step(u)
        xs.append(s.x)
        vs.append(s.v)
    return np.array(xs), np.array(vs)


def states_by_step(inbox, dt=0.01):
    """Return ``{k: (x, v, effort)}`` from collected state messages."""
    out = {}
    for _, m in list(inbox):
        k = conversions.step_index(conversions.ns_of(m.header.stamp), dt)
        out[k] = (m.position[0], m.velocity[0], m.effort[0])
    return out


def lockstep_plant(context, **params):
    overrides = [Parameter('mode', value='lockstep')]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return PlantNode(context=context, parameter_overrides=overrides)


def test_lockstep_open_loop_equals_offline_steps(ros_context, domain_id):
    n = 400
    with RosClient(domain_id) as client:
        states = client.subscribe(topics.STATE)
        te = client.subscribe(topics.TRANSMISSION_ERROR)
        clock = client.subscribe(topics.CLOCK)
        plant = lockstep_plant(ros_context)
        cmd = Commander(ros_context, forcing, stop_at=n)
        with spinning(ros_context, plant, cmd.node):
            assert wait_until(lambda: plant.k >= n)
            assert wait_until(lambda: n in states_by_step(states))
            time.sleep(0.5)
            assert plant.k == n                      # waits for the command of step n
        got = states_by_step(states)
    x, v = offline(PlantParams(), [forcing(k) for k in range(n)])
    ks = sorted(got)
    assert ks[-1] == n and len(ks) >= n - 20         # the first few may precede discovery
    for k in ks:
        assert got[k][0] == x[k] and got[k][1] == v[k], k
        assert got[k][2] == (forcing(k - 1) if k else 0.0), k   # effort: the step that ended
    assert te and {m.data for _, m in te} <= {x[k] for k in ks}
    stamps = {conversions.ns_of(m.clock) for _, m in clock}
    assert stamps and stamps <= {conversions.stamp_ns(k, 0.01) for k in range(n + 1)}


def test_rejected_parameters_leave_parameters_and_state(ros_context):
    stop = 50
    plant = lockstep_plant(ros_context)
    cmd = Commander(ros_context, forcing, stop_at=stop)
    with spinning(ros_context, plant, cmd.node):
        assert wait_until(lambda: plant.k == stop)
        names = plant._gate.names
        before = {n: plant.get_parameter(n).value for n in names}
        state = (plant.k, plant.loop.stepper.x, plant.loop.stepper.v)
        for name, value in [('f', math.nan), ('eta', math.inf), ('eta', 1),
                            ('sigma', 0.7), ('x_limit', 0.5), ('dt', 0.02),
                            ('mode', 'fast'), ('publish_clock', 1.0), ('rate_hz', 0.0),
                            ('max_lag', 0.0), ('max_lag', -0.5), ('max_lag', 11.0)]:
            (res,) = plant.set_parameters([Parameter(name, value=value)])
            assert not res.successful, (name, value)
            assert res.reason
        time.sleep(0.3)
        assert {n: plant.get_parameter(n).value for n in names} == before
        assert (plant.k, plant.loop.stepper.x, plant.loop.stepper.v) == state
        assert plant.plant_params == PlantParams()


def test_parameter_change_applies_from_the_next_step(ros_context, domain_id):
    pause, n = 60, 200
    with RosClient(domain_id) as client:
        states = client.subscribe(topics.STATE)
        plant = lockstep_plant(ros_context)
        cmd = Commander(ros_context, forcing, stop_at=pause)
        with spinning(ros_context, plant, cmd.node):
            assert wait_until(lambda: plant.k == pause)
            (res,) = plant.set_parameters([Parameter('f', value=0.6)])
            assert res.successful, res.reason
            cmd.stop_at = n                  # the waiting plant re-sends the state of `pause`
            assert wait_until(lambda: plant.k == n)
            assert wait_until(lambda: n in states_by_step(states))
        got = states_by_step(states)
    base = PlantParams()
    x, v = offline(base, [forcing(k) for k in range(n)],
                   changes={pause: with_updates(base, f=0.6)})
    x_old, _ = offline(base, [forcing(k) for k in range(n)])
    for k in range(pause + 1, n + 1):
        assert got[k][0] == x[k], k
    assert abs(got[n][0] - x_old[n]) > 1e-3                 # the change did something


def _diagnostic(client, predicate, timeout=10.0):
    msg = client.wait_for(topics.DIAGNOSTICS, lambda m: m.status[0].name.startswith(
        'gear_plant') and predicate(m.status[0]), timeout=timeout)
    return None if msg is None else msg.status[0]


def test_divergence_stops_reports_and_resets(ros_context, domain_id):
    with RosClient(domain_id) as client:
        states = client.subscribe(topics.STATE)
        plant = lockstep_plant(ros_context, x_limit=1.0)
        cmd = Commander(ros_context, lambda k: 5.0)        # pushes |x| past x_limit = 1
        with spinning(ros_context, plant, cmd.node):
            assert wait_until(lambda: plant.status == 'diverged')
            k_div = plant.k
            status = _diagnostic(client, lambda s: s.level == conversions.ERROR)
            assert status is not None and 'diverged' in status.message
            values = {kv.key: kv.value for kv in status.values}
            assert values['status'] == 'diverged' and float(values['max_abs_x']) <= 1.0
            time.sleep(0.3)
            assert plant.k == k_div                        # integration stopped
            ok, _ = client.trigger('/gear_plant/reset')
            assert ok
            assert wait_until(lambda: plant.status == 'diverged' and plant.stats[
                'restarts'] == 1)                          # restarted, diverged again
            n_limited = len(states)
            (res,) = plant.set_parameters([Parameter('x_limit', value=1e3)])
            assert res.successful
            assert wait_until(lambda: plant.stats['restarts'] == 2 and plant.k > 100)
            assert plant.status == 'running'
        xs = [m.position[0] for _, m in states] + [m.velocity[0] for _, m in states]
        assert all(math.isfinite(x) for x in xs)
        assert max(abs(m.position[0]) for _, m in list(states)[:n_limited]) <= 1.0


def test_realtime_times_out_to_zero_force_and_resumes(ros_context, domain_id):
    # The timeout rules are the loop's (test_loop.py, fake clock); over DDS: the realtime
    # subscription path, the diagnostics and the states' effort, without timing bounds.
    rate = 400.0
    with RosClient(domain_id) as client:
        states = client.subscribe(topics.STATE)
        plant = PlantNode(context=ros_context, parameter_overrides=[
            Parameter('rate_hz', value=rate), Parameter('command_timeout', value=0.2),
            Parameter('wait_for_controller', value=0.0)])
        sender = rclpy.create_node('sender', context=ros_context)
        pub = sender.create_publisher(conversions.FORCE_MSG, topics.FEEDBACK_FORCE, GEAR_QOS)
        force = conversions.ForceMessage()
        with spinning(ros_context, plant, sender):
            status = _diagnostic(client, lambda s: s.level == conversions.WARN
                                 and 'no force commands' in s.message)
            assert status is not None
            # Commands come (hand-made, without a sender: accepted while no controller is
            # known): a constant force for the steps ahead of the plant.

            def feed():
                for j in range(plant.k + 5, plant.k + 15):
                    pub.publish(force.fill(conversions.stamp_ns(j, 0.01), 0.125, 0.0, 0.0))
                return any(m.effort[0] == 0.125 for _, m in list(states))

            assert wait_until(feed, poll=0.005)
            assert plant.stats['timeouts'] == 1
            # Silence again: zero force once command_timeout has passed.
            assert wait_until(lambda: plant.stats['timeouts'] == 2)
            assert wait_until(lambda: list(states)[-1][1].effort[0] == 0.0)
        efforts = [m.effort[0] for _, m in states]
        assert set(efforts) <= {0.0, 0.125}


def test_fast_mode_runs_unpaced_without_waiting(ros_context, domain_id):
    with RosClient(domain_id) as client:
        states = client.subscribe(topics.STATE)
        plant = PlantNode(context=ros_context, parameter_overrides=[
            Parameter('mode', value='fast'), Parameter('wait_for_controller', value=0.0),
            Parameter('wait_for_subscribers', value=0)])
        with spinning(ros_context, plant):
            assert wait_until(lambda: plant.k >= 3000)
            k_seen = plant.k
        got = states_by_step(states)
    assert plant.stats['late'] == 0                   # no commands at all: not "late"
    x, v = offline(PlantParams(), [0.0] * k_seen)
    ks = [k for k in got if k <= k_seen]
    assert len(ks) > 1000
    assert all(got[k][0] == x[k] and got[k][2] == 0.0 for k in ks)
