"""
``launch/gear_sim_launch.py``, loaded and run by launch itself (skipped where it is missing).

launch and launch_ros have no PyPI wheels, so on a pip-only install (this project's CI) the
module is skipped with that reason; on a full ROS 2 install, in a colcon workspace, or with
the upstream tools built beside the wheels, it runs. Two kinds of check:

* loaded through launch's own loader (``get_launch_description_from_python_launch_file``)
  and visited as ``LaunchService`` visits it, up to the point of starting processes: every
  argument declared, choices enforced, each node's command line and parameters as the node
  would get them (``rate_hz:=500`` arrives as the double 500.0);
* run for real in a ``LaunchService`` (what ``ros2 launch`` runs) in its own session: a
  process-group SIGINT, which a terminal's Ctrl-C sends and launch forwards a second time,
  ends every node with exit code 0; a node that fails (a refused ``rate_hz``) ends the launch,
  which exits with 1.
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
from support import ament_prefix_path, gear_ros_prefix
import yaml

REASON = ('launch and launch_ros are not installable from PyPI: needs a full ROS 2 install '
          '(or shared/tools/build-real-ros2.sh)')
launch = pytest.importorskip('launch', reason=REASON)
sources = pytest.importorskip('launch.launch_description_sources', reason=REASON)
utilities = pytest.importorskip('launch.utilities', reason=REASON)
ros_actions = pytest.importorskip('launch_ros.actions', reason=REASON)

REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILE = REPO / 'launch' / 'gear_sim_launch.py'
ARGUMENTS = ['scenario', 'mode', 'rate_hz', 'record', 'record_file', 'rerun', 'rerun_file',
             'loop_cpus']
# What `ros2 launch` does (ros2launch.api.launch_a_launch_file), with launch alone.
RUN_LAUNCH = textwrap.dedent("""\
    import sys
    from launch import LaunchDescription, LaunchService
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import AnyLaunchDescriptionSource
    args = [tuple(a.split(':=', 1)) for a in sys.argv[2:]]
    service = LaunchService(argv=sys.argv[2:])
    service.include_launch_description(LaunchDescription([IncludeLaunchDescription(
        AnyLaunchDescriptionSource(sys.argv[1]), launch_arguments=args)]))
    sys.exit(service.run())
