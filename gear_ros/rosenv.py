"""
Network-safe environment for every ROS process gear_ros starts (no rclpy import here).

DDS must never multicast on an external interface: discovery is kept on this host
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the user set it, and each launcher that
has no ``ROS_DOMAIN_ID`` gets one of its own from ``domain_coordinator`` (held for its life).
"""
import contextlib
import os

LOCALHOST = 'LOCALHOST'


def ros_env(base=None, domain_id=None):
    """Return a copy of ``base`` (default ``os.environ``) with the network defaults applied."""
    env = dict(os.environ if base is None else base)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', LOCALHOST)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


def apply_defaults():
    """Set the discovery default in this process (call before ``rclpy.init``)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', LOCALHOST)


@contextlib.contextmanager
def private_domain():
    """Yield a ``ROS_DOMAIN_ID``: the user's if set, else a free one held until exit."""
    if os.environ.get('ROS_DOMAIN_ID'):
        yield int(os.environ['ROS_DOMAIN_ID'])
        return
    import domain_coordinator
    with domain_coordinator.domain_id() as domain_id:
        yield domain_id
