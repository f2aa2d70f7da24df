"""
The tuner core: cost windows, safety, rate limits, rollback, apply policy, the model optimum.

Most tests feed synthetic measurements (a sine of chosen amplitude at the forcing period), so
each rule is checked exactly without a plant; the model optimum is checked against a
brute-force grid of the same offline model, and the offline loop run for determinism.
"""
from dataclasses import replace
import math

from gear_ros.core.params import ControllerParams, PlantParams
from gear_ros.core.stability import equilibrium_stability
from gear_ros.loop.tune_offline import run_tuning
from gear_ros.loop.tuner import (Model, setting_of, TUNED, Tuner, TunerParams, validate_tuner,
                                 with_setting)
import numpy as np
import pytest

PLANT = PlantParams()
POOR = (-0.2, 0.2, 0.05, 0.05)          # the study's "poor" setting: unstable equilibrium


def sine(tuner, amplitude, periods, plant=PLANT, t0=None):
    """Feed ``periods`` forcing periods of ``amplitude * sin(w t)``; return the decisions."""
    n = int(round(periods * plant.forcing_period / plant.dt))
    start = tuner._t_fed if hasattr(tuner, '_t_fed') else 0
    k = np.arange(start, start + n)
    tuner._t_fed = start + n
    t = k * plant.dt
    return tuner.feed(t, 0.5 + amplitude * np.sin(plant.omega * t), plant)


class FixedTarget(Tuner):
    """The model method with a given target instead of the optimiser."""

    target = np.array(POOR)

    def optimise(self, plant):
        return self.target


def test_window_cost_is_the_half_peak_to_peak_or_the_rms():
    for cost, expected in (('amplitude', 0.3), ('rms', 0.3 / math.sqrt(2))):
        tuner = Tuner(TunerParams(cost=cost, active=False, settle_periods=0), ControllerParams())
        params = replace(tuner.params, active=True, apply='log')
        tuner.set_params(params)
        tuner.optimise = lambda plant: setting_of(tuner.ctrl)
        sine(tuner, 0.3, 9)
        assert tuner.cost == pytest.approx(expected, rel=2e-3)


def test_unsafe_settings_are_never_applied():
    params = TunerParams(g1_min=-0.3, g2_max=0.3, rate_g1=1.0, rate_g2=1.0, rate_tau_d_T=1.0,
                         rate_tau_v_T=1.0, settle_periods=0, window_periods=1)
    tuner = FixedTarget(params, ControllerParams())
    assert not equilibrium_stability(PLANT, with_setting(tuner.ctrl, POOR)).stable
    decisions = sine(tuner, 0.3, 20)
    assert decisions, 'the tuner moved toward the target'
    for d in decisions:
        res = equilibrium_stability(PLANT, with_setting(ControllerParams(), d.setting))
        assert res.stable and res.spectrum.abscissa <= -params.min_margin
    assert tuner.stats['unsafe_rejected'] > 0


def test_rate_limits_bound_every_step():
    params = TunerParams(settle_periods=0, window_periods=2, rate_g1=0.01, rate_g2=0.02,
                         rate_tau_d_T=0.005, rate_tau_v_T=0.03)
    tuner = FixedTarget(params, ControllerParams())
    tuner.target = np.array([0.3, -0.3, 0.3, 0.5])
    prev = setting_of(ControllerParams())
    decisions = sine(tuner, 0.3, 20)
    assert len(decisions) == 9           # a period closes with the first sample after it
    for d in decisions:
        step = np.abs(np.array(d.setting) - prev)
        assert np.all(step <= params.rates() * params.window_periods + 1e-12)
        prev = np.array(d.setting)
    assert np.allclose(np.abs(np.array(decisions[0].setting) - setting_of(ControllerParams())),
                       params.rates() * 2)


