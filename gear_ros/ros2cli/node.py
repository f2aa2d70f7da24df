"""``ros2 node list|info`` from graph queries (ros2node's output format)."""
import sys
import time

from gear_ros.ros2cli import base

NONUNIQUE_WARNING = ('There are {num_nodes} nodes in the graph with the exact name '
                     '"{node_name}". You are seeing information about only one of them.')


def add_arguments(parser):
    """Add the node verbs."""
    verbs = parser.add_subparsers(title='Commands', dest='_verb', metavar='')
    sub = verbs.add_parser('list', help='Output a list of available nodes')
    base.add_node_arguments(sub)
    sub.add_argument('-a', '--all', action='store_true',
                     help='Display all nodes even hidden ones')
    sub.add_argument('-c', '--count-nodes', action='store_true',
                     help='Only display the number of nodes discovered')
    sub.set_defaults(_verb_main=_list)
    sub = verbs.add_parser('info', help='Output information about a node')
    base.add_node_arguments(sub, timeout=True)
    sub.add_argument('node_name', help='Fully qualified node name to request information')
    sub.add_argument('--include-hidden', action='store_true',
                     help='Display hidden topics, services, and actions as well')
    sub.set_defaults(_verb_main=_info)
    parser.set_defaults(_verbs_parser=parser)


main = base.run_verb      # the selected verb, or the command help


def _list(args):
    with base.CliNode(args) as cli:
        names = cli.node_names(include_hidden=args.all)
    if args.count_nodes:
        print(len(names))
    elif names:
        if len(set(names)) < len(names):
            print('WARNING: Be aware that there are nodes in the graph that share an exact '
                  'name, which can have unintended side effects.', file=sys.stderr)
        print(*names, sep='\n')
    return 0


def _section(title, names_and_types, include_hidden):
    shown = [(n, t) for n, t in names_and_types if include_hidden or not base.is_hidden_name(n)]
    lines = [f'  {title}:']
    lines += [f'    {name}: {", ".join(types)}' for name, types in shown] or ['']
    return lines


def _endpoint_count(node, name, namespace):
    return sum(len(query(name, namespace)) for query in (
        node.get_publisher_names_and_types_by_node, node.get_subscriber_names_and_types_by_node,
        node.get_service_names_and_types_by_node, node.get_client_names_and_types_by_node))


def _wait_for_endpoints(cli, name, namespace, timeout, settle=0.3):
    """
    Endpoint discovery lags node discovery (up to seconds): wait until it stops growing.

    Every rcl node has at least its ``/rosout`` publisher, so wait for a first endpoint, then
    until the count has not changed for ``settle`` seconds.
    """
    state = {'count': 0, 'since': time.monotonic()}

    def settled():
        count = _endpoint_count(cli.node, name, namespace)
        now = time.monotonic()
        if count != state['count']:
            state.update(count=count, since=now)
        return count > 0 and now - state['since'] >= settle
    cli.poll(settled, timeout, period=0.05)


def _info(args):
    from rclpy.action import graph as action_graph
    with base.CliNode(args, spin=False) as cli:
        cli.wait_for_node(args.node_name, args.include_hidden, args.timeout)
        count = cli.node_names(args.include_hidden).count(args.node_name)
        if count == 0:
            return f"Unable to find node '{args.node_name}'"
        if count > 1:
            print(NONUNIQUE_WARNING.format(num_nodes=count, node_name=args.node_name),
                  file=sys.stderr)
        namespace, name = base.split_node_name(args.node_name)
        node = cli.node
        _wait_for_endpoints(cli, name, namespace, max(args.spin_time, args.timeout))
        lines = [args.node_name]
        lines += _section('Subscribers', node.get_subscriber_names_and_types_by_node(
            name, namespace), args.include_hidden)
        lines += _section('Publishers', node.get_publisher_names_and_types_by_node(
            name, namespace), args.include_hidden)
        lines += _section('Service Servers', node.get_service_names_and_types_by_node(
            name, namespace), args.include_hidden)
        lines += _section('Service Clients', node.get_client_names_and_types_by_node(
            name, namespace), args.include_hidden)
        lines += _section('Action Servers', action_graph.get_action_server_names_and_types_by_node(
            node, name, namespace), args.include_hidden)
        lines += _section('Action Clients', action_graph.get_action_client_names_and_types_by_node(
            node, name, namespace), args.include_hidden)
    print('\n'.join(lines))
    return 0
