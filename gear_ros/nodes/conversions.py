"""
Messages of the gear loop: the only module that touches message fields.

Stamps are sim time: one second of stamp is one unit of the model's dimensionless time, and
step ``k`` of size ``dt`` is stamped ``round(k * dt * 1e9)`` ns (see :func:`stamp_ns`), so
nodes match messages to steps by index, ``k = round(stamp_ns / (dt * 1e9))``.

``/gear/state`` (``sensor_msgs/JointState``, joints ``gear_mesh``, ``gear_mesh/measured`` and
``gear_mesh/actuator``), stamped ``t_k``: ``position[0] = x(t_k)``, ``velocity[0] = x'(t_k)``,
``effort[0]`` = the force the plant held over the step that *ended* at ``t_k``, i.e. over
``[t_k - dt, t_k)`` (0 for the first state after a start or reset: the applied force plus the
random load); ``position[1]``, ``velocity[1]``: the sensor's measurement of the state (the
controller's input; equal to the state with the ideal sensor), ``effort[1]``: the command
behind ``effort[0]``; ``effort[2]``: what the actuator chain delivered for that command over the
same step (``effort[0] - effort[2]`` is the random load), ``position[2]`` and ``velocity[2]``
NaN (not measured). Readers that know only the first two joints (or one) read them as
before; states without the third joint come from an older plant. The state is
published when ``t_k`` is reached, before the force for the step starting at ``t_k`` is known
(a controller without lookahead needs ``x(t_k)`` to compute it), so the force applied over
``[t_k, t_k + dt)`` is the ``effort`` of the next state.

``/gear/feedback_force`` (``sensor_msgs/JointState``), stamped with the sim time ``t_j`` the
force is valid for (held over ``[t_j, t_j + dt)``): ``effort[0] = u``; ``position[0]`` and
``velocity[0]`` are the delayed measurements ``x(t_j - tau_d)`` and ``x'(t_j - tau_v)`` it was
computed from.

``/gear/transmission_error`` (``std_msgs/Float64``): ``x(t_k)``, published with each state.

Identities (:mod:`gear_ros.loop.identity`) travel in ``header.frame_id``: a state names its
plant run, ``dt`` and ``d1``; a force names the plant run it answers and its controller.
"""
import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from gear_ros.topics import ACTUATOR_JOINT, JOINT_NAME, MEASURED_JOINT
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

STATE_MSG = JointState
FORCE_MSG = JointState
TE_MSG = Float64
CLOCK_MSG = Clock
DIAGNOSTICS_MSG = DiagnosticArray

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE

_NS = 1_000_000_000


def stamp_ns(k, dt):
    """Return the stamp (integer ns of sim time) of step ``k`` of size ``dt``."""
    return round(k * dt * 1e9)


def step_index(ns, dt):
    """Return the step index whose stamp is nearest ``ns``."""
    return round(ns / (dt * 1e9))


def set_stamp(stamp, ns):
    """Write integer nanoseconds ``ns`` (>= 0) into a ``builtin_interfaces/Time``."""
    stamp.sec, stamp.nanosec = divmod(int(ns), _NS)


def time_msg(ns):
    """Return a ``builtin_interfaces/Time`` for integer nanoseconds ``ns``."""
    t = Time()
    set_stamp(t, ns)
    return t


