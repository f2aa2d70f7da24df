"""
``gear-ros to-rerun RUN.mcap -o RUN.rrd``: offline conversion, same layout as the live bridge.

Reading: by default through Rerun's own MCAP reader (``rerun.chunk.McapReader``, decoder
``ros2_reflection``: the complete CDR decode in Rust, handed over as Arrow arrays), about 30x
faster than decoding message by message with mcap_ros2 (``--reader mcap_ros2``, through
:mod:`gear_ros.io.bag_io`; see ``bench/bench_to_rerun.py``), which stays as the reference the
tests compare against. JointState values are element 0 of each array (NaN when empty); a
state's measured joint (``gear_mesh/measured``: position, velocity) and actuator joint
(``gear_mesh/actuator``: effort) are read where the state names them, else NaN (an older plant).
``--units`` (or ``--face-width-mm``) adds every series in physical units (um, mm/s, N).
Logging: one ``send_columns`` per entity and segment; segments are cut at parameter changes
and at the controller's ``/diagnostics``, which place its setting on the stability chart as
the live bridge does (:meth:`gear_ros.io.rerun_sink.RerunSink.set_operating_point`, after the
samples logged before it; ``--stability-plane``): the chart is computed with the ``d1`` and
``f0`` the controller judged with and the other parameters ``--scenario`` and the recording's
``/parameter_events`` set, the point labelled with the rightmost root and verdict the
controller reported.
"""
from dataclasses import dataclass, field
import os
from pathlib import Path
import re
import sys
from typing import List, Tuple

from gear_ros import topics
from gear_ros.cli import UsageError
from gear_ros.cli._common import add_units_arguments, units_from_args
from gear_ros.io import bag_io
import numpy as np

NAME = 'to-rerun'
HELP = 'Convert a recorded MCAP run into a Rerun .rrd (time series, phase, response curve).'
READERS = ('rerun', 'mcap_ros2')
JOINT_STATE = 'sensor_msgs/msg/JointState'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
_EMPTY_I = np.empty(0, np.int64)
_EMPTY_F = np.empty(0, np.float64)


@dataclass
class Run:
    """Arrays of a recorded run. Times in ns: ``*_t`` stamps (sim time), ``*_wall`` log times."""

    state_t: np.ndarray = field(default_factory=lambda: _EMPTY_I)
    state_wall: np.ndarray = field(default_factory=lambda: _EMPTY_I)
    x: np.ndarray = field(default_factory=lambda: _EMPTY_F)
    v: np.ndarray = field(default_factory=lambda: _EMPTY_F)
    u: np.ndarray = field(default_factory=lambda: _EMPTY_F)
    xm: np.ndarray = field(default_factory=lambda: _EMPTY_F)
    vm: np.ndarray = field(default_factory=lambda: _EMPTY_F)
    u_applied: np.ndarray = field(default_factory=lambda: _EMPTY_F)
    force_t: np.ndarray = field(default_factory=lambda: _EMPTY_I)
    force_wall: np.ndarray = field(default_factory=lambda: _EMPTY_I)
    u_cmd: np.ndarray = field(default_factory=lambda: _EMPTY_F)
    changes: List[Tuple[int, str, dict]] = field(default_factory=list)   # (log ns, node, values)
    # The controller's diagnostics: (log ns, stamp ns, {key: text}), see controller_status.
    diagnostics: List[Tuple[int, int, dict]] = field(default_factory=list)


def read_run(path, reader='rerun'):
    """Return the :class:`Run` in the MCAP ``path``; :class:`UsageError` if it is unusable."""
    if reader not in READERS:
        raise UsageError(f'--reader must be one of {", ".join(READERS)}, got {reader!r}')
    try:
        summary = bag_io.describe(path)
    except bag_io.BagError as exc:
        raise UsageError(str(exc)) from None
    for topic in (topics.STATE, topics.FEEDBACK_FORCE):
        info = summary.topic(topic)
        if info is not None and info.type != JOINT_STATE:
            raise UsageError(f'{path}: {topic} has type {info.type}, expected {JOINT_STATE}')
    info = summary.topic(topics.STATE)
    if info is None or info.count == 0:
        raise UsageError(f'{path}: no {topics.STATE} messages (topics: '
                         + (', '.join(t.name for t in summary.topics) or 'none') + ')')
    wanted = [t for t in (topics.STATE, topics.FEEDBACK_FORCE, topics.PARAMETER_EVENTS)
              if summary.topic(t) is not None]
    diag = summary.topic(topics.DIAGNOSTICS)
    if diag is not None and diag.type == DIAGNOSTIC_ARRAY:     # another type: not ours, skipped
        wanted.append(topics.DIAGNOSTICS)
    try:
        run = _read_rerun(path, wanted) if reader == 'rerun' else _read_mcap_ros2(path, wanted)
    except bag_io.BagError as exc:
        raise UsageError(str(exc)) from None
    except (ValueError, OSError) as exc:
        raise UsageError(f'{path}: cannot decode: {" ".join(str(exc).split())}') from None
    if run.state_t.size != info.count:
        hint = '; --reader mcap_ros2 says why' if reader == 'rerun' else ''
        raise UsageError(f'{path}: decoded {run.state_t.size} of {info.count} {topics.STATE} '
                         f'messages (reader {reader}{hint})')
    return run


