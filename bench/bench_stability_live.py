"""
Live stability in the controller: what the parameter callback and the control path pay.

1. ``StabilityMonitor.roots`` of a new setting (the parameter callback's cost: warn/refuse),
   median and max over settings never seen before, and a cached look-up;
2. the margins (the worker's task), per setting;
3. ``ControllerLoop.on_state`` per control step: without a monitor, with a monitor whose
   worker process is busy computing margins for a new setting each 50 steps (the request is
   made from the control path, as when the plant's ``d1`` is followed), side by side.

``python bench/bench_stability_live.py [--settings 20] [--steps 4000]``
"""
import argparse
import statistics
import sys
import time

from gear_ros.core import load_scenario, with_updates
from gear_ros.core.params import ControllerTiming
from gear_ros.loop import FakeClock
from gear_ros.loop.controller_loop import ControllerLoop
from gear_ros.loop.stability_monitor import compute_margins, StabilityMonitor
import numpy as np
from tables import print_table


def settings(ctrl, n):
    rng = np.random.default_rng(1)
    return [with_updates(ctrl, g1=float(rng.uniform(-0.5, 0.5)),
                         g2=float(rng.uniform(-0.5, 0.5)),
                         tau_d_T=float(rng.uniform(0.02, 0.9)),
                         tau_v_T=float(rng.uniform(0.02, 0.9))) for _ in range(n)]


def step_times(plant, ctrl, steps, monitor, others):
    loop = ControllerLoop(plant, ctrl, ControllerTiming(), lambda *a: None, FakeClock(),
                          stability=monitor)
    times = []
    for k in range(steps):
        if monitor is not None and k % 50 == 25:
            loop.set_params(ctrl=others[(k // 50) % len(others)])
        t0 = time.perf_counter()
        loop.on_state(k, 0.3 + 0.01 * np.sin(0.1 * k), 0.0)
        times.append(time.perf_counter() - t0)
    return np.array(times) * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--settings', type=int, default=20)
    ap.add_argument('--steps', type=int, default=4000)
    ap.add_argument('--repeats', type=int, default=1, help='(ignored; for run_all)')
    args = ap.parse_args(argv)
    plant, ctrl = load_scenario('optimal')
    cases = settings(ctrl, args.settings)
    monitor = StabilityMonitor()
    monitor.roots(plant, ctrl)                               # warm-up (imports)
    cold = []
    for c in cases:
        t0 = time.perf_counter()
        monitor.roots(plant, c)
        cold.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    for c in cases:
        monitor.roots(plant, c)
    hit = (time.perf_counter() - t0) / len(cases)
    margins = [compute_margins(plant, c).seconds for c in cases[:5]]
    rows = [['roots of a new setting (parameter callback)', f'{1e3 * statistics.median(cold):.2f}',
             f'{1e3 * max(cold):.2f}', 'ms'],
            ['roots of a cached setting', f'{1e6 * hit:.1f}', '', 'us'],
            ['margins (worker task, 4 parameters x 401 samples)',
             f'{statistics.median(margins):.2f}', f'{max(margins):.2f}', 's']]
    print_table('StabilityMonitor', ['what', 'median', 'max', 'unit'], rows)
    plain = step_times(plant, ctrl, args.steps, None, cases)
    busy = step_times(plant, ctrl, args.steps, monitor, cases)
    monitor.close()
    rows = [[name, f'{np.median(t):.1f}', f'{np.percentile(t, 99):.1f}', f'{t.max():.0f}']
            for name, t in (('no monitor', plain), ('monitor, worker busy', busy))]
    rows.append(['ratio (busy / none)', f'{np.median(busy) / np.median(plain):.2f}',
                 f'{np.percentile(busy, 99) / np.percentile(plain, 99):.2f}', ''])
    print_table(f'ControllerLoop.on_state, {args.steps} steps (us)',
                ['control path', 'median', 'p99', 'max'], rows)
    return 0


if __name__ == '__main__':
    sys.exit(main())
