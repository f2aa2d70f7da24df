"""
A ``ros2`` command for pip-only installs: ros2cli's syntax, output and exit codes.

The real ros2cli, launch and rosbag2 have no PyPI wheels, so this package provides the verbs
gear_ros users need (``run``, ``param``, ``topic``, ``node``, ``pkg``, ``bag``) with the
argument names, messages and exit codes of ros2cli Jazzy: argparse errors exit 2, a failed
verb prints one line to stderr and exits 1 (ros2cli returns the message to ``sys.exit``).
Ctrl-C ends any verb, spinning ones (echo, hz, pub) included, with exit code 2
(``signal.SIGINT``: ros2cli's ``main`` turns the KeyboardInterrupt into it, and its echo and hz
do not catch it either); ``ros2 run`` and ``ros2 bag`` exit as the node they run does.
There is no daemon: ``--no-daemon`` is accepted and every verb discovers the graph directly.
Only the selected command's module is imported, so ``ros2 run`` never loads rclpy.
"""
import argparse
import importlib
import os
import signal
import sys

COMMANDS = {
    'bag': 'Various rosbag related sub-commands (MCAP via gear_ros)',
    'node': 'Various node related sub-commands',
    'param': 'Various param related sub-commands',
    'pkg': 'Various package related sub-commands',
    'run': 'Run a package specific executable',
    'topic': 'Various topic related sub-commands',
}


def _selected_command(argv):
    for token in argv:
        if not token.startswith('-'):
            return token if token in COMMANDS else None
    return None


def build_parser(argv):
    """Return the top-level parser; only the command named in ``argv`` gets its arguments."""
    parser = argparse.ArgumentParser(
        prog='ros2',
        description='ros2 is an extensible command-line tool for ROS 2 '
                    '(gear_ros pip-only subset).',
        formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(
        title='Commands', dest='_command', metavar='Call `ros2 <command> -h` for more detail')
    selected = _selected_command(argv)
    for name, text in sorted(COMMANDS.items()):
        sub = commands.add_parser(name, help=text, description=text)
        if name == selected:
            module = importlib.import_module(f'{__name__}.{name}')
            module.add_arguments(sub)
            sub.set_defaults(_main=module.main, _parser=sub)
    return parser


def main(argv=None):
    """Run ``ros2 <command> ...``; return an exit code or a message (exit 1 via sys.exit)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if getattr(args, '_main', None) is None:
        parser.print_help()
        return 0
    try:
        return args._main(args)
    except KeyboardInterrupt:
        return signal.SIGINT
    except RuntimeError as exc:
        return str(exc)
    except BrokenPipeError:                 # `ros2 topic echo ... | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
