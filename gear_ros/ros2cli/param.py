"""
``ros2 param list|get|set|describe|dump|load`` over the standard rcl_interfaces services.

Works with any ROS 2 node: the node is looked up in the graph (polled up to ``--timeout``),
then ``/<node>/list_parameters``, ``get_parameters``, ``set_parameters``,
``describe_parameters`` and ``get_parameter_types`` are called. Values on the command line
are typed as ros2cli types them (``yaml.safe_load``: ``1`` INTEGER, ``1.0`` DOUBLE, ``true``
BOOL, ``[..]`` arrays, anything else STRING); output strings are ros2cli Jazzy's.
"""
import re
import sys

from gear_ros.ros2cli import base
import yaml

TYPE_STRINGS = {
    0: 'not set', 1: 'boolean', 2: 'integer', 3: 'double', 4: 'string', 5: 'byte array',
    6: 'boolean array', 7: 'integer array', 8: 'double array', 9: 'string array',
}

# ParameterType -> (field of ParameterValue, label of ``ros2 param get``)
GET_LABELS = {
    1: ('bool_value', 'Boolean value is:'),
    2: ('integer_value', 'Integer value is:'),
    3: ('double_value', 'Double value is:'),
    4: ('string_value', 'String value is:'),
    5: ('byte_array_value', 'Byte values are:'),
    6: ('bool_array_value', 'Boolean values are:'),
    7: ('integer_array_value', 'Integer values are:'),
    8: ('double_array_value', 'Double values are:'),
    9: ('string_array_value', 'String values are:'),
}


def parse_value(text):
    """Return an ``rcl_interfaces/ParameterValue`` typed from ``text`` as ros2cli does."""
    from rcl_interfaces.msg import ParameterType, ParameterValue
    value = ParameterValue()
    try:
        parsed = yaml.safe_load(text)
    except yaml.YAMLError:
        parsed = text
    if isinstance(parsed, bool):
        value.type, value.bool_value = ParameterType.PARAMETER_BOOL, parsed
    elif isinstance(parsed, int):
        value.type, value.integer_value = ParameterType.PARAMETER_INTEGER, parsed
    elif isinstance(parsed, float):
        value.type, value.double_value = ParameterType.PARAMETER_DOUBLE, parsed
    elif isinstance(parsed, list) and all(isinstance(v, bool) for v in parsed):
        value.type, value.bool_array_value = ParameterType.PARAMETER_BOOL_ARRAY, parsed
    elif isinstance(parsed, list) and all(isinstance(v, int) for v in parsed):
        value.type, value.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, parsed
    elif isinstance(parsed, list) and all(isinstance(v, float) for v in parsed):
        value.type, value.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, parsed
    elif isinstance(parsed, list) and all(isinstance(v, str) for v in parsed):
        value.type, value.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, parsed
    else:
        value.type = ParameterType.PARAMETER_STRING
        value.string_value = parsed if isinstance(parsed, str) else text
    return value


def python_value(parameter_value):
    """Return the plain Python value of a ParameterValue (None when not set)."""
    entry = GET_LABELS.get(parameter_value.type)
    if entry is None:
        return None
    value = getattr(parameter_value, entry[0])
    return value if entry[0] in ('bool_value', 'integer_value', 'double_value',
                                 'string_value') else list(value)


