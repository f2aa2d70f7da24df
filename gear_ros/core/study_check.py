"""
Check the study's claims (MODEL.md) against its formula, harmonic balance and simulation.

Pure computation: the CLI renders the report. Every claim is measured first (a plain dict of
numbers, ``Claim.numbers``) and then composed from those numbers alone (``compose(number,
numbers)``): the verdict and every sentence of its text follow the numbers, so a rerun with other
numbers gives other words.

Conventions, stated once: the peak is the largest steady amplitude over the detuning range
(numerically: the up and down continuation sweeps bracket it, then a golden-section search on
sigma with re-simulation, each point continued from the nearest computed state before it in the
sweep direction, to 1e-4 in sigma; ``gear_ros.core.peaks``); "reduction" of a gain is measured
against the same configuration with that gain set to zero, other parameters at the study's
baseline; the multi-valued (jump) region is the detuning span with three positive roots
(analytic) or where the up and down sweeps differ by more than 1 % of the peak (numeric).
Two numeric amplitudes, always named: the half peak-to-peak of x (``peak['numeric']``, the
vibration the claims about reductions judge) and the first harmonic ``|X_1|`` at the forcing
frequency (``peak['first_harmonic']``), the quantity the multiple-scales and harmonic-balance
formulas compute, so their errors (``error[variant]['max_abs']``, ``['peak_rel']``) are against
it; ``..._half_p2p`` keeps the comparison with the half peak-to-peak. The first-harmonic peak is
``|X_1|`` at the refined half peak-to-peak peak (a classified record from its state) or the
sweeps' largest grid value if larger: it is not refined on its own.
"""
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import math
import os

from gear_ros.core import multiple_scales as ms
from gear_ros.core import peaks
from gear_ros.core.params import ControllerParams, NO_CONTROL, PlantParams, with_updates
from gear_ros.core.scenarios import load_scenario, SCENARIOS
import numpy as np

SIGMA = np.linspace(-0.3, 0.3, 41)
DENSE = np.linspace(-0.3, 0.3, 2401)
SWEEP_SETTINGS = {'max_periods': 200}


@dataclass
class Case:
    """One parameter set evaluated three ways."""

    label: str
    plant: PlantParams
    ctrl: ControllerParams
    peak: dict = field(default_factory=dict)        # method -> (sigma, a)
    jump_width: dict = field(default_factory=dict)  # method -> detuning span
    N: float = math.nan
    # variant -> {'max_abs', 'peak_rel'} against the numeric first harmonic |X_1| (what the
    # formulas compute), and the same '..._half_p2p' against the half peak-to-peak
    error: dict = field(default_factory=dict)
    sweeps: tuple = None
    bounded: bool = True                            # no sweep point diverged
    steady: bool = True                             # every sweep point periodic
    refined: object = None                          # peaks.Peak of the numeric peak


@dataclass
class Claim:
    """A claim, its verdict and the numbers behind it."""

    number: str
    text: str
    verdict: str
    analytic: str
    numeric: str
    table: list = field(default_factory=list)       # rows of (label, values...)
    header: tuple = ()
    numbers: dict = field(default_factory=dict)     # what the verdict and text are made from


def _jump_width_analytic(plant, ctrl, variant):
    r = ms.response(plant, ctrl, DENSE, variant)
    three = np.isfinite(r.amplitude).sum(axis=1) == 3
    return float(three.sum() * (DENSE[1] - DENSE[0]))


def evaluate(label, plant, ctrl, control='continuous'):
    """Peak (refined), jump width and formula errors of one case, analytic and numeric."""
    case = Case(label, plant, ctrl)
    for variant in ms.VARIANTS:
        case.peak[variant] = ms.peak(plant, ctrl, variant)
        case.jump_width[variant] = _jump_width_analytic(plant, ctrl, variant)
    case.N = float(ms.coefficients(plant, ctrl, 0.0, 'study')[1][0])
    up, down, refined = peaks.sweep_peak(plant, ctrl, SIGMA, control, **SWEEP_SETTINGS)
    case.sweeps = (up, down)
    case.refined = refined
    both = np.fmax(up.amplitude, down.amplitude)
    case.bounded = not any('diverged' in sw.response for sw in (up, down))
    case.steady = bool(up.steady.all() and down.steady.all())
    case.peak['numeric'] = (refined.sigma, refined.amplitude)
    case.peak['parabola'] = (peaks.parabola_peak(SIGMA, both) if np.any(np.isfinite(both))
                             else (math.nan, math.nan))
    a_peak = case.peak['numeric'][1]
    differ = np.abs(up.amplitude - down.amplitude) > 0.01 * a_peak
    case.jump_width['numeric'] = float(differ.sum() * (SIGMA[1] - SIGMA[0]))
    case.peak['first_harmonic'] = _first_harmonic_peak(up, down, refined)
    a_h1 = case.peak['first_harmonic'][1]
    for variant in ms.VARIANTS:
        r = ms.response(plant, ctrl, SIGMA, variant)
        a_formula = case.peak[variant][1]
        case.error[variant] = {
            'max_abs': _max_abs_error(r.amplitude, (up.first_harmonic, down.first_harmonic)),
            'peak_rel': float((a_formula - a_h1) / a_h1),
            'max_abs_half_p2p': _max_abs_error(r.amplitude, (up.half_p2p, down.half_p2p)),
            'peak_rel_half_p2p': float((a_formula - a_peak) / a_peak)}
    return case


def _max_abs_error(roots, numeric):
    """Largest distance over sigma between a numeric amplitude and the nearest analytic root."""
    errs = []
    for a in numeric:
        with np.errstate(all='ignore'):
            d = np.abs(roots - np.asarray(a)[:, None])
        d = d[np.any(np.isfinite(d), axis=1)]
        errs.append(float(np.max(np.nanmin(d, axis=1))) if d.size else math.nan)
    return float(np.nanmax(errs)) if np.any(np.isfinite(errs)) else math.nan


