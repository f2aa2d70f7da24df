"""
Check the study's claims (MODEL.md) against its formula, harmonic balance and simulation.

Pure computation: the CLI renders the report.

Conventions, stated once: the peak is the largest steady amplitude over the detuning range
(numerically: the larger of the up and down continuation sweeps, refined by a parabola through
the three points around the maximum); "reduction" of a gain is measured against the same
configuration with that gain set to zero, other parameters at the study's baseline; the
multi-valued (jump) region is the detuning span with three positive roots (analytic) or where
the up and down sweeps differ by more than 1 % of the peak (numeric).
"""
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import math
import os

from gear_ros.core import multiple_scales as ms
from gear_ros.core.params import ControllerParams, NO_CONTROL, PlantParams, with_updates
from gear_ros.core.scenarios import load_scenario, SCENARIOS
from gear_ros.core.sweep import frequency_sweep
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
    error: dict = field(default_factory=dict)       # variant -> (max abs, peak rel.)
    sweeps: tuple = None
    bounded: bool = True                            # no sweep point diverged
    steady: bool = True                             # every sweep point periodic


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


def _refine_peak(sigma, a):
    i = int(np.nanargmax(a))
    if 0 < i < a.size - 1 and np.all(np.isfinite(a[i - 1:i + 2])):
        y0, y1, y2 = a[i - 1:i + 2]
        den = y0 - 2 * y1 + y2
        if den < 0:
            d = 0.5 * (y0 - y2) / den
            h = sigma[1] - sigma[0]
            return sigma[i] + d * h, y1 - 0.25 * (y0 - y2) * d
    return sigma[i], a[i]


def _jump_width_analytic(plant, ctrl, variant):
    r = ms.response(plant, ctrl, DENSE, variant)
    three = np.isfinite(r.amplitude).sum(axis=1) == 3
    return float(three.sum() * (DENSE[1] - DENSE[0]))


def evaluate(label, plant, ctrl, control='continuous'):
    """Peak, jump width and formula errors of one case, analytic and numeric."""
    case = Case(label, plant, ctrl)
    for variant in ms.VARIANTS:
        case.peak[variant] = ms.peak(plant, ctrl, variant)
        case.jump_width[variant] = _jump_width_analytic(plant, ctrl, variant)
    case.N = float(ms.coefficients(plant, ctrl, 0.0, 'study')[1][0])
    # Classified (a point that is not periodic has no steady amplitude: NaN), without the
    # multipliers, which no claim reads.
    up = frequency_sweep(plant, ctrl, SIGMA, 'up', control, stability=False, **SWEEP_SETTINGS)
    down = frequency_sweep(plant, ctrl, SIGMA, 'down', control, stability=False,
                           **SWEEP_SETTINGS)
    case.sweeps = (up, down)
    both = np.fmax(up.amplitude, down.amplitude)
    case.bounded = not any('diverged' in sw.response for sw in (up, down))
    case.steady = bool(up.steady.all() and down.steady.all())
    case.peak['numeric'] = _refine_peak(SIGMA, both) if np.any(np.isfinite(both)) else (
        math.nan, math.nan)
    a_peak = case.peak['numeric'][1]
    differ = np.abs(up.amplitude - down.amplitude) > 0.01 * a_peak
    case.jump_width['numeric'] = float(differ.sum() * (SIGMA[1] - SIGMA[0]))
    for variant in ms.VARIANTS:
        r = ms.response(plant, ctrl, SIGMA, variant)
        errs = []
        for sweep in (up, down):
            nearest = np.nanmin(np.abs(r.amplitude - sweep.amplitude[:, None]), axis=1)
            errs.append(np.nanmax(nearest))
        a_formula = case.peak[variant][1]
        case.error[variant] = (float(max(errs)), float((a_formula - a_peak) / a_peak))
    return case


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


