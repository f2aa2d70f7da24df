"""
``gear-ros demo``: the main job of ``make demo``.

1. The closed loop, as a user would run it: plant + controller (+ MCAP recorder + Rerun bridge)
   as separate ROS 2 processes on a private domain, the controller disabled (open loop); after
   the open-loop response has settled, control is switched on through the controller's
   parameter service (what ``ros2 param set /gear_controller enabled true`` does); the
   amplitude before and after, and the reduction, are measured from ``/gear/state`` and compared
   with the offline solution of the same equation.
2. The study's figures and the claims report (``gear-ros figures``, ``gear-ros claims``).
"""
import math
from pathlib import Path
import sys
import time

from gear_ros.cli import UsageError
from gear_ros.cli._common import positive_int, verb_args

NAME = 'demo'
MAX_PERIODS = 1000          # per phase: about 15 minutes at 1 kHz, every state kept
HELP = 'the main job: closed loop over ROS 2 (recorded), then the figures and claims report'


def add_arguments(parser):
    """Register the verb's options."""
    parser.add_argument('--out', type=Path, default=Path('out'),
                        help='output directory (default: out)')
    parser.add_argument('--scenario', default='optimal',
                        help='controller settings switched on mid-run (default: optimal)')
    parser.add_argument('--mode', choices=('realtime', 'lockstep', 'fast'), default='realtime',
                        help='plant pacing (default: realtime at --rate)')
    parser.add_argument('--rate', type=float, default=1000.0,
                        help='plant steps per wall second in realtime mode (default: 1000)')
    parser.add_argument('--periods', type=positive_int, default=30,
                        help='forcing periods in each phase, open and closed loop (default: 30)')
    parser.add_argument('--skip-loop', action='store_true', help='skip the ROS closed loop')
    parser.add_argument('--skip-study', action='store_true',
                        help='skip the figures and the claims report')


def _amplitude(samples, t_from, t_to, period):
    """Half peak-to-peak of x over the whole periods of [t_from, t_to] (sim time)."""
    from gear_ros.core import steady_amplitude
    import numpy as np
    t = np.array([s[0] for s in samples if t_from <= s[0] <= t_to])
    x = np.array([s[1] for s in samples if t_from <= s[0] <= t_to])
    if t.size < 2 or t[-1] - t[0] < period:
        return math.nan
    return steady_amplitude(t, x, period, min(10, int((t[-1] - t[0]) / period)))[0]


