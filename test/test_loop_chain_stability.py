"""
Stability with the chains' linear parts (``loop.chain_stability``), checked independently.

Ideal chains give the plain analysis exactly; a first-order low-pass gives the closed-form
quasi-polynomial (its roots, and its own winding count); the growth and decay rates of the
emulated loop (``loop.offline.solve_loop``: the compiled chains, discrete filters, held
samples) agree with the rightmost root, for each element and for the lab and degraded presets
(noise, quantisation, limits and hysteresis off: the linear parts).
"""
from dataclasses import replace

from gear_ros.core import load_scenario
from gear_ros.core import stability as st
from gear_ros.loop import presets
from gear_ros.loop.actuator import ActuatorParams
from gear_ros.loop.chain_stability import (chain_margins, chain_stability, chain_system,
                                           linear_parts as only_linear)
from gear_ros.loop.offline import simulated_rate
from gear_ros.loop.sensor import SensorParams
import numpy as np
import pytest


@pytest.fixture(scope='module')
def optimal():
    return load_scenario('optimal')


def linear_parts(name):
    """Return the chain preset ``name`` with only its linear parts (the analysis's)."""
    return only_linear(*presets.preset(name)[:2])


@pytest.mark.parametrize('scenario', ['optimal', 'poor', 'automotive'])
def test_ideal_chains_are_the_plain_analysis(scenario):
    plant, ctrl = load_scenario(scenario)
    lin, sp = chain_stability(plant, ctrl)
    plain = st.linearise(plant, ctrl)
    assert lin.states == ('y', "y'")
    np.testing.assert_array_equal(lin.system._merged[0], plain._merged[0])
    assert lin.system._merged[1] == plain._merged[1]
    for a, b in zip(lin.system._merged[2], plain._merged[2]):
        np.testing.assert_array_equal(a, b)
    ref = st.equilibrium_stability(plant, ctrl).spectrum
    k = min(4, ref.roots.size)             # (the two starts may resolve different far roots)
    assert k >= 2
    np.testing.assert_allclose(sp.roots[:k], ref.roots[:k], atol=1e-10)
    assert sp.n_unstable == ref.n_unstable


def _closed_form(lam, plant, ctrl, xe, wc):
    """(l + wc)(l^2 + eta l + k_e) - wc (g1 e^{-l tau_d} + g2 l e^{-l tau_v})."""
    ke = plant.d1 + 3.0 * plant.d2 * xe ** 2
    td, tv = ctrl.tau_d(plant), ctrl.tau_v(plant)
    return ((lam + wc) * (lam * lam + plant.eta * lam + ke)
            - wc * (ctrl.g1 * np.exp(-lam * td) + ctrl.g2 * lam * np.exp(-lam * tv)))


def _winding(f, R=40.0, n=200_000):
    """Zeros of ``f`` in the right half-disc of radius ``R`` (numpy only, no collocation)."""
    s = np.linspace(0.0, 1.0, n)
    z = np.concatenate([1j * R * (2.0 * s - 1.0), R * np.exp(1j * np.pi * (0.5 - s[1:]))])
    phase = np.unwrap(np.angle(f(z)))
    return int(round(-(phase[-1] - phase[0]) / (2.0 * np.pi)))


@pytest.mark.parametrize('g1, wc', [(0.2, 0.3), (-0.2, 0.8), (0.5, 0.15)])
def test_first_order_lowpass_against_the_closed_form(optimal, g1, wc):
    plant, ctrl = optimal
    ctrl = replace(ctrl, g1=g1)
    sensor = SensorParams(filter_order=1, cutoff=wc)
    lin, sp = chain_stability(plant, ctrl, sensor)
    # Both channels filtered: det Delta = (l + wc) h(l), h the closed form.
    h = [abs(_closed_form(z, plant, ctrl, lin.xe, wc)) / (1.0 + abs(z) ** 3) for z in sp.roots
         if abs(z + wc) > 1e-6]
    assert len(h) >= 4 and max(h) < 1e-10
    assert _winding(lambda z: _closed_form(z, plant, ctrl, lin.xe, wc)) == sp.n_unstable


