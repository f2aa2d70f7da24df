"""Floquet multipliers: characteristic roots (LTI), solve_ivp monodromy, simulated growth."""
import math

from gear_ros.core import ControllerParams, frequency_sweep, load_scenario, PlantParams, solve
from gear_ros.core import floquet as fl
from gear_ros.core import stability as st
from gear_ros.core import steady_amplitude, with_updates
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import find_peaks

DELAYED = [{'g1': 0.2, 'g2': -0.2, 'tau_d_T': 0.25, 'tau_v_T': 0.5},
           {'g1': 0.1, 'g2': 0.1, 'tau_d_T': 1 / 9, 'tau_v_T': 1 / 9},
           {'g1': -0.2, 'g2': 0.2, 'tau_d_T': 0.05, 'tau_v_T': 0.05},
           {'g1': 0.25, 'g2': -0.2, 'tau_d_T': 1 / 3, 'tau_v_T': 0.75},
           {'g1': 0.3, 'g2': 0.2, 'tau_d_T': 1.6, 'tau_v_T': 0.3, 'max_delay_T': 2.0}]


@pytest.mark.parametrize('kw', DELAYED)
@pytest.mark.parametrize('sigma', [0.0, -0.2])
def test_time_invariant_multipliers_are_exp_of_the_characteristic_roots(kw, sigma):
    """With kf = 0, d2 = 0 the variational equation has constant coefficients."""
    plant = PlantParams(kf=0.0, d2=0.0, sigma=sigma)
    ctrl = ControllerParams(**kw)
    m = fl.multipliers(plant, ctrl, q=lambda t: np.full(np.shape(t), plant.d1), count=8)
    assert m.converged and m.discrepancy <= 1e-6
    roots = st.rightmost_roots(st.linearise(plant, ctrl), count=10).roots
    exact = np.exp(roots * plant.forcing_period)
    exact = exact[np.abs(exact) > fl.SMALL]
    for mu in exact[:4]:
        assert np.min(np.abs(m.mu - mu)) < 1e-8
    assert m.radius == pytest.approx(np.abs(exact).max(), abs=1e-9)


def _ivp_monodromy(plant, q):
    Tf = plant.forcing_period

    def rhs(t, z):
        return [z[1], -plant.eta * z[1] - q(np.array([t]))[0] * z[0]]
    cols = [solve_ivp(rhs, (0.0, Tf), e, rtol=1e-12, atol=1e-14, method='DOP853').y[:, -1]
            for e in ([1.0, 0.0], [0.0, 1.0])]
    mu = np.linalg.eigvals(np.array(cols).T)
    return mu[np.argsort(-np.abs(mu))]


@pytest.mark.parametrize('plant', [PlantParams(d2=0.0, kf=0.6, eta=0.02),
                                   PlantParams(d2=0.0, kf=0.95, eta=0.01, sigma=-0.05),
                                   PlantParams(kf=0.3, f=0.4, sigma=0.1)])
def test_undelayed_multipliers_match_the_solve_ivp_monodromy(plant):
    """No feedback, kf != 0: a damped Mathieu (or Hill) equation, integrated independently."""
    ctrl = ControllerParams(g1=0.0, g2=0.0)
    if plant.d2 == 0.0:             # the Mathieu equation: q does not depend on the orbit
        def q(t):
            return plant.d1 * (1.0 + plant.kf * np.cos(plant.omega * t))
    else:
        q = fl.orbit_stiffness(plant, fl.periodic_orbit(plant, ctrl))
    m = fl.multipliers(plant, ctrl, q=q)
    ref = _ivp_monodromy(plant, q)
    assert m.mu.size == 2
    assert np.allclose(np.sort_complex(m.mu), np.sort_complex(ref), atol=1e-9)
    # Liouville: the product of the multipliers is exp(-eta Tf).
    assert np.prod(m.mu).real == pytest.approx(math.exp(-plant.eta * plant.forcing_period),
                                               rel=1e-9)


