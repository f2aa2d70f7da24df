"""
``gear-ros analyze FILE.mcap``: vibration amplitude over time and around parameter changes.

Reads ``x`` (``position[0]``) of ``/gear/state`` against its header stamp (sim time, the
study's dimensionless time), the parameter timeline of ``/parameter_events`` and, when
recorded, the operating point the plant reports in ``/diagnostics`` (``sigma``, ``f0``, ``f``,
``kf``, profile segment: operating profiles). The run is cut at every parameter change.
Amplitude is the half peak-to-peak of x (mean: the mid-range) over whole forcing periods
``2 pi / (sqrt(d1) + sigma)`` (:func:`gear_ros.core.steady_amplitude`), with ``d1`` and
``sigma`` as set (by any node) in the recorded parameter events, else ``--d1``/``--sigma``,
else the :class:`~gear_ros.core.params.PlantParams` defaults (a recorder
started after the plant does not see its start-up values).

* windows: consecutive windows of ``--periods`` forcing periods within each segment;
* each change: *before* = the last ``--periods`` periods before it, *after* = the last
  ``--periods`` periods before the next change (or the end): the settled response, and the
  reduction ``100 (before - after) / before`` percent.

A parameter event is placed in sim time at the stamp of the first state message logged at or
after it (log times are the recorder's wall clock; the event's own stamp may use either clock).

The loop's chains (:mod:`gear_ros.io.state_series`): where the states carry the sensor's
measurement and the actuator's force, ``loop`` (for the whole run and per segment) compares
measured with true (``measurement_error_rms`` of ``x_measured - x``), applied with commanded
(``applied_error_rms``, same step) and gives the random load's RMS. ``--units`` (or
``--face-width-mm``) adds each figure in um, ms, Hz and N beside the dimensionless one
(``*_um``, ``*_ms``, ``*_hz``, ``*_N``) and the scales (``units``). ROS-free.
"""
import json
import math
import sys

from gear_ros import topics
from gear_ros.cli import UsageError
from gear_ros.cli._common import add_units_arguments, units_from_args
from gear_ros.io import bag_io
from gear_ros.io.state_series import loop_summary, read_state_series, with_physical
import numpy as np

NAME = 'analyze'
HELP = 'Amplitude of x from /gear/state over time and before/after each parameter change.'
PLANT_KEYS = ('d1', 'sigma')
JOINT_STATE = 'sensor_msgs/msg/JointState'
MAX_WINDOWS = 1_000_000          # amplitude windows per analysis
# A stamp more than STRAY_GAP_STEPS median steps away from the run's other stamps is a stray.
STRAY_GAP_STEPS = 10_000


def add_arguments(parser):
    """Add ``FILE.mcap [--plot f.png] [--json] [--periods N]``."""
    parser.add_argument('bag', metavar='FILE.mcap', help='a recording with /gear/state')
    parser.add_argument('--plot', metavar='F.png', help='save a plot of x and the amplitude')
    parser.add_argument('--json', action='store_true', help='print JSON instead of text')
    parser.add_argument('--periods', type=int, default=3, metavar='N',
                        help='forcing periods per amplitude window (default 3)')
    parser.add_argument('--d1', type=float, metavar='X',
                        help='plant d1 at the start if not recorded (default: PlantParams)')
    parser.add_argument('--sigma', type=float, metavar='X',
                        help='plant sigma at the start if not recorded (default: PlantParams)')
    add_units_arguments(parser)


def load_state(path):
    """Return (log_ns, t, x) arrays of ``/gear/state`` (t: header stamp in s)."""
    s = read_state_series(path)
    return s.log_ns, s.t, s.x


def load_series(path, series=None):
    """
    Return ``(series, strays)``: the recorded states sorted by stamp, strays left out.

    ``series``: the :class:`~gear_ros.io.state_series.StateSeries` of ``path`` if read already.
    """
    s = read_state_series(path) if series is None else series
    if np.any(np.diff(s.t) < 0):             # stamps out of order (e.g. a reset): sort by time
        s = s.select(np.argsort(s.t, kind='stable'))
    keep, strays = _kept(s.t)
    return (s if keep is None else s.select(keep)), strays


PLANT_STATUS = 'gear_plant: loop'
OPERATING = ('sigma', 'f0', 'f', 'kf')


