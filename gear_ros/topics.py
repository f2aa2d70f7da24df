"""
Topic names and message types shared by every node, the recorder and the analysis (no rclpy).

Sim time: one second of ``/clock`` is one unit of the study's dimensionless time
(1 / omega_n of the mesh); one forcing period at primary resonance is about 9.2 s of sim time.
"""
import importlib

STATE = '/gear/state'                          # sensor_msgs/JointState: x, x', u applied
TRANSMISSION_ERROR = '/gear/transmission_error'  # std_msgs/Float64: x alone
FEEDBACK_FORCE = '/gear/feedback_force'        # sensor_msgs/JointState: effort[0] = u at stamp
DIAGNOSTICS = '/diagnostics'                   # diagnostic_msgs/DiagnosticArray, ~1 Hz
CLOCK = '/clock'                               # rosgraph_msgs/Clock
PARAMETER_EVENTS = '/parameter_events'         # rcl_interfaces/ParameterEvent
JOINT_NAME = 'gear_mesh'
MEASURED_JOINT = 'gear_mesh/measured'      # second joint of a state: what the sensor measured
ACTUATOR_JOINT = 'gear_mesh/actuator'      # third joint: effort = the actuator's output force

TYPES = {
    STATE: 'sensor_msgs/msg/JointState',
    TRANSMISSION_ERROR: 'std_msgs/msg/Float64',
    FEEDBACK_FORCE: 'sensor_msgs/msg/JointState',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    CLOCK: 'rosgraph_msgs/msg/Clock',
    PARAMETER_EVENTS: 'rcl_interfaces/msg/ParameterEvent',
}

# What the recorder takes by default.
RECORDED = [STATE, TRANSMISSION_ERROR, FEEDBACK_FORCE, DIAGNOSTICS, CLOCK, PARAMETER_EVENTS]


def message_class(type_name):
    """
    Import the Python class of ``pkg/msg/Type`` (or ``pkg/Type``).

    Raises ``ValueError`` (one line) for a malformed or uninstalled type; needs the message
    packages only when called.
    """
    parts = type_name.split('/')
    if len(parts) == 2:
        parts.insert(1, 'msg')
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'invalid message type {type_name!r}')
    pkg, namespace, name = parts
    try:
        return getattr(importlib.import_module(f'{pkg}.{namespace}'), name)
    except (ImportError, AttributeError):
        raise ValueError(f'message type {type_name} is not installed') from None
