"""
Plant node ``gear_plant``: integrate the gear DDE one step of ``dt`` per tick.

Sim time: one second of ``/clock`` (and of every stamp) is one unit of the model's
dimensionless time; step ``k`` is at ``t_k = k dt``. At ``t_k`` the plant publishes the state
``(x_k, x'_k)`` (``/clock``, ``/gear/state``, ``/gear/transmission_error``), takes the force
command stamped ``t_k`` (``/gear/feedback_force``, matched by step index), and integrates one RK4
step holding that force (``core.DDEStepper``, external force). A command that is not there at
the start of its step is *late*: the newest command received so far is held instead. No command
at all for ``command_timeout`` wall seconds: zero force, a warning, and closed loop again as soon
as commands return. Message fields are defined in :mod:`gear_ros.nodes.conversions`.

Modes (``mode``, read-only):

* ``realtime``: a loop thread paces steps by the wall clock at ``rate_hz`` steps per second
  (absolute deadlines ``t_start + n / rate_hz``; a step may run up to 1 ms early, so at
  1 kHz the thread wakes every other step). After a stall of the process or the VM (on this
  2-core VM a bare sleep loop stalls for tens of ms, the plant for up to hundreds, now and
  then: ``bench/bench_stalls.py``) the missed steps are caught up as fast as possible while
  the commands held can cover them; a step that starts
  further behind than ``max_lag`` (auto: half the lead of the newest command held, the slack
  the controller's lookahead leaves) restarts the schedule from now instead: sim time pauses
  for the stall, like a simulator whose real-time factor drops, and the controller keeps its
  full lookahead (racing on would leave it no time for the states it has not seen). Counted in
  ``overruns_total`` and ``paused_ms_total``. The real-time factor is ``rate_hz * dt`` while
  on schedule.
* ``lockstep``: no pacing; step ``k`` is taken when its command arrives (event driven, from the
  subscription), so the run is deterministic and equals the offline ``sampled`` solution. While
  waiting the current state is re-sent every 0.2 s (discovery, controller restarts). The first
  step waits for ``wait_for_subscribers`` state subscriptions too (at most
  ``wait_for_controller`` seconds).
* ``fast``: the loop thread steps as fast as it can and never waits for commands.

In ``realtime`` and ``fast`` the clock starts (at start and after a reset) once the force for
``t = 0`` is there and ``/gear/state`` has ``wait_for_subscribers`` matched subscriptions, or
after ``wait_for_controller`` seconds, so that a loop started together with its controller
begins exactly like the offline solution and a recorder sees it from ``t = 0``.

Parameters: every ``PlantParams`` field (``dt`` read-only) plus ``mode``, ``rate_hz``,
``command_timeout``, ``max_lag``, ``publish_clock``, ``wait_for_controller`` and
``wait_for_subscribers``;
changes apply at the next step boundary; rejected values change nothing. Divergence
(``|x| > x_limit`` or non-finite) stops the integration, is reported on ``/diagnostics``
(ERROR) and in the log; nothing non-finite is ever published. A parameter change or
``~/reset`` (``std_srvs/Trigger``) restarts from the initial state.

``/diagnostics`` (status ``gear_plant: loop``, about once per wall second, stamped with sim
time): ``mode``, ``status``, ``sim_time``, ``step``; over the last window ``achieved_rate_hz``,
``real_time_factor``, ``late_commands``, ``late_fraction``, ``command_age_mean_steps`` (steps
between the stamp of the force held and the step it was held over: 0 when on time) and
``max_behind_ms`` (realtime: how late a step started); ``command_lead_p50/p01/min_ms`` (wall
time from a force's arrival to its step's deadline, last 8192 forces; negative: it came late),
``first_late_step``, ``max_abs_x`` and ``*_total`` counters. Level ERROR when diverged, WARN
while forces time out, while lockstep waits, or above 1 % late commands.
"""
from dataclasses import dataclass
import math
import sys
import threading
import time