def test_lowpass_growth_rate_matches_the_emulated_loop(optimal):
    plant, ctrl = optimal
    sensor = SensorParams(filter_order=1, cutoff=0.3)
    lin, sp = chain_stability(plant, ctrl, sensor)
    z, plain = sp.rightmost, st.equilibrium_stability(plant, ctrl).spectrum.rightmost
    rate = simulated_rate(plant, ctrl, sensor, ActuatorParams(), lin.xe, z.imag, z.real)
    assert abs(z.real - plain.real) > 0.015             # the filter matters ...
    assert rate == pytest.approx(z.real, rel=0.02)      # ... as the loop shows


@pytest.mark.parametrize('sensor, actuator', [
    (SensorParams(delay=2.26), ActuatorParams()),
    (SensorParams(rate=0.885), ActuatorParams()),                     # hold: half a sample
    (SensorParams(rate=0.885, derive_velocity=True), ActuatorParams()),
    (SensorParams(rate=0.885, derive_velocity=True, derive_cutoff=0.556), ActuatorParams()),
    (SensorParams(filter_order=2, cutoff=1.0), ActuatorParams()),
    (SensorParams(), ActuatorParams(dead_time=1.13)),
    (SensorParams(), ActuatorParams(order=2, bandwidth=0.8)),
    (SensorParams(filter_order=1, cutoff=1.1), ActuatorParams(order=1, bandwidth=0.556)),
], ids=['delay', 'hold', 'derived', 'derived+lp', 'aa2', 'dead', 'act2', 'aa1+act1'])
def test_each_element_against_the_emulated_loop(optimal, sensor, actuator):
    plant, ctrl = optimal
    lin, sp = chain_stability(plant, ctrl, sensor, actuator)
    z = next(r for r in sp.roots if r.imag > 0.1)      # the oscillating mode
    want = sp.abscissa                                 # it, or a real root decaying slower
    rate = simulated_rate(plant, ctrl, sensor, actuator, lin.xe, z.imag, want)
    assert rate == pytest.approx(want, rel=0.02)


@pytest.mark.parametrize('name', ['lab', 'degraded'])
def test_presets_against_the_emulated_loop(optimal, name):
    plant, ctrl = optimal
    sensor, actuator = linear_parts(name)
    lin, sp = chain_stability(plant, ctrl, sensor, actuator)
    z = sp.rightmost
    assert len(lin.states) > 4
    rate = simulated_rate(plant, ctrl, sensor, actuator, lin.xe, abs(z.imag), z.real)
    assert rate == pytest.approx(z.real, rel=0.02)


def test_a_chain_that_destabilises_is_seen_growing(optimal):
    plant, ctrl = optimal
    sensor, _ = linear_parts('degraded')
    # More transport delay (not dead time: the actuator starts from zero force, a big kick).
    sensor, actuator = replace(sensor, delay=sensor.delay + 1.13), ActuatorParams()
    lin, sp = chain_stability(plant, ctrl, sensor, actuator)
    assert st.equilibrium_stability(plant, ctrl).stable and not sp.stable
    rate = simulated_rate(plant, ctrl, sensor, actuator, lin.xe, sp.rightmost.imag,
                          sp.abscissa)
    # Near the boundary a relative error means little: the hold's half-sample approximation
    # costs about 1e-3 of abscissa at this sample period (test 'hold': 1.3e-3).
    assert rate > 0.0 and rate == pytest.approx(sp.abscissa, abs=1e-3)


def test_ideal_margins_equal_the_plain_margins(optimal):
    plant, ctrl = optimal
    got = chain_margins(plant, ctrl, names=('g1', 'tau_d_T'), samples=41)
    want = st.margins(plant, ctrl, ('g1', 'tau_d_T'),
                      bounds={'g1': (-1.0, 1.0), 'tau_d_T': (0.0, 1.0)})
    for name in ('g1', 'tau_d_T'):
        for side in ('below', 'above'):
            assert getattr(got[name], side) == pytest.approx(getattr(want[name], side),
                                                             abs=1e-7), (name, side)


def test_bad_chain_is_one_line_error(optimal):
    plant, ctrl = optimal
    with pytest.raises(ValueError, match='needs a bandwidth') as err:
        chain_system(plant, ctrl, actuator=ActuatorParams(order=1))
    assert '\n' not in str(err.value)
