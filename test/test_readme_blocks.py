"""The README's figures are what the generator makes from the stored `gear-ros claims --json`."""
import copy
import json
from pathlib import Path
import subprocess
import sys

from gear_ros.cli import readme_blocks as rb
import pytest

ROOT = Path(__file__).resolve().parents[1]
STORED = json.loads((ROOT / 'docs' / 'claims.json').read_text())
README = (ROOT / 'README.md').read_text()


def test_committed_readme_blocks_are_generated_from_docs_claims_json():
    assert rb.extract(README) == rb.blocks(STORED)
    assert rb.rewrite(README, rb.blocks(STORED)) == README


def test_other_numbers_give_other_readme_figures():
    data = copy.deepcopy(STORED)
    none = next(c for c in data['cases'] if c['label'] == 'scenario none')
    old = f"the simulated half peak-to-peak {none['peak']['numeric'][1]:.3f}"
    old_h1 = f"the simulated first harmonic {none['peak']['first_harmonic'][1]:.3f}"
    assert old in README and old_h1 in README
    none['peak']['numeric'][1] = 1.234
    none['peak']['first_harmonic'][1] = 1.111
    new = rb.rewrite(README, rb.blocks(data))
    assert old not in new and 'the simulated half peak-to-peak 1.234' in new
    assert old_h1 not in new and 'the simulated first harmonic 1.111' in new
    # The formula's error is against the first harmonic: 1.111, not the half peak-to-peak.
    study = none['peak']['study'][1]
    assert f'(errors {100 * (study / 1.111 - 1):+.1f} %' in new
    claim = next(c for c in data['claims'] if c['number'] == '3')
    claim['verdict'] = 'does not hold'
    assert '| **does not hold** |' in rb.blocks(data)['verdicts'].splitlines()[4]
    # Text outside the blocks is kept as it is.
    before = README.split('<!-- claims:begin verdicts -->')[0]
    assert new.startswith(before)


@pytest.mark.parametrize('text, match', [
    ('<!-- claims:begin verdicts -->\nx\n', "'verdicts' has no end marker"),
    ('<!-- claims:end verdicts -->', "'verdicts' ends without its begin marker"),
    ('<!-- claims:begin nope -->\n<!-- claims:end nope -->', "'nope' is not generated"),
    ('<!-- claims:begin verdicts -->\n<!-- claims:end verdicts -->', 'no markers for block'),
    ('<!-- claims:begin verdicts -->\n<!-- claims:begin findings -->',
     "'findings' begins inside block 'verdicts'"),
])
def test_bad_markers_are_refused(text, match):
    with pytest.raises(ValueError, match=match):
        rb.rewrite(text, rb.blocks(STORED))


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'gear_ros.cli', 'claims', *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_cli_rewrites_a_stale_readme_from_stored_json(tmp_path):
    readme = tmp_path / 'README.md'
    stale = README.replace(rb.blocks(STORED)['findings'], '- Uncontrolled peak: 1.39 (typed)')
    readme.write_text(stale)
    proc = _cli('--from-json', ROOT / 'docs' / 'claims.json', '--readme', readme)
    assert proc.returncode == 0, proc.stderr
    assert readme.read_text() == README
    assert 'rewritten' in proc.stdout
    proc = _cli('--from-json', ROOT / 'docs' / 'claims.json', '--readme', readme)
    assert 'already up to date' in proc.stdout


def test_cli_bad_json_or_readme_is_one_line_exit_2_and_changes_nothing(tmp_path):
    readme = tmp_path / 'README.md'
    readme.write_text('no markers here\n')
    bad = tmp_path / 'bad.json'
    bad.write_text('{"claims": 1}')
    for args, needle in (
            (['--from-json', bad, '--readme', readme], 'is not a `gear-ros claims --json`'),
            (['--from-json', ROOT / 'docs' / 'claims.json', '--readme', readme],
             'README has no markers for block(s)'),
            (['--from-json', ROOT / 'docs' / 'claims.json'], '--from-json goes with --readme'),
            (['--loop-seeds', '1'], '--loop-seeds must be 0 or 2 to 1000')):
        proc = _cli(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert 'Traceback' not in proc.stderr
        assert needle in proc.stderr.strip().splitlines()[-1]
    assert readme.read_text() == 'no markers here\n'