def _first_harmonic_peak(up, down, refined):
    """
    Return ``(sigma, |X_1|)``: the first harmonic's numeric peak.

    The larger of the first harmonic at the refined (half peak-to-peak) peak and the sweeps'
    largest grid value: the refinement searches the half peak-to-peak, not the first harmonic.
    """
    grid = np.fmax(up.first_harmonic, down.first_harmonic)
    best = (math.nan, math.nan)
    if np.any(np.isfinite(grid)):
        i = int(np.nanargmax(grid))
        best = (float(up.sigma[i]), float(grid[i]))
    if math.isfinite(refined.first_harmonic) and not refined.first_harmonic <= best[1]:
        best = (float(refined.sigma), float(refined.first_harmonic))
    return best


def _pct(new, ref):
    return 100.0 * (ref - new) / ref


def _evaluate_job(job):
    return evaluate(*job)


def _no_progress(iterable, **_):
    return iterable


def evaluate_many(jobs, progress=_no_progress, workers=None):
    """
    :func:`evaluate` for many ``(label, plant, ctrl)`` jobs in ``workers`` processes.

    Returns ``{label: Case}`` in job order (default: one process per core).
    """
    workers = workers or os.cpu_count() or 1
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            done = list(progress(pool.map(_evaluate_job, jobs), total=len(jobs), desc='sweeps'))
    else:
        done = [evaluate(*job) for job in progress(jobs, total=len(jobs), desc='sweeps')]
    return {c.label: c for c in done}


KF = (0.1, 0.2, 0.3)
KF_CLAIMED = (1.25, 1.20, 1.15)
KF_VALUE_TOL = 0.05                 # |peak - table value| that counts as reproducing a value
TAU_GRID = (0.05, 1 / 9, 0.2, 0.25, 0.3, 1 / 3, 0.4, 0.5, 0.6, 0.75, 0.9)
# Readings of the study where it is ambiguous (MODEL.md): the damping (eta = 2 xi, the usual
# convention, or eta = xi), whether the kf table is with or without the baseline control, and
# which tau_v the automotive preset (which leaves it unset) uses.
ETA_READINGS = {'eta = 2 xi = 0.16': 0.16, 'eta = xi = 0.08': 0.08}
AUTOMOTIVE_TAU_V = {'T/9 (baseline)': 1 / 9, 'T/4 (= tau_d)': 0.25, 'T/2 (study optimum)': 0.5}
AUTOMOTIVE_RANGE = (30.0, 40.0)     # "up to 40 %": holds for a reduction in (30, 40]


def _kf_label(control, kf, eta_name):
    return f'{control}, kf={kf}' + ('' if eta_name == 'eta = 2 xi = 0.16' else f', {eta_name}')


def _auto_label(tau_v_name, eta_name):
    return f'automotive, tau_v={tau_v_name.split()[0]}' + (
        '' if eta_name == 'eta = 2 xi = 0.16' else f', {eta_name}')


def claim_jobs():
    """Return every ``(label, plant, ctrl)`` the claims need."""
    base_plant, base_ctrl = load_scenario('baseline')
    auto_ctrl = load_scenario('automotive')[1]
    jobs = []
    for f in (0.1, 0.2, 0.3):
        jobs.append((f'no control, f={f}', with_updates(base_plant, f=f), NO_CONTROL))
    for eta_name, eta in ETA_READINGS.items():
        plant = with_updates(base_plant, eta=eta)
        for kf in KF:
            jobs.append((_kf_label('no control', kf, eta_name), with_updates(plant, kf=kf),
                         NO_CONTROL))
            jobs.append((_kf_label('baseline control', kf, eta_name),
                         with_updates(plant, kf=kf), base_ctrl))
        for tv_name, tv in AUTOMOTIVE_TAU_V.items():
            jobs.append((_auto_label(tv_name, eta_name), plant,
                         with_updates(auto_ctrl, tau_v_T=tv)))
    for g1 in (-0.2, -0.1, 0.0, 0.1, 0.2, 0.3):
        jobs.append((f'g1={g1}', base_plant, with_updates(base_ctrl, g1=g1)))
    for g2 in (-0.2, -0.15, -0.1, 0.0, 0.1):
        jobs.append((f'g2={g2}', base_plant, with_updates(base_ctrl, g2=g2)))
    for tau in TAU_GRID:
        jobs.append((f'tau_d={tau:.3f}T', base_plant, with_updates(base_ctrl, tau_d_T=tau)))
    for g2 in (0.1, -0.1):
        for tau in TAU_GRID:
            jobs.append((f'g2={g2}, tau_v={tau:.3f}T', base_plant,
                         with_updates(base_ctrl, g2=g2, tau_v_T=tau)))
    for name in SCENARIOS:
        jobs.append((f'scenario {name}',) + load_scenario(name))
    return jobs


def check_claims(progress=_no_progress, workers=None):
    """Evaluate every claim of MODEL.md; return ``(claims, cases)``."""
    cases = evaluate_many(claim_jobs(), progress, workers)
    measured = [('1', _measure1(cases)), ('2', _measure2(cases)), ('3', _measure3(cases)),
                ('4', _measure4(cases)), ('5', _measure5()), ('6', _measure6(cases))]
    claims = [compose(n, m) for n, m in measured]
    claims += [_claim_tau_v(), _claim_optimal(cases), _claim_design(cases)]
    return claims, cases


def compose(number, numbers):
    """Return the :class:`Claim` ``number`` ('1' .. '6') composed from its measured numbers."""
    composers = {'1': _compose1, '2': _compose2, '3': _compose3, '4': _compose4, '5': _compose5,
                 '6': _compose6}
    if number not in composers:
        raise ValueError(f'no composer for claim {number!r} (known: {", ".join(composers)})')
    claim = composers[number](numbers)
    claim.numbers = numbers
    return claim


def revive(numbers):
    """Return a JSON copy of ``Claim.numbers`` with null turned back into NaN."""
    if numbers is None:
        return math.nan
    if isinstance(numbers, dict):
        return {k: revive(v) for k, v in numbers.items()}
    if isinstance(numbers, list):
        return [revive(v) for v in numbers]
    return numbers


