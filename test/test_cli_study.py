"""The study verbs of ``gear-ros`` as a user runs them: outputs, numbers, errors."""
import json
from pathlib import Path
import re

from gear_ros.core import load_scenario, multiple_scales, solve, steady_amplitude
import numpy as np
import pytest
from support import gear_ros


def test_simulate_json_reports_the_steady_amplitude_of_the_run(tmp_path):
    out = tmp_path / 'run.npz'
    proc = gear_ros('simulate', '--scenario', 'optimal', '--periods', 60, '--json',
                    '--out', out, '--plot', tmp_path / 'run.png')
    info = json.loads(proc.stdout)
    assert info['status'] == 'finished'
    assert info['parameters']['controller']['g1'] == 0.2
    data = np.load(out)
    plant, _ = load_scenario('optimal')
    amp, mean = steady_amplitude(data['t'], data['x'], plant.forcing_period, 20)
    assert info['amplitude'] == pytest.approx(amp, rel=1e-12)
    assert info['mean'] == pytest.approx(mean, rel=1e-12)
    assert info['max_abs'] == pytest.approx(np.abs(data['x']).max())
    assert (tmp_path / 'run.png').stat().st_size > 10_000


def test_simulate_set_overrides_change_the_run():
    base = json.loads(gear_ros('simulate', '--scenario', 'none', '--periods', 40,
                               '--json').stdout)
    more = json.loads(gear_ros('simulate', '--scenario', 'none', '--periods', 40,
                               '--set', 'f=0.3', '--json').stdout)
    assert more['parameters']['plant']['f'] == 0.3
    assert more['amplitude'] > 1.3 * base['amplitude']


def test_simulate_csv_holds_the_trajectory(tmp_path):
    out = tmp_path / 'run.csv'
    gear_ros('simulate', '--periods', 2, '--out', out)
    rows = np.loadtxt(out, delimiter=',', skiprows=1)
    plant, ctrl = load_scenario('baseline')
    ref = solve(plant, ctrl, periods=2)
    np.testing.assert_array_equal(rows[:, 1], ref.x)


@pytest.mark.parametrize('args, needle', [
    (['simulate', '--set', 'g1=abc'], 'g1: expected a number'),
    (['simulate', '--set', 'nope=1'], "unknown parameter 'nope'"),
    (['simulate', '--set', 'tau_v_T=2.5'], 'exceeds the history length'),
    (['simulate', '--set', 'kf=1.5'], 'kf=1.5 is outside'),
    (['simulate', '--scenario', 'marsrover'], "unknown scenario 'marsrover'"),
    (['simulate', '--periods', '0'], 'expected at least 1'),
    (['simulate', '--out', 'run.txt'], '--out must end in .npz or .csv'),
    (['response', '--sigma', '0.3:-0.3:5'], 'START < STOP'),
    (['response', '--vary', 'g1'], '--vary expects NAME=v1,v2'),
    (['claims', '--out', '/nonexistent/dir/r.md'], 'does not exist'),
])
def test_bad_input_is_one_line_exit_2(args, needle):
    proc = gear_ros(*args, check=False)
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert needle in last


def test_response_numeric_matches_a_long_direct_simulation():
    proc = gear_ros('response', '--scenario', 'none', '--sigma', '-0.05:0.05:3', '--numeric',
                    '--json')
    data = json.loads(proc.stdout)
    curve = data['curves'][0]
    plant, ctrl = load_scenario('none')
    run = solve(plant, ctrl, periods=150)             # sigma = 0, from rest, no continuation
    direct, _ = steady_amplitude(run.t, run.x, plant.forcing_period, 10)
    for direction in ('up', 'down'):
        point = curve['numeric'][direction][1]
        assert point['class'] == 'periodic' and point['stable'] is True
        assert point['half_p2p'] == pytest.approx(direct, rel=1e-4)
    # The study's formula, at the same point, as written in MODEL.md (sextic in a).
    w0, d2, f0, kf, f = plant.omega0, plant.d2, plant.f0, plant.kf, plant.f
    M = -3 * d2 * f0 ** 2
    N = 2 * w0 * plant.eta / 2
    a = curve['analytic'][1]['roots'][0]
    sextic = (a ** 6 - 8 * M / (3 * d2) * a ** 4 + 16 / (9 * d2 ** 2) * (N ** 2 + M ** 2) * a ** 2
              - 16 / (9 * d2 ** 2) * (f0 * w0 ** 2 * kf - f) ** 2)
    assert abs(sextic) < 1e-9 * 16 / (9 * d2 ** 2)