from gear_ros import topics
from gear_ros.core import DDEStepper, NO_CONTROL, PlantParams, validate_plant
from gear_ros.nodes import conversions, runtime
from gear_ros.nodes.parameters import check_fields, param, ParamGate
from gear_ros.nodes.qos import CLOCK_QOS, DIAGNOSTICS_QOS, GEAR_QOS
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import Trigger

MODES = ('realtime', 'lockstep', 'fast')
AUTO = -1.0
RESYNC_S = 1.0            # realtime, max_lag auto, no command held: resynchronise after this
MIN_LAG_S = 0.001         # max_lag: smallest value other than auto
RESEND_S = 0.2            # lockstep: re-send the current state when no progress for this long
BURST_S = 0.02            # start: the clock starts once no new force came for this long
# Realtime: a step may run this much before its deadline (fewer wake-ups: each costs about
# 0.2 ms of CPU on this VM).
EARLY_S = 0.001
DIAGNOSTICS_S = 1.0       # wall seconds between /diagnostics messages
LEADS_KEPT = 8192         # command lead times kept for the diagnostics percentiles
MAX_PENDING = 100_000     # commands held for future steps at most
LATE_KEPT = 10_000        # late step indices remembered (tests, analysis)


def _taken_by_the_loop(msg):
    """Subscription callback never called: the loop thread takes the forces."""


@dataclass(frozen=True)
class PlantTiming:
    """How the plant node paces its steps (ROS-side only; the numerics do not see these)."""

    mode: str = param('realtime', 'Pacing: realtime (rate_hz steps per wall second), lockstep '
                      '(wait for each command), fast (no pacing, no waiting)',
                      choices=MODES, read_only=True)
    rate_hz: float = param(1000.0, 'Steps per wall-clock second in realtime mode', 'Hz',
                           (1.0, 20000.0))
    command_timeout: float = param(0.5, 'No command for this long: apply zero force until '
                                   'commands return (realtime and fast modes)',
                                   's of wall-clock time', (0.001, 3600.0))
    publish_clock: bool = param(True, 'Publish /clock (sim time) with every state')
    wait_for_controller: float = param(
        5.0, 'Realtime and fast modes: at start and after a reset, re-send the first state and '
        'wait up to this long for its force (and wait_for_subscribers) before the clock '
        'starts (0: start at once; lockstep: the wait for subscribers only)',
        's of wall-clock time', (0.0, 3600.0))
    max_lag: float = param(
        AUTO, 'Realtime: a step starting further than this behind its deadline (a stall) '
        'restarts the schedule from now (sim time pauses; counted as an overrun) instead of '
        'racing through the missed steps; -1 = auto: half the lead of the newest command held '
        f'({RESYNC_S:g} s while none is)', 's of wall-clock time', (AUTO, 10.0))
    wait_for_subscribers: int = param(
        1, '/gear/state subscriptions (controller, recorder, ...) to wait for before the '
        'first step, so that they see the run from t = 0 (at most wait_for_controller s)',
        bounds=(0, 1000))


def _validate(snapshot):
    errors = validate_plant(snapshot['plant']) + check_fields(snapshot['timing'])
    lag = snapshot['timing'].max_lag
    if lag != AUTO and not lag >= MIN_LAG_S:
        errors.append(f'max_lag={lag:g} must be >= {MIN_LAG_S:g} s (or -1 for auto)')
    return errors


