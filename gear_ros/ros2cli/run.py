"""
``ros2 run <package> <executable> [args...]``: find it in the ament index and exec it.

ros2run starts a child and waits; here the ``ros2`` process *becomes* the executable
(``os.execv``), so the PID a launcher or test holds is the node's: SIGINT/SIGTERM reach the
node directly and its exit status is the command's, with nothing in between.
"""
import argparse
import os
import shlex
import sys

from gear_ros.ros2cli import ament


def add_arguments(parser):
    """Add ros2run's arguments."""
    parser.add_argument(
        '--prefix',
        help='Prefix command, which should go before the executable. '
             'Command must be wrapped in quotes if it contains spaces '
             "(e.g. --prefix 'gdb -ex run --args').")
    parser.add_argument('package_name', help='Name of the ROS package')
    parser.add_argument('executable_name', help='Name of the executable')
    parser.add_argument(
        'argv', nargs=argparse.REMAINDER, help='Pass arbitrary arguments to the executable')


def resolve(package_name, executable_name):
    """Return the executable's path; raise RuntimeError with ros2run's messages."""
    try:
        path = ament.executable_path(package_name, executable_name)
    except ament.PackageNotFound:
        raise RuntimeError(f"Package '{package_name}' not found")
    except ament.MultipleExecutables as exc:
        raise RuntimeError('\n- '.join(['Multiple executables found:'] + exc.paths))
    if path is None:
        raise RuntimeError('No executable found')
    return path


def command(path, argv, prefix=None):
    """Return the argv list that is exec'ed."""
    cmd = [path] + list(argv)
    if prefix is not None:
        cmd = shlex.split(prefix) + cmd
    return cmd


def main(args):
    """Exec the executable; only returns (a message) if that is impossible."""
    cmd = command(resolve(args.package_name, args.executable_name), args.argv, args.prefix)
    if not cmd:
        return 'No executable found'
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execvp(cmd[0], cmd)
    except OSError as exc:
        return f"Failed to run '{cmd[0]}': {exc.strerror}"
