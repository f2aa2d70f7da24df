"""
Clocks for the loop: the wall clock, and a fake one for deterministic tests.

A clock has ``now()`` (monotonic seconds), ``sleep(s)`` and ``wait(event, s)`` (sleep that
ends early when ``event`` is set; returns whether it is set). The loop layer reads time only
through its clock, so a test drives every schedule, stall and timeout exactly.
"""
import time


class WallClock:
    """``time.monotonic`` and real sleeps."""

    @staticmethod
    def now():
        """Return monotonic seconds."""
        return time.monotonic()

    @staticmethod
    def sleep(seconds):
        """Sleep ``seconds`` (nothing for <= 0)."""
        if seconds > 0.0:
            time.sleep(seconds)
        else:
            time.sleep(0)                      # yield to other threads

    @staticmethod
    def wait(event, seconds):
        """Wait up to ``seconds`` for ``event``; return whether it is set."""
        return event.wait(max(seconds, 0.0))


class FakeClock:
    """
    Time that moves only when told: ``sleep`` and ``wait`` advance it, as does :meth:`advance`.

    ``on_advance(t_old, t_new)`` callbacks run whenever time moves (a simulated network
    delivers its messages there), so code that sleeps sees the world change.
    """

    def __init__(self, start=1000.0):
        self.t = float(start)
        self.listeners = []

    def now(self):
        """Return the current fake time."""
        return self.t

    def advance(self, seconds):
        """Move time forward by ``seconds`` (>= 0) and notify the listeners."""
        if seconds < 0.0:
            raise ValueError(f'time cannot go back ({seconds!r} s)')
        old = self.t
        self.t = old + seconds
        for listener in list(self.listeners):
            listener(old, self.t)

    def sleep(self, seconds):
        """Advance by ``seconds`` (at least nothing)."""
        self.advance(max(seconds, 0.0))

    def wait(self, event, seconds):
        """Advance by ``seconds`` unless ``event`` is set; return whether it is set."""
        if not event.is_set():
            self.advance(max(seconds, 0.0))
        return event.is_set()
