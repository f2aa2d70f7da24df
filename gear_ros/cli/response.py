"""``gear-ros response``: amplitude-frequency curves, analytic and numeric."""
import json
from pathlib import Path

from gear_ros.cli import UsageError
from gear_ros.cli._common import add_scenario_arguments, params_dict, progress, resolve
import numpy as np

NAME = 'response'
HELP = ("amplitude-frequency response: the study's formula (stable solid, unstable dashed) "
        'with numeric up/down sweeps')
COLORS = ['tab:blue', 'tab:orange', 'tab:green', 'tab:red', 'tab:purple', 'tab:brown']
MAX_SIGMA_POINTS = 100_000     # analytic grid: about 70 kB of results per 1000 points
MAX_NUMERIC_POINTS = 2_000     # --numeric: two time-domain runs per point
MAX_CURVES = 50                # --vary values


def sigma_grid(text, max_points=MAX_SIGMA_POINTS):
    """Parse ``START:STOP:COUNT`` (at most ``max_points`` points)."""
    import math
    parts = text.split(':')
    try:
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except (ValueError, IndexError):
        raise UsageError(f'--sigma expects START:STOP:COUNT, e.g. -0.3:0.3:41, got {text!r}') \
            from None
    if len(parts) != 3 or count < 2 or not start < stop or not (
            math.isfinite(start) and math.isfinite(stop)):
        raise UsageError(f'--sigma expects finite START < STOP and COUNT >= 2, got {text!r}')
    if count > max_points:
        raise UsageError(f'--sigma {text}: {count} points, the limit is {max_points}')
    return np.linspace(start, stop, count)


def vary_values(text):
    """Parse ``NAME=v1,v2,...`` into (name, [values])."""
    name, sep, values = text.partition('=')
    if not sep or not name.strip() or not values:
        raise UsageError(f'--vary expects NAME=v1,v2,..., got {text!r}')
    return name.strip(), [v.strip() for v in values.split(',') if v.strip()]


def add_arguments(parser):
    """Register the verb's options."""
    add_scenario_arguments(parser)
    parser.add_argument('--sigma', default='-0.3:0.3:41', metavar='START:STOP:COUNT',
                        help='detuning grid (default: -0.3:0.3:41)')
    parser.add_argument('--numeric', action='store_true',
                        help='also sweep the full equation up and down (continuation)')
    parser.add_argument('--vary', metavar='NAME=V1,V2,...',
                        help='one curve per value of a parameter, e.g. g1=-0.1,0,0.1,0.2')
    parser.add_argument('--variant', choices=('study', 'harmonic_balance'), default='study',
                        help="analytic formula: the study's multiple scales (default) or our "
                             'harmonic balance about the static equilibrium')
    parser.add_argument('--control', choices=('continuous', 'sampled'), default='continuous')
    parser.add_argument('--plot', type=Path, help='write the figure (PNG)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def compute(plant, ctrl, sigma, numeric, variant, control='continuous'):
    """Analytic branches and (optionally) numeric sweeps for one parameter set."""
    from gear_ros.core import frequency_sweep, multiple_scales
    resp = multiple_scales.response(plant, ctrl, sigma, variant)
    up = down = None
    if numeric:
        up = frequency_sweep(plant, ctrl, sigma, 'up', control)
        down = frequency_sweep(plant, ctrl, sigma, 'down', control)
    return resp, up, down


def _nan_to_none(values):
    return [None if not np.isfinite(v) else float(v) for v in np.ravel(values)]


def run(args):
    """Run the verb."""
    sigma = sigma_grid(args.sigma)
    if args.numeric and sigma.size > MAX_NUMERIC_POINTS:
        raise UsageError(f'--sigma {args.sigma} with --numeric: {sigma.size} points, the limit '
                         f'is {MAX_NUMERIC_POINTS} (each point is two time-domain runs)')
    if args.plot is not None:
        from gear_ros.outputs import check_output
        if args.plot.suffix != '.png' or not args.plot.parent.exists():
            raise UsageError(f'--plot must be a .png in an existing directory, got {args.plot}')
        try:
            if not args.plot.exists():
                check_output(args.plot, '--plot', '.png')
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    cases = [(None, resolve(args))]
    if args.vary:
        name, values = vary_values(args.vary)
        if len(values) > MAX_CURVES:
            raise UsageError(f'--vary {name}: {len(values)} values, the limit is {MAX_CURVES}')
        cases = [(f'{name}={v}', resolve(args, {name: v})) for v in values]
    curves = []
    for label, (plant, ctrl) in progress(cases, desc='response'):
        resp, up, down = compute(plant, ctrl, sigma, args.numeric, args.variant, args.control)
        curves.append((label, plant, ctrl, resp, up, down))
    if args.plot is not None:
        from gear_ros import plots
        fig, ax = plots.new_figure()
        for i, (label, plant, ctrl, resp, up, down) in enumerate(curves):
            color = COLORS[i % len(COLORS)]
            plots.plot_response(ax, resp, color, label or str(args.scenario))
            if up is not None:
                plots.plot_sweeps(ax, up, down, color)
        plots.finish_response(ax, f'{args.scenario}: {args.variant} formula'
                              + (f', varying {args.vary.split("=")[0]}' if args.vary else ''))
        plots.save(fig, args.plot)
    if args.json:
        out = {'sigma': sigma.tolist(), 'variant': args.variant, 'curves': []}
        for label, plant, ctrl, resp, up, down in curves:
            curve = {'label': label, 'parameters': params_dict(plant, ctrl), 'analytic': [
                {'roots': _nan_to_none(resp.amplitude[i][np.isfinite(resp.amplitude[i])]),
                 'stable': [bool(s) for s, a in zip(resp.stable[i], resp.amplitude[i])
                            if np.isfinite(a)]} for i in range(sigma.size)]}
            if up is not None:
                curve['numeric'] = {'up': _nan_to_none(up.amplitude),
                                    'down': _nan_to_none(down.amplitude),
                                    'converged_up': up.converged.tolist(),
                                    'converged_down': down.converged.tolist()}
            out['curves'].append(curve)
        print(json.dumps(out))
    else:
        for label, plant, ctrl, resp, up, down in curves:
            i = int(np.nanargmax(np.nanmax(np.where(np.isnan(resp.amplitude), -1,
                                                    resp.amplitude), axis=1)))
            line = (f'{label or args.scenario}: analytic ({args.variant}) max '
                    f'{np.nanmax(resp.amplitude):.4g} at sigma {sigma[i]:.4g}')
            if up is not None:
                both = np.fmax(up.amplitude, down.amplitude)
                j = int(np.nanargmax(both))
                line += f'; numeric max {both[j]:.4g} at sigma {sigma[j]:.4g}'
            print(line)
    return 0
