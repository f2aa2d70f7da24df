"""MCAP writing, reading, recovery and the bag CLI verbs, without a ROS graph."""
import io
import json
import math
from pathlib import Path

from gear_ros.cli import main as cli_main
from gear_ros.io import bag_io
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory
import pytest
from rosbags.highlevel import AnyReader
from support import complete_chunk_messages

JS = 'sensor_msgs/msg/JointState'
F64 = 'std_msgs/msg/Float64'
CLOCK = 'rosgraph_msgs/msg/Clock'
PEV = 'rcl_interfaces/msg/ParameterEvent'
DIAG = 'diagnostic_msgs/msg/DiagnosticArray'
T0 = 1_700_000_000_000_000_000


def _joint(i):
    return {'header': {'stamp': {'sec': i, 'nanosec': 1000 * i}, 'frame_id': 'g'},
            'name': ['gear_mesh'], 'position': [0.5 * i], 'velocity': [-1.0 * i],
            'effort': [0.25 * i]}


def _param_event(node, name, value, kind='changed', t_ns=0):
    entry = {'name': name, 'value': {'type': 3, 'double_value': value}}
    return {'stamp': {'sec': t_ns // 10**9, 'nanosec': t_ns % 10**9}, 'node': node,
            'new_parameters': [entry] if kind == 'new' else [],
            'changed_parameters': [entry] if kind == 'changed' else [],
            'deleted_parameters': []}


def _rosbags_read(path):
    out = {}
    with AnyReader([Path(path)]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def _mcap_read(path):
    out = {}
    with open(path, 'rb') as f:
        for schema, channel, message, obj in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, obj))
    return out


@pytest.fixture(scope='module')
def rclpy_msgs():
    pytest.importorskip('rclpy')
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    return serialize_message, JointState, Clock


def test_schema_text_is_rosbag2_full_text():
    text = bag_io.msgdef_text(JS)
    root = bag_io.interface_file(JS).read_text()
    sep = '\n' + '=' * 80 + '\nMSG: '
    assert text.startswith(root)
    parts = text[len(root):].split(sep)
    assert parts[0] == ''
    names = [p.split('\n', 1)[0] for p in parts[1:]]
    assert names == ['std_msgs/Header', 'builtin_interfaces/Time']     # depth first, as written
    assert parts[1].split('\n', 1)[1] == bag_io.interface_file('std_msgs/msg/Header').read_text()
    assert bag_io.type_hash(JS).startswith('RIHS01_') and len(bag_io.type_hash(JS)) == 71
    with pytest.raises(FileNotFoundError):
        bag_io.msgdef_text('no_such_pkg/msg/Nope')


