"""
Node plumbing shared by every gear_ros node: start, spin, stop signals, clean shutdown.

:func:`run` is the whole life of a node process: network defaults and CPU pinning
(:mod:`gear_ros.rosenv`), a private rclpy context, the node, an executor spun from the main
thread, and on a stop signal the shutdown in a fixed order: the executor stops, the node's
``destroy_node()`` ends its own threads (and finishes its files), ``on_exit`` runs, the
context shuts down. Exit codes: 0 after a stop signal or when ``done()`` holds, 2 for bad
input (one line on stderr, nothing started), else what ``exit_code(node)`` says.

Signals: SIGINT, SIGTERM and SIGHUP only *request* the stop (:class:`StopSignals`); the
handlers stay installed until the shutdown is complete, so the second SIGINT that a terminal
Ctrl-C under ``ros2 launch`` delivers (the terminal's and launch's own) cannot interrupt
``destroy_node()`` half way, and the process still exits with code 0.

The executables (``lib/gear_ros/<exe>``, setup.py's console scripts) enter through
:func:`entry_point`, which holds the same handlers for the whole life of the process: from its
first line, before the node module and its heavy imports (rclpy, numba, rerun) load, until the
interpreter has exited. A stop signal while a node is still starting (under ``ros2 launch``
the slowest start takes seconds) ends it with code 0: at once during the imports, else right
after the node is made. One that comes after the shutdown (a second Ctrl-C) is ignored, so it
cannot kill the process (exit code -2) while the interpreter finalizes, when Python has reset
its own handlers. Only a signal in the interpreter's own start (``site``, before any gear_ros
code runs) can still end a node with a ``KeyboardInterrupt``. Checked with the real
``ros2 launch`` (launch 3.4.3): process-group SIGINT once, twice 0.3 s apart, and during the
start-up.
"""
import gc
import importlib
import os
import signal
import sys

from gear_ros import rosenv

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
SPIN_TIMEOUT_S = 0.1       # longest wait of one spin: how soon a stop request is seen
_process_stop = None       # the StopSignals that entry_point() holds for the process, if any


class StopSignals:
    """
    A context manager that turns stop signals into a flag while it is entered.

    ``received`` lists the signals seen; the object is true once one came. The previous
    handlers are restored on exit. Only the main thread may enter it (Python's rule).
    """

    def __init__(self, signals=STOP_SIGNALS):
        self.signals = tuple(signals)
        self.received = []
        self._previous = {}

    def _on_signal(self, signum, frame):
        self.received.append(signum)

    def __bool__(self):
        return bool(self.received)

    def __enter__(self):
        self._previous = {s: signal.signal(s, self._on_signal) for s in self.signals}
        if _process_stop is not None and _process_stop is not self:
            self.received.extend(_process_stop.received)   # came while the node was starting
        return self

    def __exit__(self, *exc):
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}


def make_executor(context, kind=None):
    """
    Return the executor for a node on ``context``.

    ``kind`` ``'events'`` (default; ``GEAR_ROS_EXECUTOR`` overrides) is rclpy's
    ``EventsExecutor``, which keeps the plant-controller round trip short; ``'single'`` is
    the ``SingleThreadedExecutor``.
    """
    import rclpy.executors
    kind = kind or os.environ.get('GEAR_ROS_EXECUTOR', 'events')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return rclpy.executors.SingleThreadedExecutor(context=context)
    raise ValueError(f'GEAR_ROS_EXECUTOR={kind}: expected events or single')


def spin(executor, stop, done=None):
    """Spin ``executor`` until ``stop`` is true, ``done()`` holds or its context shuts down."""
    from rclpy.executors import ExternalShutdownException
    context = executor.context
    try:
        while not stop and context.ok() and not (done is not None and done()):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    except ExternalShutdownException:
        pass


def freeze_startup_objects():
    """
    Move everything allocated so far out of the cyclic garbage collector's reach.

    Full collections of the start-up objects (modules, compiled kernels) stall a loop thread
    far longer than a step; what the loop allocates later is still collected.
    """
    gc.collect()
    gc.freeze()


def loop_logger(node):
    """
    Return ``log(level, text)`` for the loop layer, writing to ``node``'s logger.

    One call site per severity: rclpy refuses a call site whose severity changes.
    """
    logger = node.get_logger()

    def log(level, text):
        if level == 'error':
            logger.error(text)
        elif level == 'warning':
            logger.warning(text)
        else:
            logger.info(text)

    return log


