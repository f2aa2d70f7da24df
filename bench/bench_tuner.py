"""
Benchmark the online tuner over the offline loop (lockstep, deterministic): what issue 14 asks.

1. Offline optimum over the tuner's box at each operating point: a brute-force 3^4 grid of the
   offline model (steady amplitude, ``sampled`` law at dt = 0.01), safe settings only
   (equilibrium abscissa <= -min_margin), polished by bounded Nelder-Mead from the best grid
   point. This reference does not use the tuner's search path (the tuner warm-starts).
2. Run-up through resonance (profile ``run_up``: sigma -0.3 -> 0.3 over 3000 time units,
   continuous phase) from the baseline gains: per window the measured cost against the offline
   optimum at the window's sigma (interpolated between the reference points), the first
   period after which every window stays within 10 %, and every applied setting re-checked
   from the run record with a fresh exact stability computation.
3. Load step (profile ``load_step``): rollbacks and when.

The fixed operating point (sigma = 0), per method and chains, is ``bench_tuner_table.py``.

Options: ``--chains lab`` runs the plant with the lab rig's sensor, actuator and load chains
(the model methods then use the chain model, the safety test and the recheck the chain-aware
stability, the reference the chain model); ``--table-spacing S`` gives the model methods an
optimum table along the profile's path (points at most ``S`` apart; built once, cached);
``--reference-points N`` sigma points of the reference (computed in ``--workers`` processes,
kept in ``--reference-cache FILE`` when given). The search time per optimisation (wall, this
machine) is printed with and without the table.

Run: ``.venv/bin/python bench/bench_tuner.py [--quick]`` (quick: fewer points, shorter runs).
"""
import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import math
import multiprocessing
import os
import time

from bench_tuner_table import offline_optimum as table_optimum, recheck
from gear_ros.core.params import ControllerParams, PlantParams
from gear_ros.loop.optimum_table import path_points
from gear_ros.loop.presets import preset
from gear_ros.loop.profiles import load_profile
from gear_ros.loop.table_builder import table_for
from gear_ros.loop.tune_offline import run_tuning
from gear_ros.loop.tuner import model_for, search, SearchRequest, TunerParams
import numpy as np

WITHIN = 1.10


def offline_optimum(plant, params, evals=120, chains='ideal'):
    """3^4 grid + Nelder-Mead from the best 3 distinct grid points (bench_tuner_table's)."""
    return table_optimum(plant, params, model_for(chains), evals=evals)


def _reference_point(args):
    sigma, params, chains = args
    return offline_optimum(PlantParams(sigma=sigma), params, chains=chains)[0]


def reference(sigmas, params, chains, workers, cache=None):
    """Return the offline optimum at every sigma (``workers`` processes; kept in ``cache``)."""
    lo, hi = params.box()
    key = (f'{chains}:margin {params.min_margin:g}:box {lo.tolist()} {hi.tolist()}:'
           + ','.join(f'{s:.6f}' for s in sigmas))
    stored = {}
    if cache and os.path.exists(cache):
        with open(cache) as fh:
            stored = json.load(fh)
    if key not in stored:
        ctx = multiprocessing.get_context('spawn')
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            stored[key] = list(pool.map(_reference_point,
                                        [(float(s), params, chains) for s in sigmas]))
        if cache:
            with open(cache, 'w') as fh:
                json.dump(stored, fh)
    return stored[key]


def converged_after(windows, optimum_of):
    """Return (t, index) of the first window after which all stay within WITHIN of optimum."""
    ratios = [w['cost'] / optimum_of(w['op'][0]) for w in windows]
    last_bad = max((i for i, r in enumerate(ratios) if r > WITHIN), default=-1)
    if last_bad + 1 >= len(windows):
        return None, ratios
    return windows[last_bad + 1]['t'], ratios


def every_period(trace, profile, optimum_of, after):
    """
    Ratio to the optimum of every forcing period of the true x from sim time ``after`` on.

    Transients included (the tuner's windows skip them): the trace is cut into forcing
    periods of the profile's sigma at each period's start; per period the half peak-to-peak
    over the optimum at its middle. Returns ``[(t_middle, sigma_middle, ratio)]``.
    """
    t, x = np.asarray(trace['t']), np.asarray(trace['x'])
    out, start = [], after
    while True:
        sigma = profile.values_at(PlantParams(), start)['sigma']
        end = start + PlantParams(sigma=sigma).forcing_period
        if end > t[-1]:
            return out
        sel = (t >= start) & (t < end)
        mid = profile.values_at(PlantParams(), 0.5 * (start + end))['sigma']
        out.append((0.5 * (start + end), mid, 0.5 * float(np.ptp(x[sel])) / optimum_of(mid)))
        start = end


