"""``gear-ros simulate``: one time-domain run of the gear DDE."""
import json
from pathlib import Path

from gear_ros.cli import UsageError
from gear_ros.cli._common import add_scenario_arguments, params_dict, positive_int, resolve
import numpy as np

NAME = 'simulate'
MAX_STEPS = 5_000_000       # samples kept: t, x, x', u in float64, 160 MB
HELP = 'integrate the gear DDE for a scenario; time history, phase portrait, amplitude'


def add_arguments(parser):
    """Register the verb's options."""
    add_scenario_arguments(parser)
    parser.add_argument('--periods', type=positive_int, default=200,
                        help='forcing periods to integrate (default: 200)')
    parser.add_argument('--dt', type=float, default=None,
                        help='integration step (default: the scenario dt, 0.01)')
    parser.add_argument('--control', choices=('continuous', 'sampled'), default='continuous',
                        help='delayed terms at every RK stage (continuous, the ideal DDE) or '
                             'once per step and held (sampled, a digital controller)')
    parser.add_argument('--steady-periods', type=positive_int, default=None,
                        help='whole periods at the end used for amplitude and mean, at most '
                             '--periods (default: 20, or --periods if fewer)')
    parser.add_argument('--out', type=Path, help='write the trajectory to .npz or .csv')
    parser.add_argument('--plot', type=Path, help='write time history + phase portrait PNG')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def summary(plant, ctrl, result, steady_periods):
    """Amplitude, mean, max |x| and status of a run, as a dict."""
    from gear_ros.core import steady_amplitude
    n = min(steady_periods, int(result.t[-1] / plant.forcing_period))
    amp, mean = (steady_amplitude(result.t, result.x, plant.forcing_period, n) if n >= 1
                 else (float('nan'), float('nan')))
    return {'amplitude': amp, 'mean': mean, 'max_abs': float(np.max(np.abs(result.x))),
            'status': result.status, 'message': result.message, 't_end': float(result.t[-1]),
            'steps': int(result.t.size - 1), 'steady_periods': n}


def _write(path, result):
    if path.suffix == '.npz':
        np.savez_compressed(path, t=result.t, x=result.x, v=result.v, u=result.u)
    elif path.suffix == '.csv':
        np.savetxt(path, np.column_stack([result.t, result.x, result.v, result.u]),
                   delimiter=',', header='t,x,v,u', comments='', fmt='%.17g')
    else:
        raise UsageError(f'--out must end in .npz or .csv, got {path.name!r}')


def run(args):
    """Run the verb."""
    from gear_ros.core import solve
    extra = {'dt': args.dt} if args.dt is not None else None
    plant, ctrl = resolve(args, extra)
    if args.steady_periods is None:
        args.steady_periods = min(20, args.periods)
    elif args.steady_periods > args.periods:
        raise UsageError(f'--steady-periods {args.steady_periods} is more than --periods '
                         f'{args.periods}')
    steps = args.periods * plant.forcing_period / plant.dt
    if steps > MAX_STEPS:
        most = int(MAX_STEPS * plant.dt / plant.forcing_period)
        raise UsageError(f'--periods {args.periods}: {steps:.4g} steps of dt {plant.dt:g}, the '
                         f'limit is {MAX_STEPS} steps (here {most} periods)')
    for path in (args.out, args.plot):
        if path is not None and not path.parent.exists():
            raise UsageError(f'directory {path.parent} does not exist')
    if args.plot is not None and args.plot.suffix != '.png':
        raise UsageError(f'--plot must end in .png, got {args.plot.name!r}')
    if args.out is not None and args.out.suffix not in ('.npz', '.csv'):
        raise UsageError(f'--out must end in .npz or .csv, got {args.out.name!r}')
    result = solve(plant, ctrl, periods=args.periods, control=args.control)
    info = summary(plant, ctrl, result, args.steady_periods)
    if args.out is not None:
        _write(args.out, result)
    if args.plot is not None:
        from gear_ros.plots import plot_run
        plot_run(result, args.plot, f'{args.scenario}: g1={ctrl.g1:g}, g2={ctrl.g2:g}, '
                 f'tau_d={ctrl.tau_d_T:.3g}T, tau_v={ctrl.tau_v_T:.3g}T',
                 periods_shown=args.steady_periods, forcing_period=plant.forcing_period)
    if args.json:
        print(json.dumps({**info, 'scenario': str(args.scenario), 'control': args.control,
                          'periods': args.periods, 'parameters': params_dict(plant, ctrl)}))
    else:
        print(f'{args.scenario}: status {info["status"]}, amplitude {info["amplitude"]:.6g}, '
              f'mean {info["mean"]:.6g}, max |x| {info["max_abs"]:.6g} '
              f'({info["steps"]} steps, {args.control})')
    return 0 if result.status == 'finished' else 1
