"""
The loop's series in a recorded ``/gear/state``: true, measured, commanded, applied (no rclpy).

A state from today's plant has three joints (``gear_ros.nodes.conversions``): ``gear_mesh``
(``position[0] = x``, ``velocity[0] = x'``, ``effort[0]`` = the total force held over the step
that ended at the stamp), ``gear_mesh/measured`` (``position[1]``, ``velocity[1]``: what the
sensor delivered, the controller's input; ``effort[1]``: the command behind ``effort[0]``) and
``gear_mesh/actuator`` (``effort[2]``: what the actuator delivered for that command). A state
from an older plant has fewer: the missing series are NaN and :attr:`StateSeries.has_measured`
/ :attr:`StateSeries.has_actuator` say so. Joints are matched by name in each message, so a
hand-made state with other joints gives NaN rather than a wrong series.
"""
from dataclasses import dataclass
import math

from gear_ros.io import bag_io
from gear_ros.topics import ACTUATOR_JOINT, MEASURED_JOINT, STATE
import numpy as np

SERIES = ('x', 'v', 'u', 'x_measured', 'v_measured', 'u_command', 'u_applied')


@dataclass
class StateSeries:
    """
    Arrays of equal length, one entry per recorded state with a position, in file order.

    ``log_ns``: log time (ns); ``t``: header stamp (s of sim time); then :data:`SERIES`
    (NaN where a state lacks the joint). ``load`` is ``u - u_applied``.
    """

    log_ns: np.ndarray
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    u: np.ndarray
    x_measured: np.ndarray
    v_measured: np.ndarray
    u_command: np.ndarray
    u_applied: np.ndarray

    @property
    def has_measured(self):
        """Return True when some state carries the sensor's measurement."""
        return bool(np.isfinite(self.x_measured).any())

    @property
    def has_actuator(self):
        """Return True when some state carries the actuator's force."""
        return bool(np.isfinite(self.u_applied).any())

    @property
    def load(self):
        """Return the random load: the total force minus the actuator's."""
        return self.u - self.u_applied

    def select(self, index):
        """Return the series at ``index`` (a mask, slice or index array)."""
        return StateSeries(**{name: getattr(self, name)[index]
                              for name in ('log_ns', 't') + SERIES})


def _at(seq, i):
    return float(seq[i]) if len(seq) > i else math.nan


def state_row(msg):
    """
    Return ``(t_s, x, v, u, xm, vm, u_cmd, u_applied)`` of a JointState, or None without x.

    Joints by name (``topics.MEASURED_JOINT``, ``topics.ACTUATOR_JOINT``); NaN where missing.
    """
    if not len(msg.position):
        return None
    names = list(msg.name)
    im = names.index(MEASURED_JOINT) if MEASURED_JOINT in names else -1
    ia = names.index(ACTUATOR_JOINT) if ACTUATOR_JOINT in names else -1
    nan = math.nan
    t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    return (t, float(msg.position[0]), _at(msg.velocity, 0), _at(msg.effort, 0),
            _at(msg.position, im) if im >= 0 else nan, _at(msg.velocity, im) if im >= 0 else nan,
            _at(msg.effort, im) if im >= 0 else nan, _at(msg.effort, ia) if ia >= 0 else nan)


def read_state_series(path):
    """Return the :class:`StateSeries` of ``/gear/state`` in ``path`` (raises BagError)."""
    log, rows = [], []
    for m in bag_io.iter_messages(path, topics=[STATE]):
        row = state_row(m.message)
        if row is not None:
            log.append(m.log_time_ns)
            rows.append(row)
    cols = np.array(rows, dtype=np.float64).reshape(len(rows), 8).T
    return StateSeries(np.array(log, dtype=np.int64), *cols)


def _rms(a):
    a = a[np.isfinite(a)]
    return float(math.sqrt(np.mean(a * a))) if a.size else None


def _max_abs(a):
    a = a[np.isfinite(a)]
    return float(np.max(np.abs(a))) if a.size else None


def loop_summary(series):
    """
    Return what the loop did to the signals: a dict of dimensionless figures (None: not there).

    ``measurement_error_rms`` (``x_measured - x``), ``velocity_error_rms``, ``command_rms``,
    ``applied_rms``, ``applied_error_rms`` (``u_applied - u_command``, same step),
    ``load_rms`` (``u - u_applied``), ``command_max_abs``, ``applied_max_abs``, ``x_max_abs``,
    ``x_measured_max_abs``.
    """
    s = series
    return {'measurement_error_rms': _rms(s.x_measured - s.x),
            'velocity_error_rms': _rms(s.v_measured - s.v),
            'command_rms': _rms(s.u_command), 'applied_rms': _rms(s.u_applied),
            'applied_error_rms': _rms(s.u_applied - s.u_command), 'load_rms': _rms(s.load),
            'command_max_abs': _max_abs(s.u_command), 'applied_max_abs': _max_abs(s.u_applied),
            'x_max_abs': _max_abs(s.x), 'x_measured_max_abs': _max_abs(s.x_measured)}


# What each figure of loop_summary is in physical units: (suffix, GearUnits method).
_PHYSICAL = {'measurement_error_rms': ('um', 'um'), 'velocity_error_rms': ('mm_s', 'mm_per_s'),
             'command_rms': ('N', 'newton'), 'applied_rms': ('N', 'newton'),
             'applied_error_rms': ('N', 'newton'), 'load_rms': ('N', 'newton'),
             'command_max_abs': ('N', 'newton'), 'applied_max_abs': ('N', 'newton'),
             'x_max_abs': ('um', 'um'), 'x_measured_max_abs': ('um', 'um')}


def with_physical(summary, units):
    """Return ``summary`` plus ``<name>_<unit>`` for each figure (``units``: GearUnits)."""
    out = dict(summary)
    for name, value in summary.items():
        if name in _PHYSICAL and value is not None:
            suffix, method = _PHYSICAL[name]
            out[f'{name}_{suffix}'] = getattr(units, method)(value)
    return out


__all__ = ['SERIES', 'StateSeries', 'loop_summary', 'read_state_series', 'state_row',
           'with_physical']
