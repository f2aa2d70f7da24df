"""
Live stability of the controller's setting: rightmost root, unstable count and margins.

:class:`StabilityMonitor` answers, for a setting (plant ``d1``, ``d2``, ``eta``, ``f0`` and the
controller's ``g1``, ``g2``, ``tau_d_T``, ``tau_v_T``, ``enabled``), what
:mod:`gear_ros.core.stability` says about the feedback-shifted equilibrium (``f = kf = 0``):

* :meth:`StabilityMonitor.roots`: the rightmost characteristic root, the number of roots right
  of the imaginary axis, computed on the caller's thread (a few ms; the time taken is kept)
  and cached per setting. The controller node calls it from its parameter callback, where a
  setting must be judged before it applies (warn or refuse).
* :meth:`StabilityMonitor.request`: non-blocking; schedules the roots (if not cached) and the
  margins (distance to the boundary along each of ``g1``, ``g2``, ``tau_d_T``, ``tau_v_T``,
  about 0.5-1.5 s of CPU) on the monitor's executor. The controller loop calls it when its
  setting changes, on the control path, so it only looks up a dict and submits.
* :meth:`StabilityMonitor.report`: non-blocking; the diagnostics values of a setting, with
  ``stability = pending`` and ``margins = pending`` while the executor works.

The default executor is one worker *process* (``spawn``, with the parent's main module hidden
and one BLAS thread) at the lowest CPU priority (``nice 19``) on any CPU: it shares no
interpreter lock with the control loop, the scheduler gives it only idle time, and it exits
when the controller process dies. :class:`InlineExecutor` runs each task at
submit (tests on the fake clock, offline use). Caches hold at most ``max_settings`` settings.

A disabled controller is judged as the plant sees it: zero gains (its margins along ``g1``
and ``g2`` say how much gain the equilibrium takes). Saturation, the sensor and actuator
chains and the forcing are not part of this linearisation (``gear-ros stability --chains``
adds the chains' linear parts).
"""
from collections import OrderedDict
from concurrent.futures import Future
import contextlib
from dataclasses import dataclass, field, replace
import math
import os
import sys
import time
import types

from gear_ros.core.params import param

MARGIN_NAMES = ('g1', 'g2', 'tau_d_T', 'tau_v_T')
MARGIN_SAMPLES = 401          # grid points per parameter range before refinement


@dataclass(frozen=True)
class StabilityGuard:
    """What the controller does with a setting whose equilibrium is unstable."""

    refuse_unstable: bool = param(False, 'Refuse parameter changes that make the equilibrium '
                                  'unstable (false: accept them with a warning)')


def effective(ctrl):
    """Return the controller setting as the plant sees it (zero gains when disabled)."""
    if ctrl.enabled:
        return ctrl
    return replace(ctrl, g1=0.0, g2=0.0, enabled=True)


def setting_key(plant, ctrl):
    """Return the hashable setting the stability depends on (nothing else enters)."""
    c = effective(ctrl)
    return (plant.d1, plant.d2, plant.eta, plant.f0, c.g1, c.g2, c.tau_d_T, c.tau_v_T)


@dataclass(frozen=True)
class RootsResult:
    """
    Rightmost root of one setting (``error``: why there is none, e.g. no equilibrium).

    ``seconds`` is the wall time the computation took where it ran.
    """

    root: complex = complex(math.nan, math.nan)
    n_unstable: int = -1
    converged: bool = False
    xe: float = math.nan
    seconds: float = 0.0
    error: str = ''

    @property
    def stable(self):
        """Return True when every root lies left of the imaginary axis."""
        return not self.error and self.n_unstable == 0 and self.root.real < 0.0

    def describe(self):
        """Return one line naming the rightmost root (or the error)."""
        if self.error:
            return self.error
        z = self.root
        verdict = 'stable' if self.stable else 'UNSTABLE'
        return (f'equilibrium {verdict}: rightmost root {z.real:.6g} {z.imag:+.6g}i, '
                f'{self.n_unstable} root(s) right of the imaginary axis')


