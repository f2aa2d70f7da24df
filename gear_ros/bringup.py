"""
Start and stop the gear_ros node processes; set parameters and read topics while they run.

:class:`Bringup` runs the plant and the controller (and optionally the MCAP recorder and the
Rerun bridge) as separate processes with one scenario (``--ros-args --params-file
config/NAME.yaml``), on a private ``ROS_DOMAIN_ID`` with discovery kept on this host
(:mod:`gear_ros.rosenv`). :meth:`Bringup.stop` ends them in order (plant and controller first,
then the recorder and bridge so their files are complete): SIGINT, then SIGTERM, then SIGKILL
after timeouts. The children get their own session, so a terminal Ctrl-C reaches only this
process, which then stops them in that order (``gear-ros bringup`` turns SIGINT, SIGTERM and
SIGHUP into that stop, :mod:`gear_ros.cli.bringup`).

:class:`RosClient` talks to the running nodes the way ``ros2 param set`` and ``ros2 topic echo``
would: the standard ``/<node>/set_parameters`` service and plain subscriptions. This module
imports rclpy only when a :class:`RosClient` is made, so ``import gear_ros.bringup`` stays
ROS-free.
"""
import collections
import contextlib
import copy
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from gear_ros import rosenv, topics
from gear_ros.core import scenario_path
from gear_ros.core.params import PLANT_MODES

PLANT, CONTROLLER, RECORDER, RERUN_BRIDGE = 'plant', 'controller', 'recorder', 'rerun_bridge'
TUNER = 'tuner'
MODULES = {PLANT: 'gear_ros.nodes.plant', CONTROLLER: 'gear_ros.nodes.controller',
           RECORDER: 'gear_ros.nodes.recorder', RERUN_BRIDGE: 'gear_ros.nodes.rerun_bridge',
           TUNER: 'gear_ros.nodes.tuner'}
NODE_NAMES = {PLANT: 'gear_plant', CONTROLLER: 'gear_controller'}


