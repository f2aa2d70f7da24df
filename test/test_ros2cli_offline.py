"""
The pip-only ``ros2`` command without a ROS graph: parsing, typing, formats, exit codes.

Expected strings are ros2cli Jazzy's (ros2param, ros2topic, ros2run, ros2pkg) and rosbag2's
``format_bag_metadata.cpp``; the CLI runs as a subprocess like a user runs it.
"""
import argparse
import os
import subprocess
import sys
import textwrap

from gear_ros.ros2cli import bag, msgconv, param, topic
from gear_ros.rosenv import ros_env
import pytest
from support import ament_prefix_path, gear_ros_prefix, OUR_ROS2
import yaml


def ros2(*argv, env=None, timeout=60):
    """Run gear_ros's ros2 command; return the CompletedProcess (text)."""
    if env is None:
        env = ros_env(domain_id=0)
        env['AMENT_PREFIX_PATH'] = ament_prefix_path()
    return subprocess.run([*OUR_ROS2, *argv], capture_output=True, text=True, timeout=timeout,
                          env=env, stdin=subprocess.DEVNULL)


# --- parameter values ------------------------------------------------------------------------

@pytest.mark.parametrize('text, type_id, field, value', [
    ('1', 2, 'integer_value', 1),
    ('1.0', 3, 'double_value', 1.0),
    ('0.2', 3, 'double_value', 0.2),
    ('-3e-2', 4, 'string_value', '-3e-2'),     # PyYAML's YAML 1.1 needs a dot in floats
    ('true', 1, 'bool_value', True),
    ('False', 1, 'bool_value', False),
    ('hello', 4, 'string_value', 'hello'),
    ("'1'", 4, 'string_value', '1'),
    ('[1, 2]', 7, 'integer_array_value', [1, 2]),
    ('[1.0, 2.5]', 8, 'double_array_value', [1.0, 2.5]),
    ('[true, false]', 6, 'bool_array_value', [True, False]),
    ('[a, b]', 9, 'string_array_value', ['a', 'b']),
    ('[1, a]', 4, 'string_value', '[1, a]'),
    ('{a: 1}', 4, 'string_value', '{a: 1}'),
    ('@x: [', 4, 'string_value', '@x: ['),     # YAML error: a string, never a traceback
])
def test_values_are_typed_as_ros2cli_types_them(text, type_id, field, value):
    parsed = param.parse_value(text)
    assert parsed.type == type_id
    got = getattr(parsed, field)
    assert (list(got) if isinstance(value, list) else got) == value


def test_dump_nests_dotted_names_and_load_reads_them_back(tmp_path):
    values = {'gain': 0.2, 'use_sim_time': False, 'nested.count': 3, 'nested.deep.x': 'a',
              'weights': [0.1, 0.2]}
    text = param.dump_text('/gear_test', values)
    assert yaml.safe_load(text) == {'/gear_test': {'ros__parameters': {
        'gain': 0.2, 'use_sim_time': False, 'weights': [0.1, 0.2],
        'nested': {'count': 3, 'deep': {'x': 'a'}}}}}
    assert text.startswith('/gear_test:\n  ros__parameters:\n')
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    loaded = {p.name: param.python_value(p.value)
              for p in param.parameters_from_file(str(path), '/gear_test')}
    assert loaded == values


def test_load_selects_the_node_and_the_wildcard(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    a: 1.0\n'
                    'gear_plant:\n  ros__parameters:\n    b: 2\n'
                    '/other:\n  ros__parameters:\n    c: 3\n')
    names = [p.name for p in param.parameters_from_file(str(path), '/gear_plant', True)]
    assert names == ['a', 'b']
    names = [p.name for p in param.parameters_from_file(str(path), '/gear_plant')]
    assert names == ['b']
    with pytest.raises(RuntimeError, match='Param file does not contain parameters for /x'):
        param.parameters_from_file(str(path), '/x')
    path.write_text('/x: [1, 2]\n')
    with pytest.raises(RuntimeError, match='not a valid ROS parameter file for node /x'):
        param.parameters_from_file(str(path), '/x')
    with pytest.raises(RuntimeError, match='Cannot read parameter file'):
        param.parameters_from_file(str(tmp_path / 'missing.yaml'), '/x')


def test_describe_text_shows_range_read_only_and_step():
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    text = param.format_descriptor(ParameterDescriptor(
        name='gain', type=3, description='Feedback gain [-].',
        floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.0, step=0.0)]))
    assert text == ('Parameter name: gain\n  Type: double\n  Description: Feedback gain [-].\n'
                    '  Constraints:\n    Min value: 0.0\n    Max value: 1.0\n')
    text = param.format_descriptor(ParameterDescriptor(
        name='n', type=2, read_only=True, additional_constraints='odd only',
        integer_range=[IntegerRange(from_value=1, to_value=9, step=2)]))
    assert text == ('Parameter name: n\n  Type: integer\n  Constraints:\n'
                    '    Read only: true\n    Min value: 1\n    Max value: 9\n    Step: 2\n'
                    '    Additional constraints: odd only\n')


