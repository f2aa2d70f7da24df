"""
Controller node ``gear_controller``: ``u = g1 x(t - tau_d) + g2 x'(t - tau_v)`` over ROS.

Each ``/gear/state`` sample ``(t_k, x, x')`` (``t = stamp ns * 1e-9``, sim time) goes into a
``core.DelayBuffer``; the node then publishes the force for step ``k + n`` on
``/gear/feedback_force``, stamped ``t_{k+n}``, computed from the buffer at ``t_{k+n} - tau_d`` and
``t_{k+n} - tau_v`` exactly as the offline ``sampled`` solution computes it (the same compiled
lookup, positions counted in steps; a search by time only while a missing state is within
reach of the delays). ``n`` is the lookahead in whole steps: the loop has ``n`` steps of slack
for the round trip, and the result does not depend on it as long as no command is late (a
lookup depends only on samples up to its interval end, so ``lookahead <= min(tau_d, tau_v)``
is required; a zero delay means no lookahead). ``lookahead = -1`` (default) means as much as
allowed, ``min(tau_d, tau_v, (QoS depth - 2) * dt)`` (the baseline: 102 steps, 102 ms at 1 kHz):
the slack that lets the loop ride out stalls of a process (on this 2-core VM tens of ms, now
and then over 100 ms; the plant pauses its schedule for stalls of its own). ``0`` is
sample-then-act, which in real time adds the round trip (at least one step) to the delays.

On the first state (and whenever stamps go backwards: a plant reset or restart) the history is
the constant state of that sample, and the forces for steps ``k .. k + n`` are published at once.
A repeated stamp (the lockstep plant re-sending while it waits) re-sends the forces already
computed from ``k`` on. Parameter changes apply to the next force computed; the first step
they apply to is logged and kept in :attr:`ControllerNode.changes`. ``d1`` and ``dt`` (to convert
delays from natural periods) and ``max_delay_T`` (the buffer length) are read-only.
"""
from collections import deque
from dataclasses import dataclass
import math
import sys
import time

from gear_ros import topics
from gear_ros.core import (ControllerParams, DelayBuffer, PlantParams, validate_controller,
                           validate_plant)
from gear_ros.core.history import grid_v, grid_x
from gear_ros.core.params import TIME
from gear_ros.nodes import conversions, runtime
from gear_ros.nodes.parameters import check_fields, param, ParamGate
from gear_ros.nodes.qos import DIAGNOSTICS_QOS, GEAR_QOS
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

AUTO = -1.0
# Lookahead in steps at most: the forces for the first n + 1 steps go out at once, and the
# loop QoS history must hold all of them (a lockstep plant must not lose one).
MAX_STEPS = GEAR_QOS.depth - 2
DIAGNOSTICS_S = 1.0
SILENT_S = 2.0            # no state for this long (wall): WARN in diagnostics


@dataclass(frozen=True)
class ControllerLoop:
    """How far ahead of its step each force is computed (ROS-side only)."""

    lookahead: float = param(
        AUTO, 'Compute each force this long before its step (slack for the round trip; '
        'rounded down to whole steps; at most min(tau_d, tau_v) and the QoS depth - 2 steps); '
        f'-1 = auto: min(tau_d, tau_v, {MAX_STEPS} steps)', TIME, (AUTO, 100.0))


def lookahead_time(snapshot):
    """Return the lookahead in time units that ``snapshot`` asks for."""
    plant, ctrl = snapshot['plant'], snapshot['ctrl']
    min_tau = min(ctrl.tau_d(plant), ctrl.tau_v(plant))
    la = snapshot['loop'].lookahead
    return min(min_tau, MAX_STEPS * plant.dt) if la == AUTO else la


def lookahead_steps(snapshot):
    """Return the lookahead in whole steps (never past the shorter delay, even by rounding)."""
    plant, ctrl = snapshot['plant'], snapshot['ctrl']
    n = int(math.floor(lookahead_time(snapshot) / plant.dt + 1e-9))
    return min(n, int(math.floor(min(ctrl.tau_d(plant), ctrl.tau_v(plant)) / plant.dt)))