# --- fast path: Rerun's MCAP reader -----------------------------------------------------------

def _element(lists, i, rows=None):
    """Element ``i`` of each row of a ``ListArray<double>`` (NaN where a row is too short)."""
    offsets = lists.offsets.to_numpy()
    values = lists.values.to_numpy(zero_copy_only=False)
    starts, counts = offsets[:-1], np.diff(offsets)
    ok = counts > i if rows is None else rows & (counts > i)
    if counts.size and ok.all():
        return values[starts + i].astype(np.float64)
    out = np.full(counts.size, np.nan)
    out[ok] = values[starts[ok] + i]
    return out


def _first(lists):
    """Element 0 of each row of a ``ListArray<double>`` (NaN for an empty row)."""
    return _element(lists, 0)


def _named(names, i, name):
    """Rows of a ``ListArray<string>`` whose element ``i`` is ``name``."""
    offsets = names.offsets.to_numpy()
    starts, counts = offsets[:-1], np.diff(offsets)
    ok = counts > i
    out = np.zeros(counts.size, dtype=bool)
    if ok.any():
        flat = np.asarray(names.values.to_numpy(zero_copy_only=False), dtype=object)
        out[ok] = flat[starts[ok] + i] == name
    return out


def _joint_state_arrays(column):
    """
    Return ``(stamp_ns, x, v, u, xm, vm, u_applied)`` from a reflected JointState column.

    ``xm``, ``vm``: joint 1 where the state names it ``gear_mesh/measured``; ``u_applied``:
    joint 2 where it is ``gear_mesh/actuator`` (the plant's layout); NaN elsewhere.
    """
    import pyarrow.compute as pc
    msgs = column.flatten()
    if len(msgs) != len(column):
        raise ValueError('a reflected JointState row does not hold exactly one message')
    stamp = pc.struct_field(pc.struct_field(msgs, 'header'), 'stamp')
    t = (pc.struct_field(stamp, 'sec').to_numpy().astype(np.int64) * 1_000_000_000
         + pc.struct_field(stamp, 'nanosec').to_numpy().astype(np.int64))
    position, velocity, effort = (pc.struct_field(msgs, name)
                                  for name in ('position', 'velocity', 'effort'))
    names = pc.struct_field(msgs, 'name')
    measured = _named(names, 1, topics.MEASURED_JOINT)
    actuator = _named(names, 2, topics.ACTUATOR_JOINT)
    return (t, _first(position), _first(velocity), _first(effort),
            _element(position, 1, measured), _element(velocity, 1, measured),
            _element(effort, 2, actuator))


def _message_column(batch):
    names = [n for n in batch.schema.names if n.endswith(':message')]
    if len(names) != 1:
        raise ValueError(f'expected one reflected message column, got {names}')
    return names[0], batch.column(names[0])


def _quiet_mcap_decoder():
    """
    Keep Rerun's MCAP decoder off stderr (it logs every message it cannot decode: many lines).

    The count check in :func:`read_run` reports that in one line instead. It takes effect
    only before rerun is imported (its logger starts then), so :func:`run` calls it first.
    """
    if 'rerun' not in sys.modules and not os.environ.get('RUST_LOG'):
        os.environ['RUST_LOG'] = 'warn,re_mcap=off'


def _read_rerun(path, wanted):
    _quiet_mcap_decoder()
    from rerun.chunk import McapReader
    reader = McapReader(str(path), decoders=['ros2_reflection'],
                        include_topic_regex=[f'^{re.escape(t)}$' for t in wanted])
    parts = {t: [] for t in wanted}
    for chunk in reader.stream():
        topic = chunk.entity_path
        if topic not in parts or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if 'message_log_time' not in batch.schema.names:
            continue
        name, column = _message_column(batch)
        log_ns = batch.column('message_log_time').cast('int64').to_numpy()
        if topic == topics.PARAMETER_EVENTS:
            for log_time, row in zip(log_ns, column.to_pylist()):
                for event in row:
                    parts[topic].append((int(log_time),) + _event(event))
        elif topic == topics.DIAGNOSTICS:
            for log_time, row in zip(log_ns, column.to_pylist()):
                parts[topic] += _diagnostics(log_time, row)
        else:
            if not name.startswith('sensor_msgs.msg.JointState:'):
                raise ValueError(f'{topic} decodes as {name.split(":")[0]}, not JointState')
            parts[topic].append((log_ns,) + _joint_state_arrays(column))
    return _assemble(parts.get(topics.STATE, []), parts.get(topics.FEEDBACK_FORCE, []),
                     parts.get(topics.PARAMETER_EVENTS, []), parts.get(topics.DIAGNOSTICS, []))