# --- messages ---------------------------------------------------------------------------------

def test_message_yaml_is_ros2_topic_echo_text():
    from sensor_msgs.msg import JointState
    msg = JointState(name=['gear_mesh'], position=[0.1, -2.5], velocity=[0.5])
    msg.header.stamp.sec = 7
    assert msgconv.message_to_yaml(msg) == textwrap.dedent("""\
        header:
          stamp:
            sec: 7
            nanosec: 0
          frame_id: ''
        name:
        - gear_mesh
        position:
        - 0.1
        - -2.5
        velocity:
        - 0.5
        effort: []
        """)
    assert 'position: <sequence type: double, length: 2>' in \
        msgconv.message_to_yaml(msg, no_arr=True).replace("'", '')
    assert msgconv.message_to_yaml(msg, truncate_length=1).count("- '...'") == 1
    assert msgconv.message_to_csv(msg) == '7,0,,gear_mesh,0.1,-2.5,0.5,'


def test_fixed_arrays_and_nested_sequences_round_trip():
    cls = msgconv.get_message('geometry_msgs/msg/PoseArray')
    msg = cls()
    setters = msgconv.set_message_fields(
        msg, {'header': 'auto', 'poses': [{'position': {'x': 1.5}}, {}]},
        expand_header_auto=True, expand_time_now=True)
    assert len(setters) == 1 and [p.position.x for p in msg.poses] == [1.5, 0.0]
    imu = msgconv.get_message('sensor_msgs/Imu')()
    msgconv.set_message_fields(imu, {'orientation_covariance': [1, 2, 3, 4, 5, 6, 7, 8, 9]})
    back = msgconv.message_to_ordereddict(imu)
    assert back['orientation_covariance'] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]


@pytest.mark.parametrize('values, error', [
    ({'dat': 1.0}, AttributeError),
    ({'data': 'x'}, (TypeError, ValueError, AssertionError)),
    (5, TypeError),
])
def test_bad_fields_raise(values, error):
    with pytest.raises(error):
        msgconv.set_message_fields(msgconv.get_message('std_msgs/msg/Float64')(), values)


@pytest.mark.parametrize('name', ['std_msgs/msg/Nope', 'nope_msgs/msg/X', 'std_msgs', 'a/b/c/d',
                                  'std_msgs/srv/Float64'])
def test_invalid_message_types(name):
    with pytest.raises(ValueError, match='The passed message type is invalid'):
        msgconv.get_message(name)


# --- topic hz ---------------------------------------------------------------------------------

class _Clock:
    def __init__(self):
        self.ns = 1_000_000_000

    def now(self):
        return argparse.Namespace(nanoseconds=self.ns)


def test_rate_meter_reports_like_ros2_topic_hz():
    clock = _Clock()
    meter = topic.RateMeter(clock, window_size=5)
    reports = []
    for k in range(40):                      # 10 Hz, one late message
        clock.ns += 150_000_000 if k == 20 else 100_000_000
        meter.on_message(None)
        stats = meter.statistics()
        if stats:
            reports.append(stats)
    assert len(reports) >= 3
    rate, lo, hi, std, window = reports[-1]
    assert window == 5 and abs(rate * 1e9 - 10.0) < 1e-9
    assert topic.format_rate(*reports[-1]) == (
        'average rate: 10.000\n\tmin: 0.100s max: 0.100s std dev: 0.00000s window: 5')
    assert any(r[2] == 150_000_000 for r in reports)


# --- bag --------------------------------------------------------------------------------------

def test_bag_info_layout_matches_rosbag2():
    text = bag.format_info(
        files=['run_0.mcap'], size_bytes=6051, storage_id='mcap', ros_distro='jazzy',
        duration_ns=2_000_000_005, start_ns=1_700_000_000_123_456_789, message_count=30,
        topics=[('/gear/state', 'sensor_msgs/msg/JointState', 20, 'cdr'),
                ('/clock', 'rosgraph_msgs/msg/Clock', 10, 'cdr')])
    lines = text.split('\n')
    assert lines[0] == '' and lines[1] == 'Files:             run_0.mcap'
    assert lines[2:5] == ['Bag size:          5.9 KiB', 'Storage id:        mcap',
                          'ROS Distro:        jazzy']
    assert lines[5] == 'Duration:          2.000000005s'
    assert lines[6].startswith('Start:             ') and \
        lines[6].endswith('.123456789 (1700000000.123456789)')
    assert lines[7].endswith('(1700000002.123456794)')
    assert lines[8:] == [
        'Messages:          30',
        'Topic information: Topic: /clock | Type: rosgraph_msgs/msg/Clock | Count: 10 | '
        'Serialization Format: cdr',
        '                   Topic: /gear/state | Type: sensor_msgs/msg/JointState | Count: 20 '
        '| Serialization Format: cdr',
        'Service:           0', 'Service information: ', '']
    assert [bag.format_size(n) for n in (0, 1023, 1024, 5 * 1024 ** 2 + 1)] == \
        ['0 B', '1023 B', '1.0 KiB', '5.0 MiB']


