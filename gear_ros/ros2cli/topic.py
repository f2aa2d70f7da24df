"""``ros2 topic list|info|type|echo|hz|pub`` (ros2topic's arguments and output format)."""
import math
import sys
import threading
import time

from gear_ros.ros2cli import base
from gear_ros.ros2cli import msgconv
import yaml

DEFAULT_TRUNCATE_LENGTH = 128
DEFAULT_WINDOW_SIZE = 10000
ECHO_PROFILE = 'sensor_data'


def add_arguments(parser):
    """Add the topic verbs."""
    import rclpy.qos as qos
    verbs = parser.add_subparsers(title='Commands', dest='_verb', metavar='')

    def verb(name, text, func, timeout=False):
        sub = verbs.add_parser(name, help=text, description=text)
        base.add_node_arguments(sub, timeout=timeout)
        sub.set_defaults(_verb_main=func)
        return sub

    def add_qos(sub, default_profile):
        sub.add_argument('--qos-profile', choices=qos.QoSPresetProfiles.short_keys(),
                         help=f'Quality of service preset profile (default: {default_profile})')
        sub.add_argument('--qos-depth', metavar='N', type=int,
                         help='Queue size setting (overrides depth value of --qos-profile)')
        sub.add_argument('--qos-history', choices=qos.QoSHistoryPolicy.short_keys(),
                         help='History of samples setting (overrides --qos-profile)')
        sub.add_argument('--qos-reliability', choices=qos.QoSReliabilityPolicy.short_keys(),
                         help='Quality of service reliability setting (overrides '
                              '--qos-profile)')
        sub.add_argument('--qos-durability', choices=qos.QoSDurabilityPolicy.short_keys(),
                         help='Quality of service durability setting (overrides '
                              '--qos-profile)')

    sub = verb('list', 'Output a list of available topics', _list)
    sub.add_argument('-t', '--show-types', action='store_true',
                     help='Additionally show the topic type')
    sub.add_argument('-c', '--count-topics', action='store_true',
                     help='Only display the number of topics discovered')
    sub.add_argument('--include-hidden-topics', '-a', '--all', action='store_true',
                     help='Consider hidden topics as well')
    sub.add_argument('-v', '--verbose', action='store_true',
                     help='List full details about each topic')

    sub = verb('info', 'Print information about a topic', _info, timeout=True)
    sub.add_argument('topic_name', help="Name of the ROS topic to get info (e.g. '/chatter')")
    sub.add_argument('--verbose', '-v', action='store_true',
                     help='Prints detailed information like the node name, node namespace, '
                          'topic type, topic type hash, GUID, and QoS Profile of the '
                          'publishers and subscribers to this topic')

    sub = verb('type', "Print a topic's type", _type, timeout=True)
    sub.add_argument('topic_name', help="Name of the ROS topic to get type (e.g. '/chatter')")

    sub = verb('echo', 'Output messages from a topic', _echo, timeout=True)
    sub.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    sub.add_argument('message_type', nargs='?',
                     help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    add_qos(sub, ECHO_PROFILE)
    sub.add_argument('--csv', action='store_true',
                     help='Output all recursive fields separated by commas (e.g. for plotting)')
    sub.add_argument('--field', type=str, default=None,
                     help="Echo a selected field of a message. Use '.' to select sub-fields.")
    sub.add_argument('--full-length', '-f', action='store_true',
                     help='Output all elements for arrays, bytes, and string with a length > '
                          "'--truncate-length'")
    sub.add_argument('--truncate-length', '-l', type=base.non_negative_int,
                     default=DEFAULT_TRUNCATE_LENGTH,
                     help='The length to truncate arrays, bytes, and string to '
                          f'(default: {DEFAULT_TRUNCATE_LENGTH})')
    sub.add_argument('--no-arr', action='store_true', help="Don't print array fields of messages")
    sub.add_argument('--no-str', action='store_true',
                     help="Don't print string fields of messages")
    sub.add_argument('--flow-style', action='store_true',
                     help='Print collections in the block style (not available with csv format)')
    sub.add_argument('--once', action='store_true',
                     help='Print the first message received and then exit.')

    sub = verb('hz', 'Print the average receiving rate to screen', _hz)
    sub.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    sub.add_argument('--window', '-w', dest='window_size', type=base.positive_int,
                     default=DEFAULT_WINDOW_SIZE, metavar='WINDOW',
                     help='window size, in # of messages, for calculating rate '
                          f'(default: {DEFAULT_WINDOW_SIZE})')
    sub.add_argument('--wall-time', dest='use_wtime', default=False, action='store_true',
                     help='calculates rate using wall time which can be helpful when clock is '
                          'not published during simulation')

    sub = verb('pub', 'Publish a message to a topic', _pub)
    sub.add_argument('topic_name', help="Name of the ROS topic to publish to (e.g. '/chatter')")
    sub.add_argument('message_type', help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    sub.add_argument('values', nargs='?', default='{}',
                     help='Values to fill the message with in YAML format (e.g. "data: Hello '
                          'World"), otherwise the message will be published with default '
                          'values')
    sub.add_argument('-r', '--rate', metavar='N', type=base.positive_float, default=1.0,
                     help='Publishing rate in Hz (default: 1)')
    sub.add_argument('-p', '--print', metavar='N', type=int, default=1,
                     help='Only print every N-th published message (default: 1)')
    group = sub.add_mutually_exclusive_group()
    group.add_argument('-1', '--once', action='store_true', help='Publish one message and exit')
    group.add_argument('-t', '--times', type=base.non_negative_int, default=0,
                       help='Publish this number of times and then exit')
    sub.add_argument('-w', '--wait-matching-subscriptions', type=base.non_negative_int,
                     default=None,
                     help='Wait until finding the specified number of matching subscriptions. '
                          'Defaults to 1 when using "-1"/"--once"/"--times", otherwise 0.')
    sub.add_argument('--keep-alive', metavar='N', type=base.positive_float, default=0.1,
                     help='Keep publishing node alive for N seconds after the last msg '
                          '(default: 0.1)')
    sub.add_argument('-n', '--node-name', help='Name of the created publishing node')
    add_qos(sub, 'default')
    parser.set_defaults(_verbs_parser=parser)


def main(args):
    """Run the selected verb, or print the command help."""
    if getattr(args, '_verb_main', None) is None:
        args._verbs_parser.print_help()
        return 0
    from rclpy.executors import ExternalShutdownException
    try:
        return args._verb_main(args)
    except ExternalShutdownException:
        return 0


def qos_from_args(args, default_profile):
    """Return the QoSProfile of ``--qos-*`` (None when no option was given)."""
    import rclpy.qos as qos
    given = [args.qos_profile, args.qos_depth, args.qos_history, args.qos_reliability,
             args.qos_durability]
    if all(v is None for v in given):
        return None
    profile = qos.QoSPresetProfiles.get_from_short_key(args.qos_profile or default_profile)
    profile = qos.QoSProfile(**{k: getattr(profile, k) for k in (
        'history', 'depth', 'reliability', 'durability', 'lifespan', 'deadline',
        'liveliness', 'liveliness_lease_duration')})
    if args.qos_reliability:
        profile.reliability = qos.QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
    if args.qos_durability:
        profile.durability = qos.QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
    if args.qos_history:
        profile.history = qos.QoSHistoryPolicy.get_from_short_key(args.qos_history)
    if args.qos_depth is not None and args.qos_depth >= 0:
        profile.depth = args.qos_depth
    elif profile.durability == qos.QoSDurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 0:
        profile.depth = 1
    return profile


def _names_and_types(cli, include_hidden=True):
    return [(n, t) for n, t in cli.node.get_topic_names_and_types()
            if include_hidden or not base.is_hidden_name(n)]


def _expand(cli, topic_name):
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    try:
        expanded = expand_topic_name(topic_name, cli.node.get_name(), cli.node.get_namespace())
        validate_full_topic_name(expanded)
    except Exception as exc:  # ValueError or InvalidTopicNameException
        raise RuntimeError(str(exc).splitlines()[0])
    return expanded


def _topic_types(cli, topic_name, timeout):
    """Poll the graph up to ``timeout`` for the topic; return its types or None."""
    expanded = _expand(cli, topic_name)

    def lookup():
        for name, types in _names_and_types(cli):
            if name == expanded:
                return types
        return None
    return cli.poll(lookup, timeout)


def _msg_class(cli, topic_name, timeout):
    types = _topic_types(cli, topic_name, timeout)
    if not types:
        print(f'WARNING: topic [{topic_name}] does not appear to be published yet')
        return None
    if len(types) > 1:
        raise RuntimeError(f"Cannot echo topic '{topic_name}', as it contains more than one "
                           f"type: [{', '.join(types)}]")
    try:
        return msgconv.get_message(types[0])
    except ValueError:
        raise RuntimeError('The passed message type is invalid')


def _list(args):
    with base.CliNode(args) as cli:
        topics = sorted(_names_and_types(cli, args.include_hidden_topics))
        counts = {n: (cli.node.count_publishers(n), cli.node.count_subscribers(n))
                  for n, _ in topics} if args.verbose else {}
    if args.count_topics:
        print(len(topics))
    elif args.verbose and topics:
        for index, kind in ((0, 'publisher'), (1, 'subscriber')):
            lines = [('Published' if index == 0 else 'Subscribed') + ' topics:']
            for name, types in topics:
                count = counts[name][index]
                if count:
                    lines.append(f' * {name} [{", ".join(types)}] {count} {kind}'
                                 + ('s' if count > 1 else ''))
            print('\n'.join(lines) + '\n')
    else:
        for name, types in topics:
            print(f'{name} [{", ".join(types)}]' if args.show_types else name)
    return 0


def _info(args):
    end = '\n\n' if args.verbose else '\n'
    with base.CliNode(args, spin=False) as cli:
        types = cli.poll(lambda: dict(_names_and_types(cli)).get(args.topic_name),
                         max(args.spin_time, args.timeout))
        if types is None:
            return f"Unknown topic '{args.topic_name}'"
        _settle(cli, lambda: (cli.node.count_publishers(args.topic_name),
                              cli.node.count_subscribers(args.topic_name)))
        node = cli.node
        print('Type: %s' % (types[0] if len(types) == 1 else types), end=end)
        print('Publisher count: %d' % node.count_publishers(args.topic_name), end=end)
        if args.verbose:
            for info in node.get_publishers_info_by_topic(args.topic_name):
                print(info, end=end)
        print('Subscription count: %d' % node.count_subscribers(args.topic_name), end=end)
        if args.verbose:
            for info in node.get_subscriptions_info_by_topic(args.topic_name):
                print(info, end=end)
    return 0


def _settle(cli, measure, quiet=0.3, limit=2.0):
    """Spin until ``measure()`` has not changed for ``quiet`` s (endpoints arrive in bursts)."""
    state = {'value': measure(), 'since': time.monotonic()}

    def quiet_now():
        value, now = measure(), time.monotonic()
        if value != state['value']:
            state.update(value=value, since=now)
        return now - state['since'] >= quiet
    cli.poll(quiet_now, limit, period=0.05)


def _type(args):
    with base.CliNode(args, spin=False) as cli:
        types = _topic_types(cli, args.topic_name, max(args.spin_time, args.timeout))
    if not types:
        return 1
    for name in types:
        print(name)
    return 0


def _adapted_qos(cli, topic_name):
    """ros2topic echo's default: sensor_data, adapted to what the publishers offer."""
    import rclpy.qos as qos
    profile = qos.QoSPresetProfiles.get_from_short_key(ECHO_PROFILE)
    profile = qos.QoSProfile(history=profile.history, depth=profile.depth,
                             reliability=profile.reliability, durability=profile.durability)
    infos = cli.node.get_publishers_info_by_topic(topic_name)
    if not infos:
        return profile
    reliable = sum(i.qos_profile.reliability == qos.QoSReliabilityPolicy.RELIABLE
                   for i in infos)
    transient = sum(i.qos_profile.durability == qos.QoSDurabilityPolicy.TRANSIENT_LOCAL
                    for i in infos)
    if reliable == len(infos):
        profile.reliability = qos.QoSReliabilityPolicy.RELIABLE
    else:
        if reliable:
            print('Some, but not all, publishers are offering QoSReliabilityPolicy.RELIABLE. '
                  'Falling back to QoSReliabilityPolicy.BEST_EFFORT as it will connect to all '
                  'publishers')
        profile.reliability = qos.QoSReliabilityPolicy.BEST_EFFORT
    if transient == len(infos):
        profile.durability = qos.QoSDurabilityPolicy.TRANSIENT_LOCAL
    else:
        if transient:
            print('Some, but not all, publishers are offering '
                  'QoSDurabilityPolicy.TRANSIENT_LOCAL. Falling back to '
                  'QoSDurabilityPolicy.VOLATILE as it will connect to all publishers')
        profile.durability = qos.QoSDurabilityPolicy.VOLATILE
    return profile


def _echo(args):
    import rclpy
    from rclpy.task import Future
    field = None
    if args.field is not None:
        field = [f for f in args.field.split('.') if f]
        if not field:
            return f"Invalid field value '{args.field}'"
    truncate = None if args.full_length else args.truncate_length
    with base.CliNode(args, spin=args.message_type is not None) as cli:
        if args.message_type is None:
            msg_class = _msg_class(cli, args.topic_name, max(args.spin_time, args.timeout))
            if msg_class is None:
                return 'Could not determine the type for the passed topic'
        else:
            try:
                msg_class = msgconv.get_message(args.message_type)
            except ValueError as exc:
                return str(exc)
        profile = qos_from_args(args, ECHO_PROFILE) or _adapted_qos(cli, args.topic_name)
        done = Future() if args.once else None
        failure = []

        def callback(msg):
            if done is not None and done.done():
                return
            sub = msg
            for name in field or []:
                if not hasattr(sub, name):
                    failure.append(f"Invalid field '{'.'.join(field)}': "
                                   f"'{type(sub).__name__}' object has no attribute '{name}'")
                    if done is not None:
                        done.set_result(False)
                    return
                sub = getattr(sub, name)
            if hasattr(sub, 'get_fields_and_field_types'):
                if args.csv:
                    print(msgconv.message_to_csv(sub, truncate_length=truncate,
                                                 no_arr=args.no_arr, no_str=args.no_str))
                else:
                    print(msgconv.message_to_yaml(
                        sub, truncate_length=truncate, no_arr=args.no_arr, no_str=args.no_str,
                        flow_style=args.flow_style), end='---\n')
            else:
                print(sub) if args.csv else print(sub, end='\n---\n')
            sys.stdout.flush()
            if done is not None:
                done.set_result(True)

        cli.node.create_subscription(msg_class, args.topic_name, callback, profile)
        if done is not None:
            rclpy.spin_until_future_complete(cli.node, done)
        else:
            while rclpy.ok() and not failure:
                rclpy.spin_once(cli.node, timeout_sec=0.5)
    return failure[0] if failure else 0


class RateMeter:
    """ros2topic hz's statistics: inter-arrival times over a window, printed once a second."""

    def __init__(self, clock, window_size):
        self._clock = clock
        self._window = window_size
        self._lock = threading.Lock()
        self._t0 = -1
        self._tn = 0
        self._times = []
        self._last_printed = 0

    def on_message(self, _msg):
        """Record the arrival time of one message."""
        with self._lock:
            now = self._clock.now().nanoseconds
            if now == 0:
                if self._times:
                    print('time has reset, resetting counters')
                    self._times = []
                return
            if self._t0 < 0 or self._t0 > now:
                self._t0 = self._tn = now
                self._times = []
            else:
                self._times.append(now - self._tn)
                self._tn = now
            if len(self._times) > self._window:
                self._times.pop(0)

    def statistics(self):
        """Return ``(rate, min, max, std, n)`` in ns units once per second, else None."""
        with self._lock:
            if not self._times:
                return None
            if self._last_printed == 0:
                self._last_printed = self._tn
                return None
            if self._tn < self._last_printed + 1e9:
                return None
            n = len(self._times)
            mean = sum(self._times) / n
            std = math.sqrt(sum((x - mean) ** 2 for x in self._times) / n)
            self._last_printed = self._tn
            return (1.0 / mean if mean > 0.0 else 0.0, min(self._times), max(self._times),
                    std, n)


def format_rate(rate, min_delta, max_delta, std_dev, window):
    """Return ros2topic hz's two-line report (inputs in ns, rate in 1/ns)."""
    return ('average rate: %.3f\n\tmin: %.3fs max: %.3fs std dev: %.5fs window: %s'
            % (rate * 1e9, min_delta * 1e-9, max_delta * 1e-9, std_dev * 1e-9, window))


def _hz(args):
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.qos import qos_profile_sensor_data
    with base.CliNode(args) as cli:
        msg_class = _msg_class(cli, args.topic_name, 0.0)
        while msg_class is None and rclpy.ok():   # ros2topic hz waits for the topic
            cli.spin_for(0.1)
            if _topic_types(cli, args.topic_name, 0.0):
                msg_class = _msg_class(cli, args.topic_name, 0.0)
        clock = Clock(clock_type=ClockType.SYSTEM_TIME) if args.use_wtime \
            else cli.node.get_clock()
        meter = RateMeter(clock, args.window_size)
        cli.node.create_subscription(msg_class, args.topic_name, meter.on_message,
                                     qos_profile_sensor_data, raw=True)
        while rclpy.ok():
            rclpy.spin_once(cli.node, timeout_sec=0.1)
            stats = meter.statistics()
            if stats is not None:
                print(format_rate(*stats))
                sys.stdout.flush()
    return 0


def _pub(args):
    import rclpy
    import rclpy.qos as qos
    try:
        msg_class = msgconv.get_message(args.message_type)
    except ValueError as exc:
        return str(exc)
    try:
        values = yaml.safe_load(args.values)
    except yaml.YAMLError as exc:
        return f'The passed value is not valid YAML: {str(exc).splitlines()[0]}'
    if not isinstance(values, dict):
        return 'The passed value needs to be a dictionary in YAML format'
    msg = msg_class()
    try:
        setters = msgconv.set_message_fields(msg, values, expand_header_auto=True,
                                             expand_time_now=True)
    except Exception as exc:
        return f'Failed to populate field: {exc}'
    times = 1 if args.once else args.times
    wait_for = args.wait_matching_subscriptions
    if wait_for is None:
        wait_for = 1 if times else 0
    profile = qos_from_args(args, 'default') or qos.qos_profile_default
    with base.CliNode(args, node_name=args.node_name) as cli:
        node = cli.node
        pub = node.create_publisher(msg_class, args.topic_name, profile)
        tick = 0
        while pub.get_subscription_count() < wait_for and rclpy.ok():
            if tick % 10 == 0:
                print(f'Waiting for at least {wait_for} matching subscription(s)...')
                sys.stdout.flush()
            tick += 1
            cli.spin_for(0.1)
        print('publisher: beginning loop')
        count = 0

        def publish():
            nonlocal count
            stamp = node.get_clock().now().to_msg()
            for setter in setters:
                setter(stamp)
            count += 1
            if args.print and count % args.print == 0:
                print('publishing #%d: %r\n' % (count, msg))
                sys.stdout.flush()
            pub.publish(msg)

        publish()
        if times != 1:
            timer = node.create_timer(1.0 / args.rate, publish)
            while rclpy.ok() and (times == 0 or count < times):
                rclpy.spin_once(node, timeout_sec=0.1)
            node.destroy_timer(timer)
        time.sleep(args.keep_alive)
    return 0
