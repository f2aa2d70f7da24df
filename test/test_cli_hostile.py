"""
Hostile input to the CLI verbs: one-line errors, bounded sizes (issue 11, finding 7).

Each case ran before the fix into a traceback, gigabytes of memory or quietly accepted
nonsense. Every process runs under an address-space limit (``RLIMIT_AS``, 3 GB) and a time
limit, so a regression fails here instead of swapping the machine. Cases: ``response --sigma``
and ``simulate --periods`` sizes (7 GB, 2 TiB before), ``--steady-periods`` above
``--periods``, ``figures --workers 0``, ``demo --scenario nope``, ``ros2 param load`` of a binary
file and of a 355-byte file of nested YAML aliases ("billion laughs", 5 GB before).
"""
import os
from pathlib import Path
import resource
import shutil
import subprocess
import sys

from gear_ros import rosenv
import pytest

GEAR_ROS = [sys.executable, '-m', 'gear_ros.cli']
ROS2 = os.path.join(os.path.dirname(sys.executable), 'ros2')
LIMIT_AS = 3 << 30

LAUGHS = ('a: &a [' + ','.join(['"lol"'] * 9) + ']\n'
          + ''.join(f'{c}: &{c} [' + ','.join([f'*{b}'] * 9) + ']\n'
                    for b, c in zip('abcdefg', 'bcdefgh'))
          + '/gear_controller:\n  ros__parameters:\n    g1: *h\n')     # 9**8 "lol"s


def _limit():
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_AS, LIMIT_AS))


def run(argv, env=None, timeout=120):
    try:
        return subprocess.run(argv, capture_output=True, text=True, timeout=timeout,
                              env=env or {**os.environ, 'MPLBACKEND': 'Agg'},
                              preexec_fn=_limit)
    except subprocess.TimeoutExpired:
        pytest.fail(f'{" ".join(map(str, argv))}: no answer within {timeout} s')


def one_line(proc):
    lines = (proc.stdout + proc.stderr).strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in proc.stderr, proc.stdout + proc.stderr
    return lines[0]


@pytest.mark.parametrize('args, needle', [
    (['response', '--sigma', '-0.3:0.3:100000000'], '100000000 points, the limit is 100000'),
    (['response', '--sigma', '-0.3:0.3:5000', '--numeric'], 'the limit is 2000'),
    (['response', '--sigma', '-0.3:nan:10'], 'finite START < STOP'),
    (['response', '--vary', 'g1=' + ','.join(['0.1'] * 51)], '51 values, the limit is 50'),
    (['simulate', '--periods', '100000000'], 'the limit is 5000000 steps (here 5414 periods)'),
    (['simulate', '--periods', '10', '--steady-periods', '20'],
     '--steady-periods 20 is more than --periods 10'),
    (['figures', '--workers', '0'], '--workers 0: expected 1 to 64 processes'),
    (['figures', '--workers', '100000'], '--workers 100000: expected 1 to 64 processes'),
    (['figures', '--out', '/proc/figs'], '--out /proc/figs: cannot write there'),
    (['demo', '--scenario', 'nope'], "--scenario nope: unknown scenario 'nope'"),
    (['demo', '--rate', '1e9'], '--rate 1e+09: must be in [1, 20000] Hz'),
    (['demo', '--periods', '100000000'], '--periods 100000000: the limit is 1000'),
    (['demo', '--out', '/proc/out'], '--out /proc/out: cannot write there'),
])
def test_verb_refuses_in_one_line(args, needle):
    proc = run(GEAR_ROS + args)
    assert proc.returncode == 2
    line = one_line(proc)
    assert line.startswith(f'gear-ros {args[0]}: error: ') and needle in line, line


@pytest.fixture
def ros2_env(domain_id):
    if not shutil.which(ROS2) and not os.path.exists(ROS2):
        pytest.skip('no ros2 command in this environment')
    pytest.importorskip('rclpy')
    return rosenv.ros_env(domain_id=domain_id)


@pytest.mark.parametrize('content, needle', [
    (LAUGHS.encode(), 'uses a YAML alias (*a, line 2): aliases are not allowed'),
    (bytes(range(256)) * 8, 'is not a text file'),
    (b'/gear_controller:\n  ros__parameters:\n    g1: 0.1\n' + b'#' * (1 << 20),
     'is larger than the limit of 1048576 bytes'),
    (b'[' * 100_000, 'nested deeper than 64 levels'),
])
def test_param_load_refuses_hostile_files(tmp_path, ros2_env, content, needle):
    path = Path(tmp_path) / 'params.yaml'
    path.write_bytes(content)
    proc = run([ROS2, 'param', 'load', '/gear_controller', str(path)], env=ros2_env)
    assert proc.returncode == 1
    line = one_line(proc)
    assert needle in line, line


def test_the_laughs_file_is_small():
    assert len(LAUGHS) < 500 and LAUGHS.count('*') == 64
