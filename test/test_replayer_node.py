"""Replayer node on a real ROS graph: values, order, timing, /clock, start offset, loop."""
import subprocess
import sys
import time

from gear_ros.io import bag_io
from gear_ros.nodes.replayer import main, ReplayerNode
from gear_ros.rosenv import ros_env
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

pytestmark = pytest.mark.ros
T0 = 1_700_000_000_000_000_000
STEP = 20_000_000                      # 50 Hz
N = 60                                 # 1.18 s of log time


def _bag(path, with_clock=False):
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic('/gear/state', 'sensor_msgs/msg/JointState')
        w.add_topic('/gear/transmission_error', 'std_msgs/msg/Float64')
        if with_clock:
            w.add_topic('/clock', 'rosgraph_msgs/msg/Clock',
                        [bag_io.qos_profile(reliability='best_effort', depth=1)])
        for i in range(N):
            t = T0 + i * STEP
            if with_clock:
                w.write('/clock', {'clock': {'sec': 1000 + i, 'nanosec': 0}}, t)
            w.write('/gear/state', {'name': ['gear_mesh'], 'position': [0.1 * i],
                                    'velocity': [float(i)], 'effort': [0.0]}, t)
            w.write('/gear/transmission_error', {'data': 0.1 * i}, t)
    return path


class _Sink:
    """Subscriber node that keeps (arrival time, value) per topic."""

    def __init__(self, ros_context):
        self.node = rclpy.create_node('test_sink', context=ros_context)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.state, self.te, self.clock = [], [], []
        self.node.create_subscription(
            JointState, '/gear/state',
            lambda m: self.state.append((time.monotonic(), m.position[0], m.velocity[0])), qos)
        self.node.create_subscription(
            Float64, '/gear/transmission_error',
            lambda m: self.te.append((time.monotonic(), m.data)), qos)
        self.node.create_subscription(
            Clock, '/clock', lambda m: self.clock.append(
                m.clock.sec * 1_000_000_000 + m.clock.nanosec), QoSProfile(
                    depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))


def _play(ros_context, rep, sink, expect, timeout=30.0):
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sink.node)
    executor.add_node(rep)
    deadline = time.monotonic() + timeout
    pubs = [rep.publisher(t) for t in rep.replayed_topics]
    while not all(p.get_subscription_count() > 0 for p in pubs):
        assert time.monotonic() < deadline, 'subscriber never matched'
        executor.spin_once(timeout_sec=0.02)
    time.sleep(0.2)
    executor.spin_once(timeout_sec=0.0)
    rep.start()
    while not (expect() and (rep.loop or rep.finished.is_set())):
        if time.monotonic() > deadline:
            break
        executor.spin_once(timeout_sec=0.02)
    for _ in range(10):
        executor.spin_once(timeout_sec=0.01)
    executor.remove_node(rep)


def test_replay_values_order_timing_and_clock(ros_context, tmp_path):
    path = _bag(tmp_path / 'r.mcap')
    sink = _Sink(ros_context)
    rep = ReplayerNode(str(path), context=ros_context)
    try:
        assert rep.clock_hz == 40.0                       # no /clock in the bag: generated
        _play(ros_context, rep, sink, lambda: len(sink.state) == N and len(sink.te) == N)
    finally:
        rep.destroy_node()
        sink.node.destroy_node()
    assert [v for _, v, _ in sink.state] == [0.1 * i for i in range(N)]
    assert [v for _, _, v in sink.state] == [float(i) for i in range(N)]
    assert [v for _, v in sink.te] == [0.1 * i for i in range(N)]
    assert len(sink.clock) >= 1 and sink.clock == sorted(sink.clock)
    assert T0 <= sink.clock[0] and sink.clock[-1] <= T0 + (N - 1) * STEP
    assert rep.published == {'/gear/state': N, '/gear/transmission_error': N}


def test_replay_bag_clock_faster_from_offset(ros_context, tmp_path):
    path = _bag(tmp_path / 'c.mcap', with_clock=True)
    sink = _Sink(ros_context)
    rep = ReplayerNode(str(path), rate=2.0, start=0.6, context=ros_context)
    first = 30                                             # 0.6 s at 20 ms steps
    try:
        assert rep.clock_hz is None                        # the bag's /clock is replayed
        _play(ros_context, rep, sink, lambda: len(sink.state) == N - first)
    finally:
        rep.destroy_node()
        sink.node.destroy_node()
    assert [v for _, v, _ in sink.state] == [0.1 * i for i in range(first, N)]
    assert sink.clock and set(sink.clock) <= {(1000 + i) * 1_000_000_000 for i in range(first, N)}
    assert rep.clock_count == 0


def test_replay_clock_option_replaces_bag_clock(ros_context, tmp_path):
    path = _bag(tmp_path / 'k.mcap', with_clock=True)
    sink = _Sink(ros_context)
    rep = ReplayerNode(str(path), clock_hz=100.0, topic_names=['/gear/state', '/clock'],
                       context=ros_context)
    try:
        assert rep.replayed_topics == ['/gear/state']      # neither /clock nor unselected
        _play(ros_context, rep, sink, lambda: len(sink.state) == N)
    finally:
        rep.destroy_node()
        sink.node.destroy_node()
    assert sink.te == []
    assert len(sink.clock) >= 50 and rep.clock_count >= 100
    assert all(T0 <= c <= T0 + (N - 1) * STEP for c in sink.clock)   # log time, not 1000 s


