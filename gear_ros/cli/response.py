"""``gear-ros response``: amplitude-frequency curves, analytic and numeric."""
import json
from pathlib import Path

from gear_ros.cli import UsageError
from gear_ros.cli._common import add_scenario_arguments, params_dict, progress, resolve
import numpy as np

NAME = 'response'
HELP = ("amplitude-frequency response: the study's formula (stable solid, unstable dashed) "
        'with numeric up/down sweeps (classified, Floquet-judged) and continued orbits')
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
                        help='also sweep the full equation up and down (each point classified, '
                             'its stability from Floquet multipliers) and continue its periodic '
                             'orbits through folds')
    parser.add_argument('--no-continuation', action='store_true',
                        help='with --numeric: sweeps only, no continued branch (faster)')
    parser.add_argument('--vary', metavar='NAME=V1,V2,...',
                        help='one curve per value of a parameter, e.g. g1=-0.1,0,0.1,0.2')
    parser.add_argument('--variant', choices=('study', 'harmonic_balance'), default='study',
                        help="analytic formula: the study's multiple scales (default) or our "
                             'harmonic balance about the static equilibrium')
    parser.add_argument('--control', choices=('continuous', 'sampled'), default='continuous')
    parser.add_argument('--plot', type=Path, help='write the figure (PNG)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def compute(plant, ctrl, sigma, numeric, variant, control='continuous', continuation=True):
    """Analytic branches and (optionally) a :class:`gear_ros.core.NumericResponse`."""
    from gear_ros.core import multiple_scales, numeric_response
    resp = multiple_scales.response(plant, ctrl, sigma, variant)
    num = None
    if numeric:
        num = numeric_response(plant, ctrl, sigma, control, continuation=continuation)
    return resp, num


def _nan_to_none(values):
    return [None if not np.isfinite(v) else float(v) for v in np.ravel(values)]


def _num(value):
    return float(value) if np.isfinite(value) else None


def _complex(z):
    return [float(z.real), float(z.imag)] if np.isfinite(z) else None


def sweep_points(sweep):
    """JSON-ready points of a :class:`gear_ros.core.SweepResult`, one dict per detuning."""
    content = sweep.harmonic_content
    points = []
    for i, s in enumerate(sweep.sigma):
        known = bool(np.isfinite(sweep.radius[i]))
        points.append({
            'sigma': float(s), 'class': str(sweep.response[i]),
            'section_period': int(sweep.section_period[i]),
            'half_p2p': _num(sweep.half_p2p[i]), 'first_harmonic': _num(sweep.first_harmonic[i]),
            'harmonics': _nan_to_none(sweep.harmonics[i]),
            'harmonic_content': _num(content[i]),
            'envelope_half_p2p': _num(sweep.envelope[i]),
            'max_abs_multiplier': _num(sweep.radius[i]),
            'leading_multiplier': _complex(sweep.leading[i]),
            'stable': bool(sweep.radius[i] < 1.0) if known else None,
            'converged': bool(sweep.converged[i])})
    return points


def numeric_json(num):
    """JSON-ready :class:`gear_ros.core.NumericResponse`."""
    out = {'up': sweep_points(num.up), 'down': sweep_points(num.down),
           'transitions': {d: [{'from_sigma': float(sw.sigma[a]), 'to_sigma': float(sw.sigma[b]),
                                'from': ca, 'to': cb} for a, b, ca, cb in sw.transitions()]
                           for d, sw in (('up', num.up), ('down', num.down))},
           'branch': None, 'branch_note': num.branch_note,
           'bifurcations': [{**{k: v for k, v in b.items() if k != 'leading'},
                             'leading_multiplier': _complex(b['leading'])}
                            for b in num.bifurcations()]}
    b = num.branch
    if b is not None:
        out['branch'] = {'sigma': b.sigma.tolist(), 'half_p2p': b.amplitude.tolist(),
                         'first_harmonic': b.first_harmonic.tolist(),
                         'max_abs_multiplier': _nan_to_none(b.radius),
                         'stable': [bool(v) for v in b.stable]}
    return out


def _summary(num, sigma):
    parts = []
    both = np.fmax(num.up.half_p2p, num.down.half_p2p)
    if np.any(np.isfinite(both)):
        j = int(np.nanargmax(both))
        parts.append(f'numeric max half peak-to-peak {both[j]:.4g} at sigma {sigma[j]:.4g}')
    odd = sorted({float(s) for sw in (num.up, num.down)
                  for s, steady, k in zip(sw.sigma, sw.steady, sw.response)
                  if not steady and k != 'diverged'})
    if odd:
        parts.append(f'not periodic at {len(odd)} detunings ({odd[0]:.4g} .. {odd[-1]:.4g}): '
                     'no steady amplitude there')
    unstable = int(sum(np.sum(np.isfinite(sw.radius) & ~sw.stable) for sw in (num.up, num.down)))
    if unstable:
        parts.append(f'{unstable} sweep points on an unstable orbit (|mu| > 1)')
    bif = num.bifurcations()
    if bif:
        parts.append('bifurcations: ' + ', '.join(f"{b['kind']} at sigma {b['sigma']:.4g}"
                                                  for b in bif))
    return '; '.join(parts)


def run(args):
    """Run the verb."""
    sigma = sigma_grid(args.sigma)
    if args.numeric and sigma.size > MAX_NUMERIC_POINTS:
        raise UsageError(f'--sigma {args.sigma} with --numeric: {sigma.size} points, the limit '
                         f'is {MAX_NUMERIC_POINTS} (each point is two time-domain runs)')
    if args.no_continuation and not args.numeric:
        raise UsageError('--no-continuation needs --numeric')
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
        resp, num = compute(plant, ctrl, sigma, args.numeric, args.variant, args.control,
                            not args.no_continuation)
        curves.append((label, plant, ctrl, resp, num))
    if args.plot is not None:
        from gear_ros import plots
        fig, axes = plots.response_figure()
        for i, (label, plant, ctrl, resp, num) in enumerate(curves):
            color = COLORS[i % len(COLORS)]
            plots.plot_response(axes[0], resp, color, label or str(args.scenario))
            if num is not None:
                plots.plot_numeric(axes, num, color)
        plots.finish_response_figure(axes, f'{args.scenario}: {args.variant} formula'
                                     + (f', varying {args.vary.split("=")[0]}' if args.vary
                                        else ''))
        plots.save(fig, args.plot)
    if args.json:
        out = {'sigma': sigma.tolist(), 'variant': args.variant,
               'quantities': {'analytic': 'first_harmonic',
                              'half_p2p': 'half peak-to-peak (max x - min x) / 2 of the steady '
                                          'response; null where it is not periodic',
                              'first_harmonic': 'amplitude |X_1| at the forcing frequency',
                              'harmonics': '|X_k|, k = 0..5 (k = 0: the mean)',
                              'envelope_half_p2p': 'half peak-to-peak over the classified '
                                                   'record, whatever the class',
                              'max_abs_multiplier': 'largest Floquet multiplier modulus of the '
                                                    'periodic orbit (null: not computed)'},
               'curves': []}
        for label, plant, ctrl, resp, num in curves:
            curve = {'label': label, 'parameters': params_dict(plant, ctrl), 'analytic': [
                {'roots': _nan_to_none(resp.amplitude[i][np.isfinite(resp.amplitude[i])]),
                 'stable': [bool(s) for s, a in zip(resp.stable[i], resp.amplitude[i])
                            if np.isfinite(a)]} for i in range(sigma.size)]}
            if num is not None:
                curve['numeric'] = numeric_json(num)
            out['curves'].append(curve)
        print(json.dumps(out))
    else:
        for label, plant, ctrl, resp, num in curves:
            i = int(np.nanargmax(np.nanmax(np.where(np.isnan(resp.amplitude), -1,
                                                    resp.amplitude), axis=1)))
            line = (f'{label or args.scenario}: analytic ({args.variant}) max first-harmonic '
                    f'amplitude {np.nanmax(resp.amplitude):.4g} at sigma {sigma[i]:.4g}')
            if num is not None:
                line += '; ' + _summary(num, sigma)
            print(line)
    return 0
