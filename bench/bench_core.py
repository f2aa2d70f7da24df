"""
Benchmark the numerics core against jitcdde on the same work; print ratio tables.

1. One 200-period trajectory (baseline controller, continuous mode, dt = 0.01): our time per
   step and total vs jitcdde's integration time (its compile and setup reported apart), both
   errors against a tight jitcdde reference (rtol = atol = 1e-11).
2. A 41-point detuning sweep (-0.3..0.3), up and down, each point to steady state: our
   ``frequency_sweep`` vs jitcdde doing the same continuation with the same stop criterion.
3. What the first call costs: cold (numba compiles) and warm (numba cache) in fresh processes.

Timings are best of ``--repeats`` with ``time.perf_counter``; the machine is shared, so the
load average is printed with every table. Targets: <= 0.2 us/step, >= 5x faster than jitcdde's
integration alone at equal accuracy, both sweep directions under 1 s.
"""
import argparse
import math
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

from gear_ros.core import frequency_sweep, load_scenario, solve, with_updates
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from reference import build_jitcdde, jitcdde_sweep, JitcddeReference  # noqa: E402
from tables import print_table as _table  # noqa: E402

PERIODS = 200
SIGMA = np.linspace(-0.3, 0.3, 41)


def _best(fn, repeats):
    """Best wall time of ``repeats`` calls, the CPU time of that call, and its result."""
    best, cpu, out = math.inf, math.inf, None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall = time.perf_counter() - t0
        if wall < best:
            best, cpu = wall, time.process_time() - c0
    return best, cpu, out


def _jit_run(module, plant, ctrl, times, rtol):
    t0 = time.perf_counter()
    ref = JitcddeReference(module, plant, ctrl, rtol=rtol, atol=rtol)
    t_setup = time.perf_counter() - t0       # module load, past, discontinuity stepping
    t0 = time.perf_counter()
    x, _ = ref.states(times)
    return t_setup, time.perf_counter() - t0, x


def trajectory(module, repeats):
    """
    Table (1); return (us/step at dt = 0.01, speed-ups at equal accuracy per jitcdde rtol).

    Equal accuracy: each jitcdde run is set against our fastest run whose error is no larger
    (dt = 0.01, the issue's step, and dt = 0.04, about jitcdde's error at rtol 1e-8).
    """
    plant, ctrl = load_scenario('baseline')
    solve(plant, ctrl, periods=1)                                    # warm the cache
    k = np.arange(2000, round(PERIODS * plant.forcing_period / plant.dt) + 1, 100)
    times = k * plant.dt                                             # every 1.0 from t = 20
    _, t_tight, x_tight = _jit_run(module, plant, ctrl, times, 1e-11)
    ours, rows = [], []
    for dt in (0.01, 0.04):
        coarse = with_updates(plant, dt=dt)
        t_run, cpu, r = _best(lambda: solve(coarse, ctrl, periods=PERIODS), repeats)
        steps = r.t.size - 1
        err = np.max(np.abs(r.x[np.round(times / dt).astype(int)] - x_tight))
        ours.append((t_run, err, steps))
        rows.append([f'ours RK4 dt={dt:g}', f'{steps}', f'{1e6 * t_run / steps:.3f}',
                     f'{t_run:.4f}', f'{cpu:.4f}', '-', f'{err:.1e}', '-'])
    speedups = {}
    for rtol in (1e-8, 1e-10):
        setups, runs = [], []
        for _ in range(repeats):
            t_setup, t_run, x = _jit_run(module, plant, ctrl, times, rtol)
            setups.append(t_setup)
            runs.append(t_run)
        err = np.max(np.abs(x - x_tight))
        t_ours = min(t for t, e, _ in ours if e <= err)
        speedups[rtol] = min(runs) / t_ours
        rows.append([f'jitcdde rtol={rtol:g}', '-', '-', f'{min(runs):.4f}', '-',
                     f'{min(setups):.3f}', f'{err:.1e}', f'{speedups[rtol]:.1f}'])
    _table(f'(1) {PERIODS}-period trajectory, baseline controller, continuous '
           f'(tight reference: jitcdde rtol=1e-11, {t_tight:.1f} s)',
           ['solver', 'steps', 'us/step', 'integrate [s]', 'cpu [s]', 'setup [s]',
            'max |x err|', 'jitcdde / ours at equal accuracy'], rows)
    print('setup = load the compiled module, constant past, step on the t = 0 discontinuity '
          'propagations; x compared every 1.0 time unit from t = 20; the last column sets '
          'jitcdde against our fastest run with an error no larger than its own')
    return 1e6 * ours[0][0] / ours[0][2], speedups