def test_response_vary_plot(tmp_path):
    png = tmp_path / 'g1.png'
    proc = gear_ros('response', '--vary', 'g1=0.0,0.2', '--sigma', '-0.2:0.2:9', '--plot', png)
    lines = proc.stdout.strip().splitlines()
    assert [ln.split(':')[0] for ln in lines] == ['g1=0.0', 'g1=0.2']
    assert png.stat().st_size > 10_000


def test_claims_report_covers_every_claim(tmp_path):
    report = tmp_path / 'claims.md'
    gear_ros('claims', '--out', report)
    text = report.read_text()
    for number in ('1', '2', '3', '4', '5', '6', '7', '8', 'design'):
        assert f'## Claim {number}: ' in text
    verdicts = [ln.split(': ', 1)[1] for ln in text.splitlines() if ln.startswith('## Claim')]
    assert set(verdicts) <= {'holds', 'partly holds', 'does not hold',
                             'holds only as a conservative sufficient condition'}
    # The report's uncontrolled peak is the simulated one (independent long run at the peak).
    plant, ctrl = load_scenario('none')
    sigma_peak, a_study = multiple_scales.peak(plant, ctrl, 'study')
    assert f'{a_study:.4g}' in text
    assert 'Error of the analytic formulas against the numeric sweeps' in text


def test_figures_writes_the_study_set(tmp_path):
    gear_ros('figures', '--out', tmp_path)
    names = sorted(p.name for p in Path(tmp_path).glob('*.png'))
    assert names == sorted(['effect_f.png', 'effect_kf.png', 'effect_g1.png', 'effect_g2.png',
                            'effect_tau_d.png', 'effect_tau_v.png',
                            'effect_tau_v_g2_negative.png', 'time_none.png',
                            'time_optimal.png', 'time_poor.png'])
    assert all((tmp_path / n).stat().st_size > 20_000 for n in names)


def test_bringup_accepts_a_params_file_with_plant_loop_settings(tmp_path):
    import argparse
    from gear_ros.cli import bringup, UsageError
    path = tmp_path / 'mine.yaml'
    path.write_text('/**:\n  ros__parameters:\n    g1: 0.2\n    max_lag: 0.05\n'
                    '    wait_for_controller: 2.0\n    wait_for_subscribers: 2\n')
    parser = argparse.ArgumentParser()
    bringup.add_arguments(parser)
    assert bringup.check(parser.parse_args(['--scenario', str(path)])) == path
    path.write_text('/**:\n  ros__parameters:\n    max_lag: 0.0\n')
    with pytest.raises(UsageError, match='max_lag=0 must be >= 0.001'):
        bringup.check(parser.parse_args(['--scenario', str(path)]))


def test_claims_json_holds_every_claim_and_case():
    data = json.loads(gear_ros('claims', '--json').stdout)
    numbers = [c['number'] for c in data['claims']]
    assert numbers == ['1', '2', '3', '4', '5', '6', '7', '8', 'design', 'loop']
    design = next(c for c in data['claims'] if c['number'] == 'design')
    assert design['verdict'] == 'does not hold'            # exact roots: not sufficient
    assert 'not sufficient' in design['analytic'] and 'not necessary' in design['analytic']
    labels = {c['label'] for c in data['cases']}
    assert 'scenario none' in labels
    none = next(c for c in data['cases'] if c['label'] == 'scenario none')
    plant, ctrl = load_scenario('none')
    assert none['peak']['study'][1] == pytest.approx(multiple_scales.peak(plant, ctrl,
                                                                          'study')[1])
    assert none['refine']['method'] == 'golden'            # the peak is refined, not fitted
    loop = data['claims'][-1]['numbers']
    assert set(loop['scenarios']['optimal']) == {'ideal', 'lab', 'degraded'}