@dataclass(frozen=True)
class MarginsResult:
    """``{name: (distance, below, above)}`` (NaN: no boundary that side, distance inf)."""

    margins: dict = field(default_factory=dict)
    seconds: float = 0.0
    error: str = ''


def compute_roots(plant, ctrl):
    """Return the :class:`RootsResult` of a setting (``core.stability.equilibrium_stability``)."""
    from gear_ros.core import stability as st
    t0 = time.perf_counter()
    try:
        res = st.equilibrium_stability(plant, effective(ctrl), count=2)
    except ValueError as exc:
        return RootsResult(seconds=time.perf_counter() - t0,
                           error=f'no equilibrium to judge: {exc}')
    sp = res.spectrum
    return RootsResult(complex(sp.rightmost), int(sp.n_unstable), bool(sp.converged),
                       float(res.xe), time.perf_counter() - t0)


def compute_margins(plant, ctrl, samples=MARGIN_SAMPLES):
    """Return the :class:`MarginsResult` of a setting (``core.stability.margins``)."""
    from gear_ros.core import stability as st
    t0 = time.perf_counter()
    try:
        found = st.margins(plant, effective(ctrl), MARGIN_NAMES, samples=samples)
    except ValueError as exc:
        return MarginsResult(seconds=time.perf_counter() - t0, error=str(exc))
    return MarginsResult({n: (m.distance, m.below, m.above) for n, m in found.items()},
                         time.perf_counter() - t0)


def _assess(plant, ctrl, samples, want_roots):
    """Worker task: roots (if wanted) and margins of one setting."""
    return (compute_roots(plant, ctrl) if want_roots else None,
            compute_margins(plant, ctrl, samples))


def _watch_parent(parent, poll_s=0.5):
    while os.getppid() == parent:
        time.sleep(poll_s)
    os._exit(0)                              # the controller is gone (even by SIGKILL)


def _background_priority(parent):
    """
    Worker start: lowest priority, every CPU, exit when the parent process dies.

    The controller may be pinned to the plant's CPU (``GEAR_ROS_CPUS``); the worker is not
    part of the loop, so it may run on any CPU, where at nice 19 it takes only idle time.
    """
    import threading
    try:
        os.nice(19)
    except OSError:                          # not allowed: run at the inherited priority
        pass
    try:
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    except (AttributeError, OSError):        # not Linux, or not allowed: keep the inherited
        pass
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


class InlineExecutor:
    """Run each task when it is submitted (deterministic; for tests and offline use)."""

    def submit(self, fn, *args):
        """Run ``fn(*args)`` now; return a finished ``Future``."""
        future = Future()
        try:
            future.set_result(fn(*args))
        except Exception as exc:             # noqa: B902 (delivered through the future)
            future.set_exception(exc)
        return future

    def shutdown(self, wait=True, cancel_futures=False):
        """Nothing to stop."""


# One BLAS thread in the worker: it is background work, and on this 2-core machine under
# load two OpenBLAS threads made a 322 x 322 eigenvalue problem 17 times slower (1.26 s
# against 0.073 s). Read by the libraries when the worker imports them, hence set at spawn.
WORKER_ENV = {'OPENBLAS_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1'}


class _Spawning:
    """
    While the worker process is spawned: :data:`WORKER_ENV` set, and no main module.

    ``spawn`` copies ``os.environ`` and re-runs the parent's ``__main__`` in the child unless
    it is hidden; the ``ros2 run`` scripts have no ``if __name__ == '__main__'`` guard, so the
    worker would start a second node. The worker needs nothing from ``__main__`` (its task
    lives in this module).
    """

    def __enter__(self):
        self._saved = {k: os.environ.get(k) for k in WORKER_ENV}
        os.environ.update(WORKER_ENV)
        self._main = sys.modules.get('__main__')
        sys.modules['__main__'] = types.ModuleType('__main__')

    def __exit__(self, *exc):
        if self._main is not None:
            sys.modules['__main__'] = self._main
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def background_executor():
    """Return one low-priority worker process (``spawn``: no state shared with rclpy)."""
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing
    return ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context('spawn'),
                               initializer=_background_priority, initargs=(os.getpid(),))


