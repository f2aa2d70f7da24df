"""The batch kernel against the single-run kernel: bit for bit, member by member."""
import math
import subprocess
import sys

from gear_ros.core import (frequency_sweep, load_scenario, PlantParams, solve, steady_batch,
                           with_updates)
from gear_ros.core.batch import batch_steady, batch_sweep
import numpy as np
import pytest

SHORT = {'min_periods': 20, 'max_periods': 40}


def _cases():
    plant, ctrl = load_scenario('baseline')
    cases = [(plant, with_updates(ctrl, g1=g, tau_d_T=td))
             for g in (-0.3, 0.0, 0.25) for td in (0.0, 0.25, 0.8)]
    cases += [
        (plant, with_updates(ctrl, tau_v_T=0.0)),                 # zero velocity delay
        (plant, with_updates(ctrl, tau_d_T=0.0011, tau_v_T=0.0012)),   # delays ~ dt
        (plant, with_updates(ctrl, u_max=0.05)),                  # saturated feedback
        (plant, with_updates(ctrl, enabled=False)),               # open loop
        (with_updates(plant, sigma=0.1), ctrl),                   # another forcing frequency
        (with_updates(plant, f=0.4, kf=0.3), ctrl),
        (with_updates(plant, x_limit=2.0), with_updates(ctrl, g1=-0.3)),   # diverges
        load_scenario('optimal'),
    ]
    return cases


def _same(a, b):
    return np.array_equal(a, b, equal_nan=True)


def test_batch_steady_equals_steady_batch_bit_for_bit():
    cases = _cases()
    ref = steady_batch(cases, **SHORT)
    got = batch_steady(cases, batch_size=7, **SHORT)        # several batches, two omegas
    assert ref['diverged'].any() and (~ref['converged'] & ~ref['diverged']).any()
    for key in ('amplitude', 'mean', 'periods', 'converged', 'diverged'):
        assert _same(got[key], ref[key]), key
    assert np.all(np.isfinite(got['first_harmonic']) == ~got['diverged'])


def test_batch_result_does_not_depend_on_the_batch_it_runs_in():
    cases = _cases()
    alone = [batch_steady([c], **SHORT) for c in cases[:4]]
    together = batch_steady(cases[:4][::-1], **SHORT)
    for i, one in enumerate(alone):
        assert one['amplitude'][0] == together['amplitude'][3 - i]
        assert one['first_harmonic'][0] == together['first_harmonic'][3 - i]


@pytest.mark.parametrize('direction', ['up', 'down'])
def test_batch_sweep_equals_frequency_sweep_bit_for_bit(direction):
    plant, ctrl = load_scenario('baseline')
    cases = [(plant, ctrl), (plant, with_updates(ctrl, g1=0.3, tau_d_T=0.0)),
             (with_updates(plant, x_limit=2.0), with_updates(ctrl, g1=-0.3)),
             (with_updates(plant, f=0.35), with_updates(ctrl, g2=-0.2))]
    sigma = np.array([-0.2, -0.05, 0.0, 0.1])
    got = batch_sweep(cases, sigma, direction, **SHORT)
    assert got['amplitude'].shape == (4, 4)
    for i, (p, c) in enumerate(cases):
        # The batch kernels measure the settle window; the sweep's classes are not theirs.
        ref = frequency_sweep(p, c, sigma, direction, classify=False, **SHORT)
        assert _same(got['amplitude'][i], ref.window_half_p2p), i
        assert _same(got['mean'][i], ref.mean), i
        assert np.array_equal(got['converged'][i], ref.converged), i
        assert np.array_equal(got['periods'][i][np.isfinite(ref.periods)],
                              ref.periods[np.isfinite(ref.periods)]), i
    assert got['diverged'][2].any()


def _period_starts(plant, n):
    """First step of each forcing period, as the steady-state kernels count them."""
    h, period = plant.dt, plant.forcing_period
    return [math.ceil((q * period - 1e-12) / h - 1e-9) for q in range(n + 1)]


