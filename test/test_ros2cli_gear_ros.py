"""
The pip-only ``ros2`` command against gear_ros's own nodes (issue 5), end to end.

Every verb runs as a subprocess (gear_ros's ``ros2``, ``support.OUR_ROS2``) from the repository
root with ``rosenv.ros_env`` (localhost discovery, a private ``ROS_DOMAIN_ID``) and gear_ros's
install prefix first on ``AMENT_PREFIX_PATH`` (the venv, or a sourced colcon install), so
``ros2 run`` takes the installed ``<prefix>/lib/gear_ros/<exe>``.
Two graphs: a controller of scenario ``none`` (``dt = 0.05``) for the parameter verbs, joined
by a lockstep plant for the gain change (deterministic: the loop equals the offline
``sampled`` solution), and a realtime loop of scenario ``baseline`` at 200 steps per second
for the topic, node and bag verbs. docs/ros2_cli.md shows these same command lines.
"""
import collections
import copy
import math
import os
from pathlib import Path
import queue
import re
import signal
import subprocess
import threading
import time

from gear_ros import topics
from gear_ros.core import (ControllerParams, field_info, load_scenario, solve, steady_amplitude,
                           with_updates)
from gear_ros.io import bag_io
from gear_ros.nodes import conversions
from gear_ros.nodes.qos import GEAR_QOS
from gear_ros.rosenv import ros_env
import pytest
from support import ament_prefix_path, gear_ros_prefix, OUR_ROS2
import yaml

pytestmark = pytest.mark.ros
REPO = Path(__file__).resolve().parents[1]
DT = 0.05
RATE_HZ = 200.0
PLAY_DELAY = 3.0         # ros2 bag play --delay: time for the test's subscriber to match
LIST_SPIN = '3'          # list verbs answer after --spin-time; discovery here takes 0-3 s
CONTROLLER = ['run', 'gear_ros', 'controller', '--ros-args', '--params-file',
              'config/none.yaml', '-p', f'dt:={DT}']
LOCKSTEP_PLANT = ['run', 'gear_ros', 'plant', '--ros-args', '--params-file',
                  'config/none.yaml', '-p', 'mode:=lockstep', '-p', f'dt:={DT}']
RT_CONTROLLER = ['run', 'gear_ros', 'controller', '--ros-args', '--params-file',
                 'config/baseline.yaml', '-p', f'dt:={DT}']
RT_PLANT = ['run', 'gear_ros', 'plant', '--ros-args', '--params-file', 'config/baseline.yaml',
            '-p', 'mode:=realtime', '-p', f'rate_hz:={RATE_HZ}', '-p', f'dt:={DT}']


def scenario_values(name):
    """Return the ``ros__parameters`` of ``config/<name>.yaml``."""
    document = yaml.safe_load((REPO / 'config' / f'{name}.yaml').read_text())
    return document['/**']['ros__parameters']


