"""
``gear-ros to-rerun`` puts the controller's setting on the stability chart, as the live bridge.

A small recording made here holds states, the nodes' ``/parameter_events`` (the plant's own
``d2`` and ``f0``, not the default ones; later a controller change in the chart's plane and one
off it) and ``/diagnostics`` arrays with a plant status (ignored) and the controller's status,
whose root and verdict come from the real :class:`StabilityMonitor`. The ``.rrd`` is read back
with Rerun's reader: one point per controller diagnostics at its stamp and log time, labelled
with the root of the recorded plant's equilibrium, and a chart computed with the recorded
plant parameters, again only when a parameter off the plane changed (no ROS).
"""
from dataclasses import asdict

from gear_ros import topics
from gear_ros.cli import main as cli_main
from gear_ros.cli import to_rerun
from gear_ros.core import ControllerParams, PlantParams, with_updates
from gear_ros.core import stability as st
from gear_ros.io import bag_io
from gear_ros.io.rerun_sink import CONTROLLER_STATUS
import numpy as np
import pytest
from test_rerun_sink import read_entity
from test_rerun_stability import diagnostics

NS = 1_000_000_000
DT_NS = 10_000_000
WALL0 = 1_700_000_000_000_000_000
N = 1200
PLANT = with_updates(PlantParams(), d2=0.05, f0=0.6)      # what the recording's plant says
START = ControllerParams(g1=0.2, g2=-0.2, tau_d_T=0.25, tau_v_T=0.5)
IN_PLANE = with_updates(START, g1=-0.3)                   # same chart
OFF_PLANE = with_updates(IN_PLANE, g2=0.3)                # a new chart
GREEN = np.uint32((214 << 24) | (234 << 16) | (214 << 8) | 255)   # 0 roots right of the axis


def _value(v):
    if isinstance(v, bool):
        return {'type': 1, 'bool_value': v}
    return {'type': 3, 'double_value': float(v)}


def _event(node, new=None, changed=None):
    def params(values):
        return [{'name': k, 'value': _value(v)} for k, v in (values or {}).items()]
    return {'stamp': {'sec': 0, 'nanosec': 0}, 'node': node, 'deleted_parameters': [],
            'new_parameters': params(new), 'changed_parameters': params(changed)}