def ns_of(stamp):
    """Return the integer nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * _NS + stamp.nanosec


class PlantMessages:
    """Pre-built ``/clock``, ``/gear/state`` and ``/gear/transmission_error`` messages."""

    def __init__(self):
        nan = math.nan
        self.state = JointState(name=[JOINT_NAME, MEASURED_JOINT, ACTUATOR_JOINT],
                                position=[0.0, 0.0, nan], velocity=[0.0, 0.0, nan],
                                effort=[0.0, 0.0, 0.0])
        self.te = Float64()
        self.clock = Clock()
        self._position = self.state.position          # array('d') views: set in place
        self._velocity = self.state.velocity
        self._effort = self.state.effort

    def set_identity(self, text):
        """Name the plant run in every state from now on (``header.frame_id``)."""
        self.state.header.frame_id = text

    def fill(self, ns, x, v, u, xm, vm, u_cmd, u_applied):
        """Set every message to the state at ``ns``, its measurement and forces (module doc)."""
        sec, nanosec = divmod(ns, _NS)
        stamp = self.state.header.stamp
        stamp.sec = sec
        stamp.nanosec = nanosec
        clock = self.clock.clock
        clock.sec = sec
        clock.nanosec = nanosec
        position, velocity, effort = self._position, self._velocity, self._effort
        position[0] = x
        position[1] = xm
        velocity[0] = v
        velocity[1] = vm
        effort[0] = u
        effort[1] = u_cmd
        effort[2] = u_applied
        self.te.data = x


class ForceMessage:
    """Pre-built ``/gear/feedback_force`` message."""

    def __init__(self):
        self.msg = JointState(name=[JOINT_NAME], position=[0.0], velocity=[0.0], effort=[0.0])
        self._position = self.msg.position
        self._velocity = self.msg.velocity
        self._effort = self.msg.effort

    def set_sender(self, text):
        """Name the plant run answered and the controller in every force from now on."""
        self.msg.header.frame_id = text

    def fill(self, ns, u, x_delayed, v_delayed):
        """Set the force ``u`` valid from ``ns`` and the delayed measurements behind it."""
        stamp = self.msg.header.stamp
        stamp.sec, stamp.nanosec = divmod(ns, _NS)
        self._effort[0] = u
        self._position[0] = x_delayed
        self._velocity[0] = v_delayed
        return self.msg


def _first(values):
    if len(values) == 0:
        return math.nan
    return float(values[0])


def state_from_msg(msg):
    """Return ``(ns, x, v, u_previous)`` of a state message, or None if x or v is missing/NaN."""
    x = _first(msg.position)
    v = _first(msg.velocity)
    if not (math.isfinite(x) and math.isfinite(v)):
        return None
    return ns_of(msg.header.stamp), x, v, _first(msg.effort)


def measurement_from_msg(msg):
    """
    Return ``(ns, xm, vm)``: what the sensor measured of a state (the controller's input).

    The second joint (``gear_mesh/measured``) when the state has one, else the state itself
    (a hand-made or older state message). None if it is missing or not finite.
    """
    i = 1 if len(msg.position) > 1 and len(msg.velocity) > 1 else 0
    if len(msg.position) <= i or len(msg.velocity) <= i:
        return None
    xm, vm = float(msg.position[i]), float(msg.velocity[i])
    if not (math.isfinite(xm) and math.isfinite(vm)):
        return None
    return ns_of(msg.header.stamp), xm, vm


def chain_values_from_msg(msg):
    """
    Return ``(xm, vm, u_applied)`` of a state: its measured and actuator joints by name.

    NaN for a joint the state does not have (an older plant, a hand-made state).
    """
    names = list(msg.name)
    xm = vm = ua = math.nan
    if MEASURED_JOINT in names:
        i = names.index(MEASURED_JOINT)
        if len(msg.position) > i and len(msg.velocity) > i:
            xm, vm = float(msg.position[i]), float(msg.velocity[i])
    if ACTUATOR_JOINT in names:
        i = names.index(ACTUATOR_JOINT)
        if len(msg.effort) > i:
            ua = float(msg.effort[i])
    return xm, vm, ua


def force_from_msg(msg):
    """Return ``(ns, u)`` of a force message, or None if the effort is missing or not finite."""
    u = _first(msg.effort)
    if not math.isfinite(u):
        return None
    return ns_of(msg.header.stamp), u


def diagnostics(ns, name, level, message, values, hardware_id='gear_ros'):
    """Return a ``DiagnosticArray`` with one status stamped ``ns`` (sim time)."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                              values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])
    array = DiagnosticArray(status=[status])
    set_stamp(array.header.stamp, max(0, ns))
    return array


def _text(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)
