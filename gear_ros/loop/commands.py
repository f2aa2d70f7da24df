"""
Force commands keyed by step: what the plant holds over each step, and when a command is late.

The controller sends the force for step ``j`` ahead of time (its lookahead). :class:`CommandQueue`
keeps those commands by step index until their step starts; :meth:`CommandQueue.take` returns
the force for step ``k``:

* the command for ``k`` if it arrived by the step's deadline;
* otherwise (*late*: never came, or came after the deadline) the newest command that was there
  in time is held, and the step is counted late; a command that arrives after its deadline is
  held from then on;
* no command at all for ``command_timeout`` seconds: zero force (*timed out*) until commands
  return; steps without commands before the first command after a (re)start are not late.

Bounds and hostile input: a command more than :data:`MAX_AHEAD` steps ahead of the step the
plant needs next is rejected and counted (a stray message stamped far in the future must not
fill memory or steer the schedule), so at most ``MAX_AHEAD + 1`` commands are ever held; a
command for a step already taken is stale (counted, held only when it is the newest one).
:meth:`CommandQueue.contiguous_end` is the last step from ``k`` on for which every command is
there: the plant's automatic stall threshold follows it, so a single far-ahead command cannot
drag that threshold either.

Thread safety: :meth:`accept` may run on another thread than :meth:`take` (lockstep: the
executor thread); one lock guards the state.
"""
import math
import threading

from gear_ros.core.params import MAX_LOOKAHEAD_STEPS

# A controller is never further ahead than its lookahead, which is at most this many steps.
MAX_AHEAD = MAX_LOOKAHEAD_STEPS + 2
LEADS_KEPT = 8192         # command lead times kept for the diagnostics percentiles
LATE_KEPT = 10_000        # late step indices remembered (tests, analysis)

ACCEPTED, STALE, AHEAD = 'accepted', 'stale', 'ahead'


class CommandQueue:
    """Commands for future steps, the force held, and lateness accounting (see module doc)."""

    def __init__(self, command_timeout, now):
        self.command_timeout = command_timeout
        self._lock = threading.Lock()
        self.stats = {'received': 0, 'stale': 0, 'rejected_ahead': 0, 'late': 0, 'taken': 0,
                      'timeouts': 0, 'takes': 0}
        self.late_steps = []
        self.leads = [math.nan] * LEADS_KEPT
        self.n_leads = 0
        self.age_sum = 0                     # steps between a held command's step and its use
        self.age_n = 0
        self.timed_out = False
        self.reset(now)

    def reset(self, now):
        """Forget every command (a plant restart); lateness counts again from the first one."""
        with self._lock:
            self._pending = {}               # step -> (u, arrival s)
            self._next_needed = 0
            self._contiguous = -1            # every command from _next_needed to this is held
            self._held = 0.0
            self._held_step = -1
            self._last_arrival = now
            self._seen = False
        self.late_steps = []

    def accept(self, j, u, arrival):
        """
        Store the command for step ``j`` (force ``u``) that arrived at ``arrival`` s.

        Returns :data:`ACCEPTED`, :data:`STALE` (its step was taken already) or :data:`AHEAD`
        (more than :data:`MAX_AHEAD` steps ahead: rejected, nothing changed but the count).
        """
        with self._lock:
            if j > self._next_needed + MAX_AHEAD:
                self.stats['rejected_ahead'] += 1
                return AHEAD
            self.stats['received'] += 1
            self._last_arrival = arrival
            self._seen = True
            if j >= self._next_needed:
                self._pending[j] = (u, arrival)
                while self._contiguous + 1 in self._pending:
                    self._contiguous += 1
                return ACCEPTED
            self.stats['stale'] += 1
            if j > self._held_step:              # arrived after its step started: hold it
                self._held, self._held_step = u, j
            return STALE

    def has(self, k):
        """Return whether the command for step ``k`` is held."""
        with self._lock:
            return k in self._pending

    def __len__(self):
        with self._lock:
            return len(self._pending)

    def contiguous_end(self, k):
        """Return the last step ``>= k`` whose command and all before it (from k) are held."""
        with self._lock:
            end = max(self._contiguous, k - 1)
            while end + 1 in self._pending:
                end += 1
            return end

    def newest(self):
        """Return the newest step a command is held for (the held step when none)."""
        with self._lock:
            return max(self._pending, default=self._held_step)

    def take(self, k, due):
        """
        Return ``(u, late)``: the force for step ``k``, due at ``due`` s (see the module doc).

        ``late`` is True when the step had to hold an older command (counted in ``stats``);
        a timed-out step gives ``u = 0.0`` and is not late.
        """
        with self._lock:
            self.stats['takes'] += 1
            entry = self._pending.pop(k, None)
            self._next_needed = k + 1
            self._contiguous = max(self._contiguous, k)
            timed_out = due - self._last_arrival > self.command_timeout
            too_late = entry is not None and entry[1] > due
            late = False
            if entry is not None and not too_late:
                self._held, self._held_step = entry[0], k
            elif self._seen and not timed_out:
                late = True
                self.stats['late'] += 1
                if len(self.late_steps) < LATE_KEPT:
                    self.late_steps.append(k)
            u = self._held
            age = k - self._held_step
            if too_late:                             # the newest command: held from now on
                self._held, self._held_step = entry[0], k
        if entry is not None:
            self.leads[self.n_leads % LEADS_KEPT] = due - entry[1]
            self.n_leads += 1
            self.stats['taken'] += 1
        if timed_out and entry is None:
            if not self.timed_out:
                self.timed_out = True
                self.stats['timeouts'] += 1
            return 0.0, False
        self.timed_out = False
        if age < k + 1:
            self.age_sum += age
            self.age_n += 1
        return u, late