def _peaks(c):
    """Return the numbers of one case that the claims use."""
    return {'study': c.peak['study'][1], 'harmonic_balance': c.peak['harmonic_balance'][1],
            'numeric': c.peak['numeric'][1], 'parabola': c.peak['parabola'][1],
            'first_harmonic': c.peak['first_harmonic'][1],
            'sigma_study': c.peak['study'][0], 'sigma_numeric': c.peak['numeric'][0],
            'jump_study': c.jump_width['study'], 'jump_numeric': c.jump_width['numeric'],
            'N': c.N, 'bounded': c.bounded}


def _row(label, p):
    return (label, p['study'], p['harmonic_balance'], p['numeric'], p['sigma_study'],
            p['sigma_numeric'], p['jump_study'], p['jump_numeric'])


PEAK_HEADER = ('case', 'peak (study)', 'peak (harm. bal.)', 'peak (numeric)',
               'sigma_peak (study)', 'sigma_peak (numeric)', 'jump width (study)',
               'jump width (numeric)')


def _increasing(values):
    return all(b > a for a, b in zip(values, values[1:]))


def _decreasing(values):
    return all(b < a for a, b in zip(values, values[1:]))


def _verdict(analytic_ok, numeric_ok):
    if analytic_ok and numeric_ok:
        return 'holds'
    if analytic_ok or numeric_ok:
        return 'partly holds'
    return 'does not hold'


def _share(flags):
    """Return 'holds' if all flags hold, 'does not hold' if none, else 'partly holds'."""
    flags = list(flags)
    return 'holds' if all(flags) else ('does not hold' if not any(flags) else 'partly holds')


def _list(values, fmt='.3f'):
    return ', '.join(f'{v:{fmt}}' for v in values)


# ---- claim 1: larger f ------------------------------------------------------------------------

def _measure1(cases):
    return {'f': [0.1, 0.2, 0.3], 'd2': cases['no control, f=0.1'].plant.d2,
            'cases': [_peaks(cases[f'no control, f={f}']) for f in (0.1, 0.2, 0.3)]}


def _compose1(n):
    ps = n['cases']
    peaks_a = [p['study'] for p in ps]
    peaks_n = [p['numeric'] for p in ps]
    width_a = [p['jump_study'] for p in ps]
    width_n = [p['jump_numeric'] for p in ps]
    rises_a, rises_n = _increasing(peaks_a), _increasing(peaks_n)
    wider_a = width_a[-1] > width_a[0]
    wider_n = width_n[-1] > width_n[0]
    rises, wider = rises_a and rises_n, wider_a and wider_n
    verdict = 'holds' if rises and wider else ('partly holds' if rises or wider
                                               else 'does not hold')
    fs = ', '.join(f'{f:g}' for f in n['f'])
    if any(width_a):
        region_a = ("the study's formula has three roots (an unstable branch) over a "
                    f'detuning span of {_list(width_a, ".4f")} for f = {fs}: it '
                    + ('widens' if wider_a else 'does not widen') + ' with f')
    else:
        region_a = (f"the study's formula has one root everywhere for f = {fs}: with d2 = "
                    f'{n["d2"]:.4g} the curve bends too little for an unstable branch, so there '
                    'is no unstable region to widen')
    if any(width_n):
        region_n = (f'up and down sweeps differ (hysteresis) over {_list(width_n)}: the span '
                    + ('widens' if wider_n else 'does not widen') + ' with f')
    else:
        region_n = 'up and down sweeps agree everywhere (no hysteresis, no jump)'
    return Claim(
        '1', 'Larger dynamic load f raises the resonance peak and widens the unstable region '
             '(no control).',
        verdict,
        f'peak {"rises" if rises_a else "does not rise"} with f ({_list(peaks_a)}); '
        f'{region_a}.',
        f'peak {"rises" if rises_n else "does not rise"} with f ({_list(peaks_n)}); '
        f'{region_n}.',
        [_row(f'no control, f={f:g}', p) for f, p in zip(n['f'], ps)], PEAK_HEADER)


# ---- claim 2: kf, under every reading ---------------------------------------------------------

def _measure2(cases):
    readings = {}
    for control in ('no control', 'baseline control'):
        for eta_name in ETA_READINGS:
            readings[f'{control}, {eta_name}'] = [
                _peaks(cases[_kf_label(control, kf, eta_name)]) for kf in KF]
    return {'kf': list(KF), 'claimed': list(KF_CLAIMED), 'tol': KF_VALUE_TOL,
            'main': f'no control, {next(iter(ETA_READINGS))}', 'readings': readings}


METHODS = {'study': "study's formula", 'harmonic_balance': 'harmonic balance',
           'numeric': 'simulation (half peak-to-peak)',
           'first_harmonic': 'simulation (first harmonic)'}


def _judge_kf(ps, method, claimed, tol):
    """Judge one reading and one amplitude: trend, values, narrowing, verdict."""
    a = [p[method] for p in ps]
    finite = all(math.isfinite(v) for v in a)
    trend = finite and _decreasing(a)
    dev = max(abs(v - c) for v, c in zip(a, claimed)) if finite else math.inf
    values = dev <= tol
    jump = 'jump_numeric' if method in ('numeric', 'first_harmonic') else 'jump_study'
    widths = [p[jump] for p in ps] if method != 'harmonic_balance' else None
    narrows = bool(widths) and widths[-1] > widths[0]
    parts = [trend, values, narrows]
    verdict = 'holds' if all(parts) else ('partly holds' if trend else 'does not hold')
    return {'peaks': a, 'trend': bool(trend), 'max_dev': dev, 'values': bool(values),
            'widths': widths, 'narrows': bool(narrows), 'verdict': verdict}