def test_rollback_to_the_last_good_setting_when_the_cost_jumps():
    """The load changes: the cost grows 1.6x, far beyond what the model predicts (< 1.07)."""
    params = TunerParams(settle_periods=0, window_periods=2, rollback_factor=1.5)
    tuner = FixedTarget(params, ControllerParams())
    tuner.target = np.array([0.3, -0.3, 0.3, 0.5])
    sine(tuner, 1.0, 6)
    decisions = sine(tuner, 1.6, 4)
    assert [d.reason for d in decisions] == ['model', 'rollback']
    i = next(i for i, w in enumerate(tuner.history) if w['events'] == ['rollback'])
    assert tuner.history[i]['cost'] == pytest.approx(1.6, rel=1e-3)
    # back to the setting of the last window that passed (not the one in force)
    assert decisions[1].setting == tuner.history[i - 1]['setting']
    assert decisions[1].setting != tuner.history[i]['setting']
    assert tuner.ctrl == with_setting(ControllerParams(), decisions[1].setting)
    assert tuner.stats['rollbacks'] == 1
    # 1.4x is below the factor: no rollback
    tuner2 = FixedTarget(params, ControllerParams())
    tuner2.target = tuner.target
    sine(tuner2, 1.0, 6)
    assert all(d.reason != 'rollback' for d in sine(tuner2, 1.4, 4))


class Predicts:
    """A model that predicts a steady amplitude of 2 for every setting."""

    evaluations = 0

    def costs(self, plant, ctrls, cost='amplitude'):
        return np.full(len(ctrls), 2.0)


def test_a_rise_the_model_predicted_is_no_reason_to_roll_back():
    """Crossing from one basin to another: the model expects the worse window, ES does not."""
    params = TunerParams(settle_periods=0, window_periods=2, rollback_factor=1.5)
    tuner = FixedTarget(params, ControllerParams(), model=Predicts())
    tuner.target = np.array([0.3, -0.3, 0.3, 0.5])
    sine(tuner, 1.0, 6)
    decisions = sine(tuner, 1.6, 4)
    assert 'rollback' not in [d.reason for d in decisions] and tuner.stats['rollbacks'] == 0
    assert any(w['events'] == ['expected_rise'] for w in tuner.history)


def test_log_policy_decides_but_applies_nothing():
    tuner = FixedTarget(TunerParams(apply='log', settle_periods=0, window_periods=2),
                        ControllerParams())
    tuner.target = np.array([0.3, -0.3, 0.3, 0.5])
    decisions = sine(tuner, 0.3, 10)
    assert decisions and tuner.ctrl == ControllerParams() and tuner.stats['applied'] == 0


def test_bad_tuner_parameters_are_rejected():
    assert validate_tuner(TunerParams(g1_min=0.5, g1_max=0.1))
    assert validate_tuner(TunerParams(method='pid'))
    with pytest.raises(ValueError, match='window_periods'):
        Tuner(TunerParams(window_periods=0), ControllerParams())


def test_model_optimum_matches_a_brute_force_grid():
    """Delays free, gains fixed: the optimiser against a 9 x 9 grid of the same model."""
    params = TunerParams(g1_min=0.2, g1_max=0.2 + 1e-9, g2_min=-0.2, g2_max=-0.2 + 1e-9,
                         model_evals=40)
    tuner = Tuner(params, ControllerParams(g1=0.2, g2=-0.2))
    theta = tuner.optimise(PLANT)
    best = tuner.model_cost(PLANT, [theta])[0]
    grid = [(0.2, -0.2, d, v) for d in np.linspace(0.05, 0.5, 9)
            for v in np.linspace(0.05, 0.75, 9)]
    costs = Model().costs(PLANT, [with_setting(ControllerParams(), g) for g in grid])
    safe = [tuner.safety.safe(PLANT, with_setting(ControllerParams(), g)) for g in grid]
    grid_best = np.min(np.where(safe, costs, np.inf))
    assert best <= 1.02 * grid_best
    assert best < 0.6 * Model().costs(PLANT, [ControllerParams()])[0]


