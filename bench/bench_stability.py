"""
Benchmark exact stability: rightmost roots of one setting, 101 x 101 charts, margins.

1. Rightmost characteristic roots of each scenario preset (collocation + Newton polish +
   convergence check at two resolutions): time per setting and the agreement reached.
2. A 101 x 101 stability chart in three planes (counts from the argument principle on the
   imaginary axis, boundary refined by Newton on the grid edges).
3. Margins of the baseline setting along g1, g2, tau_d_T, tau_v_T.

Timings are best of ``--repeats`` with ``time.perf_counter``; the machine is shared, so the
load average is printed with every table. Targets: <= 5 ms per setting converged to 1e-10,
<= 10 s per 101 x 101 chart on 2 cores.
"""
import argparse
import math
import os
import sys
import time

from gear_ros.core import load_scenario, SCENARIOS
from gear_ros.core import stability as st
import numpy as np

PLANES = [('g1', (-1.0, 1.0), 'tau_d_T', (0.0, 1.0)),
          ('g2', (-1.0, 1.0), 'tau_v_T', (0.0, 1.0)),
          ('g1', (-1.0, 1.0), 'g2', (-1.0, 1.0))]


def _best(fn, repeats):
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _load():
    return '/'.join(f'{v:.2f}' for v in os.getloadavg())


def _table(title, header, rows):
    print(f'\n{title}   (load average 1/5/15 min: {_load()}, {os.cpu_count()} cores)')
    cols = [header] + rows
    widths = [max(len(str(r[i])) for r in cols) for i in range(len(header))]
    for k, r in enumerate(cols):
        print('  '.join(str(c).rjust(w) if i else str(c).ljust(w)
                        for i, (c, w) in enumerate(zip(r, widths))))
        if k == 0:
            print('  '.join('-' * w for w in widths))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--grid', type=int, default=101)
    args = parser.parse_args()
    rows = []
    for name in SCENARIOS:
        plant, ctrl = load_scenario(name)
        st.equilibrium_stability(plant, ctrl)               # warm caches
        sec, res = _best(lambda: st.equilibrium_stability(plant, ctrl), 10 * args.repeats)
        sp = res.spectrum
        rows.append([name, f'{1e3 * sec:.2f}', sp.N, f'{sp.discrepancy:.1e}', sp.converged,
                     f'{sp.abscissa:+.6f}', sp.n_unstable])
    _table('Rightmost roots of one setting (target <= 5 ms, converged to 1e-10)',
           ['scenario', 'ms', 'N', 'agreement', 'converged', 'abscissa', 'unstable'], rows)
    rows = []
    plant, ctrl = load_scenario('baseline')
    for xn, xr, yn, yr in PLANES:
        xs, ys = np.linspace(*xr, args.grid), np.linspace(*yr, args.grid)
        sec, ch = _best(lambda: st.chart(plant, ctrl, xn, xs, yn, ys), max(1, args.repeats // 2))
        rows.append([f'{xn}, {yn}', f'{sec:.2f}', ch.boundary.shape[0],
                     f'{100 * np.mean(ch.n_unstable == 0):.1f}'])
    _table(f'{args.grid} x {args.grid} chart, baseline (target <= 10 s)',
           ['plane', 's', 'boundary points', '% stable'], rows)
    sec, m = _best(lambda: st.margins(plant, ctrl), max(1, args.repeats // 2))
    _table('Margins of the baseline setting (801 samples per parameter)',
           ['parameter', 'below', 'above', 'distance', 's (all four)'],
           [[k, f'{v.below:.6g}', f'{v.above:.6g}', f'{v.distance:.6g}', f'{sec:.2f}']
            for k, v in m.items()])
    return 0


if __name__ == '__main__':
    sys.exit(main())
