"""
Launch the gear plant and controller (``ros2 launch gear_ros gear_sim_launch.py``).

Arguments: ``scenario`` (a ``config/<scenario>.yaml`` of the package, default baseline),
``mode`` (realtime | lockstep | fast), ``rate_hz``; ``record:=true`` adds the MCAP recorder
(``record_file``), ``rerun:=true`` the Rerun bridge (``rerun_file``); ``loop_cpus`` pins plant
and controller (``GEAR_ROS_CPUS``; default: one CPU, the last, as ``gear-ros bringup`` does in
realtime mode; ``''`` leaves them free). DDS discovery stays on
this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the environment already says
otherwise. Needs a full ROS 2 install (launch and launch_ros are not on PyPI); without one use
``gear-ros bringup``, which starts the same processes.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import (EnvironmentVariable, LaunchConfiguration,
                                  PathJoinSubstitution, PythonExpression)
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    """Return plant + controller, with the recorder and the Rerun bridge behind arguments."""
    scenario = LaunchConfiguration('scenario')
    params_file = PathJoinSubstitution(
        [FindPackageShare('gear_ros'), 'config', [scenario, '.yaml']])
    record = LaunchConfiguration('record')
    rerun = LaunchConfiguration('rerun')
    # The plant waits for the controller plus whichever of recorder and bridge are started.
    subscribers = ['1', ' + (1 if "', record, '".lower() == "true" else 0)',
                   ' + (1 if "', rerun, '".lower() == "true" else 0)']
    cpus = sorted(os.sched_getaffinity(0))
    loop_env = {'GEAR_ROS_CPUS': LaunchConfiguration('loop_cpus')}
    return LaunchDescription([
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', EnvironmentVariable(
            'ROS_AUTOMATIC_DISCOVERY_RANGE', default_value='LOCALHOST')),
        DeclareLaunchArgument('scenario', default_value='baseline',
                              description='scenario preset: config/<scenario>.yaml'),
        DeclareLaunchArgument('mode', default_value='realtime',
                              choices=['realtime', 'lockstep', 'fast'],
                              description='plant pacing'),
        DeclareLaunchArgument('rate_hz', default_value='1000.0',
                              description='realtime steps per wall second'),
        DeclareLaunchArgument('record', default_value='false', choices=['true', 'false'],
                              description='also record to MCAP'),
        DeclareLaunchArgument('record_file', default_value='gear_run.mcap',
                              description='MCAP output file (must not exist)'),
        DeclareLaunchArgument('rerun', default_value='false', choices=['true', 'false'],
                              description='also save a Rerun recording'),
        DeclareLaunchArgument('rerun_file', default_value='gear_run.rrd',
                              description='Rerun output file'),
        DeclareLaunchArgument('loop_cpus', default_value=str(cpus[-1]) if len(cpus) > 1 else '',
                              description='CPUs for plant and controller (e.g. 1 or 0,1; '
                                          'empty: not pinned)'),
        Node(package='gear_ros', executable='recorder', name='gear_recorder', output='screen',
             arguments=['-o', LaunchConfiguration('record_file')],
             condition=IfCondition(record)),
        Node(package='gear_ros', executable='rerun_bridge', output='screen',
             arguments=['--save', LaunchConfiguration('rerun_file'), '--scenario', params_file],
             condition=IfCondition(rerun)),
        Node(package='gear_ros', executable='controller', name='gear_controller',
             output='screen', parameters=[params_file], additional_env=loop_env),
        Node(package='gear_ros', executable='plant', name='gear_plant', output='screen',
             additional_env=loop_env, parameters=[params_file, {
                 'mode': LaunchConfiguration('mode'),
                 'rate_hz': LaunchConfiguration('rate_hz'),
                 'wait_for_subscribers': PythonExpression(subscribers)}]),
    ])