def test_first_harmonic_is_the_least_squares_fit_over_the_settled_periods():
    plant, ctrl = load_scenario('baseline')
    for p, c in [(plant, ctrl), (with_updates(plant, sigma=0.12), with_updates(ctrl, g1=0.2))]:
        res = batch_steady([(p, c)])
        n = int(res['periods'][0])
        run = solve(p, c, periods=n + 1)
        starts = _period_starts(p, n)
        k = np.arange(starts[n - 4] + 1, starts[n] + 1)          # samples after each step
        assert k[-1] * p.dt < n * p.forcing_period + p.dt
        arg = p.omega * (k * p.dt)
        A = np.stack([np.ones(k.size), np.cos(arg), np.sin(arg)], 1)
        coef = np.linalg.lstsq(A, run.x[k], rcond=None)[0]
        assert res['first_harmonic'][0] == pytest.approx(math.hypot(*coef[1:]), rel=1e-9)
        x = run.x[k]
        assert res['amplitude'][0] == 0.5 * (x.max() - x.min())


def test_first_harmonic_of_a_linear_oscillator_is_its_amplitude():
    p = PlantParams(d2=0.0, kf=0.0, sigma=0.05)
    res = batch_steady([(p, with_updates(load_scenario('none')[1], enabled=False))])
    assert res['first_harmonic'][0] == pytest.approx(res['amplitude'][0], rel=2e-5)


def test_core_does_not_import_dask_or_zarr():
    code = ('import sys\nimport gear_ros.core, gear_ros.core.batch, gear_ros.core.maps\n'
            'import gear_ros.cli.map\n'
            'print(",".join(sorted(m for m in sys.modules if m.split(".")[0] in '
            '{"dask", "distributed", "zarr"})))\n')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == ''


def test_sampled_law_equals_the_single_run_kernel_bit_for_bit():
    cases = _cases()
    ref = steady_batch(cases, control='sampled', **SHORT)
    got = batch_steady(cases, batch_size=5, control='sampled', **SHORT)
    cont = steady_batch(cases[:3], **SHORT)
    assert not _same(ref['amplitude'][:3], cont['amplitude'])     # another law, other numbers
    assert ref['diverged'].any()
    for key in ('amplitude', 'mean', 'periods', 'converged', 'diverged'):
        assert _same(got[key], ref[key]), key


def test_sampled_sweep_equals_frequency_sweep_bit_for_bit():
    plant, ctrl = load_scenario('baseline')
    cases = [(plant, ctrl), (plant, with_updates(ctrl, g1=0.3, tau_d_T=0.0, tau_v_T=0.3)),
             (with_updates(plant, f=0.35), with_updates(ctrl, g2=-0.2, tau_v_T=0.0011))]
    sigma = np.array([-0.1, 0.0, 0.08])
    got = batch_sweep(cases, sigma, 'down', control='sampled', **SHORT)
    for i, (p, c) in enumerate(cases):
        ref = frequency_sweep(p, c, sigma, 'down', control='sampled', classify=False, **SHORT)
        assert _same(got['amplitude'][i], ref.window_half_p2p), i
        assert _same(got['mean'][i], ref.mean), i
        assert np.array_equal(got['converged'][i], ref.converged), i


def _stall_cases():
    plant, ctrl = load_scenario('baseline')
    grid = [(g, td) for g in (-0.4, -0.2, 0.0, 0.2, 0.4) for td in (0.1, 0.25, 0.5, 0.75, 1.0)]
    slow = [(0.08, 0.8), (0.08, 1.0), (0.12, 0.85), (-0.16, 0.05)]   # settle after 120-165
    return [(plant, with_updates(ctrl, g1=g, tau_d_T=td)) for g, td in grid + slow]


def test_stall_stops_only_points_that_would_not_settle_and_changes_no_other():
    cases = _stall_cases()
    opts = {'max_periods': 200}
    full = batch_steady(cases, **opts)
    quick = batch_steady(cases, stall=30, **opts)
    stalled = quick['stalled']
    assert 5 <= stalled.sum() < len(cases)
    assert not quick['converged'][stalled].any()
    assert np.all(quick['periods'][stalled] < 200)
    # Stopped points: run to max_periods without the stop, none of them settles.
    assert not full['converged'][stalled].any()
    assert np.all(full['converged'][-4:]) and np.all(full['periods'][-4:] > 120)
    # Every other point is computed exactly as without the stop.
    for key in ('amplitude', 'first_harmonic', 'mean', 'periods', 'converged', 'diverged'):
        assert _same(quick[key][~stalled], full[key][~stalled]), key
    assert not full['stalled'].any()


def test_stall_window_must_be_long_enough():
    with pytest.raises(ValueError, match='stall'):
        batch_steady(_cases()[:1], stall=3)
    with pytest.raises(ValueError, match='control'):
        batch_steady(_cases()[:1], control='digital')