class Graph:
    """The ``ros2`` processes of one private domain; stops every one of them (groups)."""

    def __init__(self, domain_id, log_dir):
        self.env = ros_env(domain_id=domain_id)
        self.env['AMENT_PREFIX_PATH'] = ament_prefix_path()
        self.log_dir = log_dir
        self.started = []

    def ros2(self, *argv, timeout=60):
        return subprocess.run([*OUR_ROS2, *argv], capture_output=True, text=True, env=self.env,
                              cwd=REPO, timeout=timeout, stdin=subprocess.DEVNULL)

    def ros2_until(self, wanted, *argv, tries=5):
        """Re-run a list verb until every line of ``wanted`` is in its output."""
        for _ in range(tries):
            result = self.ros2(*argv)
            if set(wanted) <= set(result.stdout.splitlines()):
                break
        return result

    def start(self, name, *argv, pipe=False):
        """Start ``ros2 argv`` in its own session; output to ``<name>.log`` (or a pipe)."""
        log_path = self.log_dir / f'{name}.log'
        out = subprocess.PIPE if pipe else open(log_path, 'w')
        process = subprocess.Popen([*OUR_ROS2, *argv], stdout=out, stderr=subprocess.STDOUT,
                                   text=True, env=self.env, cwd=REPO, stdin=subprocess.DEVNULL,
                                   start_new_session=True)
        if not pipe:
            out.close()
        process.log_path = log_path
        self.started.append(process)
        return process

    @staticmethod
    def log(process):
        return process.log_path.read_text() if process.log_path.exists() else ''

    @staticmethod
    def stop(process, timeout=20.0):
        """SIGINT the process group, SIGKILL it after ``timeout``; return the exit code."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGKILL, 10.0)):
            if process.poll() is None:
                try:
                    os.killpg(process.pid, sig)
                except ProcessLookupError:
                    pass
                try:
                    process.wait(timeout=wait)
                except subprocess.TimeoutExpired:
                    continue
        return process.returncode

    def stop_all(self):
        for process in reversed(self.started):
            self.stop(process)


class StateListener:
    """
    ``/gear/state`` samples ``(ns, x, v, u)`` collected in this process (own context).

    A lockstep loop publishes thousands of states per second: the subscription is raw and each
    callback drains the queue (as the recorder does); messages are decoded when read.
    """

    def __init__(self, domain_id):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self._rclpy = rclpy
        self._context = rclpy.context.Context()
        rclpy.init(context=self._context, domain_id=domain_id)
        self.node = rclpy.create_node('_issue5_listener', context=self._context)
        deep = copy.copy(GEAR_QOS)
        deep.depth = 100_000
        self._raw = []
        self._samples = []
        self._sub = self.node.create_subscription(conversions.STATE_MSG, topics.STATE,
                                                  self._on_state, deep, raw=True)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def _on_state(self, data):
        self._raw.append(data)
        handle = self._sub.handle
        with handle:
            for _ in range(10_000):
                taken = handle.take_message(conversions.STATE_MSG, True)
                if taken is None:
                    break
                self._raw.append(taken[0])

    def snapshot(self):
        """Return every sample received so far, in arrival order."""
        from rclpy.serialization import deserialize_message
        for data in self._raw[len(self._samples):]:
            self._samples.append(conversions.state_from_msg(
                deserialize_message(data, conversions.STATE_MSG)))
        return list(self._samples)

    def latest_t(self):
        samples = self.snapshot()
        return samples[-1][0] * 1e-9 if samples else -math.inf

    def close(self):
        self._executor.shutdown(timeout_sec=2.0)
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self._context)


def wait_for(predicate, timeout, what, period=0.05):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(period)


def wait_for_param(graph, node, name, expected, process, timeout=60.0):
    """Poll ``ros2 param get`` until it prints ``expected`` (the node is up and discovered)."""
    deadline = time.monotonic() + timeout
    while True:
        result = graph.ros2('param', 'get', node, name)
        if result.stdout == expected or time.monotonic() > deadline or process.poll() is not None:
            break
    assert result.stdout == expected, (result.stdout, result.stderr, Graph.log(process))


def assert_runs_installed_executable(process, exe):
    """``ros2 run`` exec'ed ``<prefix>/lib/gear_ros/<exe>`` in the same PID."""
    assert process.poll() is None, Graph.log(process)
    cmdline = Path(f'/proc/{process.pid}/cmdline').read_bytes().split(b'\0')
    assert str(gear_ros_prefix() / 'lib' / 'gear_ros' / exe).encode() in cmdline, cmdline


# --- parameters: a controller of scenario `none`, then a lockstep plant ------------------------

@pytest.fixture(scope='module')
def ctrl_graph(tmp_path_factory):
    import domain_coordinator
    with domain_coordinator.domain_id() as domain_id:
        graph = Graph(domain_id, tmp_path_factory.mktemp('ctrl_graph'))
        graph.domain_id = domain_id
        try:
            graph.controller = graph.start('controller', *CONTROLLER)
            wait_for_param(graph, '/gear_controller', 'g1', 'Double value is: 0.0\n',
                           graph.controller)
            yield graph
        finally:
            graph.stop_all()