def _array(t_ns, statuses):
    return {'header': {'stamp': {'sec': t_ns // NS, 'nanosec': t_ns % NS}, 'frame_id': ''},
            'status': [{'level': 0, 'name': name, 'message': 'running', 'hardware_id': name,
                        'values': [{'key': k, 'value': v} for k, v in values.items()]}
                       for name, values in statuses]}


# (state index it follows, controller setting); a change event comes just before 400 and 800
DIAGS = [(150, START), (350, START), (550, IN_PLANE), (950, OFF_PLANE)]
CHANGES = {400: ('/gear_controller', {'g1': IN_PLANE.g1}),
           800: ('/gear_controller', {'g2': OFF_PLANE.g2})}


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    """Write the run; return ``(path, [(stamp ns, log ns, ctrl)] of the diagnostics)``."""
    path = tmp_path_factory.mktemp('stab') / 'run.mcap'
    t = np.arange(N, dtype=np.int64) * DT_NS
    log = WALL0 + np.arange(N, dtype=np.int64) * 20_000_000
    x = 0.3 * np.sin(PLANT.omega * t * 1e-9)
    plant_params = {k: v for k, v in asdict(PLANT).items() if isinstance(v, (float, bool))}
    written = []
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic(topics.STATE, to_rerun.JOINT_STATE)
        w.add_topic(topics.PARAMETER_EVENTS, 'rcl_interfaces/msg/ParameterEvent')
        w.add_topic(topics.DIAGNOSTICS, to_rerun.DIAGNOSTIC_ARRAY)
        w.write(topics.PARAMETER_EVENTS, _event('/gear_plant', new=plant_params), WALL0 - 2)
        w.write(topics.PARAMETER_EVENTS, _event('/gear_controller', new=asdict(START)),
                WALL0 - 1)
        diags = dict(DIAGS)
        for i in range(N):
            if i in CHANGES:
                node, values = CHANGES[i]
                w.write(topics.PARAMETER_EVENTS, _event(node, changed=values), int(log[i]) - 1)
            w.write(topics.STATE, {
                'header': {'stamp': {'sec': int(t[i] // NS), 'nanosec': int(t[i] % NS)},
                           'frame_id': ''},
                'name': [topics.JOINT_NAME], 'position': [x[i]], 'velocity': [0.0],
                'effort': [0.0]}, int(log[i]))
            if i in diags:
                ctrl = diags[i]
                trap = {'g1': '0.9', 'g2': '0.9', 'tau_d_T': '0.9', 'tau_v_T': '0.9'}
                w.write(topics.DIAGNOSTICS, _array(int(t[i]), [
                    ('gear_plant: loop', trap),
                    (CONTROLLER_STATUS, diagnostics(PLANT, ctrl))]), int(log[i]) + 7)
                written.append((int(t[i]), int(log[i]) + 7, ctrl))
    return path, written


def test_both_readers_find_the_controller_diagnostics(recording):
    path, written = recording
    fast, ref = to_rerun.read_run(path, 'rerun'), to_rerun.read_run(path, 'mcap_ros2')
    assert fast.diagnostics == ref.diagnostics
    assert [(stamp, log) for log, stamp, _ in fast.diagnostics] == [
        (stamp, log) for stamp, log, _ in written]
    for (_, _, values), (_, _, ctrl) in zip(fast.diagnostics, written):
        assert float(values['g1']) == pytest.approx(ctrl.g1)       # the controller's, not 0.9


def _chart_green(plant, ctrl, xn='g1', yn='tau_d_T'):
    xs = np.linspace(*{'g1': (-1, 1), 'g2': (-1, 1)}.get(xn, (0, 1)), 41)
    ys = np.linspace(*{'g1': (-1, 1), 'g2': (-1, 1)}.get(yn, (0, 1)), 41)
    ch = st.chart(plant, with_updates(ctrl, enabled=True), xn, xs, yn, ys)
    return ch.n_unstable.ravel() == 0


def test_to_rerun_places_the_setting_on_the_recorded_plants_chart(recording, tmp_path, capsys):
    path, written = recording
    out = tmp_path / 'run.rrd'
    assert cli_main(['to-rerun', str(path), '-o', str(out)]) == 0     # default --scenario
    assert '4 operating points on 2 stability chart(s)' in capsys.readouterr().out
    sim, wall, pos = read_entity(out, '/stability/operating_point', 'Points2D:positions')
    np.testing.assert_array_equal(sim, [s for s, _, _ in written])
    np.testing.assert_array_equal(wall, [lg for _, lg, _ in written])
    for got, (_, _, ctrl) in zip(pos, written):
        np.testing.assert_allclose(got, [[ctrl.g1, ctrl.tau_d_T]], rtol=1e-6)
    _, _, labels = read_entity(out, '/stability/operating_point', 'Points2D:labels')
    for (label,), (_, _, ctrl) in zip(labels, written):
        z = st.equilibrium_stability(PLANT, ctrl).spectrum.rightmost
        verdict = 'stable' if z.real < 0 else 'UNSTABLE'
        assert f': {verdict}, root {z.real:.4g}{z.imag:+.4g}i' in label, label
    # The chart: at the first point and again only after g2 (off the plane) changed.
    sim, _, colors = read_entity(out, '/stability/chart', 'Points2D:colors')
    np.testing.assert_array_equal(sim, [written[0][0], written[3][0]])
    for got, ctrl in zip(colors, (START, OFF_PLANE)):
        want = _chart_green(PLANT, ctrl)
        np.testing.assert_array_equal(np.array(got, dtype=np.uint32) == GREEN, want)
    # ... with the recorded plant: the default plant's chart differs (so this is tested).
    assert (_chart_green(PlantParams(), START) != _chart_green(PLANT, START)).sum() > 10


def test_stability_plane_option(recording, tmp_path, capsys):
    path, written = recording
    out = tmp_path / 'run.rrd'
    assert cli_main(['to-rerun', str(path), '-o', str(out), '--reader', 'mcap_ros2',
                     '--stability-plane', 'g2,tau_v_T']) == 0
    _, _, pos = read_entity(out, '/stability/operating_point', 'Points2D:positions')
    for got, (_, _, ctrl) in zip(pos, written):
        np.testing.assert_allclose(got, [[ctrl.g2, ctrl.tau_v_T]], rtol=1e-6)
    sim, _, colors = read_entity(out, '/stability/chart', 'Points2D:colors')
    # g1 changed off this plane (at 400): a chart there; g2 then moved along it: none.
    np.testing.assert_array_equal(sim, [written[0][0], written[2][0]])
    want = _chart_green(PLANT, IN_PLANE, 'g2', 'tau_v_T')
    np.testing.assert_array_equal(np.array(colors[1], dtype=np.uint32) == GREEN, want)


@pytest.mark.parametrize('plane', ['g1', 'g1,g1', 'g1,d1', 'g1,tau_d_T,g2'])
def test_bad_stability_plane_is_one_line_and_writes_nothing(recording, tmp_path, capsys, plane):
    out = tmp_path / 'run.rrd'
    with pytest.raises(SystemExit) as exc:
        cli_main(['to-rerun', str(recording[0]), '-o', str(out), '--stability-plane', plane])
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f'gear-ros to-rerun: error: --stability-plane {plane}: give two different names from '
        'g1, g2, tau_d_T, tau_v_T, e.g. g1,tau_d_T']
    assert not out.exists()


@pytest.mark.parametrize('reader', to_rerun.READERS)
def test_a_diagnostics_topic_with_a_foreign_schema_is_one_line(tmp_path, capsys, reader):
    from mcap.writer import Writer
    from mcap_ros2._dynamic import serialize_dynamic
    path, out = tmp_path / 'odd.mcap', tmp_path / 'odd.rrd'
    with open(path, 'wb') as f:
        w = Writer(f)
        w.start(profile='ros2', library='test')
        channels = {}
        for topic, kind, text in ((topics.STATE, to_rerun.JOINT_STATE,
                                   bag_io.msgdef_text(to_rerun.JOINT_STATE)),
                                  (topics.DIAGNOSTICS, to_rerun.DIAGNOSTIC_ARRAY,
                                   'float64 data\n')):       # the name says one type, not its text
            schema = w.register_schema(name=kind, encoding='ros2msg', data=text.encode())
            channels[topic] = (w.register_channel(topic, 'cdr', schema),
                               serialize_dynamic(kind, text)[kind])
        for i in range(5):
            for topic, msg in ((topics.STATE, {
                    'header': {'stamp': {'sec': 0, 'nanosec': i * DT_NS}, 'frame_id': ''},
                    'name': [topics.JOINT_NAME], 'position': [0.1], 'velocity': [0.0],
                    'effort': [0.0]}), (topics.DIAGNOSTICS, {'data': 1.0})):
                channel, encode = channels[topic]
                w.add_message(channel, log_time=WALL0 + i, data=encode(msg),
                              publish_time=WALL0 + i)
        w.finish()
    with pytest.raises(SystemExit) as exc:
        cli_main(['to-rerun', str(path), '-o', str(out), '--reader', reader])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and 'a /diagnostics message does not hold the fields of ' \
        'diagnostic_msgs/msg/DiagnosticArray' in lines[0], lines
    assert not out.exists()
