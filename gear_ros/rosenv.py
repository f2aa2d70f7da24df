"""
Network-safe environment for every ROS process gear_ros starts (no rclpy import here).

Local only by default: DDS talks over loopback and shared memory, and nothing else answers.
Two settings, applied by :func:`ros_env` (child processes) and :func:`apply_defaults` (this
process, before ``rclpy.init``):

* discovery kept on this host, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, unless the user set
  a range (an empty value counts as unset: ROS would read it as the default, multicast on every
  interface);
* the transports themselves: the Fast DDS profile ``config/fastdds_localhost.xml``
  (``share/gear_ros/config`` when installed; :func:`profile_path`) as
  ``FASTDDS_DEFAULT_PROFILES_FILE``/``FASTRTPS_DEFAULT_PROFILES_FILE``: UDPv4 on 127.0.0.1 only,
  plus SHM, no built-in transports. Discovery alone is not enough: the unicast sockets would
  still be bound to every interface, and a peer on another host naming this one in its
  ``ROS_STATIC_PEERS`` would be answered (``ros2 param set`` from there worked). Not applied
  when the user set either variable (their profile wins).

Talking to other hosts is an explicit choice: ``GEAR_ROS_NETWORK=hosts`` applies neither (an
unset or empty range then becomes ``SUBNET``, the ROS default; set ``ROS_STATIC_PEERS`` or a
range of your own as the network needs). ``GEAR_ROS_NETWORK=local`` (or unset) is the default.
The profile is Fast DDS's (``rmw_fastrtps_cpp``, the RMW gear_ros installs); another RMW gets
the discovery range only.

Each launcher that has no ``ROS_DOMAIN_ID`` gets one of its own from ``domain_coordinator``
(held for its life).

``GEAR_ROS_CPUS`` (a list such as ``1`` or ``0,2``) pins a gear_ros node process, all its threads,
to those CPUs: bring-up pins the realtime plant and controller to one CPU together (see
:func:`loop_cpus`).
"""
import contextlib
import os
from pathlib import Path
import sys

LOCALHOST = 'LOCALHOST'
RANGE_VAR = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
NETWORK_VAR = 'GEAR_ROS_NETWORK'
NETWORKS = ('local', 'hosts')
PROFILE_VARS = ('FASTDDS_DEFAULT_PROFILES_FILE', 'FASTRTPS_DEFAULT_PROFILES_FILE')
PROFILE_NAME = 'fastdds_localhost.xml'
CPUS_VAR = 'GEAR_ROS_CPUS'


def profile_path():
    """Return the loopback-only Fast DDS profile: the source tree's or an install's share."""
    candidates = [Path(__file__).resolve().parents[1] / 'config']
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]
    candidates += [Path(p) / 'share' / 'gear_ros' / 'config' for p in prefixes if p]
    for directory in candidates:
        if (directory / PROFILE_NAME).is_file():
            return directory / PROFILE_NAME
    raise FileNotFoundError(
        f'{PROFILE_NAME} not found (looked in {", ".join(map(str, candidates))}); '
        f'without it DDS would listen on every interface: reinstall gear_ros, or set '
        f'{NETWORK_VAR}=hosts to allow other hosts')


def network_settings(env):
    """
    Return the variables to add to ``env`` (a mapping) for the network policy it asks for.

    Raises ``ValueError`` for an unknown ``GEAR_ROS_NETWORK`` and ``FileNotFoundError`` when the
    profile is missing (local only cannot be kept without it).
    """
    network = (env.get(NETWORK_VAR) or 'local').strip().lower()
    if network not in NETWORKS:
        raise ValueError(f'{NETWORK_VAR}={env.get(NETWORK_VAR)}: expected local or hosts')
    updates = {}
    if not (env.get(RANGE_VAR) or '').strip():
        updates[RANGE_VAR] = LOCALHOST if network == 'local' else 'SUBNET'
    if network == 'local' and not any((env.get(v) or '').strip() for v in PROFILE_VARS):
        profile = str(profile_path())
        updates.update({v: profile for v in PROFILE_VARS})
    return updates


def ros_env(base=None, domain_id=None):
    """Return a copy of ``base`` (default ``os.environ``) with the network defaults applied."""
    env = dict(os.environ if base is None else base)
    env.update(network_settings(env))
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


def apply_defaults():
    """Apply the network defaults to this process (call before ``rclpy.init``)."""
    os.environ.update(network_settings(os.environ))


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
