"""Characteristic roots: closed forms, Lambert W, argument principle, simulated growth rates."""
import math

from gear_ros.core import ControllerParams, load_scenario, PlantParams, solve
from gear_ros.core import stability as st
import numpy as np
import pytest
from scipy.signal import find_peaks
from scipy.special import lambertw

# Gear settings on both sides of the axis (delays in T, gains), with the scenario presets.
SETTINGS = [
    {'g1': 0.1, 'g2': 0.1, 'tau_d_T': 1 / 9, 'tau_v_T': 1 / 9},
    {'g1': 0.2, 'g2': -0.2, 'tau_d_T': 0.25, 'tau_v_T': 0.5},
    {'g1': -0.2, 'g2': 0.2, 'tau_d_T': 0.05, 'tau_v_T': 0.05},    # the study's poor: unstable
    {'g1': 0.3, 'g2': 0.3, 'tau_d_T': 0.7, 'tau_v_T': 0.2},
    {'g1': -0.4, 'g2': 0.0, 'tau_d_T': 0.5, 'tau_v_T': 0.0},
    {'g1': 0.0, 'g2': 0.25, 'tau_d_T': 0.0, 'tau_v_T': 0.3},
    {'g1': 0.25, 'g2': -0.2, 'tau_d_T': 1 / 3, 'tau_v_T': 0.75},
    {'g1': 0.6, 'g2': 0.4, 'tau_d_T': 0.9, 'tau_v_T': 0.95},
]


def _ctrl(**kw):
    return ControllerParams(**kw)


def test_chebyshev_differentiation_is_exact_on_polynomials():
    x, D = st.chebyshev(12)
    for k in range(13):
        assert np.allclose(D @ x ** k, k * x ** max(k - 1, 0) * (k > 0), atol=1e-11)
    w = st.lagrange_row(12, 0.3141)
    assert np.allclose(w @ x ** 7, 0.3141 ** 7, atol=1e-13)


@pytest.mark.parametrize('g1, g2', [(0.0, 0.0), (0.3, -0.2), (-0.5, 0.4), (0.2, 0.5)])
def test_no_delay_roots_are_the_quadratic_formula(g1, g2):
    plant = PlantParams()
    ctrl = _ctrl(g1=g1, g2=g2, tau_d_T=0.0, tau_v_T=0.0)
    r = st.equilibrium_stability(plant, ctrl)
    xe = r.xe
    assert (plant.d1 - g1) * xe + plant.d2 * xe ** 3 == pytest.approx(plant.f0, abs=1e-13)
    # y'' + (eta - g2) y' + (k_e - g1) y = 0
    b, c = plant.eta - g2, plant.d1 + 3 * plant.d2 * xe ** 2 - g1
    disc = np.sqrt(complex(b * b - 4 * c))
    exact = np.array([(-b + disc) / 2, (-b - disc) / 2])
    got = r.spectrum.roots
    assert got.size == 2
    assert np.allclose(np.sort_complex(got), np.sort_complex(exact), atol=1e-13)
    assert r.spectrum.n_unstable == int(np.sum(exact.real > 0))


@pytest.mark.parametrize('a, b, tau', [(-1.0, -2.0, 1.0), (0.5, -1.0, 1.0), (-0.2, 0.5, 2.0),
                                       (0.0, -1.7, 1.0), (1.0, -3.0, 0.4), (-0.5, -4.0, 5.0)])
def test_scalar_dde_roots_are_lambert_w_branches(a, b, tau):
    system = st.LinearDDE([[a]], (tau,), ([[b]],))
    r = st.rightmost_roots(system, count=6)
    assert r.converged
    w = np.array([a + lambertw(b * tau * math.exp(-a * tau), k) / tau for k in range(-6, 7)])
    w = w[np.argsort(-w.real)]
    got = r.roots[:6]
    for lam in got:
        assert np.min(np.abs(w - lam)) < 1e-10
    # The rightmost exact roots are all found (the principal branch is the rightmost).
    assert got[0].real == pytest.approx(lambertw(b * tau * math.exp(-a * tau), 0).real / tau
                                        + a, abs=1e-10)
    assert r.n_unstable == int(np.sum(w.real > 0))


def test_raw_collocation_converges_spectrally():
    plant, ctrl = load_scenario('optimal')
    system = st.linearise(plant, ctrl)
    exact = st.rightmost_roots(system).rightmost
    errors = []
    for N in (4, 8, 12, 16, 24):
        ev = np.linalg.eigvals(system.generator(N))
        errors.append(np.min(np.abs(ev - exact)))
    assert errors[-1] < 1e-10
    assert all(e2 < e1 or e2 < 1e-12 for e1, e2 in zip(errors, errors[1:]))
    assert errors[1] / errors[3] > 1e3                     # faster than any low algebraic order


