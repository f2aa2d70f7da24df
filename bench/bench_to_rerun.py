"""
Benchmark ``gear-ros to-rerun`` on a run of 1M JointState samples (target: under 2 s).

Writes the MCAP once (CDR built with numpy from one mcap_ros2-encoded template), then times
the conversion split into MCAP decode (``read_run``) and Rerun logging (``write_rrd``, up to
the finished file), for the fast reader and, on a slice, for the mcap_ros2 reference.
Usage: ``python bench/bench_to_rerun.py [--samples N] [--keep DIR]``.
"""
import argparse
from pathlib import Path
import sys
import tempfile
import time

from gear_ros import topics
from gear_ros.cli import to_rerun
from gear_ros.io import bag_io
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic
import numpy as np

DT_NS = 10_000_000                      # plant.dt = 0.01 s of sim time
BASE_NS = 1_700_000_000_000_000_000     # wall clock of the first sample


def _encoder(type_name):
    return serialize_dynamic(type_name, bag_io.msgdef_text(type_name))[type_name]


def _template():
    data = _encoder(to_rerun.JOINT_STATE)({
        'header': {'stamp': {'sec': 0, 'nanosec': 0}, 'frame_id': ''},
        'name': [topics.JOINT_NAME], 'position': [1.5], 'velocity': [2.5], 'effort': [3.5]})
    raw = np.frombuffer(data, np.uint8)
    offsets = [raw.tobytes().find(np.float64(v).tobytes()) for v in (1.5, 2.5, 3.5)]
    return raw, offsets


def write_mcap(path, n):
    """Write ``n`` /gear/state samples (plus two parameter events); return (x, v, u)."""
    raw, (ox, ov, ou) = _template()
    k = np.arange(n, dtype=np.int64)
    t = k * DT_NS
    w = 0.68
    x = 0.46 + np.sin(w * t * 1e-9)
    v = w * np.cos(w * t * 1e-9)
    u = 0.1 * x
    buf = np.tile(raw, (n, 1))
    buf[:, 4:8] = (t // 1_000_000_000).astype('<i4').view(np.uint8).reshape(n, 4)
    buf[:, 8:12] = (t % 1_000_000_000).astype('<u4').view(np.uint8).reshape(n, 4)
    for off, a in ((ox, x), (ov, v), (ou, u)):
        buf[:, off:off + 8] = a.astype('<f8').view(np.uint8).reshape(n, 8)
    data, size = buf.tobytes(), raw.size
    with open(path, 'wb') as f:
        writer = Writer(f, compression=CompressionType.NONE, chunk_size=1024 * 1024)
        writer.start(profile=bag_io.PROFILE, library='bench_to_rerun')
        channels = {}
        for topic, type_name in ((topics.STATE, to_rerun.JOINT_STATE),
                                 (topics.PARAMETER_EVENTS, 'rcl_interfaces/msg/ParameterEvent')):
            sid = writer.register_schema(name=type_name, encoding='ros2msg',
                                         data=bag_io.msgdef_text(type_name).encode())
            channels[topic] = writer.register_channel(topic, 'cdr', sid, {})
        encode_event = _encoder('rcl_interfaces/msg/ParameterEvent')
        add = writer.add_message
        cid = channels[topics.STATE]
        events = {n // 3: 0.2, 2 * n // 3: 0.3}
        for i in range(n):
            log = BASE_NS + i * DT_NS
            if i in events:
                event = encode_event({
                    'stamp': {'sec': 0, 'nanosec': 0}, 'node': '/gear_controller',
                    'new_parameters': [], 'deleted_parameters': [],
                    'changed_parameters': [{'name': 'g1',
                                            'value': {'type': 3, 'double_value': events[i]}}]})
                add(channels[topics.PARAMETER_EVENTS], log_time=log, publish_time=log,
                    sequence=0, data=event)
            add(cid, log_time=log, publish_time=log, sequence=0,
                data=data[i * size:(i + 1) * size])
        writer.finish()
    return x, v, u


def main(argv=None):
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=1_000_000)
    parser.add_argument('--reference-samples', type=int, default=50_000,
                        help='slice decoded with mcap_ros2 for the reference row')
    parser.add_argument('--keep', metavar='DIR', help='keep the files in DIR')
    opts = parser.parse_args(argv)
    tmp = tempfile.TemporaryDirectory()
    out_dir = Path(opts.keep or tmp.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    mcap, rrd = out_dir / 'bench.mcap', out_dir / 'bench.rrd'
    n = opts.samples

    t0 = time.perf_counter()
    x, v, u = write_mcap(mcap, n)
    t_write = time.perf_counter() - t0
    to_rerun.read_run(mcap)                     # warm-up: imports, first pyarrow conversions

    bag_io._VERIFIED.clear()                    # the check of the file is part of each run
    t0 = time.perf_counter()
    bag_io.verify(mcap)
    t_verify = time.perf_counter() - t0
    bag_io._VERIFIED.clear()
    t0 = time.perf_counter()
    data = to_rerun.read_run(mcap)
    t_decode = time.perf_counter() - t0
    assert np.array_equal(data.x, x) and np.array_equal(data.v, v) and np.array_equal(data.u, u)
    assert np.array_equal(data.state_t, np.arange(n, dtype=np.int64) * DT_NS)
    t0 = time.perf_counter()
    sink = to_rerun.write_rrd(data, rrd, recording_id='bench')
    t_log = time.perf_counter() - t0

    m = min(opts.reference_samples, n)
    ref = out_dir / 'bench_ref.mcap'
    write_mcap(ref, m)
    t0 = time.perf_counter()
    ref_data = to_rerun.read_run(ref, reader='mcap_ros2')
    t_ref = (time.perf_counter() - t0) * n / m
    assert np.array_equal(ref_data.x, x[:m])

    total = t_decode + t_log
    rows = [('write MCAP (numpy CDR + mcap Writer)', t_write),
            ('check: bag_io.verify (part of decode)', t_verify),
            ('decode: rerun McapReader (ros2_reflection)', t_decode),
            ('log: RerunSink send_columns + .rrd close', t_log),
            ('to-rerun total (decode + log)', total),
            (f'decode: mcap_ros2 reference (x{n // m} of {m})', t_ref)]
    print(f'to-rerun, {n} JointState samples, {sink.updates} phase updates, '
          f'{sink.changes} parameter changes logged; .rrd {rrd.stat().st_size / 1e6:.1f} MB, '
          f'.mcap {mcap.stat().st_size / 1e6:.1f} MB')
    print(f'| {"stage":<46} | {"s":>7} | {"M samples/s":>11} | {"x total":>7} |')
    print(f'|{"-" * 48}|{"-" * 9}|{"-" * 13}|{"-" * 9}|')
    for name, seconds in rows:
        print(f'| {name:<46} | {seconds:7.3f} | {n / seconds / 1e6:11.2f} | '
              f'{seconds / total:7.2f} |')
    print(f'target < 2 s: {"met" if total < 2.0 else "NOT met"} ({total:.2f} s)')
    tmp.cleanup()
    return 0


if __name__ == '__main__':
    sys.exit(main())
