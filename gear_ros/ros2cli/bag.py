"""
``ros2 bag record|play|info`` on top of gear_ros's MCAP recorder, replayer and bag_io.

rosbag2 has no PyPI wheel. ``record`` writes a bag directory ``OUT/`` with ``OUT_0.mcap`` and
a rosbag2 v9 ``metadata.yaml`` (what ``ros2 bag record -s mcap -o OUT`` makes), or just the file
when ``-o`` ends in ``.mcap``; ``play`` replays the bag's single MCAP file; ``info`` prints
``ros2 bag info``'s layout (Jazzy ``format_bag_metadata.cpp``). ``info`` needs no rclpy.
"""
import argparse
import datetime
import os
from pathlib import Path
import shutil
import sys
import time

from gear_ros.ros2cli import base
import yaml

STORAGE_ID = 'mcap'
ROS_DISTRO = 'jazzy'
METADATA = 'metadata.yaml'
METADATA_VERSION = 9
INDENT = 19
SERVICE_EVENT_SUFFIX = '/_service_event'


def error(message):
    """Return a message in ros2bag's ``print_error`` form (exit 1 when returned by a verb)."""
    return f'[ERROR] [ros2bag]: {message}'


def existing_path(value):
    """Argparse type: ros2bag's ``check_path_exists``."""
    if value == '' or not os.path.exists(value):
        raise argparse.ArgumentTypeError(f"Bag path '{value}' does not exist!")
    return value


def add_arguments(parser):
    """Add the bag verbs."""
    verbs = parser.add_subparsers(title='Commands', dest='_verb', metavar='')
    sub = verbs.add_parser('record', help='Record ROS data to a bag')
    sub.add_argument('topics_positional', nargs='*', default=[], metavar='topics',
                     help='List of topics to record.')
    sub.add_argument('--topics', nargs='+', default=[], metavar='TOPIC',
                     help='Space-delimited list of topics to record.')
    sub.add_argument('-a', '--all', action='store_true',
                     help='Record all topics and services.')
    sub.add_argument('--all-topics', action='store_true', help='Record all topics.')
    sub.add_argument('-o', '--output',
                     help='Destination of the bagfile to create, defaults to a timestamped '
                          'folder in the current directory. A name ending in .mcap writes '
                          'that single file instead of a bag folder.')
    sub.add_argument('-s', '--storage', default=STORAGE_ID, choices=[STORAGE_ID],
                     help='Storage identifier to be used, defaults to "mcap".')
    sub.add_argument('--chunk-seconds', type=base.positive_float, default=None, metavar='S',
                     help='(gear_ros) close an MCAP chunk after S seconds of log time')
    sub.set_defaults(_verb_main=_record)

    sub = verbs.add_parser('play', help='Play back ROS data from a bag')
    sub.add_argument('bag_path', type=existing_path,
                     help='Bag to open (a bag folder with metadata.yaml, or an .mcap file)')
    sub.add_argument('-s', '--storage', default=None, choices=[STORAGE_ID],
                     help='Storage implementation of bag. By default attempts to detect '
                          'automatically - use this argument to override.')
    sub.add_argument('-r', '--rate', type=base.positive_float, default=1.0,
                     help='rate at which to play back messages. Valid range > 0.0.')
    sub.add_argument('--start-offset', type=base.non_negative_float, default=0.0,
                     help='Start the playback player this many seconds into the bag file.')
    sub.add_argument('-l', '--loop', action='store_true',
                     help='enables loop playback when playing a bagfile: it starts back at '
                          'the beginning on reaching the end and plays indefinitely.')
    sub.add_argument('--topics', nargs='+', default=[], metavar='TOPIC',
                     help='Space-delimited list of topics to play.')
    sub.add_argument('--clock', type=base.positive_float, nargs='?', const=40, default=0,
                     help='Publish to /clock at a specific frequency in Hz, to act as a ROS '
                          'Time Source. Value must be positive. Defaults to not publishing.')
    sub.add_argument('-d', '--delay', type=base.non_negative_float, default=None,
                     help='Sleep duration before play, in seconds. Negative durations invalid. '
                          '(gear_ros: once, not before each loop; default 0.5 s, so that '
                          'subscribers have time to match without a daemon)')
    sub.set_defaults(_verb_main=_play)

    sub = verbs.add_parser('info', help='Print information about a bag to the screen')
    sub.add_argument('bag_path', type=existing_path, help='Bag to open')
    sub.add_argument('-s', '--storage', default=None, choices=[STORAGE_ID],
                     help='Storage implementation of bag. By default attempts to detect '
                          'automatically - use this argument to override.')
    sub.add_argument('-t', '--topic-name', action='store_true',
                     help='Only display topic names.')
    sub.add_argument('--sort', default='name', choices=['name', 'type', 'count'],
                     help='Configuration for sorting of output. By default sorts by topic '
                          'name - use this argument to sort by other methods.')
    sub.set_defaults(_verb_main=_info)
    parser.set_defaults(_verbs_parser=parser)


