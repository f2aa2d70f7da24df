"""The claims compare the formulas' first harmonic with the simulated first harmonic, by name."""
import json
import math
from pathlib import Path

from gear_ros.core import multiple_scales as ms
from gear_ros.core import study_check as sc
from gear_ros.core.dde import solve
from gear_ros.core.params import with_updates
from gear_ros.core.scenarios import load_scenario
import numpy as np
import pytest

STORED = json.loads((Path(__file__).resolve().parents[1] / 'docs' / 'claims.json').read_text())
PERIODS = 300           # the uncontrolled response settles to ~1e-8 well before this
FIT = 40                # whole forcing periods fitted at the end of the run


def direct(plant, ctrl, sigma):
    """
    Return ``(|X_1|, |X_2|, half p2p)`` of a direct run from rest, by least squares.

    Independent of the sweep (no continuation, no steady-state test, no resampling): the raw
    samples of the last FIT whole periods fitted to a mean and harmonics 1..8 of the forcing.
    """
    p = with_updates(plant, sigma=float(sigma))
    r = solve(p, ctrl, periods=PERIODS)
    assert r.status == 'finished'
    keep = r.t >= r.t[-1] - FIT * p.forcing_period - 1e-9
    t, x = r.t[keep], r.x[keep]
    cols = [np.ones_like(t)]
    for k in range(1, 9):
        cols += [np.cos(k * p.omega * t), np.sin(k * p.omega * t)]
    c = np.linalg.lstsq(np.column_stack(cols), x, rcond=None)[0]
    return math.hypot(c[1], c[2]), math.hypot(c[3], c[4]), 0.5 * (x.max() - x.min())


def nearest_root_distance(plant, ctrl, sigma, a):
    roots = ms.response(plant, ctrl, np.array([sigma]), 'study').amplitude[0]
    return float(np.nanmin(np.abs(roots - a)))


@pytest.fixture(scope='module')
def low_sigma_case():
    """Evaluate the uncontrolled baseline on a short grid at sigma = -0.3 (|X_2| is big)."""
    plant, ctrl = load_scenario('none')
    grid = np.array([-0.3, -0.29, -0.28])
    old = sc.SIGMA
    sc.SIGMA = grid
    try:
        case = sc.evaluate('low sigma', plant, ctrl)
    finally:
        sc.SIGMA = old
    return plant, ctrl, grid, case


def test_formula_error_is_against_an_independently_measured_first_harmonic(low_sigma_case):
    plant, ctrl, grid, case = low_sigma_case
    measured = [direct(plant, ctrl, s) for s in grid]
    want = max(nearest_root_distance(plant, ctrl, s, m[0]) for s, m in zip(grid, measured))
    want_p2p = max(nearest_root_distance(plant, ctrl, s, m[2]) for s, m in zip(grid, measured))
    e = case.error['study']
    assert e['max_abs'] == pytest.approx(want, abs=2e-5)
    assert e['max_abs_half_p2p'] == pytest.approx(want_p2p, abs=2e-5)
    # Here the second harmonic is large, and the two errors are not the same number.
    h1, h2, _ = measured[0]
    assert h2 > 0.2 * h1
    assert abs(e['max_abs'] - e['max_abs_half_p2p']) > 1000 * 2e-5
    # The first-harmonic peak of this grid is its largest |X_1| (an edge: no bracket inside).
    best = int(np.argmax([m[0] for m in measured]))
    assert case.peak['first_harmonic'][1] == pytest.approx(measured[best][0], abs=2e-5)
    assert case.peak['numeric'][1] == pytest.approx(max(m[2] for m in measured), abs=2e-5)


def test_stored_uncontrolled_peak_error_is_against_the_first_harmonic():
    case = next(c for c in STORED['cases'] if c['label'] == 'scenario none')
    plant, ctrl = load_scenario('none')
    sigma, a1 = case['peak']['first_harmonic']
    h1, _, half = direct(plant, ctrl, sigma)
    assert a1 == pytest.approx(h1, abs=2e-5)
    formula = ms.peak(plant, ctrl, 'study')[1]
    assert case['error']['study']['peak_rel'] == pytest.approx((formula - h1) / h1, abs=2e-5)
    a_half = case['peak']['numeric'][1]
    assert case['error']['study']['peak_rel_half_p2p'] == pytest.approx(
        (formula - a_half) / a_half, abs=1e-12)
    # At the peak the half peak-to-peak is the larger of the two: they are different amplitudes.
    assert a_half > a1 + 1e-3 and half == pytest.approx(a_half, abs=2e-3)