def _growth(t, y, t_from, floor=0.0):
    sel = (t >= t_from) & (np.abs(y) > floor)
    peaks, _ = find_peaks(np.abs(y[sel]))
    return np.polyfit(t[sel][peaks], np.log(np.abs(y[sel][peaks])), 1)[0]


@pytest.mark.parametrize('kw, kf', [(DELAYED[0], 0.5), (DELAYED[2], 0.4), (DELAYED[3], 0.8)])
def test_delayed_mathieu_growth_rate_from_simulation(kw, kf):
    """Linear plant with kf != 0 and delays: simulated growth is log|mu| / Tf."""
    plant = PlantParams(d2=0.0, f=0.0, f0=0.0, kf=kf, dt=0.005, x_limit=1e9)
    ctrl = ControllerParams(**kw)
    d1 = plant.d1
    m = fl.multipliers(plant, ctrl, q=lambda t: d1 * (1.0 + kf * np.cos(plant.omega * t)))
    rate = math.log(m.radius) / plant.forcing_period
    t_end = min(500.0, 12.0 / max(abs(rate), 0.03))
    res = solve(plant, ctrl, t_end=t_end, x0=1e-3)
    assert res.status == 'finished'
    assert _growth(res.t, res.x, t_end / 3) == pytest.approx(rate, abs=3e-3 + 0.02 * abs(rate))


@pytest.mark.parametrize('name', ['baseline', 'optimal', 'none', 'industrial', 'aerospace'])
def test_orbit_is_the_simulated_steady_state(name):
    plant, ctrl = load_scenario(name)
    orbit = fl.periodic_orbit(plant, ctrl)
    assert orbit.converged and orbit.residual < 1e-9
    res = solve(plant, ctrl, periods=300)
    amp, mean = steady_amplitude(res.t, res.x, plant.forcing_period, 5)
    assert orbit.amplitude == pytest.approx(amp, abs=2e-6)
    # The orbit at the simulation's own times (the phase of cos(w t) is the simulation's).
    tail = res.t > res.t[-1] - plant.forcing_period
    assert np.max(np.abs(orbit(res.t[tail]) - res.x[tail])) < 2e-6


def test_orbit_refines_with_resolution():
    plant, ctrl = load_scenario('optimal')
    amps = [fl.periodic_orbit(plant, ctrl, M=M).amplitude for M in (15, 31, 63, 127)]
    errors = np.abs(np.array(amps[:-1]) - amps[-1])
    assert errors[-1] < 1e-11 and errors[0] > 100 * errors[1]


def test_multipliers_converge_spectrally_with_resolution():
    plant, ctrl = load_scenario('baseline')
    q = fl.orbit_stiffness(plant, fl.periodic_orbit(plant, ctrl))
    ref = np.linalg.eigvals(fl.monodromy(plant, ctrl, q, 60, 120))
    ref = ref[np.argmax(np.abs(ref))]
    errors = []
    for N, M in ((6, 8), (9, 14), (14, 22), (21, 33)):
        mu = np.linalg.eigvals(fl.monodromy(plant, ctrl, q, N, M))
        errors.append(np.min(np.abs(mu - ref)))
    assert errors[-1] < 1e-10
    assert errors[0] > 1e3 * errors[2]


@pytest.mark.parametrize('name', ['baseline', 'optimal'])
def test_nonlinear_orbit_attracts_at_the_leading_multiplier_rate(name):
    """Two runs from different histories approach each other like |mu|^(t / Tf)."""
    plant, ctrl = load_scenario(name)
    m = fl.multipliers(plant, ctrl)
    rate = math.log(m.radius) / plant.forcing_period
    a = solve(plant, ctrl, periods=40)
    b = solve(plant, ctrl, periods=40, x0=plant.static_x + 0.05)
    diff = b.x - a.x
    assert _growth(a.t, diff, 60.0, floor=1e-8) == pytest.approx(rate, abs=3e-3)


