"""
Network-safe environment for every ROS process gear_ros starts (no rclpy import here).

DDS must never multicast on an external interface: discovery is kept on this host
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the user set it, and each launcher that
has no ``ROS_DOMAIN_ID`` gets one of its own from ``domain_coordinator`` (held for its life).

``GEAR_ROS_CPUS`` (a list such as ``1`` or ``0,2``) pins a gear_ros node process, all its threads,
to those CPUs: bring-up pins the realtime plant and controller to one CPU together (see
:func:`loop_cpus`).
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


CPUS_VAR = 'GEAR_ROS_CPUS'


def apply_defaults():
    """Set the discovery default in this process (call before ``rclpy.init``)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', LOCALHOST)


def apply_cpu_pinning():
    """Pin this process to ``GEAR_ROS_CPUS`` if set: its threads now, and (inherited) later."""
    cpus = os.environ.get(CPUS_VAR)
    if cpus:
        try:
            allowed = parse_cpus(cpus)
            for tid in os.listdir('/proc/self/task'):     # e.g. numpy's BLAS workers
                with contextlib.suppress(ProcessLookupError):
                    os.sched_setaffinity(int(tid), allowed)
        except (ValueError, OSError) as exc:
            raise ValueError(f'{CPUS_VAR}={cpus}: {exc}') from None


def parse_cpus(text):
    """Return the set of CPU numbers in ``'1'`` or ``'0,2'``; ValueError names the problem."""
    try:
        cpus = {int(part) for part in text.split(',')}
    except ValueError:
        raise ValueError('expected CPU numbers separated by commas, e.g. 1 or 0,2') from None
    allowed = os.sched_getaffinity(0)
    if not cpus <= allowed:
        raise ValueError(f'CPU {min(cpus - allowed)} is not available to this process '
                         f'(available: {",".join(map(str, sorted(allowed)))})')
    return cpus


def loop_cpus():
    """
    Return the CPU for the realtime loop's two processes (None on a single CPU).

    Both on one CPU: a stall of that CPU (the VM or host preempting it for tens of ms) stops
    plant and controller alike, so the plant's schedule restart covers it; on different CPUs
    the controller could stall alone longer than its lookahead and its commands come late.
    The last CPU available, away from CPU 0 (interrupts, most other processes).
    """
    allowed = sorted(os.sched_getaffinity(0))
    return str(allowed[-1]) if len(allowed) > 1 else None


@contextlib.contextmanager
def private_domain():
    """Yield a ``ROS_DOMAIN_ID``: the user's if set, else a free one held until exit."""
    if os.environ.get('ROS_DOMAIN_ID'):
        yield int(os.environ['ROS_DOMAIN_ID'])
        return
    import domain_coordinator
    with domain_coordinator.domain_id() as domain_id:
        yield domain_id