def check_claims(progress=_no_progress, workers=None):
    """Evaluate every claim of MODEL.md; return ``(claims, cases)``."""
    base_plant, base_ctrl = load_scenario('baseline')
    jobs = []
    for f in (0.1, 0.2, 0.3):
        jobs.append((f'no control, f={f}', with_updates(base_plant, f=f), NO_CONTROL))
    for kf in (0.1, 0.2, 0.3):
        jobs.append((f'no control, kf={kf}', with_updates(base_plant, kf=kf), NO_CONTROL))
    for g1 in (-0.2, -0.1, 0.0, 0.1, 0.2, 0.3):
        jobs.append((f'g1={g1}', base_plant, with_updates(base_ctrl, g1=g1)))
    for g2 in (-0.2, -0.15, -0.1, 0.0, 0.1):
        jobs.append((f'g2={g2}', base_plant, with_updates(base_ctrl, g2=g2)))
    tau_grid = (0.05, 1 / 9, 0.2, 0.25, 0.3, 1 / 3, 0.4, 0.5, 0.6, 0.75, 0.9)
    for tau in tau_grid:
        jobs.append((f'tau_d={tau:.3f}T', base_plant, with_updates(base_ctrl, tau_d_T=tau)))
    for g2 in (0.1, -0.1):
        for tau in tau_grid:
            jobs.append((f'g2={g2}, tau_v={tau:.3f}T', base_plant,
                         with_updates(base_ctrl, g2=g2, tau_v_T=tau)))
    for name in SCENARIOS:
        jobs.append((f'scenario {name}',) + load_scenario(name))
    cases = evaluate_many(jobs, progress, workers)

    claims = [_claim1(cases), _claim2(cases), _claim3(cases), _claim4(cases, tau_grid),
              _claim5(), _claim6(cases), _claim_tau_v(), _claim_optimal(cases),
              _claim_design(cases)]
    return claims, cases


def _rows(cases, labels):
    rows = []
    for lab in labels:
        c = cases[lab]
        rows.append((lab, c.peak['study'][1], c.peak['harmonic_balance'][1], c.peak['numeric'][1],
                     c.peak['study'][0], c.peak['numeric'][0], c.jump_width['study'],
                     c.jump_width['numeric']))
    return rows


PEAK_HEADER = ('case', 'peak (study)', 'peak (harm. bal.)', 'peak (numeric)',
               'sigma_peak (study)', 'sigma_peak (numeric)', 'jump width (study)',
               'jump width (numeric)')


def _increasing(values):
    return all(b > a for a, b in zip(values, values[1:]))


def _verdict(analytic_ok, numeric_ok):
    if analytic_ok and numeric_ok:
        return 'holds'
    if analytic_ok or numeric_ok:
        return 'partly holds'
    return 'does not hold'


def _claim1(cases):
    labels = [f'no control, f={f}' for f in (0.1, 0.2, 0.3)]
    rows = _rows(cases, labels)
    peaks_a = [r[1] for r in rows]
    peaks_n = [r[3] for r in rows]
    width_a = [r[6] for r in rows]
    width_n = [r[7] for r in rows]
    rises = _increasing(peaks_a) and _increasing(peaks_n)
    wider = width_a[-1] > width_a[0] and width_n[-1] > width_n[0]
    verdict = 'holds' if rises and wider else ('partly holds' if rises or wider
                                               else 'does not hold')
    return Claim(
        '1', 'Larger dynamic load f raises the resonance peak and widens the unstable region '
             '(no control).',
        verdict,
        f'peak rises with f ({", ".join(f"{p:.3f}" for p in peaks_a)}); the study\'s formula '
        f'has three roots (an unstable branch) over a detuning span of '
        f'{", ".join(f"{w:.4f}" for w in width_a)} for f = 0.1, 0.2, 0.3'
        + ('' if any(width_a) else ': with d2 = 0.01604 the curve bends too little for an '
           'unstable branch, so there is no unstable region to widen') + '.',
        f'peak rises with f ({", ".join(f"{p:.3f}" for p in peaks_n)}); up and down sweeps '
        f'differ (hysteresis) over {", ".join(f"{w:.3f}" for w in width_n)}.',
        rows, PEAK_HEADER)


