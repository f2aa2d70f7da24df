"""
The controller's loop without ROS: measured states in, delayed-feedback force commands out.

Each state ``(k, x, x')`` of step ``k`` goes into a ``core.DelayBuffer``; the loop then emits
the force for step ``k + n``, computed from the buffer at ``t_{k+n} - tau_d`` and
``t_{k+n} - tau_v`` exactly as the offline ``sampled`` solution computes it (the same compiled
lookup, positions counted in steps; a search by time only while a missing state is within
reach of the delays). ``n`` is the lookahead in whole steps (``core.params.lookahead_steps``):
the loop has ``n`` steps of slack for the round trip, and the result does not depend on it as
long as no command is late (a lookup depends only on samples up to its interval end).

Starts: on the first state, and when the stamps go back to step 0 (a plant reset or restart),
the history is the constant state of that sample and the forces for steps ``k .. k + n`` are
emitted at once. A repeated stamp (the lockstep plant re-sending while it waits) re-emits the
forces already computed from ``k`` on.

Hostile input: a state stamped back in time but not at step 0 is *stale* (counted, ignored:
one stray past stamp must not restart the history); a state more than the history length
ahead of the newest is *ahead* (counted, ignored: one stray future stamp must not make the
loop back-fill every step in between). Only when ``RESYNC_STATES`` consecutive states agree on
a new position (they follow each other step by step) does the history restart there: a plant
that really jumped is followed. Every back-fill is bounded by the history length. Rejections
are logged once per burst.

Partners (:mod:`gear_ros.loop.identity`): the loop follows one plant run. States of another
run (a second plant, a replay) are ignored and reported; a plant whose ``dt`` differs from the
controller's is refused (no force is sent, :attr:`ControllerLoop.refused` says why); a plant
whose ``d1`` changes is followed (the delays are in natural periods, so they are converted
again), unless the new delays break the controller's rules (then it is refused too). The
plant's static load ``f0`` (an operating profile's load steps and ramps) is followed into the
stability model only (the control law does not use it): at once for a new partner or a change
of at least ``F0_STEP``, otherwise once the plant has held its new value for
``F0_SETTLE_STATES`` states (a ramp costs one stability request per ``F0_STEP``, not one per
step). From then on the plant's ``f0`` wins over the one :meth:`ControllerLoop.set_params`
brings (the node's ``f0`` parameter is the model until the plant reports its own).

Parameter changes (:meth:`ControllerLoop.set_params`) apply to the next force computed; the
first step they apply to is kept in :attr:`ControllerLoop.changes`.

Stability (optional ``stability``, a :class:`gear_ros.loop.stability_monitor.StabilityMonitor`):
each new setting (gains, delays, the plant's ``d1`` followed or its model parameters) is
handed to the monitor with a non-blocking request; :meth:`ControllerLoop.stability_report`
gives the current setting's rightmost root, unstable count and margins once computed, off the
control path.
"""
from collections import deque
import math
import threading

from gear_ros.core import DelayBuffer
from gear_ros.core.history import grid_v, grid_x
from gear_ros.core.params import (lookahead_steps, MAX_LOOKAHEAD_STEPS, validate_controller,
                                  validate_controller_timing, validate_plant, with_updates)
from gear_ros.loop.identity import new_run_id, PartnerGate

RESYNC_STATES = 8         # consecutive out-of-window states that agree: follow them
F0_STEP = 0.01            # a change of the plant's f0 this large is followed at once
F0_SETTLE_STATES = 50     # a smaller one once the plant has held it for this many states
BURST_GAP_S = 1.0         # one log line per burst of rejected states, bursts this far apart


def _no_log(level, text):
    pass


