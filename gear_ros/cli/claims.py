"""``gear-ros claims``: every claim of the study checked, as a Markdown report."""
import math
from pathlib import Path
import sys
import time

from gear_ros.cli import UsageError
from gear_ros.cli._common import progress

NAME = 'claims'
HELP = "check the study's claims against its formula, harmonic balance and simulation"


def add_arguments(parser):
    """Register the verb's options."""
    parser.add_argument('--out', type=Path, help='write the report here (default: stdout)')
    parser.add_argument('--workers', type=int, default=None,
                        help='processes for the sweeps (default: one per core)')
    parser.add_argument('--json', action='store_true',
                        help='print every claim and case as one JSON object (the numbers the '
                             'report and README figures are generated from)')
    parser.add_argument('--loop-seeds', type=int, default=None,
                        help='seeds per random loop in "does the control survive a realistic '
                             'loop?" (default: 8; 0 leaves the section out)')
    parser.add_argument('--readme', type=Path,
                        help='rewrite the generated blocks of this README (between '
                             '<!-- claims:begin NAME --> and <!-- claims:end NAME -->)')
    parser.add_argument('--from-json', type=Path, dest='from_json',
                        help='with --readme: take the numbers from this stored --json output '
                             'instead of computing them')


def _fmt(value):
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        if math.isnan(value):
            return 'n/a'
        if math.isinf(value):
            return 'unbounded'
        return f'{value:.4g}'
    return str(value)


def _table(header, rows):
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(_fmt(v) for v in row) + ' |' for row in rows]
    return lines


def render(claims, cases, seconds):
    """Return the Markdown report."""
    from gear_ros.core import study_check
    conventions = next(p for p in study_check.__doc__.split('\n\n')
                       if p.strip().startswith('Conventions'))
    out = ["# gear_ros: the study's claims, checked", '',
           "Each claim of `MODEL.md` is tested against the study's own multiple-scales formula "
           '(as written), against our harmonic balance about the feedback-shifted equilibrium, '
           'and against the numerical solution of the full delay equation (RK4, dt = 0.01, '
           'continuous delayed terms; up and down continuation sweeps over sigma in -0.3..0.3, '
           f'{study_check.SIGMA.size} points, steady state detected per point). Where the study '
           'and the mathematics disagree, the numbers below follow the mathematics. Every '
           'verdict and sentence is composed from the numbers.', '',
           '_' + ' '.join(conventions.split()) + '_', '',
           '| claim | verdict |', '|---|---|']
    out += [f'| {c.number}: {c.text} | **{c.verdict}** |' for c in claims]
    for c in claims:
        out += ['', f'## Claim {c.number}: {c.verdict}', '', f'> {c.text}', '',
                f'- Analytic: {c.analytic}', f'- Numeric: {c.numeric}', '']
        if c.table:
            out += _table(c.header, c.table)
    out += ['', '## Error of the analytic formulas against the numeric sweeps', '',
            'The formulas compute a first-harmonic amplitude, so their error is measured against '
            'the numeric first harmonic |X_1| (FFT of whole periods of the steady state); the '
            'same comparison against the numeric half peak-to-peak (which adds the higher '
            'harmonics) is beside it. Max abs error: the largest distance, over sigma, between a '
            'numeric amplitude (up or down sweep) and the nearest analytic root. Peak error: '
            '(analytic peak - numeric peak) / numeric peak. "unbounded": the formula has no '
            'bounded peak (N <= 0).', '']
    rows = []
    for label, case in cases.items():
        row = [label, case.peak['first_harmonic'][1], case.peak['numeric'][1]]
        for variant in ('study', 'harmonic_balance'):
            e = case.error[variant]
            row += [case.peak[variant][1], e['max_abs'], 100 * e['peak_rel'],
                    e['max_abs_half_p2p'], 100 * e['peak_rel_half_p2p']]
        rows.append(tuple(row))
    header = ['case', 'numeric peak (first harmonic)', 'numeric peak (half p2p)']
    for name in ('study', 'harm. bal.'):
        header += [f'{name} peak', f'{name} max abs err (first harmonic)',
                   f'{name} peak err % (first harmonic)', f'{name} max abs err (half p2p)',
                   f'{name} peak err % (half p2p)']
    out += _table(tuple(header), rows)
    finite = [r for r in rows if all(math.isfinite(v) for v in r[1:])]
    if finite:
        def mean(i):
            return sum(abs(r[i]) for r in finite) / len(finite)
        out += ['', f'Over the {len(finite)} cases with a bounded peak, the mean |peak error| '
                f"against the first harmonic is {mean(5):.1f} % for the study's formula and "
                f'{mean(10):.1f} % for harmonic balance (against the half peak-to-peak: '
                f'{mean(7):.1f} % and {mean(12):.1f} %).']
    out += ['', f'_Computed in {seconds:.0f} s by `gear-ros claims`._', '']
    return '\n'.join(out)