@pytest.mark.parametrize('kw', SETTINGS)
def test_unstable_count_matches_the_argument_principle(kw):
    plant = PlantParams()
    system = st.linearise(plant, _ctrl(**kw))
    r = st.rightmost_roots(system)
    assert r.converged and r.residual < 1e-12
    assert r.n_unstable == st.argument_count(system)
    # A contour just left of the rightmost root holds every root right of it, plus that root.
    shift = r.abscissa - 1e-3
    assert st.argument_count(system, real_part=shift) == int(np.sum(r.roots.real > shift))


@pytest.mark.parametrize('name', ['baseline', 'optimal', 'poor', 'automotive', 'industrial',
                                  'aerospace'])
def test_presets_converge_with_unstable_count_from_contour(name):
    plant, ctrl = load_scenario(name)
    r = st.equilibrium_stability(plant, ctrl)
    assert r.spectrum.converged and r.spectrum.discrepancy <= 1e-10
    assert r.spectrum.n_unstable == st.argument_count(st.linearise(plant, ctrl))


def _growth_rate(t, x, xe, t_from):
    """Slope of log |x - xe| through its local maxima after ``t_from``."""
    sel = t >= t_from
    y = np.abs(x[sel] - xe)
    peaks, _ = find_peaks(y)
    return np.polyfit(t[sel][peaks], np.log(y[peaks]), 1)[0]


def _linear_plant():
    return PlantParams(d2=0.0, f=0.0, kf=0.0, f0=0.0, dt=0.005, x_limit=1e9)


@pytest.mark.parametrize('kw', SETTINGS[:6])
def test_simulated_linear_growth_rate_is_the_rightmost_real_part(kw):
    plant = _linear_plant()
    ctrl = _ctrl(**kw)
    r = st.equilibrium_stability(plant, ctrl)
    assert r.xe == 0.0
    lam = r.spectrum.rightmost
    t_end = min(400.0, 12.0 / max(abs(lam.real), 0.03))
    res = solve(plant, ctrl, t_end=t_end, x0=1e-3)
    assert res.status == 'finished'
    rate = _growth_rate(res.t, res.x, 0.0, t_end / 3)
    assert rate == pytest.approx(lam.real, abs=2e-3 + 0.01 * abs(lam.real))


@pytest.mark.parametrize('kw', [SETTINGS[1], SETTINGS[2], SETTINGS[3]])
def test_nonlinear_perturbation_of_the_shifted_equilibrium_grows_at_the_root_rate(kw):
    """The full plant (d2 != 0, f0 != 0), unforced: the shift of xe by g1 matters."""
    plant = PlantParams(f=0.0, kf=0.0, dt=0.005)
    ctrl = _ctrl(**kw)
    r = st.equilibrium_stability(plant, ctrl)
    lam = r.spectrum.rightmost
    t_end = min(300.0, 10.0 / max(abs(lam.real), 0.03))
    res = solve(plant, ctrl, t_end=t_end, x0=r.xe + 1e-6)
    rate = _growth_rate(res.t, res.x, r.xe, t_end / 3)
    assert rate == pytest.approx(lam.real, abs=2e-3 + 0.01 * abs(lam.real))


def test_equilibrium_is_shifted_by_displacement_feedback():
    plant = PlantParams()
    for g1 in (-1.0, -0.2, 0.0, 0.3, 0.463, 1.5):
        xe = st.equilibrium(plant, g1)
        assert (plant.d1 - g1) * xe + plant.d2 * xe ** 3 == pytest.approx(plant.f0, abs=1e-12)
        assert plant.d1 - g1 + 3 * plant.d2 * xe ** 2 > 0.0         # continued branch
    assert st.equilibrium(plant, 0.0) == pytest.approx(plant.static_x, abs=1e-14)
    linear = PlantParams(d2=0.0)
    assert st.equilibrium(linear, 0.2) == pytest.approx(linear.f0 / (linear.d1 - 0.2), rel=1e-14)
    assert st.equilibrium(plant, 0.2) > st.equilibrium(plant, 0.1) > plant.static_x


def test_disabled_controller_has_the_open_loop_roots():
    plant = PlantParams()
    r = st.equilibrium_stability(plant, _ctrl(g1=0.5, g2=0.5, enabled=False))
    k = plant.d1 + 3 * plant.d2 * plant.static_x ** 2
    assert r.spectrum.rightmost.real == pytest.approx(-plant.eta / 2, abs=1e-14)
    omega = math.sqrt(k - plant.eta ** 2 / 4)
    assert abs(r.spectrum.rightmost.imag) == pytest.approx(omega, abs=1e-13)


def test_bad_systems_are_rejected():
    with pytest.raises(ValueError, match='square'):
        st.LinearDDE(np.zeros((2, 3)))
    with pytest.raises(ValueError, match='delays'):
        st.LinearDDE([[0.0]], (-1.0,), ([[1.0]],))
    with pytest.raises(ValueError, match='one coefficient'):
        st.LinearDDE([[0.0]], (1.0, 2.0), ([[1.0]],))