def test_run_starts_the_controller(ctrl_graph):
    assert_runs_installed_executable(ctrl_graph.controller, 'controller')
    result = ctrl_graph.ros2('param', 'get', '/gear_controller', 'enabled')
    assert result.stdout == 'Boolean value is: False\n', result.stderr


def test_param_dump_is_the_scenario_and_load_restores_it(ctrl_graph, tmp_path):
    result = ctrl_graph.ros2('param', 'dump', '/gear_controller')
    assert result.returncode == 0, result.stderr
    dumped = yaml.safe_load(result.stdout)['/gear_controller']['ros__parameters']
    scenario = scenario_values('none')
    for name in [*field_info(ControllerParams), 'd1']:
        assert dumped[name] == scenario[name] and type(dumped[name]) is type(scenario[name]), \
            name
    assert dumped['dt'] == DT                                   # -p dt:=0.05 won
    path = tmp_path / 'gear_controller.yaml'
    path.write_text(result.stdout)

    result = ctrl_graph.ros2('param', 'set', '/gear_controller', 'g1', '0.5')
    assert (result.returncode, result.stdout) == (0, 'Set parameter successful\n'), result.stderr
    assert ctrl_graph.ros2('param', 'get', '/gear_controller', 'g1').stdout == \
        'Double value is: 0.5\n'
    result = ctrl_graph.ros2('param', 'load', '/gear_controller', str(path))
    assert result.returncode == 0, result.stderr
    assert 'Set parameter g1 successful' in result.stdout.splitlines()
    assert ('Set parameter dt failed: Trying to set a read-only parameter: dt.'
            in result.stderr.splitlines())
    assert ctrl_graph.ros2('param', 'get', '/gear_controller', 'g1').stdout == \
        'Double value is: 0.0\n'
    again = ctrl_graph.ros2('param', 'dump', '/gear_controller')
    assert yaml.safe_load(again.stdout)['/gear_controller']['ros__parameters'] == dumped


G1_LO, G1_HI = field_info(ControllerParams)['g1']['bounds']


@pytest.mark.parametrize('name, value, reason', [
    ('g1', '5.0', f'Parameter g1 out of range Min: {G1_LO}, Max: {G1_HI}, value: 5.0'),
    ('g1', '1', "Wrong parameter type, expected 'Type.DOUBLE' got 'Type.INTEGER'"),
    ('dt', '0.02', 'Trying to set a read-only parameter: dt.'),
    ('tau_d_T', '3.0', 'tau_d_T=3 T exceeds the history length max_delay_T=1 T'),
])
def test_rejected_values_print_the_reason_and_change_nothing(ctrl_graph, name, value, reason):
    old = {**scenario_values('none'), 'dt': DT}[name]
    result = ctrl_graph.ros2('param', 'set', '/gear_controller', name, value)
    assert (result.returncode, result.stdout, result.stderr) == (
        0, '', f'Setting parameter failed: {reason}\n')
    result = ctrl_graph.ros2('param', 'get', '/gear_controller', name)
    assert result.stdout == f'Double value is: {old}\n', result.stderr


def offline_steady(plant, ctrl):
    result = solve(plant, ctrl, periods=40, control='sampled')
    return steady_amplitude(result.t, result.x, plant.forcing_period, periods=3)


def gap_free_window(samples, t_from, plant, periods=3):
    """Return the newest ``periods`` forcing periods after ``t_from`` with every step, or None."""
    steps = {round(ns * 1e-9 / plant.dt): x for ns, x, *_ in samples if ns * 1e-9 >= t_from}
    need = int(math.ceil(periods * plant.forcing_period / plant.dt)) + 1
    k, run = None, 0
    for k in sorted(steps, reverse=True):
        run = run + 1 if k + 1 in steps and run else 1
        if run == need:
            break
    if run < need:
        return None
    ks = range(k, k + need)
    return [j * plant.dt for j in ks], [steps[j] for j in ks]