def _fields(topic, fn, *args):
    """Return ``fn(*args)``; ValueError (one line) when a message lacks its type's fields."""
    try:
        return fn(*args)
    except (KeyError, AttributeError, TypeError, IndexError) as exc:
        raise ValueError(f'a {topic} message does not hold the fields of {topics.TYPES[topic]} '
                         f'(its schema?): {type(exc).__name__} {exc}') from None


def _event(event):
    from gear_ros.io.rerun_sink import parameter_event_values
    return _fields(topics.PARAMETER_EVENTS, parameter_event_values, event)


def _diagnostics(log_ns, arrays):
    """Return ``[(log ns, stamp ns, values)]`` of the controller statuses in ``arrays``."""
    from gear_ros.io.rerun_sink import controller_status
    found = [_fields(topics.DIAGNOSTICS, controller_status, a) for a in arrays]
    return [(int(log_ns),) + f for f in found if f is not None]


def _assemble(state_parts, force_parts, changes, diagnostics=()):
    run = Run(changes=sorted(changes, key=lambda c: c[0]),
              diagnostics=sorted(diagnostics, key=lambda d: d[0]))
    if state_parts:
        arrays = [np.concatenate(c) for c in zip(*state_parts)]
        order = np.argsort(arrays[0], kind='stable')
        if np.any(np.diff(order) != 1):
            arrays = [a[order] for a in arrays]
        (run.state_wall, run.state_t, run.x, run.v, run.u, run.xm, run.vm,
         run.u_applied) = arrays
    if force_parts:
        cols = [np.concatenate(c) for c in zip(*force_parts)]
        wall, t, u = cols[0], cols[1], cols[4]
        order = np.argsort(wall, kind='stable')
        run.force_wall, run.force_t, run.u_cmd = wall[order], t[order], u[order]
    return run


# --- reference path: mcap_ros2 through bag_io -------------------------------------------------

def _read_mcap_ros2(path, wanted):
    from gear_ros.io.state_series import state_row
    state, force, changes, diagnostics = [], [], [], []
    for item in bag_io.iter_messages(path, topics=wanted):
        msg = item.message
        if item.topic == topics.PARAMETER_EVENTS:
            changes.append((item.log_time_ns,) + _event(msg))
            continue
        if item.topic == topics.DIAGNOSTICS:
            diagnostics += _diagnostics(item.log_time_ns, [msg])
            continue
        row = (item.log_time_ns, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
               *(float(seq[0]) if len(seq) else np.nan
                 for seq in (msg.position, msg.velocity, msg.effort)))
        if item.topic == topics.STATE:
            loop = state_row(msg) if len(msg.position) else None
            row += (np.nan,) * 3 if loop is None else loop[4:6] + loop[7:8]
            state.append(row)
        else:
            force.append(row)

    def arrays(rows):
        if not rows:
            return []
        cols = list(zip(*rows))
        return [(np.array(cols[0], np.int64), np.array(cols[1], np.int64),
                 *(np.array(c, np.float64) for c in cols[2:]))]
    return _assemble(arrays(state), arrays(force), changes, diagnostics)


# --- writing ----------------------------------------------------------------------------------

def write_rrd(run, output, plant=None, ctrl=None, recording_id=None, phase_interval_s=None,
              units=None, stability_plane=('g1', 'tau_d_T')):
    """
    Log ``run`` into the ``.rrd`` file ``output``; return the :class:`RerunSink` (counts).

    ``units``: a ``GearUnits`` to log the physical series too. Parameter changes and the
    controller's diagnostics are applied in log-time order, each after the state samples
    logged before it (as the live bridge receives them); ``stability_plane``: the chart's.
    """
    from gear_ros.io.rerun_sink import close_recording, open_recording, RerunSink
    rec = open_recording(save=output, recording_id=recording_id, physical=units is not None)
    try:
        sink = RerunSink(rec, plant, ctrl, phase_interval_s=phase_interval_s, units=units,
                         stability_plane=stability_plane)
        events = sorted([(log_ns, 0, node, values) for log_ns, node, values in run.changes]
                        + [(log_ns, 1, stamp, values)
                           for log_ns, stamp, values in run.diagnostics],
                        key=lambda e: e[:2])
        start = 0
        for log_ns, kind, who, values in events + [(None, None, None, None)]:
            cut = run.state_t.size if log_ns is None else int(
                np.searchsorted(run.state_wall, log_ns, side='left'))
            if cut > start:
                part = slice(start, cut)
                loop = {} if run.xm.size != run.x.size else {
                    'xm': run.xm[part], 'vm': run.vm[part], 'u_applied': run.u_applied[part]}
                sink.log_samples(run.state_t[part], run.x[part], run.v[part], run.u[part],
                                 run.state_wall[part], **loop)
                start = cut
            if kind == 0 and values:
                sink.update_params(values, source=who)
            elif kind == 1:
                sink.set_operating_point(values, who, wall_ns=log_ns)
        sink.log_forces(run.force_t, run.u_cmd, run.force_wall)
    finally:
        close_recording(rec)
    return sink


