"""ament_python build for gear_ros (colcon) and plain pip installs."""
import glob
import os

from setuptools import find_packages, setup

package_name = 'gear_ros'

# Executables for `ros2 run gear_ros <exe>`; gear_ros.ament_layout mirrors them for pip installs.
# Each enters through gear_ros.nodes.runtime.entry_point: stop signals are held from the
# process's first line to its end (clean exit code 0 for a Ctrl-C at any time).
NODE_EXECUTABLES = {exe: f'gear_ros.nodes.runtime:{exe}'
                    for exe in ('plant', 'controller', 'recorder', 'replayer', 'rerun_bridge',
                                'tuner')}

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # colcon: <prefix>/bin is on PATH after sourcing, lib/gear_ros is not (scripts/gear-ros).
        ('bin', ['scripts/gear-ros']),
        (os.path.join('share', package_name, 'launch'), glob.glob('launch/*_launch.py')),
        (os.path.join('share', package_name, 'config'),
         glob.glob('config/*.yaml') + glob.glob('config/*.xml')),
        (os.path.join('share', package_name, 'config', 'profiles'),
         glob.glob('config/profiles/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='gear_ros developers',
    maintainer_email='dev@gear-ros.invalid',
    description='Time-delay feedback vibration control of a spur gear pair, emulated in ROS 2.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [f'{exe} = {target}' for exe, target in NODE_EXECUTABLES.items()]
        + ['gear-ros = gear_ros.cli:main'],
    },
)
