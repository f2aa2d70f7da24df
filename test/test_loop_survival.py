"""The realistic-loop claim: reductions measured through the chains, checked another way."""
from gear_ros.core.dde import solve
from gear_ros.core.params import NO_CONTROL
from gear_ros.core.scenarios import load_scenario
from gear_ros.core.sweep import steady_amplitude
from gear_ros.loop import survival
from gear_ros.loop.offline import solve_loop
from gear_ros.loop.presets import preset
import numpy as np
import pytest
from scipy import stats

PERIODS, STEADY, SEEDS = 60, 10, 3


@pytest.fixture(scope='module')
def measured():
    return survival.measure(scenarios=('optimal',), seeds=SEEDS, periods=PERIODS,
                            steady_periods=STEADY)


def _amp(plant, run):
    return steady_amplitude(run.t, run.x, plant.forcing_period, STEADY)[0]


def test_ideal_loop_reduction_is_the_sampled_delay_equation(measured):
    plant, ctrl = load_scenario('optimal')
    a_open = _amp(plant, solve(plant, NO_CONTROL, periods=PERIODS, control='sampled'))
    a_ctrl = _amp(plant, solve(plant, ctrl, periods=PERIODS, control='sampled'))
    ideal = measured['scenarios']['optimal']['ideal']
    assert ideal['mean'] == pytest.approx(100 * (1 - a_ctrl / a_open), abs=1e-9)
    assert ideal['seeds'] == 1 and np.isnan(ideal['ci95'])


def test_lab_reduction_is_the_mean_of_paired_seeds_with_a_t_interval(measured):
    plant, ctrl = load_scenario('optimal')
    chains = preset('lab')
    red = [100 * (1 - _amp(plant, solve_loop(plant, ctrl, *chains, periods=PERIODS, seed=s))
                  / _amp(plant, solve_loop(plant, NO_CONTROL, *chains, periods=PERIODS, seed=s)))
           for s in range(SEEDS)]
    lab = measured['scenarios']['optimal']['lab']
    assert lab['mean'] == pytest.approx(np.mean(red), abs=1e-9)
    half = stats.t.ppf(0.975, SEEDS - 1) * np.std(red, ddof=1) / np.sqrt(SEEDS)
    assert lab['ci95'] == pytest.approx(half, rel=1e-9)
    assert lab['diverged'] == 0 and lab['seeds'] == SEEDS


def test_the_claim_text_carries_the_measured_numbers(measured):
    claim = survival.compose(measured)
    r = measured['scenarios']['optimal']
    assert f'ideal {r["ideal"]["mean"]:.1f} %' in claim.numeric
    assert f'lab {r["lab"]["mean"]:.1f} +- {r["lab"]["ci95"]:.1f} %' in claim.numeric
    assert f'{SEEDS} seeds, {PERIODS} forcing periods' in claim.numeric


def test_one_seed_is_refused():
    with pytest.raises(ValueError, match='seeds must be at least 2'):
        survival.measure(seeds=1)