def test_offline_run_is_deterministic_and_lowers_the_amplitude():
    params = TunerParams(model_evals=30, window_periods=3, settle_periods=2, rate_g1=0.05,
                         rate_g2=0.05, rate_tau_d_T=0.05, rate_tau_v_T=0.05)
    runs = [run_tuning(PLANT, ControllerParams(), params, periods=20) for _ in range(2)]
    assert runs[0]['windows'] == runs[1]['windows']
    assert runs[0]['applied'] == runs[1]['applied']
    costs = [w['cost'] for w in runs[0]['windows']]
    assert costs[-1] < 0.5 * costs[0]
    assert all(a['abscissa'] <= -TunerParams().min_margin for a in runs[0]['applied'])
    assert set(runs[0]['final']) == set(TUNED)


def test_extremum_seeking_descends_with_its_dither_and_stays_safe():
    """ES alone (no model) from the baseline gains at resonance, over the offline loop."""
    params = TunerParams(method='es')
    r = run_tuning(PLANT, ControllerParams(), params, periods=150)
    costs = [w['cost'] for w in r['windows']]
    assert len(costs) == 149 and len(r['applied']) > 100
    baseline = Model().costs(PLANT, [ControllerParams()])[0]     # steady, no tuning: 0.92
    assert np.median(costs[-20:]) < 0.4 * baseline
    assert np.median(costs[-20:]) < 0.8 * np.median(costs[50:70])
    assert all(a['abscissa'] <= -params.min_margin for a in r['applied'])
    # the applied settings carry the dither: g1 oscillates at its period about its estimate
    g1 = np.array([a['setting']['g1'] for a in r['applied']])
    assert np.ptp(g1[-20:]) > 0.0


def blocks(tuner, amplitudes, plant=PLANT):
    """Feed one tuner period (924 samples at dt 0.01) per amplitude; return the decisions."""
    n = int(math.ceil(plant.forcing_period / plant.dt - 1e-7))
    start = getattr(tuner, '_t_fed', 0)
    k = np.arange(start, start + n * len(amplitudes) + 1)
    tuner._t_fed = k[-1]
    amp = np.repeat(np.asarray(amplitudes, float), n)
    amp = np.append(amp, amp[-1])
    t = k * plant.dt
    return tuner.feed(t, 0.5 + amp * np.sin(plant.omega * t), plant)


TRANSIENT = [1.0, 0.7, 0.5, 0.4, 0.35, 0.33, 0.325, 0.324, 0.324, 0.324, 0.324, 0.324]


def expected_transient(tuner, settle, tol, cap):
    """Return the periods the rule discards for TRANSIENT: fixed, then the geometric tail."""
    q = math.exp(tuner.safety.abscissa(PLANT, tuner.ctrl) * PLANT.forcing_period)
    k = settle
    while tol > 0 and k < cap and (k < 2 or np.ptp(TRANSIENT[k - 2:k + 1]) * q / (1 - q) >
                                   tol * TRANSIENT[k]):
        k += 1
    return k


@pytest.mark.parametrize('tol, cap', [(0.02, 40), (0.0, 40), (0.02, 4), (0.1, 40)])
def test_windows_wait_until_the_transient_of_a_change_is_over(tol, cap):
    """After a change: settle_periods periods, then while the estimated tail is too big."""
    params = TunerParams(apply='log', settle_periods=2, settle_tol=tol, settle_max_periods=cap,
                         window_periods=2)
    tuner = FixedTarget(params, ControllerParams())
    tuner.target = setting_of(tuner.ctrl)
    tuner.set_ctrl(tuner.ctrl)                      # a change from outside: settle
    blocks(tuner, TRANSIENT + [0.324] * 4)
    discarded = expected_transient(tuner, 2, tol, cap)
    assert discarded == {0.0: 2, 4: 4}.get(tol or cap, discarded)
    assert tuner.stats['transient_periods'] == discarded
    first = tuner.history[0]['cost']
    assert first == pytest.approx(max(TRANSIENT[discarded:discarded + 2]), rel=1e-4)