def _claim2(cases):
    labels = [f'no control, kf={kf}' for kf in (0.1, 0.2, 0.3)]
    rows = _rows(cases, labels)
    claimed = (1.25, 1.20, 1.15)
    lower_a = rows[2][1] < rows[0][1]
    lower_n = rows[2][3] < rows[0][3]
    text_a = ', '.join(f'kf={kf}: {r[1]:.3f} (claimed {c})' for kf, r, c in
                       zip((0.1, 0.2, 0.3), rows, claimed))
    text_n = ', '.join(f'kf={kf}: {r[3]:.3f}' for kf, r in zip((0.1, 0.2, 0.3), rows))
    return Claim(
        '2', 'Peak amplitude vs kf: 0.1 -> 1.25, 0.2 -> 1.20, 0.3 -> 1.15; larger kf slightly '
             'lowers the amplitude but narrows the stable region.',
        'partly holds' if (lower_a and lower_n) else 'does not hold',
        f"the trend holds but not the values: {text_a}. The formula's jump region is "
        f'{", ".join(f"{r[6]:.4f}" for r in rows)} (no narrowing of the stable region: a '
        'smaller forcing term makes the curve less bent).',
        f'{text_n}; hysteresis span {", ".join(f"{r[7]:.3f}" for r in rows)}. The amplitude '
        'falls faster with kf than the formula says: the mesh-stiffness modulation acting on '
        'the static deflection forces with kf*f0, not kf*f0*w0^2.',
        rows, PEAK_HEADER)


def _claim3(cases):
    labels = [f'g1={g}' for g in (-0.2, -0.1, 0.0, 0.1, 0.2, 0.3)]
    rows = _rows(cases, labels)
    i0 = 2
    pos = rows[3:]
    neg = rows[:2]
    ok_a = (all(r[1] < rows[i0][1] for r in pos) and all(r[4] < rows[i0][4] for r in pos)
            and all(r[1] > rows[i0][1] for r in neg))
    ok_n = (all(r[3] < rows[i0][3] for r in pos) and all(r[5] < rows[i0][5] for r in pos)
            and all(r[3] > rows[i0][3] for r in neg))
    return Claim(
        '3', 'Positive g1 lowers the amplitude and shifts the peak to lower frequency; negative '
             'g1 raises it (other parameters at the baseline: g2 = 0.1, tau = T/9).',
        _verdict(ok_a, ok_n),
        'peak ' + ', '.join(f'{r[0]}: {r[1]:.3f} at sigma {r[4]:+.4f}' for r in rows) + '.',
        'peak ' + ', '.join(f'{r[0]}: {r[3]:.3f} at sigma {r[5]:+.4f}' for r in rows) + '.',
        rows, PEAK_HEADER)


