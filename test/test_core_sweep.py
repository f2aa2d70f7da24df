"""Steady amplitudes against exact linear responses, continuation against jitcdde."""
import math

from gear_ros.core import (frequency_sweep, load_scenario, NO_CONTROL, PlantParams, solve,
                           steady_amplitude, steady_batch, with_updates)
import numpy as np
import pytest
from reference import build_jitcdde, jitcdde_sweep, linear_amplitude, linear_mean

LINEAR = PlantParams(d2=0.0, kf=0.0)
SIGMAS = np.array([-0.3, -0.1, 0.0, 0.05, 0.2])
# Sampling x every dt = 0.01 misses the crest by up to a (w dt)^2 / 8 ~ 1e-5 a; the
# steady-state test stops once periods agree to 1e-5.
RTOL = 5e-5


def _plant(sigma):
    return with_updates(LINEAR, sigma=float(sigma))


def _closed_form(sigma):
    p = _plant(sigma)
    return abs(p.f) / math.sqrt((p.omega0 ** 2 - p.omega ** 2) ** 2 + (p.eta * p.omega) ** 2)


def test_steady_amplitude_of_a_trajectory_matches_the_forced_oscillator():
    for sigma in (-0.2, 0.0, 0.15):
        p = _plant(sigma)
        r = solve(p, NO_CONTROL, periods=60)
        amp, mean = steady_amplitude(r.t, r.x, p.forcing_period, periods=10)
        assert amp == pytest.approx(_closed_form(sigma), rel=RTOL)
        assert mean == pytest.approx(p.f0 / p.d1, abs=RTOL * amp)


def test_steady_batch_matches_the_forced_oscillator():
    out = steady_batch([(_plant(s), NO_CONTROL) for s in SIGMAS])
    assert out['converged'].all() and not out['diverged'].any()
    assert np.all(out['periods'] >= 20)
    expected = np.array([_closed_form(s) for s in SIGMAS])
    assert np.allclose(out['amplitude'], expected, rtol=RTOL, atol=0)
    assert np.allclose(out['mean'], LINEAR.f0 / LINEAR.d1, rtol=0, atol=RTOL * expected.max())


@pytest.mark.parametrize('direction', ['up', 'down'])
def test_frequency_sweep_matches_the_forced_oscillator(direction):
    res = frequency_sweep(LINEAR, NO_CONTROL, SIGMAS, direction=direction)
    assert res.direction == direction and np.array_equal(res.sigma, SIGMAS)
    assert res.converged.all()
    expected = np.array([_closed_form(s) for s in SIGMAS])
    assert np.allclose(res.amplitude, expected, rtol=RTOL, atol=0)


@pytest.mark.parametrize('scenario', ['baseline', 'optimal', 'aerospace'])
def test_delayed_linear_oscillator_matches_its_frequency_response(scenario):
    _, ctrl = load_scenario(scenario)
    sig = np.array([-0.2, 0.0, 0.1])
    expected = linear_amplitude(LINEAR, ctrl, LINEAR.omega0 + sig)
    res = frequency_sweep(LINEAR, ctrl, sig)
    assert res.converged.all()
    assert np.allclose(res.amplitude, expected, rtol=RTOL, atol=0)
    assert np.allclose(res.mean, linear_mean(LINEAR, ctrl), rtol=0, atol=RTOL * expected.max())
    batch = steady_batch([(_plant(s), ctrl) for s in sig])
    assert np.allclose(batch['amplitude'], expected, rtol=RTOL, atol=0)
    # The feedback must matter here, or the check would not test the delays.
    assert np.max(np.abs(expected / linear_amplitude(LINEAR, NO_CONTROL, LINEAR.omega0 + sig)
                         - 1.0)) > 0.1


@pytest.fixture(scope='module')
def jitcdde_module(tmp_path_factory):
    """Compile the jitcdde C module once (shared with other files in the session)."""
    return build_jitcdde(tmp_path_factory.mktemp('jitcdde'))


def test_sweep_continuation_matches_jitcdde(jitcdde_module):
    # Nonlinear, no control, both directions: each point continues from the previous one.
    plant = with_updates(PlantParams(), f=0.4)
    sig = np.linspace(-0.05, 0.25, 5)
    for direction in ('up', 'down'):
        ours = frequency_sweep(plant, NO_CONTROL, sig, direction=direction)
        amp, mean = jitcdde_sweep(jitcdde_module, plant, NO_CONTROL, sig, direction, 1e-9)
        for i in range(sig.size):
            assert ours.amplitude[i] == pytest.approx(amp[i], rel=2e-4), (direction, sig[i])
            assert ours.mean[i] == pytest.approx(mean[i], abs=2e-4 * amp[i]), (direction, sig[i])


def test_divergent_cases_give_nan_not_garbage():
    soft = PlantParams(d2=-0.5, f=1.0)
    out = steady_batch([(soft, NO_CONTROL), (LINEAR, NO_CONTROL)])
    assert out['diverged'].tolist() == [True, False]
    assert math.isnan(out['amplitude'][0]) and math.isnan(out['mean'][0])
    assert out['amplitude'][1] == pytest.approx(_closed_form(0.0), rel=RTOL)
    res = frequency_sweep(soft, NO_CONTROL, [0.0, 0.1, 0.2])
    assert np.isnan(res.amplitude).all() and not res.converged.any()


def test_bad_sweep_arguments():
    with pytest.raises(ValueError, match='direction'):
        frequency_sweep(LINEAR, NO_CONTROL, [0.0], direction='sideways')
    with pytest.raises(ValueError, match='sigma'):
        frequency_sweep(LINEAR, NO_CONTROL, [0.0, 0.9])
    with pytest.raises(ValueError, match='shorter than one period'):
        steady_amplitude([0.0, 1.0], [0.0, 1.0], period=5.0)
    with pytest.raises(ValueError, match='equal-length'):
        steady_amplitude([0.0, 1.0, 2.0], [0.0, 1.0], period=0.5)
