"""
Benchmark table of the tuner methods (es, model, bo) on the ideal and the lab chains.

At the resonance (sigma = 0, baseline scenario) from the baseline gains, over the offline loop
in lockstep (deterministic): per method and chain, the convergence time (forcing periods until
every later window stays within 10 % of the offline optimum), the final cost against the
offline optimum (median of the last 5 windows), settings applied, and every applied setting
re-checked with a fresh exact stability computation (unstable ones, worst abscissa; on the
lab chains the chain-aware one, ``loop.chain_stability``, which the tuner's safety test also
uses with the chain model).

The offline optimum over the tuner's box: a 3^4 grid of the chain's offline model (ideal:
``core.sweep.steady_batch``; lab: ``loop.offline.solve_loop`` with the lab rig's chains,
measured ``x``), safe settings only, then bounded Nelder-Mead from each of the best 3 distinct
grid points (written here, not the tuner's search path: no warm start, no memory, no bo).
The model and bo methods on the lab chains use the chain model (:class:`ChainModel`); es
uses no model.

Run: ``.venv/bin/python bench/bench_tuner_table.py [--chains ideal,lab] [--methods es,model,bo]
[--json out.json]``.
"""
import argparse
import json
import math
import os
import time

from gear_ros.core.params import ControllerParams, PlantParams
from gear_ros.core.stability import equilibrium_stability
from gear_ros.loop.presets import preset
from gear_ros.loop.tune_offline import run_tuning
from gear_ros.loop.tuner import ChainModel, Model, Safety, TunerParams, with_setting
import numpy as np
from scipy.optimize import minimize

WITHIN = 1.10
PERIODS = {'es': 400, 'model': 60, 'bo': 60}
LAB_PERIODS = {'es': 400, 'model': 40, 'bo': 40}


def offline_optimum(plant, params, model, evals=120, starts=3):
    """3^4 grid + bounded Nelder-Mead from the best ``starts`` distinct grid points."""
    lo, hi = params.box()
    span = hi - lo
    safety = Safety(params.min_margin, getattr(model, 'chains', None))
    base = ControllerParams()

    def costs(thetas):
        out = np.full(len(thetas), np.inf)
        ok = [i for i, th in enumerate(thetas) if safety.safe(plant, with_setting(base, th))]
        if ok:
            amp = model.costs(plant, [with_setting(base, thetas[i]) for i in ok])
            out[ok] = np.where(np.isfinite(amp), amp, np.inf)
        return out

    axes = [np.linspace(0.0, 1.0, 3)] * 4
    grid = np.array(np.meshgrid(*axes, indexing='ij')).reshape(4, -1).T
    c = costs(lo + grid * span)
    order = np.argsort(c)
    chosen = []
    for i in order:
        if np.isfinite(c[i]) and all(np.max(np.abs(grid[i] - grid[j])) > 0.1 for j in chosen):
            chosen.append(i)
        if len(chosen) == starts:
            break
    best, best_z = float(c.min()), grid[int(order[0])]
    for i in chosen:
        res = minimize(lambda z: float(costs([lo + np.clip(z, 0, 1) * span])[0]), grid[i],
                       method='Nelder-Mead', bounds=[(0, 1)] * 4,
                       options={'maxfev': evals, 'xatol': 1e-4, 'fatol': 1e-5})
        if res.fun < best:
            best, best_z = float(res.fun), np.clip(res.x, 0, 1)
    return best, lo + best_z * span


def recheck(applied, chains='ideal'):
    """Fresh exact stability of every applied setting (from the run record): plain, or chains."""
    from gear_ros.loop.chain_stability import abscissa
    worst, unstable = -math.inf, 0
    sensor, actuator, _ = preset(chains)
    for a in applied:
        plant = PlantParams(f0=a['f0'])
        ctrl = with_setting(ControllerParams(), list(a['setting'].values()))
        if chains == 'ideal':
            res = equilibrium_stability(plant, ctrl)
            unstable += not res.stable
            worst = max(worst, res.spectrum.abscissa)
        else:
            x = abscissa(plant, ctrl, sensor, actuator)
            unstable += not x < 0.0
            worst = max(worst, x)
    return unstable, worst


def converged(windows, optimum):
    """Return (period of the first window after which all stay within WITHIN, ratios)."""
    ratios = [w['cost'] / optimum for w in windows]
    last_bad = max((i for i, r in enumerate(ratios) if r > WITHIN), default=-1)
    if last_bad + 1 >= len(windows):
        return None, ratios
    return windows[last_bad + 1]['t'] / PlantParams().forcing_period, ratios


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--chains', default='ideal,lab')
    ap.add_argument('--methods', default='es,model,bo')
    ap.add_argument('--json', help='write the results to this file')
    ap.add_argument('--lab-periods', type=int, help='periods of the model and bo runs on the '
                    'lab chains (default 40)')
    args = ap.parse_args()
    plant = PlantParams()
    print(f'# bench_tuner_table (load {"/".join(f"{v:.2f}" for v in os.getloadavg())})')
    rows = []
    for chain in args.chains.split(','):
        lab = preset('lab') if chain == 'lab' else None
        ref_model = ChainModel(*lab) if lab else Model()
        t0 = time.perf_counter()
        opt, theta = offline_optimum(plant, TunerParams(), ref_model)
        base = ref_model.costs(plant, [ControllerParams()])[0]
        print(f'{chain}: offline optimum {opt:.4f} at {np.round(theta, 4).tolist()} '
              f'(baseline gains {base:.4f}; {ref_model.evaluations} evaluations, '
              f'{time.perf_counter() - t0:.0f} s)', flush=True)
        for method in args.methods.split(','):
            periods = (LAB_PERIODS if lab else PERIODS)[method]
            if lab and method != 'es' and args.lab_periods:
                periods = args.lab_periods
            params = TunerParams(method=method, model_evals=40 if lab else 60)
            model = ChainModel(*lab) if lab and method != 'es' else None
            chains = (*lab, 0) if lab else None
            t0 = time.perf_counter()
            r = run_tuning(plant, ControllerParams(), params, periods=periods, model=model,
                           chains=chains)
            wall = time.perf_counter() - t0
            conv, ratios = converged(r['windows'], opt)
            unstable, worst = recheck(r['applied'], chain)
            final = float(np.median(ratios[-5:]))
            row = {'chain': chain, 'method': method, 'periods': periods, 'optimum': opt,
                   'converged_periods': conv, 'final_ratio': final,
                   'first_cost': r['windows'][0]['cost'], 'applied': len(r['applied']),
                   'unstable_applied': unstable, 'max_abscissa': worst, 'wall_s': wall,
                   'rollbacks': r['rollbacks'], 'final': r['final']}
            rows.append(row)
            print(f'  {method}: {row}', flush=True)
    print('\n| chains | method | periods run | converged (periods, every later window within '
          '10 %) | final cost / offline optimum | applied | unstable applied | max abscissa '
          '| wall s |')
    print('|---|---|---|---|---|---|---|---|---|')
    for r in rows:
        conv = 'not within 10 %' if r['converged_periods'] is None else \
            f'{r["converged_periods"]:.0f}'
        print(f'| {r["chain"]} | {r["method"]} | {r["periods"]} | {conv} | '
              f'{r["final_ratio"]:.3f} | {r["applied"]} | {r["unstable_applied"]} | '
              f'{r["max_abscissa"]:.4f} | {r["wall_s"]:.0f} |')
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump(rows, fh, default=float)


if __name__ == '__main__':
    main()
