"""
Benchmark the online tuner over the offline loop (lockstep, deterministic): what issue 14 asks.

1. Offline optimum over the tuner's box at each operating point: a brute-force 3^4 grid of the
   offline model (steady amplitude, ``sampled`` law at dt = 0.01), safe settings only
   (equilibrium abscissa <= -min_margin), polished by bounded Nelder-Mead from the best grid
   point. This reference does not use the tuner's search path (the tuner warm-starts).
2. Per method at a fixed operating point (sigma = 0, the resonance): convergence time (the
   first window after which every window stays within 10 % of the offline optimum), final cost
   against the optimum, settings applied, the largest abscissa applied.
3. Run-up through resonance (profile ``run_up``: sigma -0.3 -> 0.3 over 3000 time units,
   continuous phase) from the baseline gains: per window the measured cost against the offline
   optimum at the window's sigma (interpolated between the reference points), the first
   period after which every window stays within 10 %, and every applied setting re-checked
   from the run record with a fresh exact stability computation.
4. Load step (profile ``load_step``): rollbacks and when.

Run: ``.venv/bin/python bench/bench_tuner.py [--quick]`` (quick: fewer points, shorter runs).
"""
import argparse
import json
import math
import os
import time

from bench_tuner_table import offline_optimum as table_optimum
from gear_ros.core.params import ControllerParams, PlantParams
from gear_ros.core.stability import equilibrium_stability
from gear_ros.loop.profiles import load_profile
from gear_ros.loop.tune_offline import run_tuning
from gear_ros.loop.tuner import Model, TunerParams, with_setting
import numpy as np

WITHIN = 1.10


def offline_optimum(plant, params, evals=120):
    """3^4 grid + Nelder-Mead from the best 3 distinct grid points (bench_tuner_table's)."""
    return table_optimum(plant, params, Model(), evals=evals)


def converged_after(windows, optimum_of):
    """Return (t, index) of the first window after which all stay within WITHIN of optimum."""
    ratios = [w['cost'] / optimum_of(w['op'][0]) for w in windows]
    last_bad = max((i for i, r in enumerate(ratios) if r > WITHIN), default=-1)
    if last_bad + 1 >= len(windows):
        return None, ratios
    return windows[last_bad + 1]['t'], ratios


def recheck(applied):
    """Fresh exact stability of every applied setting (from the run record)."""
    worst, unstable = -math.inf, 0
    for a in applied:
        plant = PlantParams(f0=a['f0'])
        res = equilibrium_stability(plant, with_setting(ControllerParams(), list(
            a['setting'].values())))
        unstable += not res.stable
        worst = max(worst, res.spectrum.abscissa)
    return unstable, worst


