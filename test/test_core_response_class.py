"""Response classes and harmonic content: synthetic signals, a chaotic Duffing, the gear."""
import math

from gear_ros.core import floquet as fl
from gear_ros.core import load_scenario, solve
from gear_ros.core import response_class as rc
import numpy as np
import pytest
from scipy.integrate import solve_ivp

W = 0.7
T = 2 * math.pi / W


def _signal(extra):
    t = np.arange(0.0, 200 * T, 0.01)
    x = 0.3 + 1.2 * np.cos(W * t + 0.4) + 0.4 * np.cos(2 * W * t) + 0.05 * np.cos(3 * W * t - 1)
    v = -1.2 * W * np.sin(W * t + 0.4) - 0.8 * W * np.sin(2 * W * t) - 0.15 * W * np.sin(
        3 * W * t - 1)
    for amp, ratio in extra:
        x = x + amp * np.cos(ratio * W * t)
        v = v - amp * ratio * W * np.sin(ratio * W * t)
    return t, x, v


def test_harmonics_of_a_known_periodic_signal():
    t, x, v = _signal([])
    h = rc.harmonics(t, x, T, count=4)
    assert np.allclose(h, [0.3, 1.2, 0.4, 0.05, 0.0], atol=2e-5)
    r = rc.classify(t, x, v, T)
    assert r.kind == 'periodic' and r.period == 1 and r.steady
    assert r.first_harmonic == pytest.approx(1.2, abs=2e-5)


def test_period_two_and_quasi_periodic_signals():
    t, x, v = _signal([(0.2, 0.5)])
    r = rc.classify(t, x, v, T)
    assert r.kind == 'period-n' and r.period == 2
    t, x, v = _signal([(0.2, math.sqrt(2.0)), (0.15, math.sqrt(3.0))])
    r = rc.classify(t, x, v, T)
    assert r.kind == 'quasi-periodic' and not r.steady


def test_ueda_duffing_is_chaotic():
    """Ueda's chaotic attractor: x'' + 0.05 x' + x^3 = 7.5 cos t."""
    def rhs(t, z):
        return [z[1], -0.05 * z[1] - z[0] ** 3 + 7.5 * math.cos(t)]
    t = np.arange(0.0, 250 * 2 * math.pi, 0.02)
    sol = solve_ivp(rhs, (0, t[-1]), [3.0, 4.0], t_eval=t, rtol=1e-9, atol=1e-9)
    keep = t > 60 * 2 * math.pi
    r = rc.classify(t[keep], sol.y[0][keep], sol.y[1][keep], 2 * math.pi)
    assert r.kind == 'chaotic' and not r.steady


@pytest.mark.parametrize('name', ['baseline', 'optimal'])
def test_gear_response_is_periodic_with_the_orbits_first_harmonic(name):
    plant, ctrl = load_scenario(name)
    res = solve(plant, ctrl, periods=400)
    r = rc.classify(res.t, res.x, res.v, plant.forcing_period)
    assert r.kind == 'periodic'
    orbit = fl.periodic_orbit(plant, ctrl)
    assert r.first_harmonic == pytest.approx(orbit.first_harmonic, abs=1e-5)
    assert r.harmonics[2] == pytest.approx(orbit.harmonics(2)[2], abs=1e-5)