def load_operating_points(path):
    """
    Return the plant's operating point over sim time from its ``/diagnostics``.

    One dict per plant status (``t``: its sim-time stamp, ``sigma``, ``f0``, ``f``, ``kf``,
    ``profile``, ``profile_segment``); empty when the recording has none (or an older plant).
    """
    summary = bag_io.describe(path)
    if summary.topic(topics.DIAGNOSTICS) is None:
        return []
    points = []
    for m in bag_io.iter_messages(path, topics=[topics.DIAGNOSTICS]):
        msg = m.message
        for status in msg.status:
            if status.name != PLANT_STATUS:
                continue
            values = {kv.key: kv.value for kv in status.values}
            try:
                point = {n: float(values[n]) for n in OPERATING}
            except (KeyError, ValueError):
                continue
            point['t'] = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            point['profile'] = values.get('profile', '')
            point['profile_segment'] = int(values.get('profile_segment', -1))
            points.append(point)
    points.sort(key=lambda p: p['t'])
    return points


def _period(plant):
    omega = math.sqrt(plant['d1']) + plant['sigma']
    return 2.0 * math.pi / omega if omega > 0.0 else math.nan


def _segments(changes, log_ns, t, initial=None):
    """Return (initial plant values, changes grouped per event message at their sim time)."""
    from gear_ros.core import PlantParams
    defaults = PlantParams()
    plant = {k: float(getattr(defaults, k)) for k in PLANT_KEYS}
    plant.update({k: float(v) for k, v in (initial or {}).items() if v is not None})
    boundaries = []
    for c in changes:
        if c.kind == 'deleted':
            continue
        i = int(np.searchsorted(log_ns, c.log_time_ns, side='left'))
        if c.kind == 'new' or i == 0:
            # declared at start-up, or set before the first state sample: initial values
            if c.name in PLANT_KEYS and isinstance(c.value, (int, float)):
                plant[c.name] = float(c.value)
            continue
        t_c = float(t[min(i, len(t) - 1)]) if i < len(t) else math.inf
        if boundaries and boundaries[-1]['log_time_ns'] == c.log_time_ns:
            boundaries[-1]['set'].append((c.node, c.name, c.value))
        else:
            boundaries.append({'log_time_ns': c.log_time_ns, 't': t_c,
                               'set': [(c.node, c.name, c.value)]})
    return plant, boundaries


