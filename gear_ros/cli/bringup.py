"""
``gear-ros bringup``: run the plant and controller processes (and a recorder, a Rerun bridge).

The processes get a private ``ROS_DOMAIN_ID`` (printed; the user's own if set) with discovery
kept on this host. SIGINT, SIGTERM or SIGHUP (Ctrl-C, ``kill PID``, ``kill -- -PGID``, a closed
terminal) or ``--duration`` stops them in order: plant and controller first, then recorder and
bridge so that their files are complete; the bring-up exits 0. The stop signals only set a flag
(:class:`gear_ros.nodes.runtime.StopSignals`), installed even where the shell started this
process with SIGINT ignored (``cmd &`` in a script: ``kill -INT PID`` used to do nothing), and
kept through the shutdown, so a second signal cannot cut it short. The children run in
sessions of their own: a signal to this process's group reaches this process only, which then
stops them in order. A child that exits on its own takes the bring-up down: one line naming it
and its exit code, the others stopped in order, exit code 1. If the bring-up itself is killed
(SIGKILL), each child gets SIGTERM (``PR_SET_PDEATHSIG``) and finishes its files, in no
particular order. ``--units`` / ``--face-width-mm MM`` go to the Rerun bridge (physical series in
the ``.rrd``). ROS-free until :func:`run`.
"""
import math
from pathlib import Path
import sys

from gear_ros.cli import UsageError
from gear_ros.cli._common import add_units_arguments, units_from_args
from gear_ros.core.params import PLANT_MODES

NAME = 'bringup'
HELP = 'Run the gear plant and controller as ROS 2 processes (optionally recording).'


def add_arguments(parser):
    """Add the bring-up options."""
    parser.add_argument('--scenario', default='baseline',
                        help='preset name (baseline, none, optimal, poor, automotive, industrial,'
                             ' aerospace) or a ROS params .yaml file (default: baseline)')
    parser.add_argument('--mode', choices=PLANT_MODES, default='realtime',
                        help='plant pacing (default realtime)')
    parser.add_argument('--rate', type=float, metavar='HZ',
                        help='realtime steps per wall second (default: the plant default, 1000)')
    parser.add_argument('--chains', metavar='lab|degraded|FILE.yaml',
                        help='sensor, actuator and load chains for the plant: a preset, or a '
                             'params file with sensor.*, actuator.*, load.*, seed (default: '
                             'ideal)')
    parser.add_argument('--profile', metavar='NAME|FILE.yaml',
                        help='operating profile the plant plays (run_up, load_step or a YAML '
                             'file; the tuner plays it too)')
    parser.add_argument('--tuner', choices=('es', 'model', 'bo'),
                        help='also run the tuner node with this method (apply live; with a '
                             '--chains preset its searches use that chain model)')
    parser.add_argument('--tuner-table', metavar='FILE.json',
                        help='optimum table for the tuner (gear-ros tune --build-table)')
    parser.add_argument('--record', metavar='FILE.mcap', help='also record the run to MCAP')
    parser.add_argument('--rerun', metavar='FILE.rrd', help='also save a Rerun recording')
    add_units_arguments(parser)            # handed to the Rerun bridge
    parser.add_argument('--duration', type=float, metavar='S',
                        help='stop after S wall seconds (default: run until Ctrl-C)')
    parser.add_argument('--log-dir', metavar='DIR',
                        help='write each process output to DIR/<name>.log (default: terminal)')
    parser.add_argument('--loop-cpus', default='auto', metavar='auto|none|LIST',
                        help='CPUs for plant and controller, e.g. 1 or 0,1 (default auto: in '
                             'realtime mode both on the last CPU, so that a stall of that CPU '
                             'stops both alike)')


def _check_output(path, suffix, option):
    from gear_ros.outputs import check_output
    if path is None:
        return None
    try:
        return check_output(path, option, suffix)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _check_log_dir(path):
    from gear_ros.outputs import check_directory
    if path is None:
        return None
    try:
        return check_directory(path, '--log-dir')
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def check(args):
    """Validate the options; return the resolved scenario file (raises :class:`UsageError`)."""
    from gear_ros.core import load_scenario, scenario_path
    try:
        path = scenario_path(args.scenario)
        load_scenario(path)
    except (ValueError, OSError) as exc:
        raise UsageError(f'--scenario {args.scenario}: {exc}') from None
    if args.rate is not None and not (1.0 <= args.rate <= 20000.0):
        raise UsageError(f'--rate {args.rate:g}: must be in [1, 20000] Hz')
    if args.rate is not None and args.mode != 'realtime':
        raise UsageError('--rate applies to --mode realtime only')
    if args.duration is not None and not (0.0 < args.duration < math.inf):
        raise UsageError(f'--duration {args.duration:g}: must be a positive number of seconds')
    _check_output(args.record, '.mcap', '--record')
    _check_output(args.rerun, '.rrd', '--rerun')
    if units_from_args(args) is not None and not args.rerun:
        raise UsageError('--units and --face-width-mm apply to the Rerun bridge: add --rerun '
                         'FILE.rrd')
    if args.record and args.rerun and Path(args.record).resolve() == Path(args.rerun).resolve():
        raise UsageError('--record and --rerun must be different files')
    _check_log_dir(args.log_dir)
    if getattr(args, 'profile', None):
        from gear_ros.loop.profiles import load_profile
        try:
            load_profile(args.profile, load_scenario(path)[0])
        except (ValueError, OSError) as exc:
            raise UsageError(f'--profile {args.profile}: {exc}') from None
    loop_cpus(args)
    chain_parameters(args)
    tuner_node_parameters(args)
    import os
    from gear_ros.rosenv import network_settings
    try:
        network_settings(os.environ)
    except (ValueError, OSError) as exc:
        raise UsageError(str(exc)) from None
    return path


