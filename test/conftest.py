"""Shared fixtures: ROS tests get a private rclpy Context on an isolated domain."""
import importlib.util
import os

import pytest

# Every ROS process the tests start keeps discovery on this host.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')
os.environ.setdefault('RERUN_LOG_TIME', '0')
# As the gear-ros command does (gear_ros/cli/__init__.py): the numerics' small dense solves
# run faster on one BLAS thread than on OpenBLAS's spinning pool (6x on this loaded machine).
for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_name, '1')

# Not collected where rclpy is missing (test_core_no_ros.py must be: it matters there most).
ROS_TESTS = ['test_*_node.py', 'test_ros2cli_ros.py', 'test_ros2cli_gear_ros.py',
             'test_*launch*.py']
collect_ignore_glob = [] if importlib.util.find_spec('rclpy') else ROS_TESTS


@pytest.fixture
def domain_id():
    """Return a ROS_DOMAIN_ID held for this test only (domain_coordinator)."""
    import domain_coordinator
    with domain_coordinator.domain_id() as value:
        yield value


@pytest.fixture
def ros_context(domain_id):
    """Return a private rclpy Context on the test's own domain."""
    import rclpy
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    rclpy.try_shutdown(context=context)
