"""
Controller node ``gear_controller``: ``u = g1 x(t - tau_d) + g2 x'(t - tau_v)`` over ROS.

Each ``/gear/state`` sample goes to :class:`gear_ros.loop.ControllerLoop` (the delay line, the
lookahead and the rules for stray states are documented and tested there); every force it
computes goes out on ``/gear/feedback_force``, stamped with the sim time of the step it is
for. Parameters: every ``ControllerParams`` field, ``lookahead`` (``ControllerTiming``), and
the plant's ``d1`` and ``dt`` (to convert delays from natural periods; read-only, like
``max_delay_T``, the history length). Changes apply to the next force computed.
``/diagnostics`` (status ``gear_controller: feedback``, about once per wall second): the
setting, the lookahead, the newest state and last command steps, the plant run followed
(``partner``), and ``*_total`` counters (``foreign_states``: states of another plant run;
``refused_states``: of a partner it refuses, e.g. with another ``dt``: then level ERROR).

Stability (:mod:`gear_ros.loop.stability_monitor`): the plant's ``d2``, ``eta`` and ``f0`` are
parameters here too (the model the equilibrium is judged with; the scenario files set them for
both nodes); ``d1`` and the load ``f0`` follow the plant's states once they report them (an
operating profile's load steps and ramps; :class:`gear_ros.loop.ControllerLoop`), and the
diagnostics say which model was used (``d1``, ``f0``). The diagnostics carry the current
setting's rightmost root
(``rightmost_root_real``, ``rightmost_root_imag``), ``n_unstable_roots`` and the margins
(``margin_<name>``, ``boundary_<name>_below|above``, for ``g1``, ``g2``, ``tau_d_T``,
``tau_v_T``), computed by a low-priority worker process and cached per setting (``pending``
until then); an unstable equilibrium makes the level WARN. A change of the setting is judged
in the parameter callback (the roots only, a few ms): an unstable one is logged as a WARN
naming the rightmost root, or, with ``refuse_unstable`` true, refused with that one-line
reason, changing nothing.
"""
from dataclasses import replace
import sys
import time

from gear_ros import topics
from gear_ros.core import (ControllerParams, ControllerTiming, PlantParams,
                           validate_controller, validate_controller_timing, validate_plant)
from gear_ros.loop import ControllerLoop, WallClock
from gear_ros.loop.identity import force_sender, PlantIdentity
from gear_ros.loop.stability_monitor import setting_key, StabilityGuard, StabilityMonitor
from gear_ros.nodes import conversions, runtime
from gear_ros.nodes.parameters import ParamGate
from gear_ros.nodes.qos import DIAGNOSTICS_QOS, GEAR_QOS
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

DIAGNOSTICS_S = 1.0
SILENT_S = 2.0            # no state for this long (wall): WARN in diagnostics


MODEL_FIELDS = ('d1', 'd2', 'eta', 'f0', 'dt')     # what the stability of the setting needs


def _validate(snapshot):
    plant, ctrl, timing = snapshot['plant'], snapshot['ctrl'], snapshot['loop']
    return (validate_plant(plant) + validate_controller(ctrl, plant)
            or validate_controller_timing(timing, plant, ctrl))


