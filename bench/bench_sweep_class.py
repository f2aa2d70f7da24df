"""
Benchmark what classifying and judging sweep points costs, side by side in one run.

For a few settings, one up sweep over sigma in -0.3..0.3 (41 points) four ways:
``classify=False`` (the settle test only, as before), classified without multipliers (what
``gear-ros claims`` runs), classified with the Floquet multipliers of every periodic point
(``frequency_sweep``'s default), and ``numeric_response`` (up and down sweeps plus the branch
continued through folds, multipliers per branch point). Each is timed best of ``--repeats``;
the load average is printed with the table. One BLAS thread (as the ``gear-ros`` command sets).
"""
import argparse
import os

for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_name, '1')

from gear_ros.core import frequency_sweep, load_scenario, numeric_response  # noqa: E402
from gear_ros.core import with_updates  # noqa: E402
import numpy as np  # noqa: E402
from tables import best_time, print_table  # noqa: E402

SIGMA = np.linspace(-0.3, 0.3, 41)
SETTINGS = {'max_periods': 200}          # as gear-ros claims and figures run them


def main():
    """Run the benchmark and print its table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--repeats', type=int, default=2)
    args = parser.parse_args()
    plant, ctrl = load_scenario('baseline')
    cases = [('baseline', ctrl), ('g2=-0.2, tau_v=T/2', with_updates(ctrl, g2=-0.2, tau_v_T=0.5)),
             ('g2=-0.3, tau_v=T/2', with_updates(ctrl, g2=-0.3, tau_v_T=0.5))]
    frequency_sweep(plant, ctrl, SIGMA[:2])                  # compile
    rows = []
    for label, c in cases:
        t_plain, _ = best_time(lambda: frequency_sweep(plant, c, SIGMA, classify=False,
                                                       **SETTINGS), args.repeats)
        t_class, _ = best_time(lambda: frequency_sweep(plant, c, SIGMA, stability=False,
                                                       **SETTINGS), args.repeats)
        t_full, sw = best_time(lambda: frequency_sweep(plant, c, SIGMA, **SETTINGS), args.repeats)
        t_resp, nr = best_time(lambda: numeric_response(plant, c, SIGMA, **SETTINGS), 1)
        kinds = ', '.join(f'{k} {int(np.sum(sw.response == k))}' for k in np.unique(sw.response))
        branch = len(nr.branch.sigma) if nr.branch is not None else 0
        rows.append([label, f'{t_plain:.2f}', f'{t_class:.2f}', f'{t_full:.2f}',
                     f'{t_full / t_plain:.1f}', f'{t_resp:.1f}', str(branch), kinds,
                     ', '.join(f"{b['kind']} {b['sigma']:.4f}" for b in nr.bifurcations())])
    print_table('one up sweep, 41 points (s); numeric_response = up + down + branch (s)',
                ['setting', 'settle only', 'classified', '+ multipliers', 'ratio',
                 'numeric_response', 'branch points', 'classes (up)', 'bifurcations'], rows)


if __name__ == '__main__':
    main()