def test_two_equal_periods_inside_a_beating_transient_do_not_end_it():
    """A transient that beats with the forcing: 0.131, 0.131 in a row, then 0.150 again."""
    params = TunerParams(apply='log', settle_periods=2, window_periods=2)
    tuner = FixedTarget(params, ControllerParams())
    tuner.target = setting_of(tuner.ctrl)
    tuner.set_ctrl(tuner.ctrl)
    beating = [0.196, 0.157, 0.109, 0.170, 0.131, 0.131, 0.150, 0.129, 0.137, 0.1402, 0.1401,
               0.1400, 0.1400, 0.1400]
    blocks(tuner, beating + [0.14] * 4)
    assert tuner.stats['transient_periods'] >= 9        # not 5 (the two equal periods)
    assert tuner.history[0]['cost'] == pytest.approx(0.1402, rel=1e-3)


def test_a_setting_near_the_stability_boundary_waits_longer():
    """The same transient after a slowly decaying setting: more periods are discarded."""
    params = TunerParams(apply='log', settle_periods=2, window_periods=2)
    fast_ctrl = ControllerParams()
    slow_ctrl = ControllerParams(g1=0.3, g2=-0.3, tau_d_T=0.5, tau_v_T=0.113)
    counts = []
    for ctrl in (fast_ctrl, slow_ctrl):
        tuner = FixedTarget(params, ctrl)
        tuner.target = setting_of(ctrl)
        tuner.set_ctrl(ctrl)
        blocks(tuner, TRANSIENT + [0.324] * 4)
        counts.append(tuner.stats['transient_periods'])
        assert counts[-1] == expected_transient(tuner, 2, params.settle_tol, 40)
    slow = Tuner(params, slow_ctrl).safety.abscissa(PLANT, slow_ctrl)
    fast = Tuner(params, fast_ctrl).safety.abscissa(PLANT, fast_ctrl)
    assert slow > fast and counts[1] > counts[0]


@pytest.mark.parametrize('method', ['model', 'bo'])
def test_the_model_methods_settle_after_every_applied_setting(method):
    from gear_ros.loop.tuner import SearchResult
    params = TunerParams(method=method, settle_periods=3, settle_tol=0.0, window_periods=1)
    tuner = Tuner(params, ControllerParams())
    tuner.deferred = True
    blocks(tuner, [0.3, 0.3])
    assert tuner.request is not None
    d = tuner.complete(SearchResult((0.1, -0.05, 0.2, 0.2), 0.1, False, 1))
    assert d is not None and tuner.ctrl != ControllerParams()
    blocks(tuner, [0.3] * 3)
    assert tuner.stats['transient_periods'] == 3 and tuner.request is None


def lookahead_requests(sigmas, lookahead=True):
    """Return (windows, requests) of a deferred model tuner fed one period per sigma."""
    from gear_ros.loop.tuner import SearchResult
    params = TunerParams(settle_periods=0, window_periods=1, model_retune=0.0,
                         model_lookahead=lookahead, apply='log')
    tuner = Tuner(params, ControllerParams())
    tuner.deferred = True
    requests, t = [], 0.0
    for s in sigmas + [sigmas[-1]]:
        plant = replace(PLANT, sigma=s)
        n = int(math.ceil(plant.forcing_period / plant.dt - 1e-7))
        ts = t + plant.dt * np.arange(n)
        t = ts[-1] + plant.dt
        xs = 0.5 + 0.3 * np.sin(plant.omega * ts)
        while ts.size:
            tuner.feed(ts, xs, plant)
            ts, xs = ts[tuner.consumed:], xs[tuner.consumed:]
            if tuner.request is not None:
                requests.append(tuner.request)
                tuner.complete(SearchResult(tuple(setting_of(tuner.ctrl)), 0.1, False, 1))
    return tuner.history, requests


