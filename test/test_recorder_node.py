"""Recorder node on a real ROS graph: in-process, and as a process stopped by SIGTERM/SIGKILL."""
import contextlib
from pathlib import Path
import signal
import struct
import subprocess
import sys
import time

from gear_ros.io import bag_io
from gear_ros.nodes.recorder import main, RecorderNode, subscription_qos
from gear_ros.rosenv import ros_env
import pytest
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterValue
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter as RclpyParameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from support import complete_chunk_messages, wait_until

pytestmark = pytest.mark.ros
FAKE_NODE = '/test_param_source'


def _spin_until(executor, cond, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.02)
    return True


def _read(path):
    out = {}
    with AnyReader([Path(path)]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def test_records_exactly_what_was_published(ros_context, tmp_path):
    out = tmp_path / 'live.mcap'
    pub_node = rclpy.create_node('test_publisher', context=ros_context)
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {
        '/gear/state': pub_node.create_publisher(JointState, '/gear/state', reliable),
        '/gear/transmission_error': pub_node.create_publisher(
            Float64, '/gear/transmission_error', reliable),
        '/clock': pub_node.create_publisher(Clock, '/clock', QoSProfile(
            depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)),
        '/parameter_events': pub_node.create_publisher(
            ParameterEvent, '/parameter_events', reliable),
        '/not/recorded': pub_node.create_publisher(Float64, '/not/recorded', reliable),
    }
    rec = RecorderNode(str(out), context=ros_context, poll_period=0.1)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(pub_node)
    executor.add_node(rec)
    try:
        assert _spin_until(executor, lambda: all(
            p.get_subscription_count() > 0 for t, p in pubs.items() if t != '/not/recorded'))
        n = 60
        for i in range(n):
            js = JointState(name=['gear_mesh'], position=[0.01 * i], velocity=[-0.5 * i],
                            effort=[float(i)])
            js.header.stamp.sec, js.header.stamp.nanosec = i, 10 * i
            pubs['/gear/state'].publish(js)
            pubs['/gear/transmission_error'].publish(Float64(data=0.01 * i))
            clock = Clock()
            clock.clock.sec = i
            pubs['/clock'].publish(clock)
            pubs['/not/recorded'].publish(Float64(data=1.0))
            if i % 10 == 0:
                pubs['/parameter_events'].publish(ParameterEvent(
                    node=FAKE_NODE, changed_parameters=[Parameter(
                        name='g1', value=ParameterValue(type=3, double_value=0.1 * i))]))
            executor.spin_once(timeout_sec=0.005)
        assert _spin_until(executor, lambda: all(
            rec.counts.get(t, 0) >= n for t in ('/gear/state', '/gear/transmission_error',
                                                '/clock')))
        _spin_until(executor, lambda: False, timeout=0.3)        # let stragglers arrive
        assert rec.counts['/gear/state'] == n
    finally:
        rec.destroy_node()
        pub_node.destroy_node()
    assert rec.writer.closed
    got = _read(out)
    assert '/not/recorded' not in got
    assert [m.position[0] for m in got['/gear/state']] == [0.01 * i for i in range(n)]
    assert [m.effort[0] for m in got['/gear/state']] == [float(i) for i in range(n)]
    assert [(m.header.stamp.sec, m.header.stamp.nanosec) for m in got['/gear/state']] == [
        (i, 10 * i) for i in range(n)]
    assert [m.data for m in got['/gear/transmission_error']] == [0.01 * i for i in range(n)]
    assert [m.clock.sec for m in got['/clock']] == list(range(n))
    events = [m for m in got['/parameter_events'] if m.node == FAKE_NODE]
    assert [e.changed_parameters[0].value.double_value for e in events] == [
        0.1 * i for i in range(0, n, 10)]
    summary = bag_io.describe(out)
    clock_qos = summary.offered_qos_profiles['/clock']
    assert [q['reliability'] for q in clock_qos] == ['best_effort']
    assert summary.offered_qos_profiles['/gear/state'][0]['reliability'] == 'reliable'


def test_all_topics_found_later_even_with_paused_sim_time(ros_context, tmp_path):
    out = tmp_path / 'all.mcap'
    # use_sim_time with no /clock: ROS time stands still; polling must still find topics
    rec = RecorderNode(str(out), all_topics=True, context=ros_context, poll_period=0.1,
                       parameter_overrides=[RclpyParameter('use_sim_time', value=True)])
    pub_node = rclpy.create_node('test_publisher_all', context=ros_context)
    pub = pub_node.create_publisher(Float64, '/custom/signal', 10)   # appears after start-up
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(pub_node)
    executor.add_node(rec)
    try:
        assert _spin_until(executor, lambda: pub.get_subscription_count() > 0)
        for i in range(5):
            pub.publish(Float64(data=float(i)))
        assert _spin_until(executor, lambda: rec.counts.get('/custom/signal', 0) == 5)
    finally:
        rec.destroy_node()
        pub_node.destroy_node()
    assert [m.data for m in _read(out)['/custom/signal']] == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_subscription_qos_keeps_all_of_reliable_topics():
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    qos = subscription_qos([reliable, latched], depth=77)
    assert (qos.history, qos.reliability, qos.durability) == (
        HistoryPolicy.KEEP_ALL, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    assert subscription_qos([latched]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    qos = subscription_qos([reliable, best_effort], depth=77)     # one best-effort publisher
    assert (qos.history, qos.depth, qos.reliability) == (
        HistoryPolicy.KEEP_LAST, 77, ReliabilityPolicy.BEST_EFFORT)


@pytest.mark.parametrize('argv, text', [
    ([], 'the following arguments are required: -o/--output'),
    (['-o', 'x.txt'], 'must end in .mcap'),
    (['-o', '{tmp}/a.mcap', '--chunk-seconds', '0'], '--chunk-seconds 0'),
    (['-o', '{tmp}/exists.mcap'], 'exists already'),
    (['-o', '{tmp}/no/dir/a.mcap'], 'does not exist'),
    (['-o', '{tmp}/a.mcap', '--topics', '/a', '-a'], 'not allowed with'),
])
def test_main_bad_arguments(tmp_path, capsys, argv, text):
    (tmp_path / 'exists.mcap').write_bytes(b'')
    argv = [a.replace('{tmp}', str(tmp_path)) for a in argv]
    with pytest.raises(SystemExit) as exc:
        main(['recorder'] + argv + ['--ros-args', '-r', '__node:=x'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and text in err, err
    assert not (tmp_path / 'a.mcap').exists()


def _start_recorder(out, domain_id, topic='/test/seq'):
    return subprocess.Popen(
        [sys.executable, '-m', 'gear_ros.nodes.recorder', '-o', str(out), '--topics', topic,
         '--chunk-seconds', '0.5'],
        env=ros_env(domain_id=domain_id), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)


@contextlib.contextmanager
def _recorder(node, out, domain_id, topic='/test/seq'):
    """Yield a recorder process; afterwards kill it if still running and destroy ``node``."""
    proc = _start_recorder(out, domain_id, topic)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        node.destroy_node()


def _publisher(ros_context):
    node = rclpy.create_node('test_seq_publisher', context=ros_context)
    pub = node.create_publisher(Float64, '/test/seq', QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    return node, pub, executor


def _wait(cond, timeout=30.0):
    return wait_until(cond, timeout, poll=0.05)


def test_sigterm_finishes_the_file(ros_context, domain_id, tmp_path):
    out = tmp_path / 'term.mcap'
    node, pub, executor = _publisher(ros_context)
    with _recorder(node, out, domain_id) as proc:
        assert _spin_until(executor, lambda: pub.get_subscription_count() > 0, 60.0)
        for i in range(200):
            pub.publish(Float64(data=float(i)))
            time.sleep(0.001)
        # wait until a time-closed chunk holds everything, then stop it with SIGTERM
        assert _wait(lambda: complete_chunk_messages(out.read_bytes()) == 200)
        proc.send_signal(signal.SIGTERM)
        log, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, log
    assert 'wrote 200 messages' in log
    bag_io.check_bag(out)                                  # finished: footer and summary
    assert [m.data for m in _read(out)['/test/seq']] == [float(i) for i in range(200)]


def test_sigkill_then_recover_keeps_complete_chunks(ros_context, domain_id, tmp_path):
    out = tmp_path / 'killed.mcap'
    node, pub, executor = _publisher(ros_context)
    with _recorder(node, out, domain_id) as proc:
        assert _spin_until(executor, lambda: pub.get_subscription_count() > 0, 60.0)
        first = 150
        for i in range(first):
            pub.publish(Float64(data=float(i)))
            time.sleep(0.002)
        # the 0.5 s chunk limit closes (and flushes) a chunk holding all of them
        assert _wait(lambda: complete_chunk_messages(out.read_bytes()) == first)
        for i in range(first, first + 100):                  # these stay in the open chunk
            pub.publish(Float64(data=float(i)))
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    with pytest.raises(bag_io.BagError, match='unfinished'):
        bag_io.describe(out)
    in_chunks = complete_chunk_messages(out.read_bytes())
    fixed = tmp_path / 'fixed.mcap'
    report = bag_io.recover(out, fixed)
    assert not report.source_finished
    assert report.messages_kept == in_chunks >= first
    values = [m.data for m in _read(fixed)['/test/seq']]
    assert values == [float(i) for i in range(in_chunks)]


def _wait_count(path, n, quiet=5.0, timeout=90.0):
    """Wait until the file's complete chunks hold ``n`` messages, or stop growing for ``quiet``."""
    deadline = time.monotonic() + timeout
    count, changed = -1, time.monotonic()
    while time.monotonic() < deadline:
        now = complete_chunk_messages(path.read_bytes())
        if now >= n:
            return now
        if now != count:
            count, changed = now, time.monotonic()
        elif time.monotonic() - changed > quiet:
            return now
        time.sleep(0.1)
    return count


def test_burst_is_recorded_completely(ros_context, domain_id, tmp_path):
    # A reliable publisher bursts N messages as fast as it can; its history holds all of them,
    # so any loss is the recorder's (a reader queue that overflows, a stalled taker).
    n = 20000
    out = tmp_path / 'burst.mcap'
    node = rclpy.create_node('test_burst_publisher', context=ros_context)
    pub = node.create_publisher(JointState, '/test/burst', QoSProfile(
        depth=n, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    with _recorder(node, out, domain_id, '/test/burst') as proc:
        assert _spin_until(executor, lambda: pub.get_subscription_count() > 0, 60.0)
        msg = JointState(name=['gear_mesh'], position=[0.5], velocity=[0.0], effort=[0.0])
        for i in range(n):
            msg.header.stamp.sec = i
            pub.publish(msg)
        _wait_count(out, n)
        proc.send_signal(signal.SIGINT)
        log, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, log
    seqs = [struct.unpack_from('<i', m.data, 4)[0]
            for m in bag_io.iter_raw(out, topics=['/test/burst'])]
    missing = n - len(set(seqs) & set(range(n)))
    assert missing == 0 and seqs == list(range(n)), f'{missing} of {n} missing; {log[-300:]}'
