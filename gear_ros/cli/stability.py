"""``gear-ros stability``: exact stability of the equilibrium, at a point or over a plane."""
import json
import math
from pathlib import Path

from gear_ros.cli import UsageError
from gear_ros.cli._common import add_scenario_arguments, params_dict, positive_int, resolve

NAME = 'stability'
HELP = ('characteristic roots of the feedback-shifted equilibrium (f = kf = 0): rightmost roots '
        'and margins of a setting, or a stability chart over two of g1, g2, tau_d_T, tau_v_T')
PLANE_NAMES = ('g1', 'g2', 'tau_d_T', 'tau_v_T')
MAX_CHAIN_GRID = 41
DEFAULT_RANGE = {'g1': (-1.0, 1.0), 'g2': (-1.0, 1.0), 'tau_d_T': (0.0, 1.0),
                 'tau_v_T': (0.0, 1.0)}


def add_arguments(parser):
    """Register the verb's options."""
    add_scenario_arguments(parser)
    parser.add_argument('--plane', metavar='X,Y',
                        help='chart over two parameters, e.g. g1,tau_d_T (default: the point)')
    parser.add_argument('--grid', type=positive_int, default=101, metavar='N',
                        help='chart points per axis (default: 101)')
    parser.add_argument('--range', dest='ranges', action='append', default=[],
                        metavar='NAME=LO:HI',
                        help='chart axis range (repeatable; default g1, g2 -1:1, delays 0:1 T)')
    parser.add_argument('--count', type=positive_int, default=6,
                        help='rightmost roots to report at a point (default: 6)')
    parser.add_argument('--plot', type=Path, help='write the chart (PNG)')
    parser.add_argument('--out', type=Path, help='write the chart (JSON)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--chains', metavar='lab|degraded|FILE.yaml',
                        help='add the linear parts of the sensor and actuator chains (a preset '
                             'or a params file with sensor.*, actuator.*): roots and margins '
                             'with and without them; a chart point by point (--grid <= '
                             f'{MAX_CHAIN_GRID})')


def _plane(text):
    parts = [p.strip() for p in text.split(',')]
    if len(parts) != 2 or parts[0] == parts[1] or not set(parts) <= set(PLANE_NAMES):
        raise UsageError(f'--plane expects two different names from {", ".join(PLANE_NAMES)}, '
                         f'e.g. g1,tau_d_T; got {text!r}')
    return parts


def _ranges(items, names):
    out = {n: DEFAULT_RANGE[n] for n in names}
    for item in items:
        name, sep, text = item.partition('=')
        lo, colon, hi = text.partition(':')
        try:
            lo, hi = float(lo), float(hi)
        except ValueError:
            lo = hi = math.nan
        if not sep or not colon or name.strip() not in names or not lo < hi:
            raise UsageError(f'--range expects NAME=LO:HI with NAME on the plane '
                             f'({", ".join(names)}) and LO < HI, got {item!r}')
        if name.strip().startswith('tau') and lo < 0.0:
            raise UsageError(f'--range: delays must be >= 0, got {item!r}')
        out[name.strip()] = (lo, hi)
    return out


def _complex(z):
    return {'re': float(z.real), 'im': float(z.imag)}


def _finite(v):
    return float(v) if math.isfinite(v) else None


def point(plant, ctrl, count):
    """JSON-ready stability of one setting: equilibrium, rightmost roots, margins."""
    from gear_ros.core import stability as st
    res = st.equilibrium_stability(plant, ctrl, count=count)
    sp = res.spectrum
    margins = st.margins(plant, ctrl)
    return {
        'equilibrium': {'xe': res.xe, 'k_e': res.ke, 'x_static': plant.static_x,
                        'linearisation': 'about xe with f = 0 and kf = 0 (time-invariant part)'},
        'stable': bool(res.stable), 'n_unstable': sp.n_unstable,
        'abscissa': sp.abscissa, 'roots': [_complex(z) for z in sp.roots],
        'converged': sp.converged, 'N': sp.N, 'discrepancy': sp.discrepancy,
        'residual': sp.residual, 'check': sp.message,
        'margins': {n: {'value': m.value, 'below': _finite(m.below), 'above': _finite(m.above),
                        'omega_below': _finite(m.omega_below),
                        'omega_above': _finite(m.omega_above),
                        'distance': _finite(m.distance), 'bounds': list(m.bounds)}
                    for n, m in margins.items()},
    }


