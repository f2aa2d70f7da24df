"""Small helpers shared by the node, recording and command-line tests."""
import os
from pathlib import Path
import struct
import subprocess
import sys
import time

PACKAGE = 'gear_ros'
# gear_ros's own `ros2` (gear_ros.ros2cli) run by this Python, wherever the install put (or did
# not put) a `ros2` script: a colcon workspace or a full ROS install has the real one on PATH.
OUR_ROS2 = [sys.executable, '-c', 'import sys; from gear_ros.ros2cli import main; '
            'sys.exit(main())']
GEAR_ROS = [sys.executable, '-m', 'gear_ros.cli']


def gear_ros(*args, check=True, timeout=600):
    """
    Run ``gear-ros ARGS`` as a user does (this Python, the Agg backend) and return the result.

    With ``check`` (the default) a non-zero exit fails the calling test with its stderr.
    """
    proc = subprocess.run(GEAR_ROS + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, 'MPLBACKEND': 'Agg'})
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def gear_ros_prefix():
    """
    Return the install prefix that holds ``lib/gear_ros/<exe>`` and ``share/gear_ros``.

    The first ``AMENT_PREFIX_PATH`` entry that indexes gear_ros (a sourced colcon install, or
    the Makefile's venv), else ``sys.prefix`` (a pip install laid out by ament_layout).
    """
    candidates = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]
    for prefix in filter(None, candidates):
        if (Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
                / PACKAGE).is_file():
            return Path(prefix)
    raise RuntimeError(f'gear_ros is not installed in any of {candidates} (run make setup)')


def ament_prefix_path(prefix=None):
    """Return ``AMENT_PREFIX_PATH`` with gear_ros's prefix first, the rest kept (ROS packages)."""
    prefix = str(prefix or gear_ros_prefix())
    rest = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    return os.pathsep.join([prefix] + [p for p in rest if p != prefix])


def wait_until(cond, timeout=60.0, poll=0.01):
    """Poll ``cond`` every ``poll`` s; return True once it holds, False after ``timeout`` s."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(poll)
    return True


def complete_chunk_messages(data):
    """Count the MCAP messages in ``data`` whose chunk lies whole in it (an mcap-free oracle)."""
    pos, count = 8, 0
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, pos)
        end = pos + 9 + length
        if end > len(data):
            break
        if opcode == 0x06:                                    # Chunk
            body = pos + 9 + 8 + 8 + 8 + 4
            (clen,) = struct.unpack_from('<I', data, body)
            body += 4 + clen
            (rlen,) = struct.unpack_from('<Q', data, body)
            rpos, rend = body + 8, body + 8 + rlen
            while rpos < rend:
                op, ln = struct.unpack_from('<BQ', data, rpos)
                count += op == 0x05                           # Message
                rpos += 9 + ln
        elif opcode == 0x05:
            count += 1
        pos = end
    return count
