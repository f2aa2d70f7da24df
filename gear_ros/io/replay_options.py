"""Options of a replay, shared by ``gear-ros replay`` and ``ros2 run gear_ros replayer``."""
from gear_ros.io import bag_io

DEFAULT_CLOCK_HZ = 40.0          # ros2 bag play --clock default


def add_arguments(parser):
    """Add the replay options (``FILE.mcap [--rate R] [--start S] [--loop] [--topics ...]``)."""
    parser.add_argument('bag', metavar='FILE.mcap', help='the MCAP file to replay')
    parser.add_argument('--rate', type=float, default=1.0, metavar='R',
                        help='speed factor (default 1.0)')
    parser.add_argument('--start', type=float, default=0.0, metavar='S',
                        help='start S seconds into the bag (default 0)')
    parser.add_argument('--loop', action='store_true', help='replay again and again')
    parser.add_argument('--topics', nargs='+', metavar='T', help='only these topics')
    parser.add_argument('--clock', nargs='?', type=float, const=DEFAULT_CLOCK_HZ, default=None,
                        metavar='HZ', help='publish /clock from log time at HZ (default '
                        f'{DEFAULT_CLOCK_HZ:g}) instead of the recorded /clock')
    parser.add_argument('--no-clock', action='store_true',
                        help='publish no generated /clock (a recorded /clock is still replayed)')
    parser.add_argument('--delay', type=float, default=0.5, metavar='S',
                        help='wait S seconds after creating the publishers so that subscribers '
                             'can match (default 0.5)')


def check_options(opts):
    """Return a one-line problem with parsed replay options (the file included), or ''."""
    if opts.clock is not None and opts.no_clock:
        return '--clock and --no-clock exclude each other'
    if not 0.0 <= opts.delay <= 3600.0:
        return f'--delay {opts.delay:g}: must be in [0, 3600] s'
    if not opts.rate > 0.0 or opts.rate == float('inf'):
        return f'--rate {opts.rate:g}: must be a positive number'
    if not 0.0 <= opts.start < float('inf'):
        return f'--start {opts.start:g}: must be >= 0 s'
    try:
        summary = bag_io.describe(opts.bag)
    except bag_io.BagError as exc:
        return str(exc)
    names = [t.name for t in summary.topics]
    missing = [t for t in opts.topics or [] if t not in names]
    if missing:
        return f'not in {opts.bag}: {", ".join(missing)} (it has {", ".join(names) or "none"})'
    if opts.start * 1e9 > summary.duration_ns:
        return (f'--start {opts.start:g}: past the end of the bag '
                f'({summary.duration_ns / 1e9:.3f} s long)')
    return ''
