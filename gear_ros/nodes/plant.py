"""
Plant node ``gear_plant``: the gear DDE stepped by :class:`gear_ros.loop.PlantLoop`, over ROS.

Sim time: one second of ``/clock`` (and of every stamp) is one unit of the model's
dimensionless time; step ``k`` is at ``t_k = k dt``. At ``t_k`` the plant publishes the state
``(x_k, x'_k)`` (``/clock``, ``/gear/state``, ``/gear/transmission_error``), takes the force
command stamped ``t_k`` (``/gear/feedback_force``, matched by step index) and integrates one RK4
step holding it. Pacing (``mode``: realtime, lockstep, fast), late commands, the
``command_timeout`` fallback, stall pauses (``max_lag``), the start gate, resets and divergence
are the loop's (:mod:`gear_ros.loop.plant_loop`, where they are documented and tested on a fake
clock); this node only wires them to ROS: parameters (every ``PlantParams`` and
``PlantTiming`` field, ``dt`` and ``mode`` read-only; the sensor, actuator and load chains as
``sensor.*``, ``actuator.*``, ``load.*`` and ``seed``, ideal by default), topics, QoS,
messages, threads.

Threads: in ``realtime`` and ``fast`` a loop thread runs the schedule and takes the force
commands from the subscription itself (arrival time from the middleware's receive stamp; no
hand-off to the executor thread); the executor serves parameters, ``~/reset``
(``std_srvs/Trigger``) and ``/diagnostics``. In ``lockstep`` the subscription callback drives
the steps.

``/diagnostics`` (status ``gear_plant: loop``, about once per wall second, stamped with sim
time): ``mode``, ``status``, ``sim_time``, ``step``; over the last window
``achieved_rate_hz``, ``real_time_factor``, ``rate_reached``, ``late_commands``,
``late_fraction``, ``command_age_mean_steps`` and ``max_behind_ms``; ``command_lead_p50/p01/
min_ms`` (wall time from a force's arrival to its step's deadline, last 8192 forces; negative:
it came late), ``first_late_step``, ``max_abs_x`` and ``*_total`` counters (``rejected_ahead``:
commands stamped beyond any lookahead; ``foreign_commands``: forces of another run or
controller), ``run_id`` and ``state_publishers``; the operating point ``sigma``, ``f0``,
``f``, ``kf``, ``forcing_phase``, ``profile`` and ``profile_segment`` (parameter ``profile``,
read-only: an operating profile the loop plays, :mod:`gear_ros.loop.profiles`). Level ERROR
when diverged, WARN while forces
time out, while lockstep waits, when ``rate_hz`` is not reached, when another node publishes
states too, or above 1 % late commands.
"""
import sys
import threading
import time

from gear_ros import topics
from gear_ros.core import PlantParams, PlantTiming, validate_plant, validate_timing
from gear_ros.loop import PlantLoop, WallClock
from gear_ros.loop.actuator import ActuatorParams, validate_actuator
from gear_ros.loop.identity import parse_force_sender
from gear_ros.loop.load import LoadParams, validate_load
from gear_ros.loop.offline import ChainSeed, validate_seed
from gear_ros.loop.plant_loop import RESEND_S
from gear_ros.loop.profiles import load_profile
from gear_ros.loop.sensor import SensorParams, validate_sensor
from gear_ros.nodes import conversions, runtime
from gear_ros.nodes.parameters import ParamGate
from gear_ros.nodes.qos import CLOCK_QOS, DIAGNOSTICS_QOS, GEAR_QOS
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import Trigger

DIAGNOSTICS_S = 1.0       # wall seconds between /diagnostics messages
LEVELS = {'ok': conversions.OK, 'warn': conversions.WARN, 'error': conversions.ERROR}


# Parameter groups: the model and the loop timing, and the chains under their namespaces.
GROUPS = {'plant': PlantParams, 'timing': PlantTiming,
          'sensor': (SensorParams, None, 'sensor.'),
          'actuator': (ActuatorParams, None, 'actuator.'),
          'load': (LoadParams, None, 'load.'), 'seed': ChainSeed}


