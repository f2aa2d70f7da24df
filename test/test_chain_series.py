"""
The loop's chains in a recording: measured beside true, commanded beside applied.

A lab-preset run (``solve_loop``, which the lockstep loop equals bit for bit:
test_loop_chains.py, test_loop.py, test_closed_loop_node.py) is written to an MCAP exactly as
the plant node publishes it (``PlantMessages``/``ForceMessage``, serialised by rclpy), then
read back by ``to-rerun`` (both readers), ``analyze`` and ``inspect``; the series must come out
equal to the run's own arrays, in physical units with ``--units``.
"""
import json
import math

from gear_ros import topics
from gear_ros.cli import main as cli_main
from gear_ros.cli import to_rerun
from gear_ros.core import load_scenario
from gear_ros.core.units import GearUnits
from gear_ros.io import bag_io
from gear_ros.io.state_series import read_state_series
import numpy as np
import pytest
from test_rerun_sink import read_entity, read_scalars

STEPS = 1500
WALL0 = 1_700_000_000_000_000_000


def _rms(a):
    return math.sqrt(float(np.mean(a * a)))


@pytest.fixture(scope='module')
def lab_run():
    from gear_ros.loop.offline import solve_loop
    from gear_ros.loop.presets import preset
    plant, ctrl = load_scenario('optimal')
    sensor, actuator, load = preset('lab')
    return plant, solve_loop(plant, ctrl, sensor, actuator, load, t_end=STEPS * plant.dt,
                             seed=11)


def write_run(path, plant, ref, joints=3):
    """Write ``ref`` as the plant publishes it; ``joints`` < 3: an older plant's states."""
    from gear_ros.nodes.conversions import ForceMessage, PlantMessages, stamp_ns
    from rclpy.serialization import serialize_message
    msgs, force = PlantMessages(), ForceMessage()
    for name in ('name', 'position', 'velocity', 'effort'):
        setattr(msgs.state, name, list(getattr(msgs.state, name))[:joints])
    msgs._position, msgs._velocity, msgs._effort = (msgs.state.position, msgs.state.velocity,
                                                    msgs.state.effort)
    log = WALL0 + np.arange(STEPS + 1, dtype=np.int64) * 1_000_003
    with bag_io.Ros2McapWriter(path, chunk_seconds=0.5) as w:
        w.add_topic(topics.STATE, to_rerun.JOINT_STATE)
        w.add_topic(topics.FEEDBACK_FORCE, to_rerun.JOINT_STATE)
        for k in range(STEPS + 1):
            prev = k - 1
            values = (ref.x[k], ref.v[k], ref.u[prev] if k else 0.0, ref.x_measured[k],
                      ref.v_measured[k], ref.u_command[prev] if k else 0.0,
                      ref.u_applied[prev] if k else 0.0)
            if joints < 3:
                values = values[:-1]
                if joints < 2:
                    values = values[:3]
                fill = _short_fill(msgs, joints)
                fill(stamp_ns(k, plant.dt), *values)
            else:
                msgs.fill(stamp_ns(k, plant.dt), *values)
            w.write(topics.STATE, serialize_message(msgs.state), int(log[k]))
            msg = force.fill(stamp_ns(k, plant.dt), ref.u_command[k], 0.0, 0.0)
            w.write(topics.FEEDBACK_FORCE, serialize_message(msg), int(log[k]) + 7)
    return log


def _short_fill(msgs, joints):
    def fill(ns, x, v, u, *rest):
        msgs.state.header.stamp.sec, msgs.state.header.stamp.nanosec = divmod(ns, 10 ** 9)
        msgs.state.position[0], msgs.state.velocity[0], msgs.state.effort[0] = x, v, u
        if joints == 2:
            xm, vm, u_cmd = rest
            msgs.state.position[1], msgs.state.velocity[1], msgs.state.effort[1] = xm, vm, u_cmd
    return fill


@pytest.fixture(scope='module')
def lab_mcap(tmp_path_factory, lab_run):
    plant, ref = lab_run
    path = tmp_path_factory.mktemp('chains') / 'lab.mcap'
    log = write_run(path, plant, ref)
    return path, plant, ref, log


