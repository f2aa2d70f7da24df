"""
The README's figures, generated from ``gear-ros claims --json`` (never typed by hand).

The README holds blocks between marker comments::

    <!-- claims:begin NAME -->
    ...generated...
    <!-- claims:end NAME -->

:func:`blocks` formats every block from the claims JSON alone; :func:`rewrite` replaces the
blocks' contents in a README text and refuses a README whose markers are missing, unpaired or
unknown. ``gear-ros claims --from-json docs/claims.json --readme README.md`` (or ``make
readme``, which recomputes the JSON first) applies them.
"""
import math
import re

MARKER = re.compile(r'<!-- claims:(begin|end) ([a-z_-]+) -->')


def _num(value):
    """JSON null (NaN or inf) to NaN."""
    return math.nan if value is None else float(value)


def _cases(data):
    return {c['label']: c for c in data['cases']}


def _claims(data):
    return {c['number']: c for c in data['claims']}


def _verdicts(data):
    lines = ['| claim | verdict |', '|---|---|']
    for c in data['claims']:
        lines.append(f'| {c["number"]}: {c["text"]} | **{c["verdict"]}** |')
    return lines


def _median(values):
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def _formula_errors(cases, suffix=''):
    """Per case with a bounded peak: (label, study, harmonic balance) peak errors in %."""
    rows = []
    for c in cases.values():
        num = _num(c['peak']['numeric'][1])
        err_s = _num(c['error']['study']['peak_rel' + suffix])
        err_h = _num(c['error']['harmonic_balance']['peak_rel' + suffix])
        if all(math.isfinite(v) for v in (num, err_s, err_h)):
            rows.append((c['label'], 100 * err_s, 100 * err_h))
    return rows


def _findings(data):
    cases, claims = _cases(data), _claims(data)
    none = cases['scenario none']
    a_s, a_h, a_1, a_n = (_num(none['peak'][k][1])
                          for k in ('study', 'harmonic_balance', 'first_harmonic', 'numeric'))
    out = [f"- Uncontrolled peak: the study's formula gives {a_s:.3f}, our harmonic balance "
           f'(about the feedback-shifted equilibrium) {a_h:.3f}, both first-harmonic '
           f'amplitudes; the simulated first harmonic {a_1:.3f} (errors '
           f'{100 * (a_s / a_1 - 1):+.1f} % and {100 * (a_h / a_1 - 1):+.1f} %); the simulated '
           f'half peak-to-peak {a_n:.3f}.']
    rows = _formula_errors(cases)
    if rows:
        s = [abs(r[1]) for r in rows]
        h = [abs(r[2]) for r in rows]
        worst = sorted(rows, key=lambda r: -abs(r[2]))[:2]
        p2p = _formula_errors(cases, '_half_p2p')
        out.append(f'- Peak error against the simulated first harmonic over the {len(rows)} '
                   f"cases with a bounded peak: median |error| {_median(s):.1f} % for the study's "
                   f'formula (largest {max(s):.1f} %), {_median(h):.1f} % for harmonic balance '
                   f'(largest {max(h):.1f} %: '
                   + ', '.join(f'{r[0]} {r[2]:+.1f} %' for r in worst)
                   + '); against the half peak-to-peak, which the report lists beside it: '
                   f'{_median([abs(r[1]) for r in p2p]):.1f} % and '
                   f'{_median([abs(r[2]) for r in p2p]):.1f} %.')
    diffs = []
    for c in cases.values():
        ref, par = _num(c['peak']['numeric'][1]), _num(c['peak']['parabola'][1])
        if math.isfinite(ref) and math.isfinite(par) and ref > 0:
            diffs.append((100 * (par / ref - 1), c['label']))
    if diffs:
        big = max(diffs, key=lambda d: abs(d[0]))
        settings = data.get('settings', {})
        out.append(f'- Peaks are located by a golden-section search on sigma with '
                   f're-simulation (to {settings.get("xatol", math.nan):g} in sigma, each point '
                   'continued from its neighbour on the branch): the 3-point parabola it '
                   f'replaces is off by up to {big[0]:+.1f} % ({big[1]}), and by more than 1 % '
                   f'in {sum(abs(d[0]) > 1 for d in diffs)} of {len(diffs)} cases.')
    for number in ('1', '2', '3', '4', '5', '6', '7', '8', 'design', 'loop'):
        c = claims.get(number)
        if c is None:
            continue
        text = c['numeric'] if number not in ('6', 'design') else c['analytic']
        out.append(f'- Claim {number} ({c["verdict"]}): {text}')
    return out


BLOCKS = {'verdicts': _verdicts, 'findings': _findings}


def blocks(data):
    """Return ``{name: text}`` of every README block, formatted from the claims JSON."""
    return {name: '\n'.join(fn(data)) for name, fn in BLOCKS.items()}


def rewrite(readme, generated):
    """
    Return ``readme`` with each block's contents replaced by ``generated[name]``.

    Raises ``ValueError`` (one line) for a marker without its partner, nested or unknown
    blocks, or a generated block the README has no markers for.
    """
    out, pos, open_name, seen = [], 0, None, set()
    for m in MARKER.finditer(readme):
        kind, name = m.group(1), m.group(2)
        if name not in generated:
            raise ValueError(f'README block {name!r} is not generated (known: '
                             f'{", ".join(sorted(generated))})')
        if kind == 'begin':
            if open_name is not None:
                raise ValueError(f'README block {name!r} begins inside block {open_name!r}')
            if name in seen:
                raise ValueError(f'README block {name!r} appears twice')
            out.append(readme[pos:m.end()])
            open_name = name
        else:
            if open_name != name:
                raise ValueError(f'README block {name!r} ends without its begin marker')
            out.append('\n' + generated[name] + '\n')
            seen.add(name)
            open_name = None
        pos = m.start() if kind == 'end' else m.end()
    if open_name is not None:
        raise ValueError(f'README block {open_name!r} has no end marker')
    missing = sorted(set(generated) - seen)
    if missing:
        raise ValueError(f'README has no markers for block(s) {", ".join(missing)}')
    out.append(readme[pos:])
    return ''.join(out)


def extract(readme):
    """Return ``{name: contents}`` of the README's blocks (as :func:`rewrite` wrote them)."""
    found = {}
    for m in re.finditer(r'<!-- claims:begin ([a-z_-]+) -->\n(.*?)\n<!-- claims:end \1 -->',
                         readme, re.S):
        found[m.group(1)] = m.group(2)
    return found