def _compose2(n):
    kf, claimed, tol = n['kf'], n['claimed'], n['tol']
    table, judged = [], {}
    for reading, ps in n['readings'].items():
        for method, mname in METHODS.items():
            j = _judge_kf(ps, method, claimed, tol)
            judged[(reading, method)] = j
            table.append((reading, mname, *j['peaks'], j['max_dev'], j['trend'], j['values'],
                          j['narrows'] if j['widths'] is not None else math.nan, j['verdict']))
    main = n['main']
    ja, jn = judged[(main, 'study')], judged[(main, 'numeric')]
    verdict = ('holds' if ja['verdict'] == jn['verdict'] == 'holds' else
               'partly holds' if ja['trend'] or jn['trend'] else 'does not hold')

    def sentence(j, name):
        trend = 'falls' if j['trend'] else 'does not fall monotonically'
        vals = ', '.join(f'kf={k:g}: {v:.3f} (claimed {c:g})'
                         for k, v, c in zip(kf, j['peaks'], claimed))
        values = (f'the values match the table to {j["max_dev"]:.3f}' if j['values'] else
                  f'the values miss the table by up to {j["max_dev"]:.3f} (more than {tol:g})')
        if j['widths'] is None:
            region = ''
        elif not any(j['widths']):
            region = '; no multi-valued region at any kf, so no stable region to narrow'
        else:
            region = (f'; the multi-valued region ({_list(j["widths"], ".4f")}) '
                      + ('widens, so the stable region narrows' if j['narrows'] else
                         'does not widen, so the stable region does not narrow'))
        return f'{name}: the peak {trend} with kf ({vals}); {values}{region}'

    drop = {m: (1.0 - judged[(main, m)]['peaks'][-1] / judged[(main, m)]['peaks'][0]) * 100.0
            for m in ('study', 'numeric', 'first_harmonic')}
    # The formula's accuracy is judged on the quantity it computes: the first harmonic.
    faster = drop['first_harmonic'] > drop['study']
    numeric = sentence(jn, 'Simulation (half peak-to-peak)') + (
        f'. From kf = {kf[0]:g} to {kf[-1]:g} the simulated peak falls {drop["numeric"]:.1f} % '
        f'(half peak-to-peak), its first harmonic {drop["first_harmonic"]:.1f} %, '
        f"the formula's {drop['study']:.1f} %"
        + (': the first harmonic falls faster than the formula says (the mesh-stiffness '
           'modulation acting on the static deflection forces with kf*g(xe), not kf*f0*w0^2)'
           if faster else '') + '.')
    counts = {}
    for (reading, method), j in judged.items():
        counts[j['verdict']] = counts.get(j['verdict'], 0) + 1
    closest = min(judged.items(), key=lambda kv: kv[1]['max_dev'])
    readings = (f' Under every reading ({len(n["readings"])} readings x {len(METHODS)} '
                'amplitudes, table below): '
                + ', '.join(f'{c} {v}' for v, c in sorted(counts.items()))
                + f"; closest to the table's values: {closest[0][0]}, "
                f'{METHODS[closest[0][1]]} (off by up to {closest[1]["max_dev"]:.3f}).')
    return Claim(
        '2', 'Peak amplitude vs kf: 0.1 -> 1.25, 0.2 -> 1.20, 0.3 -> 1.15; larger kf slightly '
             'lowers the amplitude but narrows the stable region.',
        verdict, f'Reading: {main}. ' + sentence(ja, "The study's formula") + '.',
        numeric + readings, table,
        ('reading', 'amplitude', *(f'peak kf={k:g}' for k in kf), 'max |peak - table|',
         'falls with kf', 'values match', 'region narrows', 'verdict'))


# ---- claim 3: g1 ------------------------------------------------------------------------------

G1 = (-0.2, -0.1, 0.0, 0.1, 0.2, 0.3)


def _measure3(cases):
    return {'g1': list(G1), 'cases': [_peaks(cases[f'g1={g}']) for g in G1]}


def _compose3(n):
    g1, ps = n['g1'], n['cases']
    i0 = g1.index(0.0)
    ref = ps[i0]
    pos = [p for g, p in zip(g1, ps) if g > 0]
    neg = [p for g, p in zip(g1, ps) if g < 0]
    parts = {}
    for method, sig in (('study', 'sigma_study'), ('numeric', 'sigma_numeric')):
        parts[method] = (all(p[method] < ref[method] for p in pos),
                         all(p[sig] < ref[sig] for p in pos),
                         # no bounded peak (JSON: null) counts as raised
                         all(not math.isfinite(p[method]) or p[method] > ref[method]
                             for p in neg))
    ok_a, ok_n = all(parts['study']), all(parts['numeric'])

    def text(method, sig):
        lower, left, raises = parts[method]
        return ('positive g1 ' + ('lowers' if lower else 'does not always lower') + ' the peak '
                'and ' + ('shifts' if left else 'does not always shift') + ' it to lower '
                'frequency; negative g1 ' + ('raises' if raises else 'does not always raise')
                + ' it: peak ' + ', '.join(
                    f'g1={g}: {p[method]:.3f} at sigma {p[sig]:+.4f}' if math.isfinite(p[method])
                    else f'g1={g}: unbounded (N <= 0)' for g, p in zip(g1, ps)) + '.')
    return Claim(
        '3', 'Positive g1 lowers the amplitude and shifts the peak to lower frequency; negative '
             'g1 raises it (other parameters at the baseline: g2 = 0.1, tau = T/9).',
        _verdict(ok_a, ok_n), text('study', 'sigma_study'), text('numeric', 'sigma_numeric'),
        [_row(f'g1={g}', p) for g, p in zip(g1, ps)], PEAK_HEADER)


# ---- claim 4: recommended ranges --------------------------------------------------------------

def _measure4(cases):
    def red(label, ref):
        return [_pct(cases[label].peak[m][1], cases[ref].peak[m][1]) for m in ('study',
                                                                               'numeric')]
    return {
        'g1': {str(g): red(f'g1={g}', 'g1=0.0') for g in (0.1, 0.2, 0.3)},
        'g2': {str(g): red(f'g2={g}', 'g2=0.0') for g in (-0.2, -0.15, -0.1)},
        'tau_d': {f'{t:.4f}': red(f'tau_d={t:.3f}T', 'g1=0.0') for t in TAU_GRID},
        'tau_v': {str(g2): {f'{t:.4f}': red(f'g2={g2}, tau_v={t:.3f}T', 'g2=0.0')
                            for t in TAU_GRID} for g2 in (0.1, -0.1)},
        'ranges': {'g1': [10.0, 30.0], 'g2': [15.0, 25.0], 'tau_d': [0.25, 1 / 3],
                   'tau_v': [0.5, 0.75]}}


