"""
``gear-ros tune``: the online tuner over the offline loop (lockstep, deterministic).

``--check FILE.mcap`` instead reads a recording (``gear-ros bringup --tuner ... --record``)
and re-checks every setting the controller took (its ``/parameter_events``) with a fresh
exact stability computation at every static load ``f0`` the plant reported (with ``--chains``,
the chain-aware one): exit 1 when one is unstable or within the margin.

``--build-table FILE`` instead computes the optimum table along ``--profile``'s path
(:mod:`gear_ros.loop.optimum_table`; the model of ``--chains``, the box and margin of the
``--tuner`` overrides) and writes it; ``--table FILE`` (or ``auto``: the cached table of the
profile, built on first use) gives it to the model and bo methods.
"""
import json
from pathlib import Path

from gear_ros.cli import UsageError
from gear_ros.cli._common import add_scenario_arguments, parse_value, positive_int, resolve

NAME = 'tune'
HELP = 'tune g1, g2, tau_d_T, tau_v_T online over the offline loop, optionally under a profile'


def add_arguments(parser):
    """Register the verb's options."""
    add_scenario_arguments(parser)
    parser.add_argument('--profile', help='operating profile: a preset (run_up, load_step) or '
                                          'a YAML file (default: none, fixed conditions)')
    parser.add_argument('--method', choices=('es', 'model', 'bo'), default='model',
                        help='extremum seeking, the offline model (multi-start Nelder-Mead) '
                             'or the offline model by Bayesian optimisation (default: model)')
    parser.add_argument('--chains', choices=('ideal', 'lab', 'degraded'), default='ideal',
                        help='sensor, actuator and load chain preset of the plant; model and '
                             'bo then use the chain model (default: ideal)')
    parser.add_argument('--table', metavar='FILE|auto',
                        help='optimum table for the model and bo methods: a file from '
                             '--build-table, or auto (the one of the profile, cached; built '
                             'on first use)')
    parser.add_argument('--build-table', type=Path, metavar='FILE',
                        help='compute the optimum table along --profile, write it, and stop')
    parser.add_argument('--table-spacing', type=float, default=0.01,
                        help='--build-table/--table auto: largest step between table points '
                             'in sigma, f0, f and kf (default 0.01)')
    parser.add_argument('--workers', type=positive_int, default=None,
                        help='--build-table/--table auto: processes (default: every core)')
    parser.add_argument('--check', type=Path, metavar='FILE.mcap',
                        help='re-check the settings applied in a recording (no tuning run)')
    parser.add_argument('--margin', type=float, default=None,
                        help='--check: the required margin (default: the tuner default)')
    parser.add_argument('--periods', type=positive_int, default=None,
                        help='forcing periods to run (default: the profile length, else 100)')
    parser.add_argument('--tuner', dest='tuner_overrides', action='append', default=[],
                        metavar='NAME=VALUE',
                        help='override one tuner parameter (repeatable), e.g. apply=log '
                             'rate_g1=0.05 window_periods=6')
    parser.add_argument('--out', type=Path, help='write the run record (cost history, '
                                                 'applied settings, final setting) as JSON')
    parser.add_argument('--json', action='store_true', help='print one JSON summary')


def tuner_params(method, overrides):
    """Return validated ``TunerParams`` from ``--method`` and ``--tuner NAME=VALUE`` items."""
    from dataclasses import fields, replace
    from gear_ros.loop.tuner import TunerParams, validate_tuner
    defaults = {f.name: f.default for f in fields(TunerParams)}
    kw = {'method': method}
    for item in overrides:
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or name not in defaults:
            raise UsageError(f'--tuner expects NAME=VALUE with NAME one of '
                             f'{", ".join(defaults)}, got {item!r}')
        default = defaults[name]
        try:
            if isinstance(default, str):
                kw[name] = text.strip()
            elif isinstance(default, int) and not isinstance(default, bool):
                kw[name] = int(text)
            else:
                kw[name] = parse_value(text, default)
        except ValueError as exc:
            raise UsageError(f'{name}: {exc}') from None
    params = replace(TunerParams(), **kw)
    errors = validate_tuner(params)
    if errors:
        raise UsageError('; '.join(errors))
    return params


