"""RerunSink and ``gear-ros to-rerun``: .rrd files read back with Rerun's own reader (no ROS)."""
import os
import socket
import subprocess
import sys
import time
import warnings

from gear_ros import topics
from gear_ros.cli import main as cli_main
from gear_ros.cli import to_rerun
from gear_ros.core import ControllerParams, multiple_scales, PlantParams
from gear_ros.io import bag_io
from gear_ros.io.rerun_sink import (analytic_strips, close_recording, open_recording,
                                    parameter_event_values, RerunSink)
import numpy as np
import pytest
from rerun.chunk import RrdReader

NS = 1_000_000_000
DT_NS = 10_000_000
WALL0 = 1_700_000_000_000_000_000


def read_entity(path, entity, component):
    """Return ``(sim_ns, wall_ns, values)`` of ``entity``'s temporal rows, sorted by sim time."""
    sims, walls, values = [], [], []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        sims.append(batch.column('sim_time').cast('int64').to_numpy())
        walls.append(batch.column('wall_time').cast('int64').to_numpy())
        values.extend(batch.column(component).to_pylist())
    if not sims:
        return np.empty(0, np.int64), np.empty(0, np.int64), []
    sim, wall = np.concatenate(sims), np.concatenate(walls)
    order = np.argsort(sim, kind='stable')
    return sim[order], wall[order], [values[i] for i in order]


def read_scalars(path, entity):
    sim, wall, values = read_entity(path, entity, 'Scalars:scalars')
    assert all(len(v) == 1 for v in values)
    return sim, wall, np.array([v[0] for v in values], dtype=np.float64)


def signal(n, t0_ns=0, amp=0.7, mean=0.46, omega=PlantParams().omega):
    t = t0_ns + np.arange(n, dtype=np.int64) * DT_NS
    ts = t * 1e-9
    x = mean + amp * np.sin(omega * ts)
    v = amp * omega * np.cos(omega * ts)
    return t, x, v, 0.1 * x + 0.05 * v


def rrd_verify(*paths):
    env = dict(os.environ, CI='1')            # CI set: the rerun CLI prints no analytics banner
    cli = os.path.join(os.path.dirname(sys.executable), 'rerun')
    return subprocess.run([cli, 'rrd', 'verify', *map(str, paths)], env=env,
                          capture_output=True, text=True, timeout=60)


def assert_states(path, t, wall, x, v, u):
    """Assert that the .rrd holds x, x' and u exactly, on both timelines."""
    for entity, expected in (('/gear/x', x), ('/gear/v', v), ('/gear/u', u)):
        sim, w, values = read_scalars(path, entity)
        np.testing.assert_array_equal(sim, t)
        np.testing.assert_array_equal(w, wall)
        np.testing.assert_array_equal(values, expected)