main = base.run_verb      # the selected verb, or the command help


# --- record -----------------------------------------------------------------------------------

def default_bag_name(now=None):
    """Return rosbag2's default folder name ``rosbag2_YYYY_MM_DD-HH_MM_SS``."""
    return (now or datetime.datetime.now()).strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def record_plan(args):
    """Return ``(folder or None, mcap_path, recorder_argv)``; raise RuntimeError if bad."""
    topics = list(args.topics_positional) + list(args.topics)
    record_all = args.all or args.all_topics
    if topics and record_all:
        raise RuntimeError(error('Invalid choice: Can not specify topics and -a at the same '
                                 'time.'))
    if not topics and not record_all:
        raise RuntimeError(error('Need to specify one option out of topics, --topics, -a/--all '
                                 'and --all-topics'))
    output = args.output or default_bag_name()
    if output.endswith('.mcap'):
        if os.path.exists(output):
            raise RuntimeError(error(f"Output file '{output}' already exists."))
        folder, mcap_path = None, output
    else:
        if os.path.exists(output):
            raise RuntimeError(error(f"Output folder '{output}' already exists."))
        folder = output
        mcap_path = os.path.join(output, f'{Path(output).name}_0.mcap')
    argv = ['-o', mcap_path] + (['-a'] if record_all else ['--topics'] + topics)
    if args.chunk_seconds is not None:
        argv += ['--chunk-seconds', repr(args.chunk_seconds)]
    return folder, mcap_path, argv


def metadata_dict(summary, relative_file, ros_distro=ROS_DISTRO):
    """Return the rosbag2 v9 ``metadata.yaml`` document for a one-file bag."""
    from gear_ros.io import bag_io
    topics = []
    for topic in summary.topics:
        topics.append({
            'topic_metadata': {
                'name': topic.name,
                'type': topic.type,
                'serialization_format': topic.serialization_format,
                'offered_qos_profiles': list(summary.offered_qos_profiles.get(topic.name, [])),
                'type_description_hash': bag_io.type_hash(topic.type),
            },
            'message_count': topic.count,
        })
    return {'rosbag2_bagfile_information': {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_ID,
        'duration': {'nanoseconds': summary.duration_ns},
        'starting_time': {'nanoseconds_since_epoch': summary.start_ns},
        'message_count': summary.message_count,
        'topics_with_message_count': topics,
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [relative_file],
        'files': [{
            'path': relative_file,
            'starting_time': {'nanoseconds_since_epoch': summary.start_ns},
            'duration': {'nanoseconds': summary.duration_ns},
            'message_count': summary.message_count,
        }],
        'custom_data': None,
        'ros_distro': ros_distro,
    }}


def write_metadata(folder, mcap_path):
    """Describe ``mcap_path`` and write ``folder/metadata.yaml``; return its path."""
    from gear_ros.io import bag_io
    summary = bag_io.describe(mcap_path)
    document = metadata_dict(summary, os.path.relpath(mcap_path, folder))
    path = os.path.join(folder, METADATA)
    with open(path, 'w') as stream:
        yaml.safe_dump(document, stream, default_flow_style=False, sort_keys=False)
    return path