def search_times(params, chains, table, sigmas):
    """Median wall time of one optimisation (fresh: grid; and from the table) at ``sigmas``."""
    out = {}
    for label, tab in (('full', False), ('table', table)):
        if label == 'table' and table is None:
            continue
        times = []
        for s in sigmas:
            req = SearchRequest(plant=PlantParams(sigma=float(s)), ctrl=ControllerParams(),
                                params=params, model=chains)
            t0 = time.perf_counter()
            search(req, table=tab)
            times.append(time.perf_counter() - t0)
        out[label] = float(np.median(times))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--quick', action='store_true')
    ap.add_argument('--json', help='write the results to this file')
    ap.add_argument('--runup-methods', default='model,es', help='methods for the run-up')
    ap.add_argument('--rate', type=float, help='every rate limit (per forcing period) for the '
                    'run-up and load step (default: the tuner default 0.02)')
    ap.add_argument('--skip-load-step', action='store_true')
    ap.add_argument('--chains', default='ideal', choices=('ideal', 'lab', 'degraded'))
    ap.add_argument('--table-spacing', type=float, default=0.0,
                    help='optimum table along the run-up path, points this far apart (0: none)')
    ap.add_argument('--reference-points', type=int, default=25)
    ap.add_argument('--reference-cache', help='JSON file keeping the reference between runs')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--tuner', action='append', default=[], metavar='NAME=VALUE',
                    help='override a tuner parameter (numbers only): the runs and the '
                         'reference (its box and margin)')
    args = ap.parse_args()
    extra = {}
    for item in args.tuner:
        name, _, text = item.partition('=')
        extra[name] = type(getattr(TunerParams(), name))(float(text))
    params = TunerParams(**extra)
    print(f'# bench_tuner (load {"/".join(f"{v:.2f}" for v in os.getloadavg())}, chains '
          f'{args.chains}, table spacing {args.table_spacing:g})')
    results = {}
    chains = None if args.chains == 'ideal' else (*preset(args.chains), 0)

    # 1. offline optimum at each operating point
    sigmas = np.linspace(-0.3, 0.3, 5 if args.quick else args.reference_points)
    t0 = time.perf_counter()
    ref = reference(sigmas, params, args.chains, args.workers, args.reference_cache)
    print(f'offline optimum over the box, {len(sigmas)} points ({time.perf_counter() - t0:.0f}'
          ' s, or cached):')
    print('| sigma | optimum amplitude |')
    print('|---|---|')
    for s, a in zip(sigmas, ref):
        print(f'| {s:+.3f} | {a:.4f} |')
    results['reference'] = {'sigma': sigmas.tolist(), 'optimum': ref}

    best_known = []        # (sigma, cost) of the table's optima: the reference takes the lower

    def optimum_of(sigma):
        r = float(np.interp(sigma, sigmas, ref))
        if best_known:
            s, c = np.array(best_known).T
            r = min(r, float(np.interp(sigma, s, c)))
        return r

    # 2. run-up through resonance
    rates = {} if args.rate is None else {f'rate_{n}': args.rate for n in
                                          ('g1', 'g2', 'tau_d_T', 'tau_v_T')}
    profile = load_profile('run_up')
    T0 = PlantParams(sigma=-0.3).forcing_period
    for method in [m for m in args.runup_methods.split(',') if m not in ('', 'none')]:
        p = TunerParams(method=method, **rates, **extra)
        model = None if method == 'es' else model_for(args.chains)
        table = None
        if args.table_spacing > 0 and method != 'es':
            t0 = time.perf_counter()
            table = table_for(PlantParams(), ControllerParams(), p,
                              path_points(profile, PlantParams(), args.table_spacing),
                              args.chains, workers=args.workers)
            print(f'\noptimum table: {len(table)} points, {time.perf_counter() - t0:.0f} s '
                  f'(built, or read from {table.path})')
            best_known[:] = sorted((float(pt[0]), per[0][1]) for pt, per in zip(
                table.points, table.optima) if per)
            lower = [(s, c, optimum_of(s)) for s, c in zip(sigmas, ref) if optimum_of(s) < c]
            print(f'reference lowered to the table optimum at {len(lower)} of {len(sigmas)} '
                  'points' + ''.join(f'; {s:+.3f}: {c:.4f} -> {o:.4f}' for s, c, o in lower))
        if method != 'es':
            times = search_times(p, args.chains, table, np.linspace(-0.25, 0.25, 3))
            print('one optimisation, median wall s: ' + ', '.join(
                f'{k} {v:.2f}' for k, v in times.items()))
        t0 = time.perf_counter()
        t_end = 1100.0 if args.quick else profile.duration
        r = run_tuning(PlantParams(), ControllerParams(), p, profile=profile, t_end=t_end,
                       model=model, chains=chains, table=table)
        wall = time.perf_counter() - t0
        t_conv, ratios = converged_after(r['windows'], optimum_of)
        unstable, worst = recheck(r['applied'], args.chains)
        print(f'\nrun-up ({method}), {r["steps"]} steps, {len(r["windows"])} windows, '
              f'{wall:.0f} s wall, {r["state"]["optimisations"]} optimisations, '
              f'{r["state"]["model_evaluations"]} model runs:')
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
            for i, x in enumerate(ratios):
                if i >= first and x > WITHIN:
                    w = r['windows'][i]
                    print(f'  over: t = {w["t"]:.0f}, sigma = {w["op"][0]:+.4f}, ratio '
                          f'{x:.3f}, setting {tuple(round(v, 3) for v in w["setting"])}')
            listed = every_period(r['trace'], profile, optimum_of, r['windows'][first]['t'])
            periods = [x for _, _, x in listed]
            print(f'every forcing period of the true x from there (transients included): '
                  f'{sum(x <= WITHIN for x in periods)} of {len(periods)} within 10 %, '
                  f'{sum(x <= 1.25 for x in periods)} within 25 %, max ratio '
                  f'{max(periods):.3f}, median {np.median(periods):.3f}; over 10 %: '
                  + (', '.join(f't {t:.0f} sigma {sg:+.3f} {x:.2f}x' for t, sg, x in listed
                               if x > WITHIN) or 'none'))
        print(f'within 10 % of the optimum at every later window after: {within}; '
              f'windows over: {sum(x > WITHIN for x in ratios)} of {len(ratios)}; '
              f'max ratio after it: {max(after) if after else math.nan:.3f}')
        print(f'applied settings: {len(r["applied"])}, unstable (fresh recheck, '
              f'{args.chains}): {unstable}, max abscissa {worst:.4f}; unsafe steps rejected: '
              f'{r["state"]["unsafe_rejected"]}; rollbacks: {r["rollbacks"]}; '
              f'periods {r["state"]["periods"]}')
        results[f'run_up_{method}'] = {'t_conv': t_conv, 'ratios': ratios,
                                       'unstable': unstable, 'max_abscissa': worst,
                                       'applied': len(r['applied']), 'wall_s': wall}

    # 3. load step: rollback
    profile = load_profile('load_step')
    cases = () if args.skip_load_step else (('model', ()), ('model', ('f', 'f0')),
                                            ('es', ()))
    for method, unmeasured in cases:
        r = run_tuning(PlantParams(), ControllerParams(),
                       TunerParams(method=method, **rates, **extra), profile=profile,
                       t_end=900.0 if args.quick else profile.duration,
                       model=None if method == 'es' else model_for(args.chains),
                       chains=chains, unmeasured=unmeasured)
        events = [(w['t'], w['cost'], w['events']) for w in r['windows'] if w['events']]
        before = [w['cost'] for w in r['windows'] if w['t'] < 600.0][-1]
        after = [w['cost'] for w in r['windows'] if 600.0 < w['t'] < 1200.0]
        label = method + ('' if not unmeasured else ', load not measured')
        print(f'\nload step ({label}; f 0.2 -> 0.4, f0 0.215 -> 0.3 at t = 600, back at '
              f'1200): cost before {before:.4f}, first after {after[0]:.4f}, last before the '
              f'return {after[-1]:.4f}; events: ' + ('; '.join(
                  f't = {t:.0f} cost {c:.4f} {",".join(e)}' for t, c, e in events) or 'none'))
        unstable, worst = recheck(r['applied'], args.chains)
        print(f'rollbacks {r["rollbacks"]}, applied {len(r["applied"])}, unstable applied '
              f'{unstable} (max abscissa {worst:.4f}), final cost '
              f'{r["windows"][-1]["cost"]:.4f}')
        results[f'load_step_{label}'] = {'events': events, 'rollbacks': r['rollbacks'],
                                         'unstable': unstable}
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump(results, fh, default=float)


if __name__ == '__main__':
    main()
