"""
The pip-only ``ros2`` command against a live node on a private domain.

A small node (declared parameters: a double with a FloatingPointRange, a read-only double, a
string checked by a callback, an array, a nested name; a 10 Hz ``sensor_msgs/JointState``
publisher; a ``std_msgs/Float64`` subscriber that stores the last value in ``last_cmd``) is
installed into a temporary ament prefix and started with ``ros2 run``. Every verb runs as a
subprocess with ``rosenv.ros_env`` (localhost discovery, private ``ROS_DOMAIN_ID``).
"""
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import textwrap
import time

from gear_ros.rosenv import ros_env
import pytest
from support import OUR_ROS2
import yaml

pytestmark = pytest.mark.ros
NODE = '/gear_test'
PACKAGE = 'gear_ros_test'
LIST_SPIN = '2'      # list verbs answer after --spin-time; discovery here can take ~3 s

NODE_SCRIPT = textwrap.dedent(f"""\
    #!{sys.executable}
    import sys
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64


    class TestNode(Node):
        def __init__(self):
            super().__init__('gear_test')
            self.declare_parameter('gain', 0.2, ParameterDescriptor(
                description='Feedback gain [-].', floating_point_range=[
                    FloatingPointRange(from_value=0.0, to_value=1.0, step=0.0)]))
            self.declare_parameter('max_delay', 0.05, ParameterDescriptor(read_only=True))
            self.declare_parameter('label', 'gear')
            self.declare_parameter('weights', [0.1, 0.2])
            self.declare_parameter('nested.count', 3)
            self.declare_parameter('last_cmd', 0.0)
            self.add_on_set_parameters_callback(self._check)
            self._pub = self.create_publisher(JointState, 'joint_states', 10)
            self.create_subscription(Float64, 'test_cmd', self._on_cmd, 10)
            self.create_timer(0.1, self._tick)
            self._k = 0

        def _check(self, params):
            bad = [p for p in params if p.name == 'label' and p.value == 'bad']
            return SetParametersResult(successful=not bad,
                                       reason='label must not be bad' if bad else '')

        def _on_cmd(self, msg):
            self.set_parameters([Parameter('last_cmd', value=msg.data)])

        def _tick(self):
            self._k += 1
            msg = JointState(name=['gear_mesh'], position=[0.1 * self._k], velocity=[0.5])
            msg.header.stamp = self.get_clock().now().to_msg()
            self._pub.publish(msg)


    rclpy.init()
    node = TestNode()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    node.destroy_node()
    rclpy.try_shutdown()
    sys.exit(0)
""")


class Graph:
    """The running test node and the environment every ``ros2`` call gets."""

    def __init__(self, env, process, script):
        self.env = env
        self.process = process
        self.script = script
        self.first_get = None

    def ros2(self, *argv, timeout=60):
        return subprocess.run([*OUR_ROS2, *argv], capture_output=True, text=True, env=self.env,
                              timeout=timeout, stdin=subprocess.DEVNULL)

    def ros2_until(self, wanted, *argv, tries=5):
        """Re-run a list verb until ``wanted`` is one of its lines (discovery is slow here)."""
        for _ in range(tries):
            result = self.ros2(*argv)
            if wanted in result.stdout.splitlines():
                break
        return result

    def popen(self, *argv):
        return subprocess.Popen([*OUR_ROS2, *argv], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=self.env,
                                stdin=subprocess.DEVNULL)


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    import domain_coordinator
    prefix = tmp_path_factory.mktemp('prefix')
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True)
    (index / PACKAGE).write_text('')
    script = prefix / 'lib' / PACKAGE / 'param_node'
    script.parent.mkdir(parents=True)
    script.write_text(NODE_SCRIPT)
    script.chmod(0o755)
    with domain_coordinator.domain_id() as domain_id:
        env = ros_env(domain_id=domain_id)
        env['AMENT_PREFIX_PATH'] = str(prefix)
        log = open(prefix / 'node.log', 'w')
        process = subprocess.Popen([*OUR_ROS2, 'run', PACKAGE, 'param_node'], env=env,
                                   stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL)
        g = Graph(env, process, script)
        try:
            deadline = time.monotonic() + 40
            while True:
                result = g.ros2('param', 'get', NODE, 'gain')
                if result.returncode == 0 or time.monotonic() > deadline:
                    break
            assert result.returncode == 0, (result.stderr, (prefix / 'node.log').read_text())
            g.first_get = result.stdout
            yield g
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
            log.close()


def test_run_execs_the_node_in_the_ros2_process(graph):
    assert graph.process.poll() is None
    cmdline = Path(f'/proc/{graph.process.pid}/cmdline').read_bytes().split(b'\0')
    assert str(graph.script).encode() in cmdline     # same PID: ros2 became the node


