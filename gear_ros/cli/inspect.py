"""
``gear-ros inspect FILE.mcap``: topics, counts, duration, parameter changes.

And what ``/gear/state`` carries (from its first and last message): the joints, i.e. whether the
recording holds the sensor's measurement and the actuator's force beside the true state and
the command (``gear-ros analyze`` compares them), and its sim-time span; ``--units`` adds that
span in ms of the physical gear and the scales.
"""  # noqa: A005
import datetime
import json

from gear_ros import topics
from gear_ros.cli import UsageError
from gear_ros.cli._common import add_units_arguments, units_from_args
from gear_ros.io import bag_io

# What each joint of a state holds (gear_ros.nodes.conversions).
JOINTS = {topics.JOINT_NAME: "true state: x, x', effort = force on the plant (applied + load)",
          topics.MEASURED_JOINT: "sensor: measured x, x' (the controller's input), effort = "
                                 'command',
          topics.ACTUATOR_JOINT: 'actuator: effort = applied force'}

NAME = 'inspect'
HELP = 'Show what an MCAP recording holds: topics, counts, duration, parameter changes.'


def add_arguments(parser):
    """Add ``FILE.mcap [--json]``."""
    parser.add_argument('bag', metavar='FILE.mcap', help='the MCAP file')
    parser.add_argument('--json', action='store_true', help='print JSON instead of text')
    add_units_arguments(parser)


def _utc(ns):
    return datetime.datetime.fromtimestamp(ns / 1e9, datetime.timezone.utc).isoformat(
        timespec='milliseconds')


def _value(value):
    return f'{value:g}' if isinstance(value, float) else json.dumps(value)


def state_info(path, summary, units=None):
    """
    Return what ``/gear/state`` carries: its joints and sim-time span (None without states).

    The span is from the first to the last state in log order (``t_first``, ``t_last``, s of
    sim time); ``units``: plus ``t_first_ms``, ``t_last_ms`` (physical) and the scales.
    """
    info = summary.topic(topics.STATE)
    if info is None or info.count == 0 or info.type != 'sensor_msgs/msg/JointState':
        return None
    first = last = None
    for m in bag_io.iter_messages(path, topics=[topics.STATE]):
        if first is None:
            first = m.message
        last = m.message
        if info.count > 2:
            break
    if info.count > 2:
        last = _last_state(path, summary)
    names = [str(n) for n in first.name]
    out = {'joints': names, 'measured': topics.MEASURED_JOINT in names,
           'actuator': topics.ACTUATOR_JOINT in names}
    if last is not None:
        out['t_first'] = first.header.stamp.sec + first.header.stamp.nanosec * 1e-9
        out['t_last'] = last.header.stamp.sec + last.header.stamp.nanosec * 1e-9
        if units is not None:
            out['t_first_ms'], out['t_last_ms'] = units.ms(out['t_first']), units.ms(
                out['t_last'])
    if units is not None:
        out['units'] = units.summary()
    return out


def _last_state(path, summary):
    """Return the last state message (read from the last second of log time)."""
    last = None
    start = max(summary.start_ns, summary.end_ns - 1_000_000_000)
    for since in (start, None):          # the last second of the file, else all of it
        for m in bag_io.iter_messages(path, topics=[topics.STATE], start_ns=since):
            last = m.message
        if last is not None:
            return last
    return last


def run(args):
    """Print the summary of ``args.bag``."""
    units = units_from_args(args)
    try:
        summary = bag_io.describe(args.bag)
        changes = bag_io.parameter_timeline(args.bag)
        state = state_info(args.bag, summary, units)
    except bag_io.BagError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        d = summary.to_dict()
        d['parameter_changes'] = [
            dict(c._asdict(), t_s=(c.log_time_ns - summary.start_ns) / 1e9) for c in changes]
        d['state'] = state
        print(json.dumps(d, indent=2))
        return 0
    print(f'File:        {summary.path} ({summary.size_bytes / 1e6:.3f} MB)')
    print(f'Profile:     {summary.profile} (written by {summary.library or "?"})')
    print(f'Duration:    {summary.duration_ns / 1e9:.3f} s')
    if summary.message_count:
        print(f'Start:       {_utc(summary.start_ns)}')
        print(f'End:         {_utc(summary.end_ns)}')
    print(f'Messages:    {summary.message_count} in {summary.chunk_count} chunks')
    width = max([len(t.name) for t in summary.topics] + [5])
    twidth = max([len(t.type) for t in summary.topics] + [4])
    print('Topics:')
    for t in summary.topics:
        print(f'  {t.name:<{width}}  {t.type:<{twidth}}  {t.count:>9}  {t.serialization_format}')
    if state is not None:
        print(f'State joints ({topics.STATE}):')
        for name in state['joints']:
            print(f'  {name}: {JOINTS.get(name, "(not a gear_ros joint)")}')
        if not (state['measured'] and state['actuator']):
            missing = [j for j, ok in ((topics.MEASURED_JOINT, state['measured']),
                                       (topics.ACTUATOR_JOINT, state['actuator'])) if not ok]
            print(f'  (no {", ".join(missing)}: recorded by an older plant)')
        if 't_first' in state:
            span = f'{state["t_first"]:.6g} .. {state["t_last"]:.6g} s'
            if units is not None:
                span += (f' ({state["t_first_ms"]:.6g} .. {state["t_last_ms"]:.6g} ms of the '
                         f'physical gear: x = 1 is {units.um(1.0):.4g} um, u = 1 is '
                         f'{units.newton(1.0):.4g} N)')
            print(f'Sim time:    {span}')
    shown = [c for c in changes if c.kind != 'new']
    print(f'Parameter changes: {len(shown)}'
          + (f' (plus {len(changes) - len(shown)} initial values)' if len(changes) > len(shown)
             else ''))
    for c in shown:
        t = (c.log_time_ns - summary.start_ns) / 1e9
        what = 'deleted' if c.kind == 'deleted' else f'= {_value(c.value)}'
        print(f'  {t:>10.3f} s  {c.node}  {c.name} {what}')
    return 0
