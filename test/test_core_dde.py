"""DDE integrator: convergence order, the sampled loop, jitcdde reference, divergence."""
import math

from gear_ros.core import (DDEStepper, load_scenario, NO_CONTROL, PlantParams, solve,
                           with_updates)
import numpy as np
import pytest
from reference import (build_jitcdde, consistent_x0, JitcddeReference, observed_orders,
                       sampled_loop)
from scipy.integrate import solve_ivp

DTS = (0.04, 0.02, 0.01)
PERIODS = 20


@pytest.fixture(scope='module')
def jitcdde_module(tmp_path_factory):
    """Compile the jitcdde C module once for this file (about 1-3 s)."""
    return build_jitcdde(tmp_path_factory.mktemp('jitcdde'))


def _errors(plant, ctrl, control='continuous', x0=None, ref_dt=0.00125, ref_control=None):
    """Max |x - x_ref| on the coarsest grid for each dt in DTS, over PERIODS forcing periods."""
    t_end = PERIODS * plant.forcing_period
    ref = solve(with_updates(plant, dt=ref_dt), ctrl, t_end=t_end,
                control=ref_control or control, x0=x0)
    coarse = round(DTS[0] / ref_dt)
    errors = []
    for dt in DTS:
        r = solve(with_updates(plant, dt=dt), ctrl, t_end=t_end, control=control, x0=x0)
        assert r.success
        errors.append(np.max(np.abs(r.x[::round(DTS[0] / dt)] - ref.x[::coarse])))
    return errors


@pytest.mark.parametrize('scenario', ['baseline', 'optimal'])
def test_continuous_is_fourth_order_from_a_smooth_start(scenario):
    # x0 with x''(0+) = 0: no low-order derivative jump at t = 0 to propagate.
    plant, ctrl = load_scenario(scenario)
    orders = observed_orders(_errors(plant, ctrl, x0=consistent_x0(plant, ctrl)))
    assert np.all((orders > 3.7) & (orders < 4.3)), orders


@pytest.mark.parametrize('scenario', ['baseline', 'optimal'])
def test_continuous_is_fourth_order_with_delays_on_the_step_grid(scenario):
    # Default history (static equilibrium): x'' jumps at t = 0. Delays that are multiples of
    # every dt put that jump's propagations (t = tau, 2 tau, ...) on step boundaries.
    plant, ctrl = load_scenario(scenario)
    T = plant.period
    ctrl = with_updates(ctrl, tau_d_T=round(ctrl.tau_d(plant) / 0.04) * 0.04 / T,
                        tau_v_T=round(ctrl.tau_v(plant) / 0.04) * 0.04 / T)
    orders = observed_orders(_errors(plant, ctrl))
    assert np.all((orders > 3.7) & (orders < 4.3)), orders


@pytest.mark.parametrize('scenario', ['baseline', 'optimal'])
def test_continuous_is_fourth_order_with_the_study_delays(scenario):
    plant, ctrl = load_scenario(scenario)
    orders = observed_orders(_errors(plant, ctrl))
    assert np.all((orders > 3.6) & (orders < 4.4)), orders


@pytest.mark.parametrize('scenario', ['baseline', 'optimal'])
def test_sampled_is_first_order_model_of_the_continuous_law(scenario):
    plant, ctrl = load_scenario(scenario)
    errors = _errors(plant, ctrl, control='sampled', ref_control='continuous')
    orders = observed_orders(errors)
    assert np.all((orders > 0.9) & (orders < 1.1)), orders


@pytest.mark.parametrize('scenario, updates', [
    ('baseline', {}), ('optimal', {}), ('automotive', {}),
    ('optimal', {'u_max': 0.05}),                   # saturation active most of the time
    ('baseline', {'tau_d_T': 0.0}),                 # zero delay: the current state
])
def test_sampled_equals_the_python_delay_buffer_loop(scenario, updates):
    plant, ctrl = load_scenario(scenario)
    ctrl = with_updates(ctrl, **updates)
    n = round(PERIODS * plant.forcing_period / plant.dt)
    t, x, v, u = sampled_loop(plant, ctrl, n)
    r = solve(plant, ctrl, t_end=n * plant.dt, control='sampled')
    assert r.success and r.t.shape == t.shape
    assert np.max(np.abs(r.t - t)) < 1e-9
    assert np.max(np.abs(r.x - x)) < 1e-12
    assert np.max(np.abs(r.v - v)) < 1e-12
    assert np.max(np.abs(r.u[:-1] - u)) < 1e-12
    if updates.get('u_max'):
        assert np.mean(np.abs(u) >= ctrl.u_max) > 0.3
    # The same loop stepping a DDEStepper, as the controller and plant nodes do.
    plant_only = DDEStepper(plant, NO_CONTROL, control='sampled')
    _, xs, vs, us = sampled_loop(plant, ctrl, n, stepper=plant_only)
    assert np.max(np.abs(xs - x)) < 1e-12 and np.max(np.abs(vs - v)) < 1e-12
    # And a stepper running the law itself.
    own = DDEStepper(plant, ctrl, control='sampled')
    xo = np.array([own.step()[0] for _ in range(n)])
    assert np.max(np.abs(xo - x[1:])) < 1e-12


