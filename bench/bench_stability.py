"""
Benchmark exact stability: rightmost roots of one setting, 101 x 101 charts, margins.

1. Rightmost characteristic roots of each scenario preset (collocation + Newton polish +
   convergence check at two resolutions): time per setting and the agreement reached.
2. A 101 x 101 stability chart in three planes (counts from the argument principle on the
   imaginary axis, boundary refined by Newton on the grid edges).
3. Margins of the baseline setting along g1, g2, tau_d_T, tau_v_T.
4. Floquet multipliers of the forced periodic orbit of several presets (orbit by Newton on its
   Fourier collocation, timed apart; multipliers by collocation of the monodromy operator with
   the convergence check), and the largest change between the last two resolutions.

Timings are best of ``--repeats`` with ``time.perf_counter``; the machine is shared, so the
load average is printed with every table. Targets: <= 5 ms per setting converged to 1e-10,
<= 10 s per 101 x 101 chart on 2 cores, <= 0.5 s per orbit's multipliers converged to 1e-6.
"""
import argparse
import sys

from gear_ros.core import floquet as fl
from gear_ros.core import load_scenario, SCENARIOS
from gear_ros.core import stability as st
import numpy as np
from tables import best_time, print_table as _table

PLANES = [('g1', (-1.0, 1.0), 'tau_d_T', (0.0, 1.0)),
          ('g2', (-1.0, 1.0), 'tau_v_T', (0.0, 1.0)),
          ('g1', (-1.0, 1.0), 'g2', (-1.0, 1.0))]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--grid', type=int, default=101)
    args = parser.parse_args()
    rows = []
    for name in SCENARIOS:
        plant, ctrl = load_scenario(name)
        st.equilibrium_stability(plant, ctrl)               # warm caches
        sec, res = best_time(lambda: st.equilibrium_stability(plant, ctrl), 10 * args.repeats)
        sp = res.spectrum
        rows.append([name, f'{1e3 * sec:.2f}', sp.N, f'{sp.discrepancy:.1e}', sp.converged,
                     f'{sp.abscissa:+.6f}', sp.n_unstable])
    _table('Rightmost roots of one setting (target <= 5 ms, converged to 1e-10)',
           ['scenario', 'ms', 'N', 'agreement', 'converged', 'abscissa', 'unstable'], rows)
    rows = []
    plant, ctrl = load_scenario('baseline')
    for xn, xr, yn, yr in PLANES:
        xs, ys = np.linspace(*xr, args.grid), np.linspace(*yr, args.grid)
        sec, ch = best_time(lambda: st.chart(plant, ctrl, xn, xs, yn, ys),
                            max(1, args.repeats // 2))
        rows.append([f'{xn}, {yn}', f'{sec:.2f}', ch.boundary.shape[0],
                     f'{100 * np.mean(ch.n_unstable == 0):.1f}'])
    _table(f'{args.grid} x {args.grid} chart, baseline (target <= 10 s)',
           ['plane', 's', 'boundary points', '% stable'], rows)
    sec, m = best_time(lambda: st.margins(plant, ctrl), max(1, args.repeats // 2))
    _table('Margins of the baseline setting (801 samples per parameter)',
           ['parameter', 'below', 'above', 'distance', 's (all four)'],
           [[k, f'{v.below:.6g}', f'{v.above:.6g}', f'{v.distance:.6g}', f'{sec:.2f}']
            for k, v in m.items()])
    rows = []
    for name in ('baseline', 'optimal', 'none', 'industrial', 'aerospace'):
        plant, ctrl = load_scenario(name)
        t_orbit, orbit = best_time(lambda: fl.periodic_orbit(plant, ctrl), 1)
        sec, mu = best_time(lambda: fl.multipliers(plant, ctrl, orbit=orbit), args.repeats)
        rows.append([name, f'{t_orbit:.2f}', f'{sec:.3f}', f'{mu.N}/{mu.M}',
                     f'{mu.discrepancy:.1e}', f'{mu.radius:.6f}', mu.stable])
    _table('Floquet multipliers of the forced orbit (target <= 0.5 s, converged to 1e-6)',
           ['scenario', 'orbit s', 'multipliers s', 'N/M', 'agreement', '|mu| max', 'stable'],
           rows)
    return 0


if __name__ == '__main__':
    sys.exit(main())