def test_the_chains_make_a_difference_the_series_can_show(lab_run):
    # Otherwise every comparison below would hold with the chains off, too.
    _, ref = lab_run
    assert _rms(ref.x_measured - ref.x) > 1e-4
    assert _rms(ref.u_applied - ref.u_command) > 1e-4 and _rms(ref.load) > 1e-4


def test_the_recorded_state_carries_true_measured_commanded_applied(lab_mcap):
    path, plant, ref, log = lab_mcap
    s = read_state_series(path)
    assert s.has_measured and s.has_actuator
    np.testing.assert_array_equal(s.log_ns, log)
    for got, want in ((s.x, ref.x), (s.v, ref.v), (s.x_measured, ref.x_measured),
                      (s.v_measured, ref.v_measured)):
        np.testing.assert_array_equal(got, want)
    # effort at step k: the force held over the step that ended there (k - 1)
    np.testing.assert_array_equal(s.u_command[1:], ref.u_command[:STEPS])
    np.testing.assert_array_equal(s.u_applied[1:], ref.u_applied[:STEPS])
    np.testing.assert_array_equal(s.u[1:], ref.u[:STEPS])
    np.testing.assert_allclose(s.load[1:], ref.load[:STEPS], rtol=0, atol=1e-15)


@pytest.mark.parametrize('reader', to_rerun.READERS)
def test_to_rerun_shows_measured_against_true_and_applied_against_commanded(
        lab_mcap, tmp_path, reader, capsys):
    path, plant, ref, log = lab_mcap
    out = tmp_path / f'{reader}.rrd'
    assert cli_main(['to-rerun', str(path), '-o', str(out), '--reader', reader]) == 0
    t = np.array([round(k * plant.dt * 1e9) for k in range(STEPS + 1)], dtype=np.int64)
    for entity, want in (('/gear/x', ref.x), ('/gear/x_measured', ref.x_measured),
                         ('/gear/v_measured', ref.v_measured)):
        sim, wall, values = read_scalars(out, entity)
        np.testing.assert_array_equal(sim, t)
        np.testing.assert_array_equal(wall, log)
        np.testing.assert_array_equal(values, want)
    sim, _, applied = read_scalars(out, '/gear/u_applied')
    np.testing.assert_array_equal(sim, t)
    np.testing.assert_array_equal(applied[1:], ref.u_applied[:STEPS])
    sim, _, commanded = read_scalars(out, '/gear/u_cmd')
    np.testing.assert_array_equal(sim, t)
    np.testing.assert_array_equal(commanded, ref.u_command)
    # no physical series unless asked for
    assert read_entity(out, '/physical/x_um', 'Scalars:scalars')[2] == []


def test_to_rerun_with_units_adds_the_physical_series_and_timeline(lab_mcap, tmp_path):
    from rerun.chunk import RrdReader
    path, plant, ref, _ = lab_mcap
    out = tmp_path / 'units.rrd'
    assert cli_main(['to-rerun', str(path), '-o', str(out), '--face-width-mm', '30']) == 0
    units = GearUnits.from_gear(face_width=30e-3)
    assert units.omega_n != GearUnits.from_gear().omega_n        # the option is used
    for entity, want in (('/physical/x_um', units.um(ref.x)),
                         ('/physical/x_measured_um', units.um(ref.x_measured))):
        _, _, values = read_scalars(out, entity)
        np.testing.assert_array_equal(values, want)
    _, _, applied = read_scalars(out, '/physical/u_applied_N')
    np.testing.assert_array_equal(applied[1:], units.newton(ref.u_applied[:STEPS]))
    _, _, commanded = read_scalars(out, '/physical/u_cmd_N')
    np.testing.assert_array_equal(commanded, units.newton(ref.u_command))
    physical = []
    for chunk in RrdReader(out).stream():
        if chunk.entity_path == '/physical/x_um' and not chunk.is_static:
            physical.append(chunk.to_record_batch().column('physical_time').cast(
                'int64').to_numpy())
    k = np.arange(STEPS + 1)
    want = np.rint(np.round(k * plant.dt * 1e9) * units.time).astype(np.int64)
    np.testing.assert_array_equal(np.sort(np.concatenate(physical)), want)


