"""
Benchmark the sensor/actuator/load chains: cost per step and the Monte Carlo.

1. One 200-period run (baseline controller, dt = 0.01), side by side in one process:
   ``core.dde.solve(control='sampled')`` (today's ideal loop), ``loop.solve_loop`` with ideal
   chains (bit-for-bit equal), with each chain of the lab preset alone, with the lab and the
   degraded presets. Target: all chains on <= 0.3 us per step where the ideal costs ~0.15,
   i.e. a ratio <= 2 to ``solve(control='sampled')``.
2. The per-step objects the plant node calls (``PlantChains.measure`` + ``force``): us/call.
3. A 100-seed Monte Carlo of 200 forcing periods with the lab preset (numba ``prange`` over
   seeds, all cores). Target: <= 5 s.

Timings are the best of ``--repeats`` over two interleaved rounds, wall and CPU taken
separately (the CPU time of this process is the core cost; on the shared 2-core machine the
wall time also holds the waits for a core). The load average is printed with each table and the
ratios are the figures to trust.
"""
import argparse
import math
import os
import sys
import time

from gear_ros.core import load_scenario, solve
from gear_ros.loop.actuator import ActuatorParams
from gear_ros.loop.load import LoadParams
from gear_ros.loop.offline import monte_carlo, PlantChains, solve_loop
from gear_ros.loop.presets import preset
from gear_ros.loop.sensor import SensorParams

PERIODS = 200


def _best(fn, repeats):
    best, cpu = math.inf, math.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return best, cpu


def _load():
    return '/'.join(f'{v:.2f}' for v in os.getloadavg())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--seeds', type=int, default=100)
    args = parser.parse_args(argv)
    plant, ctrl = load_scenario('baseline')
    lab = preset('lab')
    ideal = (SensorParams(), ActuatorParams(), LoadParams())
    cases = [('solve(control=sampled)', None), ('solve_loop ideal', ideal),
             ('solve_loop lab sensor only', (lab[0], ideal[1], ideal[2])),
             ('solve_loop lab actuator only', (ideal[0], lab[1], ideal[2])),
             ('solve_loop lab load only', (ideal[0], ideal[1], lab[2])),
             ('solve_loop lab (all chains)', lab), ('solve_loop degraded (all chains)',
                                                    preset('degraded'))]

    def runner(chains):
        if chains is None:
            return lambda: solve(plant, ctrl, periods=PERIODS, control='sampled')
        return lambda: solve_loop(plant, ctrl, *chains, periods=PERIODS, seed=1)
    n = solve(plant, ctrl, periods=PERIODS, control='sampled').t.size - 1
    for _, chains in cases:                 # compile / load the numba cache first
        runner(chains)()
    print(f'\n1. {PERIODS} forcing periods, {n} steps, best of {args.repeats} '
          f'(load average {_load()}, {os.cpu_count()} cores)')
    rows = []
    for _ in range(2):                      # two interleaved rounds: the best of both counts
        for name, chains in cases:
            wall, cpu = _best(runner(chains), args.repeats)
            rows.append((name, wall, cpu))
    best = {}
    for name, wall, cpu in rows:
        old = best.get(name, (math.inf, math.inf))
        best[name] = (min(old[0], wall), min(old[1], cpu))
    ref_wall, ref_cpu = best[cases[0][0]]
    print(f'{"case":36s} {"wall us":>8s} {"cpu us":>8s} {"ratio":>6s} {"cpu ratio":>9s}')
    for name, _ in cases:
        wall, cpu = best[name]
        print(f'{name:36s} {wall / n * 1e6:8.3f} {cpu / n * 1e6:8.3f} {wall / ref_wall:6.2f} '
              f'{cpu / ref_cpu:9.2f}')
    worst = max(best[name][1] for name, chains in cases if chains is not None) / n * 1e6
    print(f'target: all chains on <= 0.3 us per step (CPU): '
          f'{"met" if worst <= 0.3 else "NOT met"} (worst {worst:.3f}; load average {_load()})')

    chains = PlantChains(plant, *lab, seed=1)
    chains.measure(0, 0.1, 0.0)               # compile (or load the cache) before timing
    chains.force(0, 0.01)
    chains = PlantChains(plant, *lab, seed=1)
    m = 20000

    def per_step():
        for k in range(m):
            chains.measure(k, 0.1, 0.0)
            chains.force(k, 0.01)
    t0 = time.perf_counter()
    per_step()
    wall = time.perf_counter() - t0
    print(f'\n2. PlantChains.measure + force from Python: {wall / m * 1e6:.2f} us per step '
          f'(load average {_load()})')

    monte_carlo(plant, ctrl, *lab, seeds=2, periods=2)
    t0, c0 = time.perf_counter(), time.process_time()
    amps = monte_carlo(plant, ctrl, *lab, seeds=args.seeds, periods=PERIODS)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f'\n3. Monte Carlo, lab preset, {args.seeds} seeds x {PERIODS} periods: {wall:.2f} s '
          f'wall, {cpu:.2f} s CPU ({cpu / wall:.2f} cores busy; target <= 5 s), '
          f'{wall / (args.seeds * n) * 1e6:.3f} us per step-seed; mean amplitude '
          f'{amps.mean():.4f} (load average {_load()})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
