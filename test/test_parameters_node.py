"""ParamGate on real rclpy nodes: descriptors from metadata, validation before anything applies."""
from dataclasses import dataclass
import math

from gear_ros.core import PlantParams
from gear_ros.core.params import MAX_LOOKAHEAD_STEPS as MAX_STEPS
from gear_ros.nodes.controller import ControllerNode
from gear_ros.nodes.parameters import check_fields, param, ParamGate
from gear_ros.nodes.plant import PlantNode
import pytest
import rclpy
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros


@dataclass(frozen=True)
class Knobs:
    """A small params dataclass for the generic gate tests."""

    speed: float = param(1.0, 'Speed', 'm/s', (0.0, 10.0))
    style: str = param('a', 'Style', choices=('a', 'b'))
    fixed: float = param(2.0, 'Fixed at startup', bounds=(0.0, 5.0), read_only=True)
    on: bool = param(True, 'Switch')


def _knobs_rules(snapshot):
    k = snapshot['knobs']
    errors = check_fields(k)
    if not errors and k.speed > 2.0 * k.fixed:
        errors.append(f'speed={k.speed:g} exceeds 2 * fixed = {2.0 * k.fixed:g}')
    return errors


@pytest.fixture
def knob_node(ros_context):
    node = rclpy.create_node('knobs', context=ros_context)
    changes = []
    gate = ParamGate(node, {'knobs': Knobs}, _knobs_rules, lambda s, n: changes.append(n))
    yield node, gate, changes
    node.destroy_node()


def _values(node, names):
    return {n: node.get_parameter(n).value for n in names}


def test_descriptors_come_from_the_metadata(knob_node):
    node, gate, _ = knob_node
    d = node.describe_parameter('speed')
    assert d.description == 'Speed [m/s]'
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (
        0.0, 10.0)
    assert not d.read_only
    assert node.describe_parameter('fixed').read_only
    assert 'one of: a, b' in node.describe_parameter('style').additional_constraints
    assert gate.names == ['fixed', 'on', 'speed', 'style']


def test_accepted_change_swaps_the_snapshot_once(knob_node):
    node, gate, changes = knob_node
    before = gate.snapshot
    (res,) = node.set_parameters([Parameter('speed', value=3.5)])
    assert res.successful, res.reason
    assert gate.snapshot['knobs'].speed == 3.5
    assert before['knobs'].speed == 1.0            # the old snapshot is never mutated
    assert gate.version == 1 and changes == [['speed']]


@pytest.mark.parametrize('name, value, why', [
    ('speed', math.nan, 'out of range'),
    ('speed', math.inf, 'out of range'),
    ('speed', 11.0, 'out of range'),
    ('speed', 2, 'wrong parameter type'),        # INTEGER into DOUBLE, as `ros2 param set x 2`
    ('speed', 4.5, 'exceeds 2 * fixed'),         # cross-field rule of the validator
    ('style', 'c', 'not one of'),
    ('fixed', 1.0, 'read-only'),
    ('on', 1.0, 'wrong parameter type'),
])
def test_rejected_values_change_nothing(knob_node, name, value, why):
    node, gate, changes = knob_node
    names = gate.names
    before_values, before_snapshot = _values(node, names), gate.snapshot
    (res,) = node.set_parameters([Parameter(name, value=value)])
    assert not res.successful
    assert why in res.reason.lower(), res.reason
    assert _values(node, names) == before_values
    assert gate.snapshot is before_snapshot and gate.version == 0 and changes == []


def test_atomic_set_with_one_bad_value_changes_nothing(knob_node):
    node, gate, _ = knob_node
    res = node.set_parameters_atomically([Parameter('speed', value=2.0),
                                          Parameter('style', value='z')])
    assert not res.successful and 'style' in res.reason
    assert node.get_parameter('speed').value == 1.0 and gate.version == 0