def add_arguments(parser):
    """Add the param verbs."""
    verbs = parser.add_subparsers(title='Commands', dest='_verb', metavar='')

    def verb(name, text, func, node_optional=False, hidden_flags=('--include-hidden-nodes',)):
        sub = verbs.add_parser(name, help=text, description=text)
        base.add_node_arguments(sub, timeout=True)
        sub.add_argument('node_name', nargs='?' if node_optional else None,
                         help='Name of the ROS node')
        sub.add_argument(*hidden_flags, dest='include_hidden_nodes', action='store_true',
                         help='Consider hidden nodes as well')
        sub.add_argument('--service-timeout', metavar='N', type=base.positive_float,
                         default=None,
                         help='Maximum time to wait for service response in seconds '
                              '(default: waits indefinitely)')
        sub.set_defaults(_verb_main=func)
        return sub

    sub = verb('list', 'Output a list of available parameters', _list, node_optional=True)
    sub.add_argument('--param-prefixes', nargs='+', default=[],
                     help='Only list parameters with the provided prefixes')
    sub.add_argument('--param-type', action='store_true',
                     help='Print parameter types with parameter names')
    sub.add_argument('--filter', metavar='FILTER_REGEX', default=None,
                     help='Only list parameters that match the regular expression')
    sub = verb('get', 'Get parameter', _get)
    sub.add_argument('parameter_name', help='Name of the parameter')
    sub.add_argument('--hide-type', action='store_true', help='Hide the type information')
    sub = verb('set', 'Set parameter', _set)
    sub.add_argument('parameter_name', help='Name of the parameter')
    sub.add_argument('value', help='Value of the parameter')
    sub = verb('describe', 'Show descriptive information about declared parameters',
               _describe)
    sub.add_argument('parameter_names', nargs='+', help='Names of the parameters')
    verb('dump', 'Show all of the parameters of a node in a YAML file format', _dump,
         hidden_flags=('--include-hidden-nodes', '-a', '--all'))
    sub = verb('load', 'Load parameter file for a node', _load)
    sub.add_argument('parameter_file', help='Parameter file')
    sub.add_argument('--use-wildcard', action='store_true',
                     help="Load parameters in the '/**' namespace into the node")
    parser.set_defaults(_verbs_parser=parser)


def main(args):
    """Run the selected verb, or print the command help."""
    if getattr(args, '_verb_main', None) is None:
        args._verbs_parser.print_help()
        return 0
    if args.node_name is not None:
        args.node_name = base.absolute_node_name(args.node_name)
    return args._verb_main(args)


class _Remote:
    """An AsyncParameterClient bound to a found node, with blocking calls."""

    def __init__(self, cli, node_name, service_timeout):
        from rclpy.parameter_client import AsyncParameterClient
        self._cli = cli
        self._timeout = service_timeout
        self.client = AsyncParameterClient(cli.node, node_name)
        if not cli.poll(self.client.services_are_ready, base.SERVICE_WAIT):
            raise RuntimeError('Could not reach parameter services')

    def call(self, future):
        return self._cli.spin_until(future, self._timeout)


def _open(args):
    cli = base.CliNode(args, spin=False)
    if not cli.wait_for_node(args.node_name, args.include_hidden_nodes, args.timeout):
        cli.__exit__(None, None, None)
        return None, None
    try:
        return cli, _Remote(cli, args.node_name, args.service_timeout)
    except BaseException:
        cli.__exit__(None, None, None)
        raise


def _get(args):
    cli, remote = _open(args)
    if cli is None:
        return 'Node not found'
    with cli:
        response = remote.call(remote.client.get_parameters([args.parameter_name]))
    if not response.values:
        return 'Parameter not set'
    pvalue = response.values[0]
    if pvalue.type == 0:
        label, value = 'Parameter not set.', None
    elif pvalue.type in GET_LABELS:
        field, label = GET_LABELS[pvalue.type]
        value = getattr(pvalue, field)
    else:
        return f"Unknown parameter type '{pvalue.type}'"
    if args.hide_type:
        print(value)
    elif value is None:
        print(label)
    else:
        print(label, value)
    return 0


def _set(args):
    from rcl_interfaces.msg import Parameter
    cli, remote = _open(args)
    if cli is None:
        return 'Node not found'
    parameter = Parameter(name=args.parameter_name, value=parse_value(args.value))
    with cli:
        response = remote.call(remote.client.set_parameters([parameter]))
    result = response.results[0]
    if result.successful:
        print('Set parameter successful' + (': ' + result.reason if result.reason else ''))
    else:
        print('Setting parameter failed' + (': ' + result.reason if result.reason else ''),
              file=sys.stderr)
    return 0