def _claim4(cases, tau_grid):
    ref_g1 = cases['g1=0.0']
    red = {g: (_pct(cases[f'g1={g}'].peak['study'][1], ref_g1.peak['study'][1]),
               _pct(cases[f'g1={g}'].peak['numeric'][1], ref_g1.peak['numeric'][1]))
           for g in (0.1, 0.2, 0.3)}
    ref_g2 = cases['g2=0.0']
    red2 = {g: (_pct(cases[f'g2={g}'].peak['study'][1], ref_g2.peak['study'][1]),
                _pct(cases[f'g2={g}'].peak['numeric'][1], ref_g2.peak['numeric'][1]))
            for g in (-0.2, -0.15, -0.1)}
    tau_d = [(t, cases[f'tau_d={t:.3f}T']) for t in tau_grid]
    best_d_a = min(tau_d, key=lambda tc: tc[1].peak['study'][1])[0]
    best_d_n = min(tau_d, key=lambda tc: tc[1].peak['numeric'][1])[0]
    tau_v = {g2: [(t, cases[f'g2={g2}, tau_v={t:.3f}T']) for t in tau_grid] for g2 in (0.1, -0.1)}
    best_v = {g2: (min(v, key=lambda tc: tc[1].peak['study'][1])[0],
                   min(v, key=lambda tc: tc[1].peak['numeric'][1])[0]) for g2, v in tau_v.items()}
    in_g1 = tuple(all(10 <= r[i] <= 30 for r in red.values()) for i in (0, 1))
    in_g2 = tuple(all(15 <= r[i] <= 25 for r in red2.values()) for i in (0, 1))
    d_ok = 0.25 <= best_d_a <= 1 / 3 + 1e-9, 0.25 <= best_d_n <= 1 / 3 + 1e-9
    v_ok = all(0.5 <= b[0] <= 0.75 for b in best_v.values()), all(0.5 <= b[1] <= 0.75 for b in
                                                                  best_v.values())
    verdict = _verdict(all(x[0] for x in (in_g1, in_g2, d_ok, v_ok)),
                       all(x[1] for x in (in_g1, in_g2, d_ok, v_ok)))
    if verdict == 'does not hold' and any(any(x) for x in (in_g1, in_g2, d_ok, v_ok)):
        verdict = 'partly holds'
    rows = [(f'g1={g}', a, n) for g, (a, n) in red.items()]
    rows += [(f'g2={g}', a, n) for g, (a, n) in red2.items()]
    rows += [(f'tau_d={t:.3f}T', _pct(c.peak['study'][1], ref_g1.peak['study'][1]),
              _pct(c.peak['numeric'][1], ref_g1.peak['numeric'][1])) for t, c in tau_d]
    for g2, v in tau_v.items():
        rows += [(f'g2={g2}, tau_v={t:.3f}T', _pct(c.peak['study'][1], ref_g2.peak['study'][1]),
                  _pct(c.peak['numeric'][1], ref_g2.peak['numeric'][1])) for t, c in v]
    bv = '; '.join(f'with g2={g2}: best tau_v {b[0]:.3f}T (formula), {b[1]:.3f}T (numeric)'
                   for g2, b in best_v.items())
    return Claim(
        '4', 'Recommended ranges: g1 0.1..0.3 lowers the amplitude 10-30 %; g2 -0.2..-0.1 lowers '
             'it 15-25 %; tau_d best at T/4 (range T/4..T/3); tau_v T/2..3T/4, longer delays '
             'more stable.',
        verdict,
        'peak reduction vs the same case with that gain 0: '
        + ', '.join(f'g1={g}: {r[0]:.1f} %' for g, r in red.items()) + '; '
        + ', '.join(f'g2={g}: {r[0]:.1f} %' for g, r in red2.items())
        + f'; best tau_d {best_d_a:.3f}T; {bv}.',
        ', '.join(f'g1={g}: {r[1]:.1f} %' for g, r in red.items()) + '; '
        + ', '.join(f'g2={g}: {r[1]:.1f} %' for g, r in red2.items())
        + f'; best tau_d {best_d_n:.3f}T. The best tau_v depends on the sign of g2 '
        '(the first-harmonic damping is eta*w0 - w0*g2*cos(w0*tau_v) + g1*sin(w0*tau_d): '
        'a negative g2 damps most at tau_v -> 0 or T, a positive g2 at T/2).',
        rows, ('case', 'peak reduction % (study formula)', 'peak reduction % (numeric)'))