def _validate(snapshot):
    plant = snapshot['plant']
    return (validate_plant(plant) + validate_timing(snapshot['timing'])
            + validate_sensor(snapshot['sensor'], plant.dt)
            + validate_actuator(snapshot['actuator'], plant.dt)
            + validate_load(snapshot['load'], plant.kf) + validate_seed(snapshot['seed']))


def _chains(snapshot):
    return (snapshot['sensor'], snapshot['actuator'], snapshot['load'], snapshot['seed'].seed)


def _taken_by_the_loop(msg):
    """Subscription callback never called: the loop thread takes the forces."""


class PlantNode(Node):
    """Integrate the gear DDE at a fixed step and publish its state (see the module doc)."""

    def __init__(self, **kwargs):
        super().__init__('gear_plant', **kwargs)
        self._gate = ParamGate(self, GROUPS, _validate, self._on_params)
        plant, timing = self._gate.snapshot['plant'], self._gate.snapshot['timing']
        profile_name = self.declare_parameter(
            'profile', '', ParameterDescriptor(
                description='Operating profile played from t = 0: a preset (run_up, '
                'load_step) or a YAML file; empty: none', read_only=True)).value
        profile = load_profile(profile_name, plant) if profile_name else None
        self._mode = timing.mode
        self._dt = plant.dt
        log = self.get_logger()
        started = time.monotonic()
        log.info('preparing the integrator (the first start after an install compiles it: '
                 'up to a minute)', once=True)
        self._msgs = conversions.PlantMessages()
        self._identity = None
        self._clock_pub = self.create_publisher(conversions.CLOCK_MSG, topics.CLOCK, CLOCK_QOS)
        self._state_pub = self.create_publisher(conversions.STATE_MSG, topics.STATE, GEAR_QOS)
        self._te_pub = self.create_publisher(conversions.TE_MSG, topics.TRANSMISSION_ERROR,
                                             GEAR_QOS)
        self._diag_pub = self.create_publisher(conversions.DIAGNOSTICS_MSG, topics.DIAGNOSTICS,
                                               DIAGNOSTICS_QOS)
        self.loop = PlantLoop(plant, timing, WallClock(), self._publish, poll=self._take_forces,
                              subscribers=self._state_pub.get_subscription_count,
                              log=runtime.loop_logger(self), chains=_chains(self._gate.snapshot),
                              profile=profile)
        self._force_sub = self.create_subscription(
            conversions.FORCE_MSG, topics.FEEDBACK_FORCE,
            self._on_force if self._mode == 'lockstep' else _taken_by_the_loop, GEAR_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DIAGNOSTICS_S, self._publish_diagnostics, clock=steady)
        self.last_diagnostics = {}
        log.info(f'mode {self._mode}, dt = {self._dt:g} (sim s per step), '
                 + (f'{timing.rate_hz:g} steps per wall second' if self._mode == 'realtime'
                    else 'unpaced') + f'; ready after {time.monotonic() - started:.1f} s',
                 once=True)
        self._stop = threading.Event()
        self._thread = None
        if self._mode == 'lockstep':
            self.create_timer(RESEND_S, self._on_resend_timer, clock=steady)
            self.loop.publish_state()
        else:
            self._thread = threading.Thread(target=self._run, name='gear_plant_loop',
                                            daemon=True)
            self._thread.start()

    @property
    def subscriptions(self):
        """Yield the subscriptions for executors: not the force one in realtime and fast."""
        for sub in super().subscriptions:
            if self._mode == 'lockstep' or sub is not getattr(self, '_force_sub', None):
                yield sub

    # ---- read-only views for tests, diagnostics and the bench ----
    @property
    def k(self):
        """Index of the current step (the state at ``t_k`` has been published)."""
        return self.loop.k

    @property
    def status(self):
        """Return ``'running'`` or ``'diverged'``."""
        return self.loop.status

    @property
    def plant_params(self):
        """``PlantParams`` in use."""
        return self.loop.plant

    @property
    def stats(self):
        """Loop and command counters (``steps``, ``late``, ``timeouts``, ``overruns``, ...)."""
        return {**self.loop.commands.stats, **self.loop.stats}

    @property
    def late_steps(self):
        """Return the first late steps since the last (re)start."""
        return self.loop.late_steps

    def destroy_node(self):
        """Stop the loop thread, then destroy the node."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        return super().destroy_node()

    # ---- ROS side of the loop's callbacks ----
    def _publish(self, k, x, v, u, xm, vm, u_cmd, u_applied):
        identity = self.loop.identity
        if identity is not self._identity:
            self._identity = identity
            self._msgs.set_identity(identity.encode())
        self._msgs.fill(conversions.stamp_ns(k, self._dt), x, v, u, xm, vm, u_cmd,
                        u_applied)
        if self.loop.timing.publish_clock:
            self._clock_pub.publish(self._msgs.clock)
        self._state_pub.publish(self._msgs.state)
        self._te_pub.publish(self._msgs.te)

    def _accept(self, msg, arrival):
        parsed = conversions.force_from_msg(msg)
        if parsed is None:
            self.loop.stats['invalid'] += 1
            self.get_logger().warning('ignoring a force command without a finite effort[0]',
                                      throttle_duration_sec=5.0)
            return
        self.loop.accept(conversions.step_index(parsed[0], self._dt), parsed[1], arrival,
                         parse_force_sender(msg.header.frame_id))

    def _take_forces(self):
        """Realtime and fast: take every force queued (arrival: when the middleware got it)."""
        handle = self._force_sub.handle
        with handle:
            while True:
                taken = handle.take_message(conversions.FORCE_MSG, False)
                if taken is None:
                    return
                received = taken[1]['received_timestamp']
                now = time.monotonic()
                age = 1e-9 * (time.time_ns() - received) if received else 0.0
                self._accept(taken[0], now - min(max(age, 0.0), 1.0))

    def _run(self):
        try:
            self.loop.run(self._stop)
        except Exception as exc:                     # noqa: B902 (report, never die silently)
            if self.context.ok() and not self._stop.is_set():
                self.get_logger().fatal(f'plant loop stopped: {exc!r}')
                raise

    # ---- executor callbacks ----
    def _on_params(self, snapshot, names):
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{n} = {self.get_parameter(n).value}' for n in names) + ' (from the next step)')
        self.loop.set_params(snapshot['plant'], snapshot['timing'])
        self.loop.set_chains(snapshot['sensor'], snapshot['actuator'], snapshot['load'])
        if self._mode == 'lockstep':
            self.loop.boundary()
            self.loop.lockstep_advance()

    def _on_reset(self, request, response):
        self.loop.request_reset()
        if self._mode == 'lockstep':
            self.loop.boundary()
            self.loop.lockstep_advance()
        response.success = True
        response.message = 'restarting from the initial state at the next step'
        return response

    def _on_force(self, msg):
        self._accept(msg, time.monotonic())
        self.loop.lockstep_advance()

    def _on_resend_timer(self):
        self.loop.resend_if_idle()

    def _publish_diagnostics(self):
        level, message, values = self.loop.diagnostics()
        publishers = self.count_publishers(topics.STATE)
        values['run_id'] = self.loop.run_id
        values['state_publishers'] = publishers
        if publishers > 1 and level == 'ok':
            level, message = 'warn', (f'{publishers} publishers on {topics.STATE}: another '
                                      'plant or a replay shares the loop topics')
            self.get_logger().warning(message, throttle_duration_sec=10.0)
        if level == 'warn' and not values['rate_reached']:
            self.get_logger().warning(message, throttle_duration_sec=10.0)
        self._diag_pub.publish(conversions.diagnostics(
            conversions.stamp_ns(values['step'], self._dt), 'gear_plant: loop', LEVELS[level],
            message, values, hardware_id='gear_plant'))
        self.last_diagnostics = values


def main(args=None):
    """Entry point of ``ros2 run gear_ros plant``."""
    return runtime.run_node(PlantNode, args, 'plant')


if __name__ == '__main__':
    sys.exit(main())
