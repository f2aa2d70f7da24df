"""``gear-ros tune``: the online tuner over the offline loop (lockstep, deterministic)."""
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
    parser.add_argument('--method', choices=('es', 'model'), default='model',
                        help='extremum seeking or the offline model (default: model)')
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


def run(args):
    """Run the verb."""
    from gear_ros.loop.profiles import load_profile
    from gear_ros.loop.tune_offline import run_tuning
    plant, ctrl = resolve(args)
    params = tuner_params(args.method, args.tuner_overrides)
    profile = None
    if args.profile:
        try:
            profile = load_profile(args.profile, plant)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.out is not None and not args.out.parent.exists():
        raise UsageError(f'directory {args.out.parent} does not exist')
    if args.periods is not None:
        kw = {'periods': args.periods}
    elif profile is not None:
        kw = {'t_end': profile.duration}
    else:
        kw = {'periods': 100}
    record = run_tuning(plant, ctrl, params, profile=profile, **kw)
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
