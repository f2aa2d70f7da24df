"""
Does the control survive a realistic loop? The claims-report section of the chains.

For each controlled preset of the study, the amplitude reduction ``1 - A_controlled / A_open``
at primary resonance (``sigma = 0``, the presets' operating point) through three loops: ideal
(exact state, exact force, no random load), the ``lab`` rig and the ``degraded`` one
(``gear_ros.loop.presets``: sensor, actuator and random load chains). Amplitude: half the
peak-to-peak of the true ``x`` over the last ``steady_periods`` forcing periods
(:func:`gear_ros.loop.offline.monte_carlo`). Random loops are run for ``seeds`` seeds; each seed
is paired (the open and the controlled run see the same load realisation, the draws are keyed
by seed and step), and the mean reduction gets a 95 % Student-t interval over the seeds.

:func:`measure` gives the numbers, :func:`compose` the report's claim from those numbers only.
"""
import math

from gear_ros.core.params import NO_CONTROL
from gear_ros.core.scenarios import load_scenario
from gear_ros.core.study_check import Claim
from gear_ros.core.units import DEFAULT_UNITS
from gear_ros.loop.offline import mean_ci, monte_carlo
from gear_ros.loop.presets import preset
import numpy as np

SCENARIOS = ('optimal', 'automotive', 'industrial', 'aerospace')
LOOPS = ('ideal', 'lab', 'degraded')
SEEDS = 8
PERIODS = 200
STEADY_PERIODS = 20
KEEP = 0.5          # a loop "keeps" the control when its mean reduction is >= KEEP x ideal


def measure(scenarios=SCENARIOS, seeds=SEEDS, periods=PERIODS, steady_periods=STEADY_PERIODS,
            units=DEFAULT_UNITS):
    """
    Return the reductions (%) per scenario and loop, JSON-ready.

    ``{'seeds', 'periods', 'steady_periods', 'scenarios': {name: {loop: {'mean', 'ci95',
    'open', 'controlled', 'diverged', 'seeds'}}}}``; ``ci95`` is the half width (NaN for the
    ideal loop, which has no randomness: one run).
    """
    if seeds < 2:
        raise ValueError(f'seeds must be at least 2 for an interval, got {seeds}')
    out = {'seeds': int(seeds), 'periods': int(periods), 'steady_periods': int(steady_periods),
           'scenarios': {}}
    for name in scenarios:
        plant, ctrl = load_scenario(name)
        rows = {}
        for loop in LOOPS:
            chains = preset(loop, units)
            n = 1 if loop == 'ideal' else seeds
            a_open = monte_carlo(plant, NO_CONTROL, *chains, seeds=n, periods=periods,
                                 steady_periods=steady_periods)
            a_ctrl = monte_carlo(plant, ctrl, *chains, seeds=n, periods=periods,
                                 steady_periods=steady_periods)
            red = 100.0 * (1.0 - a_ctrl / a_open)
            if n > 1:
                m, h = mean_ci(red)
            else:
                m, h = float(red[0]), math.nan
            rows[loop] = {'mean': m, 'ci95': h, 'open': float(np.nanmean(a_open)),
                          'controlled': float(np.nanmean(a_ctrl)),
                          'diverged': int(np.sum(~np.isfinite(a_ctrl))), 'seeds': n}
        out['scenarios'][name] = rows
    return out


def _survives(row, ideal):
    """Return whether a random loop keeps the control: all runs bounded, CI above 0."""
    lo = row['mean'] - (row['ci95'] if math.isfinite(row['ci95']) else 0.0)
    return row['diverged'] == 0 and math.isfinite(row['mean']) and lo > 0.0


def _keeps(row, ideal):
    return _survives(row, ideal) and ideal > 0.0 and row['mean'] >= KEEP * ideal


def compose(n):
    """Return the :class:`Claim` composed from :func:`measure`'s numbers alone."""
    rows, parts, keeps, survives = [], [], {}, {}
    for name, r in n['scenarios'].items():
        ideal = r['ideal']['mean']
        texts = [f'ideal {ideal:.1f} %']
        for loop in LOOPS[1:]:
            row = r[loop]
            survives[(name, loop)] = _survives(row, ideal)
            keeps[(name, loop)] = _keeps(row, ideal)
            share = row['mean'] / ideal * 100.0 if ideal > 0 else math.nan
            texts.append(f'{loop} {row["mean"]:.1f} +- {row["ci95"]:.1f} %'
                         + (f' ({share:.0f} % of ideal)' if math.isfinite(share) else '')
                         + (f', {row["diverged"]} of {row["seeds"]} runs diverged'
                            if row['diverged'] else ''))
        for loop in LOOPS:
            row = r[loop]
            rows.append((name, loop, row['open'], row['controlled'], row['mean'], row['ci95'],
                         row['diverged'], survives.get((name, loop), True),
                         keeps.get((name, loop), True)))
        parts.append(f'{name}: ' + ', '.join(texts))
    verdict = ('holds' if keeps and all(keeps.values()) else
               'does not hold' if not any(survives.values()) else 'partly holds')
    lost = [f'{s} ({loop})' for (s, loop), ok in survives.items() if not ok]
    weak = [f'{s} ({loop})' for (s, loop), ok in keeps.items() if not ok and survives[(s, loop)]]
    summary = []
    for loop in LOOPS[1:]:
        shares = [r[loop]['mean'] / r['ideal']['mean'] * 100.0 for r in n['scenarios'].values()
                  if r['ideal']['mean'] > 0]
        if shares:
            summary.append(f'the {loop} loop keeps {min(shares):.0f}..{max(shares):.0f} % of the '
                           'ideal reduction')
    summary = '; '.join(summary)
    numeric = ('amplitude reduction at sigma = 0 against the open loop under the same chains '
               f'(paired seeds; {n["seeds"]} seeds, {n["periods"]} forcing periods, amplitude '
               f'over the last {n["steady_periods"]}; mean +- 95 % interval): '
               + '; '.join(parts) + '. ' + summary[:1].upper() + summary[1:] + '.')
    if lost:
        numeric += (' No reduction left (interval reaching 0 or below, or a diverged run): '
                    + ', '.join(lost) + '.')
    if weak:
        numeric += (f' A reduction, but less than {KEEP:.0%} of the ideal one: '
                    + ', '.join(weak) + '.')
    if not lost and not weak:
        numeric += (f' Every preset keeps at least {KEEP:.0%} of its ideal reduction through '
                    'both loops.')
    return Claim(
        'loop', 'Does the control survive a realistic loop? The study proposes sensors and '
                'actuators but does not test them: with sensor noise, quantisation, filters and '
                'delay, a piezo actuator (bandwidth, dead time, slew limit, hysteresis) and a '
                f'random load, each preset keeps at least {KEEP:.0%} of its ideal reduction '
                '(lab and degraded loops).',
        verdict,
        'not a question the formula answers (it has no sensor or actuator); the lab and '
        'degraded presets are in gear_ros/loop/presets.py, with their sources.',
        numeric, rows,
        ('scenario', 'loop', 'open amplitude', 'controlled amplitude', 'reduction %',
         '95 % half width', 'diverged runs', 'survives', f'keeps >= {KEEP:.0%} of ideal'),
        numbers=n)