def test_an_older_recording_has_no_chain_series_and_still_converts(lab_run, tmp_path):
    plant, ref = lab_run
    for joints in (1, 2):
        path = tmp_path / f'old{joints}.mcap'
        write_run(path, plant, ref, joints=joints)
        s = read_state_series(path)
        assert not s.has_actuator and s.has_measured == (joints == 2)
        np.testing.assert_array_equal(s.x, ref.x)
        fast, slow = to_rerun.read_run(path, 'rerun'), to_rerun.read_run(path, 'mcap_ros2')
        for name in ('x', 'xm', 'vm', 'u_applied'):
            np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
        assert np.isnan(fast.u_applied).all()
        assert np.isnan(fast.xm).all() == (joints == 1)
        out = tmp_path / f'old{joints}.rrd'
        assert cli_main(['to-rerun', str(path), '-o', str(out)]) == 0
        assert read_entity(out, '/gear/u_applied', 'Scalars:scalars')[2] == []
        result = _analyze(path)
        assert result['joints'] == {'measured': joints == 2, 'actuator': False}
        assert ('loop' in result) == (joints == 2)


def _analyze(path, *extra, capsys=None):
    from gear_ros.cli import analyze
    import argparse
    parser = argparse.ArgumentParser()
    analyze.add_arguments(parser)
    args = parser.parse_args([str(path), *extra])
    from gear_ros.cli._common import units_from_args
    return analyze.analyze(args.bag, args.periods, units=units_from_args(args))


def test_analyze_compares_measured_with_true_and_applied_with_commanded(lab_mcap, capsys):
    path, plant, ref, _ = lab_mcap
    assert cli_main(['analyze', str(path), '--json', '--units']) == 0
    result = json.loads(capsys.readouterr().out)
    loop = result['loop']
    assert loop['measurement_error_rms'] == pytest.approx(_rms(ref.x_measured - ref.x),
                                                          rel=1e-12)
    applied, command = ref.u_applied[:STEPS], ref.u_command[:STEPS]
    assert loop['applied_error_rms'] == pytest.approx(
        _rms(np.concatenate(([0.0], applied - command))), rel=1e-12)   # step 0: both 0
    assert loop['command_rms'] == pytest.approx(
        _rms(np.concatenate(([0.0], command))), rel=1e-12)
    assert loop['load_rms'] == pytest.approx(
        _rms(np.concatenate(([0.0], ref.load[:STEPS]))), rel=1e-9)
    units = GearUnits.from_gear()
    assert loop['measurement_error_rms_um'] == pytest.approx(
        units.um(loop['measurement_error_rms']), rel=1e-15)
    assert loop['applied_error_rms_N'] == pytest.approx(
        units.newton(loop['applied_error_rms']), rel=1e-15)
    seg = result['segments'][0]
    assert seg['amplitude_um'] == pytest.approx(units.um(seg['amplitude']), rel=1e-15)
    assert seg['period_ms'] == pytest.approx(units.ms(plant.forcing_period), rel=1e-12)
    assert seg['frequency_hz'] == pytest.approx(units.hz(plant.omega), rel=1e-12)
    assert result['units']['omega_n_rad_s'] == units.omega_n
    assert cli_main(['analyze', str(path), '--units']) == 0
    text = capsys.readouterr().out
    assert f'({units.um(seg["amplitude"]):.4g} um)' in text
    assert f'measured - true x RMS {loop["measurement_error_rms"]:.4g} (' in text


def test_analyze_without_units_has_no_physical_values(lab_mcap, capsys):
    path, _, _, _ = lab_mcap
    assert cli_main(['analyze', str(path), '--json']) == 0
    result = json.loads(capsys.readouterr().out)
    assert 'units' not in result and 'amplitude_um' not in result['segments'][0]
    assert 'measurement_error_rms_um' not in result['loop']


def test_analyze_plots_measured_and_the_forces(lab_mcap, tmp_path, capsys):
    path, _, _, _ = lab_mcap
    png = tmp_path / 'a.png'
    assert cli_main(['analyze', str(path), '--plot', str(png)]) == 0
    assert png.stat().st_size > 10_000