def analyze(path, periods=3, d1=None, sigma=None, units=None):
    """
    Return the analysis dict of a recording (raises BagError / UsageError).

    ``d1``, ``sigma``: the plant values at the start when the recording holds no parameter
    event for them (recorded events win). ``units``: a ``GearUnits`` to add physical values.
    """
    from gear_ros.core import PlantParams, steady_amplitude    # numerics core: on demand
    if periods < 1:
        raise UsageError(f'--periods {periods}: must be >= 1')
    d1_0 = PlantParams().d1 if d1 is None else d1
    if not (d1_0 > 0.0 and math.sqrt(d1_0) + (sigma or 0.0) > 0.0):
        raise UsageError(f'--d1 {d1} / --sigma {sigma}: the forcing frequency '
                         'sqrt(d1) + sigma must be positive')
    summary = bag_io.describe(path)
    info = summary.topic(topics.STATE)
    if info is None or info.count == 0:
        raise UsageError(f'{path}: no {topics.STATE} messages to analyse')
    if info.type != JOINT_STATE:
        raise UsageError(f'{path}: {topics.STATE} has type {info.type}, expected {JOINT_STATE}')
    raw = read_state_series(path)
    if len(raw.t) < 2:
        raise UsageError(f'{path}: fewer than 2 {topics.STATE} samples with a position')
    series, strays = load_series(path, raw)
    log_ns, t, x = series.log_ns, series.t, series.x
    chains = series.has_measured or series.has_actuator
    if len(t) < 2:
        raise UsageError(f'{path}: fewer than 2 {topics.STATE} samples left after dropping '
                         f'{strays} stray stamps')
    plant, found = _segments(bag_io.parameter_timeline(path), log_ns, t,
                             {'d1': d1, 'sigma': sigma})
    boundaries = []
    for b in found:
        if not t[0] < b['t'] <= t[-1]:
            continue                         # after the last sample: nothing to compare
        if boundaries and boundaries[-1]['t'] == b['t']:
            boundaries[-1]['set'].extend(b['set'])
        else:
            boundaries.append(b)
    edges = [t[0]] + [b['t'] for b in boundaries] + [t[-1]]
    _check_window_count(path, edges, boundaries, plant, periods)
    windows, segments = [], []
    current = dict(plant)
    for k in range(len(edges) - 1):
        if k > 0:
            for _, name, value in boundaries[k - 1]['set']:
                if name in PLANT_KEYS and isinstance(value, (int, float)):
                    current[name] = float(value)
        lo, hi = edges[k], edges[k + 1]
        last = k == len(edges) - 2
        sel = (t >= lo) & ((t <= hi) if last else (t < hi))
        period = _period(current)
        ts, xs = t[sel], x[sel]
        try:
            amp, mean = steady_amplitude(ts, xs, period, periods)
        except ValueError:                   # shorter than one forcing period
            amp, mean = math.nan, math.nan
        segments.append({'t_start': float(lo), 't_end': float(hi), 'period': period,
                         'plant': dict(current), 'amplitude': _num(amp), 'mean': _num(mean)})
        if chains:
            segments[-1]['loop'] = loop_summary(series.select(sel))
        w0 = lo
        while w0 + periods * period <= hi + 1e-9:
            w1 = w0 + periods * period
            i0, i1 = np.searchsorted(ts, w0, 'left'), np.searchsorted(ts, w1, 'right')
            if i1 - i0 > 1:
                xw = xs[i0:i1]
                top, bottom = float(xw.max()), float(xw.min())
                windows.append({'t_start': float(w0), 't_end': float(w1),
                                'amplitude': 0.5 * (top - bottom), 'mean': 0.5 * (top + bottom)})
            w0 = w1
    changes = []
    for k, b in enumerate(boundaries):
        before, after = segments[k]['amplitude'], segments[k + 1]['amplitude']
        reduction = (100.0 * (before - after) / before
                     if before and after is not None else None)
        changes.append({'t': b['t'], 'log_time_ns': b['log_time_ns'],
                        'set': [{'node': n, 'name': p, 'value': v} for n, p, v in b['set']],
                        'before': before, 'after': after, 'reduction_percent': _num(reduction)})
    result = {'path': str(path), 'samples': int(len(t)), 'stray_samples': strays,
              't_start': float(t[0]), 't_end': float(t[-1]), 'periods_per_window': periods,
              'segments': segments, 'windows': windows, 'changes': changes,
              'operating_points': load_operating_points(path),
              'joints': {'measured': series.has_measured, 'actuator': series.has_actuator}}
    if chains:
        result['loop'] = loop_summary(series)
    if units is not None:
        add_physical(result, units)
    return result


def add_physical(result, units):
    """Add the physical value beside each dimensionless one of an analysis (module doc)."""
    result['units'] = units.summary()
    for key in ('t_start', 't_end'):
        result[key + '_ms'] = units.ms(result[key])
    for s in result['segments']:
        for key in ('t_start', 't_end', 'period'):
            s[key + '_ms'] = units.ms(s[key])
        s['frequency_hz'] = units.hz(2.0 * math.pi / s['period']) if s['period'] > 0 else None
        for key in ('amplitude', 'mean'):
            s[key + '_um'] = None if s[key] is None else units.um(s[key])
        if 'loop' in s:
            s['loop'] = with_physical(s['loop'], units)
    for w in result['windows']:
        for key in ('amplitude', 'mean'):
            w[key + '_um'] = units.um(w[key])
    for c in result['changes']:
        c['t_ms'] = units.ms(c['t'])
        for key in ('before', 'after'):
            c[key + '_um'] = None if c[key] is None else units.um(c[key])
    if 'loop' in result:
        result['loop'] = with_physical(result['loop'], units)