class StabilityMonitor:
    """Cached stability of controller settings (see the module doc)."""

    def __init__(self, executor=None, max_settings=32, samples=MARGIN_SAMPLES):
        self._executor = executor
        self._own_executor = executor is None
        self.max_settings = int(max_settings)
        self.samples = int(samples)
        self._roots = OrderedDict()          # key -> RootsResult
        self._jobs = OrderedDict()           # key -> Future of (RootsResult | None, Margins)
        self.computed_inline = 0             # roots computed on the caller's thread
        self.submitted = 0                   # tasks handed to the executor

    def _trim(self, cache):
        while len(cache) > self.max_settings:
            cache.popitem(last=False)

    def roots(self, plant, ctrl):
        """Return the :class:`RootsResult` of a setting, computing it here if not cached."""
        key = setting_key(plant, ctrl)
        hit = self._roots.get(key) or self._job_roots(key)
        if hit is None:
            hit = compute_roots(plant, ctrl)
            self.computed_inline += 1
        self._roots[key] = hit
        self._roots.move_to_end(key)
        self._trim(self._roots)
        return hit

    def _job_roots(self, key):
        job = self._jobs.get(key)
        if job is None or not job.done() or job.exception() is not None:
            return None
        return job.result()[0]

    def request(self, plant, ctrl):
        """Schedule whatever of a setting is not known yet; never waits."""
        key = setting_key(plant, ctrl)
        if key in self._jobs:
            self._jobs.move_to_end(key)
            return
        first = self._executor is None
        if first:
            self._executor = background_executor()
        try:
            with _Spawning() if first and self._own_executor else contextlib.nullcontext():
                job = self._executor.submit(_assess, plant, ctrl, self.samples,
                                            key not in self._roots)
        except RuntimeError as exc:          # a broken or stopped pool
            job = Future()
            job.set_exception(exc)
        self.submitted += 1
        self._jobs[key] = job
        self._trim(self._jobs)

    def report(self, plant, ctrl):
        """Return the diagnostics values of a setting (what is known now; never waits)."""
        key = setting_key(plant, ctrl)
        job = self._jobs.get(key)
        roots = self._roots.get(key)
        margins = None
        job_error = ''
        if job is not None and job.done():
            if job.exception() is not None:
                job_error = f'stability computation failed: {job.exception()}'
            else:
                job_roots, margins = job.result()
                if roots is None and job_roots is not None:
                    roots = self._roots[key] = job_roots
                    self._trim(self._roots)
        out = {}
        if roots is None:
            out['stability'] = job_error or 'pending'
        elif roots.error:
            out['stability'] = roots.error
        else:
            out.update({'stability': 'stable' if roots.stable else 'UNSTABLE',
                        'rightmost_root_real': float(roots.root.real),
                        'rightmost_root_imag': float(roots.root.imag),
                        'n_unstable_roots': roots.n_unstable,
                        'roots_converged': roots.converged,
                        'roots_ms': 1e3 * roots.seconds})
        if margins is None:
            out['margins'] = job_error or 'pending'
        elif margins.error:
            out['margins'] = margins.error
        else:
            out['margins'] = 'ready'
            out['margins_ms'] = 1e3 * margins.seconds
            for name, (distance, below, above) in margins.margins.items():
                out[f'margin_{name}'] = float(distance)
                out[f'boundary_{name}_below'] = float(below)
                out[f'boundary_{name}_above'] = float(above)
        return out

    def close(self):
        """Stop the worker process (running tasks are abandoned)."""
        if self._executor is not None and self._own_executor:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None
