"""
Plant loop and controller loop joined in one process: offline loop runs and the loop's tests.

:class:`InProcessLoop` connects a :class:`~gear_ros.loop.PlantLoop` and a
:class:`~gear_ros.loop.ControllerLoop` through a simulated link on a clock: a state published
at ``t`` reaches the controller at ``t + state_latency`` (later while the controller is
stalled: it handles what arrived when the stall ends), and a force it sends at ``t'`` reaches
the plant at ``t' + force_latency``. Plant stalls freeze the plant at given steps for given
seconds. With a :class:`~gear_ros.loop.FakeClock` everything is exact and repeatable: the
schedule, the stall pauses, late commands, timeouts. The same classes run in the nodes, so
what is shown here is what the nodes do (DDS aside).

:func:`solve_lockstep` is the offline loop: the lockstep plant driven by the controller loop,
step for step, equal to ``core.solve(control='sampled')`` bit for bit.
"""
import heapq
import itertools
import threading

from gear_ros.core.params import ControllerTiming, PlantTiming
from gear_ros.loop.clock import FakeClock
from gear_ros.loop.controller_loop import ControllerLoop
from gear_ros.loop.plant_loop import PlantLoop
import numpy as np


class InProcessLoop:
    """
    A plant loop and a controller loop over a simulated link (see the module doc).

    ``plant_stalls``: ``{step: seconds}``, the plant freezes for that long before taking the
    step. ``controller_stalls``: ``[(start s, end s)]`` of clock time (relative to the start)
    in which the controller handles nothing. ``controller=False``: no controller (open loop;
    commands can be injected with :meth:`inject_force`). ``states`` collects every
    ``(k, x, v, u)`` the plant published; ``logs`` every ``(level, text)`` of either side.
    ``profile``: an operating profile the plant plays (:mod:`gear_ros.loop.profiles`).
    ``stability``: the controller's :class:`gear_ros.loop.stability_monitor.StabilityMonitor`
    (None: none, as before).
    """

    def __init__(self, plant, ctrl, timing=PlantTiming(), ctrl_timing=ControllerTiming(),
                 clock=None, state_latency=0.0, force_latency=0.0, plant_stalls=None,
                 controller_stalls=(), controller=True, chains=None, profile=None,
                 stability=None):
        self.clock = clock or FakeClock()
        self.t0 = self.clock.now()
        self.state_latency, self.force_latency = state_latency, force_latency
        self.plant_stalls = dict(plant_stalls or {})
        self.controller_stalls = [(self.t0 + a, self.t0 + b) for a, b in controller_stalls]
        self._events = []                        # (time, seq, kind, payload)
        self._seq = itertools.count()
        self.states = []
        self.measured = []                       # (k, xm, vm, command held over step k - 1)
        self.applied = []                        # (k, actuator force held over step k - 1)
        self.logs = []
        self.stop = threading.Event()
        self._draining = False
        self._forces = []
        self._sending_at = self.t0
        self.plant = PlantLoop(plant, timing, self.clock, self._on_publish, poll=self._poll,
                               subscribers=lambda: 1 if controller else 0,
                               log=lambda level, text: self.logs.append(('plant', level, text)),
                               chains=chains, profile=profile)
        self.controller = None
        if controller:
            self.controller = ControllerLoop(
                plant, ctrl, ctrl_timing, self._on_send, self.clock,
                log=lambda level, text: self.logs.append(('controller', level, text)),
                stability=stability)
        if hasattr(self.clock, 'listeners'):
            self.clock.listeners.append(lambda old, new: self._drain(new))

    # ---- the link ----
    def _push(self, when, kind, payload):
        heapq.heappush(self._events, (when, next(self._seq), kind, payload))

    def _controller_free_at(self, t):
        for start, end in self.controller_stalls:
            if start <= t < end:
                return end
        return t

    def _on_publish(self, k, x, v, u, xm, vm, u_cmd, u_applied):
        self.states.append((k, x, v, u))
        self.measured.append((k, xm, vm, u_cmd))
        self.applied.append((k, u_applied))
        if self.controller is not None:
            self._push(self.clock.now() + self.state_latency, 'state',
                       (k, xm, vm, self.plant.identity))

    def _on_send(self, j, u, xd, vd):
        partner = self.controller.partner
        sender = None if partner is None else (partner, self.controller.controller_id)
        self._push(self._sending_at + self.force_latency, 'force', (j, u, sender))

    def inject_force(self, when, j, u, sender=None):
        """Deliver a force for step ``j`` (from ``(plant run, controller)``) at ``when``."""
        self._push(when, 'force', (j, u, sender))

    def inject_state(self, when, k, x, v, identity=None):
        """Deliver a state of step ``k`` (of plant ``identity``) to the controller at ``when``."""
        self._push(when, 'state', (k, x, v, identity))

    def _drain(self, now):
        """Deliver every event due by ``now`` (in time order)."""
        if self._draining:
            return
        self._draining = True
        try:
            while self._events and self._events[0][0] <= now:
                when, _, kind, payload = heapq.heappop(self._events)
                if kind == 'state':
                    free = self._controller_free_at(when)
                    if free > when:                 # the controller is stalled: later
                        self._push(free, kind, payload)
                        continue
                    self._sending_at = when
                    self.controller.on_state(*payload)
                else:
                    self._forces.append((when, payload))
        finally:
            self._draining = False

    def _poll(self):
        k = self.plant.k
        stall = self.plant_stalls.pop(k, None)
        if stall:
            self.clock.sleep(stall)
        self._drain(self.clock.now())
        forces, self._forces = self._forces, []
        for when, (j, u, sender) in forces:
            self.plant.accept(j, u, arrival=when, sender=sender)

    # ---- running ----
    def run_steps(self, n, max_cycles=None):
        """Realtime or fast: run the plant loop until ``n`` steps are taken; return the plant."""
        self.plant.boundary()                    # a reset or a change may be pending
        target = self.plant.k + n
        cycles = 0
        limit = max_cycles or 20 * n + 1000
        while self.plant.k < target and self.plant.status == 'running':
            self.plant.cycle(self.stop)
            cycles += 1
            if cycles > limit:
                raise RuntimeError(f'the loop made no progress: step {self.plant.k} of {target}')
        return self.plant

    def run_lockstep(self, n):
        """Lockstep: deliver messages and advance until ``n`` more steps are taken."""
        target = self.plant.k + n
        self.plant.lockstep_advance()
        while self.plant.k < target and self.plant.status == 'running':
            if not self._events:
                raise RuntimeError(f'lockstep stalled at step {self.plant.k}')
            self._drain(self._events[0][0])
            self._poll()
            self.plant.lockstep_advance()
        return self.plant

    def trajectory(self):
        """Return ``(k, x, v, u)`` arrays of the published states, one per step, in order."""
        seen = {}
        for k, x, v, u in self.states:
            seen[k] = (x, v, u)
        ks = np.array(sorted(seen))
        xvu = np.array([seen[k] for k in ks]).reshape(-1, 3)
        return ks, xvu[:, 0], xvu[:, 1], xvu[:, 2]


def solve_lockstep(plant, ctrl, n_steps, ctrl_timing=ControllerTiming()):
    """
    Run the loop of the nodes offline in lockstep for ``n_steps``; return ``(t, x, v, u)``.

    ``u[k]`` is the force held over step ``k`` (the last repeats the one before, as in
    ``core.solve``). Equals ``core.solve(plant, ctrl, ..., control='sampled')``.
    """
    loop = InProcessLoop(plant, ctrl, PlantTiming(mode='lockstep', wait_for_subscribers=0),
                         ctrl_timing)
    loop.run_lockstep(n_steps)
    k, x, v, u_end = (a[:n_steps + 1] for a in loop.trajectory())
    u = np.empty_like(x)
    u[:-1] = u_end[1:]
    u[-1] = u[-2] if len(u) > 1 else 0.0       # core.solve's convention for the last sample
    return k * plant.dt, x, v, u