def _kept(t):
    """
    Return ``(indices kept or None for all, strays)`` of sorted stamps (:func:`drop_strays`).

    The run is split wherever consecutive stamps lie more than :data:`STRAY_GAP_STEPS` median
    steps apart (sim time has no pauses: a stamp far from its neighbours is a stray, e.g. a
    hand-published message stamped 2**31 s), and the part with the most samples is kept.
    Non-finite stamps are dropped too.
    """
    finite = np.isfinite(t)
    idx = np.arange(len(t)) if finite.all() else np.flatnonzero(finite)
    strays = len(t) - len(idx)
    if len(idx) < 3:
        return (None if not strays else idx), strays
    steps = np.diff(t[idx])
    positive = steps[steps > 0]
    cuts = (np.nonzero(steps > STRAY_GAP_STEPS * float(np.median(positive)))[0] + 1
            if positive.size else np.empty(0, int))
    if cuts.size:
        bounds = np.concatenate(([0], cuts, [len(idx)]))
        k = int(np.argmax(np.diff(bounds)))
        lo, hi = int(bounds[k]), int(bounds[k + 1])
        strays += len(idx) - (hi - lo)
        idx = idx[lo:hi]
    return (None if not strays else idx), strays


def drop_strays(log_ns, t, x):
    """
    Drop samples stamped far away from the rest of the run; return the arrays and how many.

    ``t`` is sorted; see :func:`_kept` for the rule.
    """
    keep, strays = _kept(t)
    if keep is None:
        return log_ns, t, x, strays
    return log_ns[keep], t[keep], x[keep], strays


def _check_window_count(path, edges, boundaries, plant, periods):
    """Raise UsageError if the windows would number more than :data:`MAX_WINDOWS`."""
    current, count = dict(plant), 0.0
    for k in range(len(edges) - 1):
        if k > 0:
            for _, name, value in boundaries[k - 1]['set']:
                if name in PLANT_KEYS and isinstance(value, (int, float)):
                    current[name] = float(value)
        period = _period(current)
        if period > 0.0:
            count += (edges[k + 1] - edges[k]) / (periods * period)
    if not count <= MAX_WINDOWS:
        raise UsageError(f'{path}: {topics.STATE} spans {edges[-1] - edges[0]:.6g} s of sim time,'
                         f' {count:.3g} windows of {periods} forcing periods (limit '
                         f'{MAX_WINDOWS}); use a larger --periods')


def _one_line(exc):
    return ' '.join(str(exc).split())[:200] or type(exc).__name__


def _num(v):
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else float(v)


def _fmt(v, spec='.4f'):
    return '-' if v is None else format(v, spec)


