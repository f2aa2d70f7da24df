"""
Operating profiles: parsing, values over time, the continuous forcing phase, the plant loop.

The continuous-phase speed ramp is checked against an independent solution: scipy's DOP853 on
the open-loop ODE with the forcing phase integrated in closed form,
``theta(t) = w_a t + (w_b - w_a) t^2 / (2 D)`` over a ramp of length ``D``.
"""
import math

from gear_ros.core import DDEStepper, NO_CONTROL, solve
from gear_ros.core.params import ControllerParams, PlantParams, PlantTiming
from gear_ros.loop.inprocess import InProcessLoop
from gear_ros.loop.profiles import (load_profile, MAX_SEGMENTS, parse_profile, profile_dir,
                                    ProfilePlayer)
import numpy as np
import pytest
from scipy.integrate import solve_ivp

LOCKSTEP = PlantTiming(mode='lockstep', wait_for_subscribers=0)


def ramp(sigma_a, sigma_b, duration, hold=0.0):
    segments = [{'duration': hold}] if hold else []
    return parse_profile({'start': {'sigma': sigma_a},
                          'segments': segments + [{'duration': duration, 'sigma': sigma_b}]})


def test_presets_load_and_span_resonance():
    names = sorted(p.stem for p in profile_dir().glob('*.yaml'))
    assert {'run_up', 'load_step'} <= set(names)
    run_up = load_profile('run_up')
    base = PlantParams()
    assert run_up.values_at(base, 0.0)['sigma'] == -0.3
    assert run_up.values_at(base, run_up.duration)['sigma'] == pytest.approx(0.3)
    step = load_profile('load_step')
    assert step.values_at(base, 599.0)['f'] == 0.2
    assert step.values_at(base, 600.5)['f'] == 0.4
    assert step.values_at(base, 1200.5)['f0'] == 0.215


@pytest.mark.parametrize('data, message', [
    ([], 'expected a mapping'),
    ({'segments': []}, 'non-empty list'),
    ({'segments': [{'sigma': 0.1}]}, 'duration is missing'),
    ({'segments': [{'duration': -1.0}]}, 'duration must be > 0'),
    ({'segments': [{'duration': float('inf')}]}, 'must be finite'),
    ({'segments': [{'duration': 1.0, 'eta': 0.1}]}, 'unknown key(s) eta'),
    ({'segments': [{'duration': 1.0, 'sigma': 'fast'}]}, 'must be a number'),
    ({'segments': [{'duration': 1.0, 'shape': 'sine'}]}, 'shape must be one of'),
    ({'segments': [{'duration': 1.0, 'sigma': 0.9}]}, 'sigma=0.9 is outside'),
    ({'segments': [{'duration': 1.0, 'kf': 1.5}]}, 'kf=1.5 is outside'),
    ({'segments': [{'duration': 1.0}] * (MAX_SEGMENTS + 1)}, 'at most'),
    ({'segments': [{'duration': 2e7}]}, 'lasts'),
    ({'segments': [{'duration': 1.0}], 'speed': 1}, 'unknown key(s) speed'),
])
def test_bad_profiles_give_one_line_errors(data, message):
    with pytest.raises(ValueError) as err:
        parse_profile(data, 'p')
    assert message in str(err.value) and '\n' not in str(err.value)


def test_values_ramp_linearly_and_step_at_the_segment_start():
    p = parse_profile({'segments': [
        {'duration': 10.0, 'sigma': 0.2},
        {'duration': 5.0, 'f': 0.5, 'shape': 'step'},
        {'duration': 5.0, 'f0': 0.0}]})
    base = PlantParams()
    assert p.values_at(base, 5.0)['sigma'] == pytest.approx(0.1)
    assert p.values_at(base, 10.0)['f'] == 0.2
    assert p.values_at(base, 10.001)['f'] == 0.5
    assert p.values_at(base, 17.5)['f0'] == pytest.approx(0.1075)
    assert p.values_at(base, 100.0) == {'sigma': 0.2, 'f0': 0.0, 'f': 0.5}
    player = ProfilePlayer(p, base)
    # the step holds the values of its midpoint (k + 1/2) dt
    assert player.values_for_step(499)['sigma'] == pytest.approx(0.2 * 499.5 / 1000.0)
    assert player.values_for_step(999)['f'] == 0.2 and player.values_for_step(1000)['f'] == 0.5
    assert player.plant_for_step(1001) is not None and player.plant_for_step(1001) is None


def _ode_reference(plant, sigma_a, sigma_b, duration, t_end):
    """Open-loop ODE with the phase integrated exactly over the ramp (then a constant w)."""
    wa, wb = plant.omega0 + sigma_a, plant.omega0 + sigma_b

    def theta(t):
        if t <= duration:
            return wa * t + 0.5 * (wb - wa) * t * t / duration
        return wa * duration + 0.5 * (wb - wa) * duration + wb * (t - duration)

    def rhs(t, y):
        c = math.cos(theta(t))
        x, v = y
        return [v, -plant.eta * v - (1.0 + plant.kf * c) * (plant.d1 * x + plant.d2 * x ** 3)
                + plant.f0 + plant.f * c]

    t_eval = np.arange(int(round(t_end / plant.dt)) + 1) * plant.dt
    sol = solve_ivp(rhs, (0.0, t_eval[-1]), [plant.static_x, 0.0], method='DOP853',
                    t_eval=t_eval, rtol=1e-11, atol=1e-12, max_step=0.5)
    return sol.y[0]