def test_replay_loop(ros_context, tmp_path):
    path = _bag(tmp_path / 'l.mcap')
    sink = _Sink(ros_context)
    rep = ReplayerNode(str(path), rate=4.0, loop=True, topic_names=['/gear/state'],
                       publish_clock=False, context=ros_context)
    try:
        _play(ros_context, rep, sink, lambda: rep.passes >= 2 and len(sink.state) >= 2 * N,
              timeout=20.0)
        rep.stop()
        assert rep.passes >= 2 and rep.finished.is_set()
    finally:
        rep.destroy_node()
        sink.node.destroy_node()
    values = [v for _, v, _ in sink.state]
    assert values[:2 * N] == [0.1 * i for i in range(N)] * 2
    assert sink.clock == []


@pytest.mark.parametrize('args, text', [
    (['{tmp}/missing.mcap'], 'no such file'),
    (['{tmp}/r.mcap', '--rate', '0'], '--rate 0'),
    (['{tmp}/r.mcap', '--start', '5'], 'past the end'),
    (['{tmp}/r.mcap', '--topics', '/nope'], 'not in'),
    (['{tmp}/r.mcap', '--clock', '--no-clock'], 'exclude each other'),
    (['{tmp}/r.mcap', '--rate', 'fast'], 'invalid float value'),
    (['{tmp}/text.mcap'], 'not an MCAP file'),
])
def test_main_bad_input(tmp_path, capsys, args, text):
    _bag(tmp_path / 'r.mcap')
    (tmp_path / 'text.mcap').write_text('hello')
    with pytest.raises(SystemExit) as exc:
        main(['replayer'] + [a.replace('{tmp}', str(tmp_path)) for a in args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and text in err and 'Traceback' not in err, err


def test_node_rejects_bad_values(ros_context, tmp_path):
    path = _bag(tmp_path / 'r.mcap')
    for kwargs, text in [({'rate': -1.0}, 'rate'), ({'start': 9.0}, 'past the end'),
                         ({'topic_names': ['/x']}, 'not in the bag'),
                         ({'clock_hz': 0.0}, 'clock rate')]:
        with pytest.raises(ValueError, match=text):
            ReplayerNode(str(path), context=ros_context, **kwargs)
    with pytest.raises(bag_io.BagError):
        ReplayerNode(str(tmp_path / 'none.mcap'), context=ros_context)


def test_gear_ros_replay_verb(ros_context, domain_id, tmp_path):
    path = _bag(tmp_path / 'v.mcap')
    sink = _Sink(ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sink.node)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'gear_ros.cli', 'replay', str(path), '--rate', '2',
         '--delay', '3', '--topics', '/gear/state'],
        env=ros_env(domain_id=domain_id), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    try:
        deadline = time.monotonic() + 60.0
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        for _ in range(20):
            executor.spin_once(timeout_sec=0.01)
        log, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        sink.node.destroy_node()
    assert proc.returncode == 0, log
    assert 'replay done: /gear/state: 60' in log
    assert [v for _, v, _ in sink.state] == [0.1 * i for i in range(N)]
    assert sink.clock                                   # generated from log time


@pytest.mark.parametrize('rate, start, first', [(1.0, 0.0, 0), (2.0, 0.6, 30)])
def test_playback_is_paced_by_log_time_exactly(ros_context, tmp_path, rate, start, first):
    # Pacing on a fake clock: every message goes out at its log time / rate after the start,
    # and the generated /clock ticks at 40 Hz of log time, never ahead of the data.
    from gear_ros.loop import FakeClock
    path = _bag(tmp_path / 'p.mcap')
    clock = FakeClock()
    rep = ReplayerNode(str(path), rate=rate, start=start, clock=clock, context=ros_context)
    sent, ticks = [], []
    try:
        for topic in rep.replayed_topics:
            rep.publisher(topic).publish = lambda data, topic=topic: sent.append(
                (clock.now(), topic))
        rep._clock_pub.publish = lambda msg: ticks.append((clock.now(), msg.clock.sec * 10**9
                                                           + msg.clock.nanosec))
        t0 = clock.now()
        rep._play()                                          # synchronous: no thread
    finally:
        rep.destroy_node()
    states = [t - t0 for t, topic in sent if topic == '/gear/state']
    want = [(i - first) * STEP / 1e9 / rate for i in range(first, N)]
    assert states == pytest.approx(want, abs=1e-6)
    assert len(sent) == 2 * (N - first)
    bag_start = T0 + int(round(start * 1e9))
    for t, stamp in ticks[:-1]:
        assert stamp == pytest.approx(bag_start + (t - t0) * rate * 1e9, abs=1e3)
        assert stamp <= T0 + (N - 1) * STEP
    period = 1.0 / 40.0
    assert [t - t0 for t, _ in ticks[:-1]] == pytest.approx(
        [k * period for k in range(len(ticks) - 1)], abs=1e-6)
    assert ticks[-1][1] == T0 + (N - 1) * STEP              # the last tick: the end of the bag