def test_the_model_optimises_ahead_along_a_ramp_but_not_across_a_step():
    ramp = [-0.1 + 0.01 * i for i in range(6)]
    windows, requests = lookahead_requests(ramp)
    assert len(requests) == len(windows) == 6
    ahead_of = 0
    for i, (w, req) in enumerate(zip(windows, requests)):
        if i < 2:
            assert req.plant.sigma == w['op'][0]          # no drift known yet
            continue
        drift = (w['op'][0] - windows[i - 1]['op'][0]) / (w['t'] - windows[i - 1]['t'])
        ahead = 0.5 * replace(PLANT, sigma=w['op'][0]).forcing_period
        assert req.plant.sigma == pytest.approx(w['op'][0] + drift * ahead, rel=1e-12)
        ahead_of += req.plant.sigma > w['op'][0] + 1e-6
    assert ahead_of >= 3
    plain_windows, plain = lookahead_requests(ramp, lookahead=False)
    # without lookahead (or across a step) a search is for the measured point itself; a
    # window at the point of the one before needs none
    assert [r.plant.sigma for r in plain] == [w['op'][0] for w in plain_windows][:len(plain)]
    step = [0.0, 0.0, 0.0, 0.05, 0.05, 0.05]
    _, requests = lookahead_requests(step)
    assert [r.plant.sigma for r in requests] == [0.0, 0.05]


def test_the_chain_model_brings_the_chain_aware_safety_test():
    from gear_ros.loop.chain_stability import abscissa
    from gear_ros.loop.presets import preset
    sensor, actuator, _ = preset('lab')
    ctrl = ControllerParams(g1=0.3, g2=-0.26, tau_d_T=0.05, tau_v_T=0.75)
    lab = Tuner(TunerParams(), ControllerParams(), model='lab')
    assert lab.model.spec == 'lab' and lab.model.chains[0] == sensor
    chain = abscissa(PLANT, ctrl, sensor, actuator)
    assert lab.safety.abscissa(PLANT, ctrl) == pytest.approx(chain, rel=1e-9)
    plain = Tuner(TunerParams(), ControllerParams()).safety.abscissa(PLANT, ctrl)
    assert abs(plain - chain) > 0.05           # the chains move the rightmost root
    with pytest.raises(ValueError, match='unknown chain preset'):
        Tuner(TunerParams(), ControllerParams(), model='rig9')


def test_with_a_schedule_the_model_plans_along_ramps_but_not_into_a_step():
    from gear_ros.loop.profiles import parse_profile
    profile = parse_profile({'segments': [
        {'duration': 100.0, 'sigma': 0.1}, {'duration': 50.0},
        {'duration': 50.0, 'f': 0.3, 'shape': 'step'}]}, 'p', PLANT)
    assert profile.plant_ahead(PLANT, 10.0, 30.0).sigma == pytest.approx(0.03)
    assert profile.plant_ahead(PLANT, 90.0, 120.0).sigma == pytest.approx(0.1)  # ramp ended
    before = profile.plant_ahead(PLANT, 120.0, 170.0)
    assert before.f == PLANT.f and before.sigma == pytest.approx(0.1)          # not the step
    assert profile.plant_ahead(PLANT, 160.0, 170.0).f == 0.3                   # after it
    params = TunerParams(settle_periods=0, window_periods=1, model_retune=0.0, apply='log')
    tuner = Tuner(params, ControllerParams())
    tuner.schedule = lambda now, then: profile.plant_ahead(PLANT, now, then)
    tuner._ops = [(10.0, (0.01, PLANT.f0, PLANT.f, PLANT.kf))]
    got = tuner._expected_plant(replace(PLANT, sigma=0.01))
    ahead = 0.5 * replace(PLANT, sigma=0.01).forcing_period
    assert got.sigma == pytest.approx(0.1 * (10.0 + ahead) / 100.0, rel=1e-12)