class ControllerNode(Node):
    """Turn measured states into delayed-feedback force commands (see the module doc)."""

    def __init__(self, **kwargs):
        super().__init__('gear_controller', **kwargs)
        self._gate = None
        self.stability = StabilityMonitor()
        self._gate = ParamGate(
            self, {'plant': (PlantParams, MODEL_FIELDS), 'ctrl': ControllerParams,
                   'loop': ControllerTiming, 'guard': StabilityGuard}, self._validate,
            self._on_params, read_only=('d1', 'dt'))
        snapshot = self._gate.snapshot
        self._dt = snapshot['plant'].dt
        self._force = conversions.ForceMessage()
        self._answering = None
        self._pub = self.create_publisher(conversions.FORCE_MSG, topics.FEEDBACK_FORCE, GEAR_QOS)
        self.loop = ControllerLoop(snapshot['plant'], snapshot['ctrl'], snapshot['loop'],
                                   self._send, WallClock(), log=runtime.loop_logger(self),
                                   stability=self.stability)
        self.stats = self.loop.stats
        self.stats['invalid'] = 0
        self._last_state_wall = None
        self._diag_pub = self.create_publisher(conversions.DIAGNOSTICS_MSG, topics.DIAGNOSTICS,
                                               DIAGNOSTICS_QOS)
        self.create_subscription(conversions.STATE_MSG, topics.STATE, self._on_state, GEAR_QOS)
        self.create_timer(DIAGNOSTICS_S, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        loop = self.loop
        self.get_logger().info(
            f'g1 = {loop.ctrl.g1:g}, g2 = {loop.ctrl.g2:g}, tau_d = {loop.tau_d:.6g}, '
            f'tau_v = {loop.tau_v:.6g} (time units), lookahead {loop.n} steps', once=True)
        self._judge(snapshot)

    def _model(self, plant):
        """Return ``plant`` with the load the plant reported (what the loop judges with)."""
        loop = getattr(self, 'loop', None)
        f0 = None if loop is None else loop.followed_f0
        return plant if f0 is None or f0 == plant.f0 else replace(plant, f0=f0)

    def _validate(self, snapshot):
        errors = _validate(snapshot)
        if errors or self._gate is None or not snapshot['guard'].refuse_unstable:
            return errors                                 # at startup: warn only
        old = self._gate.snapshot
        plant = self._model(snapshot['plant'])
        if setting_key(plant, snapshot['ctrl']) == setting_key(self._model(old['plant']),
                                                               old['ctrl']):
            return []                                     # the setting itself is unchanged
        verdict = self.stability.roots(plant, snapshot['ctrl'])
        if verdict.stable:
            return []
        return [f'refused (refuse_unstable is true): {verdict.describe()}']

    def _judge(self, snapshot):
        """Warn when the setting's equilibrium is unstable (roots cached per setting)."""
        plant = self._model(snapshot['plant'])
        self._judged = setting_key(plant, snapshot['ctrl'])
        verdict = self.stability.roots(plant, snapshot['ctrl'])
        if not verdict.stable:
            c = snapshot['ctrl']
            self.get_logger().warning(
                f'g1 = {c.g1:g}, g2 = {c.g2:g}, tau_d_T = {c.tau_d_T:g}, tau_v_T = '
                f'{c.tau_v_T:g}{"" if c.enabled else " (disabled)"}: {verdict.describe()}')
        return verdict

    @property
    def lookahead_steps(self):
        """Lookahead in whole steps currently used."""
        return self.loop.n

    @property
    def changes(self):
        """``(first step, ControllerParams, lookahead steps)`` of every change applied."""
        return self.loop.changes

    def _send(self, j, u, x_delayed, v_delayed):
        partner = self.loop.partner
        if partner != self._answering:
            self._answering = partner
            self._force.set_sender('' if partner is None else
                                   force_sender(partner, self.loop.controller_id))
        self._pub.publish(self._force.fill(conversions.stamp_ns(j, self._dt), u, x_delayed,
                                           v_delayed))

    def _on_params(self, snapshot, names):
        merged = {**{k: getattr(snapshot['plant'], k) for k in MODEL_FIELDS},
                  **vars(snapshot['ctrl']), **vars(snapshot['loop']), **vars(snapshot['guard'])}
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{n} = {merged[n]}' for n in names if n in merged) + ' (from the next force)')
        self.loop.set_params(snapshot['plant'], snapshot['ctrl'], snapshot['loop'])
        if setting_key(self._model(snapshot['plant']), snapshot['ctrl']) != self._judged:
            self._judge(snapshot)

    def _on_state(self, msg):
        parsed = conversions.measurement_from_msg(msg)        # what the sensor measured
        if parsed is None:
            self.stats['invalid'] += 1
            self.get_logger().warning('ignoring a state without finite position and velocity',
                                      throttle_duration_sec=5.0)
            return
        ns, x, v = parsed
        self._last_state_wall = time.monotonic()
        self.loop.on_state(conversions.step_index(ns, self._dt), x, v,
                           PlantIdentity.parse(msg.header.frame_id))

    def _publish_diagnostics(self):
        level, message = conversions.OK, 'running'
        if self._last_state_wall is None:
            level, message = conversions.WARN, 'no state received yet'
        elif time.monotonic() - self._last_state_wall > SILENT_S:
            level, message = conversions.WARN, f'no state for more than {SILENT_S:g} s'
        loop = self.loop
        if loop.refused:
            level, message = conversions.ERROR, loop.refused
        values_partner = {'partner': loop.partner or '', 'controller_id': loop.controller_id}
        values = {'lookahead_steps': loop.n, 'tau_d': loop.tau_d, 'tau_v': loop.tau_v,
                  'g1': loop.ctrl.g1, 'g2': loop.ctrl.g2, 'enabled': loop.ctrl.enabled,
                  'newest_state_step': loop.k_newest, 'last_command_step': loop.last_cmd,
                  'last_change_step': loop.changes[-1][0] if loop.changes else -1}
        values.update(values_partner)
        values.update({'tau_d_T': loop.ctrl.tau_d_T, 'tau_v_T': loop.ctrl.tau_v_T,
                       'd1': loop.plant.d1, 'f0': loop.plant.f0})      # the model judged with
        stability = loop.stability_report()
        values.update(stability)
        if stability.get('stability') == 'UNSTABLE' and level == conversions.OK:
            level, message = conversions.WARN, (
                f'running; equilibrium UNSTABLE (rightmost root '
                f'{stability["rightmost_root_real"]:.4g} '
                f'{stability["rightmost_root_imag"]:+.4g}i)')
        values.update({f'{k}_total': v for k, v in self.stats.items()})
        ns = conversions.stamp_ns(max(loop.k_newest, 0), self._dt)
        self._diag_pub.publish(conversions.diagnostics(
            ns, 'gear_controller: feedback', level, message, values,
            hardware_id='gear_controller'))

    def destroy_node(self):
        """Stop the stability worker, then destroy the node."""
        self.stability.close()
        super().destroy_node()


def main(args=None):
    """Entry point of ``ros2 run gear_ros controller``."""
    return runtime.run_node(ControllerNode, args, 'controller')


if __name__ == '__main__':
    sys.exit(main())