def check_recording(path, plant, ctrl, min_margin, chains=None):
    """
    Return the settings the controller took in recording ``path``, each re-checked.

    ``chains``: ``(SensorParams, ActuatorParams)`` of the loop: the chain-aware abscissa
    (:func:`gear_ros.loop.chain_stability.abscissa`) instead of the plain equilibrium's.

    A dict: ``settings`` (each ``{'log_time_ns', 'setting', 'abscissa'}``: the worst
    rightmost root over the ``f0`` values seen), ``f0`` (the static loads checked),
    ``unstable`` (count with abscissa > -min_margin or no equilibrium), ``max_abscissa``.
    """
    import math
    from gear_ros.cli.analyze import load_operating_points
    from gear_ros.core.stability import equilibrium_stability
    from gear_ros.io import bag_io
    from gear_ros.loop.chain_stability import abscissa
    from gear_ros.loop.tuner import setting_of, TUNED
    from dataclasses import replace
    f0s = sorted({plant.f0} | {p['f0'] for p in load_operating_points(path)})
    events = {}
    for c in bag_io.parameter_timeline(path):
        if c.node.lstrip('/') == 'gear_controller' and c.name in TUNED and c.kind == 'changed':
            events.setdefault(c.log_time_ns, {})[c.name] = float(c.value)
    current = ctrl
    settings = []
    for log_ns in sorted(events):
        current = replace(current, **events[log_ns])
        worst = -math.inf
        for f0 in f0s:
            if chains is not None:
                a = abscissa(replace(plant, f0=f0), current, *chains[:2])
                worst = max(worst, a if math.isfinite(a) else math.inf)
                continue
            try:
                res = equilibrium_stability(replace(plant, f0=f0), current)
                a = res.spectrum.abscissa if res.stable or math.isfinite(
                    res.spectrum.abscissa) else math.inf
            except ValueError:
                a = math.inf
            worst = max(worst, a)
        settings.append({'log_time_ns': log_ns, 'abscissa': worst,
                         'setting': dict(zip(TUNED, setting_of(current).tolist()))})
    bad = sum(not (s['abscissa'] <= -min_margin) for s in settings)
    return {'settings': settings, 'f0': f0s, 'unstable': bad,
            'max_abscissa': max((s['abscissa'] for s in settings), default=math.nan)}


def _run_check(args, plant, ctrl):
    from gear_ros.loop.tuner import TunerParams
    if not args.check.is_file():
        raise UsageError(f'--check {args.check}: no such file')
    margin = TunerParams().min_margin if args.margin is None else args.margin
    chains = None
    if args.chains != 'ideal':
        from gear_ros.loop.presets import preset
        chains = preset(args.chains)
    try:
        report = check_recording(args.check, plant, ctrl, margin, chains)
    except (ValueError, OSError) as exc:
        raise UsageError(f'--check {args.check}: {exc}') from None
    if args.json:
        print(json.dumps({k: v for k, v in report.items() if k != 'settings'}
                         | {'settings_applied': len(report['settings'])}, default=float))
    else:
        print(f'{args.check}: {len(report["settings"])} settings applied to the controller, '
              f'{report["unstable"]} unstable or within the margin {margin:g} (checked at f0 '
              + ', '.join(f'{f:g}' for f in report['f0'])
              + f'); max abscissa {report["max_abscissa"]:.4g}')
    return 1 if report['unstable'] else 0


