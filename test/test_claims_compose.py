"""Claims 1-6 and the loop claim are composed from their numbers: other numbers, other words."""
import copy
import json
from pathlib import Path

from gear_ros.core import study_check as sc
from gear_ros.loop import survival
import pytest

STORED = json.loads((Path(__file__).resolve().parents[1] / 'docs' / 'claims.json').read_text())
CLAIMS = {c['number']: c for c in STORED['claims']}


def numbers(number):
    return copy.deepcopy(sc.revive(CLAIMS[number]['numbers']))


def compose(number, n):
    return survival.compose(n) if number == 'loop' else sc.compose(number, n)


@pytest.mark.parametrize('number', ['1', '2', '3', '4', '5', '6', 'loop'])
def test_stored_numbers_give_the_stored_verdict_and_text(number):
    claim = compose(number, numbers(number))
    stored = CLAIMS[number]
    assert (claim.verdict, claim.analytic, claim.numeric) == (
        stored['verdict'], stored['analytic'], stored['numeric'])


def test_claim1_follows_the_peaks_and_the_hysteresis_span():
    n = numbers('1')
    base = sc.compose('1', n)
    assert base.verdict == 'partly holds' and 'no hysteresis' in base.numeric
    for p, w in zip(n['cases'], (0.0, 0.01, 0.03)):
        p['jump_numeric'] = w
        p['jump_study'] = w
    wider = sc.compose('1', n)
    assert wider.verdict == 'holds'
    assert 'the span widens with f' in wider.numeric and 'widens with f' in wider.analytic
    n['cases'][2]['numeric'] = n['cases'][0]['numeric'] / 2        # the peak no longer rises
    assert 'peak does not rise with f' in sc.compose('1', n).numeric
    assert sc.compose('1', n).verdict == 'partly holds'


def test_claim2_reproducing_the_table_changes_that_readings_verdict_and_words():
    n = numbers('2')
    base = sc.compose('2', n)
    assert 'miss the table' in base.numeric
    main = n['readings'][n['main']]
    for p, value, width in zip(main, n['claimed'], (0.0, 0.02, 0.04)):
        p['numeric'], p['jump_numeric'] = value, width
    new = sc.compose('2', n)
    assert 'the values match the table to 0.000' in new.numeric
    assert 'widens, so the stable region narrows' in new.numeric
    row = next(r for r in new.table
               if r[0] == n['main'] and r[1] == 'simulation (half peak-to-peak)')
    assert row[-1] == 'holds'
    assert new.numeric.count('holds') > base.numeric.count('holds')


def test_claim2_readings_cover_control_damping_and_amplitude():
    claim = sc.compose('2', numbers('2'))
    readings = {(r[0], r[1]) for r in claim.table}
    assert len(readings) == 4 * 4
    assert {r[1] for r in claim.table} == {
        "study's formula", 'harmonic balance', 'simulation (half peak-to-peak)',
        'simulation (first harmonic)'}
    assert {r[0] for r in claim.table} == {
        'no control, eta = 2 xi = 0.16', 'no control, eta = xi = 0.08',
        'baseline control, eta = 2 xi = 0.16', 'baseline control, eta = xi = 0.08'}


def test_claim2_judges_the_formulas_kf_trend_against_the_simulated_first_harmonic():
    n = numbers('2')
    main = n['readings'][n['main']]
    study_drop = 1 - main[-1]['study'] / main[0]['study']
    # The half peak-to-peak falls faster than the formula, the first harmonic does not.
    for p, scale in zip(main, (1.0, 0.9, 0.8)):
        p['numeric'] = 1.5 * scale
    for p, scale in zip(main, (1.0, 1 - study_drop / 4, 1 - study_drop / 2)):
        p['first_harmonic'] = 1.4 * scale
    claim = sc.compose('2', n)
    assert 'the simulated peak falls 20.0 % (half peak-to-peak), its first harmonic ' \
        f'{50 * study_drop:.1f} %' in claim.numeric
    assert 'faster than the formula says' not in claim.numeric
    for p, scale in zip(main, (1.0, 0.9, 0.8)):
        p['first_harmonic'] = 1.4 * scale
    assert 'the first harmonic falls faster than the formula says' in sc.compose('2', n).numeric


def test_claim3_a_positive_gain_that_raises_the_peak_breaks_the_claim():
    n = numbers('3')
    assert sc.compose('3', n).verdict == 'holds'
    i = n['g1'].index(0.2)
    n['cases'][i]['numeric'] = 10.0
    claim = sc.compose('3', n)
    assert claim.verdict == 'partly holds'
    assert 'positive g1 does not always lower the peak' in claim.numeric


def test_claim4_reductions_inside_the_claimed_ranges_read_as_within():
    n = numbers('4')
    assert 'above the claimed 10-30 %' in sc.compose('4', n).numeric
    for g, r in zip(n['g1'], (12.0, 20.0, 28.0)):
        n['g1'][g][1] = r
    claim = sc.compose('4', n)
    assert 'g1 0.1..0.3 lowers the peak 12.0..28.0 % (within the claimed 10-30 %)' in claim.numeric


def test_claim5_a_diverging_poor_setting_makes_it_hold():
    n = numbers('5')
    assert sc.compose('5', n).verdict == 'partly holds'
    n['poor'].update(status='diverged', amplitude=float('nan'), amplitude_early=float('nan'),
                     max_abs=1e3)
    claim = sc.compose('5', n)
    assert claim.verdict == 'holds'
    assert 'poor: diverged (max |x| 1e+03)' in claim.numeric
    assert 'self-excited' not in claim.numeric


def test_claim6_automotive_within_30_to_40_percent_holds():
    n = numbers('6')
    base = sc.compose('6', n)
    assert 'automotive: peak' in base.analytic and '[larger than claimed]' in base.analytic
    n['presets']['automotive']['numeric'] = 35.0
    for r in n['automotive_readings'].values():
        r['simulated peak'] = 35.0
    claim = sc.compose('6', n)
    assert 'automotive: peak 35.0 % lower (numeric)' in claim.analytic
    assert claim.analytic.split(';')[0].endswith('[holds]')
    assert 'the simulated peak reduction ranges 35.0..35.0 %' in claim.analytic
    assert claim.analytic != base.analytic


def test_claim6_judges_automotive_under_every_reading():
    claim = sc.compose('6', numbers('6'))
    rows = [r for r in claim.table if str(r[0]).startswith('automotive: ')]
    assert len(rows) == len(sc.AUTOMOTIVE_TAU_V) * len(sc.ETA_READINGS) * 2 * 3
    assert {r[1] for r in rows} == {'formula peak', 'simulated peak', 'simulated, one speed'}


def test_loop_claim_follows_the_monte_carlo_numbers():
    n = numbers('loop')
    base = survival.compose(n)
    assert base.verdict == 'partly holds'
    for r in n['scenarios'].values():
        for loop in ('lab', 'degraded'):
            r[loop].update(mean=0.9 * r['ideal']['mean'], ci95=0.5, diverged=0)
    good = survival.compose(n)
    assert good.verdict == 'holds'
    assert 'Every preset keeps at least 50% of its ideal reduction' in good.numeric
    for r in n['scenarios'].values():
        r['lab'].update(mean=-5.0)
        r['degraded'].update(diverged=3)
    bad = survival.compose(n)
    assert bad.verdict == 'does not hold'
    assert 'No reduction left' in bad.numeric and '3 of 8 runs diverged' in bad.numeric


def test_unknown_claim_is_refused():
    with pytest.raises(ValueError, match="no composer for claim '9'"):
        sc.compose('9', {})