@pytest.mark.parametrize('updates', [{}, {'tau_v_T': 0.0}, {'u_max': 0.05}])
def test_continuous_stepper_equals_solve_bit_for_bit(updates):
    # solve() carries each step's end force into the next step; a stepper recomputes it.
    plant, ctrl = load_scenario('optimal')
    ctrl = with_updates(ctrl, **updates)
    n = round(5 * plant.forcing_period / plant.dt)
    r = solve(plant, ctrl, t_end=n * plant.dt)
    stepper = DDEStepper(plant, ctrl, control='continuous')
    steps = np.array([stepper.step() for _ in range(n)])
    assert r.success and np.array_equal(steps, np.column_stack([r.x[1:], r.v[1:]]))


@pytest.mark.parametrize('scenario', ['baseline', 'optimal'])
def test_continuous_matches_jitcdde_over_200_periods(jitcdde_module, scenario):
    plant, ctrl = load_scenario(scenario)
    r = solve(plant, ctrl, periods=200)
    ref = JitcddeReference(jitcdde_module, plant, ctrl, rtol=1e-10, atol=1e-10)
    k = np.arange(math.ceil(ref.t / plant.dt), r.t.size, 25)
    x_ref, v_ref = ref.states(k * plant.dt)
    assert np.max(np.abs(r.x[k] - x_ref)) < 1e-6
    assert np.max(np.abs(r.v[k] - v_ref)) < 1e-6
    assert np.ptp(r.x[-1000:]) > 0.5                 # a real oscillation was compared


def test_zero_delays_reduce_to_an_ode():
    # tau_d = tau_v = 0: x'' + (eta - g2) x' + g(x) (1 + kf c) = f0 + f c + g1 x.
    plant = PlantParams(sigma=0.05)
    ctrl = with_updates(load_scenario('optimal')[1], tau_d_T=0.0, tau_v_T=0.0)
    r = solve(plant, ctrl, periods=20)
    w = plant.omega

    def rhs(t, s):
        x, v = s
        c = math.cos(w * t)
        return [v, plant.f0 + plant.f * c + ctrl.g1 * x + ctrl.g2 * v - plant.eta * v
                - (1.0 + plant.kf * c) * (plant.d1 * x + plant.d2 * x ** 3)]

    sol = solve_ivp(rhs, (0.0, r.t[-1]), [plant.static_x, 0.0], method='DOP853', rtol=1e-12,
                    atol=1e-12, t_eval=r.t[::50])
    assert np.max(np.abs(r.x[::50] - sol.y[0])) < 1e-8


def _soft_plant():
    return PlantParams(d2=-0.5, f=1.0)          # softening spring, forced out of its well


def test_divergence_stops_with_finite_arrays():
    plant = _soft_plant()
    r = solve(plant, NO_CONTROL, periods=20)
    assert r.status == 'diverged' and not r.success
    assert 'diverged' in r.message and 'x_limit' in r.message
    assert r.t.size < round(20 * plant.forcing_period / plant.dt) + 1
    for a in (r.t, r.x, r.v, r.u):
        assert a.shape == r.t.shape and np.all(np.isfinite(a))
    assert np.max(np.abs(r.x)) <= plant.x_limit


def test_stepper_raises_after_divergence():
    stepper = DDEStepper(_soft_plant(), NO_CONTROL)
    for _ in range(100000):
        stepper.step()
        if stepper.status != 'running':
            break
    assert stepper.status == 'diverged'
    assert 'diverged' in stepper.message
    assert math.isfinite(stepper.x) and abs(stepper.x) <= stepper.plant.x_limit
    with pytest.raises(RuntimeError, match='diverged'):
        stepper.step()
    stepper.reset()                             # a reset starts over
    stepper.step()
    assert stepper.status == 'running' and stepper.k == 1


def test_bad_arguments_raise_value_error():
    plant, ctrl = load_scenario('baseline')
    with pytest.raises(ValueError, match='control must be one of'):
        solve(plant, ctrl, periods=1, control='digital')
    with pytest.raises(ValueError, match='exactly one of'):
        solve(plant, ctrl)
    with pytest.raises(ValueError, match='exactly one of'):
        solve(plant, ctrl, t_end=1.0, periods=1)
    with pytest.raises(ValueError, match='positive'):
        solve(plant, ctrl, t_end=-1.0)
    with pytest.raises(ValueError, match='eta'):
        solve(with_updates(plant, eta=math.nan), ctrl, periods=1)
    with pytest.raises(ValueError, match='tau_v_T'):
        solve(plant, with_updates(ctrl, tau_v_T=2.0), periods=1)
    with pytest.raises(ValueError, match='sampled'):
        DDEStepper(plant, ctrl, control='continuous').step(0.1)
    stepper = DDEStepper(plant, ctrl)
    with pytest.raises(ValueError, match='fixed'):
        stepper.set_params(plant=with_updates(plant, dt=0.02))
    with pytest.raises(ValueError, match='g1'):
        stepper.set_params(ctrl=with_updates(ctrl, g1=math.inf))
