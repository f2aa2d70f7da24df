"""
ParamGate: ROS parameters declared from params dataclasses, validated before they apply.

Every field of each dataclass becomes a ROS parameter whose descriptor comes from the field
metadata (``doc`` and ``unit`` -> description, ``bounds`` -> ``FloatingPointRange``,
``read_only``, ``choices`` -> ``additional_constraints``). rclpy checks read-only, type and range
before the callbacks run; ``on_set`` then validates the whole candidate snapshot (cross-field
rules, NaN/inf, choices) and ``post_set`` swaps in the new frozen snapshot, so a rejected set
changes nothing. Nodes read ``gate.snapshot`` (never ``get_parameter()``) and compare
``gate.version`` at their step boundary.
"""
from dataclasses import fields, replace

from gear_ros.core.params import check_fields, param  # noqa: F401 (re-exported)
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)


def describe(f, read_only=None):
    """Return the ``ParameterDescriptor`` of dataclass field ``f`` (``read_only`` overrides)."""
    m = dict(f.metadata)
    if read_only is not None:
        m['read_only'] = read_only
    unit = m.get('unit') or ''
    text = m.get('doc', '') + (f' [{unit}]' if unit else '')
    d = ParameterDescriptor(description=text, read_only=bool(m.get('read_only')))
    bounds = m.get('bounds')
    if bounds and isinstance(f.default, float):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(bounds[0]), to_value=float(bounds[1]), step=0.0)]
    elif bounds and isinstance(f.default, int) and not isinstance(f.default, bool):
        d.integer_range = [IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]),
                                        step=1)]
    if m.get('choices'):
        d.additional_constraints = 'one of: ' + ', '.join(m['choices'])
    if m.get('read_only'):
        d.additional_constraints = (d.additional_constraints + '; ' if
                                    d.additional_constraints else '') + 'set at startup only'
    return d


def _group(spec):
    """Return ``(dataclass, names or None, prefix)`` of a ParamGate group spec."""
    if not isinstance(spec, tuple):
        return spec, None, ''
    cls, names, prefix = (spec + (None, ''))[:3] if len(spec) == 1 else (
        spec if len(spec) == 3 else (spec[0], spec[1], ''))
    return cls, names, prefix


class ParamGate:
    """
    Declare params dataclasses on a node; validate in on_set, swap snapshots in post_set.

    ``groups`` maps a group key to a dataclass, or to ``(dataclass, names)`` to declare only
    some fields (the others keep their defaults; ``None``: all), e.g. the controller's ``d1``
    and ``dt``, or to ``(dataclass, names, prefix)`` to declare them as ``prefix + name``
    (``'sensor.'``: the ROS namespace of the sensor chain's parameters).
    ``validate(snapshot) -> list of str`` sees the whole candidate ``{key: instance}``.
    ``on_change(snapshot, names)`` runs after a successful change of our parameters.
    ``read_only`` names parameters to declare read-only whatever their metadata says.
    """

    def __init__(self, node, groups, validate, on_change=None, read_only=()):
        self._validate = validate
        self._on_change = on_change
        self._owner = {}                                  # parameter name -> (group, field)
        snapshot = {}
        for key, spec in groups.items():
            cls, names, prefix = _group(spec)
            values = {}
            for f in fields(cls):
                if names is not None and f.name not in names:
                    continue
                name = prefix + f.name
                if name in self._owner:
                    raise ValueError(f'parameter {name} is declared by two groups')
                self._owner[name] = (key, f.name)
                descriptor = describe(f, True if name in read_only else None)
                values[f.name] = node.declare_parameter(name, f.default, descriptor).value
            snapshot[key] = cls(**values)
        errors = validate(snapshot)
        if errors:                                        # fail fast at startup
            raise ValueError('invalid parameters: ' + '; '.join(errors))
        self.snapshot = snapshot
        self.version = 0
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_post_set)

    @property
    def names(self):
        """Names of the parameters this gate owns."""
        return sorted(self._owner)

    def _candidate(self, changed):
        updates = {}
        for p in changed:
            owner = self._owner.get(p.name)
            if owner is not None:                         # never reject names we don't own
                updates.setdefault(owner[0], {})[owner[1]] = p.value
        if not updates:
            return None
        snapshot = dict(self.snapshot)
        for key, values in updates.items():
            snapshot[key] = replace(snapshot[key], **values)
        return snapshot

    def _on_set(self, changed):
        candidate = self._candidate(changed)
        if candidate is None:
            return SetParametersResult(successful=True)
        try:
            errors = self._validate(candidate)
        except (TypeError, ValueError) as exc:           # e.g. NaN reaching a computation
            errors = [str(exc)]
        return SetParametersResult(successful=not errors, reason='; '.join(errors))

    def _on_post_set(self, changed):
        candidate = self._candidate(changed)
        if candidate is None:
            return
        self.snapshot = candidate                         # swap first, then bump the version
        self.version += 1
        if self._on_change is not None:
            self._on_change(candidate, sorted(p.name for p in changed if p.name in self._owner))