def chains_of(value, plant):
    """Return ``(SensorParams, ActuatorParams)`` of ``--chains`` (raises UsageError)."""
    from gear_ros.core import read_params_file
    from gear_ros.loop import presets
    try:
        if value in presets.PRESETS:
            sensor, actuator, _ = presets.preset(value)
            return sensor, actuator
        if not Path(value).is_file():
            raise ValueError(f'not a chain preset ({", ".join(presets.PRESETS)}) nor a file')
        sensor, actuator, _, _ = presets.chains_from_parameters(
            read_params_file(value), plant.dt, plant.kf, source=value)
        return sensor, actuator
    except (ValueError, OSError) as exc:
        raise UsageError(f'--chains {value}: {exc}') from None


def chain_point(plant, ctrl, sensor, actuator, count):
    """JSON-ready stability with the chains' linear parts: roots, added delays, margins."""
    from gear_ros.loop import chain_stability as cs
    lin, sp = cs.chain_stability(plant, ctrl, sensor, actuator, count=count)
    margins = cs.chain_margins(plant, ctrl, sensor, actuator, bounds=DEFAULT_RANGE)
    return {
        'states': list(lin.states), 'sensor_delay': lin.sensor_delay,
        'hold_delay': lin.hold, 'sample_period': lin.sample_period,
        'dead_time': lin.dead_time,
        'stable': bool(sp.stable), 'n_unstable': sp.n_unstable, 'abscissa': sp.abscissa,
        'roots': [_complex(z) for z in sp.roots], 'converged': sp.converged, 'N': sp.N,
        'check': sp.message,
        'margins': {n: {'value': m.value, 'below': _finite(m.below), 'above': _finite(m.above),
                        'distance': _finite(m.distance), 'bounds': list(m.bounds)}
                    for n, m in margins.items()},
    }


def chain_chart(plant, ctrl, sensor, actuator, names, xs, ys):
    """Unstable-root counts with the chains on the grid ``xs`` x ``ys`` (point by point)."""
    import numpy as np
    from dataclasses import replace
    from gear_ros.loop import chain_stability as cs
    counts = np.zeros((ys.size, xs.size), dtype=int)
    base = replace(ctrl, enabled=True) if set(names) & {'g1', 'g2'} else ctrl
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            c = replace(base, **{names[0]: float(x), names[1]: float(y)})
            counts[i, j] = cs.chain_stability(plant, c, sensor, actuator, count=2)[1].n_unstable
    return counts


def chart_json(ch, plant, ctrl):
    """JSON-ready chart."""
    return {'names': list(ch.names), 'x': ch.x.tolist(), 'y': ch.y.tolist(),
            'n_unstable': ch.n_unstable.tolist(),
            'boundary': [{'x': float(p[0]), 'y': float(p[1]), 'omega': float(w),
                          'counts': [int(c) for c in k]}
                         for p, w, k in zip(ch.boundary, ch.omega, ch.count_change)],
            'parameters': params_dict(plant, ctrl)}


def plot_chart(ch, ctrl, path, title):
    """Draw the counts as filled regions, the refined boundary as points, the setting."""
    from gear_ros import plots
    import numpy as np
    fig, ax = plots.new_figure(6.5, 5.0)
    levels = np.arange(-0.5, max(int(ch.n_unstable.max()), 1) + 1.5)
    cs = ax.contourf(ch.x, ch.y, ch.n_unstable, levels=levels, cmap='Reds', alpha=0.8)
    cbar = fig.colorbar(cs, ax=ax, ticks=np.arange(0, levels[-1]))
    cbar.set_label('roots right of the imaginary axis')
    if ch.boundary.size:
        ax.plot(ch.boundary[:, 0], ch.boundary[:, 1], '.', color='k', markersize=2,
                label='stability boundary (refined)')
    g = {'g1': ctrl.g1, 'g2': ctrl.g2, 'tau_d_T': ctrl.tau_d_T, 'tau_v_T': ctrl.tau_v_T}
    ax.plot([g[ch.names[0]]], [g[ch.names[1]]], '*', color='tab:blue', markersize=12,
            label='this setting')
    unit = {'tau_d_T': ' [T]', 'tau_v_T': ' [T]'}
    ax.set_xlabel(ch.names[0] + unit.get(ch.names[0], ''))
    ax.set_ylabel(ch.names[1] + unit.get(ch.names[1], ''))
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc='upper right')
    plots.save(fig, path)