def test_inspect_names_the_joints_and_the_physical_span(lab_mcap, tmp_path, capsys):
    path, plant, _, _ = lab_mcap
    assert cli_main(['inspect', str(path), '--json', '--units']) == 0
    state = json.loads(capsys.readouterr().out)['state']
    assert state['joints'] == [topics.JOINT_NAME, topics.MEASURED_JOINT, topics.ACTUATOR_JOINT]
    assert state['measured'] and state['actuator']
    assert state['t_last'] == pytest.approx(STEPS * plant.dt, abs=1e-9)
    assert state['t_last_ms'] == pytest.approx(GearUnits.from_gear().ms(STEPS * plant.dt))
    assert cli_main(['inspect', str(path)]) == 0
    text = capsys.readouterr().out
    assert f'{topics.ACTUATOR_JOINT}: actuator: effort = applied force' in text
    old = tmp_path / 'old.mcap'
    write_run(old, plant, lab_mcap[2], joints=1)
    assert cli_main(['inspect', str(old)]) == 0
    assert 'recorded by an older plant' in capsys.readouterr().out


def test_bad_face_width_is_one_line_exit_2(lab_mcap, capsys):
    path = lab_mcap[0]
    for verb in ('analyze', 'inspect'):
        with pytest.raises(SystemExit) as exc:
            cli_main([verb, str(path), '--face-width-mm', '-3'])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and 'face_width' in err[0]


def test_the_live_bridge_path_logs_the_chain_series(lab_run, tmp_path):
    # What the rerun_bridge node does per message: conversions -> RerunSink.add_sample.
    from gear_ros.io.rerun_sink import close_recording, open_recording, RerunSink
    from gear_ros.nodes.conversions import (chain_values_from_msg, PlantMessages, stamp_ns,
                                            state_from_msg)
    plant, ref = lab_run
    units = GearUnits.from_gear()
    out = tmp_path / 'live.rrd'
    rec = open_recording(save=out, physical=True)
    sink = RerunSink(rec, plant, batch_size=64, units=units, clock=lambda: 0.0)
    msgs = PlantMessages()
    n = 300
    for k in range(n):
        msgs.fill(stamp_ns(k, plant.dt), ref.x[k], ref.v[k], ref.u[k], ref.x_measured[k],
                  ref.v_measured[k], ref.u_command[k], ref.u_applied[k])
        xm, vm, ua = chain_values_from_msg(msgs.state)
        sink.add_sample(*state_from_msg(msgs.state), WALL0 + k, xm=xm, vm=vm, u_applied=ua)
    sink.flush()
    close_recording(rec)
    for entity, want in (('/gear/x_measured', ref.x_measured[:n]),
                         ('/gear/v_measured', ref.v_measured[:n]),
                         ('/gear/u_applied', ref.u_applied[:n]),
                         ('/physical/u_applied_N', units.newton(ref.u_applied[:n])),
                         ('/physical/v_measured_mm_s', units.mm_per_s(ref.v_measured[:n]))):
        _, _, values = read_scalars(out, entity)
        np.testing.assert_array_equal(values, want, err_msg=entity)


def test_chain_values_of_older_or_hand_made_states_are_nan():
    from gear_ros.nodes.conversions import chain_values_from_msg
    from sensor_msgs.msg import JointState
    old = JointState(name=[topics.JOINT_NAME], position=[0.5], velocity=[0.1], effort=[0.2])
    assert all(math.isnan(a) for a in chain_values_from_msg(old))
    two = JointState(name=[topics.JOINT_NAME, topics.MEASURED_JOINT], position=[0.5, 0.4],
                     velocity=[0.1, 0.2], effort=[0.2, 0.3])
    xm, vm, ua = chain_values_from_msg(two)
    assert (xm, vm) == (0.4, 0.2) and math.isnan(ua)
    other = JointState(name=['a', 'b', 'c'], position=[1.0, 2.0, 3.0],
                       velocity=[1.0, 2.0, 3.0], effort=[1.0, 2.0, 3.0])
    assert all(math.isnan(a) for a in chain_values_from_msg(other))
