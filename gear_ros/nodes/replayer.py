"""
Replayer node: publish an MCAP again paced by log time (``ros2 bag play`` without rosbag2).

The stored CDR bytes are published unchanged (rclpy 7.1 ``Publisher.publish(bytes)`` calls
``publish_raw``) on publishers of the recorded type, with a QoS adapted from the recorded
``offered_qos_profiles`` (reliable / transient-local only if every recorded publisher offered
it; rosbag2's default, reliable keep-last 10, when nothing was recorded). Messages go out in
log-time order at ``log_time / rate`` after the start, from ``start`` seconds into the bag,
once or in a loop, from a worker thread so the node stays responsive.

``/clock``: by default the bag's own ``/clock`` is replayed like any topic; a bag without one
(or with ``/clock`` not selected) gets ``/clock`` generated from the log time at 40 Hz. With
``clock_hz`` (``--clock [HZ]``, as ``ros2 bag play --clock``) ``/clock`` is always generated from
log time and the bag's ``/clock`` is not replayed. ``publish_clock=False`` (``--no-clock``)
publishes no generated clock. In a loop the generated clock jumps back at each pass.
"""
import argparse
import math
import sys
import threading
import time

from gear_ros import rosenv, topics
from gear_ros.io import bag_io
from gear_ros.io.replay_options import add_arguments, check_options, DEFAULT_CLOCK_HZ
from gear_ros.loop.clock import WallClock
from gear_ros.nodes import runtime
from gear_ros.topics import message_class
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'