def _claim5():
    from gear_ros.core.dde import solve
    from gear_ros.core.sweep import steady_amplitude
    rows = []
    results = {}
    for name in ('none', 'optimal', 'poor'):
        plant, ctrl = load_scenario(name)
        r = solve(plant, ctrl, periods=400)
        amp, mean = steady_amplitude(r.t, r.x, plant.forcing_period, 20)
        amp_early, _ = steady_amplitude(r.t[: r.t.size // 2], r.x[: r.x.size // 2],
                                        plant.forcing_period, 20)
        n = ms.coefficients(plant, ctrl, 0.0, 'study')[1][0]
        results[name] = (r.status, amp, amp_early, float(np.abs(r.x).max()), n)
        rows.append((name, r.status, amp_early, amp, float(np.abs(r.x).max()), n))
    none, opt, poor = results['none'], results['optimal'], results['poor']
    settled = abs(opt[1] - opt[2]) < 1e-3 * opt[1]
    small = opt[1] < none[1]
    diverged = poor[0] == 'diverged'
    verdict = 'holds' if (settled and small and diverged) else 'partly holds'
    return Claim(
        '5', 'Time domain (RK4): no control keeps a sustained large oscillation; "optimal" '
             '(g1 = 0.2, g2 = -0.2, tau_d = T/4, tau_v = T/2) settles to a small stable limit '
             'cycle; "poor" (g1 = -0.2, g2 = 0.2, tau_d = tau_v = T/20) diverges.',
        verdict,
        f'first-harmonic damping N: none {none[4]:.4f}, optimal {opt[4]:.4f}, poor {poor[4]:.4f}'
        ' (N < 0: the equilibrium of "poor" is unstable, the study\'s formula has no bounded '
        'steady state there).',
        f'none: amplitude {none[1]:.4f} (sustained); optimal: {opt[1]:.4f}, '
        f'{_pct(opt[1], none[1]):.1f} % lower, settled to {abs(opt[1] - opt[2]):.1e} between '
        f'periods 180-200 and 380-400; poor: {poor[0]}, '
        + ('' if diverged else
           f'it grows to a self-excited oscillation of amplitude {poor[1]:.2f} '
           f'({poor[1] / none[1]:.1f}x the uncontrolled one, max |x| {poor[3]:.1f}) and stays '
           'there: the hardening cubic stiffness bounds it, so in this model it does not '
           'diverge, although |x| >> 1 is far outside the range of the cubic backlash fit'),
        rows, ('scenario', 'status', 'amplitude (periods 180-200)',
               'amplitude (periods 380-400)', 'max |x|', 'N (first-harmonic damping)'))


def _claim6(cases):
    ref = cases['scenario none']
    rows = []
    texts = []
    claimed = {'automotive': 'up to 40 % lower resonance amplitude',
               'industrial': 'more stable, longer life', 'aerospace': 'better accuracy'}
    verdicts = []
    for name in ('automotive', 'industrial', 'aerospace'):
        c = cases[f'scenario {name}']
        ra = _pct(c.peak['study'][1], ref.peak['study'][1])
        rn = _pct(c.peak['numeric'][1], ref.peak['numeric'][1])
        rows.append((name, claimed[name], ra, rn, c.N, ref.N))
        texts.append(f'{name}: peak {rn:.1f} % lower (numeric), {ra:.1f} % (formula), '
                     f'N {c.N:.4f} vs {ref.N:.4f} uncontrolled')
        if name == 'automotive':
            v = ('holds' if 30 < rn <= 40 else
                 'direction holds, the figure does not' if rn > 0 else 'does not hold')
        else:
            v = 'holds' if rn > 1 and c.N > ref.N else 'does not hold'
        verdicts.append(v)
        texts[-1] += f' [{v}]'
    overall = ('holds' if all(v == 'holds' for v in verdicts) else
               'does not hold' if all(v == 'does not hold' for v in verdicts) else 'partly holds')
    return Claim(
        '6', 'Applications table: automotive up to 40 % lower resonance amplitude; industrial '
             'more stable; aerospace better accuracy (marine: adaptive gains, not a preset).',
        overall, '; '.join(texts) + '.',
        'peak amplitude over sigma in -0.3..0.3 against the uncontrolled peak '
        f'{ref.peak["numeric"][1]:.3f}. "Longer life" and "accuracy" are not quantities of '
        'this model; they are read as "lower peak, more first-harmonic damping".',
        rows, ('scenario', 'claimed', 'peak reduction % (formula)', 'peak reduction % (numeric)',
               'N', 'N uncontrolled'))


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
    others = [(label, c.peak['numeric'][1]) for label, c in cases.items()
              if label != 'scenario optimal' and c.ctrl.enabled and c.bounded and c.steady
              and math.isfinite(c.peak['numeric'][1])]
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
    return Claim(
        'design', 'Quick design check: g1^2 + (w0 g2)^2 < 4 w0^2 mu^2 + 9 d2^2 f0^4 avoids '
                  'instability.', verdict, analytic, numeric,
        rows, ('scenario', 'lhs', 'rhs', 'check passes', 'N', 'equilibrium stable (exact roots)'))
