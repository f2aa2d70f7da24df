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
