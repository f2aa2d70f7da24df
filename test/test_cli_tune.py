"""``gear-ros tune`` as a user runs it: the JSON summary, the run record, one-line errors."""
import json

import pytest
from support import gear_ros


def test_tune_writes_the_record_and_lowers_the_cost(tmp_path):
    out = tmp_path / 'tune.json'
    proc = gear_ros('tune', '--periods', 14, '--json', '--out', out,
                    '--tuner', 'window_periods=2', '--tuner', 'settle_periods=1',
                    '--tuner', 'model_evals=10', '--tuner', 'rate_g2=0.05')
    summary = json.loads(proc.stdout)
    assert summary['method'] == 'model' and summary['status'] == 'running'
    assert summary['final_cost'] < 0.7 * summary['first_cost']
    assert summary['max_abscissa_applied'] <= -0.01
    record = json.loads(out.read_text())
    assert record['summary'] == summary
    assert len(record['windows']) == summary['windows'] and record['applied']
    assert record['final'] == record['applied'][-1]['setting']


@pytest.mark.parametrize('args, message', [
    (['--tuner', 'g9=1'], 'NAME one of'),
    (['--tuner', 'method=pid'], "method='pid' is not one of"),
    (['--tuner', 'g1_min=0.5'], 'g1_min=0.5 must be below'),
    (['--tuner', 'rate_g1=fast'], 'expected a number'),
    (['--profile', 'nope'], "unknown profile 'nope'"),
    (['--build-table', 'x.json'], 'need --profile'),
    (['--table', 'auto'], 'need --profile'),
    (['--table', '/nonexistent/t.json'], 'optimum table /nonexistent/t.json'),
    (['--profile', 'run_up', '--table', 'auto', '--table-spacing', '0'],
     '--table-spacing must be positive'),
    (['--profile', 'run_up', '--build-table', '/nonexistent/t.json'], 'does not exist'),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    proc = gear_ros('tune', *args, check=False)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def _setting_event(t_ns, setting):
    entries = [{'name': n, 'value': {'type': 3, 'double_value': float(v)}}
               for n, v in zip(('g1', 'g2', 'tau_d_T', 'tau_v_T'), setting)]
    return {'stamp': {'sec': t_ns // 10**9, 'nanosec': t_ns % 10**9}, 'node': '/gear_controller',
            'new_parameters': [], 'changed_parameters': entries, 'deleted_parameters': []}


@pytest.mark.parametrize('settings, code, unstable', [
    ([(0.2, -0.1, 0.25, 0.25), (0.3, -0.3, 0.3, 0.05)], 0, 0),
    ([(0.2, -0.1, 0.25, 0.25), (-0.2, 0.2, 0.05, 0.05)], 1, 1),   # the study's poor setting
])
def test_check_reads_the_settings_back_from_a_recording(tmp_path, settings, code, unstable):
    from gear_ros.io import bag_io
    path = tmp_path / 'run.mcap'
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic('/parameter_events', 'rcl_interfaces/msg/ParameterEvent')
        for i, s in enumerate(settings):
            w.write('/parameter_events', _setting_event(10**9 * (i + 1), s), 10**9 * (i + 1))
    proc = gear_ros('tune', '--check', path, '--json', check=False)
    assert proc.returncode == code, proc.stderr
    report = json.loads(proc.stdout)
    assert report['settings_applied'] == 2 and report['unstable'] == unstable


def test_bo_method_lowers_the_cost_and_stays_safe():
    proc = gear_ros('tune', '--method', 'bo', '--periods', 14, '--json',
                    '--tuner', 'window_periods=2', '--tuner', 'settle_periods=1',
                    '--tuner', 'rate_g2=0.05')
    summary = json.loads(proc.stdout)
    assert summary['method'] == 'bo'
    assert summary['final_cost'] < 0.7 * summary['first_cost']
    assert summary['max_abscissa_applied'] <= -0.01


def test_a_built_table_is_used_by_the_run_and_must_fit(tmp_path):
    profile = tmp_path / 'short.yaml'
    profile.write_text('segments:\n  - {duration: 40.0, sigma: 0.01}\n')
    table = tmp_path / 'table.json'
    built = gear_ros('tune', '--profile', profile, '--build-table', table, '--workers', 1,
                     '--json')
    assert json.loads(built.stdout) == {'table': str(table), 'points': 2}
    run = gear_ros('tune', '--profile', profile, '--table', table, '--periods', 25, '--json',
                   '--out', tmp_path / 'run.json', '--tuner', 'window_periods=2',
                   '--tuner', 'settle_periods=1')
    summary = json.loads(run.stdout)
    assert summary['final_cost'] < 0.7 * summary['first_cost']
    record = json.loads((tmp_path / 'run.json').read_text())
    assert record['state']['optimisations'] >= 1
    # a table for another box is refused, nothing runs
    other = gear_ros('tune', '--profile', profile, '--table', table, '--periods', 10,
                     '--tuner', 'g1_max=0.4', check=False)
    assert other.returncode == 2 and 'does not fit: box differs' in other.stderr
    assert len(other.stderr.strip().splitlines()) == 1
