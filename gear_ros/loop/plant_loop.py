"""
The plant's loop without ROS: step schedule, commands, stall pauses, divergence, diagnostics.

Step ``k`` is at sim time ``t_k = k dt``. At ``t_k`` the loop publishes the state
``(x_k, x'_k)``, takes the force command for step ``k`` (:class:`~gear_ros.loop.commands.
CommandQueue`) and integrates one RK4 step holding it (``core.DDEStepper``, external force), so
a run driven with the forces of the offline ``sampled`` law equals ``core.solve(control=
'sampled')`` bit for bit.

Modes (``PlantTiming.mode``):

* ``realtime``: :meth:`PlantLoop.cycle` paces steps by the clock at ``rate_hz`` steps per
  second (absolute deadlines ``t_base + (k - k_base) / rate_hz``; a step may run up to
  ``EARLY_S`` early). After a stall the missed steps are caught up as fast as possible while
  the commands held can cover them; a step that starts further behind than ``max_lag``
  restarts the schedule from now instead (an *overrun*: sim time pauses for the stall, and the
  controller keeps its full lookahead). ``max_lag`` auto is half the lead of the commands held
  without a gap (:meth:`CommandQueue.contiguous_end`), or ``RESYNC_S`` when none is.
* ``lockstep``: no pacing; :meth:`PlantLoop.lockstep_advance` takes step ``k`` once its command
  is there (deterministic); :meth:`PlantLoop.resend_if_idle` re-sends the current state when
  nothing happened for ``RESEND_S``.
* ``fast``: :meth:`PlantLoop.cycle` steps without pacing and never waits for commands.

In ``realtime`` and ``fast`` the clock starts (at start and after a reset) once the force for
the first step is there and ``wait_for_subscribers`` state subscribers are matched, or after
``wait_for_controller`` seconds. Parameter changes (:meth:`PlantLoop.set_params`) apply from
the next step on (the run goes on, history and all); a reset (:meth:`PlantLoop.request_reset`),
or a parameter change after a divergence, restarts from the initial state at ``t = 0``.
An operating profile (``profile``, :mod:`gear_ros.loop.profiles`) sets ``sigma``, ``f0``, ``f``
and ``kf`` at every step boundary (the values of the step's midpoint; a change of ``sigma``
keeps the forcing phase continuous); a parameter change then sets the other fields (the
profile's base), and a reset restarts the profile at ``t = 0``. Without a profile nothing
changes (runs are bit for bit those of before). The diagnostics carry the current ``sigma``,
``f0``, ``f``, ``kf``, forcing phase and profile segment.
Divergence (``|x| > x_limit`` or non-finite) stops the
integration until a reset; nothing non-finite is ever published.

Sensor, actuator and load (:class:`gear_ros.loop.offline.PlantChains`): the state the
controller receives is the sensor's measurement of step ``k``'s state (taken once per step),
and the force held over step ``k`` is the actuator's response to the command plus the random
load; the defaults are ideal (the measurement is the state, the force the command, bit for
bit). Chain parameters change from the next step (:meth:`PlantLoop.set_chains`); a restart
starts the chains again too.

Partners (:mod:`gear_ros.loop.identity`): the states carry the plant's identity
(:attr:`PlantLoop.identity`: a run id, ``dt``, ``d1`` and the load ``f0``, which a profile
changes); a force must answer this run and come from the one controller the loop follows:
forces of another run or another controller are ignored, counted (``foreign_commands``) and
reported once per burst.

The loop talks to the world only through the callbacks it is given (``publish``, ``poll``,
``subscribers``, ``log``) and its clock (:mod:`gear_ros.loop.clock`), so every behaviour can be
driven on a fake clock; the plant node supplies ROS versions of them.
"""
import math
import threading

from gear_ros.core import DDEStepper, NO_CONTROL
from gear_ros.core.params import AUTO, MIN_LAG_S, RESYNC_S
from gear_ros.loop.commands import AHEAD, CommandQueue, LEADS_KEPT
from gear_ros.loop.identity import new_run_id, PartnerGate, PlantIdentity
from gear_ros.loop.offline import PlantChains
from gear_ros.loop.profiles import ProfilePlayer
import numpy as np