def _plain(value):
    """JSON-safe copy: numpy scalars to Python, NaN and inf to None, tuples to lists."""
    import numpy as np
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def as_json(claims, cases, seconds):
    """Return the claims and per-case numbers as a JSON-ready dict."""
    from gear_ros.core import peaks, study_check
    return _plain({
        'claims': [{'number': c.number, 'text': c.text, 'verdict': c.verdict,
                    'analytic': c.analytic, 'numeric': c.numeric, 'header': list(c.header),
                    'table': [list(r) for r in c.table], 'numbers': c.numbers}
                   for c in claims],
        'cases': [{'label': label, 'peak': {k: list(v) for k, v in c.peak.items()},
                   'jump_width': c.jump_width, 'N': c.N, 'bounded': c.bounded,
                   'steady': c.steady,
                   'error': {k: dict(v) for k, v in c.error.items()},
                   'refine': ({'method': c.refined.method, 'evaluations': c.refined.evaluations,
                               'bracket': c.refined.bracket,
                               'first_harmonic': c.refined.first_harmonic}
                              if c.refined else None)}
                  for label, c in cases.items()],
        'settings': {'sigma': [float(study_check.SIGMA[0]), float(study_check.SIGMA[-1]),
                               int(study_check.SIGMA.size)], 'xatol': peaks.XATOL,
                     **study_check.SWEEP_SETTINGS},
        'seconds': seconds})


def write_readme(path, data):
    """Rewrite the generated blocks of the README at ``path`` from claims JSON ``data``."""
    from gear_ros.cli import readme_blocks
    try:
        text = path.read_text()
    except OSError as exc:
        raise UsageError(f'cannot read {path}: {exc.strerror}') from None
    try:
        new = readme_blocks.rewrite(text, readme_blocks.blocks(data))
    except (KeyError, TypeError, ValueError) as exc:
        raise UsageError(f'{path}: {exc}') from None
    if new != text:
        path.write_text(new)
    return new != text


def _load_json(path):
    import json
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise UsageError(f'cannot read {path}: {exc.strerror}') from None
    except ValueError as exc:
        raise UsageError(f'{path} is not JSON: {exc}') from None
    if not (isinstance(data, dict) and isinstance(data.get('claims'), list)
            and isinstance(data.get('cases'), list)):
        raise UsageError(f'{path} is not a `gear-ros claims --json` output')
    return data


def run(args):
    """Run the verb."""
    from gear_ros.core.study_check import check_claims
    if args.out is not None and not args.out.parent.exists():
        raise UsageError(f'directory {args.out.parent} does not exist')
    if args.workers is not None and args.workers < 1:
        raise UsageError(f'--workers must be at least 1, got {args.workers}')
    seeds = 8 if args.loop_seeds is None else args.loop_seeds
    if seeds != 0 and not 2 <= seeds <= 1000:
        raise UsageError(f'--loop-seeds must be 0 or 2 to 1000, got {seeds}')
    if args.from_json is not None:
        if args.readme is None or args.json or args.out is not None:
            raise UsageError('--from-json goes with --readme only (it renders stored numbers)')
        data = _load_json(args.from_json)
        changed = write_readme(args.readme, data)
        print(f'{args.readme}: {"rewritten" if changed else "already up to date"}')
        return 0
    if args.readme is not None and not args.readme.is_file():
        raise UsageError(f'--readme {args.readme}: no such file')
    start = time.perf_counter()
    claims, cases = check_claims(progress=progress, workers=args.workers)
    if seeds:
        from gear_ros.loop import survival
        claims.append(survival.compose(survival.measure(seeds=seeds)))
    seconds = time.perf_counter() - start
    data = as_json(claims, cases, seconds) if (args.json or args.readme) else None
    if args.readme is not None:
        changed = write_readme(args.readme, data)
        print(f'{args.readme}: {"rewritten" if changed else "already up to date"}',
              file=sys.stderr)
    if args.json:
        import json
        text = json.dumps(data)
        if args.out is None:
            print(text)
        else:
            args.out.write_text(text)
        return 0
    report = render(claims, cases, seconds)
    if args.out is None:
        print(report)
    else:
        args.out.write_text(report)
        counts = {}
        for c in claims:
            counts[c.verdict] = counts.get(c.verdict, 0) + 1
        print(f'wrote {args.out}: ' + ', '.join(f'{n} {v}' for v, n in counts.items()))
    return 0
