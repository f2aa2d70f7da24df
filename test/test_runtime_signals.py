"""
Stop signals over a node process's whole life (``runtime.entry_point``), without ROS.

A stand-in node module (imports slowly, then runs) is started as its console script is, in
its own session; the test sends what a terminal's Ctrl-C under ``ros2 launch`` sends: SIGINT
to the process group, and again.
"""
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

SCRIPT = ('import sys; from gear_ros.nodes.runtime import entry_point; '
          'sys.exit(entry_point("standin:main")())')
STANDIN = textwrap.dedent("""\
    import atexit, signal, sys, time
    from gear_ros.nodes import runtime
    print('importing', flush=True)
    time.sleep(float(sys.argv[1]))           # rclpy, numba, rerun: seconds here


    def report():
        print('atexit SIGINT ignored:', signal.getsignal(signal.SIGINT) is signal.SIG_IGN,
              flush=True)
        time.sleep(float(sys.argv[3]))       # a slow interpreter teardown


    def main():
        atexit.register(report)
        print('starting', flush=True)
        time.sleep(float(sys.argv[2]))       # start-up before runtime.run enters StopSignals
        with runtime.StopSignals() as stop:
            print('running', flush=True)
            return 7 if stop else 1
""")


@pytest.fixture
def start(tmp_path):
    (tmp_path / 'standin.py').write_text(STANDIN)
    started = []

    def start(import_s, startup_s, teardown_s=0.0):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path)] + sys.path))
        process = subprocess.Popen(
            [sys.executable, '-c', SCRIPT, str(import_s), str(startup_s), str(teardown_s)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
            stdin=subprocess.DEVNULL, start_new_session=True)
        started.append(process)
        return process

    yield start
    for process in started:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def wait_line(process, text):
    lines = []
    for line in process.stdout:
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError(f'{text!r} never printed: {lines}')


def ctrl_c(process):
    os.killpg(process.pid, signal.SIGINT)


def test_a_stop_while_the_node_module_imports_exits_0_at_once(start):
    process = start(import_s=60, startup_s=0)
    wait_line(process, 'importing')
    t0 = time.monotonic()
    ctrl_c(process)
    out = process.communicate(timeout=30)[0]
    assert process.returncode == 0, out
    assert time.monotonic() - t0 < 20 and 'Traceback' not in out and 'starting' not in out


def test_a_stop_during_start_up_reaches_the_node_s_stop_signals(start):
    process = start(import_s=0, startup_s=3)
    wait_line(process, 'starting')
    ctrl_c(process)
    ctrl_c(process)
    out = process.communicate(timeout=30)[0]
    assert process.returncode == 7, out           # flagged, handed on, nothing interrupted
    assert 'running' in out and 'Traceback' not in out


def test_signals_after_the_shutdown_are_ignored_until_the_process_is_gone(start):
    process = start(import_s=0, startup_s=0, teardown_s=3)
    wait_line(process, 'atexit SIGINT ignored: True')
    ctrl_c(process)
    ctrl_c(process)
    out = process.communicate(timeout=30)[0]
    assert process.returncode == 1, out            # main's own code, not -2 (SIGINT)
    assert 'Traceback' not in out