def fixed_point(method, periods, params, opt):
    t0 = time.perf_counter()
    r = run_tuning(PlantParams(), ControllerParams(), params, periods=periods)
    wall = time.perf_counter() - t0
    T = PlantParams().forcing_period
    t_conv, ratios = converged_after(r['windows'], lambda s: opt)
    unstable, worst = recheck(r['applied'])
    return {'method': method, 'periods_run': periods,
            'converged_periods': None if t_conv is None else t_conv / T,
            'final_ratio': ratios[-1], 'first_cost': r['windows'][0]['cost'],
            'final_cost': r['windows'][-1]['cost'], 'applied': len(r['applied']),
            'unstable_applied': unstable, 'max_abscissa': worst, 'wall_s': wall,
            'final': r['final']}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--quick', action='store_true')
    ap.add_argument('--json', help='write the results to this file')
    ap.add_argument('--skip-fixed', action='store_true', help='skip the fixed-point table')
    ap.add_argument('--runup-methods', default='model,es', help='methods for the run-up')
    ap.add_argument('--rate', type=float, help='every rate limit (per forcing period) for the '
                    'run-up and load step (default: the tuner default 0.02)')
    ap.add_argument('--skip-load-step', action='store_true')
    args = ap.parse_args()
    params = TunerParams()
    print(f'# bench_tuner (load {"/".join(f"{v:.2f}" for v in os.getloadavg())})')
    results = {}

    # 1. offline optimum at each operating point
    sigmas = np.linspace(-0.3, 0.3, 5 if args.quick else 13)
    t0 = time.perf_counter()
    ref = [offline_optimum(PlantParams(sigma=float(s)), params)[0] for s in sigmas]
    base_amp = Model().costs(PlantParams(), [ControllerParams()])[0]
    print(f'offline optimum over the box, {len(sigmas)} points ({time.perf_counter() - t0:.0f}'
          ' s):')
    print('| sigma | optimum amplitude | baseline gains |')
    print('|---|---|---|')
    base = Model().costs(PlantParams(), [ControllerParams()])
    for s, a in zip(sigmas, ref):
        b = Model().costs(PlantParams(sigma=float(s)), [ControllerParams()])[0]
        print(f'| {s:+.3f} | {a:.4f} | {b:.4f} |')
    results['reference'] = {'sigma': sigmas.tolist(), 'optimum': ref}
    del base, base_amp

    def optimum_of(sigma):
        return float(np.interp(sigma, sigmas, ref))

    opt0 = optimum_of(0.0)

    # 2. per method at sigma = 0
    rows = [] if args.skip_fixed else [
        fixed_point('model', 40 if args.quick else 80, params, opt0),
        fixed_point('es', 150 if args.quick else 400, TunerParams(method='es'), opt0)]
    print('\nper method at sigma = 0 (optimum %.4f), from the baseline gains:' % opt0)
    print('| method | periods run | converged (periods, within 10 %) | final cost / optimum '
          '| settings applied | unstable applied | max abscissa applied | wall s |')
    print('|---|---|---|---|---|---|---|---|')
    for r in rows:
        conv = 'not within 10 %' if r['converged_periods'] is None else \
            f'{r["converged_periods"]:.0f}'
        print(f'| {r["method"]} | {r["periods_run"]} | {conv} | {r["final_ratio"]:.3f} | '
              f'{r["applied"]} | {r["unstable_applied"]} | {r["max_abscissa"]:.4f} | '
              f'{r["wall_s"]:.0f} |')
    results['fixed'] = rows

    # 3. run-up through resonance
    rates = {} if args.rate is None else {f'rate_{n}': args.rate for n in
                                          ('g1', 'g2', 'tau_d_T', 'tau_v_T')}
    profile = load_profile('run_up')
    T0 = PlantParams(sigma=-0.3).forcing_period
    for method in args.runup_methods.split(','):
        t0 = time.perf_counter()
        p = TunerParams(method=method, **rates)
        t_end = 1100.0 if args.quick else profile.duration
        r = run_tuning(PlantParams(), ControllerParams(), p, profile=profile, t_end=t_end)
        wall = time.perf_counter() - t0
        t_conv, ratios = converged_after(r['windows'], optimum_of)
        unstable, worst = recheck(r['applied'])
        per_window = p.window_periods if method == 'model' else 1
        periods_total = len(r['windows']) * per_window
        print(f'\nrun-up ({method}), {r["steps"]} steps, {len(r["windows"])} windows, '
              f'{wall:.0f} s wall:')
        print('| sigma | measured cost | optimum | ratio |')
        print('|---|---|---|---|')
        marks = np.linspace(-0.3, 0.3, 7)
        for m in marks:
            i = int(np.argmin([abs(w['op'][0] - m) for w in r['windows']]))
            w = r['windows'][i]
            print(f'| {w["op"][0]:+.3f} | {w["cost"]:.4f} | {optimum_of(w["op"][0]):.4f} | '
                  f'{ratios[i]:.3f} |')
        within = 'never' if t_conv is None else f'{(t_conv) / T0:.0f} periods of the start ' \
            f'forcing period (t = {t_conv:.0f}, sigma = ' \
            f'{next(w["op"][0] for w in r["windows"] if w["t"] == t_conv):+.3f})'
        after = [x for x, w in zip(ratios, r['windows']) if t_conv and w['t'] >= t_conv]
        first = next((i for i, x in enumerate(ratios) if x <= WITHIN), None)
        if first is not None:
            rest = ratios[first:]
            print(f'first window within 10 %: t = {r["windows"][first]["t"]:.0f} '
                  f'({r["windows"][first]["t"] / T0:.0f} periods of the start forcing period); '
                  f'from there {sum(x <= WITHIN for x in rest)} of {len(rest)} windows within '
                  f'10 %, max ratio {max(rest):.3f}, median {np.median(rest):.3f}')
        print(f'within 10 % of the optimum at every later window after: {within}; '
              f'windows over: {sum(x > WITHIN for x in ratios)} of {len(ratios)}; '
              f'max ratio after it: {max(after) if after else math.nan:.3f}')
        print(f'applied settings: {len(r["applied"])}, unstable (fresh recheck): {unstable}, '
              f'max abscissa {worst:.4f}; unsafe steps rejected: '
              f'{r["state"]["unsafe_rejected"]}; rollbacks: {r["rollbacks"]}; '
              f'periods {periods_total}')
        results[f'run_up_{method}'] = {'t_conv': t_conv, 'ratios': ratios,
                                       'unstable': unstable, 'max_abscissa': worst,
                                       'applied': len(r['applied']), 'wall_s': wall}

    # 4. load step: rollback
    profile = load_profile('load_step')
    for method in () if args.skip_load_step else ('model', 'es'):
        r = run_tuning(PlantParams(), ControllerParams(), TunerParams(method=method, **rates),
                       profile=profile, t_end=900.0 if args.quick else profile.duration)
        events = [(w['t'], w['cost'], w['events']) for w in r['windows'] if w['events']]
        before = [w['cost'] for w in r['windows'] if w['t'] < 600.0][-1]
        after = [w['cost'] for w in r['windows'] if 600.0 < w['t'] < 1200.0]
        print(f'\nload step ({method}; f 0.2 -> 0.4, f0 0.215 -> 0.3 at t = 600, back at '
              f'1200): cost before {before:.4f}, first after {after[0]:.4f}, last before the '
              f'return {after[-1]:.4f}; events: ' + ('; '.join(
                  f't = {t:.0f} cost {c:.4f} {",".join(e)}' for t, c, e in events) or 'none'))
        unstable, worst = recheck(r['applied'])
        print(f'rollbacks {r["rollbacks"]}, applied {len(r["applied"])}, unstable applied '
              f'{unstable}, final cost {r["windows"][-1]["cost"]:.4f}')
        results[f'load_step_{method}'] = {'events': events, 'rollbacks': r['rollbacks'],
                                          'unstable': unstable}
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump(results, fh, default=float)


if __name__ == '__main__':
    main()