def _validate(snapshot):
    plant, ctrl, loop = snapshot['plant'], snapshot['ctrl'], snapshot['loop']
    errors = validate_plant(plant) + validate_controller(ctrl, plant) + check_fields(loop)
    if errors:
        return errors
    la = loop.lookahead
    min_tau = min(ctrl.tau_d(plant), ctrl.tau_v(plant))
    if la != AUTO and la < 0.0:
        errors.append(f'lookahead={la:g} must be >= 0 (or -1 for auto)')
    elif la != AUTO and la > min_tau * (1.0 + 1e-12):
        errors.append(f'lookahead={la:g} exceeds min(tau_d, tau_v) = {min_tau:g} (time units): '
                      'a force would need a state from its future')
    elif lookahead_steps(snapshot) > MAX_STEPS:
        errors.append(f'lookahead={la:g} is {lookahead_steps(snapshot)} steps, more than the '
                      f'{MAX_STEPS} forces the loop QoS history (depth {GEAR_QOS.depth}) holds')
    return errors


class ControllerNode(Node):
    """Turn measured states into delayed-feedback force commands (see the module doc)."""

    def __init__(self, **kwargs):
        super().__init__('gear_controller', **kwargs)
        self._gate = ParamGate(
            self, {'plant': (PlantParams, ('d1', 'dt')), 'ctrl': ControllerParams,
                   'loop': ControllerLoop}, _validate, self._on_params, read_only=('d1', 'dt'))
        self._seen = -1
        self._refresh()
        plant = self._gate.snapshot['plant']
        self._dt = plant.dt
        self._capacity_delay = self._ctrl.max_delay_T * plant.period
        warm = DelayBuffer.for_delay(self._capacity_delay, self._dt, 0.0, 0.0, 0.0)
        warm.push(self._dt, 0.0, 0.0)        # compile (or load) the kernels before any state
        warm.lookup(0.5 * self._dt)
        grid_x(warm.x, warm.v, warm.meta, -0.5, self._dt)
        grid_v(warm.v, warm.a, warm.meta, -0.5, self._dt)
        self._buf = None
        self._k_newest = -1
        self._last_cmd = -1
        self._sent = deque()                 # (step, u, x_delayed, v_delayed), steps >= newest
        self._force = conversions.ForceMessage()
        self.changes = []                    # (first step, ControllerParams, lookahead steps)
        self._change_pending = False
        self.stats = {'states': 0, 'commands': 0, 'invalid': 0, 'gaps': 0, 'restarts': 0,
                      'resends': 0, 'errors': 0}
        self._last_state_wall = None
        self._pub = self.create_publisher(conversions.FORCE_MSG, topics.FEEDBACK_FORCE, GEAR_QOS)
        self._diag_pub = self.create_publisher(conversions.DIAGNOSTICS_MSG, topics.DIAGNOSTICS,
                                               DIAGNOSTICS_QOS)
        self.create_subscription(conversions.STATE_MSG, topics.STATE, self._on_state, GEAR_QOS)
        self.create_timer(DIAGNOSTICS_S, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'g1 = {self._ctrl.g1:g}, g2 = {self._ctrl.g2:g}, tau_d = {self._tau_d:.6g}, '
            f'tau_v = {self._tau_v:.6g} (time units), lookahead {self._n} steps', once=True)

    @property
    def lookahead_steps(self):
        """Lookahead in whole steps currently used."""
        return self._n

    def _refresh(self):
        """Pick up a new parameter snapshot (cheap when nothing changed)."""
        if self._gate.version == self._seen:
            return
        first = self._seen < 0
        self._seen = self._gate.version
        snapshot = self._gate.snapshot
        plant = snapshot['plant']
        self._ctrl = snapshot['ctrl']
        self._tau_d = self._ctrl.tau_d(plant)
        self._tau_v = self._ctrl.tau_v(plant)
        self._tau_d_steps = self._tau_d / plant.dt
        self._tau_v_steps = self._tau_v / plant.dt
        self._back = int(math.ceil(max(self._tau_d_steps, self._tau_v_steps))) + 2
        self._n = lookahead_steps(snapshot)
        self._change_pending = not first

    def _on_params(self, snapshot, names):
        merged = {**vars(snapshot['ctrl']), **vars(snapshot['loop'])}
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{n} = {merged[n]}' for n in names if n in merged) + ' (from the next force)')

    def _start(self, k, t, x, v):
        if self._buf is not None:
            self.stats['restarts'] += 1
            self.get_logger().info(f'state stamps went back to t = {t:.6g}: new history')
        self._buf = DelayBuffer.for_delay(self._capacity_delay, self._dt, t, x, v)
        self._k_newest = k
        self._last_cmd = k - 1
        self._gap_at = None                  # step of the newest missing-state gap
        self._sent.clear()

    def _on_state(self, msg):
        parsed = conversions.state_from_msg(msg)
        if parsed is None:
            self.stats['invalid'] += 1
            self.get_logger().warning('ignoring a state without finite position and velocity',
                                      throttle_duration_sec=5.0)
            return
        ns, x, v, _ = parsed
        self.stats['states'] += 1
        self._last_state_wall = time.monotonic()
        self._refresh()
        k = conversions.step_index(ns, self._dt)
        t = ns * 1e-9
        if self._buf is None or k < self._k_newest:
            self._start(k, t, x, v)
        elif k == self._k_newest:
            self._resend(k)
            return
        else:
            if k > self._k_newest + 1:
                self.stats['gaps'] += 1
                self._gap_at = k
            self._buf.push(t, x, v)
            self._k_newest = k
            sent = self._sent
            while sent and sent[0][0] < k:
                sent.popleft()
        self._command_up_to(k + self._n)

    def _command_up_to(self, j_max):
        buf, ctrl, dt = self._buf, self._ctrl, self._dt
        for j in range(self._last_cmd + 1, j_max + 1):
            ns = conversions.stamp_ns(j, dt)
            t = ns * 1e-9
            try:
                if self._gap_at is None or j - self._back >= self._gap_at:
                    # Samples evenly spaced by dt: the offline integrator's arithmetic, bit for
                    # bit (positions in steps from the newest sample, not in seconds).
                    r = j - self._k_newest
                    xd = grid_x(buf.x, buf.v, buf.meta, r - self._tau_d_steps, dt)
                    vd = grid_v(buf.v, buf.a, buf.meta, r - self._tau_v_steps, dt)
                else:                                # a state went missing: search by time
                    xd = buf.lookup(t - self._tau_d)[0]
                    vd = buf.lookup(t - self._tau_v)[1]
            except ValueError as exc:
                self.stats['errors'] += 1
                self.get_logger().error(f'no force for t = {t:.6g}: {exc}',
                                        throttle_duration_sec=5.0)
                return
            u = ctrl.feedback(xd, vd)
            if self._change_pending:
                self._change_pending = False
                self.changes.append((j, ctrl, self._n))
                self.get_logger().info(f'new parameters apply from step {j} (t = {t:.6g})')
            self._pub.publish(self._force.fill(ns, u, xd, vd))
            self._sent.append((j, u, xd, vd))
            self._last_cmd = j
            self.stats['commands'] += 1

    def _resend(self, k):
        self.stats['resends'] += 1
        for j, u, xd, vd in list(self._sent)[:MAX_STEPS]:
            if j >= k:
                self._pub.publish(self._force.fill(conversions.stamp_ns(j, self._dt), u, xd, vd))

    def _publish_diagnostics(self):
        level, message = conversions.OK, 'running'
        if self._last_state_wall is None:
            level, message = conversions.WARN, 'no state received yet'
        elif time.monotonic() - self._last_state_wall > SILENT_S:
            level, message = conversions.WARN, f'no state for more than {SILENT_S:g} s'
        values = {'lookahead_steps': self._n, 'tau_d': self._tau_d, 'tau_v': self._tau_v,
                  'g1': self._ctrl.g1, 'g2': self._ctrl.g2, 'enabled': self._ctrl.enabled,
                  'newest_state_step': self._k_newest, 'last_command_step': self._last_cmd,
                  'last_change_step': self.changes[-1][0] if self.changes else -1}
        values.update({f'{k}_total': v for k, v in self.stats.items()})
        ns = conversions.stamp_ns(max(self._k_newest, 0), self._dt)
        self._diag_pub.publish(conversions.diagnostics(
            ns, 'gear_controller: feedback', level, message, values,
            hardware_id='gear_controller'))


def main(args=None):
    """Entry point of ``ros2 run gear_ros controller``."""
    return runtime.run_node(ControllerNode, args, 'controller')


if __name__ == '__main__':
    sys.exit(main())
