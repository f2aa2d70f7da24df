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
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    proc = gear_ros('tune', *args, check=False)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