def tuner_node_parameters(args):
    """Return the tuner node's parameters for ``--tuner``, ``--tuner-table``, ``--chains``."""
    table = getattr(args, 'tuner_table', None)
    if getattr(args, 'tuner', None) is None:
        if table:
            raise UsageError('--tuner-table needs --tuner')
        return None
    out = {'method': args.tuner}
    if getattr(args, 'profile', None):
        out['profile'] = str(args.profile)
    from gear_ros.loop import presets
    chains = getattr(args, 'chains', None)
    if chains in presets.PRESETS and chains != 'ideal':
        out['model'] = chains
    if table:
        from gear_ros.loop.optimum_table import OptimumTable
        try:
            OptimumTable.load(table)
        except ValueError as exc:
            raise UsageError(f'--tuner-table: {exc}') from None
        out['optimum_table'] = str(Path(table).resolve())
    return out


def chain_parameters(args):
    """Return the plant's chain parameters that ``--chains`` asks for (raises UsageError)."""
    value = getattr(args, 'chains', None)
    if value is None:
        return {}
    from gear_ros.core import load_scenario, read_params_file
    from gear_ros.loop import presets
    plant, _ = load_scenario(args.scenario)
    try:
        if value in presets.PRESETS:
            chains = presets.preset(value)
            return presets.chain_parameters(*chains)
        if not Path(value).is_file():
            raise ValueError(f'not a chain preset ({", ".join(presets.PRESETS)}) nor a file')
        chains = presets.chains_from_parameters(read_params_file(value), plant.dt, plant.kf,
                                                source=value)
        return presets.chain_parameters(*chains)
    except (ValueError, OSError) as exc:
        raise UsageError(f'--chains {value}: {exc}') from None


def loop_cpus(args):
    """Return ``--loop-cpus`` for :class:`Bringup` (raises :class:`UsageError`)."""
    from gear_ros.rosenv import parse_cpus
    value = getattr(args, 'loop_cpus', 'auto')
    if value in ('auto', 'none'):
        return None if value == 'none' else 'auto'
    try:
        parse_cpus(value)
    except ValueError as exc:
        raise UsageError(f'--loop-cpus {value}: {exc}') from None
    return value


def describe_exit(code):
    """Return ``'code N'``, with the signal's name for a negative (killed) code."""
    import signal
    if code is not None and code < 0:
        try:
            return f'code {code} (killed by {signal.Signals(-code).name})'
        except ValueError:
            pass
    return f'code {code}'


def make_bringup(args, path):
    """Return the :class:`gear_ros.bringup.Bringup` for checked ``args`` (not started)."""
    from gear_ros.bringup import Bringup
    profile = {'profile': str(args.profile)} if getattr(args, 'profile', None) else {}
    return Bringup(path, mode=args.mode, rate_hz=args.rate, record=args.record,
                   rerun=args.rerun, units=getattr(args, 'units', False),
                   face_width_mm=getattr(args, 'face_width_mm', None),
                   log_dir=args.log_dir, loop_cpus=loop_cpus(args),
                   plant_params={**chain_parameters(args), **profile}, stop_with_parent=True,
                   tuner_params=tuner_node_parameters(args))


def run(args):
    """Start the processes; wait for a stop signal, ``--duration`` or a process exiting."""
    path = check(args)
    from gear_ros.nodes.runtime import StopSignals
    loop = make_bringup(args, path)
    exited = None
    with StopSignals() as stop:       # until every child is stopped: nothing cuts stop() short
        try:
            loop.start()
            pids = ', '.join(f'{n} {p.pid}' for n, p in loop.processes.items())
            print(f'gear-ros bringup: scenario {path.stem}, mode {args.mode}, ROS_DOMAIN_ID='
                  f'{loop.domain_id} ({pids}); Ctrl-C stops', flush=True)
            exited = loop.wait(args.duration, stop=stop)
            if exited is not None:
                code = loop.processes[exited].poll()
                print(f'gear-ros bringup: error: {exited} exited with {describe_exit(code)}; '
                      'stopping the others', file=sys.stderr, flush=True)
        finally:
            codes = loop.stop()
    if exited is not None:
        return 1
    bad = {n: c for n, c in codes.items() if c not in (0, None)}
    if bad:
        print('gear-ros bringup: error: exit codes '
              + ', '.join(f'{n} {describe_exit(c)}' for n, c in bad.items()), file=sys.stderr)
        return 1
    for out in (args.record, args.rerun):
        if out:
            print(f'gear-ros bringup: wrote {out}')
    return 0
