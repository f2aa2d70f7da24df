"""
Launch the gear plant and controller (``ros2 launch gear_ros gear_sim_launch.py``).

Arguments (``ros2 launch gear_ros gear_sim_launch.py --show-args`` lists them):
``scenario`` (one of the package's ``config/<scenario>.yaml``, default baseline), ``mode``
(realtime | lockstep | fast), ``rate_hz`` (a number, ``500`` or ``500.0``); ``record:=true``
adds the MCAP recorder (``record_file``), ``rerun:=true`` the Rerun bridge (``rerun_file``);
``loop_cpus`` pins plant and controller (``GEAR_ROS_CPUS``; default: one CPU, the last, as
``gear-ros bringup`` does in realtime mode; ``''`` leaves them free). A value outside the
choices, or a ``rate_hz`` that is no number, stops the launch before anything starts; a value
a node rejects (``rate_hz:=0``) ends that node. Any node that exits ends the whole launch
(the others get SIGINT), and ``ros2 launch`` then exits with 1 if that node failed (exit code
other than 0).

DDS discovery stays on this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the
environment already says otherwise. Needs a full ROS 2 install (launch and launch_ros are not
on PyPI); without one use ``gear-ros bringup``, which starts the same processes.

Written for every Jazzy release of launch: one substitution per ``PathJoinSubstitution`` item
(nested lists there are newer than launch 3.4.3).
"""
import os

from ament_index_python.packages import get_package_share_directory
from gear_ros.core.params import PLANT_MODES
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable,
                            Shutdown)
from launch.conditions import IfCondition
from launch.substitutions import (EnvironmentVariable, LaunchConfiguration,
                                  PathJoinSubstitution, PythonExpression)
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'gear_ros'
BOOL_CHOICES = ['true', 'false']


def scenarios():
    """Return the scenario names: the ``config/*.yaml`` files installed with the package."""
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    return sorted(name[:-len('.yaml')] for name in os.listdir(config) if name.endswith('.yaml'))


def check_numbers(context):
    """
    Refuse a ``rate_hz`` that is no number before any node starts.

    Its conversion for the plant happens only when the plant starts, after the controller:
    launch then stops with the controller's process still being spawned, and it is left
    running on its own.
    """
    value = LaunchConfiguration('rate_hz').perform(context)
    try:
        float(value)
    except ValueError:
        raise RuntimeError(f'rate_hz:={value}: expected a number, e.g. 500 or 500.0') from None
    return []


def generate_launch_description():
    """Return plant + controller, with the recorder and the Rerun bridge behind arguments."""
    scenario = LaunchConfiguration('scenario')
    # A flat list of substitutions is their concatenation: <share>/config/<scenario>.yaml.
    params_file = [PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', scenario]),
                   '.yaml']
    record = LaunchConfiguration('record')
    rerun = LaunchConfiguration('rerun')
    # The plant waits for the controller plus whichever of recorder and bridge are started.
    subscribers = ['1 + ("', record, '" == "true") + ("', rerun, '" == "true")']
    cpus = sorted(os.sched_getaffinity(0))
    loop_env = {'GEAR_ROS_CPUS': LaunchConfiguration('loop_cpus')}

    def stop_launch(node):
        """Return the on_exit of ``node``: end the launch; a failed node makes it exit 1."""
        def on_exit(event, context):
            if event.returncode != 0:
                raise RuntimeError(f'{node} exited with code {event.returncode}')
            return [Shutdown(reason=f'{node} exited')]
        return on_exit

    return LaunchDescription([
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', EnvironmentVariable(
            'ROS_AUTOMATIC_DISCOVERY_RANGE', default_value='LOCALHOST')),
        DeclareLaunchArgument('scenario', default_value='baseline', choices=scenarios(),
                              description='scenario preset: config/<scenario>.yaml'),
        DeclareLaunchArgument('mode', default_value='realtime',
                              choices=list(PLANT_MODES),
                              description='plant pacing'),
        DeclareLaunchArgument('rate_hz', default_value='1000.0',
                              description='realtime steps per wall second (500 or 500.0)'),
        DeclareLaunchArgument('record', default_value='false', choices=BOOL_CHOICES,
                              description='also record to MCAP'),
        DeclareLaunchArgument('record_file', default_value='gear_run.mcap',
                              description='MCAP output file (must not exist)'),
        DeclareLaunchArgument('rerun', default_value='false', choices=BOOL_CHOICES,
                              description='also save a Rerun recording'),
        DeclareLaunchArgument('rerun_file', default_value='gear_run.rrd',
                              description='Rerun output file'),
        DeclareLaunchArgument('loop_cpus', default_value=str(cpus[-1]) if len(cpus) > 1 else '',
                              description='CPUs for plant and controller (e.g. 1 or 0,1; '
                                          'empty: not pinned)'),
        OpaqueFunction(function=check_numbers),
        Node(package=PACKAGE, executable='recorder', name='gear_recorder', output='screen',
             arguments=['-o', LaunchConfiguration('record_file')],
             condition=IfCondition(record), on_exit=stop_launch('recorder')),
        Node(package=PACKAGE, executable='rerun_bridge', output='screen',
             arguments=['--save', LaunchConfiguration('rerun_file'), '--scenario', params_file],
             condition=IfCondition(rerun), on_exit=stop_launch('rerun_bridge')),
        Node(package=PACKAGE, executable='controller', name='gear_controller',
             output='screen', parameters=[params_file], additional_env=loop_env,
             on_exit=stop_launch('controller')),
        Node(package=PACKAGE, executable='plant', name='gear_plant', output='screen',
             additional_env=loop_env, on_exit=stop_launch('plant'), parameters=[params_file, {
                 'mode': LaunchConfiguration('mode'),
                 'rate_hz': ParameterValue(LaunchConfiguration('rate_hz'), value_type=float),
                 'wait_for_subscribers': ParameterValue(PythonExpression(subscribers),
                                                        value_type=int)}]),
    ])