def add_arguments(parser):
    """Add this verb's arguments."""
    parser.add_argument('mcap', metavar='RUN.mcap', help='a run recorded by gear_ros')
    parser.add_argument('-o', '--output', metavar='RUN.rrd',
                        help='output file (default: the input name with .rrd)')
    parser.add_argument('--scenario', help='parameters before the first /parameter_events '
                        'entry (name or YAML file; default: the study baseline)')
    parser.add_argument('--reader', choices=READERS, default='rerun',
                        help='MCAP decoder: rerun (fast, default) or mcap_ros2 (reference)')
    parser.add_argument('--phase-interval', type=float, metavar='SECONDS',
                        help='sim time between phase-portrait updates (default: one forcing '
                        'period)')
    parser.add_argument('--stability-plane', default='g1,tau_d_T', metavar='X,Y',
                        help="plane of the stability chart the controller's setting is shown "
                             'on: two of g1, g2, tau_d_T, tau_v_T (default g1,tau_d_T)')
    add_units_arguments(parser)


def _check_writable(out):
    """
    Raise UsageError unless ``out`` can be written; return True if this created it.

    One byte is written and taken back, so a full disk is reported here in one line (Rerun's
    file sink reports a write error it meets later only in its log).
    """
    existed = True
    try:
        existed = out.exists()
        with open(out, 'ab') as f:
            size = f.tell()
            f.write(b'\0')
            f.flush()
            f.truncate(size)
    except OSError as exc:
        if not existed:
            try:
                out.unlink(missing_ok=True)
            except OSError:
                pass
        raise UsageError(f'{out}: cannot write: {exc.strerror or exc}') from None
    return not existed


def run(args):
    """Convert; print one summary line."""
    _quiet_mcap_decoder()
    src = Path(args.mcap)
    out = Path(args.output) if args.output else src.with_suffix('.rrd')
    if out.suffix != '.rrd':
        raise UsageError(f'{out}: the output name must end in .rrd')
    try:
        if out.resolve() == src.resolve():
            raise UsageError(f'{out}: the output must not be the input file')
        if not out.parent.is_dir():
            raise UsageError(f'{out}: directory {out.parent} does not exist')
    except OSError as exc:
        raise UsageError(f'{out}: cannot write: {exc.strerror or exc}') from None
    if args.phase_interval is not None and not args.phase_interval > 0.0:
        raise UsageError(f'--phase-interval must be > 0, got {args.phase_interval}')
    plant = ctrl = None
    if args.scenario:
        from gear_ros.core import load_scenario
        try:
            plant, ctrl = load_scenario(args.scenario)
        except (ValueError, OSError) as exc:
            raise UsageError(f'--scenario {args.scenario}: {exc}') from None
    from gear_ros.io.rerun_sink import parse_stability_plane
    try:
        plane = parse_stability_plane(args.stability_plane)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    units = units_from_args(args)
    created = _check_writable(out)
    try:
        data = read_run(src, args.reader)
        try:
            sink = write_rrd(data, out, plant, ctrl, recording_id=src.stem,
                             phase_interval_s=args.phase_interval, units=units,
                             stability_plane=plane)
        except (ValueError, OSError, RuntimeError) as exc:
            text = getattr(exc, 'strerror', None) or ' '.join(str(exc).split())[:200]
            raise UsageError(f'{out}: cannot write: {text}') from None
    except BaseException:
        if created:
            out.unlink(missing_ok=True)
        raise
    span = (data.state_t[-1] - data.state_t[0]) * 1e-9
    print(f'{out}: {sink.samples} state samples over {span:.6g} s of sim time, '
          f'{sink.forces} commanded forces, {len(data.changes)} parameter events, '
          f'{sink.points} operating points on {sink.charts} stability chart(s)')
    return 0
