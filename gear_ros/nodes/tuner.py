"""
Tuner node ``gear_tuner``: :class:`gear_ros.loop.tuner.Tuner` over ROS.

Inputs: ``/gear/state`` (the measured ``x``, joint ``gear_mesh/measured``, and its sim-time
stamp) and the operating point ``sigma``, ``f0``, ``f``, ``kf`` it was measured at, known
per sample without waiting for the plant's 1 Hz diagnostics: the plant's parameters (the same
params file; changes by hand from the plant's ``/parameter_events``, node ``plant_node``,
applied on arrival) and the operating profile it plays (parameter ``profile``, the same
preset or file as the plant's: the tuner plays it too, per step of the sample's stamp). The
plant's diagnostics are only a fallback when neither is known (``profile`` empty and no
event yet): then the operating point follows them. Callbacks only store; a steady timer
(``TICK_S``) hands the samples to :class:`gear_ros.loop.tuner_host.TunerHost`, which feeds
the tuner and never waits: the model and bo searches run in a worker process (one, spawned
on first use; the compiled model would hold a thread's GIL), and the samples after a window
that needs a search wait for its result, so the decisions do not depend on how long it takes.

Output: each live decision sets ``g1``, ``g2``, ``tau_d_T``, ``tau_v_T`` on the controller through
its ``set_parameters_atomically`` service (all four in one change: with ``set_parameters`` rclpy
applies them one by one, and the controller would run the mixed settings in between, which the
safety test never checked; ``controller`` parameter: the node name) with an asynchronous client:
the executor never waits; while a call is in flight the newest decision waits for it (earlier ones
are dropped, never reordered); a rejected call is logged and the tuner is told the setting in force
(it follows the controller). ``/diagnostics`` (status ``gear_tuner: tuning``, once per wall
second): method, apply policy, current cost, best so far, the setting in force, trials, applied,
rollbacks, unsafe steps rejected.

Parameters: every ``TunerParams`` field (``active``, ``method``, ``apply``, box, rate limits,
margin, ES gains: all can change at run time, e.g. ``ros2 param set /gear_tuner method es``),
the plant's model fields (the model method's plant, read from the same params file; the
operating point: see Inputs) and the controller's tuned fields (the
starting setting); read-only: ``model`` (``ideal`` or the plant's chain preset, ``lab``,
``degraded``: the searches then use the chain model and the chain-aware safety test) and
``optimum_table`` (a table file, :mod:`gear_ros.loop.optimum_table`, that must fit the
plant, box, margin and model; the searches start from it). The work per tick is bounded
(the samples since the last tick and a few stability checks); services and subscriptions
never wait for a search.
"""
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
import multiprocessing
import sys

from gear_ros import topics
from gear_ros.core import ControllerParams, PlantParams, validate_controller, validate_plant
from gear_ros.io.rerun_sink import parameter_event_values
from gear_ros.loop.profiles import load_profile, ProfilePlayer
from gear_ros.loop.tuner import TUNED, Tuner, TunerParams, validate_tuner, with_setting
from gear_ros.loop.tuner_host import TunerHost
from gear_ros.nodes import conversions, runtime
from gear_ros.nodes.parameters import ParamGate
from gear_ros.nodes.qos import DIAGNOSTICS_QOS, GEAR_QOS
from rcl_interfaces.msg import ParameterDescriptor, ParameterEvent
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_parameter_events

TICK_S = 0.05
DIAGNOSTICS_S = 1.0
PLANT_STATUS = 'gear_plant: loop'
OPERATING = ('sigma', 'f0', 'f', 'kf')
CTRL_FIELDS = ('g1', 'g2', 'tau_d_T', 'tau_v_T', 'u_max', 'max_delay_T')


def _validate(snapshot):
    plant, ctrl = snapshot['plant'], snapshot['ctrl']
    return (validate_tuner(snapshot['tuner']) + validate_plant(plant)
            + validate_controller(ctrl, plant))