def ros_value(value):
    """Return ``value`` as a ``-p name:=value`` literal of the right ROS type."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        text = repr(value)
        if 'e' in text and '.' not in text.split('e')[0]:
            mantissa, exponent = text.split('e')
            text = f'{mantissa}.0e{exponent}'
        return text
    return str(value)


def node_command(name, args=(), params_file=None, params=None):
    """
    Return the argv that runs node ``name`` with this Python.

    Through the node's console-script function (:func:`gear_ros.nodes.runtime.entry_point`), as
    ``ros2 run`` does: its stop-signal handlers are in place before the heavy imports.
    """
    code = (f'import sys; sys.argv[0] = {name!r}; from gear_ros.nodes import runtime; '
            f'sys.exit(runtime.{name}())')
    cmd = [sys.executable, '-c', code, *args]
    ros_args = []
    if params_file is not None:
        ros_args += ['--params-file', str(params_file)]
    for key, value in (params or {}).items():
        ros_args += ['-p', f'{key}:={ros_value(value)}']
    if ros_args:
        cmd += ['--ros-args', *ros_args]
    return cmd


class Bringup:
    """
    The gear loop's processes for one scenario (a context manager: stops them on exit).

    ``params`` go to both nodes, ``plant_params``/``controller_params`` to one (all as
    ``-p name:=value`` after the params file, so they win). The plant waits for as many
    ``/gear/state`` subscribers as processes were started before it (``wait_for_subscribers``;
    add your own observers to it). ``log_dir`` gets one ``<name>.log`` per process (default:
    inherit this process's stdout and stderr). ``controller=False`` starts no controller.
    ``loop_cpus``: CPUs for the plant and the controller (``'1'``, ``'0,1'``; None: not pinned;
    ``'auto'``: in realtime mode both on one CPU, :func:`gear_ros.rosenv.loop_cpus`).
    ``stop_with_parent``: the children get SIGTERM if this process dies without stopping them
    (a SIGKILL; Linux ``PR_SET_PDEATHSIG``, tied to the thread that starts them: only for a
    process that starts them from its main thread, as ``gear-ros bringup`` does).
    ``tuner_params``: also start the tuner node (``gear_ros.nodes.tuner``, the same params
    file, these parameters; None: no tuner). It is stopped with the sinks, after the loop.
    ``units`` / ``face_width_mm``: the Rerun bridge's ``--units`` / ``--face-width-mm MM``
    (physical series, :meth:`gear_ros.core.units.GearUnits.from_options`; a bad face width
    raises ValueError here, before anything starts). :meth:`commands` gives the argv of every
    process :meth:`start` starts.
    """

    def __init__(self, scenario='baseline', mode='realtime', rate_hz=None, record=None,
                 rerun=None, params=None, plant_params=None, controller_params=None,
                 domain_id=None, log_dir=None, controller=True, loop_cpus='auto',
                 stop_with_parent=False, tuner_params=None, units=False, face_width_mm=None):
        if mode not in PLANT_MODES:
            raise ValueError(f'mode must be one of {", ".join(PLANT_MODES)}, got {mode!r}')
        if loop_cpus == 'auto':
            loop_cpus = rosenv.loop_cpus() if mode == 'realtime' else None
        elif loop_cpus is not None:
            rosenv.parse_cpus(loop_cpus)
        self.loop_cpus = loop_cpus
        self.scenario_file = scenario_path(scenario)
        self.mode = mode
        self.record = None if record is None else Path(record)
        self.rerun = None if rerun is None else Path(rerun)
        from gear_ros.core.units import GearUnits
        GearUnits.from_options(units, face_width_mm)           # ValueError for a bad one
        self._rerun_units = []
        if units or face_width_mm is not None:
            self._rerun_units.append('--units')
        if face_width_mm is not None:
            self._rerun_units += ['--face-width-mm', repr(float(face_width_mm))]
        self._params = dict(params or {})
        self._plant_params = {'mode': mode, **(plant_params or {})}
        if rate_hz is not None:
            self._plant_params['rate_hz'] = float(rate_hz)
        self._controller_params = dict(controller_params or {})
        self._want_controller = controller
        self._tuner_params = None if tuner_params is None else dict(tuner_params)
        self._domain_id = domain_id
        self._log_dir = None if log_dir is None else Path(log_dir)
        self._stop_with_parent = stop_with_parent
        self._stack = contextlib.ExitStack()
        self.processes = {}                  # name -> Popen, in start order
        self.env = None

    @property
    def domain_id(self):
        """Return the ``ROS_DOMAIN_ID`` the processes use (known after :meth:`start`)."""
        return self._domain_id

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def start(self):
        """Start the processes (recorder and bridge first, the plant last); return self."""
        if self._domain_id is None:
            self._domain_id = self._stack.enter_context(rosenv.private_domain())
        self.env = rosenv.ros_env(domain_id=self._domain_id)
        try:
            for name, spec in self._plan():
                self.start_node(name, **spec)
        except BaseException:
            self.stop()
            raise
        return self

    def _plan(self):
        """Return ``[(name, start_node keywords)]`` in start order (the plant last)."""
        plan = []
        if self.record is not None:
            plan.append((RECORDER, {'args': ['-o', str(self.record)]}))
        if self.rerun is not None:
            plan.append((RERUN_BRIDGE, {'args': ['--save', str(self.rerun), '--scenario',
                                                 str(self.scenario_file), *self._rerun_units]}))
        if self._want_controller:
            plan.append((CONTROLLER, {'params': {**self._params, **self._controller_params},
                                      'params_file': self.scenario_file}))
        if self._tuner_params is not None:
            plan.append((TUNER, {'params': self._tuner_params,
                                 'params_file': self.scenario_file}))
        subscribers = len(plan)                      # all of them subscribe to the state
        plan.append((PLANT, {'params': {'wait_for_subscribers': subscribers, **self._params,
                                        **self._plant_params},
                             'params_file': self.scenario_file}))
        return plan

    def commands(self):
        """Return ``{name: argv}`` of the processes :meth:`start` starts, in start order."""
        return {name: node_command(name, spec.get('args', ()), spec.get('params_file'),
                                   spec.get('params'))
                for name, spec in self._plan()}

    def start_controller(self, **params):
        """Start (or restart) the controller process, with extra ``params`` if given."""
        return self.start_node(CONTROLLER, params={**self._params, **self._controller_params,
                                                   **params}, params_file=self.scenario_file)

    def start_node(self, name, args=(), params=None, params_file=None):
        """Start one node process ``name`` (see :data:`MODULES`); return its ``Popen``."""
        old = self.processes.get(name)
        if old is not None and old.poll() is None:
            raise RuntimeError(f'{name} is already running (pid {old.pid})')
        cmd = node_command(name, args, params_file, params)
        env = self.env
        if name in (PLANT, CONTROLLER) and self.loop_cpus is not None:
            env = {**env, rosenv.CPUS_VAR: self.loop_cpus}
        out = None
        if self._log_dir is not None:
            self._log_dir.mkdir(parents=True, exist_ok=True)
            out = self._stack.enter_context(open(self._log_dir / f'{name}.log', 'ab'))
        self.processes[name] = subprocess.Popen(
            cmd, env=env, stdout=out, stderr=subprocess.STDOUT if out else None,
            stdin=subprocess.DEVNULL, start_new_session=True,
            preexec_fn=_stop_with_parent if self._stop_with_parent else None)
        return self.processes[name]

    def alive(self):
        """Return ``{name: True while running}``."""
        return {name: p.poll() is None for name, p in self.processes.items()}

    def wait(self, duration=None, poll=0.1, stop=None):
        """
        Wait ``duration`` s (None: forever) or until a process exits; return its name.

        Returns None after ``duration`` or as soon as ``stop`` (e.g. a
        :class:`gear_ros.nodes.runtime.StopSignals`) is true.
        """
        end = None if duration is None else time.monotonic() + duration
        while (end is None or time.monotonic() < end) and not stop:
            for name, p in self.processes.items():
                if p.poll() is not None:
                    return name
            time.sleep(poll if end is None else max(0.0, min(poll, end - time.monotonic())))
        return None

    def kill(self, name, sig=signal.SIGKILL):
        """Send ``sig`` to process ``name`` and reap it; return its exit code."""
        p = self.processes[name]
        if p.poll() is None:
            p.send_signal(sig)
        return p.wait(timeout=30.0)

    def stop(self, sigint_timeout=10.0, sigterm_timeout=5.0):
        """Stop every process (SIGINT, SIGTERM, SIGKILL); return ``{name: exit code}``."""
        loop = [n for n in self.processes if n in (PLANT, CONTROLLER)]
        sinks = [n for n in self.processes if n not in (PLANT, CONTROLLER)]
        codes = {}
        for group in (loop, sinks):
            codes.update(_terminate({n: self.processes[n] for n in group},
                                    sigint_timeout, sigterm_timeout))
        self._stack.close()
        return codes


def _stop_with_parent():
    """In the child before exec: SIGTERM when the parent dies (Linux ``PR_SET_PDEATHSIG``)."""
    import ctypes
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)


def _terminate(procs, sigint_timeout, sigterm_timeout):
    for sig, timeout in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                         (signal.SIGKILL, 30.0)):
        running = [p for p in procs.values() if p.poll() is None]
        if not running:
            break
        for p in running:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(sig)
        end = time.monotonic() + timeout
        for p in running:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.0, end - time.monotonic()))
    return {name: p.poll() for name, p in procs.items()}


class Inbox:
    """
    Messages collected from a topic: appended by the executor thread, read by any other.

    Iterating (``list(inbox)``) takes a snapshot under a lock, so a reader never sees the
    collection change under it. ``keep`` bounds what is kept (the oldest go first).
    """

    def __init__(self, keep):
        self._items = collections.deque(maxlen=keep)
        self._lock = threading.Lock()

    def append(self, item):
        """Add ``item`` (thread-safe)."""
        with self._lock:
            self._items.append(item)

    def snapshot(self):
        """Return a list of everything held now."""
        with self._lock:
            return list(self._items)

    def drain(self):
        """Return everything held now and forget it (thread-safe)."""
        with self._lock:
            items = list(self._items)
            self._items.clear()
        return items

    def __iter__(self):
        return iter(self.snapshot())

    def __len__(self):
        with self._lock:
            return len(self._items)


class RosClient:
    """
    A small rclpy node on ``domain_id`` for parameters, the reset service and topic reads.

    Everything is thread-safe; an executor thread spins the node. Close it (or use ``with``).
    """

    def __init__(self, domain_id=None, name='gear_ros_client'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        rosenv.apply_defaults()
        self._rclpy = rclpy
        self._context = rclpy.context.Context()
        if domain_id is None:
            rclpy.init(context=self._context)
        else:
            rclpy.init(context=self._context, domain_id=int(domain_id))
        self.node = rclpy.create_node(f'{name}_{os.getpid()}', context=self._context,
                                      start_parameter_services=False)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._clients = {}
        self._inboxes = {}
        self._listeners = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException
        with contextlib.suppress(ExternalShutdownException, KeyboardInterrupt):
            self._executor.spin()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Stop spinning and shut the private context down."""
        self._executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self._context)
        self._thread.join(timeout=5.0)

    def _call(self, srv_type, service, request, timeout):
        with self._lock:
            client = self._clients.get(service)
            if client is None:
                client = self._clients[service] = self.node.create_client(srv_type, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {service} is not available')
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            raise TimeoutError(f'no answer from {service} within {timeout:g} s')
        return future.result()

    def set_parameters(self, node, timeout=10.0, **values):
        """
        Set parameters of ``node`` one by one as ``ros2 param set`` does.

        Returns ``{name: (successful, reason)}``. The ROS type follows the Python type
        (``1`` is an INTEGER and is rejected by a DOUBLE parameter, as on the command line).
        """
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        response = self._call(SetParameters, f'/{node.lstrip("/")}/set_parameters', request,
                              timeout)
        return {k: (r.successful, r.reason) for k, r in zip(values, response.results)}

    def get_parameters(self, node, names, timeout=10.0):
        """Return ``{name: value}`` of ``node``'s parameters ``names``."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        names = list(names)
        response = self._call(GetParameters, f'/{node.lstrip("/")}/get_parameters',
                              GetParameters.Request(names=names), timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, response.values)}

    def trigger(self, service, timeout=10.0):
        """Call a ``std_srvs/Trigger`` service; return ``(success, message)``."""
        from std_srvs.srv import Trigger
        response = self._call(Trigger, service, Trigger.Request(), timeout)
        return response.success, response.message

    def subscribe(self, topic, keep=1_000_000, depth=1000):
        """
        Start collecting ``topic``; return its :class:`Inbox` of ``(monotonic s, message)``.

        The subscription keeps the loop QoS but a history of ``depth`` (a reader that falls
        behind a lockstep burst must not drop states).
        """
        with self._lock:
            inbox = self._inboxes.get(topic)
            if inbox is not None:
                return inbox
            inbox = self._inboxes[topic] = Inbox(keep)
            listeners = self._listeners[topic] = []
        from gear_ros.nodes import qos
        profile = copy.copy({topics.DIAGNOSTICS: qos.DIAGNOSTICS_QOS,
                             topics.CLOCK: qos.CLOCK_QOS}.get(topic, qos.GEAR_QOS))
        profile.depth = max(profile.depth, depth)

        def on_message(msg):
            inbox.append((time.monotonic(), msg))
            for listener in list(listeners):
                listener(msg)

        self.node.create_subscription(topics.message_class(topics.TYPES[topic]), topic, on_message,
                                      profile)
        return inbox

    def snapshot(self, topic):
        """Return the ``(monotonic s, message)`` pairs collected from ``topic`` so far."""
        return self.subscribe(topic).snapshot()

    def wait_for(self, topic, predicate=None, timeout=10.0):
        """Return the first message on ``topic`` from now on passing ``predicate``, or None."""
        self.subscribe(topic)
        found = []
        done = threading.Event()

        def listener(msg):
            if not done.is_set() and (predicate is None or predicate(msg)):
                found.append(msg)
                done.set()

        listeners = self._listeners[topic]
        listeners.append(listener)
        try:
            done.wait(timeout)
        finally:
            listeners.remove(listener)
        return found[0] if found else None
