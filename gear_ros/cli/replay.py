"""
``gear-ros replay FILE.mcap``: publish a recording again (the replayer node, in-process).

The options (:mod:`gear_ros.io.replay_options`) are shared with ``ros2 run gear_ros replayer``;
this module stays ROS-free until :func:`run` starts the node.
"""
from gear_ros.cli import UsageError
from gear_ros.io import bag_io
from gear_ros.io.replay_options import add_arguments, check_options  # noqa: F401 (verb API)

NAME = 'replay'
HELP = 'Replay an MCAP recording on ROS 2 topics, paced by its log time.'


def run(args):
    """Replay until the end of the bag (or Ctrl-C with ``--loop``)."""
    from gear_ros import rosenv
    rosenv.apply_defaults()
    problem = check_options(args)
    if problem:
        raise UsageError(problem)
    from gear_ros.nodes import replayer as replayer_node
    try:
        return replayer_node.replay(args)
    except (ValueError, bag_io.BagError) as exc:
        raise UsageError(str(exc)) from None