class ControllerLoop:
    """
    Delayed feedback over a stream of states (see the module doc).

    ``send(j, u, x_delayed, v_delayed)`` emits the force for step ``j``. ``clock`` (``now()``)
    only times the log bursts. ``plant`` supplies ``dt`` and the natural period (delays are in
    periods); ``dt`` and ``ctrl.max_delay_T`` (the history length) are fixed for its life.
    """

    def __init__(self, plant, ctrl, timing, send, clock, log=_no_log, controller_id=None,
                 stability=None):
        self._send, self._clock, self._log = send, clock, log
        self.stability = stability
        self.controller_id = controller_id or new_run_id()
        self.gate = PartnerGate(clock, log, 'plant')
        self.refused = None                 # why the partner is refused, or None
        self.dt = plant.dt
        self.capacity_delay = ctrl.max_delay_T * plant.period
        warm = DelayBuffer.for_delay(self.capacity_delay, self.dt, 0.0, 0.0, 0.0)
        warm.push(self.dt, 0.0, 0.0)        # compile (or load) the kernels before any state
        warm.lookup(0.5 * self.dt)
        grid_x(warm.x, warm.v, warm.meta, -0.5, self.dt)
        grid_v(warm.v, warm.a, warm.meta, -0.5, self.dt)
        self.window = warm.capacity - 4     # steps of history held: the largest sane jump
        self._lock = threading.Lock()
        self._pending = None
        self.followed_f0 = None             # the partner's f0 once it reported one
        self._f0_seen, self._f0_held = math.nan, 0
        self._apply(plant, ctrl, timing)
        self._change_pending = False
        self.buf = None
        self.k_newest = -1
        self.last_cmd = -1
        self._gap_at = None
        self._sent = deque()                # (step, u, x_delayed, v_delayed), steps >= newest
        self._candidate = None              # (step, run length) of out-of-window states
        self._rejected_logged = -math.inf
        self._rejected_since_log = 0
        self.changes = []                   # (first step, ControllerParams, lookahead steps)
        self.stats = {'states': 0, 'commands': 0, 'gaps': 0, 'restarts': 0, 'resends': 0,
                      'errors': 0, 'stale_states': 0, 'ahead_states': 0, 'foreign_states': 0,
                      'refused_states': 0}

    def _apply(self, plant, ctrl, timing):
        self.plant, self.ctrl, self.timing = plant, ctrl, timing
        self.tau_d = ctrl.tau_d(plant)
        self.tau_v = ctrl.tau_v(plant)
        self._tau_d_steps = self.tau_d / plant.dt
        self._tau_v_steps = self.tau_v / plant.dt
        self._back = int(math.ceil(max(self._tau_d_steps, self._tau_v_steps))) + 2
        self.n = min(lookahead_steps(plant, ctrl, timing), MAX_LOOKAHEAD_STEPS)
        if self.stability is not None:
            self.stability.request(plant, ctrl)

    def set_params(self, plant=None, ctrl=None, timing=None):
        """Use new parameters from the next force computed (``dt``, history length fixed)."""
        with self._lock:
            old = self._pending or (self.plant, self.ctrl, self.timing)
            plant = plant or old[0]
            if self.followed_f0 is not None and plant.f0 != self.followed_f0:
                plant = with_updates(plant, f0=self.followed_f0)     # the plant's own load
            self._pending = (plant, ctrl or old[1], timing or old[2])
            pending = self._pending
        if self.stability is not None:                  # start it before the next state
            self.stability.request(pending[0], pending[1])

    def stability_report(self):
        """Return the diagnostics values of the current setting's stability (never waits)."""
        if self.stability is None:
            return {}
        return self.stability.report(self.plant, self.ctrl)

    def _refresh(self):
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is not None:
            self._apply(*pending)
            self._change_pending = True

    @property
    def lookahead_steps(self):
        """Lookahead in whole steps currently used."""
        return self.n

    def _start(self, k, x, v):
        if self.buf is not None:
            self.stats['restarts'] += 1
            self._log('info', f'state stamps moved to t = {k * self.dt:.6g}: new history')
        self.buf = DelayBuffer.for_delay(self.capacity_delay, self.dt, k * self.dt, x, v)
        self.k_newest = k
        self.last_cmd = k - 1
        self._gap_at = None
        self._candidate = None
        self._sent.clear()

    def _reject(self, k, kind):
        """Count an out-of-window state; return True when a run of them says: follow."""
        self.stats[f'{kind}_states'] += 1
        step, run = self._candidate if self._candidate else (None, 0)
        self._candidate = (k, run + 1 if step is not None and k == step + 1 else 1)
        now = self._clock.now()
        self._rejected_since_log += 1
        if now - self._rejected_logged >= BURST_GAP_S:
            where = 'back in time' if kind == 'stale' else 'beyond the history length ahead'
            self._log('warning', f'ignored {self._rejected_since_log} state(s) stamped {where} '
                      f'(step {k}, newest {self.k_newest}): a stray or foreign publisher?')
            self._rejected_logged, self._rejected_since_log = now, 0
        return self._candidate[1] >= RESYNC_STATES

    @property
    def partner(self):
        """Return the run id of the plant followed (None: an anonymous one, or none yet)."""
        return self.gate.partner

    def _judge(self, identity):
        """Check the sender of a state; return False to ignore it."""
        verdict = self.gate.check(None if identity is None else identity.run_id)
        if verdict == 'foreign':
            self.stats['foreign_states'] += 1
            return False
        if verdict == 'new':
            self.refused = None
            self._f0_seen, self._f0_held = math.nan, 0
            if self.buf is not None:
                self.buf = None                  # a new plant run: start over with it
        if identity is None:
            return self.refused is None
        if identity.dt != self.dt:
            reason = (f'plant run {identity.run_id} steps dt = {identity.dt:g}, this controller '
                      f'dt = {self.dt:g}: refusing it (start both with the same dt)')
        elif identity.d1 != self.plant.d1:
            reason = self._follow_d1(identity.d1)
        else:
            reason = self.refused
        if reason != self.refused:
            self.refused = reason
            if reason:
                self._log('error', reason)
        if self.refused:
            self.stats['refused_states'] += 1
        else:
            self._track_f0(identity.f0)
        return not self.refused

    def _track_f0(self, f0):
        """Follow the partner's load ``f0`` into the stability model (see the module doc)."""
        if not math.isfinite(f0):
            return                               # an older plant: it does not say
        first = not math.isfinite(self._f0_seen)
        self._f0_held = self._f0_held + 1 if f0 == self._f0_seen else 1
        self._f0_seen = f0
        model = self.plant.f0
        if f0 == model and self.followed_f0 == f0:
            return
        if first or abs(f0 - model) >= F0_STEP or self._f0_held >= F0_SETTLE_STATES:
            self._follow_f0(f0)

    def _follow_f0(self, f0):
        """Take the plant's ``f0`` now: the model only (no new force law, no ``changes``)."""
        with self._lock:
            self.followed_f0 = f0
            pending = self._pending
            if pending is not None:                  # judged when it applies (_apply)
                self._pending = (with_updates(pending[0], f0=f0), pending[1], pending[2])
        if f0 != self.plant.f0:
            self._log('info', f'following the plant: f0 = {f0:g} (stability model)')
            self.plant = with_updates(self.plant, f0=f0)
        if self.stability is not None and pending is None:
            self.stability.request(self.plant, self.ctrl)

    def _follow_d1(self, d1):
        """Take the plant's new ``d1`` (the delays are in its natural periods)."""
        plant = with_updates(self.plant, d1=d1)
        errors = validate_plant(plant) + validate_controller(self.ctrl, plant) or \
            validate_controller_timing(self.timing, plant, self.ctrl)
        if errors:
            return f"plant d1 = {d1:g} breaks this controller's settings: " + '; '.join(errors)
        self._log('info', f'following the plant: d1 = {d1:g} (natural period '
                  f'{plant.period:.6g}; delays converted again)')
        self.set_params(plant=plant)
        self._refresh()
        return None

    def on_state(self, k, x, v, identity=None):
        """Take the state of step ``k`` (from plant ``identity``); emit the forces it allows."""
        self.stats['states'] += 1
        if not self._judge(identity):
            return
        self._refresh()
        if self.buf is None or k == 0 and self.k_newest != 0:
            self._start(k, x, v)
        elif k == self.k_newest:
            self._resend(k)
            return
        elif k < self.k_newest or k > self.k_newest + self.window:
            if not self._reject(k, 'stale' if k < self.k_newest else 'ahead'):
                return
            self._start(k, x, v)
        else:
            self._candidate = None
            if k > self.k_newest + 1:
                self.stats['gaps'] += 1
                self._gap_at = k
            self.buf.push(k * self.dt, x, v)
            self.k_newest = k
            sent = self._sent
            while sent and sent[0][0] < k:
                sent.popleft()
        self._command_up_to(k + self.n)

    def _command_up_to(self, j_max):
        buf, ctrl, dt = self.buf, self.ctrl, self.dt
        for j in range(max(self.last_cmd + 1, self.k_newest), j_max + 1):
            t = j * dt
            try:
                if self._gap_at is None or j - self._back >= self._gap_at:
                    # Samples evenly spaced by dt: the offline integrator's arithmetic, bit for
                    # bit (positions in steps from the newest sample, not in seconds).
                    r = j - self.k_newest
                    xd = grid_x(buf.x, buf.v, buf.meta, r - self._tau_d_steps, dt)
                    vd = grid_v(buf.v, buf.a, buf.meta, r - self._tau_v_steps, dt)
                else:                                # a state went missing: search by time
                    xd = buf.lookup(t - self.tau_d)[0]
                    vd = buf.lookup(t - self.tau_v)[1]
            except ValueError as exc:
                self.stats['errors'] += 1
                self._log('error', f'no force for t = {t:.6g}: {exc}')
                return
            u = ctrl.feedback(xd, vd)
            if self._change_pending:
                self._change_pending = False
                self.changes.append((j, ctrl, self.n))
                self._log('info', f'new parameters apply from step {j} (t = {t:.6g})')
            self._send(j, u, xd, vd)
            self._sent.append((j, u, xd, vd))
            self.last_cmd = j
            self.stats['commands'] += 1

    def _resend(self, k):
        self.stats['resends'] += 1
        for j, u, xd, vd in list(self._sent)[:MAX_LOOKAHEAD_STEPS]:
            if j >= k:
                self._send(j, u, xd, vd)
