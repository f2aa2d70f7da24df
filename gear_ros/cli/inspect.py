"""``gear-ros inspect FILE.mcap``: topics, counts, duration, parameter changes."""  # noqa: A005
import datetime
import json

from gear_ros.cli import UsageError
from gear_ros.io import bag_io

NAME = 'inspect'
HELP = 'Show what an MCAP recording holds: topics, counts, duration, parameter changes.'


def add_arguments(parser):
    """Add ``FILE.mcap [--json]``."""
    parser.add_argument('bag', metavar='FILE.mcap', help='the MCAP file')
    parser.add_argument('--json', action='store_true', help='print JSON instead of text')


def _utc(ns):
    return datetime.datetime.fromtimestamp(ns / 1e9, datetime.timezone.utc).isoformat(
        timespec='milliseconds')


def _value(value):
    return f'{value:g}' if isinstance(value, float) else json.dumps(value)


def run(args):
    """Print the summary of ``args.bag``."""
    try:
        summary = bag_io.describe(args.bag)
        changes = bag_io.parameter_timeline(args.bag)
    except bag_io.BagError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        d = summary.to_dict()
        d['parameter_changes'] = [
            dict(c._asdict(), t_s=(c.log_time_ns - summary.start_ns) / 1e9) for c in changes]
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
    shown = [c for c in changes if c.kind != 'new']
    print(f'Parameter changes: {len(shown)}'
          + (f' (plus {len(changes) - len(shown)} initial values)' if len(changes) > len(shown)
             else ''))
    for c in shown:
        t = (c.log_time_ns - summary.start_ns) / 1e9
        what = 'deleted' if c.kind == 'deleted' else f'= {_value(c.value)}'
        print(f'  {t:>10.3f} s  {c.node}  {c.name} {what}')
    return 0