""")


@pytest.fixture(autouse=True)
def gear_ros_indexed(monkeypatch):
    """Let FindPackageShare and ExecutableInPackage find this gear_ros install."""
    monkeypatch.setenv('AMENT_PREFIX_PATH', ament_prefix_path())


def resolve(*argv):
    """
    Visit the launch description with ``argv`` (``name:=value``) as LaunchService would.

    Actions run; nodes are not started but expanded: return ``{executable: (cmd, params)}``
    with ``params`` the merge of every ``--params-file`` the node would get.
    """
    description = sources.get_launch_description_from_python_launch_file(str(LAUNCH_FILE))
    context = launch.LaunchContext(argv=list(argv))
    context.launch_configurations.update(a.split(':=', 1) for a in argv)
    nodes, pending = {}, list(description.entities)
    while pending:
        entity = pending.pop(0)
        if not isinstance(entity, ros_actions.Node):
            pending[0:0] = entity.visit(context) or []
            continue
        if entity.condition is not None and not entity.condition.evaluate(context):
            continue
        entity._perform_substitutions(context)     # what Node.execute does before starting
        context.extend_locals({'ros_specific_arguments': {
            'name': '__node:=' + (entity.node_name or ''), 'ns': '__ns:=/'}})
        cmd = [utilities.perform_substitutions(context, part) for part in entity.cmd]
        params = {}
        for i, word in enumerate(cmd[:-1]):
            if word == '--params-file':
                document = yaml.safe_load(Path(cmd[i + 1]).read_text())
                for section in document.values():
                    params.update(section['ros__parameters'])
        nodes[Path(cmd[0]).name] = (cmd, params)
    return nodes


def test_every_argument_is_declared_with_choices():
    description = sources.get_launch_description_from_python_launch_file(str(LAUNCH_FILE))
    declared = {a.name: a for a in description.get_launch_arguments()}
    assert list(declared) == ARGUMENTS
    scenarios = sorted(p.stem for p in (REPO / 'config').glob('*.yaml'))
    assert declared['scenario'].choices == scenarios and 'baseline' in scenarios
    assert declared['mode'].choices == ['realtime', 'lockstep', 'fast']
    assert declared['record'].choices == declared['rerun'].choices == ['true', 'false']


def test_defaults_start_plant_and_controller_of_the_baseline_scenario():
    nodes = resolve()
    assert set(nodes) == {'plant', 'controller'}
    prefix = gear_ros_prefix()
    baseline = yaml.safe_load((REPO / 'config' / 'baseline.yaml').read_text())
    for exe, (cmd, params) in nodes.items():
        assert Path(cmd[0]).resolve() == (prefix / 'lib' / 'gear_ros' / exe).resolve()
        for name, value in baseline['/**']['ros__parameters'].items():
            if name not in ('mode', 'rate_hz'):
                assert params[name] == value, (exe, name)
    plant = nodes['plant'][1]
    assert (plant['mode'], plant['rate_hz'], plant['wait_for_subscribers']) == \
        ('realtime', 1000.0, 1)
    assert isinstance(plant['rate_hz'], float) and isinstance(plant['wait_for_subscribers'], int)


@pytest.mark.parametrize('typed', ['500', '500.0', '5e2'])
def test_rate_is_a_double_however_it_is_typed(typed):
    rate = resolve('mode:=lockstep', f'rate_hz:={typed}')['plant'][1]['rate_hz']
    assert rate == 500.0 and isinstance(rate, float)


def test_record_and_rerun_add_their_nodes_and_the_plant_waits_for_them(tmp_path):
    nodes = resolve('scenario:=optimal', 'record:=true', f'record_file:={tmp_path}/r.mcap',
                    'rerun:=true', f'rerun_file:={tmp_path}/r.rrd')
    assert set(nodes) == {'plant', 'controller', 'recorder', 'rerun_bridge'}
    assert nodes['plant'][1]['wait_for_subscribers'] == 3
    assert nodes['recorder'][0][1:3] == ['-o', f'{tmp_path}/r.mcap']
    bridge = nodes['rerun_bridge'][0]
    scenario = Path(bridge[bridge.index('--scenario') + 1])
    assert scenario.name == 'optimal.yaml' and scenario.is_file()
    assert bridge[bridge.index('--save') + 1] == f'{tmp_path}/r.rrd'
    assert nodes['controller'][1]['g1'] == yaml.safe_load(
        (REPO / 'config' / 'optimal.yaml').read_text())['/**']['ros__parameters']['g1']


@pytest.mark.parametrize('argument', ['scenario:=baseline.yaml', 'mode:=slow', 'record:=yes',
                                      'rate_hz:=fast'])
def test_a_value_outside_the_choices_stops_the_launch_before_any_node(argument):
    with pytest.raises(RuntimeError, match=argument.split(':=')[0]):
        resolve(argument)


# --- real runs ---------------------------------------------------------------------------------

def start_launch(domain_id, log_path, *argv):
    env = ros_env(domain_id=domain_id)
    env['AMENT_PREFIX_PATH'] = ament_prefix_path()
    env['PYTHONUNBUFFERED'] = '1'
    out = open(log_path, 'w')
    try:
        return subprocess.Popen([sys.executable, '-c', RUN_LAUNCH, str(LAUNCH_FILE), *argv],
                                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=env, cwd=log_path.parent, start_new_session=True)
    finally:
        out.close()


def wait_for_text(process, log_path, texts, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        log = log_path.read_text()
        if all(t in log for t in texts):
            return log
        time.sleep(0.2)
    return log_path.read_text()


def stop_group(process, sig=signal.SIGINT, timeout=40.0):
    """Send ``sig`` to the launch's process group, as a terminal's Ctrl-C does; SIGKILL late."""
    try:
        os.killpg(process.pid, sig)
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        return None
    except ProcessLookupError:
        return process.wait()


def test_ctrl_c_ends_every_node_with_exit_code_0(domain_id, tmp_path):
    log_path = tmp_path / 'launch.log'
    process = start_launch(domain_id, log_path, 'mode:=realtime', 'rate_hz:=500',
                           'record:=true', f'record_file:={tmp_path}/run.mcap')
    try:
        log = wait_for_text(process, log_path, ['[gear_plant]: mode realtime',
                                                '[gear_controller]: g1 =',
                                                '[gear_recorder]: recording'], timeout=240)
        assert process.poll() is None, log
        time.sleep(1.0)
    finally:
        code = stop_group(process)
    log = log_path.read_text()
    assert code == 0, log
    for name in ('plant', 'controller', 'recorder'):
        assert f'[INFO] [{name}-' in log and 'process has finished cleanly' in log, log
    assert log.count('process has finished cleanly') == 3, log
    for bad in ('Traceback', 'KeyboardInterrupt', 'process has died'):
        assert bad not in log, log
    assert (tmp_path / 'run.mcap').stat().st_size > 0


@pytest.mark.parametrize('node, argv', [
    ('plant', ['rate_hz:=0.5']),                                   # below the plant's range
    ('recorder', ['record:=true', 'record_file:=exists.mcap']),    # refuses to overwrite
])
def test_a_node_that_fails_ends_the_launch_with_exit_code_1(domain_id, tmp_path, node, argv):
    (tmp_path / 'exists.mcap').write_bytes(b'')
    log_path = tmp_path / 'launch.log'
    process = start_launch(domain_id, log_path, *argv)
    try:
        ended = process.wait(timeout=240)
    except subprocess.TimeoutExpired:
        ended = None
    finally:
        if process.poll() is None:
            stop_group(process)
    log = log_path.read_text()
    assert ended == 1, log                        # ended by itself, no signal sent
    assert f'{node} exited with code 2' in log, log
    assert re.search(r'\[controller-\d\]: process has finished cleanly', log), log
    assert 'Traceback' not in log, log