def test_bringup_chains_option_gives_the_plant_its_chain_parameters(tmp_path):
    import argparse
    from gear_ros.cli import bringup, UsageError
    parser = argparse.ArgumentParser()
    bringup.add_arguments(parser)
    lab = bringup.chain_parameters(parser.parse_args(['--chains', 'lab']))
    assert lab['sensor.filter_order'] == 2 and lab['seed'] == 0 and lab['actuator.u_max'] > 0
    path = tmp_path / 'chains.yaml'
    path.write_text('/**:\n  ros__parameters:\n    g1: 0.2\n    sensor.noise_rms: 0.01\n'
                    '    seed: 9\n')
    mine = bringup.chain_parameters(parser.parse_args(['--chains', str(path)]))
    assert mine['sensor.noise_rms'] == 0.01 and mine['seed'] == 9
    assert mine['actuator.u_max'] == 0.0                   # not named: ideal
    for text, why in [('    sensor.noise: 0.01\n', "unknown parameter 'sensor.noise'"),
                      ('    sensor.noise_rms: 1\n', 'must be a floating-point value'),
                      ('    sensor.dropout: 1.5\n', 'dropout=1.5 is outside')]:
        path.write_text('/**:\n  ros__parameters:\n' + text)
        with pytest.raises(UsageError, match=re.escape(why)):
            bringup.chain_parameters(parser.parse_args(['--chains', str(path)]))
    with pytest.raises(UsageError, match='not a chain preset'):
        bringup.chain_parameters(parser.parse_args(['--chains', 'nope']))


def test_bringup_tuner_options_give_the_tuner_node_its_parameters(tmp_path):
    import argparse
    from gear_ros.cli import bringup, UsageError
    from gear_ros.core.params import ControllerParams, PlantParams
    from gear_ros.loop.optimum_table import OptimumTable, table_key
    from gear_ros.loop.tuner import TunerParams
    parser = argparse.ArgumentParser()
    bringup.add_arguments(parser)
    assert bringup.tuner_node_parameters(parser.parse_args([])) is None
    got = bringup.tuner_node_parameters(parser.parse_args(
        ['--tuner', 'bo', '--chains', 'lab', '--profile', 'run_up']))
    assert got == {'method': 'bo', 'profile': 'run_up', 'model': 'lab'}
    table = tmp_path / 't.json'
    lo, hi = TunerParams().box()
    OptimumTable(table_key(PlantParams(), ControllerParams(), TunerParams(), 'ideal'),
                 [(0.0, 0.215, 0.2, 0.2)], [[(lo, 0.1)]]).save(table)
    got = bringup.tuner_node_parameters(parser.parse_args(
        ['--tuner', 'model', '--tuner-table', str(table)]))
    assert got == {'method': 'model', 'optimum_table': str(table.resolve())}
    with pytest.raises(UsageError, match='--tuner-table needs --tuner'):
        bringup.tuner_node_parameters(parser.parse_args(['--tuner-table', str(table)]))
    table.write_text('[]')
    with pytest.raises(UsageError, match='--tuner-table: optimum table'):
        bringup.tuner_node_parameters(parser.parse_args(
            ['--tuner', 'model', '--tuner-table', str(table)]))


def test_a_verb_run_from_another_gets_every_default():
    from gear_ros.cli import analyze, claims, figures
    from gear_ros.cli._common import verb_args
    # Every option of the verb's own parser, at its default, with the one given overridden.
    parser = __import__('argparse').ArgumentParser()
    claims.add_arguments(parser)
    assert vars(verb_args(claims, out='c.md')) == {**vars(parser.parse_args([])), 'out': 'c.md'}
    assert verb_args(claims, out='c.md').json is False
    assert verb_args(figures, out='f').workers is None
    assert verb_args(analyze, bag='b.mcap').json is False
    with pytest.raises(ValueError, match='claims has no option nope'):
        verb_args(claims, nope=1)