def test_round_trip_raw_cdr_and_dicts(tmp_path, rclpy_msgs):
    serialize_message, JointState, Clock = rclpy_msgs
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    path = tmp_path / 'rt.mcap'
    sent = {'/gear/state': [], '/gear/transmission_error': [], '/clock': [],
            '/parameter_events': [], '/diagnostics': []}
    with bag_io.Ros2McapWriter(path, chunk_seconds=0.25) as w:
        w.add_topic('/gear/state', JS)
        w.add_topic('/gear/transmission_error', F64)
        w.add_topic('/clock', CLOCK, [bag_io.qos_profile(reliability='best_effort', depth=1)])
        w.add_topic('/parameter_events', PEV)
        w.add_topic('/diagnostics', DIAG)
        for i in range(120):
            t = T0 + i * 10_000_000
            d = _joint(i)
            msg = JointState(name=d['name'], position=d['position'], velocity=d['velocity'],
                             effort=d['effort'])
            msg.header.stamp.sec, msg.header.stamp.nanosec = i, 1000 * i
            msg.header.frame_id = 'g'
            w.write('/gear/state', serialize_message(msg), t)            # raw CDR (rclpy)
            w.write('/gear/transmission_error', {'data': 0.5 * i}, t)    # dict
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = i // 10, (i % 10) * 100_000_000
            w.write('/clock', serialize_message(clock), t)
            sent['/gear/state'].append(0.5 * i)
            sent['/gear/transmission_error'].append(0.5 * i)
            sent['/clock'].append((i // 10, (i % 10) * 100_000_000))
            if i % 40 == 0:
                w.write('/parameter_events', _param_event('/gear_plant', 'sigma', 0.01 * i), t)
                status = DiagnosticStatus(level=DiagnosticStatus.WARN, name='plant',
                                          message=f'm{i}', values=[KeyValue(key='k',
                                                                            value=str(i))])
                w.write('/diagnostics', DiagnosticArray(status=[status]), t)  # rclpy object
                sent['/parameter_events'].append(0.01 * i)
                sent['/diagnostics'].append(f'm{i}')
    for read in (_mcap_read, _rosbags_read):
        got = read(path)
        assert {k: len(v) for k, v in got.items()} == {k: len(v) for k, v in sent.items()}
        assert [m.position[0] for _, m in got['/gear/state']] == sent['/gear/state']
        assert [m.velocity[0] for _, m in got['/gear/state']] == [-2 * v for v in
                                                                  sent['/gear/state']]
        assert [m.header.frame_id for _, m in got['/gear/state']] == ['g'] * 120
        assert [m.data for _, m in got['/gear/transmission_error']] == sent[
            '/gear/transmission_error']
        assert [(m.clock.sec, m.clock.nanosec) for _, m in got['/clock']] == sent['/clock']
        assert [m.changed_parameters[0].value.double_value
                for _, m in got['/parameter_events']] == sent['/parameter_events']
        assert [m.status[0].message for _, m in got['/diagnostics']] == sent['/diagnostics']
        assert [m.status[0].level for _, m in got['/diagnostics']] == [1] * 3
        times = [t for v in got.values() for t, _ in v]
        assert min(times) == T0 and max(times) == T0 + 119 * 10_000_000
    with open(path, 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
    assert {s.name for s in summary.schemas.values()} == {JS, F64, CLOCK, PEV, DIAG}
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
    assert not any(m.name == 'rosbag2' for m in summary.metadata_indexes)
    for ch in summary.channels.values():
        assert ch.message_encoding == 'cdr'
        assert ch.metadata['topic_type_hash'] == bag_io.type_hash(
            summary.schemas[ch.schema_id].name)
        qos = bag_io.parse_offered_qos_profiles(ch.metadata['offered_qos_profiles'])
        assert qos[0]['reliability'] == ('best_effort' if ch.topic == '/clock' else 'reliable')
    assert len(summary.chunk_indexes) >= 4                     # 1.19 s at <= 0.25 s per chunk
    for ci in summary.chunk_indexes:
        assert ci.message_end_time - ci.message_start_time <= 250_000_000
        assert ci.message_index_offsets                          # message indexes written
    with AnyReader([path]) as reader:
        conn = next(c for c in reader.connections if c.topic == '/clock')
        assert conn.ext.offered_qos_profiles[0].depth == 1


def test_bytesio_round_trip_and_describe():
    buf = io.BytesIO()
    w = bag_io.Ros2McapWriter(buf)
    w.add_topic('/x', F64)
    for i in range(5):
        w.write('/x', {'data': float(i)}, T0 + i)
    w.close()
    w.close()                                                  # idempotent
    buf.seek(0)
    got = [obj.data for _, _, _, obj in make_reader(
        buf, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert got == [0.0, 1.0, 2.0, 3.0, 4.0]
    with pytest.raises(ValueError):
        w.write('/x', {'data': 1.0}, T0)


def test_describe_and_iterators(tmp_path):
    path = tmp_path / 'd.mcap'
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic('/a', F64)
        w.add_topic('/b', JS)
        w.add_topic('/unused', F64)
        for i in range(10):
            w.write('/a', {'data': float(i)}, T0 + i * 1000, publish_time_ns=T0 - 5)
        w.write('/b', _joint(3), T0 + 20_000)
    s = bag_io.describe(path)
    assert (s.start_ns, s.end_ns, s.duration_ns, s.message_count) == (T0, T0 + 20_000, 20_000, 11)
    assert s.topics == [('/a', F64, 10, 'cdr'), ('/b', JS, 1, 'cdr'), ('/unused', F64, 0, 'cdr')]
    assert s.size_bytes == path.stat().st_size and s.profile == 'ros2'
    msgs = list(bag_io.iter_messages(path, topics=['/a'], start_ns=T0 + 5000))
    assert [m.message.data for m in msgs] == [5.0, 6.0, 7.0, 8.0, 9.0]
    assert msgs[0].publish_time_ns == T0 - 5 and msgs[0].type == F64
    raw = list(bag_io.iter_raw(path, topics=['/b']))
    assert len(raw) == 1 and raw[0].schema_encoding == 'ros2msg'
    assert raw[0].data == bag_io.Ros2McapWriter(io.BytesIO()).encode(JS, _joint(3))
    assert json.loads(json.dumps(s.to_dict()))['topics'][0]['name'] == '/a'


def test_log_time_is_clamped_never_decreasing(tmp_path):
    path = tmp_path / 'c.mcap'
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic('/a', F64)
        assert w.write('/a', {'data': 1.0}, T0 + 50) == T0 + 50
        assert w.write('/a', {'data': 2.0}, T0 + 10, publish_time_ns=T0 + 10) == T0 + 50
        w.write('/a', {'data': 3.0}, T0 + 60)
        assert w.clamped == 1
    msgs = list(bag_io.iter_messages(path))
    assert [m.log_time_ns for m in msgs] == [T0 + 50, T0 + 50, T0 + 60]
    assert [m.message.data for m in msgs] == [1.0, 2.0, 3.0]
    assert msgs[1].publish_time_ns == T0 + 10


def test_chunks_closed_by_time_are_on_disk_before_close(tmp_path):
    path = tmp_path / 'live.mcap'
    w = bag_io.Ros2McapWriter(path, chunk_seconds=1.0)
    w.add_topic('/a', F64)
    for i in range(25):                                        # 2.4 s of log time
        w.write('/a', {'data': float(i)}, T0 + i * 100_000_000)
    # chunks [0, 1.0] and [1.1, 2.1] s are closed; 2.2 .. 2.4 s still open
    data = path.read_bytes()
    assert complete_chunk_messages(data) == 22
    assert not w.maybe_flush(T0 + 2_500_000_000)               # open chunk began at 2.2 s
    assert w.maybe_flush(T0 + 3_200_000_000)
    assert complete_chunk_messages(path.read_bytes()) == 25
    w.close()
    assert bag_io.describe(path).chunk_count == 3


def _write_many(path, n=400, chunk_size=3000):
    with bag_io.Ros2McapWriter(path, chunk_seconds=0.2, chunk_size=chunk_size) as w:
        w.add_topic('/gear/state', JS)
        w.add_topic('/gear/transmission_error', F64)
        for i in range(n):
            t = T0 + i * 10_000_000
            w.write('/gear/state', _joint(i), t)
            w.write('/gear/transmission_error', {'data': float(i)}, t)


def test_recover_any_truncation(tmp_path):
    full = tmp_path / 'full.mcap'
    _write_many(full)
    data = full.read_bytes()
    cuts = sorted(set(range(62, len(data), len(data) // 70)) | {len(data) - 1, len(data) - 30})
    assert len(cuts) > 50
    src, dst = tmp_path / 'cut.mcap', tmp_path / 'fixed.mcap'
    kept_counts = []
    for cut in cuts:
        src.write_bytes(data[:cut])
        dst.unlink(missing_ok=True)
        report = bag_io.recover(src, dst)
        expected = complete_chunk_messages(data[:cut])
        assert report.messages_kept == expected, cut
        assert not report.source_finished
        summary = bag_io.describe(dst)                          # a finished, valid file
        assert summary.message_count == expected
        values = [m.message.data for m in bag_io.iter_messages(
            dst, topics=['/gear/transmission_error'])]
        assert values == [float(i) for i in range(len(values))]  # a prefix, in order
        kept_counts.append(expected)
    assert kept_counts == sorted(kept_counts) and kept_counts[-1] == 800
    got = _rosbags_read(dst)                                     # independent reader
    assert len(got['/gear/state']) == 400
    dst.unlink()
    report = bag_io.recover(full, dst)
    assert report.source_finished and report.messages_kept == 800
    assert report.chunks_kept == bag_io.describe(full).chunk_count


def test_recover_errors(tmp_path):
    full = tmp_path / 'full.mcap'
    _write_many(full, n=20)
    dst = tmp_path / 'out.mcap'
    dst.write_bytes(b'x')
    with pytest.raises(bag_io.BagError, match='exists'):
        bag_io.recover(full, dst)
    with pytest.raises(bag_io.BagError, match='must not be the input'):
        bag_io.recover(full, full, overwrite=True)
    with pytest.raises(bag_io.BagError, match='no such file'):
        bag_io.recover(tmp_path / 'none.mcap', tmp_path / 'o2.mcap')
    (tmp_path / 'text.mcap').write_text('hello world, not a bag')
    with pytest.raises(bag_io.BagError, match='not an MCAP'):
        bag_io.recover(tmp_path / 'text.mcap', tmp_path / 'o3.mcap')
    (tmp_path / 'head.mcap').write_bytes(full.read_bytes()[:12])
    with pytest.raises(bag_io.BagError, match='too short'):
        bag_io.recover(tmp_path / 'head.mcap', tmp_path / 'o4.mcap')
    assert not (tmp_path / 'o4.mcap').exists()


def _bad_files(tmp_path):
    full = tmp_path / 'full.mcap'
    _write_many(full, n=50)
    (tmp_path / 'cut.mcap').write_bytes(full.read_bytes()[:-40])
    (tmp_path / 'text.mcap').write_text('not a bag\n')
    (tmp_path / 'empty.mcap').write_bytes(b'')
    (tmp_path / 'dir.mcap').mkdir()
    with open(tmp_path / 'plain.mcap', 'wb') as f:
        w = Writer(f)
        w.start(profile='', library='test')
        w.finish()
    return {'missing.mcap': 'no such file', 'cut.mcap': 'unfinished MCAP',
            'text.mcap': 'not an MCAP file', 'empty.mcap': 'not an MCAP file',
            'dir.mcap': 'is a directory', 'plain.mcap': "profile is ''"}


def test_bag_errors_are_one_line(tmp_path):
    for name, text in _bad_files(tmp_path).items():
        path = tmp_path / name
        for call in (bag_io.describe, bag_io.parameter_timeline,
                     lambda p: list(bag_io.iter_messages(p))):
            with pytest.raises(bag_io.BagError) as err:
                call(path)
            msg = str(err.value)
            assert text in msg and str(path) in msg and '\n' not in msg, msg


@pytest.mark.parametrize('verb', ['inspect', 'analyze', 'replay'])
def test_cli_bad_files_exit_2(tmp_path, capsys, verb):
    for name, text in _bad_files(tmp_path).items():
        with pytest.raises(SystemExit) as exc:
            cli_main([verb, str(tmp_path / name)])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and text in err and 'Traceback' not in err, err
        assert err.startswith(f'gear-ros {verb}: error: ')


def test_cli_recover_and_inspect(tmp_path, capsys):
    full = tmp_path / 'full.mcap'
    _write_many(full, n=100)
    cut = tmp_path / 'cut.mcap'
    data = full.read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    fixed = tmp_path / 'fixed.mcap'
    assert cli_main(['recover', str(cut), str(fixed)]) == 0
    out = capsys.readouterr().out
    n = complete_chunk_messages(data[:len(data) // 2])
    assert f'{n} messages' in out and 'unfinished' in out
    assert cli_main(['inspect', '--json', str(fixed)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info['message_count'] == n
    assert {t['name'] for t in info['topics']} == {'/gear/state', '/gear/transmission_error'}
    with pytest.raises(SystemExit) as exc:
        cli_main(['recover', str(cut), str(fixed)])               # exists
    assert exc.value.code == 2 and 'exists' in capsys.readouterr().err


def _gear_run(path, segments, dt=0.05, node='/gear_plant', sigma=None):
    """Write /gear/state x = 0.3 + A sin(w t) per (t_end, A, param) segment, with events."""
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic('/gear/state', JS)
        w.add_topic('/parameter_events', PEV)
        w.write('/parameter_events', _param_event(node, 'g1', 0.0, kind='new'), T0)
        omega = math.sqrt(0.463) + (sigma or 0.0)
        if sigma is not None:
            w.write('/parameter_events', _param_event(node, 'sigma', sigma, kind='new'), T0)
        k, t_start = 0, 0.0
        for t_end, amp, change in segments:
            if change is not None:
                w.write('/parameter_events', _param_event(node, *change), T0 + k * 10**6)
            while k * dt < t_end:
                t = k * dt
                ns = round(t * 1e9)
                msg = {'header': {'stamp': {'sec': ns // 10**9, 'nanosec': ns % 10**9}},
                       'name': ['gear_mesh'], 'position': [0.3 + amp * math.sin(omega * t)],
                       'velocity': [0.0], 'effort': [0.0]}
                w.write('/gear/state', msg, T0 + k * 10**6)        # log time: 1 ms per step
                k += 1
            t_start = t_end
    return t_start


def test_analyze_amplitude_before_after(tmp_path, capsys):
    path = tmp_path / 'run.mcap'
    _gear_run(path, [(150.0, 1.0, None), (300.0, 0.6, ('g1', 0.2))])
    assert cli_main(['analyze', '--json', str(path)]) == 0
    result = json.loads(capsys.readouterr().out)
    (change,) = result['changes']
    assert change['set'][0]['name'] == 'g1' and change['set'][0]['value'] == 0.2
    assert change['t'] == pytest.approx(150.0, abs=0.06)
    assert change['before'] == pytest.approx(1.0, rel=2e-3)
    assert change['after'] == pytest.approx(0.6, rel=2e-3)
    assert change['reduction_percent'] == pytest.approx(40.0, abs=0.3)
    period = 2 * math.pi / math.sqrt(0.463)
    assert result['segments'][0]['period'] == pytest.approx(period)
    starts = [w['t_start'] for w in result['windows']]
    assert starts == pytest.approx([3 * period * k for k in range(5)]
                                   + [150.0 + 3 * period * k for k in range(5)], abs=0.06)
    for win in result['windows']:
        assert win['t_end'] - win['t_start'] == pytest.approx(3 * period)
        assert win['amplitude'] == pytest.approx(1.0 if win['t_end'] <= 150 else 0.6, rel=3e-3)
        assert win['mean'] == pytest.approx(0.3, abs=3e-3)
    png = tmp_path / 'a.png'
    assert cli_main(['analyze', str(path), '--plot', str(png), '--periods', '2']) == 0
    out = capsys.readouterr().out
    assert '+40.0 % reduction' in out
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_analyze_uses_recorded_sigma_for_the_period(tmp_path, capsys):
    path = tmp_path / 'sig.mcap'
    _gear_run(path, [(200.0, 0.5, None)], sigma=0.2)
    assert cli_main(['analyze', '--json', str(path)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result['segments'][0]['plant']['sigma'] == 0.2
    assert result['segments'][0]['period'] == pytest.approx(
        2 * math.pi / (math.sqrt(0.463) + 0.2))
    assert result['segments'][0]['amplitude'] == pytest.approx(0.5, rel=2e-3)


def test_analyze_initial_values_from_options(tmp_path, capsys):
    path = tmp_path / 'opt.mcap'
    _gear_run(path, [(200.0, 0.5, None)], sigma=0.1)        # x oscillates at sigma = 0.1
    assert cli_main(['analyze', '--json', '--sigma', '0.3', str(path)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result['segments'][0]['plant']['sigma'] == 0.1    # the recorded event wins
    _gear_run(tmp_path / 'plain.mcap', [(200.0, 0.5, None)])
    assert cli_main(['analyze', '--json', '--sigma', '0.2', str(tmp_path / 'plain.mcap')]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result['segments'][0]['period'] == pytest.approx(
        2 * math.pi / (math.sqrt(0.463) + 0.2))
    with pytest.raises(SystemExit) as exc:
        cli_main(['analyze', '--sigma', '-0.9', str(path)])
    assert exc.value.code == 2 and 'must be positive' in capsys.readouterr().err


def test_analyze_needs_state(tmp_path, capsys):
    path = tmp_path / 'nostate.mcap'
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic('/a', F64)
        w.write('/a', {'data': 1.0}, T0)
    with pytest.raises(SystemExit) as exc:
        cli_main(['analyze', str(path)])
    assert exc.value.code == 2 and 'no /gear/state' in capsys.readouterr().err


def test_parameter_timeline(tmp_path):
    path = tmp_path / 'p.mcap'
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic('/parameter_events', PEV)
        w.write('/parameter_events', _param_event('/gear_plant', 'sigma', 0.0, 'new', 5), T0)
        w.write('/parameter_events', _param_event('/gear_ctrl', 'g1', 0.2, 'changed', 7), T0 + 9)
        w.write('/parameter_events', {'node': '/gear_ctrl', 'deleted_parameters': [
            {'name': 'old'}]}, T0 + 10)
    changes = bag_io.parameter_timeline(path)
    assert [(c.log_time_ns, c.node, c.name, c.value, c.kind) for c in changes] == [
        (T0, '/gear_plant', 'sigma', 0.0, 'new'), (T0 + 9, '/gear_ctrl', 'g1', 0.2, 'changed'),
        (T0 + 10, '/gear_ctrl', 'old', None, 'deleted')]
    assert changes[1].stamp_ns == 7