def test_names_it_does_not_own_are_not_rejected(knob_node):
    node, gate, changes = knob_node
    (res,) = node.set_parameters([Parameter('use_sim_time', value=True)])
    assert res.successful and gate.version == 0 and changes == []


def test_startup_values_are_validated(ros_context):
    with pytest.raises(ValueError, match='exceeds 2 \\* fixed'):
        node = rclpy.create_node('knobs_bad', context=ros_context, parameter_overrides=[
            Parameter('speed', value=9.0)])
        try:
            ParamGate(node, {'knobs': Knobs}, _knobs_rules)
        finally:
            node.destroy_node()


def test_plant_declares_every_field_with_units(ros_context):
    node = PlantNode(context=ros_context, parameter_overrides=[
        Parameter('mode', value='lockstep')])
    try:
        d = node.describe_parameter('dt')
        assert d.read_only and 'dimensionless time' in d.description
        sigma = node.describe_parameter('sigma').floating_point_range[0]
        assert (sigma.from_value, sigma.to_value) == (-0.6, 0.6)
        assert node.describe_parameter('mode').read_only
        assert node.describe_parameter('rate_hz').description.endswith('[Hz]')
        for name, value in vars(PlantParams()).items():
            assert node.get_parameter(name).value == value, name
    finally:
        node.destroy_node()


def test_plant_cross_field_rule_from_core(ros_context):
    # dt = 0.1 is fine for d1 = 0.463 (T/20 = 0.46), not for d1 = 10 (T/20 = 0.099).
    node = PlantNode(context=ros_context, parameter_overrides=[
        Parameter('mode', value='lockstep'), Parameter('dt', value=0.1)])
    try:
        (res,) = node.set_parameters([Parameter('d1', value=10.0)])
        assert not res.successful and 'coarser than T/20' in res.reason
        assert node.get_parameter('d1').value == 0.463
        assert node.plant_params.d1 == 0.463
    finally:
        node.destroy_node()


def test_plant_refuses_bad_startup_values(ros_context):
    with pytest.raises(InvalidParameterTypeException):
        PlantNode(context=ros_context, parameter_overrides=[Parameter('rate_hz', value=500)])
    with pytest.raises(ValueError, match='mode'):
        PlantNode(context=ros_context, parameter_overrides=[Parameter('mode', value='turbo')])


def test_controller_rules(ros_context):
    node = ControllerNode(context=ros_context, parameter_overrides=[
        Parameter('lookahead', value=0.05)])
    try:
        names = ['g1', 'g2', 'tau_d_T', 'tau_v_T', 'lookahead', 'max_delay_T', 'd1', 'dt']
        before = _values(node, names)
        period = 2.0 * math.pi / math.sqrt(0.463)
        for name, value, why in [
                ('tau_d_T', 1.5, 'exceeds the history length'),     # beyond the buffer
                ('tau_v_T', 0.04 / period, 'exceeds min(tau_d, tau_v)'),  # < lookahead 0.05
                ('lookahead', 2.0, 'exceeds min(tau_d, tau_v)'),
                ('lookahead', -0.5, 'must be >= 0'),
                ('tau_d_T', 0.0005, 'shorter than one step'),
                ('d1', 0.5, 'read-only'),
                ('max_delay_T', 2.0, 'read-only'),
                ('g1', 3.0, 'out of range')]:
            (res,) = node.set_parameters([Parameter(name, value=value)])
            assert not res.successful, name
            assert why.lower() in res.reason.lower(), res.reason
            assert _values(node, names) == before
        assert node.lookahead_steps == 5
        (res,) = node.set_parameters([Parameter('lookahead', value=-1.0)])
        assert res.successful
        node.loop._refresh()
        auto = min(period / 9.0, MAX_STEPS * 0.01)     # auto: min delay, capped by the QoS
        assert node.lookahead_steps == math.floor(auto / 0.01 + 1e-9)
    finally:
        node.destroy_node()
