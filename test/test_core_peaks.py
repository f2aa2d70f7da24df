"""Peaks by refinement (golden section with re-simulation) against independent references."""
import math

from gear_ros.core import peaks
from gear_ros.core.params import ControllerParams, NO_CONTROL, with_updates
from gear_ros.core.scenarios import load_scenario
from gear_ros.core.sweep import frequency_sweep
import numpy as np
import pytest

STEP = 0.015                        # the claims grid step (41 points over -0.3..0.3)


def _linear_peak(plant, ctrl):
    """Exact peak of the linear DDE (d2 = kf = 0): max over w of f / |H(i w)|, dense grid."""
    w = plant.omega0 + np.linspace(-0.3, 0.3, 600_001)
    g1, g2 = (ctrl.g1, ctrl.g2) if ctrl.enabled else (0.0, 0.0)
    H = (plant.d1 - w ** 2 + 1j * plant.eta * w - g1 * np.exp(-1j * w * ctrl.tau_d(plant))
         - 1j * w * g2 * np.exp(-1j * w * ctrl.tau_v(plant)))
    a = plant.f / np.abs(H)
    i = int(np.argmax(a))
    return w[i] - plant.omega0, a[i]


def test_kept_states_continue_the_sweep_bit_for_bit():
    # Continuing from the state kept after point i gives the sweep's own point i + 1 (the
    # settle window's arithmetic, bit for bit): the kept state is the one the sweep went on from.
    plant, ctrl = load_scenario('optimal')
    sigma = np.linspace(-0.2, 0.1, 5)
    for direction in ('up', 'down'):
        ref = frequency_sweep(plant, ctrl, sigma, direction, max_periods=60, stability=False)
        got, states = peaks.sweep(plant, ctrl, sigma, direction, max_periods=60)
        np.testing.assert_array_equal(got.amplitude, ref.amplitude)
        assert all(s is not None and s.sigma == v for s, v in zip(states, sigma))
        order = range(4) if direction == 'up' else range(4, 0, -1)
        step = 1 if direction == 'up' else -1
        for i in order:
            amp, mean, _, _, _ = peaks.continue_to(states[i], plant, ctrl, sigma[i + step],
                                                   max_periods=60)
            assert amp == ref.window_half_p2p[i + step] and mean == ref.mean[i + step]


def test_refined_linear_peak_matches_the_closed_form_far_better_than_the_parabola():
    plant = with_updates(load_scenario('none')[0], d2=0.0, kf=0.0)
    ctrl = ControllerParams(g1=0.1, g2=0.1)            # the study's baseline feedback
    s_exact, a_exact = _linear_peak(plant, ctrl)
    sigma = np.round(s_exact, 3) + STEP * np.arange(-3, 4)
    up, down, pk = peaks.sweep_peak(plant, ctrl, sigma, max_periods=200)
    assert pk.method == 'golden' and pk.bracket[1] - pk.bracket[0] == pytest.approx(2 * STEP)
    s_par, a_par = peaks.parabola_peak(sigma, np.fmax(up.amplitude, down.amplitude))
    err, err_par = abs(pk.amplitude / a_exact - 1), abs(a_par / a_exact - 1)
    assert err < 2e-6                                  # sampling of x at dt = 0.01 dominates
    assert err < err_par / 10
    assert abs(pk.sigma - s_exact) < pk.xatol          # the stated tolerance
    assert abs(pk.sigma - s_exact) < abs(s_par - s_exact) / 3


def test_peak_next_to_a_jump_matches_a_fine_direct_sweep_where_the_parabola_overshoots():
    # A hardening Duffing oscillator (no static load) whose upper branch ends in a fold just
    # past its maximum, with a wide bistable region: the lower branch exists at the peak, so
    # the search must continue along the upper branch to find it. The reference is a direct
    # up sweep with a step of 2e-4 (sweep.frequency_sweep, not the refinement code).
    plant = with_updates(load_scenario('none')[0], d2=0.1, f=0.3, f0=0.0, kf=0.0, eta=0.12)
    # The grid's largest value (0.2905) lies before the peak (~0.2955), its next point (0.3055)
    # past the fold (~0.3014), on the lower branch.
    sigma = 0.3055 - STEP * np.arange(21)[::-1]
    up, down, pk = peaks.sweep_peak(plant, NO_CONTROL, sigma, max_periods=200)
    i = int(np.nanargmax(up.amplitude))
    assert up.amplitude[i + 1] < 0.5 * up.amplitude[i]          # the up sweep jumps down
    assert down.amplitude[i] < 0.5 * up.amplitude[i]            # bistable at the peak
    fine = np.concatenate([sigma[:i], np.arange(sigma[i - 1] + 2e-4, sigma[i + 1], 2e-4)])
    ref = frequency_sweep(plant, NO_CONTROL, fine, 'up', max_periods=200, classify=False)
    a_ref = np.nanmax(ref.amplitude)
    s_ref = fine[int(np.nanargmax(ref.amplitude))]
    a_par = peaks.parabola_peak(sigma, np.fmax(up.amplitude, down.amplitude))[1]
    assert a_par / a_ref - 1 > 0.03                    # the parabola overshoots at the jump
    assert abs(pk.amplitude / a_ref - 1) < 1e-5
    assert abs(pk.sigma - s_ref) < 2e-4 + pk.xatol
    assert pk.evaluations <= 20


