"""
Recorder node: write live topics to a ros2-profile MCAP (``ros2 bag record`` without rosbag2).

Subscriptions are raw, so the CDR bytes from the wire are stored unchanged; the file layout
(schemas, QoS metadata, chunks, crash safety) is :class:`gear_ros.io.bag_io.Ros2McapWriter`'s.
Each topic is subscribed once a publisher appears (the graph is polled), with a QoS the
publishers can match: reliable only if every publisher offers reliable, transient-local only if
every one offers it. A reliable topic is kept in full (``KEEP_ALL``): the recorder never
overwrites a message it has not written; when its queue is full (Fast DDS: 5000 samples) the
publisher keeps and resends what was not acknowledged, as far as its own history reaches. A
best-effort topic gets a keep-last queue of ``--depth``. The publishers' offered QoS is stored in
the channel metadata, as rosbag2 does.

Taking: the recorded subscriptions are not served by the executor. A taker thread waits on them
alone (the wait releases the GIL), takes everything queued and writes it; after a short take it
pauses ``BATCH_S`` so that messages come in batches rather than one wake-up each (at 20k msg/s
the recorder needs about 0.4-0.55 cores instead of 0.63; the subscriptions have no QoS-event
handlers, whose waitables kept a ``SingleThreadedExecutor`` spinning). The main thread spins the
node (graph polling, parameter services) and handles signals; start-up objects are frozen out of
the cyclic garbage collector (``gc.freeze``), whose full collections stalled the taker 20-90 ms.
What is left is the middleware's: a sample lost on the way (a receive thread descheduled on a
loaded machine) is resent only while the publisher still holds it, e.g. 50 ms for keep-last
1000 at 20k msg/s (``bench/bench_recorder.py --pub-depth``).

Time: the log time of a message is the wall clock (``time.time_ns()``, ns since the Unix
epoch) when the recorder takes it from the middleware, as ``ros2 bag record`` does without
``--use-sim-time``; never ``/clock``. Under ``use_sim_time`` the sim clock may pause, run faster
than real time or jump back on a reset; wall-clock log times stay ordered (``ros2 bag play``
paces and orders by them) and let a replay reproduce the real arrival timing, while sim time
stays in the data: the recorded ``/clock`` messages and the header stamps (which the analysis
uses). Take order is used rather than the rmw's ``received_timestamp`` because messages of
different topics are taken out of arrival order, which would make log times go back; a wall
clock step back is clamped by the writer (``Ros2McapWriter.clamped``). The publish time is the
publisher's ``source_timestamp``. The recorder's own timers (graph polling, closing idle chunks)
run on the steady clock, so a paused or fast ``/clock`` changes neither.

The file is finished on Ctrl-C, SIGTERM and in :meth:`RecorderNode.destroy_node`; after a
SIGKILL or power loss at most the last ``--chunk-seconds`` are lost: ``gear-ros recover``.
A write that fails (a full disk: ENOSPC) stops the recording with one error line and exit
code 1; the chunks written before it stay readable (``gear-ros recover`` rebuilds the index).
The output path is checked before anything starts (:func:`gear_ros.outputs.check_output`:
an existing file, a missing or read-only directory, an over-long name: one line, exit 2).
"""
import argparse
import contextlib
import sys
import threading
import time

from gear_ros import rosenv, topics
from gear_ros.io import bag_io
from gear_ros.nodes import runtime
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.utilities import remove_ros_args

DEFAULT_DEPTH = 5000      # queue per best-effort topic (Fast DDS caps a reader queue at 5000)
DRAIN_MAX = 500           # messages taken from one topic before the others get their turn
WAIT_S = 0.05             # longest wait of the taker (new topics, stop, closing idle chunks)
BATCH_S = 0.005           # pause after a short take: messages gather instead of waking per one


