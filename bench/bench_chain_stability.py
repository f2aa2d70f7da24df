"""
Stability with the chains' linear parts against the emulated loop, and what it costs.

For each chain element (and the lab and degraded presets without their nonlinear and random
parts) on the optimal setting: the rightmost root of ``loop.chain_stability`` next to the
growth rate of ``|x - xe|`` in ``loop.offline.solve_loop`` (unforced, kicked off the
equilibrium, peaks fitted after the faster modes died out), and the time of one root
computation. ``python bench/bench_chain_stability.py``
"""
import sys
import time

from gear_ros.core import load_scenario
from gear_ros.core import stability as st
from gear_ros.loop import presets
from gear_ros.loop.actuator import ActuatorParams as A
from gear_ros.loop.chain_stability import chain_stability, linear_parts as only_linear
from gear_ros.loop.offline import simulated_rate
from gear_ros.loop.sensor import SensorParams as S
from tables import print_table


def linear_parts(name):
    """Return the chain preset ``name`` with only its linear parts (the analysis's)."""
    return only_linear(*presets.preset(name)[:2])


CASES = [
    ('none (ideal chains)', S(), A()),
    ('transport delay 2.26', S(delay=2.26), A()),
    ('sample-and-hold Ts = 1.13 (half a sample)', S(rate=0.885), A()),
    ('derived velocity, Ts = 1.13', S(rate=0.885, derive_velocity=True), A()),
    ('derived velocity + low-pass 0.556', S(rate=0.885, derive_velocity=True,
                                            derive_cutoff=0.556), A()),
    ('anti-alias order 1, 0.3', S(filter_order=1, cutoff=0.3), A()),
    ('anti-alias order 2, 1.0', S(filter_order=2, cutoff=1.0), A()),
    ('dead time 1.13', S(), A(dead_time=1.13)),
    ('actuator order 2, 0.8', S(), A(order=2, bandwidth=0.8)),
    ('lab (linear parts)', *linear_parts('lab')),
    ('degraded (linear parts)', *linear_parts('degraded')),
]


def main():
    plant, ctrl = load_scenario('optimal')
    plain = st.equilibrium_stability(plant, ctrl).spectrum.abscissa
    rows = []
    for name, sensor, actuator in CASES:
        t0 = time.perf_counter()
        lin, sp = chain_stability(plant, ctrl, sensor, actuator)
        ms = 1e3 * (time.perf_counter() - t0)
        z = next(r for r in sp.roots if r.imag > 0.1)
        rate = simulated_rate(plant, ctrl, sensor, actuator, lin.xe, z.imag, sp.abscissa)
        rows.append([name, len(lin.states), f'{sp.abscissa:.5f}', f'{rate:.5f}',
                     f'{100 * (rate - sp.abscissa) / abs(sp.abscissa):+.1f}',
                     f'{sp.abscissa - plain:+.4f}', f'{ms:.0f}'])
    print_table('optimal: spectral abscissa with the chains vs the emulated loop',
                ['chain', 'states', 'abscissa', 'loop growth', 'diff %', 'shift vs plain',
                 'ms'], rows)
    return 0


if __name__ == '__main__':
    sys.exit(main())
