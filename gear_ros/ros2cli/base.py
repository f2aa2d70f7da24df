"""
Shared pieces of the verbs: the command-line node, graph polling and argument helpers.

ros2cli's ``DirectNode`` spins for ``--spin-time`` (default 0.5 s) so that discovery can
happen. Without a daemon that is all the graph a verb would see, so verbs that address one
node (param, node info) also poll the graph up to ``--timeout`` seconds before they answer
``Node not found``: a node that exists is normally seen well before that.
"""
import argparse
import os
import time

DEFAULT_SPIN_TIME = 0.5      # ros2cli.node.direct.DEFAULT_TIMEOUT
DEFAULT_NODE_TIMEOUT = 5.0   # ours: no daemon has seen the graph before we start
SERVICE_WAIT = 5.0           # ros2param.api.busy_wait_client
HIDDEN_PREFIX = '_'


def run_verb(args):
    """Run the verb the command line selected, or print the command's help (exit code 0)."""
    if getattr(args, '_verb_main', None) is None:
        args._verbs_parser.print_help()
        return 0
    return args._verb_main(args)


def _argument_type(convert, accept, message):
    """
    Return an argparse type: ``convert(text)``, accepted when ``accept(value)`` holds.

    ``message`` (formatted with ``text``) is ros2cli's wording for the verb's option.
    """
    def parse(text):
        try:
            value = convert(text)
        except ValueError:
            value = None
        if value is None or not accept(value):
            raise argparse.ArgumentTypeError(message.format(text=text))
        return value
    return parse


non_negative_float = _argument_type(
    float, lambda v: v >= 0.0, "invalid non-negative float value: '{text}'")
positive_float = _argument_type(float, lambda v: v > 0.0, "invalid positive float value: '{text}'")
# ros2topic's unsigned_int and hz's positive_int.
non_negative_int = _argument_type(int, lambda v: v >= 0, 'value must be non-negative integer')
positive_int = _argument_type(int, lambda v: v > 0, 'value must be a positive integer')


def add_node_arguments(parser, timeout=False):
    """Add ros2cli's ``--spin-time`` and ``--no-daemon`` (and our ``--timeout`` if asked)."""
    parser.add_argument(
        '--spin-time', type=non_negative_float, default=DEFAULT_SPIN_TIME,
        help='Spin time to wait for discovery (in seconds)')
    parser.add_argument(
        '--no-daemon', action='store_true',
        help='Do not spawn nor use an already running daemon (there is none here: always '
             'direct discovery)')
    if timeout:
        parser.add_argument(
            '--timeout', metavar='N', type=non_negative_float, default=DEFAULT_NODE_TIMEOUT,
            help='Wait up to N seconds for the node or topic to be discovered '
                 '(default %(default)s sec)')


def absolute_node_name(name):
    """Return ``name`` with a leading slash (ros2node.api.get_absolute_node_name)."""
    if not name:
        return None
    return name if name.startswith('/') else '/' + name


def split_node_name(full_name):
    """Return ``(namespace, basename)`` of an absolute node name."""
    namespace, base = full_name.rsplit('/', 1)
    return (namespace or '/', base)


def is_hidden_name(name):
    """Return True if any part of a graph name starts with ``_``."""
    return any(part.startswith(HIDDEN_PREFIX) for part in name.split('/'))


class CliNode:
    """
    A hidden rclpy node that has spun ``args.spin_time`` seconds for discovery.

    Verbs that then poll the graph for what they need pass ``spin=False``: they answer as soon
    as it is there, or after ``max(spin_time, timeout)``.
    """

    def __init__(self, args, node_name=None, spin=True):
        from gear_ros import rosenv
        rosenv.apply_defaults()
        import rclpy
        self._rclpy = rclpy
        rclpy.init()
        name = node_name or f'_ros2cli_{os.getpid()}'
        try:
            self.node = rclpy.create_node(name, start_parameter_services=False)
        except Exception:
            rclpy.try_shutdown()
            raise
        self.spin_time = getattr(args, 'spin_time', DEFAULT_SPIN_TIME)
        if spin:
            self.spin_for(self.spin_time)

    def spin_for(self, seconds):
        """Process discovery and callbacks for ``seconds``."""
        deadline = time.monotonic() + seconds
        while self._rclpy.ok():
            left = deadline - time.monotonic()
            if left <= 0.0:
                break
            self._rclpy.spin_once(self.node, timeout_sec=min(left, 0.1))

    def poll(self, predicate, timeout, period=0.1):
        """Spin until ``predicate()`` is true or ``timeout`` passed; return its last value."""
        deadline = time.monotonic() + max(timeout, 0.0)
        while True:
            value = predicate()
            if value or time.monotonic() >= deadline or not self._rclpy.ok():
                return value
            self._rclpy.spin_once(self.node, timeout_sec=period)

    def node_names(self, include_hidden=False):
        """Return the sorted absolute names of the nodes in the graph."""
        names = []
        for name, namespace in self.node.get_node_names_and_namespaces():
            if not name or (not include_hidden and name.startswith(HIDDEN_PREFIX)):
                continue
            names.append(namespace + ('' if namespace.endswith('/') else '/') + name)
        return sorted(names)

    def wait_for_node(self, full_name, include_hidden=False, timeout=DEFAULT_NODE_TIMEOUT):
        """Poll the graph until ``full_name`` appears (up to ``max(spin_time, timeout)``)."""
        return bool(self.poll(
            lambda: full_name in self.node_names(include_hidden), max(self.spin_time, timeout)))

    def spin_until(self, future, timeout=None):
        """Spin until ``future`` is done (or ``timeout``); return its result or raise."""
        self._rclpy.spin_until_future_complete(self.node, future, timeout_sec=timeout)
        if not future.done():
            raise RuntimeError('Timed out waiting for a service response')
        if future.exception() is not None:
            raise RuntimeError(str(future.exception()))
        return future.result()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc_value, traceback):
        try:
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown()