def test_a_peak_at_the_end_of_the_grid_is_reported_as_such():
    plant = with_updates(load_scenario('none')[0], d2=0.0, kf=0.0)
    sigma = np.linspace(-0.3, -0.2, 3)                 # below the resonance: rises to the end
    result, states = peaks.sweep(plant, NO_CONTROL, sigma, 'up', max_periods=60)
    pk = peaks.refine_peak(plant, NO_CONTROL, result, states, max_periods=60)
    assert pk.method == 'edge' and pk.sigma == sigma[-1]
    assert pk.amplitude == result.amplitude[-1] and pk.evaluations == 0


@pytest.mark.parametrize('kwargs, match', [({'xatol': 0.0}, 'xatol must be > 0'),
                                           ({'xatol': math.nan}, 'xatol must be > 0')])
def test_bad_tolerance_is_refused(kwargs, match):
    plant = load_scenario('none')[0]
    result, states = peaks.sweep(plant, NO_CONTROL, [0.0, 0.01, 0.02], 'up', max_periods=30)
    with pytest.raises(ValueError, match=match):
        peaks.refine_peak(plant, NO_CONTROL, result, states, **kwargs)


def test_bad_direction_is_refused():
    with pytest.raises(ValueError, match="direction must be 'up' or 'down'"):
        peaks.sweep(load_scenario('none')[0], NO_CONTROL, [0.0], 'sideways')


def test_refined_peak_reports_the_first_harmonic_at_its_sigma():
    # The first harmonic at the refined sigma (a sigma between grid points, measured from the
    # refined end state) is that of a direct run from rest there, by least squares on the raw
    # samples; without control the response is unique (no hysteresis) and not a pure cosine.
    from gear_ros.core.dde import solve
    plant, ctrl = load_scenario('none')
    up, down, peak = peaks.sweep_peak(plant, ctrl, np.array([-0.015, 0.0, 0.015, 0.03]),
                                      max_periods=200)
    assert peak.method == 'golden' and peak.sigma not in (-0.015, 0.0, 0.015, 0.03)
    p = with_updates(plant, sigma=peak.sigma)
    r = solve(p, ctrl, periods=300)
    keep = r.t >= r.t[-1] - 40 * p.forcing_period - 1e-9
    t, x = r.t[keep], r.x[keep]
    cols = [np.ones_like(t)] + [f(k * p.omega * t) for k in range(1, 9) for f in (np.cos, np.sin)]
    c = np.linalg.lstsq(np.column_stack(cols), x, rcond=None)[0]
    assert peak.first_harmonic == pytest.approx(math.hypot(c[1], c[2]), abs=2e-5)
    assert peak.amplitude - peak.first_harmonic > 1e-3      # half p2p: a different amplitude
    assert peak.amplitude == pytest.approx(0.5 * (x.max() - x.min()), abs=2e-5)


def test_a_refined_maximum_that_is_not_periodic_is_not_reported_as_the_peak():
    # g1 = -0.2: from sigma 0.165 to 0.24 the response is quasi-periodic but for one period-n
    # point (0.225); the golden search's largest window amplitude (sigma ~0.2143) is
    # quasi-periodic, which has no steady amplitude, so the steady grid point is the peak.
    plant, ctrl = load_scenario('baseline')
    ctrl = with_updates(ctrl, g1=-0.2)
    sigma = np.linspace(0.165, 0.24, 6)
    up, down, pk = peaks.sweep_peak(plant, ctrl, sigma, max_periods=200)
    steady = np.flatnonzero(up.steady & down.steady)
    assert steady.size and pk.sigma in sigma[steady]
    assert pk.amplitude == max(np.nanmax(up.amplitude), np.nanmax(down.amplitude))
    assert np.isfinite(pk.first_harmonic)