def _record(args):
    folder, mcap_path, argv = record_plan(args)
    from gear_ros import rosenv
    rosenv.apply_defaults()
    try:
        from gear_ros.nodes import recorder as recorder_node
    except ImportError as exc:
        return error(f'Recording needs gear_ros.nodes.recorder: {exc}')
    if folder is not None:
        from gear_ros.outputs import check_directory, shown
        try:
            if len(os.fsencode(os.path.basename(mcap_path))) > 255:
                raise ValueError(f'-o {shown(folder)}: name too long for its file '
                                 f'{shown(os.path.basename(mcap_path))} (limit 255 bytes)')
            os.makedirs(folder)
            check_directory(folder, '-o', create=False)
        except (ValueError, OSError) as exc:
            if os.path.isdir(folder):
                shutil.rmtree(folder, ignore_errors=True)
            text = str(exc) if isinstance(exc, ValueError) else (
                f'-o {shown(folder)}: cannot create the bag folder: {exc.strerror or exc}')
            return error(text)
    try:
        rc = recorder_node.main(['ros2 bag record'] + argv)
    except SystemExit as exc:
        rc = exc.code
    if folder is not None and not os.path.exists(mcap_path):
        shutil.rmtree(folder, ignore_errors=True)
    if rc not in (0, None):
        return rc
    if folder is not None:
        from gear_ros.io import bag_io
        try:
            write_metadata(folder, mcap_path)
        except bag_io.BagError as exc:
            return error(f'Could not write {METADATA}: {exc}')
    return 0


# --- play -------------------------------------------------------------------------------------

def bag_files(bag_path):
    """Return the storage files of a bag (a file, or a folder with ``metadata.yaml``)."""
    if os.path.isfile(bag_path):
        return [bag_path]
    metadata = os.path.join(bag_path, METADATA)
    if not os.path.isfile(metadata):
        raise RuntimeError(error(f"Could not find metadata in bag directory '{bag_path}' "
                                 f'(pass the .mcap file itself)'))
    info = read_metadata(metadata)
    return [os.path.join(bag_path, p) for p in info.get('relative_file_paths') or []]


def read_metadata(path):
    """Return the ``rosbag2_bagfile_information`` mapping of a ``metadata.yaml``."""
    try:
        with open(path) as stream:
            document = yaml.safe_load(stream)
        info = document['rosbag2_bagfile_information']
        if not isinstance(info, dict):
            raise TypeError('not a mapping')
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise RuntimeError(error(f"Invalid bag metadata '{path}': "
                                 f'{str(exc).splitlines()[0] if str(exc) else exc}'))
    return info


def play_argv(args, mcap_path):
    """Return the replayer's argv for ``ros2 bag play`` arguments."""
    argv = [mcap_path]
    if args.rate != 1.0:
        argv += ['--rate', repr(args.rate)]
    if args.start_offset:
        argv += ['--start', repr(args.start_offset)]
    if args.loop:
        argv.append('--loop')
    if args.topics:
        argv += ['--topics'] + list(args.topics)
    if args.clock:
        argv += ['--clock', repr(float(args.clock))]
    else:                       # rosbag2 publishes no /clock unless asked
        argv.append('--no-clock')
    if getattr(args, 'delay', None) is not None:
        argv += ['--delay', repr(args.delay)]
    return argv


def _play(args):
    files = bag_files(args.bag_path)
    if len(files) != 1:
        return error(f'Playing a bag of {len(files)} files is not supported; it needs exactly '
                     'one .mcap file')
    if not os.path.isfile(files[0]):
        return error(f"Bag file '{files[0]}' does not exist")
    from gear_ros import rosenv
    rosenv.apply_defaults()
    try:
        from gear_ros.nodes import replayer as replayer_node
    except ImportError as exc:
        return error(f'Playback needs gear_ros.nodes.replayer: {exc}')
    try:
        return replayer_node.main(['ros2 bag play'] + play_argv(args, files[0]))
    except SystemExit as exc:
        return exc.code


# --- info -------------------------------------------------------------------------------------

def format_size(size):
    """Return rosbag2's file size text (``B`` without decimals, then one decimal)."""
    units = ['B', 'KiB', 'MiB', 'GiB', 'TiB']
    value, index = float(size), 0
    while value >= 1024 and index < 4:
        value /= 1024
        index += 1
    return f'{value:.{0 if index == 0 else 1}f} {units[index]}'


def _seconds_text(ns):
    sec, frac = divmod(int(ns), 1_000_000_000)
    return sec, f'{sec}.{frac:09d}'


def format_duration(ns):
    """Return ``S.NNNNNNNNNs`` as ``ros2 bag info`` prints a duration."""
    return _seconds_text(ns)[1] + 's'


def format_time_point(ns):
    """Return ``Mon DD YYYY HH:MM:SS.NNNNNNNNN (S.NNNNNNNNN)`` in local time."""
    sec, text = _seconds_text(ns)
    local = time.localtime(sec)
    fraction = text.split('.')[1]
    return (f"{time.strftime('%b %e %Y', local)} {time.strftime('%H:%M:%S', local)}."
            f'{fraction} ({text})')