def qos_to_dict(qos):
    """Return a rclpy ``QoSProfile`` as a :func:`gear_ros.io.bag_io.qos_profile` dict."""
    return bag_io.qos_profile(
        reliability=qos.reliability.name.lower(), durability=qos.durability.name.lower(),
        history=qos.history.name.lower(), depth=qos.depth,
        deadline=bag_io.duration_dict(qos.deadline.nanoseconds),
        lifespan=bag_io.duration_dict(qos.lifespan.nanoseconds),
        liveliness=qos.liveliness.name.lower(),
        liveliness_lease_duration=bag_io.duration_dict(
            qos.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def subscription_qos(offered, depth=DEFAULT_DEPTH):
    """
    Return a QoS that matches every offered profile (rclpy ``QoSProfile`` list).

    Reliable: keep all (flow control with the publishers); best effort: keep the last ``depth``.
    """
    reliable = bool(offered) and all(
        q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _hidden(name):
    return any(part.startswith('_') for part in name.split('/'))


class RecorderNode(Node):
    """Record ``topics`` (default :data:`gear_ros.topics.RECORDED`) or all topics to ``output``."""

    def __init__(self, output, topic_names=None, all_topics=False, chunk_seconds=1.0,
                 poll_period=0.5, depth=DEFAULT_DEPTH, fsync=False, **kwargs):
        super().__init__(kwargs.pop('node_name', 'gear_recorder'), **kwargs)
        self._all = all_topics
        wanted = topics.RECORDED if topic_names is None else topic_names
        self._wanted = [] if all_topics else [self.resolve_topic_name(t) for t in wanted]
        self._depth = depth
        self._writer = bag_io.Ros2McapWriter(output, chunk_seconds=chunk_seconds, fsync=fsync)
        self._lock = threading.Lock()       # the writer: taker thread vs. add_topic and close
        self.output = output
        self._subs = {}           # topic -> subscription
        self._taken = ()          # (subscription, topic, class): the taker's, replaced whole
        self._skipped = set()     # topics that cannot be recorded (warned once)
        self._mismatch = set()    # topics with a publisher our QoS does not match (warned once)
        self._stopping = threading.Event()
        self.failure = None       # why the taker stopped early (an exception), else None
        steady = Clock(clock_type=ClockType.STEADY_TIME)    # runs even when /clock is paused
        self._poll_timer = self.create_timer(poll_period, self._discover, clock=steady)
        what = 'all topics' if all_topics else ', '.join(self._wanted)
        self.get_logger().info(f'recording {what} to {output}')
        self._discover()
        self._taker = threading.Thread(target=self._take_loop, name='gear_recorder_taker',
                                       daemon=True)
        self._taker.start()

    @property
    def subscriptions(self):
        """Yield the subscriptions for executors: not the recorded ones (the taker's)."""
        taken = {entry[0] for entry in getattr(self, '_taken', ())}
        for sub in super().subscriptions:
            if sub not in taken:
                yield sub

    @property
    def recording(self):
        """Return True until the file is closed or the taker thread failed."""
        return self._taker.is_alive() and not self._writer.closed

    @property
    def counts(self):
        """Return the messages written so far, per topic."""
        return dict(self._writer.counts)

    @property
    def writer(self):
        """Return the :class:`gear_ros.io.bag_io.Ros2McapWriter` (closed after :meth:`close`)."""
        return self._writer

    def _candidates(self):
        graph = dict(self.get_topic_names_and_types())
        if self._all:
            return [(name, types) for name, types in sorted(graph.items()) if not _hidden(name)]
        return [(name, graph[name]) for name in self._wanted if name in graph]

    def _discover(self):
        if self._writer.closed:
            return
        for name, types in self._candidates():
            if name in self._skipped:
                continue
            infos = self.get_publishers_info_by_topic(name)
            if name in self._subs:
                self._check_match(name, infos)
                continue
            if not infos:
                continue
            self._subscribe(name, types, infos)

    def _subscribe(self, name, types, infos):
        log = self.get_logger()
        type_name = types[0]
        if len(types) > 1:
            log.warning(f'{name} has several types {types}: recording {type_name} only')
        try:
            msg_type = topics.message_class(type_name)
            offered = [info.qos_profile for info in infos if info.topic_type == type_name]
            hashes = {str(i.topic_type_hash) for i in infos if i.topic_type == type_name}
            with self._lock:
                self._writer.add_topic(name, type_name, [qos_to_dict(q) for q in offered],
                                       hashes.pop() if len(hashes) == 1 else None)
        except (ValueError, FileNotFoundError) as exc:
            log.warning(f'not recording {name}: {exc}')
            self._skipped.add(name)
            return
        qos = subscription_qos(offered, self._depth)
        # no QoS-event handlers: their waitables kept an executor awake; _check_match warns
        sub = self.create_subscription(
            msg_type, name, _taken_by_the_taker, qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self._subs[name] = sub
        self._taken = self._taken + ((sub, name, msg_type),)
        history = 'keep all' if qos.history == HistoryPolicy.KEEP_ALL else f'depth {qos.depth}'
        log.info(f'subscribed to {name} ({type_name}, {qos.reliability.name.lower()}, '
                 f'{qos.durability.name.lower()}, {history})')

    def _take_loop(self):
        """Taker thread: wait on the recorded subscriptions only; take and write all queued."""
        try:
            wait_set, size = None, 0
            while not self._stopping.is_set():
                taken = self._taken
                if not taken:
                    self._stopping.wait(WAIT_S)
                    continue
                with contextlib.ExitStack() as stack:
                    stack.enter_context(self.context.handle)
                    for sub, _, _ in taken:
                        stack.enter_context(sub.handle)
                    if size != len(taken):
                        size = len(taken)
                        wait_set = _rclpy.WaitSet(size, 0, 0, 0, 0, 0, self.context.handle)
                    wait_set.clear_entities()
                    for sub, _, _ in taken:
                        wait_set.add_subscription(sub.handle)
                    wait_set.wait(int(WAIT_S * 1e9))          # the GIL is released meanwhile
                    ready = wait_set.get_ready_entities('subscription')
                full = False
                for sub, name, msg_type in taken:
                    if sub.handle.pointer in ready:
                        full |= self._drain(sub, name, msg_type) == DRAIN_MAX
                with self._lock:
                    if not self._writer.closed:
                        self._writer.maybe_flush(time.time_ns())
                if ready and not full:
                    self._stopping.wait(BATCH_S)
        except Exception as exc:  # noqa: B902 - any failure ends recording: report it
            if self.context.ok() and not self._stopping.is_set():
                self.failure = exc
                text = (_describe_os_error(exc) if isinstance(exc, OSError)
                        else f'{type(exc).__name__}: {exc}')
                self.get_logger().error(f'recording stopped: {text}')

    def _drain(self, sub, name, msg_type):
        """Take and write up to ``DRAIN_MAX`` queued messages of one topic; return the count."""
        write = self._writer.write
        time_ns = time.time_ns
        handle = sub.handle
        with self._lock, handle:
            if self._writer.closed:
                return 0
            for count in range(DRAIN_MAX):
                taken = handle.take_message(msg_type, True)
                if taken is None:
                    return count
                write(name, taken[0], time_ns(), taken[1]['source_timestamp'] or None)
        return DRAIN_MAX

    def _check_match(self, name, infos):
        if name in self._mismatch:
            return
        qos = self._subs[name].qos_profile
        if (qos.reliability == ReliabilityPolicy.RELIABLE and any(
                i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)):
            what = 'a best-effort publisher appeared on {}, which is recorded reliable'
        elif (qos.durability == DurabilityPolicy.TRANSIENT_LOCAL and any(
                i.qos_profile.durability == DurabilityPolicy.VOLATILE for i in infos)):
            what = 'a volatile publisher appeared on {}, which is recorded transient-local'
        else:
            return
        self._mismatch.add(name)
        self.get_logger().warning(what.format(name) + ': its messages are not recorded '
                                  '(restart the recorder to include it)')

    def close(self):
        """Stop taking, write what is still queued, finish the file and log counts (idempotent)."""
        self._stopping.set()
        if self._taker.is_alive() and self._taker is not threading.current_thread():
            self._taker.join()
        if self._writer.closed:
            return
        if self.failure is None:
            for sub, name, msg_type in self._taken:
                with contextlib.suppress(Exception):      # a shut-down context: nothing left
                    while self._drain(sub, name, msg_type) == DRAIN_MAX:
                        pass
        with self._lock:
            try:
                self._writer.close()
            except OSError as exc:            # e.g. the disk is full: what is written stays
                if self.failure is None:
                    self.failure = exc
                    self.get_logger().error(f'recording stopped: {_describe_os_error(exc)}')
                self.get_logger().info(
                    f'{self.output} has no summary: it ends at its last complete chunk '
                    f'(gear-ros recover {self.output} restores the index)')
                return
        counts = self._writer.counts
        detail = ', '.join(f'{t}: {n}' for t, n in sorted(counts.items())) or 'none'
        self.get_logger().info(
            f'wrote {self._writer.message_count} messages in {self._writer.chunk_count} chunks '
            f'to {self.output} ({detail})')
        if self._writer.clamped:
            self.get_logger().info(
                f'{self._writer.clamped} log times were raised to keep them non-decreasing')

    def destroy_node(self):
        """Finish the file, then destroy the node."""
        self.close()
        return super().destroy_node()


def _describe_os_error(exc):
    """Return ``'No space left on device (ENOSPC)'`` style text for an ``OSError``."""
    import errno
    name = errno.errorcode.get(exc.errno, '')
    return f'{exc.strerror or exc}' + (f' ({name})' if name else '')


def _taken_by_the_taker(msg):
    raise RuntimeError('recorded subscriptions are taken by the recorder thread, not an executor')


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message}\n')


def build_parser(prog='recorder'):
    """Return the command-line parser of :func:`main` (also used by ``ros2 bag record``)."""
    parser = _ArgumentParser(prog=prog, description='Record ROS 2 topics to an MCAP file.')
    parser.add_argument('-o', '--output', required=True, metavar='FILE.mcap',
                        help='output file (must end in .mcap and not exist)')
    which = parser.add_mutually_exclusive_group()
    which.add_argument('--topics', nargs='+', metavar='T',
                       help=f'topics to record (default: {" ".join(topics.RECORDED)})')
    which.add_argument('-a', '--all', action='store_true', help='record every topic')
    parser.add_argument('--chunk-seconds', type=float, default=1.0, metavar='S',
                        help='close a chunk after S seconds of log time (default 1.0): '
                             'the most a crash can lose')
    parser.add_argument('--depth', type=int, default=DEFAULT_DEPTH, metavar='N',
                        help=f'queue per best-effort topic (default {DEFAULT_DEPTH}): how many '
                             'messages a stalled recorder holds before it drops (reliable '
                             'topics are kept in full; their publishers resend)')
    parser.add_argument('--fsync', action='store_true',
                        help='sync every closed chunk to the disk (power-loss safety)')
    return parser


def parse_args(argv, prog='recorder'):
    """Parse ``argv`` (no program name, no ROS arguments); exit 2 with one line if bad."""
    from gear_ros.outputs import check_output
    parser = build_parser(prog)
    opts = parser.parse_args(argv)
    try:
        check_output(opts.output, '--output', '.mcap')
    except ValueError as exc:
        parser.error(str(exc))
    if not 1 <= opts.depth <= 1_000_000:
        parser.error(f'--depth {opts.depth}: must be in [1, 1000000]')
    if not 0.0 < opts.chunk_seconds < 3600.0:
        parser.error(f'--chunk-seconds {opts.chunk_seconds:g}: must be in (0, 3600)')
    return opts


def main(args=None):
    """Run the recorder until Ctrl-C, SIGTERM or SIGHUP; return the exit code (1: it failed)."""
    argv = list(sys.argv if args is None else args)
    rosenv.apply_defaults()
    opts = parse_args(remove_ros_args(argv)[1:], prog=argv[0].rsplit('/', 1)[-1] or 'recorder')
    return runtime.run(
        lambda context: RecorderNode(opts.output, topic_names=opts.topics, all_topics=opts.all,
                                     chunk_seconds=opts.chunk_seconds, depth=opts.depth,
                                     fsync=opts.fsync, context=context),
        argv, 'recorder', executor_kind='single', done=lambda node: not node.recording,
        exit_code=lambda node: 1 if node.failure is not None else 0)


if __name__ == '__main__':
    sys.exit(main())
