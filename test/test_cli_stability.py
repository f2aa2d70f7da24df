"""``gear-ros stability`` as a user runs it: a point, a chart, bad input."""
import json

from gear_ros.core import load_scenario, with_updates
from gear_ros.core import stability as st
import numpy as np
import pytest
from support import gear_ros


def test_point_json_has_the_roots_and_margins_of_the_setting():
    out = json.loads(gear_ros('stability', '--scenario', 'poor', '--set', 'g2=0.25',
                              '--json').stdout)
    plant, ctrl = load_scenario('poor')
    ctrl = with_updates(ctrl, g2=0.25)
    ref = st.equilibrium_stability(plant, ctrl)
    assert out['stable'] is False and out['n_unstable'] == ref.spectrum.n_unstable == 2
    assert out['equilibrium']['xe'] == pytest.approx(ref.xe, abs=1e-14)
    lam = complex(out['roots'][0]['re'], out['roots'][0]['im'])
    assert abs(lam - ref.spectrum.rightmost) < 1e-12
    assert out['converged'] is True
    below = out['margins']['g2']['below']
    assert below < 0.25
    r = st.rightmost_roots(st.linearise(plant, with_updates(ctrl, g2=below)))
    assert r.abscissa == pytest.approx(0.0, abs=1e-9)


def test_point_text_names_the_verdict():
    proc = gear_ros('stability', '--scenario', 'optimal')
    assert 'STABLE' in proc.stdout and 'margin tau_v_T' in proc.stdout


def test_chart_writes_png_and_json_that_match_the_core(tmp_path):
    png, js = tmp_path / 'c.png', tmp_path / 'c.json'
    gear_ros('stability', '--plane', 'g2,tau_v_T', '--grid', 15, '--range', 'g2=-0.5:0.5',
             '--plot', png, '--out', js)
    data = json.loads(js.read_text())
    assert data['names'] == ['g2', 'tau_v_T']
    assert data['x'][0] == -0.5 and len(data['y']) == 15
    plant, ctrl = load_scenario('baseline')
    ch = st.chart(plant, ctrl, 'g2', np.linspace(-0.5, 0.5, 15), 'tau_v_T',
                  np.linspace(0.0, 1.0, 15))
    assert np.array_equal(np.array(data['n_unstable']), ch.n_unstable)
    assert len(data['boundary']) == ch.boundary.shape[0] > 0
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize('args, needle', [
    (['--plane', 'g1,g1'], '--plane expects two different names'),
    (['--plane', 'g1,eta'], '--plane expects two different names'),
    (['--plane', 'g1,g2', '--range', 'g1=1:0'], '--range expects NAME=LO:HI'),
    (['--plane', 'g1,tau_d_T', '--range', 'tau_d_T=-1:1'], 'delays must be >= 0'),
    (['--plot', 'x.png'], '--plot and --out need --plane'),
    (['--plane', 'g1,g2', '--plot', 'x.svg'], '--plot must be a .png'),
    (['--set', 'g1=abc'], 'g1: expected a number'),
    (['--plane', 'g1,g2', '--set', 'enabled=false'], 'controller is disabled'),
])
def test_bad_input_is_one_line_and_exit_2(args, needle, tmp_path):
    proc = gear_ros('stability', *args, check=False)
    assert proc.returncode == 2
    assert needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert proc.stdout == ''