class PlantNode(Node):
    """Integrate the gear DDE at a fixed step and publish its state (see the module doc)."""

    def __init__(self, **kwargs):
        super().__init__('gear_plant', **kwargs)
        self._gate = ParamGate(self, {'plant': PlantParams, 'timing': PlantTiming}, _validate,
                               self._on_params)
        self._plant = self._gate.snapshot['plant']
        self._timing = self._gate.snapshot['timing']
        self._mode = self._timing.mode
        self._seen = self._gate.version
        self._dt = self._plant.dt
        warm = DDEStepper(self._plant, NO_CONTROL, control='sampled')
        warm.step(0.0)                       # compile (or load) the kernel before the clock runs
        self._stepper = DDEStepper(self._plant, NO_CONTROL, control='sampled')
        self._msgs = conversions.PlantMessages()
        self._lock = threading.Lock()
        self._commands = {}                  # step index -> (u, arrival monotonic s)
        self._next_needed = 0                # commands for steps below this are stale
        self._held = 0.0                     # newest command received (held when one is late)
        self._held_step = -1
        self._reset_requested = False
        self._rebase = True
        self._behind = 0.0                   # realtime: most a step started after its deadline
        self._prime = True                   # realtime/fast: wait for the first force
        self._gate_open = False              # lockstep: wait for wait_for_subscribers
        self._gate_since = time.monotonic()
        self._published = -1                 # step of the last state published
        self.last_diagnostics = {}
        self._stop = threading.Event()
        self._leads = np.full(LEADS_KEPT, np.nan)
        self._n_leads = 0
        self.stats = {'steps': 0, 'late': 0, 'received': 0, 'stale': 0, 'invalid': 0,
                      'timeouts': 0, 'overruns': 0, 'resends': 0, 'restarts': 0,
                      'paused_ms': 0.0}
        self._max_abs_x = abs(self._stepper.x)
        self._last_arrival = time.monotonic()
        self._commands_seen = False          # any command since (re)start: lateness counts
        self._timed_out = False
        self._last_progress = time.monotonic()
        self._window = (time.monotonic(), 0, 0, 0, 0, 0)  # wall, steps, late, taken, ages
        self._taken = 0
        self._age_sum = 0                    # steps between a command's stamp and its use
        self._age_n = 0
        self.late_steps = []                 # the first LATE_KEPT late steps since start

        self._clock_pub = self.create_publisher(conversions.CLOCK_MSG, topics.CLOCK, CLOCK_QOS)
        self._state_pub = self.create_publisher(conversions.STATE_MSG, topics.STATE, GEAR_QOS)
        self._te_pub = self.create_publisher(conversions.TE_MSG, topics.TRANSMISSION_ERROR,
                                             GEAR_QOS)
        self._diag_pub = self.create_publisher(conversions.DIAGNOSTICS_MSG, topics.DIAGNOSTICS,
                                               DIAGNOSTICS_QOS)
        # Realtime and fast: the loop thread takes the forces itself at every step (no hand-off
        # to the executor thread and back under the GIL, which cost CPU per command).
        self._force_sub = self.create_subscription(
            conversions.FORCE_MSG, topics.FEEDBACK_FORCE,
            self._on_force if self._mode == 'lockstep' else _taken_by_the_loop, GEAR_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DIAGNOSTICS_S, self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f'mode {self._mode}, dt = {self._dt:g} (sim s per step), '
            + (f'{self._timing.rate_hz:g} steps per wall second' if self._mode == 'realtime'
               else 'unpaced'), once=True)
        if self._mode == 'lockstep':
            self.create_timer(RESEND_S, self._on_resend_timer, clock=steady)
            self._publish_state()
            self._thread = None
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
        return self._stepper.k

    @property
    def status(self):
        """Return ``'running'`` or ``'diverged'``."""
        return self._stepper.status

    @property
    def plant_params(self):
        """``PlantParams`` in use."""
        return self._plant

    def destroy_node(self):
        """Stop the loop thread, then destroy the node."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        return super().destroy_node()

    # ---- callbacks: store, the step boundary applies ----
    def _on_params(self, snapshot, names):
        merged = {**vars(snapshot['plant']), **vars(snapshot['timing'])}
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{n} = {merged[n]}' for n in names) + ' (from the next step)')
        if self._mode == 'lockstep':
            self._boundary()
            self._lockstep_advance()

    def _on_reset(self, request, response):
        self._reset_requested = True
        if self._mode == 'lockstep':
            self._boundary()
            self._lockstep_advance()
        response.success = True
        response.message = 'restarting from the initial state at the next step'
        return response

    def _on_force(self, msg):
        self._accept_force(msg, time.monotonic())
        self._lockstep_advance()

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
                self._accept_force(taken[0], now - min(max(age, 0.0), 1.0))

    def _accept_force(self, msg, now):
        parsed = conversions.force_from_msg(msg)
        if parsed is None:
            self.stats['invalid'] += 1
            self.get_logger().warning('ignoring a force command without a finite effort[0]',
                                      throttle_duration_sec=5.0)
            return
        j = conversions.step_index(parsed[0], self._dt)
        with self._lock:
            self.stats['received'] += 1
            self._last_arrival = now
            self._commands_seen = True
            if j >= self._next_needed:
                if len(self._commands) < MAX_PENDING:
                    self._commands[j] = (parsed[1], now)
            else:
                self.stats['stale'] += 1
                if j > self._held_step:          # arrived after its step started: hold it
                    self._held = parsed[1]
                    self._held_step = j

    def _on_resend_timer(self):
        if self._stepper.status != 'running':
            return
        if time.monotonic() - self._last_progress >= RESEND_S:
            self.stats['resends'] += 1
            self._publish_state()
            if self._gate_open:
                self.get_logger().warning(
                    f'lockstep: waiting for the command for t = {self._stepper.t:.6g}',
                    throttle_duration_sec=5.0)
            self._lockstep_advance()

    # ---- the step boundary ----
    def _boundary(self):
        """Apply parameter changes and resets; True while the stepper can step."""
        restart = False
        if self._gate.version != self._seen:
            self._seen = self._gate.version
            snapshot = self._gate.snapshot
            timing = snapshot['timing']
            if timing.rate_hz != self._timing.rate_hz:
                self._rebase = True
            self._timing = timing
            if snapshot['plant'] != self._plant:
                self._plant = snapshot['plant']
                if self._stepper.status == 'running':
                    self._stepper.set_params(plant=self._plant)
                else:
                    restart = True
        if self._reset_requested:
            self._reset_requested = False
            restart = True
        if restart:
            self._restart()
        return self._stepper.status == 'running'

    def _restart(self):
        self._stepper = DDEStepper(self._plant, NO_CONTROL, control='sampled')
        self.late_steps = []
        with self._lock:
            self._commands.clear()
            self._next_needed = 0
            self._held = 0.0
            self._held_step = -1
            self._last_arrival = time.monotonic()
            self._commands_seen = False
        self._max_abs_x = abs(self._stepper.x)
        self._rebase = True
        self._prime = True
        self._gate_open = False
        self._gate_since = time.monotonic()
        self._published = -1
        self.stats['restarts'] += 1
        self.get_logger().info('restarted from the initial state at t = 0')
        if self._mode == 'lockstep':
            self._publish_state()

    def _publish_state(self):
        s = self._stepper
        x, v, u = s.x, s.v, (s.u if s.k else 0.0)
        if not (math.isfinite(x) and math.isfinite(v) and math.isfinite(u)):
            return                                   # never reached: the stepper stops first
        self._msgs.fill(conversions.stamp_ns(s.k, self._dt), x, v, u)
        if self._timing.publish_clock:
            self._clock_pub.publish(self._msgs.clock)
        self._state_pub.publish(self._msgs.state)
        self._te_pub.publish(self._msgs.te)
        self._published = s.k
        self._last_progress = time.monotonic()

    def _take(self, k, due):
        """
        Return the force for step ``k``, due at monotonic ``due``; update the stats.

        A command that arrived after ``due`` (the plant was behind) counts as late, like one
        that never came: the force held is the newest one that was there in time.
        """
        newest = None                                # set when the command is late
        with self._lock:
            entry = self._commands.pop(k, None)
            self._next_needed = k + 1
            timed_out = due - self._last_arrival > self._timing.command_timeout
            too_late = entry is not None and entry[1] > due
            if entry is not None and not too_late:
                self._held, self._held_step = entry[0], k
            elif self._commands_seen and not timed_out:
                self.stats['late'] += 1
                if len(self.late_steps) < LATE_KEPT:
                    self.late_steps.append(k)
                newest = max(self._commands, default=self._held_step)
            u = self._held
            age = k - self._held_step
            if too_late:                             # the newest command: held from now on
                self._held, self._held_step = entry[0], k
        if newest is not None:
            self.get_logger().warning(
                f'command for t = {k * self._dt:.6g} late (step {k}, '
                f'{1e3 * (time.monotonic() - due):.1f} ms after its deadline; newest command '
                f'for step {newest}): holding u = {u:.6g}', throttle_duration_sec=1.0)
        if entry is not None:
            self._leads[self._n_leads % LEADS_KEPT] = due - entry[1]
            self._n_leads += 1
            self._taken += 1
        if age < k + 1 and not (timed_out and entry is None):
            self._age_sum += age
            self._age_n += 1
        if timed_out and entry is None:
            if not self._timed_out:
                self._timed_out = True
                self.stats['timeouts'] += 1
                self.get_logger().warning(
                    f'no force command for {self._timing.command_timeout:g} s (wall): applying '
                    'zero force until commands return')
            return 0.0
        if self._timed_out:
            self._timed_out = False
            self.get_logger().info(f'force commands are back at t = {k * self._dt:.6g}')
        return u

    def _step(self, u):
        self._stepper.step(u)
        if self._stepper.status != 'running':
            self.get_logger().error(f'{self._stepper.message}; integration stopped (reset with '
                                    '~/reset or a parameter change)')
            return False
        self.stats['steps'] += 1
        ax = abs(self._stepper.x)
        if ax > self._max_abs_x:
            self._max_abs_x = ax
        return True

    # ---- lockstep: steps are driven by the commands ----
    def _lockstep_advance(self):
        if not self._gate_open:
            waited = time.monotonic() - self._gate_since
            if (self._state_pub.get_subscription_count() < self._timing.wait_for_subscribers
                    and waited < self._timing.wait_for_controller):
                return
            self._gate_open = True
            self._publish_state()                    # latecomers get the first state too
        while self._boundary():
            k = self._stepper.k
            with self._lock:
                if k not in self._commands:
                    return
            u = self._take(k, time.monotonic())
            if not self._step(u):
                return
            self._publish_state()

    # ---- realtime and fast: a loop thread ----
    def _run(self):
        try:
            self._loop()
        except Exception as exc:                     # noqa: B902 (report, never die silently)
            if self.context.ok() and not self._stop.is_set():
                self.get_logger().fatal(f'plant loop stopped: {exc!r}')
                raise

    def _loop(self):
        base_wall, base_k = time.monotonic(), 0
        while not self._stop.is_set():
            if not self._boundary():
                self._stop.wait(0.02)                # diverged: wait for a reset
                continue
            k = self._stepper.k
            if self._prime:
                self._prime = False
                self._wait_for_first_force(k)
                self._rebase = True
            if self._rebase:
                self._rebase = False
                base_wall, base_k = time.monotonic(), k
            now = time.monotonic()
            if self._mode == 'realtime':
                period = 1.0 / self._timing.rate_hz
                due = base_wall + (k - base_k) * period
                if due - now > EARLY_S:
                    time.sleep(due - now)
                elif now - due > self._behind:
                    self._behind = now - due
                if now - due > MIN_LAG_S and now - due > self._max_lag(k, period):
                    self.stats['overruns'] += 1
                    self.stats['paused_ms'] += 1e3 * (now - due)
                    self.get_logger().info(
                        f'{1e3 * (now - due):.0f} ms behind at t = {k * self._dt:.6g}: '
                        'schedule restarted (sim time paused for the stall)',
                        throttle_duration_sec=1.0)
                    base_wall, base_k, due = now, k, now
            else:
                due = now
                time.sleep(0)                        # let the executor thread run (services)
            self._take_forces()
            if self._published != k:
                self._publish_state()                # the state at t_k, due now
            self._step(self._take(k, due))

    def _max_lag(self, k, period):
        """Return how far behind step ``k`` may start before the schedule restarts."""
        if self._timing.max_lag != AUTO:
            return self._timing.max_lag
        with self._lock:
            newest = max(self._commands, default=-1)
        return 0.5 * (newest - k + 1) * period if newest >= k else RESYNC_S

    def _wait_for_first_force(self, k):
        """Re-send the state of step ``k`` until its force and the subscribers are there."""
        timing = self._timing
        end = time.monotonic() + timing.wait_for_controller
        sent, sent_to = -math.inf, -1
        pending, changed = 0, time.monotonic()
        while not self._stop.is_set():
            self._take_forces()
            now = time.monotonic()
            subscribers = self._state_pub.get_subscription_count()
            with self._lock:
                have_force = k in self._commands
                if len(self._commands) != pending:
                    pending, changed = len(self._commands), now
            if now >= end:
                if timing.wait_for_controller > 0.0:
                    self.get_logger().warning(
                        f'after wait_for_controller = {timing.wait_for_controller:g} s: '
                        f'{"a" if have_force else "no"} force for t = {k * self._dt:.6g}, '
                        f'{subscribers} of {timing.wait_for_subscribers} state subscribers; '
                        'starting anyway')
                return
            enough = subscribers >= timing.wait_for_subscribers
            settled = now - changed >= BURST_S           # the lookahead burst has arrived
            if have_force and enough and sent_to >= timing.wait_for_subscribers and settled:
                return
            if now - sent >= RESEND_S or (enough and sent_to < subscribers):
                sent, sent_to = now, subscribers    # every subscriber has had the state
                self._publish_state()
            self._stop.wait(0.001)

    # ---- diagnostics ----
    def _publish_diagnostics(self):
        now = time.monotonic()
        wall0, steps0, late0, taken0, age_sum0, age_n0 = self._window
        steps, late, taken = self.stats['steps'], self.stats['late'], self._taken
        age_sum, age_n = self._age_sum, self._age_n
        self._window = (now, steps, late, taken, age_sum, age_n)
        behind, self._behind = self._behind, 0.0
        age = (age_sum - age_sum0) / (age_n - age_n0) if age_n > age_n0 else 0.0
        span = max(now - wall0, 1e-9)
        rate = (steps - steps0) / span
        n_window = steps - steps0
        late_fraction = (late - late0) / n_window if n_window else 0.0
        n = min(self._n_leads, LEADS_KEPT)
        leads = self._leads[:n] if n else np.zeros(1)
        s = self._stepper
        level, message = conversions.OK, 'running'
        if s.status != 'running':
            level, message = conversions.ERROR, s.message
            self.get_logger().error(s.message, throttle_duration_sec=10.0)
        elif self._timed_out:
            level, message = conversions.WARN, 'no force commands: applying zero force'
        elif self._mode == 'lockstep' and now - self._last_progress > DIAGNOSTICS_S:
            level, message = conversions.WARN, f'waiting for the command for t = {s.t:.6g}'
        elif late_fraction > 0.01:
            level, message = conversions.WARN, f'{100 * late_fraction:.1f} % late commands'
        values = {
            'mode': self._mode, 'status': s.status, 'sim_time': s.t, 'step': s.k,
            'achieved_rate_hz': rate, 'real_time_factor': rate * self._dt,
            'target_rate_hz': self._timing.rate_hz if self._mode == 'realtime' else 0.0,
            'late_commands': late - late0, 'late_fraction': late_fraction,
            'late_total': late, 'max_abs_x': self._max_abs_x,
            'first_late_step': self.late_steps[0] if self.late_steps else -1,
            'command_lead_p50_ms': 1e3 * float(np.median(leads)),
            'command_lead_p01_ms': 1e3 * float(np.percentile(leads, 1.0)),
            'command_lead_min_ms': 1e3 * float(np.min(leads)),
            'commands_in_lead_stats': n,
            'commands_taken': taken - taken0, 'command_age_mean_steps': age,
            'max_behind_ms': 1e3 * behind,
        }
        values.update({f'{k}_total': v for k, v in self.stats.items() if k != 'late'})
        self._diag_pub.publish(conversions.diagnostics(
            conversions.stamp_ns(s.k, self._dt), 'gear_plant: loop', level, message, values,
            hardware_id='gear_plant'))
        self.last_diagnostics = values


def main(args=None):
    """Entry point of ``ros2 run gear_ros plant``."""
    return runtime.run_node(PlantNode, args, 'plant')


if __name__ == '__main__':
    sys.exit(main())