def error_line(name, exc):
    """Return ``name: error: <first line of exc>`` (no traceback)."""
    text = str(exc).strip().splitlines()
    return f'{name}: error: {text[0] if text else type(exc).__name__}'


def run(make_node, args=None, name='node', executor_kind=None, done=None, on_exit=None,
        exit_code=None):
    """
    Run one node process until a stop signal; return the exit code.

    ``make_node(context)`` builds the node (``ValueError`` or a ROS parameter error: one line,
    exit 2). ``done(node)`` ends the spin early (a replay at its end, a failed recorder);
    ``on_exit(node)`` runs after ``destroy_node()``; ``exit_code(node)`` gives the code of a
    run that was not refused (default 0).
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.signals import SignalHandlerOptions
    try:
        rosenv.apply_defaults()
        rosenv.apply_cpu_pinning()
    except (ValueError, OSError) as exc:
        sys.stderr.write(error_line(name, exc) + '\n')
        return 2
    with StopSignals() as stop:
        context = rclpy.context.Context()
        try:
            rclpy.init(args=args, context=context,
                       signal_handler_options=SignalHandlerOptions.NO)
        except Exception as exc:  # noqa: B902 (RCLError: e.g. a --params-file that is missing)
            sys.stderr.write(error_line(name, exc) + '\n')
            return 2
        try:
            node = make_node(context)
        except (ValueError, ParameterException, OSError) as exc:
            sys.stderr.write(error_line(name, exc) + '\n')
            rclpy.try_shutdown(context=context)
            return 2
        executor = make_executor(context, executor_kind)
        executor.add_node(node)
        freeze_startup_objects()
        try:
            spin(executor, stop, None if done is None else (lambda: done(node)))
        except KeyboardInterrupt:                # a signal outside the handlers' reach
            pass
        finally:
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
            if on_exit is not None:
                on_exit(node)
            rclpy.try_shutdown(context=context)
    return 0 if exit_code is None else exit_code(node)


def run_node(node_cls, args=None, name='node'):
    """Run ``node_cls(context=...)`` with :func:`run` (the entry point of plant and controller)."""
    return run(lambda context: node_cls(context=context), args, name)


class _ProcessStop(StopSignals):
    """The process's StopSignals: while the node module still imports, a stop exits (code 0)."""

    importing = True

    def _on_signal(self, signum, frame):
        super()._on_signal(signum, frame)
        if self.importing:           # seconds of rclpy, numba and rerun imports: nothing runs yet
            raise SystemExit(0)


def entry_point(target):
    """
    Return the console-script function of ``'module:function'`` (a node's ``main``).

    It enters :class:`StopSignals` for the process before it imports ``module`` and never
    leaves it; once ``function`` has returned, the stop signals are ignored for the rest of
    the exit. A stop signal during the imports exits with code 0 at once (``SystemExit`` from
    the handler); one during the rest of the start-up is handed to :func:`run`, which then
    stops right after the node is made.
    """
    def main():
        global _process_stop
        if _process_stop is None:
            _process_stop = _ProcessStop().__enter__()
        try:
            module, function = target.split(':')
            function = getattr(importlib.import_module(module), function)
            _process_stop.importing = False
            return 0 if _process_stop else function()
        finally:
            # Python resets its own handlers to SIG_DFL while the interpreter finalizes (long
            # with numba and rerun loaded): a late SIGINT would then kill the process (-2).
            # Ignored signals stay ignored; nothing is left to stop.
            for signum in _process_stop.signals:
                signal.signal(signum, signal.SIG_IGN)
    main.__doc__ = f'Run {target} with the stop signals held for the whole process.'
    return main


# The executables of setup.py (``ros2 run gear_ros <exe>``).
plant = entry_point('gear_ros.nodes.plant:main')
controller = entry_point('gear_ros.nodes.controller:main')
recorder = entry_point('gear_ros.nodes.recorder:main')
replayer = entry_point('gear_ros.nodes.replayer:main')
rerun_bridge = entry_point('gear_ros.nodes.rerun_bridge:main')
tuner = entry_point('gear_ros.nodes.tuner:main')