def _table(args, plant, ctrl, params, profile):
    """Return the optimum table of ``--table``/``--build-table`` (None: none)."""
    import os
    import time
    from gear_ros.loop import optimum_table as ot
    from gear_ros.loop import table_builder
    if args.build_table is None and args.table in (None, ''):
        return None
    if args.build_table is not None or args.table == 'auto':
        if profile is None:
            raise UsageError('--build-table and --table auto need --profile (the path)')
        if not args.table_spacing > 0:
            raise UsageError(f'--table-spacing must be positive, got {args.table_spacing:g}')
        if args.build_table is not None and not args.build_table.parent.exists():
            raise UsageError(f'directory {args.build_table.parent} does not exist')
        try:
            points = ot.path_points(profile, plant, args.table_spacing)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        workers = args.workers or os.cpu_count() or 1
        t0 = time.perf_counter()
        if args.build_table is not None:
            table = table_builder.build_table(plant, ctrl, params, points, args.chains, workers)
            table.save(args.build_table)
        else:
            table = table_builder.table_for(plant, ctrl, params, points, args.chains, workers)
        print(f'optimum table {table.path}: {len(table)} points along {profile.name}, '
              f'{time.perf_counter() - t0:.1f} s', file=__import__('sys').stderr)
        return table
    try:
        table = ot.OptimumTable.load(args.table)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    problems = table.mismatches(ctrl, params, args.chains, plant)
    if problems:
        raise UsageError(f'--table {args.table} does not fit: ' + '; '.join(problems))
    return table


def run(args):
    """Run the verb."""
    from gear_ros.loop.profiles import load_profile
    from gear_ros.loop.tune_offline import run_tuning
    from gear_ros.loop.tuner import model_for
    plant, ctrl = resolve(args)
    if args.check is not None:
        return _run_check(args, plant, ctrl)
    params = tuner_params(args.method, args.tuner_overrides)
    chains = None
    model = None if args.method == 'es' else model_for(args.chains)
    if args.chains != 'ideal':
        from gear_ros.loop.presets import preset
        chains = (*preset(args.chains), 0)
    profile = None
    if args.profile:
        try:
            profile = load_profile(args.profile, plant)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    table = _table(args, plant, ctrl, params, profile)
    if args.build_table is not None:
        print(json.dumps({'table': table.path, 'points': len(table)}) if args.json else
              f'{table.path}: {len(table)} points')
        return 0
    if args.out is not None and not args.out.parent.exists():
        raise UsageError(f'directory {args.out.parent} does not exist')
    if args.periods is not None:
        kw = {'periods': args.periods}
    elif profile is not None:
        kw = {'t_end': profile.duration}
    else:
        kw = {'periods': 100}
    record = run_tuning(plant, ctrl, params, profile=profile, chains=chains, model=model,
                        table=table, **kw)
    summary = {'scenario': str(args.scenario), 'profile': profile.name if profile else None,
               'method': params.method, 'status': record['status'],
               'final': record['final'], 'final_cost': record['state']['cost'],
               'first_cost': record['windows'][0]['cost'] if record['windows'] else None,
               'windows': len(record['windows']), 'applied': len(record['applied']),
               'rollbacks': record['rollbacks'],
               'unsafe_rejected': record['state']['unsafe_rejected'],
               'max_abscissa_applied': record['max_abscissa']}
    if args.out is not None:
        args.out.write_text(json.dumps({'summary': summary, **record}, default=float))
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        print(f'{summary["method"]}: cost {summary["first_cost"]:.4g} -> '
              f'{summary["final_cost"]:.4g} over {summary["windows"]} windows, '
              f'{summary["applied"]} settings applied, {summary["rollbacks"]} rollbacks; final '
              + ', '.join(f'{k}={v:.4g}' for k, v in summary['final'].items()))
        for w in record['windows']:
            print(f'  t={w["t"]:9.2f} sigma={w["op"][0]:+.3f} f={w["op"][2]:.3f} '
                  f'cost={w["cost"]:.5f} ' + ' '.join(f'{v:.4f}' for v in w['setting'])
                  + (f' {",".join(w["events"])}' if w['events'] else ''))
    return 0 if record['status'] == 'running' else 1