def measured_steady(listener, t_from, plant, timeout=90):
    """Wait for a gap-free window of 3 periods after ``t_from``: its ``(amplitude, mean)``."""
    window = []
    wait_for(lambda: window.append(gap_free_window(listener.snapshot(), t_from, plant))
             or window[-1] is not None, timeout,
             f'3 forcing periods of states without a gap after t = {t_from:.0f}', period=0.2)
    t, x = window[-1]
    return steady_amplitude(t, x, plant.forcing_period, periods=3)


def test_param_set_gain_changes_the_amplitude_as_predicted(ctrl_graph):
    plant, ctrl = load_scenario('none')
    plant = with_updates(plant, dt=DT)
    gained = with_updates(ctrl, g1=0.3, enabled=True)
    open_amp, open_mean = offline_steady(plant, ctrl)
    new_amp, new_mean = offline_steady(plant, gained)
    listener = StateListener(ctrl_graph.domain_id)
    plant_process = ctrl_graph.start('lockstep_plant', *LOCKSTEP_PLANT)
    try:
        amp0, mean0 = measured_steady(listener, 100.0, plant)
        assert_runs_installed_executable(plant_process, 'plant')
        assert all(u == 0.0 for *_, u in listener.snapshot())  # scenario none: open loop

        for name, value in (('g1', '0.3'), ('enabled', 'true')):
            result = ctrl_graph.ros2('param', 'set', '/gear_controller', name, value)
            assert (result.returncode, result.stdout) == (0, 'Set parameter successful\n'), \
                result.stderr
        assert ctrl_graph.ros2('param', 'get', '/gear_controller', 'g1').stdout == \
            'Double value is: 0.3\n'

        def switched_on():
            return next((ns * 1e-9 for ns, *_, u in listener.snapshot() if u != 0.0), None)
        wait_for(lambda: switched_on() is not None, 60, 'the first nonzero feedback force')
        amp1, mean1 = measured_steady(listener, switched_on() + 150.0, plant)
    finally:
        rc = Graph.stop(plant_process)
        listener.close()
    assert rc == 0, Graph.log(plant_process)
    assert amp0 == pytest.approx(open_amp, rel=1e-3)          # lockstep: as offline
    assert mean0 == pytest.approx(open_mean, abs=1e-3)
    assert amp1 == pytest.approx(new_amp, rel=1e-3)
    assert mean1 == pytest.approx(new_mean, abs=1e-3)
    assert amp1 < 0.5 * amp0                                    # the gain visibly acts


# --- topics, nodes and bags: a realtime loop of scenario `baseline` ----------------------------

@pytest.fixture(scope='module')
def rt_graph(tmp_path_factory):
    import domain_coordinator
    with domain_coordinator.domain_id() as domain_id:
        graph = Graph(domain_id, tmp_path_factory.mktemp('rt_graph'))
        try:
            graph.controller = graph.start('controller', *RT_CONTROLLER)
            graph.plant = graph.start('plant', *RT_PLANT)
            wait_for_param(graph, '/gear_plant', 'rate_hz', f'Double value is: {RATE_HZ}\n',
                           graph.plant)
            yield graph
        finally:
            graph.stop_all()


def test_run_starts_plant_and_controller_in_the_graph(rt_graph):
    assert_runs_installed_executable(rt_graph.plant, 'plant')
    assert_runs_installed_executable(rt_graph.controller, 'controller')
    wanted = ['/gear_controller', '/gear_plant']
    result = rt_graph.ros2_until(wanted, 'node', 'list', '--spin-time', LIST_SPIN)
    assert set(wanted) <= set(result.stdout.splitlines()), result.stdout