def _record_args(**kw):
    base = {'topics_positional': [], 'topics': [], 'all': False, 'all_topics': False,
            'output': None, 'chunk_seconds': None}
    base.update(kw)
    return argparse.Namespace(**base)


def test_bag_record_maps_to_the_recorder(tmp_path):
    out = str(tmp_path / 'run')
    folder, mcap, argv = bag.record_plan(_record_args(topics_positional=['/a'], topics=['/b'],
                                                      output=out))
    assert folder == out and mcap == os.path.join(out, 'run_0.mcap')
    assert argv == ['-o', mcap, '--topics', '/a', '/b']
    folder, mcap, argv = bag.record_plan(_record_args(all=True, output=out + '.mcap',
                                                      chunk_seconds=0.5))
    assert folder is None and argv == ['-o', out + '.mcap', '-a', '--chunk-seconds', '0.5']
    with pytest.raises(RuntimeError, match='Can not specify topics and -a at the same time'):
        bag.record_plan(_record_args(all=True, topics=['/a']))
    with pytest.raises(RuntimeError, match='Need to specify one option'):
        bag.record_plan(_record_args())
    (tmp_path / 'run').mkdir()
    with pytest.raises(RuntimeError, match=r"\[ERROR\] \[ros2bag\]: Output folder '.*run' "
                                           'already exists.'):
        bag.record_plan(_record_args(all=True, output=out))
    assert bag.default_bag_name().startswith('rosbag2_20')


def test_bag_play_maps_to_the_replayer():
    args = argparse.Namespace(rate=2.0, start_offset=1.5, loop=True, topics=['/a', '/b'],
                              clock=40)
    assert bag.play_argv(args, 'x.mcap') == [
        'x.mcap', '--rate', '2.0', '--start', '1.5', '--loop', '--topics', '/a', '/b',
        '--clock', '40.0']
    args = argparse.Namespace(rate=1.0, start_offset=0.0, loop=False, topics=[], clock=0)
    assert bag.play_argv(args, 'x.mcap') == ['x.mcap', '--no-clock']


def _write_bag(path):
    bag_io = pytest.importorskip('gear_ros.io.bag_io')
    from std_msgs.msg import Float64
    with bag_io.Ros2McapWriter(str(path)) as writer:
        writer.add_topic('/gear/te', 'std_msgs/msg/Float64')
        for k in range(5):
            writer.write('/gear/te', Float64(data=0.1 * k), log_time_ns=10**18 + k * 10**8)
    return bag_io


def test_bag_folder_metadata_is_rosbag2_v9_and_info_reads_it(tmp_path):
    folder = tmp_path / 'run'
    folder.mkdir()
    _write_bag(folder / 'run_0.mcap')
    bag.write_metadata(str(folder), str(folder / 'run_0.mcap'))
    info = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    required = {'version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
                'topics_with_message_count', 'relative_file_paths', 'compression_format',
                'compression_mode', 'files', 'custom_data', 'ros_distro'}
    assert required <= set(info) and info['version'] == 9
    topic_md = info['topics_with_message_count'][0]['topic_metadata']
    assert set(topic_md) == {'name', 'type', 'serialization_format', 'offered_qos_profiles',
                             'type_description_hash'}
    assert isinstance(topic_md['offered_qos_profiles'], list)      # v9: a list, not a string
    assert topic_md['type_description_hash'].startswith('RIHS01_')
    assert info['files'][0]['message_count'] == 5 and info['relative_file_paths'] == \
        ['run_0.mcap']
    from rosbags.highlevel import AnyReader               # an independent rosbag2 reader
    with AnyReader([folder]) as reader:
        assert reader.message_count == 5 and reader.duration == 4 * 10**8 + 1
    result = ros2('bag', 'info', str(folder))
    assert result.returncode == 0, result.stderr
    assert 'Files:             run_0.mcap\n' in result.stdout
    assert 'ROS Distro:        jazzy\n' in result.stdout
    assert 'Duration:          0.400000000s\n' in result.stdout
    assert ('Topic information: Topic: /gear/te | Type: std_msgs/msg/Float64 | Count: 5 | '
            'Serialization Format: cdr\n') in result.stdout
    result = ros2('bag', 'info', '-t', str(folder / 'run_0.mcap'))
    assert (result.returncode, result.stdout) == (0, '/gear/te\n')