def test_batched_samples_read_back_exactly(tmp_path):
    path = tmp_path / 'batched.rrd'
    rec = open_recording(save=path, recording_id='batched')
    sink = RerunSink(rec)
    t, x, v, u = signal(3000)
    wall = WALL0 + 3 * t + 17
    sink.log_samples(t[:1000], x[:1000], v[:1000], u[:1000], wall[:1000])
    sink.log_samples(t[1000:], x[1000:], v[1000:], u[1000:], wall[1000:])
    close_recording(rec)
    assert_states(path, t, wall, x, v, u)
    assert RrdReader(path).blueprints(), 'the default blueprint is in the file'
    result = rrd_verify(path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Welcome to Rerun' not in result.stdout + result.stderr


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_per_message_path_flushes_by_count_and_by_time(tmp_path):
    path = tmp_path / 'live.rrd'
    rec = open_recording(save=path, recording_id='live')
    clock = FakeClock()
    sink = RerunSink(rec, batch_size=100, flush_interval_s=0.05, clock=clock)
    t, x, v, u = signal(450)
    wall = WALL0 + t
    for i in range(99):
        sink.add_sample(int(t[i]), x[i], v[i], u[i], int(wall[i]))
    assert sink.pending == 99 and sink.samples == 0       # neither full nor due yet
    sink.add_sample(int(t[99]), x[99], v[99], u[99], int(wall[99]))
    assert sink.pending == 0 and sink.samples == 100      # full batch
    for i in range(100, 130):
        sink.add_sample(int(t[i]), x[i], v[i], u[i], int(wall[i]))
    assert not sink.flush_if_due() and sink.pending == 30
    clock.now += 0.05
    assert sink.flush_if_due() and sink.samples == 130    # bounded latency
    for i in range(130, 450):
        sink.add_sample(int(t[i]), x[i], v[i], u[i], int(wall[i]))
        sink.add_force(int(t[i]), -u[i], int(wall[i]) + 5)
    sink.flush()
    assert sink.pending == 0
    close_recording(rec)
    assert_states(path, t, wall, x, v, u)
    sim, w, values = read_scalars(path, '/gear/u_cmd')
    np.testing.assert_array_equal(sim, t[130:])
    np.testing.assert_array_equal(w, wall[130:] + 5)
    np.testing.assert_array_equal(values, -u[130:])
    assert rrd_verify(path).returncode == 0


def test_phase_window_and_measured_amplitude(tmp_path):
    path = tmp_path / 'phase.rrd'
    rec = open_recording(save=path, recording_id='phase')
    plant = PlantParams(sigma=0.05)
    sink = RerunSink(rec, plant, phase_periods=2.0, phase_points=100_000)
    period = plant.forcing_period
    t, x, v, u = signal(int(8 * period / 0.01), amp=0.7, omega=plant.omega)
    sink.log_samples(t, x, v, u, WALL0 + t)
    close_recording(rec)
    sim, _, strips = read_entity(path, '/phase/trajectory', 'LineStrips2D:strips')
    assert len(sim) == sink.updates >= 6
    # One update per forcing period of sim time, each the last two periods, newest point last.
    np.testing.assert_array_equal(sim // int(period * NS) - sim[0] // int(period * NS),
                                  np.arange(len(sim)))
    k = int(np.searchsorted(t, sim[-1]))
    inside = (t > t[k] - 2.0 * period * NS) & (t <= t[k])
    points = np.array(strips[-1][0])
    np.testing.assert_array_equal(
        points, np.column_stack((x[inside], v[inside])).astype(np.float32))
    sim_a, _, amps = read_scalars(path, '/gear/amplitude')
    assert len(amps) >= 5
    np.testing.assert_allclose(amps, 0.7, atol=2e-3)      # sampled sine: peaks within dt
    _, _, measured = read_entity(path, '/response/measured', 'Points2D:positions')
    np.testing.assert_allclose(np.array([m[0] for m in measured]),
                               np.column_stack((np.full(len(amps), 0.05), amps)), rtol=1e-6)


def test_live_phase_updates_at_most_once_per_batch():
    rec = FakeRec()
    sink = RerunSink(rec, phase_interval_s=0.1, phase_max_per_batch=1)
    t, x, v, u = signal(1000)                       # 10 s of sim time: 100 boundaries
    for lo in range(0, 1000, 250):
        sink.log_samples(t[lo:lo + 250], x[lo:lo + 250], v[lo:lo + 250], u[lo:lo + 250])
    assert sink.updates == 4
    assert sum(c[:2] == ('send_columns', 'phase/trajectory') for c in rec.calls) == 4


def test_parameter_change_relogs_curve_marker_and_text(tmp_path):
    path = tmp_path / 'params.rrd'
    rec = open_recording(save=path, recording_id='params')
    sink = RerunSink(rec)
    t, x, v, u = signal(2000)
    for i in range(1000):
        sink.add_sample(int(t[i]), x[i], v[i], u[i], int(WALL0 + t[i]))
    assert sink.update_params({'g1': 0.25, 'tau_d_T': 0.25, 'use_sim_time': False},
                              source='/gear_controller')
    assert not sink.update_params({'g1': 0.25})               # no change: nothing logged
    assert not sink.update_params({'g2': 5.0}, source='/bad')  # out of bounds: rejected
    assert sink.ctrl == ControllerParams(g1=0.25, tau_d_T=0.25)
    sink.log_samples(t[1000:], x[1000:], v[1000:], u[1000:], WALL0 + t[1000:])
    close_recording(rec)
    sim, _, texts = read_entity(path, '/events', 'TextLog:text')
    np.testing.assert_array_equal(sim, [t[0], t[1000]])
    assert texts[0][0].startswith('initial parameters')
    assert 'g1 0.1 -> 0.25' in texts[1][0] and 'tau_d_T' in texts[1][0]
    assert 'ignored g2=5.0' in texts[1][0]
    _, _, levels = read_entity(path, '/events', 'TextLog:level')
    assert levels[1] == ['WARN']
    sim, _, marks = read_scalars(path, '/gear/param_marks')
    np.testing.assert_array_equal(sim, [t[0], t[1000]])
    np.testing.assert_array_equal(marks, [x[0], x[1000]])
    sim, _, curves = read_entity(path, '/response/analytic', 'LineStrips2D:strips')
    np.testing.assert_array_equal(sim, [t[0], t[1000]])
    grid = sink._sigma_grid()
    for logged, ctrl in zip(curves, (ControllerParams(), sink.ctrl)):
        strips, _ = analytic_strips(sink.plant, ctrl, grid)
        assert len(logged) == len(strips)
        for got, want in zip(logged, strips):
            np.testing.assert_array_equal(np.array(got), want.astype(np.float32))
    assert not np.array_equal(np.array(curves[0][0]), np.array(curves[1][0]))


def test_analytic_strips_split_stable_and_unstable_branches():
    plant = PlantParams(eta=0.05)                   # light damping: three roots near the peak
    ctrl = ControllerParams(g1=0.0, g2=0.0, enabled=False)
    sigma = np.linspace(-0.4, 0.4, 801)
    strips, stable = analytic_strips(plant, ctrl, sigma)
    r = multiple_scales.response(plant, ctrl, sigma)
    assert any(stable) and not all(stable)
    on_branch = {(s, a): ok for s, row_a, row_ok in zip(r.sigma, r.amplitude, r.stable)
                 for a, ok in zip(row_a, row_ok) if np.isfinite(a)}
    for strip, is_stable in zip(strips, stable):
        assert all(on_branch[(s, a)] == is_stable for s, a in strip)
    assert sum(len(s) for s in strips) >= 0.95 * len(on_branch)    # only cut points dropped


class FakeRec:
    """Records the calls the sink makes."""

    def __init__(self):
        self.calls = []

    def log(self, entity, data, static=False):
        self.calls.append(('log', entity, type(data).__name__, static))

    def send_columns(self, entity, indexes, columns):
        self.calls.append(('send_columns', entity, [i.timeline_name() for i in indexes]))

    def set_time(self, timeline, **kwargs):
        self.calls.append(('set_time', timeline, sorted(kwargs)))


def test_sink_batches_calls_into_columns():
    rec = FakeRec()
    sink = RerunSink(rec, batch_size=50, flush_interval_s=1e9, phase_interval_s=1e6)
    static = [c for c in rec.calls if c[0] == 'log']
    assert {c[1] for c in static} >= {'gear/x', 'gear/v', 'gear/u', 'phase'}
    assert all(c[3] for c in static)
    rec.calls.clear()
    t, x, v, u = signal(100)
    for i in range(100):
        sink.add_sample(int(t[i]), x[i], v[i], u[i])
    sends = [c for c in rec.calls if c[0] == 'send_columns']
    assert [c[1] for c in sends] == ['gear/x', 'gear/v', 'gear/u'] * 2
    assert all(c[2] == ['sim_time', 'wall_time'] for c in sends)
    assert ('set_time', 'sim_time', ['duration']) in rec.calls    # initial parameters
    for entity, kind in (('events', 'TextLog'), ('gear/param_marks', 'Scalars'),
                         ('response', 'Transform3D'), ('response/analytic', 'LineStrips2D')):
        assert ('log', entity, kind, False) in rec.calls


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _rows(path, entity):
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')                    # the receiver's file has no footer yet
        try:
            return sum(c.num_rows for c in RrdReader(path).stream()
                       if c.entity_path == entity and not c.is_static)
        except (RuntimeError, ValueError, OSError):
            return 0


def test_connect_mode_streams_to_a_grpc_receiver(tmp_path):
    import rerun_cli
    port, got = _free_port(), tmp_path / 'received.rrd'
    binary = os.path.join(os.path.dirname(rerun_cli.__file__), 'rerun')   # not the wrapper
    receiver = subprocess.Popen([binary, '--bind', '127.0.0.1', '--port', str(port),
                                 '--save', str(got)], env=dict(os.environ, CI='1'),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30.0
        while True:
            assert receiver.poll() is None and time.monotonic() < deadline, 'no receiver'
            try:
                socket.create_connection(('127.0.0.1', port), timeout=0.5).close()
                break
            except OSError:
                time.sleep(0.05)
        rec = open_recording(connect=f'rerun+http://127.0.0.1:{port}/proxy',
                             recording_id='connect')
        sink = RerunSink(rec)
        t, x, v, u = signal(500)
        sink.log_samples(t, x, v, u, WALL0 + t)
        close_recording(rec)
        while _rows(got, '/gear/x') < 500:
            assert time.monotonic() < deadline, 'the receiver did not get the samples'
            time.sleep(0.1)
    finally:
        receiver.terminate()
        receiver.wait(timeout=30)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        sim, wall, values = read_scalars(got, '/gear/x')
    np.testing.assert_array_equal(sim, t)
    np.testing.assert_array_equal(wall, WALL0 + t)
    np.testing.assert_array_equal(values, x)


def test_open_recording_rejects_bad_sinks(tmp_path):
    with pytest.raises(ValueError, match='choose a sink'):
        open_recording()
    with pytest.raises(ValueError, match='scheme'):
        open_recording(connect='http://127.0.0.1:9876')


def test_parameter_event_values_from_dicts():
    event = {'node': '/gear_plant', 'deleted_parameters': [],
             'new_parameters': [{'name': 'sigma', 'value': {'type': 3, 'double_value': 0.1}}],
             'changed_parameters': [{'name': 'enabled', 'value': {'type': 1, 'bool_value': False}},
                                    {'name': 'blob', 'value': {'type': 5}}]}
    assert parameter_event_values(event) == ('/gear_plant', {'sigma': 0.1, 'enabled': False})


# --- gear-ros to-rerun -------------------------------------------------------------------------

def _joint_state(t_ns, position=(), velocity=(), effort=()):
    return {'header': {'stamp': {'sec': int(t_ns // NS), 'nanosec': int(t_ns % NS)},
                       'frame_id': ''},
            'name': [topics.JOINT_NAME], 'position': list(position),
            'velocity': list(velocity), 'effort': list(effort)}


def _event(node, changed, new=()):
    def param(name, value):
        kind, field = {bool: (1, 'bool_value'), float: (3, 'double_value')}[type(value)]
        return {'name': name, 'value': {'type': kind, field: value}}
    return {'stamp': {'sec': 0, 'nanosec': 0}, 'node': node, 'deleted_parameters': [],
            'new_parameters': [param(*p) for p in new],
            'changed_parameters': [param(*p) for p in changed]}


@pytest.fixture
def run_mcap(tmp_path):
    """Write a 2000-sample run: state, commanded force, parameter events; 7 has no effort."""
    path = tmp_path / 'run.mcap'
    t, x, v, u = signal(2000, t0_ns=5 * NS + 3)
    log = WALL0 + np.arange(2000, dtype=np.int64) * 20_000_011
    with bag_io.Ros2McapWriter(path, chunk_seconds=3.0) as w:
        w.add_topic(topics.STATE, to_rerun.JOINT_STATE)
        w.add_topic(topics.FEEDBACK_FORCE, to_rerun.JOINT_STATE)
        w.add_topic(topics.PARAMETER_EVENTS, 'rcl_interfaces/msg/ParameterEvent')
        w.write(topics.PARAMETER_EVENTS, _event('/gear_plant', [], new=[('sigma', 0.02)]),
                int(log[0]) - 1)
        for i in range(2000):
            if i == 1200:
                w.write(topics.PARAMETER_EVENTS,
                        _event('/gear_controller', [('g1', 0.3), ('enabled', True)]),
                        int(log[i]) - 1)
            w.write(topics.STATE, _joint_state(t[i], [x[i]], [v[i]], [] if i == 7 else [u[i]]),
                    int(log[i]))
            w.write(topics.FEEDBACK_FORCE, _joint_state(t[i] + 1, effort=[-u[i]]), int(log[i]) + 5)
    applied = u.copy()
    applied[7] = np.nan
    return path, t, log, x, v, applied, -u


def test_readers_agree(run_mcap):
    path, t, log, x, v, u, _ = run_mcap
    fast = to_rerun.read_run(path, 'rerun')
    ref = to_rerun.read_run(path, 'mcap_ros2')
    for name in ('state_t', 'state_wall', 'x', 'v', 'u', 'force_t', 'force_wall', 'u_cmd'):
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(fast.state_t, t)
    np.testing.assert_array_equal(fast.state_wall, log)
    np.testing.assert_array_equal(fast.u, u)
    assert fast.changes == ref.changes == [
        (int(log[0]) - 1, '/gear_plant', {'sigma': 0.02}),
        (int(log[1200]) - 1, '/gear_controller', {'g1': 0.3, 'enabled': True})]


def test_to_rerun_writes_exact_values(run_mcap, tmp_path, capsys):
    path, t, log, x, v, u, u_cmd = run_mcap
    out = tmp_path / 'run.rrd'
    assert cli_main(['to-rerun', str(path), '-o', str(out)]) == 0
    assert '2000 state samples' in capsys.readouterr().out
    assert_states(out, t, log, x, v, u)
    sim, wall, values = read_scalars(out, '/gear/u_cmd')
    np.testing.assert_array_equal(sim, t + 1)
    np.testing.assert_array_equal(wall, log + 5)
    np.testing.assert_array_equal(values, u_cmd)
    sim, _, texts = read_entity(out, '/events', 'TextLog:text')
    np.testing.assert_array_equal(sim, [t[0], t[1200]])
    assert 'sigma 0.0 -> 0.02' in texts[0][0] and 'g1 0.1 -> 0.3' in texts[1][0]
    sim, _, _ = read_entity(out, '/response/analytic', 'LineStrips2D:strips')
    np.testing.assert_array_equal(sim, [t[0], t[1200]])
    assert rrd_verify(out).returncode == 0


@pytest.mark.parametrize('make, message', [
    (lambda d: d / 'missing.mcap', 'no such file'),
    (lambda d: (d / 'text.mcap').write_text('hello') and d / 'text.mcap', 'not an MCAP file'),
    (lambda d: d, 'is a directory'),
])
def test_to_rerun_bad_input_exits_2(tmp_path, capsys, make, message):
    src = make(tmp_path)
    with pytest.raises(SystemExit) as exc:
        cli_main(['to-rerun', str(src), '-o', str(tmp_path / 'out.rrd')])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('gear-ros to-rerun: error:') and message in err
    assert '\n' not in err


def test_to_rerun_bad_output_and_topics_exit_2(run_mcap, tmp_path, capsys):
    path = run_mcap[0]
    other = tmp_path / 'other.mcap'
    with bag_io.Ros2McapWriter(other) as w:
        w.add_topic(topics.CLOCK, 'rosgraph_msgs/msg/Clock')
        w.write(topics.CLOCK, {'clock': {'sec': 1, 'nanosec': 0}}, WALL0)
    truncated = tmp_path / 'cut.mcap'
    truncated.write_bytes(path.read_bytes()[:5000])
    cases = [([str(path), '-o', str(tmp_path / 'x.txt')], 'must end in .rrd'),
             ([str(path), '-o', str(tmp_path / 'no' / 'x.rrd')], 'does not exist'),
             ([str(other)], f'no {topics.STATE} messages'),
             ([str(truncated)], 'unfinished MCAP'),
             ([str(path), '--phase-interval', '0'], 'must be > 0'),
             ([str(path), '--scenario', 'nosuch'], 'unknown scenario')]
    for argv, message in cases:
        with pytest.raises(SystemExit) as exc:
            cli_main(['to-rerun', *argv])
        assert exc.value.code == 2, argv
        err = capsys.readouterr().err.strip()
        assert message in err and '\n' not in err, (argv, err)
