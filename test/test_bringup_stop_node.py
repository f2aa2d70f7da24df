"""
``gear-ros bringup`` stops its children however a stop signal is sent (issue 11, finding 3).

Real processes: the bring-up in lockstep mode with the recorder, on the test's own domain. A
stop signal to the bring-up's PID or to its process group must leave no child running and a
finished MCAP (footer, summary: :func:`gear_ros.io.bag_io.describe`); a child that dies takes
the bring-up down with one line naming it and its exit code. Before the fix SIGTERM and SIGHUP
orphaned every child (the MCAP kept growing) and ``kill -INT PID`` of a bring-up started with
SIGINT ignored (``cmd &`` in a script) did nothing. No timing assertions: only process state
and files, with generous timeouts for a loaded machine.
"""
import os
from pathlib import Path
import re
import signal
import subprocess
import sys

from gear_ros import rosenv
from gear_ros.io import bag_io
import pytest

from support import complete_chunk_messages, wait_until

TIMEOUT = 180.0
MCAP_MAGIC = b'\x89MCAP0\r\n'


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)       # what `cmd &` in a script does


def start_bringup(tmp_path, domain_id, ignore_sigint=False, extra=()):
    """Start the bring-up; return ``(proc, {name: pid}, mcap path)`` once it records data."""
    mcap = tmp_path / 'run.mcap'
    env = rosenv.ros_env(domain_id=domain_id)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'gear_ros.cli', 'bringup', '--mode', 'lockstep', '--record',
         str(mcap), '--log-dir', str(tmp_path / 'logs'), *extra],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
        text=True, start_new_session=True, preexec_fn=_ignore_sigint if ignore_sigint else None)
    line = proc.stdout.readline()
    found = re.search(r'\(([^)]*)\); Ctrl-C stops', line)
    if found is None:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f'bring-up did not start: {line}{out}{err}')
    pids = {name: int(pid) for name, pid in re.findall(r'(\w+) (\d+)', found.group(1))}
    assert set(pids) == {'recorder', 'controller', 'plant'}
    ok = wait_until(lambda: mcap.exists() and complete_chunk_messages(mcap.read_bytes()) > 0,
                    timeout=TIMEOUT, poll=0.2)
    if not ok:
        stop_all(proc, pids)
        pytest.fail('no data recorded: ' + logs(tmp_path))
    return proc, pids, mcap


def logs(tmp_path):
    return ' | '.join(f'{p.name}: {p.read_text()[-800:]}'
                      for p in sorted((tmp_path / 'logs').glob('*.log')))


def running(pid):
    """Return True while ``pid`` exists and is not a zombie."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def stop_all(proc, pids):
    """Clean up after a failed test: the processes this test started, by their PIDs."""
    for pid in list(pids.values()) + [proc.pid]:
        if running(pid):
            os.kill(pid, signal.SIGKILL)
    proc.communicate()


def assert_finished(mcap):
    data = mcap.read_bytes()
    assert data.endswith(MCAP_MAGIC), 'the MCAP has no footer: not finished'
    summary = bag_io.describe(mcap)
    assert summary.chunk_count >= 1 and summary.message_count > 0


@pytest.mark.parametrize('signum, target, ignore_sigint', [
    (signal.SIGTERM, 'pid', False),
    (signal.SIGHUP, 'pid', False),
    (signal.SIGINT, 'pid', True),
    (signal.SIGTERM, 'group', False),
    (signal.SIGINT, 'group', False),
], ids=['TERM-pid', 'HUP-pid', 'INT-pid-ignored-by-shell', 'TERM-group', 'INT-group'])
def test_stop_signal_stops_every_child(tmp_path, domain_id, signum, target, ignore_sigint):
    proc, pids, mcap = start_bringup(tmp_path, domain_id, ignore_sigint)
    try:
        if target == 'group':
            os.killpg(os.getpgid(proc.pid), signum)
        else:
            os.kill(proc.pid, signum)
        try:
            out, err = proc.communicate(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            pytest.fail('the bring-up did not exit after ' + signal.Signals(signum).name)
        left = [name for name, pid in pids.items() if running(pid)]
        assert not left, f'still running after {signal.Signals(signum).name}: {left}'
        assert proc.returncode == 0, err
        assert 'Traceback' not in err
        assert_finished(mcap)
        assert f'wrote {mcap}' in out
    finally:
        stop_all(proc, pids)


def test_children_stop_when_the_bringup_is_killed(tmp_path, domain_id):
    proc, pids, mcap = start_bringup(tmp_path, domain_id)
    try:
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=TIMEOUT)
        ok = wait_until(lambda: not any(running(pid) for pid in pids.values()),
                        timeout=TIMEOUT, poll=0.2)
        assert ok, [name for name, pid in pids.items() if running(pid)]
        assert_finished(mcap)
    finally:
        stop_all(proc, pids)


def test_a_child_dying_takes_the_bringup_down(tmp_path, domain_id):
    proc, pids, mcap = start_bringup(tmp_path, domain_id)
    try:
        os.kill(pids['controller'], signal.SIGKILL)
        try:
            out, err = proc.communicate(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            pytest.fail('the bring-up did not exit when the controller died')
        assert proc.returncode == 1
        lines = err.strip().splitlines()
        assert lines == ['gear-ros bringup: error: controller exited with code -9 (killed by '
                         'SIGKILL); stopping the others'], err
        assert not [name for name, pid in pids.items() if running(pid)]
        assert_finished(mcap)
    finally:
        stop_all(proc, pids)


@pytest.mark.parametrize('option, value, message', [
    ('--record', '/proc/run.mcap', 'cannot create it'),
    ('--record', '{tmp}/' + 'x' * 300 + '.mcap', 'name too long (305 bytes, limit 255)'),
    ('--record', '{tmp}/missing/run.mcap', 'does not exist'),
    ('--log-dir', '/proc/gear_logs', 'cannot write there'),
    ('--log-dir', '{tmp}/file.txt', 'not a directory'),
    ('--rerun', '/proc/run.rrd', 'cannot create it'),
])
def test_output_paths_are_checked_up_front(tmp_path, domain_id, option, value, message):
    (tmp_path / 'file.txt').write_text('')
    value = value.format(tmp=tmp_path)
    res = subprocess.run([sys.executable, '-m', 'gear_ros.cli', 'bringup', option, value],
                         capture_output=True, text=True, timeout=120,
                         env=rosenv.ros_env(domain_id=domain_id))
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'gear-ros bringup: error: {option} '), \
        res.stderr
    assert message in lines[0]
    assert not list(Path(tmp_path).glob('*.mcap'))


def test_unknown_network_setting_is_one_line(domain_id):
    res = subprocess.run([sys.executable, '-m', 'gear_ros.cli', 'bringup'], capture_output=True,
                         text=True, timeout=120,
                         env={**rosenv.ros_env(domain_id=domain_id), 'GEAR_ROS_NETWORK': 'lan'})
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        'gear-ros bringup: error: GEAR_ROS_NETWORK=lan: expected local or hosts']