def sweep(module, repeats):
    plant, ctrl = load_scenario('baseline')
    frequency_sweep(plant, ctrl, SIGMA[:2])                          # warm the cache

    def both():
        return (frequency_sweep(plant, ctrl, SIGMA, 'up'),
                frequency_sweep(plant, ctrl, SIGMA, 'down'))

    t_ours, cpu_ours, (up, down) = _best(both, repeats)
    t0 = time.perf_counter()
    jit = {direction: jitcdde_sweep(module, plant, ctrl, SIGMA, direction, 1e-8,
                                    samples_per_period=100)[0]
           for direction in ('up', 'down')}
    t_jit = time.perf_counter() - t0
    diff = max(np.max(np.abs(up.amplitude / jit['up'] - 1)),
               np.max(np.abs(down.amplitude / jit['down'] - 1)))
    periods = int(up.periods.sum() + down.periods.sum())
    steps = sum(np.sum(res.periods * 2 * math.pi / (plant.omega0 + SIGMA)) / plant.dt
                for res in (up, down))
    rows = [['ours frequency_sweep', f'{t_ours:.3f}', f'{cpu_ours:.3f}', str(periods),
             f'{1e6 * t_ours / steps:.3f}', '1.0'],
            ['jitcdde rtol=1e-8 continuation', f'{t_jit:.2f}', '-', '-', '-',
             f'{t_jit / t_ours:.0f}']]
    _table(f'(2) {SIGMA.size}-point sigma sweep -0.3..0.3, up + down to steady state '
           f'(baseline); max relative amplitude difference ours vs jitcdde: {diff:.1e}',
           ['solver', 'both directions [s]', 'cpu [s]', 'periods', 'us/step', 'time / ours'],
           rows)
    return t_ours


FIRST_CALL = """
import time
t0 = time.perf_counter()
from gear_ros.core import frequency_sweep, load_scenario, solve
t1 = time.perf_counter()
plant, ctrl = load_scenario('baseline')
solve(plant, ctrl, periods=1)
t2 = time.perf_counter()
frequency_sweep(plant, ctrl, [0.0])
t3 = time.perf_counter()
print(f'{t1 - t0:.2f} {t2 - t1:.2f} {t3 - t2:.2f}')
"""


def first_calls():
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        for label, env in (('cold (empty numba cache)', {'NUMBA_CACHE_DIR': cache}),
                           ('warm (numba cache)', {})):
            res = subprocess.run([sys.executable, '-c', FIRST_CALL], capture_output=True,
                                 text=True, env={**os.environ, **env}, timeout=900)
            if res.returncode:
                raise RuntimeError(res.stderr.strip().splitlines()[-1])
            rows.append([label] + res.stdout.split())
    _table('(3) first call in a fresh process', ['cache', 'import [s]', 'first solve [s]',
                                                 'first sweep [s]'], rows)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        module = build_jitcdde(tmp)
        t_compile = time.perf_counter() - t0
        print(f'jitcdde C module compiled in {t_compile:.2f} s (symengine + gcc, one module '
              'for all parameter sets)')
        us_step, speedups = trajectory(module, args.repeats)
        t_sweep = sweep(module, args.repeats)
    first_calls()
    worst = min(speedups.values())
    print(f'\ntargets: us/step {us_step:.3f} (<= 0.2: {"met" if us_step <= 0.2 else "MISSED"}); '
          'jitcdde integration / ours at equal accuracy '
          + ', '.join(f'{r:.1f}x (rtol {rtol:g})' for rtol, r in speedups.items())
          + f' (>= 5: {"met" if worst >= 5 else "MISSED"}); '
          f'sweep {t_sweep:.3f} s (< 1: {"met" if t_sweep < 1 else "MISSED"})')


if __name__ == '__main__':
    main()