def plot(result, t, x, path, series=None):
    """
    Save x(t), the window amplitudes and the parameter changes to ``path``.

    ``series`` (a StateSeries of the same samples): x measured beside x, and a third panel of
    the commanded against the applied force, when the recording has them.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    forces = series is not None and series.has_actuator
    fig, axes = plt.subplots(3 if forces else 2, 1, sharex=True, figsize=(10, 8 if forces else 6))
    ax_x, ax_a = axes[0], axes[1]
    ax_x.plot(t, x, lw=0.6, color='tab:blue', label='x true')
    if series is not None and series.has_measured:
        ax_x.plot(t, series.x_measured, lw=0.6, color='tab:cyan', label='x measured')
        ax_x.legend(loc='upper right', fontsize=8)
    if forces:
        ax_u = axes[2]
        ax_u.plot(t, series.u_command, lw=0.6, color='tab:green', label='u commanded')
        ax_u.plot(t, series.u_applied, lw=0.6, color='tab:red', label='u applied')
        ax_u.set_ylabel('force')
        ax_u.legend(loc='upper right', fontsize=8)
    ax_x.set_ylabel('x (DTE)')
    ax_x.set_title(f'{result["path"]}: transmission error and amplitude')
    for w in result['windows']:
        ax_a.hlines(w['amplitude'], w['t_start'], w['t_end'], color='tab:red')
    ax_a.set_ylabel(f'amplitude ({result["periods_per_window"]} periods)')
    axes[-1].set_xlabel('sim time (dimensionless)')
    for c in result['changes']:
        label = ', '.join(f'{s["name"]}={_value(s["value"])}' for s in c['set'])
        for ax in axes:
            ax.axvline(c['t'], color='0.4', ls='--', lw=0.8)
        ax_x.annotate(label, (c['t'], 1.0), xycoords=('data', 'axes fraction'),
                      rotation=90, va='top', ha='right', fontsize=8)
    ax_a.set_ylim(bottom=0.0)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _loop_text(loop, units):
    """Return one line: measured against true, applied against commanded, the load."""
    def figure(name, unit):
        value = loop.get(name)
        text = _fmt(value, '.4g')
        if units is not None and value is not None:
            text += f' ({loop[f"{name}_{unit}"]:.4g} {unit.replace("_", "/")})'
        return text
    return (f'measured - true x RMS {figure("measurement_error_rms", "um")}, '
            f'x\' RMS {figure("velocity_error_rms", "mm_s")}; applied - commanded RMS '
            f'{figure("applied_error_rms", "N")} (commanded RMS {figure("command_rms", "N")}, '
            f'applied RMS {figure("applied_rms", "N")}); load RMS {figure("load_rms", "N")}')


def _value(v):
    return f'{v:g}' if isinstance(v, float) else str(v)


def run(args):
    """Print (or save) the analysis of ``args.bag``."""
    units = units_from_args(args)
    try:
        result = analyze(args.bag, args.periods, d1=args.d1, sigma=args.sigma, units=units)
        if args.plot:
            series, _ = load_series(args.bag)
            plot(result, series.t, series.x, args.plot, series)
    except bag_io.BagError as exc:
        raise UsageError(str(exc)) from None
    except (OSError, ValueError) as exc:
        raise UsageError(f'{args.plot}: cannot write the plot: '
                         f'{getattr(exc, "strerror", None) or _one_line(exc)}') from None
    if result['stray_samples']:
        print(f'gear-ros analyze: warning: skipped {result["stray_samples"]} {topics.STATE} '
              f'samples stamped far outside the run (sim time {result["t_start"]:.6g} .. '
              f'{result["t_end"]:.6g} s kept)', file=sys.stderr)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f'{result["path"]}: {result["samples"]} samples of {topics.STATE}, '
          f'sim time {result["t_start"]:.2f} .. {result["t_end"]:.2f}')
    if units is not None:
        print(f'Units: x = 1 is {units.um(1.0):.4g} um, 1 s of sim time is {units.ms(1.0):.4g} ms'
              f' of the gear, u = 1 is {units.newton(1.0):.4g} N')
    print(f'Segments (amplitude over the last {args.periods} forcing periods of each):')
    for s in result['segments']:
        print(f'  t {s["t_start"]:>9.2f} .. {s["t_end"]:>9.2f}  period {s["period"]:.4f}'
              + (f' ({s["period_ms"]:.4g} ms, {s["frequency_hz"]:.5g} Hz)' if units else '')
              + f'  amplitude {_fmt(s["amplitude"])}'
              + (f' ({_fmt(s["amplitude_um"], ".4g")} um)' if units else '')
              + f'  mean {_fmt(s["mean"])}'
              + (f' ({_fmt(s["mean_um"], ".4g")} um)' if units else ''))
    print(f'Parameter changes: {len(result["changes"])}')
    for c in result['changes']:
        label = ', '.join(f'{s["node"]} {s["name"]}={_value(s["value"])}' for s in c['set'])
        print(f'  t {c["t"]:>9.2f}  {label}: amplitude {_fmt(c["before"])} -> '
              f'{_fmt(c["after"])} ({_fmt(c["reduction_percent"], "+.1f")} % reduction)')
    points = result['operating_points']
    if points:
        ranges = ', '.join(f'{n} {min(p[n] for p in points):.4g} .. '
                           f'{max(p[n] for p in points):.4g}' for n in OPERATING)
        profile = points[-1]['profile'] or 'none'
        print(f'Operating point (plant diagnostics, {len(points)} samples, profile {profile}): '
              f'{ranges}')
        for a, b in zip(points, points[1:]):
            if b['profile_segment'] != a['profile_segment']:
                print(f'  t {b["t"]:>9.2f}  profile segment {b["profile_segment"]}: '
                      + ', '.join(f'{n} = {b[n]:.4g}' for n in OPERATING))
    if 'loop' in result:
        print('Loop (whole run): ' + _loop_text(result['loop'], units))
    print(f'Windows: {len(result["windows"])} of {args.periods} periods'
          + (f', amplitude {min(w["amplitude"] for w in result["windows"]):.4f} .. '
             f'{max(w["amplitude"] for w in result["windows"]):.4f}'
             if result['windows'] else ''))
    if args.plot:
        print(f'plot: {args.plot}')
    return 0