def _describe(args):
    cli, remote = _open(args)
    if cli is None:
        return 'Node not found'
    with cli:
        response = remote.call(remote.client.describe_parameters(args.parameter_names))
    for descriptor in response.descriptors:
        print(format_descriptor(descriptor), end='')
    return 0


def format_descriptor(descriptor):
    """Return ``ros2 param describe``'s text for one ParameterDescriptor."""
    lines = [f'Parameter name: {descriptor.name}',
             f'  Type: {TYPE_STRINGS.get(descriptor.type, "unknown")}']
    if descriptor.description:
        lines.append(f'  Description: {descriptor.description}')
    lines.append('  Constraints:')
    if descriptor.read_only:
        lines.append('    Read only: true')
    ranges = list(descriptor.floating_point_range) + list(descriptor.integer_range)
    if ranges:
        lines.append(f'    Min value: {ranges[0].from_value}')
        lines.append(f'    Max value: {ranges[0].to_value}')
        if ranges[0].step:
            lines.append(f'    Step: {ranges[0].step}')
    if descriptor.additional_constraints:
        lines.append(f'    Additional constraints: {descriptor.additional_constraints}')
    return '\n'.join(lines) + '\n'


def _list(args):
    pattern = None
    if args.filter is not None:
        try:
            pattern = re.compile(args.filter)
        except re.error as exc:
            return f"Invalid regex '{args.filter}': {exc}"
    with base.CliNode(args, spin=not args.node_name) as cli:
        if args.node_name:
            if not cli.wait_for_node(args.node_name, args.include_hidden_nodes, args.timeout):
                return 'Node not found'
            targets = [args.node_name]
        else:
            services = {name for name, _ in cli.node.get_service_names_and_types()}
            targets = [n for n in cli.node_names(args.include_hidden_nodes)
                       if f'{n}/list_parameters' in services]
        for target in targets:
            try:
                remote = _Remote(cli, target, args.service_timeout)
                names = sorted(remote.call(
                    remote.client.list_parameters(args.param_prefixes)).result.names)
                types = {}
                if args.param_type and names:
                    answer = remote.call(remote.client.get_parameter_types(names))
                    types = dict(zip(names, answer.types))
            except RuntimeError as exc:
                print(f"Exception while calling service of node '{target}': {exc}",
                      file=sys.stderr)
                continue
            if not args.node_name:
                print(f'{target}:')
            for name in names:
                if pattern is not None and not pattern.search(name):
                    continue
                if args.param_type:
                    print(f'  {name} (type: {TYPE_STRINGS.get(types.get(name), "unknown")})')
                else:
                    print(f'  {name}')
    return 0


def nest(flat):
    """Turn ``{'a.b': 1}`` into ``{'a': {'b': 1}}`` as ``ros2 param dump`` writes it."""
    tree = {}
    for name, value in flat.items():
        *parents, leaf = name.split('.')
        level = tree
        for part in parents:
            level = level.setdefault(part, {})
        level[leaf] = value
    return tree


def dump_text(node_name, flat):
    """Return the YAML document ``ros2 param dump`` prints for ``{name: value}``."""
    return yaml.dump({node_name: {'ros__parameters': nest(flat)}}, default_flow_style=False)


def _dump(args):
    cli, remote = _open(args)
    if cli is None:
        return 'Node not found'
    with cli:
        names = sorted(remote.call(remote.client.list_parameters()).result.names)
        values = remote.call(remote.client.get_parameters(names)).values if names else []
    print(dump_text(args.node_name, dict(zip(names, (python_value(v) for v in values)))))
    return 0


MAX_FILE_BYTES = 1 << 20       # a parameter file larger than 1 MiB is refused unread
MAX_YAML_NODES = 100_000       # scalars, sequences and mappings in the document
MAX_YAML_DEPTH = 64            # nested sequences and mappings


