"""
The tuner with its searches off the caller's thread: deterministic whatever they take.

:class:`TunerHost` wraps a :class:`~gear_ros.loop.tuner.Tuner` in deferred mode. The caller
(the tuner node's timer, on the executor thread) :meth:`~TunerHost.push` es samples with the
operating point they were measured at and calls :meth:`~TunerHost.poll`, which never waits:
it feeds the queued samples to the tuner until a window needs a search, hands that search
(:class:`~gear_ros.loop.tuner.SearchRequest`, pure data) to an executor
(``concurrent.futures``: a worker process in the node, so the compiled model does not hold
the executor thread's GIL) and returns; the samples after that window wait in the queue until
the search is done, then go on. So the decisions are a function of the samples and operating
points alone, not of how long a search takes or when ``poll`` runs (tested with searches
finishing at random polls against the synchronous tuner).

Bounded: at most ``max_samples`` samples wait (a search slower than the plant for that long);
past it the oldest are dropped and counted (``dropped_samples``), and the tuner starts its
period bookkeeping afresh (:meth:`~gear_ros.loop.tuner.Tuner.restart_periods`).
"""
from collections import deque

from gear_ros.loop.tuner import search
import numpy as np

MAX_SAMPLES = 200_000


class TunerHost:
    """Feed a deferred tuner from a queue; run its searches on ``executor`` (see the doc)."""

    def __init__(self, tuner, executor, max_samples=MAX_SAMPLES):
        """``executor``: has ``submit(fn, arg) -> future`` (``done()``, ``result()``)."""
        self.tuner = tuner
        tuner.deferred = True
        self.executor = executor
        self.max_samples = int(max_samples)
        self._queue = deque()                 # (t array, x array, plant)
        self._held = 0
        self.future = None
        self.dropped_samples = 0
        self.searches = 0

    @property
    def held(self):
        """Return the number of samples waiting."""
        return self._held

    @property
    def busy(self):
        """Return True while a search runs."""
        return self.future is not None

    def push(self, t, x, plant):
        """Queue samples ``x`` at sim times ``t`` measured at ``plant``."""
        t = np.asarray(t, float)
        x = np.asarray(x, float)
        if t.size == 0:
            return
        self._queue.append((t, x, plant))
        self._held += t.size
        while self._held > self.max_samples and len(self._queue) > 1:
            old_t, _, _ = self._queue.popleft()
            self._held -= old_t.size
            self.dropped_samples += old_t.size
            self.tuner.restart_periods()

    def poll(self):
        """Feed what can be fed without waiting; return the decisions made (in order)."""
        decisions = []
        while True:
            if self.future is not None:
                if not self.future.done():
                    return decisions
                result, self.future = self.future.result(), None
                d = self.tuner.complete(result)
                if d is not None:
                    decisions.append(d)
            while self._queue and self.tuner.request is None:
                t, x, plant = self._queue[0]
                decisions.extend(self.tuner.feed(t, x, plant))
                n = self.tuner.consumed
                self._held -= n
                if n < t.size:
                    self._queue[0] = (t[n:], x[n:], plant)
                else:
                    self._queue.popleft()
            if self.tuner.request is None:
                return decisions
            self.searches += 1
            self.future = self.executor.submit(search, self.tuner.request)


class InlineExecutor:
    """An executor that runs each call at once (the offline runner; tests)."""

    def submit(self, fn, *args):
        """Run ``fn(*args)``; return a done future."""
        from concurrent.futures import Future
        f = Future()
        f.set_result(fn(*args))
        return f
