"""``gear-ros chains`` as a user runs it: figures, JSON consistent with the library, errors."""
import json

from gear_ros.core import load_scenario
from gear_ros.loop.offline import mean_ci, monte_carlo
from gear_ros.loop.presets import preset
import numpy as np
from support import gear_ros


def test_chains_writes_figures_and_json_matching_monte_carlo(tmp_path):
    proc = gear_ros('chains', '--out', tmp_path, '--seeds', 2, '--periods', 25, '--mc-seeds', 3,
                    '--mc-periods', 25, '--steady-periods', 5, timeout=900)
    for stem in ('reduction_vs_noise', 'reduction_vs_bandwidth', 'best_tau_d_vs_delay',
                 'monte_carlo'):
        assert (tmp_path / f'{stem}.png').stat().st_size > 10_000
    result = json.loads((tmp_path / 'chains.json').read_text())
    plant, ctrl = load_scenario('baseline')
    amps = monte_carlo(plant, ctrl, *preset('lab'), seeds=3, periods=25, steady_periods=5)
    lab = result['monte_carlo']['lab']
    np.testing.assert_array_equal(lab['amplitude'], amps)
    assert (lab['mean'], lab['ci95']) == mean_ci(amps)
    assert result['delay']['best_tau_d_T'][0] in result['delay']['tau_d_T']
    assert 'lab: A = ' in proc.stdout


def test_chains_bad_input_is_one_line_exit_2(tmp_path):
    proc = gear_ros('chains', '--out', tmp_path, '--periods', 5, '--steady-periods', 20,
                    check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().count('\n') == 0 and 'steady-periods' in proc.stderr
    proc = gear_ros('chains', '--out', tmp_path, '--set', 'g9=1', check=False)
    assert proc.returncode == 2 and 'unknown parameter' in proc.stderr