def test_param_get_and_set(graph):
    assert graph.first_get == 'Double value is: 0.2\n'       # the fixture's first call
    result = graph.ros2('param', 'set', NODE, 'gain', '0.35')
    assert (result.returncode, result.stdout, result.stderr) == \
        (0, 'Set parameter successful\n', '')
    assert graph.ros2('param', 'get', NODE, 'gain', '--hide-type').stdout == '0.35\n'
    assert graph.ros2('param', 'get', NODE, 'label').stdout == 'String value is: gear\n'
    assert graph.ros2('param', 'get', NODE, 'weights').stdout == \
        "Double values are: array('d', [0.1, 0.2])\n"


@pytest.mark.parametrize('name, value, reason', [
    ('gain', '5.0', 'Parameter gain out of range'),
    ('gain', '1', "Wrong parameter type, expected 'Type.DOUBLE' got 'Type.INTEGER'"),
    ('max_delay', '0.1', 'Trying to set a read-only parameter: max_delay.'),
    ('label', 'bad', 'label must not be bad'),
])
def test_rejected_values_print_the_reason(graph, name, value, reason):
    result = graph.ros2('param', 'set', NODE, name, value)
    assert result.returncode == 0 and result.stdout == ''       # ros2cli: rc 0, stderr
    assert result.stderr.startswith('Setting parameter failed: ' + reason), result.stderr


def test_describe_prints_ranges_and_read_only(graph):
    result = graph.ros2('param', 'describe', NODE, 'gain', 'max_delay')
    assert result.returncode == 0, result.stderr
    assert result.stdout == (
        'Parameter name: gain\n  Type: double\n  Description: Feedback gain [-].\n'
        '  Constraints:\n    Min value: 0.0\n    Max value: 1.0\n'
        'Parameter name: max_delay\n  Type: double\n  Constraints:\n    Read only: true\n')


def test_list_names_and_types(graph):
    result = graph.ros2('param', 'list', NODE)
    names = result.stdout.splitlines()
    for name in ('gain', 'label', 'last_cmd', 'max_delay', 'nested.count', 'use_sim_time',
                 'weights'):
        assert f'  {name}' in names
    assert names == sorted(names)
    typed = graph.ros2('param', 'list', NODE, '--param-type', '--filter', '^(gain|weights)$')
    assert typed.stdout == '  gain (type: double)\n  weights (type: double array)\n'


def test_dump_then_load_restores_the_values(graph, tmp_path):
    result = graph.ros2('param', 'dump', NODE)
    assert result.returncode == 0, result.stderr
    dumped = yaml.safe_load(result.stdout)
    params = dumped[NODE]['ros__parameters']
    assert params['nested'] == {'count': 3} and params['max_delay'] == 0.05
    path = tmp_path / 'gear_test.yaml'
    path.write_text(result.stdout)
    assert graph.ros2('param', 'set', NODE, 'gain', '0.9').returncode == 0
    result = graph.ros2('param', 'load', NODE, str(path))
    assert result.returncode == 0
    assert 'Set parameter gain successful' in result.stdout.splitlines()
    assert 'Set parameter nested.count successful' in result.stdout.splitlines()
    assert ('Set parameter max_delay failed: Trying to set a read-only parameter: max_delay.'
            in result.stderr.splitlines())
    again = yaml.safe_load(graph.ros2('param', 'dump', NODE).stdout)
    assert again == dumped


def test_missing_parameter_and_missing_node(graph):
    result = graph.ros2('param', 'get', NODE, 'no_such_param')
    assert (result.returncode, result.stderr) == (1, 'Parameter not set\n')
    result = graph.ros2('param', 'get', '/no_such_node', 'gain', '--timeout', '0')
    assert (result.returncode, result.stderr) == (1, 'Node not found\n')
    result = graph.ros2('node', 'info', '/no_such_node', '--timeout', '0')
    assert (result.returncode, result.stderr) == (1, "Unable to find node '/no_such_node'\n")


def test_topic_list_and_info(graph):
    result = graph.ros2_until('/joint_states [sensor_msgs/msg/JointState]',
                              'topic', 'list', '-t', '--spin-time', LIST_SPIN)
    assert '/joint_states [sensor_msgs/msg/JointState]' in result.stdout.splitlines()
    assert '/test_cmd [std_msgs/msg/Float64]' in result.stdout.splitlines()
    result = graph.ros2('topic', 'info', '/joint_states')
    assert result.stdout == ('Type: sensor_msgs/msg/JointState\nPublisher count: 1\n'
                             'Subscription count: 0\n'), result.stderr
    # Endpoints can be discovered before their node's name (``_NODE_NAME_UNKNOWN_``): retry.
    verbose = graph.ros2_until('Node name: gear_test', 'topic', 'info', '-v',
                               '/joint_states').stdout
    assert verbose.startswith('Type: sensor_msgs/msg/JointState\n\nPublisher count: 1\n\n'
                              'Node name: gear_test\nNode namespace: /\n')
    assert 'Endpoint type: PUBLISHER\n' in verbose and '  Reliability: RELIABLE\n' in verbose
    result = graph.ros2('topic', 'info', '/no_such_topic', '--timeout', '0')
    assert (result.returncode, result.stderr) == (1, "Unknown topic '/no_such_topic'\n")