def test_topic_list_shows_the_loop_topics(rt_graph):
    wanted = [topics.STATE, topics.CLOCK, topics.DIAGNOSTICS, topics.TRANSMISSION_ERROR,
              topics.FEEDBACK_FORCE]
    result = rt_graph.ros2_until(wanted, 'topic', 'list', '--spin-time', LIST_SPIN)
    assert set(wanted) <= set(result.stdout.splitlines()), result.stdout


def test_topic_echo_once_prints_one_message(rt_graph):
    result = rt_graph.ros2('topic', 'echo', '/gear/transmission_error', '--once')
    assert result.returncode == 0, result.stderr
    match = re.fullmatch(r'data: (\S+)\n---\n', result.stdout)
    assert match, result.stdout
    assert math.isfinite(float(match.group(1))) and abs(float(match.group(1))) < 10.0


def test_topic_hz_reports_the_plant_rate(rt_graph):
    process = rt_graph.start('hz', 'topic', 'hz', '/gear/state', pipe=True)
    lines = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in process.stdout],
                              daemon=True)
    reader.start()
    reports = []
    try:
        deadline = time.monotonic() + 40
        while len(reports) < 3 and time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.5)
            except queue.Empty:
                continue
            if line.startswith('average rate: '):
                reports.append(float(line.split(': ')[1]))
    finally:
        rc = Graph.stop(process)
    assert len(reports) == 3, reports
    assert rc == signal.SIGINT                     # ros2cli: Ctrl-C -> KeyboardInterrupt -> 2
    assert 150.0 <= reports[-1] <= 250.0, reports


def bag_counts(text):
    found = re.findall(r'Topic: (\S+) \| Type: (\S+) \| Count: (\d+) \| '
                       r'Serialization Format: cdr', text)
    return {name: (type_name, int(count)) for name, type_name, count in found}


def test_bag_record_info_play(rt_graph, tmp_path):
    out = tmp_path / 'run.mcap'
    recorder = rt_graph.start('record', 'bag', 'record', '-o', str(out), '/gear/state',
                              '/clock')
    try:
        wait_for(lambda: all(f'subscribed to {t} ' in Graph.log(recorder)
                             for t in (topics.STATE, topics.CLOCK)), 40,
                 'the recorder to subscribe', period=0.1)
        time.sleep(3.0)                                      # record about 600 states
    finally:
        rc = Graph.stop(recorder)
    assert rc == 0, Graph.log(recorder)

    result = rt_graph.ros2('bag', 'info', str(out))
    assert result.returncode == 0, result.stderr
    counts = bag_counts(result.stdout)
    in_file = collections.Counter(m.topic for m in bag_io.iter_messages(str(out)))
    assert counts == {topics.STATE: ('sensor_msgs/msg/JointState', in_file[topics.STATE]),
                      topics.CLOCK: ('rosgraph_msgs/msg/Clock', in_file[topics.CLOCK])}
    assert in_file[topics.STATE] >= 100
    assert f'Messages:          {sum(in_file.values())}\n' in result.stdout

    stored = {}
    for m in bag_io.iter_messages(str(out), topics=[topics.STATE]):
        parsed = conversions.state_from_msg(m.message)
        stored[parsed[0]] = parsed[1:]
    import domain_coordinator
    with domain_coordinator.domain_id() as play_domain:     # nothing else publishes there
        player = Graph(play_domain, tmp_path)
        listener = StateListener(play_domain)
        try:
            started = time.monotonic()
            played = player.ros2('bag', 'play', str(out), '--delay', str(PLAY_DELAY), timeout=90)
            took = time.monotonic() - started
        finally:
            listener.close()
    assert played.returncode == 0, played.stderr
    assert took >= PLAY_DELAY + bag_io.describe(str(out)).duration_ns * 1e-9   # paced, delayed
    assert f'{topics.STATE}: {in_file[topics.STATE]}' in played.stdout + played.stderr
    received = listener.snapshot()
    assert received, played.stderr
    for ns, *values in received:
        assert tuple(values) == stored[ns]