def run(args):
    """Run the verb."""
    for opt, suffix in (('plot', '.png'), ('out', '.json')):
        path = getattr(args, opt)
        if path is not None and (path.suffix != suffix or not path.parent.exists()):
            raise UsageError(f'--{opt} must be a {suffix} in an existing directory, got {path}')
    plant, ctrl = resolve(args)
    if not ctrl.enabled and args.plane and set(_plane(args.plane)) & {'g1', 'g2'}:
        raise UsageError('the controller is disabled (enabled=false): a chart over gains needs '
                         'it on')
    try:
        if args.plane is None:
            if args.plot or args.out:
                raise UsageError('--plot and --out need --plane')
            out = point(plant, ctrl, args.count)
            out['parameters'] = params_dict(plant, ctrl)
            if args.chains:
                sensor, actuator = chains_of(args.chains, plant)
                out['chains'] = {'name': args.chains,
                                 **chain_point(plant, ctrl, sensor, actuator, args.count)}
            if args.json:
                print(json.dumps(out))
            else:
                _print_point(args.scenario, out)
                if args.chains:
                    _print_chains(out)
            return 0
        return _run_chart(args, plant, ctrl)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _run_chart(args, plant, ctrl):
    import numpy as np
    from gear_ros.core import stability as st
    names = _plane(args.plane)
    rng = _ranges(args.ranges, names)
    if args.grid < 2:
        raise UsageError('--grid must be at least 2')
    xs = np.linspace(*rng[names[0]], args.grid)
    ys = np.linspace(*rng[names[1]], args.grid)
    ch = st.chart(plant, ctrl, names[0], xs, names[1], ys)
    data = chart_json(ch, plant, ctrl)
    if args.chains:
        if args.grid > MAX_CHAIN_GRID:
            raise UsageError(f'--chains charts are computed point by point: --grid at most '
                             f'{MAX_CHAIN_GRID}, got {args.grid}')
        sensor, actuator = chains_of(args.chains, plant)
        counts = chain_chart(plant, ctrl, sensor, actuator, names, xs, ys)
        data['chains'] = {'name': args.chains, 'n_unstable': counts.tolist(),
                          'changed': int(np.sum((counts == 0) != (ch.n_unstable == 0)))}
    if args.out:
        args.out.write_text(json.dumps(data))
    if args.plot:
        plot_chart(ch, ctrl, args.plot, f'{args.scenario}: equilibrium stability over '
                                        f'{names[0]}, {names[1]} (f = kf = 0)')
    if args.json:
        print(json.dumps(data))
    else:
        share = float(np.mean(ch.n_unstable == 0))
        print(f'{args.scenario}: {args.grid} x {args.grid} chart over {names[0]}, {names[1]}: '
              f'{100 * share:.1f} % stable, {ch.boundary.shape[0]} boundary points, most '
              f'unstable roots {int(ch.n_unstable.max())}')
        if args.chains:
            share_c = float(np.mean(counts == 0))
            print(f'  with the {args.chains} chains: {100 * share_c:.1f} % stable; '
                  f'{data["chains"]["changed"]} of {counts.size} points change verdict')
    return 0


def _print_point(scenario, out):
    eq = out['equilibrium']
    print(f'{scenario}: equilibrium xe = {eq["xe"]:.6g} (static {eq["x_static"]:.6g}), '
          f'k_e = {eq["k_e"]:.6g}; {"STABLE" if out["stable"] else "UNSTABLE"}, '
          f'{out["n_unstable"]} root(s) right of the axis')
    print(f'  {out["check"]}')
    for z in out['roots']:
        print(f'  lambda = {z["re"]: .10f} {z["im"]:+.10f}i')
    for name, m in out['margins'].items():
        parts = []
        for side in ('below', 'above'):
            if m[side] is not None:
                parts.append(f'{side} at {m[side]:.6g} (omega {m["omega_" + side]:.4g})')
        where = '; '.join(parts) or f'none within {m["bounds"][0]:g}..{m["bounds"][1]:g}'
        print(f'  margin {name} = {m["value"]:.4g}: boundary {where}')


def _print_chains(out):
    ch, plain = out['chains'], out['margins']
    print(f'with the {ch["name"]} chains ({len(ch["states"])} states; sensor delay '
          f'{ch["sensor_delay"]:.4g} incl. hold {ch["hold_delay"]:.4g}, dead time '
          f'{ch["dead_time"]:.4g}): {"STABLE" if ch["stable"] else "UNSTABLE"}, '
          f'{ch["n_unstable"]} root(s) right of the axis')
    print(f'  {ch["check"]}')
    for z in ch['roots']:
        print(f'  lambda = {z["re"]: .10f} {z["im"]:+.10f}i')
    for name, m in ch['margins'].items():
        parts = []
        for side in ('below', 'above'):
            new, old = m[side], plain[name][side]
            if new is None and old is None:
                continue
            text = 'none' if new is None else f'{new:.6g}'
            was = 'none' if old is None else f'{old:.6g}'
            parts.append(f'{side} at {text} (without chains {was})')
        where = '; '.join(parts) or f'none within {m["bounds"][0]:g}..{m["bounds"][1]:g}'
        print(f'  margin {name} = {m["value"]:.4g}: boundary {where}')