def run_loop(args):
    """Run the closed-loop demo; return a dict of what was measured."""
    from gear_ros import topics
    from gear_ros.bringup import Bringup, NODE_NAMES, RosClient
    from gear_ros.core import load_scenario, solve, with_updates
    from gear_ros.nodes.conversions import state_from_msg
    plant, ctrl = load_scenario(args.scenario)
    period = plant.forcing_period
    phase = args.periods * period
    mcap, rrd = args.out / 'run.mcap', args.out / 'run.rrd'
    for path in (mcap, rrd):
        path.unlink(missing_ok=True)
    print(f'== closed loop: scenario {args.scenario}, plant {args.mode}'
          + (f' at {args.rate:g} Hz' if args.mode == 'realtime' else '')
          + f', {args.periods} forcing periods open loop then {args.periods} closed loop',
          flush=True)
    with Bringup(args.scenario, mode=args.mode, rate_hz=args.rate, record=mcap, rerun=rrd,
                 controller_params={'enabled': False}, log_dir=args.out / 'logs') as loop, \
            RosClient(loop.domain_id, name='gear_demo') as client:
        inbox = client.subscribe(topics.STATE)
        samples = []

        def sim_now(timeout):
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                dead = [n for n, ok in loop.alive().items() if not ok]
                if dead:
                    raise RuntimeError(f'{", ".join(dead)} exited; see {args.out}/logs/')
                for _, msg in inbox.drain():
                    state = state_from_msg(msg)
                    if state is not None:
                        samples.append((state[0] * 1e-9, state[1]))
                if samples:
                    return samples[-1][0]
                time.sleep(0.05)
            raise RuntimeError(f'no /gear/state within {timeout:g} s; see {args.out}/logs/')

        def run_until(t_target, timeout):
            end = time.monotonic() + timeout
            while sim_now(30.0) < t_target:
                if time.monotonic() > end:
                    raise RuntimeError(f'sim time did not reach {t_target:.1f} in {timeout:g} s')
                time.sleep(0.1)

        budget = 60.0 + 4.0 * phase / (plant.dt * min(args.rate, 1000.0))
        run_until(phase, budget)
        t_switch = sim_now(1.0)
        result = client.set_parameters(NODE_NAMES['controller'], enabled=True)['enabled']
        print('ros2 param set /gear_controller enabled true: '
              + ('Set parameter successful' if result[0] else
                 f'Setting parameter failed: {result[1]}'), flush=True)
        if not result[0]:
            raise RuntimeError(f'could not enable the controller: {result[1]}')
        run_until(t_switch + phase, budget)
    before = _amplitude(samples, t_switch - 10 * period, t_switch, period)
    after = _amplitude(samples, samples[-1][0] - 10 * period, samples[-1][0], period)
    open_ref = solve(plant, with_updates(ctrl, enabled=False), t_end=phase)
    closed_ref = solve(plant, ctrl, t_end=2 * phase, control='sampled')
    from gear_ros.core import steady_amplitude
    ref_before = steady_amplitude(open_ref.t, open_ref.x, period, 10)[0]
    ref_after = steady_amplitude(closed_ref.t, closed_ref.x, period, 10)[0]
    return {'before': before, 'after': after, 'reduction': 100.0 * (before - after) / before,
            'ref_before': ref_before, 'ref_after': ref_after, 'samples': len(samples),
            't_switch': t_switch, 'mcap': mcap, 'rrd': rrd, 'd1': plant.d1, 'sigma': plant.sigma}


def run(args):
    """Run the verb."""
    from gear_ros.cli import claims, figures
    from gear_ros.core import load_scenario
    from gear_ros.outputs import check_directory
    try:
        load_scenario(args.scenario)
    except (ValueError, OSError) as exc:
        raise UsageError(f'--scenario {args.scenario}: {exc}') from None
    if not 1.0 <= args.rate <= 20000.0:
        raise UsageError(f'--rate {args.rate:g}: must be in [1, 20000] Hz')
    if args.periods > MAX_PERIODS:
        raise UsageError(f'--periods {args.periods}: the limit is {MAX_PERIODS} per phase')
    try:
        check_directory(args.out, '--out')
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    opened = []
    if not args.skip_loop:
        m = run_loop(args)
        print(f'vibration amplitude, open loop:   {m["before"]:.4f}  '
              f'(offline solution {m["ref_before"]:.4f})')
        print(f'vibration amplitude, closed loop: {m["after"]:.4f}  '
              f'(offline, control from t = 0: {m["ref_after"]:.4f})')
        print(f'reduction: {m["reduction"]:.1f} %  ({m["samples"]} states received, control '
              f'switched on at sim time {m["t_switch"]:.2f})', flush=True)
        summary = args.out / 'run.png'
        from gear_ros.cli import analyze
        analyze.run(verb_args(analyze, bag=str(m['mcap']), plot=str(summary), periods=3,
                              d1=m['d1'], sigma=m['sigma']))
        opened += [f'rerun {m["rrd"]}', f'gear-ros inspect {m["mcap"]}',
                   f'ros2 bag info {m["mcap"]}  (also Foxglove: open the file)',
                   f'{summary}  (PNG summary)']
    if not args.skip_study:
        print('== figures', flush=True)
        figures.run(verb_args(figures, out=args.out / 'figures'))
        print('== claims', flush=True)
        claims.run(verb_args(claims, out=args.out / 'claims.md'))
        opened += [f'{args.out}/claims.md', f'{args.out}/figures/']
    print('open the results:\n  ' + '\n  '.join(opened), file=sys.stderr)
    return 0