def _compose4(n):
    rg = n['ranges']
    out = {}
    for i, method in enumerate(('formula', 'numeric')):
        g1 = [v[i] for v in n['g1'].values()]
        g2 = [v[i] for v in n['g2'].values()]
        best_d = max(n['tau_d'], key=lambda t: n['tau_d'][t][i])
        best_v = {g2s: max(v, key=lambda t: v[t][i]) for g2s, v in n['tau_v'].items()}
        out[method] = {
            'g1': (min(g1), max(g1), all(rg['g1'][0] <= r <= rg['g1'][1] for r in g1)),
            'g2': (min(g2), max(g2), all(rg['g2'][0] <= r <= rg['g2'][1] for r in g2)),
            'tau_d': (float(best_d), rg['tau_d'][0] <= float(best_d) <= rg['tau_d'][1] + 1e-9),
            'tau_v': ({k: float(t) for k, t in best_v.items()},
                      all(rg['tau_v'][0] <= float(t) <= rg['tau_v'][1] for t in best_v.values()))}
    flags = {m: [o['g1'][2], o['g2'][2], o['tau_d'][1], o['tau_v'][1]] for m, o in out.items()}
    verdict = _verdict(all(flags['formula']), all(flags['numeric']))
    if verdict == 'does not hold' and any(any(f) for f in flags.values()):
        verdict = 'partly holds'

    def where(lo, hi, rng):
        if lo >= rng[0] and hi <= rng[1]:
            return 'within'
        if lo > rng[1]:
            return 'above'
        if hi < rng[0]:
            return 'below'
        return 'partly outside'

    def text(m):
        o = out[m]
        bv = o['tau_v'][0]
        depends = len(set(bv.values())) > 1
        s = (f'g1 0.1..0.3 lowers the peak {o["g1"][0]:.1f}..{o["g1"][1]:.1f} % '
             f'({where(o["g1"][0], o["g1"][1], rg["g1"])} the claimed 10-30 %); g2 -0.2..-0.1 '
             f'{o["g2"][0]:.1f}..{o["g2"][1]:.1f} % ({where(o["g2"][0], o["g2"][1], rg["g2"])} '
             f'the claimed 15-25 %); best tau_d {o["tau_d"][0]:.3f}T ('
             + ('in' if o['tau_d'][1] else 'outside') + ' T/4..T/3); best tau_v '
             + ', '.join(f'{t:.3f}T with g2 = {g}' for g, t in bv.items())
             + (' (in T/2..3T/4)' if o['tau_v'][1] else ' (not all in T/2..3T/4)'))
        if depends:
            s += ('. The best tau_v depends on the sign of g2 (the first-harmonic damping is '
                  'eta*w0 - w0*g2*cos(w0*tau_v) + g1*sin(w0*tau_d): a negative g2 damps most '
                  'where cos(w0*tau_v) > 0, a positive g2 where it is < 0)')
        return s + '.'
    rows = [(f'g1={g}', *v) for g, v in n['g1'].items()]
    rows += [(f'g2={g}', *v) for g, v in n['g2'].items()]
    rows += [(f'tau_d={float(t):.3f}T', *v) for t, v in n['tau_d'].items()]
    for g2, v in n['tau_v'].items():
        rows += [(f'g2={g2}, tau_v={float(t):.3f}T', *r) for t, r in v.items()]
    return Claim(
        '4', 'Recommended ranges: g1 0.1..0.3 lowers the amplitude 10-30 %; g2 -0.2..-0.1 lowers '
             'it 15-25 %; tau_d best at T/4 (range T/4..T/3); tau_v T/2..3T/4, longer delays '
             'more stable.',
        verdict, 'peak reduction vs the same case with that gain 0: ' + text('formula'),
        text('numeric'), rows,
        ('case', 'peak reduction % (study formula)', 'peak reduction % (numeric)'))


# ---- claim 5: time domain ---------------------------------------------------------------------

