"""
Recorder and ``ros2 bag record`` on bad output paths and a full disk (issue 11, finding 7).

Before: a read-only or over-long ``-o`` ended in a traceback, and a full disk logged an error
and then a traceback. Now: one line and exit 2 before anything starts; a full disk stops the
recording with one error line and exit code 1, the chunks written before it kept.
"""
import os
import signal
import subprocess
import sys
import time

from gear_ros import rosenv, topics
from gear_ros.nodes.qos import GEAR_QOS
import numpy as np
import pytest
from sensor_msgs.msg import JointState

from support import wait_until

LONG = 'x' * 300


@pytest.mark.parametrize('cmd, output, message', [
    ('recorder', '/proc/run.mcap', 'cannot create it'),
    ('recorder', '{tmp}/' + LONG + '.mcap', 'name too long (305 bytes, limit 255)'),
    ('recorder', '{tmp}/' + 'd/' * 2100 + 'run.mcap', 'path too long'),
    ('bag', '/proc/run.mcap', 'cannot create it'),
    ('bag', '/proc/bag', 'cannot create the bag folder'),
    ('bag', '{tmp}/' + LONG, 'name too long'),
])
def test_bad_output_is_one_line(tmp_path, domain_id, cmd, output, message):
    output = output.format(tmp=tmp_path)
    argv = ([sys.executable, '-m', 'gear_ros.nodes.recorder', '-o', output] if cmd == 'recorder'
            else [os.path.join(os.path.dirname(sys.executable), 'ros2'), 'bag', 'record', '-o',
                  output, '-a'])
    res = subprocess.run(argv, capture_output=True, text=True, timeout=120,
                         env=rosenv.ros_env(domain_id=domain_id))
    assert res.returncode in (1, 2), res.stderr
    lines = (res.stdout + res.stderr).strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in lines[0], res.stdout + res.stderr
    assert message in lines[0]
    assert len(lines[0]) < 300


@pytest.fixture
def small_disk(tmp_path):
    """Yield a directory on a 256 kB tmpfs (needs root and mount; skipped otherwise)."""
    path = tmp_path / 'full'
    path.mkdir()
    if os.geteuid() != 0:
        pytest.skip('needs root to mount a small tmpfs')
    res = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=256k', 'tmpfs', str(path)],
                         capture_output=True, text=True)
    if res.returncode:
        pytest.skip(f'mount -t tmpfs failed: {res.stderr.strip()}')
    try:
        yield path
    finally:
        subprocess.run(['umount', '-l', str(path)], capture_output=True)


def test_full_disk_is_one_error_and_exit_1(small_disk, ros_context, domain_id):
    out = small_disk / 'run.mcap'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'gear_ros.nodes.recorder', '-o', str(out), '--chunk-seconds',
         '0.2'], env=rosenv.ros_env(domain_id=domain_id), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    import rclpy
    node = rclpy.create_node('gear_test_flood', context=ros_context)
    pub = node.create_publisher(JointState, topics.STATE, GEAR_QOS)
    rng = np.random.default_rng(1)
    try:
        assert wait_until(lambda: pub.get_subscription_count() > 0 or proc.poll() is not None,
                          timeout=120.0, poll=0.05), 'the recorder never subscribed'
        end = time.monotonic() + 120.0
        k = 0
        while proc.poll() is None and time.monotonic() < end:
            msg = JointState()
            msg.header.stamp.sec = k
            msg.position = [0.0]
            msg.velocity = [0.0]
            msg.effort = rng.standard_normal(2000).tolist()      # incompressible
            pub.publish(msg)
            k += 1
            time.sleep(0.01)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        text, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        node.destroy_node()
    assert proc.returncode == 1, text
    assert 'Traceback' not in text, text
    errors = [ln for ln in text.splitlines() if 'ERROR' in ln]
    assert len(errors) == 1 and 'No space left on device (ENOSPC)' in errors[0], text
    assert out.read_bytes()[:8] == b'\x89MCAP0\r\n'