def test_bag_info_errors(tmp_path):
    result = ros2('bag', 'info', str(tmp_path / 'missing'))
    assert result.returncode == 2
    assert "Bag path '" in result.stderr and 'does not exist!' in result.stderr
    result = ros2('bag', 'info', str(tmp_path))
    assert result.returncode == 1
    assert result.stderr.strip() == (
        f"[ERROR] [ros2bag]: Could not find metadata in bag directory '{tmp_path}'")
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(b'not an mcap')
    result = ros2('bag', 'info', str(bad))
    assert result.returncode == 1 and len(result.stderr.strip().splitlines()) == 1
    assert result.stderr.startswith('[ERROR] [ros2bag]: ')


# --- the command, run like a user runs it -----------------------------------------------------

def _prefix(tmp_path):
    prefix = tmp_path / 'prefix'
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True)
    (index / 'demo_pkg').write_text('')
    lib = prefix / 'lib' / 'demo_pkg'
    lib.mkdir(parents=True)
    exe = lib / 'exit_with'
    exe.write_text(f'#!{sys.executable}\nimport sys\nprint("argv:", sys.argv[1:])\n'
                   'sys.exit(int(sys.argv[1]))\n')
    exe.chmod(0o755)
    (lib / 'not_executable').write_text('')
    return prefix


def test_run_execs_the_executable_with_args_and_exit_code(tmp_path):
    env = ros_env(domain_id=0)
    env['AMENT_PREFIX_PATH'] = str(_prefix(tmp_path))
    result = ros2('run', 'demo_pkg', 'exit_with', '3', '--flag', '-x', env=env)
    assert result.returncode == 3
    assert result.stdout == "argv: ['3', '--flag', '-x']\n"
    result = ros2('run', '--prefix', 'env GEAR_X=1', 'demo_pkg', 'exit_with', '0', env=env)
    assert result.returncode == 0
    result = ros2('pkg', 'executables', 'demo_pkg', env=env)
    assert (result.returncode, result.stdout) == (0, 'demo_pkg exit_with\n')


@pytest.mark.parametrize('argv, code, message', [
    (['run', 'no_such_pkg', 'x'], 1, "Package 'no_such_pkg' not found"),
    (['run', 'gear_ros', 'no_such_exe'], 1, 'No executable found'),
    (['pkg', 'executables', 'no_such_pkg'], 1, "Package 'no_such_pkg' not found"),
    (['topic', 'pub', '/x', 'std_msgs/msg/Float64', '[1'], 1,
     'The passed value is not valid YAML: while parsing a flow sequence'),
    (['topic', 'pub', '/x', 'std_msgs/msg/Float64', '5'], 1,
     'The passed value needs to be a dictionary in YAML format'),
    (['topic', 'pub', '/x', 'std_msgs/msg/Float64', '{dat: 1.0}'], 1,
     "Failed to populate field: 'Float64' object has no attribute 'dat'"),
    (['topic', 'pub', '/x', 'std_msgs/msg/Nope'], 1, 'The passed message type is invalid'),
])
def test_bad_input_is_one_line_with_ros2cli_exit_code(argv, code, message):
    result = ros2(*argv)
    assert result.returncode == code
    assert result.stderr.strip() == message
    assert 'Traceback' not in result.stderr


@pytest.mark.parametrize('argv', [
    ['param', 'get', '/node'],
    ['param', 'set', '/node', 'gain'],
    ['param', 'get', '/node', 'x', '--spin-time', '-1'],
    ['topic', 'hz', '/x', '--window', '0'],
    ['topic', 'pub', '/x', 'std_msgs/msg/Float64', '-1', '-t', '3'],
    ['topic', 'echo', '/x', '--qos-reliability', 'sometimes'],
    ['bag', 'record', '-s', 'sqlite3', '-a'],
    ['no_such_command'],
])
def test_argument_errors_exit_2(argv):
    result = ros2(*argv)
    assert result.returncode == 2
    assert ' error: ' in result.stderr and 'Traceback' not in result.stderr


def test_pkg_executables_lists_the_gear_ros_nodes():
    result = ros2('pkg', 'executables', 'gear_ros')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    for exe in ('plant', 'controller', 'recorder', 'replayer'):
        assert f'gear_ros {exe}' in lines
    assert lines == sorted(lines)
    full = ros2('pkg', 'executables', '--full-path', 'gear_ros').stdout.split()
    assert str(gear_ros_prefix() / 'lib' / 'gear_ros' / 'plant') in full


def test_command_without_verb_prints_help():
    for argv in ([], ['param'], ['topic'], ['bag']):
        result = ros2(*argv)
        assert result.returncode == 0 and result.stdout.startswith('usage: ros2')