RESEND_S = 0.2            # lockstep: re-send the current state when no progress for this long
BURST_S = 0.02            # start: the clock starts once no new force came for this long
EARLY_S = 0.001           # realtime: a step may run this much before its deadline
WAIT_POLL_S = 0.001       # start: how often the first force is looked for
IDLE_S = 0.02             # diverged: how often a reset is looked for
BURST_GAP_S = 1.0         # rejected commands: one log line per burst separated by this
UNREACHED = 0.9           # realtime: below this share of rate_hz (and no stall) is "not reached"


def _no_subscribers():
    return 0


def _no_log(level, text):
    pass


def _nothing():
    pass


class PlantLoop:
    """
    The plant's step loop (see the module doc).

    ``publish(k, x, v, u, xm, vm, u_cmd, u_applied)``: send the state at step ``k`` (``u``: the
    force held over the step that ended there, ``u_cmd`` the command behind it, ``u_applied``
    what the actuator delivered for it (``u`` minus the random load), all 0 at a start;
    ``xm, vm``: the sensor's measurement of the state, what the controller gets).
    ``chains``: ``(SensorParams, ActuatorParams, LoadParams, seed)``, None for ideal ones.
    ``poll()``: hand every command queued by the transport to :meth:`accept` (realtime and
    fast: the loop calls it before each step). ``subscribers()``: matched state subscriptions.
    ``log(level, text)``, level ``'info'``, ``'warning'`` or ``'error'``: rate-limited here
    already (never per step).
    """

    def __init__(self, plant, timing, clock, publish, poll=_nothing, subscribers=_no_subscribers,
                 log=_no_log, run_id=None, chains=None, profile=None):
        self.clock = clock
        self._chain_params = chains
        # An operating profile (gear_ros.loop.profiles) sets sigma/f0/f/kf per step.
        self.player = None if profile is None else ProfilePlayer(profile, plant)
        if self.player is not None:
            plant = self.player.plant_for_step(0)
        self.run_id = run_id or new_run_id()
        self.identity = PlantIdentity(self.run_id, plant.dt, plant.d1, plant.f0)
        self.gate = PartnerGate(clock, log, 'controller')
        self._publish_cb, self._poll, self._subscribers, self._log = (publish, poll,
                                                                      subscribers, log)
        self.plant, self.timing = plant, timing
        self.mode = timing.mode
        self._pending = None                 # (plant, timing) to apply at the next boundary
        self._pending_chains = None
        self._reset_requested = False
        self._params_lock = threading.Lock()
        self._new_stepper(plant)
        self.stepper.step(0.0)               # compile (or load) the kernels before the clock runs
        self.chains.measure(0, self.stepper.x, self.stepper.v)
        self.chains.force(0, 0.0)
        self._new_stepper(plant)
        self.commands = CommandQueue(timing.command_timeout, clock.now())
        self.stats = {'steps': 0, 'overruns': 0, 'resends': 0, 'restarts': 0, 'paused_ms': 0.0,
                      'invalid': 0, 'foreign_commands': 0}
        self.late_burst = None               # (first step, count) of the late burst under way
        self._reject_logged = -math.inf
        self._rejected_since_log = 0
        self._base = None                    # realtime: (wall s, step) of the schedule
        self._prime = self.mode != 'lockstep'
        self._gate_open = False              # lockstep: subscribers waited for
        self._gate_since = clock.now()
        self._published = -1
        self._last_progress = clock.now()
        self._behind = 0.0
        self.max_abs_x = abs(self.stepper.x)
        self._window = None
        self.running_since = None           # realtime/fast: when the schedule (re)started
        self._diverged_logged = False

    def _new_stepper(self, plant):
        """Start the integrator and the chains from the initial state."""
        sensor, actuator, load, seed = self._chain_params or (None, None, None, 0)
        kw = {k: v for k, v in (('sensor', sensor), ('actuator', actuator), ('load', load))
              if v is not None}
        self.chains = PlantChains(plant, seed=seed, **kw)
        self.stepper = DDEStepper(plant, NO_CONTROL, control='sampled',
                                  mesh_harmonics=self.chains.mesh_harmonics)
        self._measured = (-1, 0.0, 0.0)      # (step, xm, vm) of the last measurement
        self._u_cmd = 0.0                    # the command held over the last step
        self._u_applied = 0.0                # what the actuator delivered for it

    # ---- inputs (any thread) ----
    def set_chains(self, sensor=None, actuator=None, load=None):
        """Use new chain parameters from the next step (the chains keep their state)."""
        with self._params_lock:
            self._pending_chains = (sensor, actuator, load)

    def set_params(self, plant=None, timing=None):
        """Use new parameters from the next step boundary (``None`` keeps a group)."""
        with self._params_lock:
            old_plant, old_timing = self._pending or (self.plant, self.timing)
            self._pending = (plant or old_plant, timing or old_timing)

    def request_reset(self):
        """Restart from the initial state at the next step boundary."""
        self._reset_requested = True

    def accept(self, j, u, arrival=None, sender=None):
        """
        Take a force command for step ``j``; return the verdict (accepted, stale, ahead, ...).

        ``sender``: ``(plant run id, controller id)`` the force names, None if it names none.
        Non-finite ``u`` is counted invalid and ignored; a force for another plant run or from
        another controller than the partner is ``'foreign'``. A rejected burst is logged once.
        """
        now = self.clock.now() if arrival is None else arrival
        if not math.isfinite(u):
            self.stats['invalid'] += 1
            return 'invalid'
        if sender is not None and sender[0] != self.run_id:
            verdict = self.gate.foreign_message(f'{sender[1]} (for plant run {sender[0]})', now)
        else:
            verdict = self.gate.check(None if sender is None else sender[1])
        if verdict == 'foreign':
            self.stats['foreign_commands'] += 1
            return verdict
        verdict = self.commands.accept(j, u, now)
        if verdict == AHEAD:
            self._rejected_since_log += 1
            if now - self._reject_logged >= BURST_GAP_S:
                self._log('warning', f'rejected {self._rejected_since_log} force command(s) '
                          f'stamped more than the largest lookahead ahead (step {j}, the plant '
                          f'is at step {self.stepper.k}): a stray or foreign publisher?')
                self._reject_logged, self._rejected_since_log = now, 0
        return verdict

    # ---- read-only views ----
    @property
    def k(self):
        """Index of the current step (its state has been published once the loop runs)."""
        return self.stepper.k

    @property
    def status(self):
        """Return ``'running'`` or ``'diverged'``."""
        return self.stepper.status

    @property
    def late_steps(self):
        """Return the first late steps since the last (re)start."""
        return self.commands.late_steps

    # ---- the step boundary ----
    def boundary(self):
        """Apply parameter changes and resets; return True while the stepper can step."""
        restart = False
        with self._params_lock:
            pending, self._pending = self._pending, None
            chains, self._pending_chains = self._pending_chains, None
        if chains is not None:
            sensor, actuator, load = chains
            old = self._chain_params or (None, None, None, 0)
            self._chain_params = (sensor or old[0], actuator or old[1], load or old[2], old[3])
            self.chains.set_params(sensor=sensor, actuator=actuator, load=load)
        if pending is not None:
            plant, timing = pending
            if timing.rate_hz != self.timing.rate_hz:
                self._base = None
            self.timing = timing
            self.commands.command_timeout = timing.command_timeout
            if self.player is not None:
                self.player.rebase(plant)
                plant = self.player.plant_for_step(self.stepper.k) or plant
            if plant != self.plant:
                self.plant = plant
                self._update_identity()
                if self.stepper.status == 'running':
                    self.stepper.set_params(plant=plant)
                else:
                    restart = True
        if self._reset_requested:
            self._reset_requested = False
            restart = True
        if restart:
            self.restart()
        elif self.player is not None and self.stepper.status == 'running':
            plant = self.player.plant_for_step(self.stepper.k)
            if plant is not None and plant != self.plant:
                self.plant = plant
                self._update_identity()
                self.stepper.set_params(plant=plant, keep_phase=True)
        return self.stepper.status == 'running'

    def _update_identity(self):
        """Make a new :attr:`identity` when ``dt``, ``d1`` or the load ``f0`` changed."""
        p, i = self.plant, self.identity
        if (p.dt, p.d1, p.f0) != (i.dt, i.d1, i.f0):
            self.identity = PlantIdentity(self.run_id, p.dt, p.d1, p.f0)

    def restart(self):
        """Start again from the initial state at ``t = 0`` (forgets every command)."""
        now = self.clock.now()
        if self.player is not None:
            self.player.rebase(self.player.base)
            self.plant = self.player.plant_for_step(0)
            self._update_identity()
        self._new_stepper(self.plant)
        self.commands.reset(now)
        self.max_abs_x = abs(self.stepper.x)
        self._base = None
        self._prime = self.mode != 'lockstep'
        self._gate_open = False
        self._gate_since = now
        self._published = -1
        self.running_since = None
        self._diverged_logged = False
        self.late_burst = None
        self.stats['restarts'] += 1
        self._log('info', 'restarted from the initial state at t = 0')
        if self.mode == 'lockstep':
            self.publish_state()

    def publish_state(self):
        """Publish the state of the current step."""
        s = self.stepper
        k, x, v, u = s.k, s.x, s.v, (s.u if s.k else 0.0)
        if not (math.isfinite(x) and math.isfinite(v) and math.isfinite(u)):
            return                               # never reached: the stepper stops first
        if self._measured[0] != k:               # the sensor sees each step once
            xm, vm, _ = self.chains.measure(k, x, v)
            self._measured = (k, xm, vm)
        _, xm, vm = self._measured
        self._publish_cb(k, x, v, u, xm, vm, self._u_cmd if k else 0.0,
                         self._u_applied if k else 0.0)
        self._published = s.k
        self._last_progress = self.clock.now()

    def _take(self, k, due):
        was_timed_out = self.commands.timed_out
        u, late = self.commands.take(k, due)
        if late:
            if self.late_burst is None:
                lag = 1e3 * (self.clock.now() - due)
                self._log('warning', f'command for t = {k * self.plant.dt:.6g} late (step {k}, '
                          + (f'{lag:.1f} ms after its deadline; ' if lag > 0.0 else '')
                          + f'newest command for step {self.commands.newest()}): holding '
                          f'u = {u:.6g}')
                self.late_burst = (k, 0)
            self.late_burst = (self.late_burst[0], self.late_burst[1] + 1)
        elif self.late_burst is not None:
            first, count = self.late_burst
            self._log('info', f'commands on time again at step {k}: {count} late from step '
                      f'{first}')
            self.late_burst = None
        if self.commands.timed_out and not was_timed_out:
            self._log('warning', f'no force command for {self.timing.command_timeout:g} s: '
                      'applying zero force until commands return')
        elif was_timed_out and not self.commands.timed_out:
            self._log('info', f'force commands are back at t = {k * self.plant.dt:.6g}')
        return u

    def _step(self, u_cmd):
        k = self.stepper.k
        if self._measured[0] != k:               # a step whose state was never published
            self._measured = (k,) + self.chains.measure(k, self.stepper.x, self.stepper.v)[:2]
        self._u_cmd = u_cmd
        self.stepper.step(self.chains.force(k, u_cmd))
        self._u_applied = self.chains.u_applied
        if self.stepper.status != 'running':
            self._log('error', f'{self.stepper.message}; integration stopped (reset with '
                      '~/reset or a parameter change)')
            return False
        self.stats['steps'] += 1
        ax = abs(self.stepper.x)
        if ax > self.max_abs_x:
            self.max_abs_x = ax
        return True

    # ---- lockstep: steps are driven by the commands ----
    def lockstep_advance(self):
        """Take every step whose command is there (lockstep); return the steps taken."""
        if not self._gate_open:
            waited = self.clock.now() - self._gate_since
            if (self._subscribers() < self.timing.wait_for_subscribers
                    and waited < self.timing.wait_for_controller):
                return 0
            self._gate_open = True
            self.publish_state()                     # latecomers get the first state too
        taken = 0
        while self.boundary():
            k = self.stepper.k
            if not self.commands.has(k):
                break
            if not self._step(self._take(k, self.clock.now())):
                break
            taken += 1
            self.publish_state()
        return taken

    def resend_if_idle(self):
        """Lockstep: re-send the current state when nothing happened for ``RESEND_S``."""
        if self.stepper.status != 'running':
            return False
        if self.clock.now() - self._last_progress < RESEND_S:
            return False
        self.stats['resends'] += 1
        self.publish_state()
        if self._gate_open:
            self._log('warning', f'lockstep: waiting for the command for t = '
                      f'{self.stepper.t:.6g}')
        self.lockstep_advance()
        return True

    # ---- realtime and fast ----
    def cycle(self, stop):
        """One step of the realtime or fast loop (waits as the schedule says); see module doc."""
        if not self.boundary():
            self.clock.wait(stop, IDLE_S)            # diverged: wait for a reset
            return
        k = self.stepper.k
        if self._prime:
            self._prime = False
            self.wait_for_first_force(k, stop)
            self._base = None
            self.running_since = self.clock.now()
            if stop.is_set():
                return
        now = self.clock.now()
        if self._base is None:
            self._base = (now, k)
        if self.mode == 'realtime':
            period = 1.0 / self.timing.rate_hz
            base_wall, base_k = self._base
            due = base_wall + (k - base_k) * period
            if due - now > EARLY_S:
                self.clock.sleep(due - now)
            elif now - due > self._behind:
                self._behind = now - due
            lag = now - due
            if lag > MIN_LAG_S and lag > self.max_lag(k, period):
                self.stats['overruns'] += 1
                self.stats['paused_ms'] += 1e3 * lag
                self._log('info', f'{1e3 * lag:.0f} ms behind at t = {k * self.plant.dt:.6g}: '
                          'schedule restarted (sim time paused for the stall)')
                self._base, due = (now, k), now
        else:
            due = now
            self.clock.sleep(0.0)                    # let other threads run (services)
        self._poll()
        if self._published != k:
            self.publish_state()                     # the state at t_k, due now
        self._step(self._take(k, due))

    def max_lag(self, k, period):
        """Return how far behind step ``k`` may start before the schedule restarts."""
        if self.timing.max_lag != AUTO:
            return self.timing.max_lag
        end = self.commands.contiguous_end(k)
        return 0.5 * (end - k + 1) * period if end >= k else RESYNC_S

    def wait_for_first_force(self, k, stop):
        """Re-send the state of step ``k`` until its force and the subscribers are there."""
        timing, clock = self.timing, self.clock
        end = clock.now() + timing.wait_for_controller
        sent, sent_to = -math.inf, -1
        pending, changed = 0, clock.now()
        while not stop.is_set():
            self._poll()
            now = clock.now()
            subscribers = self._subscribers()
            have_force = self.commands.has(k)
            if len(self.commands) != pending:
                pending, changed = len(self.commands), now
            if now >= end:
                if timing.wait_for_controller > 0.0:
                    self._log('warning', f'after wait_for_controller = '
                              f'{timing.wait_for_controller:g} s: '
                              f'{"a" if have_force else "no"} force for t = '
                              f'{k * self.plant.dt:.6g}, {subscribers} of '
                              f'{timing.wait_for_subscribers} state subscribers; starting anyway')
                return
            enough = subscribers >= timing.wait_for_subscribers
            settled = now - changed >= BURST_S           # the lookahead burst has arrived
            if have_force and enough and sent_to >= timing.wait_for_subscribers and settled:
                return
            if now - sent >= RESEND_S or (enough and sent_to < subscribers):
                sent, sent_to = now, subscribers         # every subscriber has had the state
                self.publish_state()
            clock.wait(stop, WAIT_POLL_S)

    def run(self, stop):
        """Run :meth:`cycle` until ``stop`` (a ``threading.Event``) is set."""
        while not stop.is_set():
            self.cycle(stop)

    # ---- diagnostics ----
    def diagnostics(self):
        """
        Return ``(level, message, values)`` over the window since the last call.

        ``level`` is ``'ok'``, ``'warn'`` or ``'error'``; ``values`` holds the counters named in
        the plant node's documentation.
        """
        now = self.clock.now()
        c = self.commands
        snap = (now, self.stats['steps'], c.stats['late'], c.stats['taken'], c.age_sum,
                c.age_n, c.stats['takes'], self.stats['paused_ms'])
        if self._window is None:
            self._window = (self._gate_since,) + (0,) * 7
        wall0, steps0, late0, taken0, age_sum0, age_n0, takes0, paused0 = self._window
        self._window = snap
        _, steps, late, taken, age_sum, age_n, takes, paused = snap
        behind, self._behind = self._behind, 0.0
        age = (age_sum - age_sum0) / (age_n - age_n0) if age_n > age_n0 else 0.0
        span = max(now - wall0, 1e-9)
        rate = (steps - steps0) / span
        late_fraction = (late - late0) / (takes - takes0) if takes > takes0 else 0.0
        n = min(c.n_leads, LEADS_KEPT)
        leads = np.array(c.leads[:n]) if n else np.zeros(1)
        s = self.stepper
        level, message = 'ok', 'running'
        target = self.timing.rate_hz if self.mode == 'realtime' else 0.0
        # The rate reached while the schedule ran (not while waiting for a first force).
        since = self.running_since
        running_s = now - max(wall0, since) if since is not None else 0.0
        unreached = (self.mode == 'realtime' and running_s > 0.5 * span
                     and (steps - steps0) < UNREACHED * target * running_s)
        if s.status != 'running':
            level, message = 'error', s.message
            if not self._diverged_logged:
                self._diverged_logged = True
                self._log('error', s.message)
        elif c.timed_out:
            level, message = 'warn', 'no force commands: applying zero force'
        elif self.mode == 'lockstep' and now - self._last_progress > 1.0:
            level, message = 'warn', f'waiting for the command for t = {s.t:.6g}'
        elif unreached:
            level, message = 'warn', (
                f'rate_hz = {target:g} not reached: {(steps - steps0) / running_s:.0f} steps/s '
                f'({self.stats["overruns"]} schedule restarts so far; a step with its messages '
                'takes longer than 1/rate_hz here)')
        elif late_fraction > 0.01:
            level, message = 'warn', f'{100 * late_fraction:.1f} % late commands'
        values = {
            'mode': self.mode, 'status': s.status, 'sim_time': s.t, 'step': s.k,
            'achieved_rate_hz': rate, 'real_time_factor': rate * self.plant.dt,
            'target_rate_hz': target, 'rate_reached': not unreached,
            'late_commands': late - late0, 'late_fraction': late_fraction,
            'late_total': late, 'max_abs_x': self.max_abs_x,
            'first_late_step': c.late_steps[0] if c.late_steps else -1,
            'command_lead_p50_ms': 1e3 * float(np.median(leads)),
            'command_lead_p01_ms': 1e3 * float(np.percentile(leads, 1.0)),
            'command_lead_min_ms': 1e3 * float(np.min(leads)),
            'commands_in_lead_stats': n,
            'commands_taken': taken - taken0, 'command_age_mean_steps': age,
            'max_behind_ms': 1e3 * behind,
            'sigma': self.plant.sigma, 'f0': self.plant.f0, 'f': self.plant.f,
            'kf': self.plant.kf, 'forcing_phase': s.phase,
            'profile': '' if self.player is None else self.player.profile.name,
            'profile_segment': (-1 if self.player is None
                                else self.player.segment_index(s.t)),
        }
        totals = {**self.stats, **{k: v for k, v in c.stats.items() if k not in ('late',)}}
        values.update({f'{k}_total': v for k, v in totals.items()})
        values['sensor_samples_total'] = self.chains.sensor.samples     # the chains at work
        values['sensor_dropped_total'] = self.chains.dropped
        return level, message, values
