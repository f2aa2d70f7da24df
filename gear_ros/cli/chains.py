"""``gear-ros chains``: what a real sensor/actuator loop costs the control (figures + JSON)."""
import json
from pathlib import Path
import sys

from gear_ros.cli import UsageError
from gear_ros.cli._common import add_scenario_arguments, positive_int, resolve

NAME = 'chains'
HELP = ('amplitude reduction against sensor noise, actuator bandwidth and sensor delay (best '
        'tau_d), Monte Carlo of the lab/degraded presets with 95 % intervals')


def add_arguments(parser):
    """Register the verb's options."""
    add_scenario_arguments(parser)
    parser.add_argument('--out', type=Path, default=Path('out/chains'),
                        help='output directory for figures and chains.json (default: '
                             'out/chains)')
    parser.add_argument('--seeds', type=positive_int, default=8,
                        help='seeds per noisy sweep point (default: 8)')
    parser.add_argument('--periods', type=positive_int, default=100,
                        help='forcing periods per sweep run (default: 100)')
    parser.add_argument('--mc-seeds', type=positive_int, default=100,
                        help='Monte Carlo seeds per preset (default: 100)')
    parser.add_argument('--mc-periods', type=positive_int, default=200,
                        help='forcing periods per Monte Carlo run (default: 200)')
    parser.add_argument('--steady-periods', type=positive_int, default=20,
                        help='final periods the amplitude is taken over (default: 20)')
    parser.add_argument('--face-width-mm', type=float, default=20.0,
                        help='face width for the physical scales (the study gives none; '
                             'default: 20 mm, steel)')
    parser.add_argument('--json', action='store_true', help='print the result as JSON')


def run(args):
    """Run the verb."""
    from gear_ros.core.units import GearUnits
    from gear_ros.loop import robustness
    plant, ctrl = resolve(args)
    if not args.steady_periods < args.periods or not args.steady_periods < args.mc_periods:
        raise UsageError('--steady-periods must be below --periods and --mc-periods')
    try:
        units = GearUnits.from_gear(face_width=args.face_width_mm * 1e-3)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f'cannot create {args.out}: {exc.strerror}') from None
    result = robustness.study(
        plant, ctrl, units, seeds=args.seeds, periods=args.periods,
        steady_periods=args.steady_periods, mc_seeds=args.mc_seeds,
        mc_periods=args.mc_periods, progress=lambda m: print(m, file=sys.stderr))
    result['units'] = units.summary()
    (args.out / 'chains.json').write_text(json.dumps(result, indent=1))
    paths = plot(result, args.out)
    if args.json:
        print(json.dumps(result))
        return 0
    o = result['open']
    print(f'open loop A = {o["amplitude"]:.4g} ({units.um(o["amplitude"]):.3g} um); ideal '
          f'loop A = {o["controlled_ideal"]:.4g}, reduction {o["reduction_ideal"]:.1%}')
    d = result['delay']
    print('best tau_d [T] by sensor delay [ms]: ' + ', '.join(
        f'{dm:g}: {b:.3g}' for dm, b in zip(d['delay_ms'], d['best_tau_d_T'])))
    for name, m in result['monte_carlo'].items():
        print(f'{name}: A = {m["mean"]:.4g} +- {m["ci95"]:.2g} (95 %, {len(m["amplitude"])} '
              f'seeds; {m["amplitude_um"]:.3g} um), reduction {m["reduction_mean"]:.1%} '
              f'+- {m["reduction_ci95"]:.1%}, diverged {m["diverged"]}')
    for path in paths + [args.out / 'chains.json']:
        print(path)
    return 0


def plot(result, out_dir):
    """Write the study's figures into ``out_dir``; return their paths."""
    import numpy as np

    from gear_ros import plots
    paths = []
    for key, xlabel, stem, xscale in (
            ('noise', 'sensor noise RMS [um]', 'reduction_vs_noise', 'symlog'),
            ('bandwidth', 'actuator bandwidth [Hz] (0 = ideal)', 'reduction_vs_bandwidth',
             'symlog')):
        t = result[key]
        xs = t[next(k for k in t if k.endswith(('_um', '_hz')))]
        fig, ax = plots.new_figure()
        ax.errorbar(xs, t['reduction'], yerr=t['reduction_ci95'], marker='o', capsize=3)
        ax.axhline(result['open']['reduction_ideal'], color='grey', ls='--', label='ideal loop')
        ax.set_xscale(xscale, linthresh=min(x for x in xs if x > 0))
        ax.set_xlabel(xlabel)
        ax.set_ylabel('amplitude reduction 1 - A / A_open')
        ax.grid(alpha=0.3)
        ax.legend()
        paths.append(out_dir / f'{stem}.png')
        plots.save(fig, paths[-1])
    d = result['delay']
    fig, (ax1, ax2) = plots.plt.subplots(1, 2, figsize=(11.0, 4.5))
    for i, dm in enumerate(d['delay_ms']):
        ax1.plot(d['tau_d_T'], d['amplitude'][i], marker='.', label=f'{dm:g} ms')
    ax1.set_xlabel('tau_d [T]')
    ax1.set_ylabel('steady amplitude A')
    ax1.legend(title='sensor delay', fontsize=7)
    ax1.grid(alpha=0.3)
    ax2.plot(d['delay_T'], d['best_tau_d_T'], marker='o', label='best tau_d')
    ax2.plot(d['delay_T'], [d['best_tau_d_T'][0] - x for x in d['delay_T']], ls='--',
             label='best(0) - delay')
    ax2.set_xlabel('sensor delay [T]')
    ax2.set_ylabel('best tau_d [T]')
    ax2.legend()
    ax2.grid(alpha=0.3)
    paths.append(out_dir / 'best_tau_d_vs_delay.png')
    plots.save(fig, paths[-1])
    fig, ax = plots.new_figure()
    for name, m in result['monte_carlo'].items():
        a = np.asarray(m['amplitude'])
        ax.hist(a[np.isfinite(a)], bins=20, alpha=0.5,
                label=f'{name}: {m["mean"]:.4f} +- {m["ci95"]:.4f} (95 %)')
    ax.axvline(result['open']['controlled_ideal'], color='k', ls='--', label='ideal loop')
    ax.set_xlabel('steady amplitude A')
    ax.set_ylabel('seeds')
    ax.legend(fontsize=8)
    paths.append(out_dir / 'monte_carlo.png')
    plots.save(fig, paths[-1])
    return paths
