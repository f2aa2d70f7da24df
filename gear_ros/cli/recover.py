"""``gear-ros recover SRC DST``: rebuild a finished MCAP from a cut or corrupt one (ROS-free)."""
import json

from gear_ros.cli import UsageError
from gear_ros.io import bag_io

NAME = 'recover'
HELP = ('Rebuild a valid MCAP from one cut short (recorder killed, power loss) or with corrupt '
        'chunks (skipped, the others kept).')


def add_arguments(parser):
    """Add ``SRC DST [--json] [--force]``."""
    parser.add_argument('src', metavar='SRC', help='the damaged (unfinished) MCAP file')
    parser.add_argument('dst', metavar='DST', help='the recovered MCAP file to write')
    parser.add_argument('--force', action='store_true', help='overwrite DST if it exists')
    parser.add_argument('--json', action='store_true', help='print the report as JSON')


def run(args):
    """Recover and print what was kept."""
    try:
        report = bag_io.recover(args.src, args.dst, overwrite=args.force)
    except bag_io.BagError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f'{exc.filename or args.dst}: cannot write: {exc.strerror or exc}'
                         ) from None
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
        return 0
    state = 'was already finished' if report.source_finished else 'was unfinished'
    print(f'{report.src} {state}: read {report.bytes_used} of {report.bytes_total} bytes '
          f'(stopped at: {report.stopped})')
    print(f'wrote {report.dst}: {report.messages_kept} messages from {report.chunks_kept} '
          'complete chunks')
    for skip in report.skipped:
        what = (f'chunk {skip["chunk"]}' if skip['chunk'] is not None else 'record')
        print(f'skipped {what} at bytes {skip["offset"]}..{skip["end"]}: {skip["reason"]}')
    if report.messages_dropped:
        print(f'dropped {report.messages_dropped} messages whose channel definition was in a '
              'skipped chunk (the source has no intact summary)')
    for topic, count in sorted(report.topics.items()):
        print(f'  {topic:<32} {count:>9}')
    return 0