def test_crossings_are_named():
    inside = np.array([0.5, 0.2])
    assert fl.classify_crossing(inside, np.array([1.1, 0.2])) == 'fold'
    assert fl.classify_crossing(inside, np.array([-1.1, 0.2])) == 'period-doubling'
    assert fl.classify_crossing(inside, np.array([0.7 + 0.8j, 0.7 - 0.8j])) == 'Neimark-Sacker'
    assert fl.classify_crossing(inside, np.array([0.9, 0.1])) == ''


def test_a_divergent_response_has_no_orbit():
    plant, ctrl = load_scenario('poor')
    with pytest.raises(ValueError):
        fl.multipliers(plant, with_updates(ctrl), orbit=fl.periodic_orbit(
            plant, ctrl, settle_periods=30, maxiter=5))


@pytest.mark.parametrize('plant', [PlantParams(d2=0.2, f=0.5, kf=0.3, sigma=0.1),
                                   PlantParams(d2=0.3, f=0.8, kf=0.5, sigma=0.3, eta=0.1)])
def test_multipliers_are_the_jacobian_of_the_nonlinear_period_map(plant):
    """Undelayed, strongly nonlinear: finite differences of the full equation's period map."""
    ctrl = ControllerParams(g1=0.0, g2=0.0)
    orbit = fl.periodic_orbit(plant, ctrl)
    assert orbit.converged
    m = fl.multipliers(plant, ctrl, orbit=orbit)
    w = plant.omega

    def rhs(t, z):
        c = math.cos(w * t)
        x, v = z
        return [v, -plant.eta * v - (1 + plant.kf * c) * (plant.d1 * x + plant.d2 * x ** 3)
                + plant.f0 + plant.f * c]

    z0 = np.array([orbit(0.0), orbit.derivative(0.0)])
    eps = 1e-5
    cols = []
    for e in np.eye(2):
        ends = [solve_ivp(rhs, (0.0, plant.forcing_period), z0 + s * eps * e, rtol=1e-12,
                          atol=1e-14, method='DOP853').y[:, -1] for s in (1, -1)]
        cols.append((ends[0] - ends[1]) / (2 * eps))
    ref = np.linalg.eigvals(np.array(cols).T)
    assert np.allclose(np.sort_complex(m.mu), np.sort_complex(ref), atol=1e-7)


@pytest.fixture(scope='module')
def bistable_branch():
    plant = with_updates(PlantParams(), f=0.6)
    ctrl = ControllerParams(enabled=False)
    return plant, ctrl, fl.continue_branch(plant, ctrl, (0.12, 0.2), start_sigma=0.12,
                                           step=0.03)


def test_branch_goes_through_both_folds_where_sigma_turns(bistable_branch):
    plant, ctrl, b = bistable_branch
    turns = np.nonzero(np.diff(np.sign(np.diff(b.sigma))))[0] + 1
    assert len(turns) == 2
    folds = [i for i, name in b.events if name == 'fold']
    assert len(folds) == 2 and len(b.events) == 2
    for turn, fold in zip(turns, folds):
        assert abs(turn - fold) <= 1                     # stability changes at the turning point
    mid = slice(folds[0], folds[1])
    assert not b.stable[mid].any() and np.all(b.leading[mid].real > 1.0)
    assert b.stable[:folds[0]].all() and b.stable[folds[1]:].all()


def test_branch_holds_the_numeric_sweeps_on_its_stable_parts(bistable_branch):
    plant, ctrl, b = bistable_branch
    sig = np.linspace(0.13, 0.19, 7)
    for direction in ('up', 'down'):
        sw = frequency_sweep(plant, ctrl, sig, direction, tol=1e-8)
        for s, a in zip(sw.sigma, sw.amplitude):
            seg = np.nonzero(np.diff(np.sign(b.sigma - s)) != 0)[0]
            cands = []
            for j in seg:
                f = (s - b.sigma[j]) / (b.sigma[j + 1] - b.sigma[j])
                amp = b.amplitude[j] + f * (b.amplitude[j + 1] - b.amplitude[j])
                cands.append((abs(amp - a), b.stable[j] and b.stable[j + 1]))
            err, stable = min(cands)
            assert err < 2e-3 and stable, (direction, s, a, cands)