@pytest.mark.parametrize('extra', [[], ['sensor_msgs/msg/JointState', '--qos-reliability',
                                        'best_effort']])
def test_topic_echo_once(graph, extra):
    result = graph.ros2('topic', 'echo', '/joint_states', *extra, '--once')
    assert result.returncode == 0, result.stderr
    assert result.stdout.endswith('---\n')
    assert result.stdout.startswith('header:\n  stamp:\n    sec: ')
    msg = yaml.safe_load(result.stdout[:-len('---\n')])
    assert msg['name'] == ['gear_mesh'] and msg['velocity'] == [0.5]
    assert msg['effort'] == [] and msg['position'][0] > 0.0
    assert '\nvelocity:\n- 0.5\n' in result.stdout


def test_topic_hz(graph):
    process = graph.popen('topic', 'hz', '/joint_states', '--window', '20')
    reports = []
    try:
        deadline = time.monotonic() + 30
        while len(reports) < 2 and time.monotonic() < deadline:
            line = process.stdout.readline()
            if line.startswith('average rate: '):
                reports.append((line, process.stdout.readline()))
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=15)
    assert len(reports) == 2
    # The rate is the window's mean interval inverted: between its min and max interval
    # (how close to the publisher's 10 Hz it is depends on the machine's load, not on hz).
    rate = float(reports[-1][0].split(': ')[1])
    low, high = (float(t) for t in re.findall(r'(?:min|max): (\d+\.\d+)s', reports[-1][1]))
    assert low - 5e-4 <= 1.0 / rate <= high + 5e-4
    assert re.fullmatch(r'\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s window: '
                        r'(1\d|20)\n', reports[-1][1]), reports[-1][1]


def test_topic_pub_reaches_the_node(graph):
    # --keep-alive: the writer stays until the reliable protocol delivered the one sample (a
    # subscriber that matches the writer after it is gone gets nothing, as with ros2cli's).
    result = graph.ros2('topic', 'pub', '--once', '--keep-alive', '5', '/test_cmd',
                        'std_msgs/msg/Float64', '{data: 2.5}')
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-2:] == [
        'publishing #1: std_msgs.msg.Float64(data=2.5)', '']
    deadline = time.monotonic() + 10
    while True:
        got = graph.ros2('param', 'get', NODE, 'last_cmd').stdout
        if got == 'Double value is: 2.5\n' or time.monotonic() > deadline:
            break
    assert got == 'Double value is: 2.5\n'


def test_node_list_and_info(graph):
    result = graph.ros2_until(NODE, 'node', 'list', '--spin-time', LIST_SPIN)
    assert NODE in result.stdout.splitlines()
    result = graph.ros2('node', 'info', NODE)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == NODE
    sections = ['  Subscribers:', '  Publishers:', '  Service Servers:', '  Service Clients:',
                '  Action Servers:', '  Action Clients:']
    positions = [lines.index(s) for s in sections]
    assert positions == sorted(positions)
    subscribers = lines[positions[0]:positions[1]]
    publishers = lines[positions[1]:positions[2]]
    servers = lines[positions[2]:positions[3]]
    assert '    /test_cmd: std_msgs/msg/Float64' in subscribers
    assert '    /joint_states: sensor_msgs/msg/JointState' in publishers
    assert f'    {NODE}/set_parameters: rcl_interfaces/srv/SetParameters' in servers


def test_bag_record_folder_and_info(graph, tmp_path):
    pytest.importorskip('gear_ros.nodes.recorder')
    out = tmp_path / 'run'
    process = graph.popen('bag', 'record', '/joint_states', '-o', str(out))
    try:
        deadline = time.monotonic() + 30       # until the recorder has subscribed
        while time.monotonic() < deadline and process.poll() is None:
            info = graph.ros2('topic', 'info', '/joint_states', '--spin-time', '0.2')
            if 'Subscription count: 1' in info.stdout:
                break
        time.sleep(1.5)                        # let ~15 messages arrive at 10 Hz
    finally:
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=30)
    assert process.returncode == 0, stderr
    assert sorted(os.listdir(out)) == ['metadata.yaml', 'run_0.mcap']
    result = graph.ros2('bag', 'info', str(out))
    assert result.returncode == 0, result.stderr
    count = int(re.search(r'Topic: /joint_states \| Type: sensor_msgs/msg/JointState \| '
                          r'Count: (\d+) \| Serialization Format: cdr', result.stdout).group(1))
    assert count >= 5
    assert f'Messages:          {count}\n' in result.stdout
    played = graph.ros2('bag', 'play', str(out), '-r', '4')       # folder -> run_0.mcap
    assert played.returncode == 0, played.stderr
    assert f'/joint_states: {count}' in played.stderr, played.stderr


def test_sigint_reaches_the_node_started_by_run(graph):
    graph.process.send_signal(signal.SIGINT)
    assert graph.process.wait(timeout=20) == 0