def _is_service_event(name):
    return name.endswith(SERVICE_EVENT_SUFFIX)


def _sorted(topics, sort):
    key = {'name': lambda t: t[0], 'type': lambda t: t[1], 'count': lambda t: t[2]}[sort]
    return sorted(topics, key=key)


def format_info(files, size_bytes, storage_id, ros_distro, duration_ns, start_ns,
                message_count, topics, sort='name'):
    """Return ``ros2 bag info``'s text; ``topics`` are ``(name, type, count, format)``."""
    pad = ' ' * INDENT
    services = [t for t in topics if _is_service_event(t[0])]
    plain = _sorted([t for t in topics if not _is_service_event(t[0])], sort)
    lines = ['', 'Files:             ' + (f'\n{pad}'.join(files))]
    lines += [f'Bag size:          {format_size(size_bytes)}',
              f'Storage id:        {storage_id}',
              f'ROS Distro:        {ros_distro or "unknown"}',
              f'Duration:          {format_duration(duration_ns)}',
              f'Start:             {format_time_point(start_ns)}',
              f'End:               {format_time_point(start_ns + duration_ns)}',
              f'Messages:          {message_count - sum(t[2] for t in services)}']
    rows = [f'Topic: {n} | Type: {t} | Count: {c} | Serialization Format: {f}'
            for n, t, c, f in plain]
    lines.append('Topic information: ' + f'\n{pad}'.join(rows))
    lines.append(f'Service:           {len(services)}')
    rows = [f'Service: {n[:-len(SERVICE_EVENT_SUFFIX)]} | Type: {t.removesuffix("_Event")} | '
            f'Event Count: {c} | Serialization Format: {f}'
            for n, t, c, f in _sorted(services, sort)]
    lines.append('Service information: ' + f'\n{" " * (INDENT + 2)}'.join(rows))
    return '\n'.join(lines) + '\n'


def bag_information(bag_path):
    """Return the keyword arguments of :func:`format_info` for a bag file or folder."""
    if os.path.isdir(bag_path):
        info = read_metadata(os.path.join(bag_path, METADATA)) \
            if os.path.isfile(os.path.join(bag_path, METADATA)) else None
        if info is None:
            raise RuntimeError(error(f"Could not find metadata in bag directory '{bag_path}'"))
        from gear_ros.io import bag_io
        try:
            files = list(info.get('relative_file_paths') or [])
            for name in files:                  # the storage files must be intact too
                if os.path.isfile(os.path.join(bag_path, name)):
                    bag_io.verify(os.path.join(bag_path, name))
            topics = [(t['topic_metadata']['name'], t['topic_metadata']['type'],
                       int(t['message_count']), t['topic_metadata']['serialization_format'])
                      for t in info.get('topics_with_message_count') or []]
            return {
                'files': files,
                'size_bytes': sum(os.path.getsize(os.path.join(bag_path, f)) for f in files
                                  if os.path.isfile(os.path.join(bag_path, f))),
                'storage_id': info['storage_identifier'],
                'ros_distro': info.get('ros_distro', ''),
                'duration_ns': int(info['duration']['nanoseconds']),
                'start_ns': int(info['starting_time']['nanoseconds_since_epoch']),
                'message_count': int(info['message_count']), 'topics': topics}
        except bag_io.BagError as exc:
            raise RuntimeError(error(str(exc)))
        except (KeyError, TypeError, ValueError) as exc:
            raise RuntimeError(error(f"Invalid bag metadata in '{bag_path}': missing or bad "
                                     f'{exc}'))
    from gear_ros.io import bag_io
    try:
        summary = bag_io.describe(bag_path)
    except bag_io.BagError as exc:
        raise RuntimeError(error(str(exc)))
    return {'files': [bag_path], 'size_bytes': summary.size_bytes, 'storage_id': STORAGE_ID,
            'ros_distro': '', 'duration_ns': summary.duration_ns, 'start_ns': summary.start_ns,
            'message_count': summary.message_count,
            'topics': [tuple(t) for t in summary.topics]}


def _info(args):
    information = bag_information(args.bag_path)
    if args.topic_name:
        for name, *_ in _sorted(information['topics'], args.sort):
            if not _is_service_event(name):
                print(name)
        return 0
    print(format_info(sort=args.sort, **information))
    sys.stdout.flush()
    return 0
