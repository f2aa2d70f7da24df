"""``gear-ros figures``: the study's parameter-study figures, analytic and numeric."""
from pathlib import Path

from gear_ros.cli import UsageError
from gear_ros.cli._common import progress

NAME = 'figures'
HELP = ("write the study's figures: effects of f, kf, g1, g2, tau_d, tau_v (g2 > 0 and the "
        "study's g2 < 0), first harmonic and half peak-to-peak apart, Floquet-judged branches; "
        'time histories and phase portraits for none/optimal/poor')
COLORS = ['tab:blue', 'tab:orange', 'tab:green', 'tab:red', 'tab:purple', 'tab:brown']
MAX_WORKERS = 64          # processes; each holds a solver and its sweep


def add_arguments(parser):
    """Register the verb's options."""
    parser.add_argument('--out', type=Path, default=Path('out/figures'),
                        help='output directory (created; default: out/figures)')
    parser.add_argument('--workers', type=int, default=None,
                        help=f'processes for the sweeps, 1 to {MAX_WORKERS} (default: one per '
                             'core)')


def figure_specs():
    """``[(file stem, title, [(label, plant, ctrl), ...])]`` of the parameter studies."""
    from gear_ros.core import load_scenario, NO_CONTROL, with_updates
    plant, ctrl = load_scenario('baseline')
    specs = [
        ('effect_f', 'no control: dynamic load f',
         [(f'f={v}', with_updates(plant, f=v), NO_CONTROL) for v in (0.1, 0.2, 0.3)]),
        ('effect_kf', 'no control: mesh stiffness fluctuation kf',
         [(f'kf={v}', with_updates(plant, kf=v), NO_CONTROL) for v in (0.1, 0.2, 0.3)]),
        ('effect_g1', 'displacement gain g1 (g2 = 0.1, tau = T/9)',
         [(f'g1={v}', plant, with_updates(ctrl, g1=v)) for v in (-0.1, 0.0, 0.1, 0.2, 0.3)]),
        ('effect_g2', 'velocity gain g2 (g1 = 0.1, tau = T/9)',
         [(f'g2={v}', plant, with_updates(ctrl, g2=v)) for v in (-0.2, -0.1, 0.0, 0.1)]),
        ('effect_tau_d', 'displacement delay tau_d (g1 = g2 = 0.1, tau_v = T/9)',
         [(f'tau_d={n}', plant, with_updates(ctrl, tau_d_T=v)) for n, v in
          (('T/9', 1 / 9), ('T/4', 0.25), ('T/3', 1 / 3), ('T/2', 0.5))]),
        ('effect_tau_v', 'velocity delay tau_v (g1 = g2 = 0.1, tau_d = T/9)',
         [(f'tau_v={n}', plant, with_updates(ctrl, tau_v_T=v)) for n, v in
          (('T/9', 1 / 9), ('T/4', 0.25), ('T/2', 0.5), ('3T/4', 0.75))]),
        ('effect_tau_v_g2_negative', "velocity delay tau_v with g2 = -0.1, the study's case "
                                     '(g1 = 0.1, tau_d = T/9)',
         [(f'tau_v={n}', plant, with_updates(ctrl, g2=-0.1, tau_v_T=v)) for n, v in
          (('T/9', 1 / 9), ('T/4', 0.25), ('T/2', 0.5), ('3T/4', 0.75))]),
    ]
    return specs


def _numeric_job(job):
    from gear_ros.core import numeric_response
    from gear_ros.core.study_check import SIGMA, SWEEP_SETTINGS
    key, plant, ctrl = job
    return key, numeric_response(plant, ctrl, SIGMA, **SWEEP_SETTINGS)


def numeric_many(jobs, workers=None):
    """:func:`gear_ros.core.numeric_response` of ``(key, plant, ctrl)`` jobs, in processes."""
    import os
    workers = workers or os.cpu_count() or 1
    if workers > 1 and len(jobs) > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=workers) as pool:
            done = list(progress(pool.map(_numeric_job, jobs), total=len(jobs), desc='sweeps'))
    else:
        done = [_numeric_job(job) for job in progress(jobs, total=len(jobs), desc='sweeps')]
    return dict(done)


def run(args):
    """Run the verb."""
    from gear_ros import plots
    from gear_ros.core import load_scenario, multiple_scales, solve
    from gear_ros.core.study_check import DENSE
    from gear_ros.outputs import check_directory
    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        raise UsageError(f'--workers {args.workers}: expected 1 to {MAX_WORKERS} processes')
    try:
        check_directory(args.out, '--out')
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    specs = figure_specs()
    jobs = [(f'{stem}:{label}', p, c) for stem, _, cases in specs for label, p, c in cases]
    numeric = numeric_many(jobs, args.workers)
    written = []
    for stem, title, items in specs:
        fig, axes = plots.response_figure()
        for i, (label, plant, ctrl) in enumerate(items):
            color = COLORS[i % len(COLORS)]
            dense = multiple_scales.response(plant, ctrl, DENSE, 'study')
            plots.plot_response(axes[0], dense, color, label)
            plots.plot_numeric(axes, numeric[f'{stem}:{label}'], color)
        plots.finish_response_figure(axes, f'{title}; thin lines: study formula (first '
                                     'harmonic); thick: continued orbits; markers: sweeps')
        path = args.out / f'{stem}.png'
        plots.save(fig, path)
        written.append(path)
    for name in ('none', 'optimal', 'poor'):
        plant, ctrl = load_scenario(name)
        result = solve(plant, ctrl, periods=200)
        path = args.out / f'time_{name}.png'
        plots.plot_run(result, path, f'{name}: g1={ctrl.g1:g}, g2={ctrl.g2:g}, '
                       f'tau_d={ctrl.tau_d_T:.3g}T, tau_v={ctrl.tau_v_T:.3g}T',
                       periods_shown=10, forcing_period=plant.forcing_period)
        written.append(path)
    for path in written:
        print(path)
    return 0