def _measure5():
    from gear_ros.core.dde import solve
    from gear_ros.core.sweep import steady_amplitude
    out = {}
    for name in ('none', 'optimal', 'poor'):
        plant, ctrl = load_scenario(name)
        r = solve(plant, ctrl, periods=400)
        if r.status == 'diverged':
            amp = amp_early = math.nan
        else:
            amp, _ = steady_amplitude(r.t, r.x, plant.forcing_period, 20)
            amp_early, _ = steady_amplitude(r.t[: r.t.size // 2], r.x[: r.x.size // 2],
                                            plant.forcing_period, 20)
        out[name] = {'status': r.status, 'amplitude': amp, 'amplitude_early': amp_early,
                     'max_abs': float(np.nanmax(np.abs(r.x))),
                     'N': float(ms.coefficients(plant, ctrl, 0.0, 'study')[1][0])}
    return out


SETTLED = 1e-3          # relative change between periods 180-200 and 380-400: "settled"


def _compose5(n):
    none, opt, poor = n['none'], n['optimal'], n['poor']

    def settled(r):
        return (math.isfinite(r['amplitude']) and abs(r['amplitude'] - r['amplitude_early'])
                < SETTLED * r['amplitude'])
    sustained = settled(none) and none['amplitude'] > 0.1
    small = settled(opt) and opt['amplitude'] < none['amplitude']
    diverged = poor['status'] == 'diverged'
    verdict = _share((sustained, small, diverged))
    n_text = ', '.join(f'{k} {n[k]["N"]:.4f}' for k in ('none', 'optimal', 'poor'))
    unstable = [k for k in ('none', 'optimal', 'poor') if n[k]['N'] <= 0.0]
    analytic = (f'first-harmonic damping N: {n_text}'
                + (f' (N <= 0 for {", ".join(unstable)}: the study\'s formula has no bounded '
                   'steady state there, its proxy calls the equilibrium unstable)' if unstable
                   else ' (N > 0 for all three: the formula predicts a bounded response for '
                   'each)') + '.')

    def state(name, r):
        if r['status'] == 'diverged':
            return f'{name}: diverged (max |x| {r["max_abs"]:.3g})'
        change = abs(r['amplitude'] - r['amplitude_early'])
        return (f'{name}: amplitude {r["amplitude"]:.4f}, '
                + ('settled' if settled(r) else 'not settled')
                + f' (change {change:.1e} between periods 180-200 and 380-400)')
    numeric = '; '.join(state(k, n[k]) for k in ('none', 'optimal'))
    if math.isfinite(opt['amplitude']) and math.isfinite(none['amplitude']):
        numeric += f'; optimal is {_pct(opt["amplitude"], none["amplitude"]):.1f} % lower'
    numeric += '; ' + state('poor', poor)
    if not diverged and math.isfinite(poor['amplitude']):
        numeric += (f': it does not diverge, it {"settles" if settled(poor) else "keeps"} '
                    f'at {poor["amplitude"] / none["amplitude"]:.1f}x the uncontrolled amplitude')
        if poor['amplitude'] > 2 * none['amplitude']:
            numeric += (' (a self-excited oscillation that the hardening cubic stiffness bounds; '
                        f'max |x| {poor["max_abs"]:.1f}'
                        + (', far outside the range of the cubic backlash fit'
                           if poor['max_abs'] > 2.0 else '') + ')')
    return Claim(
        '5', 'Time domain (RK4): no control keeps a sustained large oscillation; "optimal" '
             '(g1 = 0.2, g2 = -0.2, tau_d = T/4, tau_v = T/2) settles to a small stable limit '
             'cycle; "poor" (g1 = -0.2, g2 = 0.2, tau_d = tau_v = T/20) diverges.',
        verdict, analytic, numeric + '.',
        [(k, n[k]['status'], n[k]['amplitude_early'], n[k]['amplitude'], n[k]['max_abs'],
          n[k]['N']) for k in ('none', 'optimal', 'poor')],
        ('scenario', 'status', 'amplitude (periods 180-200)', 'amplitude (periods 380-400)',
         'max |x|', 'N (first-harmonic damping)'))


# ---- claim 6: applications table, automotive under every reading ------------------------------

def _fixed_sigma_reduction(case, ref):
    """Largest reduction at one detuning (sigma grid), controlled vs reference, in %."""
    a = np.fmax(*(s.amplitude for s in case.sweeps))
    r = np.fmax(*(s.amplitude for s in ref.sweeps))
    with np.errstate(all='ignore'):
        red = 100.0 * (1.0 - a / r)
    if not np.any(np.isfinite(red)):
        return math.nan, math.nan
    i = int(np.nanargmax(red))
    return float(red[i]), float(SIGMA[i])


def _measure6(cases):
    ref = cases['scenario none']
    presets = {}
    for name in ('automotive', 'industrial', 'aerospace'):
        c = cases[f'scenario {name}']
        presets[name] = {'formula': _pct(c.peak['study'][1], ref.peak['study'][1]),
                         'numeric': _pct(c.peak['numeric'][1], ref.peak['numeric'][1]),
                         'N': c.N}
    readings = {}
    for eta_name in ETA_READINGS:
        refs = {'no control': cases[_kf_label('no control', 0.2, eta_name)],
                'baseline control': cases[_kf_label('baseline control', 0.2, eta_name)]}
        for tv_name in AUTOMOTIVE_TAU_V:
            c = cases[_auto_label(tv_name, eta_name)]
            for ref_name, r in refs.items():
                fixed, at = _fixed_sigma_reduction(c, r)
                readings[f'tau_v {tv_name}, {eta_name}, against {ref_name}'] = {
                    'formula peak': _pct(c.peak['study'][1], r.peak['study'][1]),
                    'simulated peak': _pct(c.peak['numeric'][1], r.peak['numeric'][1]),
                    'simulated, one speed': fixed, 'sigma': at}
    return {'presets': presets, 'N_none': ref.N, 'peak_none': ref.peak['numeric'][1],
            'automotive_readings': readings, 'automotive_range': list(AUTOMOTIVE_RANGE)}


def _judge_reduction(r, rng):
    lo, hi = rng
    if not math.isfinite(r):
        return 'not defined (no bounded peak)'
    if lo < r <= hi:
        return 'holds'
    if r > hi:
        return 'larger than claimed'
    return 'direction holds, the figure does not' if r > 0 else 'does not hold'


def _compose6(n):
    claimed = {'automotive': 'up to 40 % lower resonance amplitude',
               'industrial': 'more stable, longer life', 'aerospace': 'better accuracy'}
    rng = n['automotive_range']
    rows, texts, verdicts = [], [], []
    for name, p in n['presets'].items():
        if name == 'automotive':
            v = _judge_reduction(p['numeric'], rng)
        else:
            v = 'holds' if p['numeric'] > 1 and p['N'] > n['N_none'] else 'does not hold'
        verdicts.append(v)
        rows.append((name, claimed[name], p['formula'], p['numeric'], p['N'], n['N_none']))
        texts.append(f'{name}: peak {p["numeric"]:.1f} % lower (numeric), {p["formula"]:.1f} % '
                     f'(formula), N {p["N"]:.4f} vs {n["N_none"]:.4f} uncontrolled [{v}]')
    overall = ('holds' if all(v == 'holds' for v in verdicts) else
               'does not hold' if all(v == 'does not hold' for v in verdicts) else 'partly holds')
    judged = {}
    for reading, r in n['automotive_readings'].items():
        for metric in ('formula peak', 'simulated peak', 'simulated, one speed'):
            judged[(reading, metric)] = _judge_reduction(r[metric], rng)
            rows.append(('automotive: ' + reading, metric, r[metric],
                         r['sigma'] if metric == 'simulated, one speed' else math.nan,
                         judged[(reading, metric)], ''))
    counts = {}
    for v in judged.values():
        counts[v] = counts.get(v, 0) + 1
    sims = [r['simulated peak'] for r in n['automotive_readings'].values()
            if math.isfinite(r['simulated peak'])]
    readings_text = (
        f' Automotive "up to 40 %" under every reading (tau_v {len(AUTOMOTIVE_TAU_V)} ways, '
        f'damping {len(ETA_READINGS)} ways, against no control or the baseline control, and '
        'three measures: formula peak, simulated peak, largest reduction at one speed; '
        f'"holds" = a reduction in {rng[0]:g}..{rng[1]:g} %): '
        + ', '.join(f'{c} {v}' for v, c in sorted(counts.items()))
        + (f'; the simulated peak reduction ranges {min(sims):.1f}..{max(sims):.1f} %' if sims
           else '') + '.')
    return Claim(
        '6', 'Applications table: automotive up to 40 % lower resonance amplitude; industrial '
             'more stable; aerospace better accuracy (marine: adaptive gains, not a preset).',
        overall, '; '.join(texts) + '.' + readings_text,
        'peak amplitude over sigma in -0.3..0.3 against the uncontrolled peak '
        f'{n["peak_none"]:.3f}. "Longer life" and "accuracy" are not quantities of this model; '
        'they are read as "lower peak, more first-harmonic damping".',
        rows, ('scenario / reading', 'claimed / measure', 'peak reduction % (formula) / %',
               'peak reduction % (numeric) / at sigma', 'N / verdict', 'N uncontrolled'))


def _claim_tau_v(taus=np.linspace(0.5, 0.75, 26)):
    """Exact spectral abscissa along tau_v over the study's range, for its g2 < 0 presets."""
    from gear_ros.core import stability
    rows = []
    for name in SCENARIOS:
        plant, ctrl = load_scenario(name)
        if not (ctrl.enabled and ctrl.g2 < 0.0):
            continue
        b = stability.batch_roots(plant, ctrl, taus.size, {'tau_v_T': taus})
        a = b.abscissa
        rows.append((name, ctrl.g2, float(a[0]), float(a[-1]), bool(np.all(np.diff(a) < 0)),
                     bool(np.all(b.n_unstable == 0))))
    improves = [r[4] for r in rows]
    verdict = ('holds' if all(improves) else 'partly holds' if any(improves)
               else 'does not hold')
    return Claim(
        '7', 'Longer velocity delays improve stability (tau_v in T/2..3T/4, g2 < 0).', verdict,
        'not a claim the formula decides (N only): judged by exact characteristic roots.',
        'spectral abscissa of the equilibrium (more negative = more stable) from tau_v = T/2 to '
        '3T/4: ' + ', '.join(f'{r[0]} {r[2]:+.4f} -> {r[3]:+.4f} ('
                             f'{"decreases throughout" if r[4] else "not monotone"}'
                             f'{", stable throughout" if r[5] else ", unstable somewhere"})'
                             for r in rows) + '.',
        rows, ('scenario', 'g2', 'abscissa at T/2', 'abscissa at 3T/4', 'decreasing',
               'stable throughout'))


def _claim_optimal(cases):
    """Compare the 'optimal' preset's numeric peak with every other controlled case."""
    opt = cases['scenario optimal'].peak['numeric'][1]
    ref = cases['scenario optimal']
    others, seen = [], {ref.ctrl}
    ordered = sorted(cases.items(), key=lambda lc: not lc[0].startswith('scenario '))
    for label, c in ordered:
        # The same plant (the study's baseline) and each controller once: the readings' extra
        # cases (other damping, other kf) and repeated settings are left out.
        if (c.plant == ref.plant and c.ctrl.enabled and c.ctrl not in seen and c.bounded
                and c.steady and math.isfinite(c.peak['numeric'][1])):
            seen.add(c.ctrl)
            others.append((label, c.peak['numeric'][1]))
    lower = sorted([(lab, a) for lab, a in others if a < opt], key=lambda r: r[1])
    verdict = 'holds' if not lower else 'does not hold'
    rows = [('scenario optimal', opt)] + lower[:8]
    return Claim(
        '8', "The 'optimal' setting (g1 = 0.2, g2 = -0.2, tau_d = T/4, tau_v = T/2) minimises "
             'the vibration.', verdict,
        f'formula peak at the optimal setting: {cases["scenario optimal"].peak["study"][1]:.4g}.',
        f'numeric peak {opt:.4g}; of {len(others)} other controlled settings evaluated, '
        f'{len(lower)} have a lower peak'
        + (': ' + ', '.join(f'{lab} {a:.4g}' for lab, a in lower[:5]) if lower else '') + '.',
        rows, ('setting', 'numeric peak'))


def proxy_misclassification(plant, ctrl, x_name, x_values, y_name, y_values):
    """
    Compare the study's equilibrium proxy ``N > 0`` with the exact characteristic roots.

    Returns
    -------
    dict
        ``share``: fraction of grid points where they disagree; ``proxy_stable_unstable``:
        points the proxy calls stable that have roots right of the axis; ``proxy_unstable_stable``:
        the converse; ``chart``: the exact :class:`stability.Chart`; ``N``: the proxy per point.

    """
    from gear_ros.core import stability
    ch = stability.chart(plant, ctrl, x_name, x_values, y_name, y_values)
    X, Y = np.meshgrid(ch.x, ch.y)
    N = np.empty(X.shape)
    for idx in np.ndindex(X.shape):
        c = with_updates(ctrl, **{x_name: float(X[idx]), y_name: float(Y[idx])})
        N[idx] = ms.coefficients(plant, c, 0.0, 'study')[1][0]
    exact = ch.n_unstable == 0
    proxy = N > 0.0
    return {'share': float(np.mean(exact != proxy)),
            'proxy_stable_unstable': int(np.sum(proxy & ~exact)),
            'proxy_unstable_stable': int(np.sum(~proxy & exact)), 'chart': ch, 'N': N,
            'points': int(exact.size)}


def design_check_search(plant=None, gains=13, delays=17, reach=2.0):
    """
    Judge the study's quick design check with exact roots over gains and both delays.

    Parameters
    ----------
    plant : PlantParams, optional
        Default: the baseline plant.
    gains : int
        Grid points per gain over ``reach`` times the check's half-axes (``|g1| <= reach r``,
        ``|g2| <= reach r / w0``, ``r^2`` its right-hand side).
    delays : int
        Grid points per delay over ``[0, 1] T``.
    reach : float
        How far beyond the check's ellipse the gains go.

    Returns
    -------
    dict
        ``settings``; ``passes``; ``stable``; ``pass_unstable`` (counterexamples to
        sufficiency) and ``fail_stable`` (to necessity), each with ``examples`` (up to five
        settings ``(g1, g2, tau_d_T, tau_v_T)``); ``sufficient`` and ``necessary``.

    """
    from gear_ros.core import stability
    plant = plant or load_scenario('baseline')[0]
    ctrl = ControllerParams()
    lhs, rhs, _ = ms.critical_gain_check(plant, ControllerParams(g1=0.0, g2=0.0))
    r = math.sqrt(rhs)
    g1 = np.linspace(-reach * r, reach * r, gains)
    g2 = np.linspace(-reach * r / plant.omega0, reach * r / plant.omega0, gains)
    td = np.linspace(0.0, 1.0, delays)
    G1, G2, TD, TV = (a.ravel() for a in np.meshgrid(g1, g2, td, td, indexing='ij'))
    grid = {'g1': G1, 'g2': G2, 'tau_d_T': TD, 'tau_v_T': TV}
    counts = stability.unstable_counts(plant, ctrl, G1.size, grid)
    passes = G1 ** 2 + (plant.omega0 * G2) ** 2 < rhs
    stable = counts == 0
    out = {'settings': int(G1.size), 'passes': int(passes.sum()), 'stable': int(stable.sum()),
           'rhs': rhs}
    for key, mask in (('pass_unstable', passes & ~stable), ('fail_stable', ~passes & stable)):
        idx = np.nonzero(mask)[0]
        # The most convincing examples: the smallest gains (deepest inside / nearest the check).
        order = idx[np.argsort(G1[idx] ** 2 + (plant.omega0 * G2[idx]) ** 2)]
        if key == 'fail_stable':
            order = order[::-1]
        out[key] = {'count': int(idx.size), 'examples': [
            (float(G1[i]), float(G2[i]), float(TD[i]), float(TV[i])) for i in order[:5]]}
    out['sufficient'] = out['pass_unstable']['count'] == 0
    out['necessary'] = out['fail_stable']['count'] == 0
    return out


def _claim_design(cases):
    from gear_ros.core import stability
    rows = []
    agree = 0
    for name in SCENARIOS:
        c = cases[f'scenario {name}']
        lhs, rhs, holds = ms.critical_gain_check(c.plant, c.ctrl)
        exact = stability.equilibrium_stability(c.plant, c.ctrl).stable
        agree += holds == exact
        rows.append((name, lhs, rhs, holds, c.N, exact))
    search = design_check_search()
    suff, nec = search['sufficient'], search['necessary']
    if suff and nec:
        verdict = 'holds'
    elif suff:
        verdict = 'holds only as a conservative sufficient condition'
    else:
        verdict = 'does not hold'
    ex = search['pass_unstable']['examples']
    ex_text = '; '.join(f'g1 = {e[0]:.3g}, g2 = {e[1]:.3g}, tau_d = {e[2]:.3g} T, tau_v = '
                        f'{e[3]:.3g} T' for e in ex[:2])
    analytic = (
        f'searched {search["settings"]} settings (gains up to twice the check\'s half-axes, both '
        f'delays 0..1 T) with exact characteristic roots: {search["passes"]} pass the check, '
        f'{search["pass_unstable"]["count"]} of those have an unstable equilibrium'
        + (f' (e.g. {ex_text})' if ex else '') + f', so it is '
        f'{"" if suff else "not "}sufficient; {search["fail_stable"]["count"]} settings fail it '
        f'yet are stable, so it is {"" if nec else "not "}necessary.')
    numeric = ('presets: ' + ', '.join(f'{r[0]} {"passes" if r[3] else "fails"} / '
                                       f'{"stable" if r[5] else "unstable"}' for r in rows)
               + f'; the check agrees with the exact verdict in {agree} of {len(rows)}.')
    proxy = proxy_summary()
    analytic += (" The study's equilibrium proxy N > 0 against the exact roots: wrong at "
                 + ', '.join(f'{100 * v["share"]:.1f} % of the {v["plane"]} plane '
                             f'({v["points"]} points, {v["range"]})' for v in proxy) + '.')
    return Claim(
        'design', 'Quick design check: g1^2 + (w0 g2)^2 < 4 w0^2 mu^2 + 9 d2^2 f0^4 avoids '
                  'instability.', verdict, analytic, numeric,
        rows, ('scenario', 'lhs', 'rhs', 'check passes', 'N', 'equilibrium stable (exact roots)'),
        numbers={'search': dict(search), 'agree': agree,
                 'presets': len(rows), 'proxy': proxy})


PROXY_PLANES = (('g1', (-1.0, 1.0), 'tau_d_T', (0.0, 1.0)),
                ('g2', (-1.0, 1.0), 'tau_v_T', (0.0, 1.0)))


def proxy_summary(grid=101):
    """Return, per plane (others at the baseline), the share where the proxy N > 0 is wrong."""
    plant, ctrl = load_scenario('baseline')
    out = []
    for x, xr, y, yr in PROXY_PLANES:
        r = proxy_misclassification(plant, ctrl, x, np.linspace(*xr, grid), y,
                                    np.linspace(*yr, grid))
        out.append({'plane': f'({x}, {y})', 'range': f'{x} in {xr[0]:g}..{xr[1]:g}, {y} in '
                    f'{yr[0]:g}..{yr[1]:g}', 'points': r['points'], 'share': r['share'],
                    'proxy_stable_unstable': r['proxy_stable_unstable'],
                    'proxy_unstable_stable': r['proxy_unstable_stable']})
    return out