def qos_from_recorded(profiles):
    """Return the publisher QoS for a topic recorded with these offered QoS dicts."""
    if not profiles:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    reliable = all(p.get('reliability') == 'reliable' for p in profiles)
    latched = all(p.get('durability') == 'transient_local' for p in profiles)
    depth = max([10] + [int(p.get('depth') or 0) for p in profiles])
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class ReplayerNode(Node):
    """Replay ``path``: see the module docstring. Call :meth:`start` (or ``autostart=True``)."""

    def __init__(self, path, rate=1.0, start=0.0, loop=False, topic_names=None, clock_hz=None,
                 publish_clock=True, autostart=False, clock=None, **kwargs):
        summary = bag_io.describe(path)           # BagError for unusable files
        if not (rate > 0.0 and math.isfinite(rate)):
            raise ValueError(f'rate must be a positive number, got {rate!r}')
        if not (start >= 0.0 and math.isfinite(start)):
            raise ValueError(f'start must be >= 0 s, got {start!r}')
        if start * 1e9 > summary.duration_ns:
            raise ValueError(f'start {start:g} s is past the end of the bag '
                             f'({summary.duration_ns / 1e9:.3f} s long)')
        if clock_hz is not None and not (0.0 < clock_hz <= 10000.0):
            raise ValueError(f'clock rate must be in (0, 10000] Hz, got {clock_hz!r}')
        recorded = {t.name: t for t in summary.topics}
        wanted = list(recorded) if topic_names is None else list(topic_names)
        missing = [t for t in wanted if t not in recorded]
        if missing:
            raise ValueError(f'not in the bag: {", ".join(missing)} '
                             f'(it has {", ".join(recorded) or "no topics"})')
        super().__init__(kwargs.pop('node_name', 'gear_replayer'), **kwargs)
        self.path, self.rate, self.loop, self.summary = str(path), rate, loop, summary
        self._start_ns = summary.start_ns + int(round(start * 1e9))
        if clock_hz is not None and topics.CLOCK in wanted:
            wanted.remove(topics.CLOCK)           # --clock: the bag's /clock is not replayed
        log = self.get_logger()
        self._pubs = {}
        for name in wanted:
            info = recorded[name]
            if info.serialization_format != bag_io.MESSAGE_ENCODING:
                log.warning(f'skipping {name}: serialization {info.serialization_format!r}')
                continue
            try:
                msg_type = message_class(info.type)
            except ValueError as exc:
                log.warning(f'skipping {name}: {exc}')
                continue
            qos = qos_from_recorded(summary.offered_qos_profiles.get(name, []))
            self._pubs[name] = self.create_publisher(msg_type, name, qos)
        if not self._pubs:
            self.destroy_node()
            raise ValueError('no topic of the bag can be published')
        self.clock_hz = None
        if publish_clock and (clock_hz is not None or topics.CLOCK not in self._pubs):
            self.clock_hz = DEFAULT_CLOCK_HZ if clock_hz is None else float(clock_hz)
            self._clock_pub = self.create_publisher(
                message_class(CLOCK_TYPE), topics.CLOCK,
                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.published = dict.fromkeys(self._pubs, 0)
        self.clock_count = 0
        self.passes = 0
        self.finished = threading.Event()
        self._clock = clock or WallClock()       # paces the playback (a FakeClock in tests)
        self.created = time.monotonic()
        self._stop = threading.Event()
        self._thread = None
        clock = f'/clock generated at {self.clock_hz:g} Hz' if self.clock_hz else (
            'bag /clock' if topics.CLOCK in self._pubs else 'no /clock')
        log.info(f'replaying {len(self._pubs)} topics of {self.path} at rate {rate:g} from '
                 f'{start:g} s{" in a loop" if loop else ""}; {clock}')
        if autostart:
            self.start()

    def publisher(self, topic):
        """Return the publisher of a replayed topic."""
        return self._pubs[topic]

    @property
    def replayed_topics(self):
        """Return the replayed topics."""
        return list(self._pubs)

    def start(self):
        """Start playback in a worker thread (once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._play, name='gear_replayer',
                                            daemon=True)
            self._thread.start()

    def stop(self, timeout=5.0):
        """Stop playback and wait for the worker thread."""
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout)

    def _publish_clock(self, bag_ns):
        msg = self._clock_pub.msg_type()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), 1_000_000_000)
        self._clock_pub.publish(msg)
        self.clock_count += 1

    def _wait_until(self, target_ns, wall0, period_ns, next_tick):
        """Sleep until ``target_ns`` (monotonic), publishing due clock ticks; return next_tick."""
        while not self._stop.is_set():
            now = int(self._clock.now() * 1e9)
            # Ticks only up to the message waited for: after a stall, /clock must not run ahead
            # of the data (or past the end of the bag).
            if period_ns and next_tick <= now and next_tick <= target_ns:
                self._publish_clock(self._start_ns + (next_tick - wall0) * self.rate)
                next_tick += period_ns
                continue
            wake = min(target_ns, next_tick) if period_ns else target_ns
            if wake <= now:
                return next_tick
            self._clock.wait(self._stop, (wake - now) / 1e9)
        return next_tick

    def _play(self):
        period_ns = int(1e9 / self.clock_hz) if self.clock_hz else 0
        try:
            while not self._stop.is_set():
                wall0 = int(self._clock.now() * 1e9)
                next_tick = wall0
                for raw in bag_io.iter_raw(self.path, topics=list(self._pubs),
                                           start_ns=self._start_ns):
                    target = wall0 + int((raw.log_time_ns - self._start_ns) / self.rate)
                    next_tick = self._wait_until(target, wall0, period_ns, next_tick)
                    if self._stop.is_set():
                        return
                    self._pubs[raw.topic].publish(raw.data)
                    self.published[raw.topic] += 1
                self.passes += 1
                if period_ns and not self._stop.is_set():
                    self._publish_clock(self.summary.end_ns)
                if not self.loop:
                    return
        except Exception as exc:  # noqa: B902 - report any failure of the worker, then finish
            self.get_logger().error(f'playback failed: {exc}')
        finally:
            self.finished.set()

    def destroy_node(self):
        """Stop playback, then destroy the node."""
        if hasattr(self, '_stop'):
            self.stop()
        return super().destroy_node()


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message}\n')


def replay(opts, args=None):
    """
    Run a replay for parsed ``opts`` until done or a stop signal; return the exit code.

    ``args``: the ROS arguments for ``rclpy.init`` (``None``: none). Playback starts
    ``opts.delay`` s after the publishers exist, so that subscribers can match. Bad input is
    one line on stderr and exit code 2, before any message is sent.
    """
    started = []

    def done(node):
        if not started and time.monotonic() - node.created >= opts.delay:
            started.append(True)
            node.start()
        return node.finished.is_set()

    def report(node):
        if node.finished.is_set():
            counts = ', '.join(f'{t}: {n}' for t, n in sorted(node.published.items()))
            node.get_logger().info(f'replay done: {counts}; /clock generated: '
                                   f'{node.clock_count}')

    return runtime.run(
        lambda context: ReplayerNode(opts.bag, rate=opts.rate, start=opts.start, loop=opts.loop,
                                     topic_names=opts.topics, clock_hz=opts.clock,
                                     publish_clock=not opts.no_clock, context=context),
        args, 'replayer', executor_kind='single', done=done, on_exit=report)


def main(args=None):
    """Entry point: ``replayer FILE.mcap [--rate R] [--start S] [--loop] [--topics ...]``."""
    argv = list(sys.argv if args is None else args)
    rosenv.apply_defaults()
    parser = _ArgumentParser(prog=argv[0].rsplit('/', 1)[-1] or 'replayer',
                             description='Replay an MCAP file on ROS 2 topics.')
    add_arguments(parser)
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    problem = check_options(opts)
    if problem:
        parser.error(problem)
    try:
        return replay(opts, args=argv)
    except (ValueError, bag_io.BagError) as exc:
        parser.error(str(exc))


if __name__ == '__main__':
    sys.exit(main())