def read_parameter_yaml(path):
    """
    Return the YAML document of a parameter file, bounded in size and in what it expands to.

    Refused with a one-line ``RuntimeError``: a file over ``MAX_FILE_BYTES``, one that is not
    UTF-8 text (a binary file), YAML aliases (``*name``: a few hundred bytes of nested aliases
    expand to gigabytes, the "billion laughs"), more than ``MAX_YAML_NODES`` nodes, nesting
    deeper than ``MAX_YAML_DEPTH``, or YAML that does not parse.
    """
    try:
        with open(path, 'rb') as stream:
            data = stream.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise RuntimeError(f"Cannot read parameter file '{path}': {exc.strerror}")
    if len(data) > MAX_FILE_BYTES:
        raise RuntimeError(f"Parameter file '{path}' is larger than the limit of "
                           f'{MAX_FILE_BYTES} bytes')
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise RuntimeError(f"Parameter file '{path}' is not a text file (not UTF-8 at byte "
                           f'{exc.start})')
    if '\0' in text:
        raise RuntimeError(f"Parameter file '{path}' is not a text file (it holds NUL bytes)")
    try:
        nodes = depth = 0
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                depth += 1
                if depth > MAX_YAML_DEPTH:
                    raise RuntimeError(f"Parameter file '{path}' is nested deeper than "
                                       f'{MAX_YAML_DEPTH} levels')
            elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                depth -= 1
            if isinstance(event, yaml.AliasEvent):
                mark = event.start_mark
                raise RuntimeError(f"Parameter file '{path}' uses a YAML alias (*{event.anchor}"
                                   f', line {mark.line + 1}): aliases are not allowed')
            if isinstance(event, (yaml.ScalarEvent, yaml.SequenceStartEvent,
                                  yaml.MappingStartEvent)):
                nodes += 1
                if nodes > MAX_YAML_NODES:
                    raise RuntimeError(f"Parameter file '{path}' has more than "
                                       f'{MAX_YAML_NODES} YAML nodes')
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RuntimeError(f"Parameter file '{path}' is not valid YAML: "
                           f'{str(exc).splitlines()[0]}')


def parameters_from_file(path, node_name, use_wildcard=False):
    """Return ``[rcl_interfaces/Parameter]`` for ``node_name`` from a ros2 param YAML file."""
    from rcl_interfaces.msg import Parameter
    document = read_parameter_yaml(path)
    if not isinstance(document, dict):
        raise RuntimeError(f"Parameter file '{path}' is not a valid ROS parameter file")
    keys = []
    if use_wildcard and '/**' in document:
        keys.append('/**')
    keys += [k for k in (node_name, node_name.lstrip('/')) if k in document][:1]
    if not keys:
        raise RuntimeError(f'Param file does not contain parameters for {node_name}, '
                           f'only for nodes: {list(document.keys())}')
    flat = {}
    for key in keys:
        section = document[key]
        if not isinstance(section, dict) or 'ros__parameters' not in section:
            raise RuntimeError(f'YAML file is not a valid ROS parameter file for node {key}')
        flat.update(_flatten('', section['ros__parameters'] or {}))
    return [Parameter(name=name, value=parse_value(str(value))) for name, value in flat.items()]


def _flatten(prefix, tree):
    flat = {}
    for name, value in tree.items():
        if isinstance(value, dict):
            flat.update(_flatten(f'{prefix}{name}.', value))
        else:
            flat[f'{prefix}{name}'] = value
    return flat


def _load(args):
    parameters = parameters_from_file(args.parameter_file, args.node_name, args.use_wildcard)
    cli, remote = _open(args)
    if cli is None:
        return 'Node not found'
    with cli:
        response = remote.call(remote.client.set_parameters(parameters))
    for parameter, result in zip(parameters, response.results):
        reason = ': ' + result.reason if result.reason else ''
        if result.successful:
            print(f'Set parameter {parameter.name} successful{reason}')
        else:
            print(f'Set parameter {parameter.name} failed{reason}', file=sys.stderr)
    return 0