class TunerNode(Node):
    """Tune the controller's feedback from the measured vibration (see the module doc)."""

    def __init__(self, **kwargs):
        super().__init__('gear_tuner', **kwargs)
        self._gate = ParamGate(
            self, {'tuner': TunerParams,
                   'plant': (PlantParams, ('d1', 'd2', 'eta', 'f0', 'f', 'kf', 'sigma', 'dt')),
                   'ctrl': (ControllerParams, CTRL_FIELDS)},
            _validate, self._on_params, read_only=('dt', 'max_delay_T'))
        target = self._read_only(
            'controller', 'gear_controller', 'Name of the controller node whose parameters '
            'are tuned')
        self._plant_node = self._read_only(
            'plant_node', 'gear_plant', 'Name of the plant node whose parameter events give '
            'the operating point')
        profile_name = self._read_only(
            'profile', '', 'The operating profile the plant plays (the same preset or file as '
            'the profile parameter of the plant; empty: none)')
        model = self._read_only(
            'model', 'ideal', 'The model of the model and bo methods: ideal, or the chain '
            'preset the plant runs (lab, degraded: the chain model and the chain-aware '
            'safety test)')
        table = self._read_only(
            'optimum_table', '', 'An optimum table file (gear-ros tune --build-table) for the '
            'model and bo methods to start from (empty: none)')
        snap = self._gate.snapshot
        self.plant = self._gate_plant = snap['plant']
        profile = load_profile(profile_name, self.plant) if profile_name else None
        self._player = None if profile is None else ProfilePlayer(profile, self.plant)
        self._known = self._player is not None     # else the diagnostics until an event
        self.tuner = Tuner(snap['tuner'], snap['ctrl'], model=model, table=table or None)
        if self.tuner.table is not None and not self.tuner.table.fits_plant(self.plant):
            raise ValueError(f'optimum table {table} was built for another plant')
        if self._player is not None:          # plan along the profile's ramps
            self.tuner.schedule = lambda now, then: self._player.profile.plant_ahead(
                self._player.base, now, then)
        self.host = TunerHost(self.tuner, _WorkerPool())
        self._fed_plant = self.plant           # the operating point of the newest sample
        self._samples = []
        self._client = self.create_client(SetParametersAtomically,
                                          f'/{target}/set_parameters_atomically')
        self._in_flight = None
        self._waiting = None                  # the newest decision not sent yet
        self.sent, self.rejected = [], 0
        self.create_subscription(conversions.STATE_MSG, topics.STATE, self._on_state, GEAR_QOS)
        self.create_subscription(conversions.DIAGNOSTICS_MSG, topics.DIAGNOSTICS,
                                 self._on_diagnostics, DIAGNOSTICS_QOS)
        self.create_subscription(ParameterEvent, topics.PARAMETER_EVENTS,
                                 self._on_parameter_event, qos_profile_parameter_events)
        self._diag_pub = self.create_publisher(conversions.DIAGNOSTICS_MSG, topics.DIAGNOSTICS,
                                               DIAGNOSTICS_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(TICK_S, self._tick, clock=steady)
        self.create_timer(DIAGNOSTICS_S, self._publish_diagnostics, clock=steady)
        self._newest_ns = 0
        self.get_logger().info(f'tuning /{target}: method {self.tuner.params.method}, apply '
                               f'{self.tuner.params.apply}', once=True)

    def _read_only(self, name, default, description):
        """Declare a read-only parameter; return its value."""
        return self.declare_parameter(name, default, ParameterDescriptor(
            description=description, read_only=True)).value

    # ---- callbacks store ----
    def _on_state(self, msg):
        parsed = conversions.measurement_from_msg(msg)
        if parsed is None:
            return
        ns, x, _ = parsed
        if ns <= self._newest_ns and self._samples:
            return                             # a re-sent state (lockstep) or a stray one
        self._newest_ns = ns
        self._samples.append((ns, x))

    def _on_parameter_event(self, msg):
        node, values = parameter_event_values(msg)
        if node.lstrip('/') != self._plant_node.lstrip('/'):
            return
        updates = {n: float(values[n]) for n in OPERATING if n in values}
        if not updates:
            return
        self._known = True
        self.plant = replace(self.plant, **updates)
        if self._player is not None:
            self._player.rebase(self.plant)
        self.get_logger().info('operating point from the plant: ' + ', '.join(
            f'{n} = {v:g}' for n, v in updates.items()))

    def plant_at(self, k):
        """Return the plant parameters of step ``k`` (the profile played on the base)."""
        if self._player is None:
            return self.plant
        # the state stamped k ended step k - 1: the values held over that step
        return replace(self._player.base, **self._player.values_for_step(max(k - 1, 0)))

    def _on_diagnostics(self, msg):
        if self._known:
            return
        for status in msg.status:
            if status.name != PLANT_STATUS:
                continue
            values = {kv.key: kv.value for kv in status.values}
            try:
                updates = {n: float(values[n]) for n in OPERATING if n in values}
            except ValueError:
                continue
            if updates:
                self.plant = replace(self.plant, **updates)

    def _on_params(self, snapshot, names):
        plant = snapshot['plant']
        if plant != self._gate_plant:
            self._gate_plant = plant
            self.plant = replace(self.plant, **{n: getattr(plant, n) for n in names
                                                if hasattr(plant, n)})
            if self._player is not None:
                self._player.rebase(self.plant)
        self.tuner.set_params(snapshot['tuner'])
        if any(n in TUNED for n in names):
            self.tuner.set_ctrl(snapshot['ctrl'])
        self.get_logger().info('tuner parameters changed: ' + ', '.join(names))

    # ---- the tick works ----
    def _tick(self):
        samples, self._samples = self._samples, []
        dt = self.plant.dt
        if self._player is None:
            if samples:
                self.host.push([ns * 1e-9 for ns, _ in samples], [x for _, x in samples],
                               self.plant)
                self._fed_plant = self.plant
        else:
            for ns, x in samples:              # the profile moves the plant every step
                k = conversions.step_index(ns, dt)
                self._fed_plant = self.plant_at(k)
                self.host.push([ns * 1e-9], [x], self._fed_plant)
        for d in self.host.poll():
            setting = ', '.join(f'{n} = {v:.5g}' for n, v in zip(TUNED, d.setting))
            self.get_logger().info(
                f'{d.reason}: {setting} (window cost {d.cost:.5g})'
                + ('' if self.tuner.params.apply == 'live' else ' [log only]'))
            if self.tuner.params.apply == 'live':
                self._waiting = d
        self._send()

    def _send(self):
        if self._in_flight is not None or self._waiting is None:
            return
        if not self._client.service_is_ready():
            return
        d, self._waiting = self._waiting, None
        request = SetParametersAtomically.Request()
        request.parameters = [Parameter(n, value=float(v)).to_parameter_msg()
                              for n, v in zip(TUNED, d.setting)]
        self._in_flight = (d, self._client.call_async(request))
        self._in_flight[1].add_done_callback(self._on_done)

    def _on_done(self, future):
        d, _ = self._in_flight
        self._in_flight = None
        result = future.result()
        ok = result is not None and result.result.successful
        if ok:
            self.sent.append(d)
        else:
            self.rejected += 1
            reasons = '' if result is None else result.result.reason
            self.get_logger().warning(f'the controller rejected {d.setting}: {reasons}')
            self.tuner.set_ctrl(with_setting(self.tuner.ctrl, [getattr(
                self._gate.snapshot['ctrl'], n) for n in TUNED]))
        self._send()

    def _publish_diagnostics(self):
        state = self.tuner.state
        values = {'method': state['method'], 'apply': state['apply'],
                  'active': state['active'], 'cost': state['cost'],
                  **state['setting'],
                  **({f'best_{k}': v for k, v in state['best'].items()
                      if k != 'operating_point'} if state['best'] else {}),
                  **{k: state[k] for k in ('periods', 'windows', 'trials', 'applied',
                                           'rollbacks', 'unsafe_rejected', 'optimisations')},
                  'sent': len(self.sent), 'rejected_by_controller': self.rejected,
                  'searching': self.host.busy, 'samples_waiting': self.host.held,
                  'samples_dropped': self.host.dropped_samples,
                  **{n: getattr(self._fed_plant, n) for n in OPERATING}}
        level = conversions.OK if not self.rejected else conversions.WARN
        message = 'tuning' if state['active'] else 'inactive (measuring only)'
        self._diag_pub.publish(conversions.diagnostics(
            self._newest_ns, 'gear_tuner: tuning', level, message, values,
            hardware_id='gear_tuner'))

    def destroy_node(self):
        """Stop the search worker (a search in progress is abandoned), then the node."""
        self.host.executor.shutdown()
        super().destroy_node()


class _WorkerPool:
    """One spawned worker process for the searches, started on the first one."""

    def __init__(self):
        self._pool = None

    def submit(self, fn, *args):
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context('spawn'))
        return self._pool.submit(fn, *args)

    def shutdown(self):
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None


def main(args=None):
    """Entry point of ``ros2 run gear_ros tuner``."""
    return runtime.run_node(TunerNode, args, 'tuner')


if __name__ == '__main__':
    sys.exit(main())
