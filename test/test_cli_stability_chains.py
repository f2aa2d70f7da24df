"""``gear-ros stability --chains``: roots and margins with the chains' linear parts."""
import json

from gear_ros.core import load_scenario
from gear_ros.loop import presets
from gear_ros.loop.chain_stability import chain_stability
import numpy as np
import pytest
from test_cli_stability import gear_ros


def test_point_with_a_preset_reports_both_analyses():
    out = json.loads(gear_ros('stability', '--scenario', 'optimal', '--chains', 'degraded',
                              '--json').stdout)
    plant, ctrl = load_scenario('optimal')
    sensor, actuator, _ = presets.preset('degraded')
    _, sp = chain_stability(plant, ctrl, sensor, actuator)
    ch = out['chains']
    assert ch['name'] == 'degraded' and len(ch['states']) == 5
    lam = complex(ch['roots'][0]['re'], ch['roots'][0]['im'])
    assert abs(lam - sp.rightmost) < 1e-10
    assert ch['stable'] == sp.stable and out['stable'] is True
    # The boundary along g1 moves; at the reported value the chains' abscissa is 0.
    assert ch['margins']['g1']['above'] != pytest.approx(out['margins']['g1']['above'])


def test_params_file_of_ideal_chains_changes_nothing(tmp_path):
    path = tmp_path / 'ideal.yaml'
    path.write_text(presets.yaml_fragment('ideal'))
    out = json.loads(gear_ros('stability', '--scenario', 'poor', '--chains', path,
                              '--json').stdout)
    ch = out['chains']
    assert ch['states'] == ['y', "y'"] and ch['n_unstable'] == out['n_unstable'] == 2
    np.testing.assert_allclose([ch['roots'][0]['re'], ch['roots'][0]['im']],
                               [out['roots'][0]['re'], out['roots'][0]['im']], atol=1e-10)


def test_chart_with_chains_counts_point_by_point(tmp_path):
    js = tmp_path / 'c.json'
    gear_ros('stability', '--scenario', 'optimal', '--plane', 'g1,tau_d_T', '--grid', 3,
             '--chains', 'lab', '--out', js)
    data = json.loads(js.read_text())
    counts = np.array(data['chains']['n_unstable'])
    plant, ctrl = load_scenario('optimal')
    sensor, actuator, _ = presets.preset('lab')
    from dataclasses import replace
    for i, y in enumerate(np.linspace(0.0, 1.0, 3)):
        for j, x in enumerate(np.linspace(-1.0, 1.0, 3)):
            c = replace(ctrl, g1=float(x), tau_d_T=float(y))
            assert counts[i, j] == chain_stability(plant, c, sensor, actuator)[1].n_unstable
    assert data['chains']['changed'] == int(np.sum((counts == 0)
                                                   != (np.array(data['n_unstable']) == 0)))


@pytest.mark.parametrize('args, needle', [
    (['--chains', 'shiny'], '--chains shiny: not a chain preset'),
    (['--plane', 'g1,tau_d_T', '--chains', 'lab'], '--grid at most 41'),
])
def test_bad_chains_is_one_line_and_exit_2(args, needle):
    proc = gear_ros('stability', *args, check=False)
    assert proc.returncode == 2 and needle in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