def _stepped(plant, profile, n):
    player = ProfilePlayer(profile, plant)
    stepper = DDEStepper(player.plant_for_step(0), NO_CONTROL, control='sampled')
    x = [stepper.x]
    for k in range(n):
        new = player.plant_for_step(k)
        if new is not None:
            stepper.set_params(plant=new, keep_phase=True)
        stepper.step(0.0)
        x.append(stepper.x)
    return np.array(x), stepper


def test_speed_ramp_keeps_the_forcing_phase_continuous_against_an_ode_solve():
    plant = PlantParams(dt=0.02)
    duration, t_end = 400.0, 480.0
    profile = ramp(-0.3, 0.3, duration)
    n = int(round(t_end / plant.dt))
    x, stepper = _stepped(plant, profile, n)
    ref = _ode_reference(plant, -0.3, 0.3, duration, t_end)
    assert np.max(np.abs(x - ref)) < 1e-6
    # the phase the stepper reports is the integral of w
    wa, wb = plant.omega0 - 0.3, plant.omega0 + 0.3
    total = 0.5 * (wa + wb) * duration + wb * (t_end - duration)
    assert stepper.phase == pytest.approx(math.remainder(total, 2 * math.pi), abs=1e-9)
    # w(t) t instead of the integral (the old set_params): a different run, far off
    naive = DDEStepper(plant, NO_CONTROL, control='sampled')
    player = ProfilePlayer(profile, plant)
    xn = [naive.x]
    for k in range(n):
        new = player.plant_for_step(k)
        if new is not None:
            naive.set_params(plant=new)
        naive.step(0.0)
        xn.append(naive.x)
    assert np.max(np.abs(np.array(xn) - ref)) > 0.1


def test_constant_sigma_change_without_keep_phase_is_unchanged():
    """set_params without keep_phase keeps phi = 0: the phase w t (the old behaviour)."""
    plant = PlantParams()
    s = DDEStepper(plant, NO_CONTROL, control='sampled')
    for _ in range(100):
        s.step(0.0)
    s.set_params(plant=PlantParams(sigma=0.1))
    assert s.phi == 0.0
    s.set_params(plant=PlantParams(sigma=0.2), keep_phase=True)
    assert s.phi == pytest.approx(math.remainder(-0.1 * 100 * plant.dt, 2 * math.pi))


def test_plant_loop_plays_the_profile_and_reports_it():
    plant, ctrl = PlantParams(dt=0.02), ControllerParams()
    profile = parse_profile({'name': 'mix', 'start': {'sigma': -0.1}, 'segments': [
        {'duration': 20.0, 'sigma': 0.1}, {'duration': 20.0, 'f': 0.4, 'shape': 'step'}]})
    loop = InProcessLoop(plant, ctrl, LOCKSTEP, profile=profile)
    loop.run_lockstep(500)
    k = loop.plant.k            # lockstep takes every step whose command is there
    assert k >= 500 and loop.plant.plant.sigma == pytest.approx(-0.1 + 0.2 * (k + 0.5) / 1000)
    loop.run_lockstep(1000)
    values = loop.plant.diagnostics()[2]
    assert values['f'] == 0.4 and values['sigma'] == pytest.approx(0.1)
    assert values['profile'] == 'mix' and values['profile_segment'] == 1
    # a parameter change keeps playing the profile on the new base
    loop.plant.set_params(plant=PlantParams(dt=0.02, eta=0.2))
    loop.run_lockstep(1)
    assert loop.plant.plant.eta == 0.2 and loop.plant.plant.f == 0.4


def test_a_profile_that_sets_nothing_new_leaves_the_run_bit_for_bit():
    plant, ctrl = PlantParams(dt=0.02), ControllerParams()
    same = parse_profile({'segments': [{'duration': 5.0, 'sigma': 0.0, 'f': 0.2}]})
    runs = []
    for profile in (None, same):
        loop = InProcessLoop(plant, ctrl, LOCKSTEP, profile=profile)
        loop.run_lockstep(800)
        runs.append(loop.trajectory())
    ref = solve(plant, ctrl, t_end=800 * plant.dt, control='sampled')
    for k, x, v, u in runs:
        assert np.array_equal(x[:801], ref.x) and np.array_equal(v[:801], ref.v)


def test_a_reset_restarts_the_profile():
    plant, ctrl = PlantParams(dt=0.02), ControllerParams()
    loop = InProcessLoop(plant, ctrl, LOCKSTEP, profile=ramp(-0.2, 0.2, 10.0))
    loop.run_lockstep(200)
    k = loop.plant.k
    assert k < 500 and loop.plant.plant.sigma == pytest.approx(-0.2 + 0.4 * (k + 0.5) / 500)
    loop.plant.request_reset()
    loop.plant.boundary()
    assert loop.plant.k == 0 and loop.plant.plant.sigma == pytest.approx(-0.2 + 0.4 * 0.5 / 500)
