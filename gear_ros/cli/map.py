"""``gear-ros map``: steady-state parameter maps over 1-3 axes, resumable, local or on Dask."""
import json
import math
import os
from pathlib import Path
import time

from gear_ros.cli import UsageError
from gear_ros.cli._common import add_scenario_arguments, positive_int, progress, resolve
import numpy as np

NAME = 'map'
HELP = ('parameter map of the steady response over 1-3 axes (Zarr store with resume, PNG '
        'heatmap, JSON summary), on every core or a Dask cluster')
PLOTTED = ('amplitude', 'first_harmonic', 'reduction', 'periods', 'response_class',
           'amplitude_last', 'rightmost_root', 'max_multiplier')


def add_arguments(parser):
    """Register the verb's options."""
    add_scenario_arguments(parser)
    parser.add_argument('--vary', action='append', default=[], metavar='NAME=START:STOP:N',
                        help='an axis (repeat for 2 or 3), e.g. g1=-0.4:0.4:101 '
                             'tau_d_T=0:1:101; NAME=v1,v2,... also works; sigma is continued '
                             'along its axis')
    parser.add_argument('--out', type=Path, required=True,
                        help='output folder: map.zarr (resumable store), map.png, summary.json')
    parser.add_argument('--scheduler', metavar='local:N|tcp://HOST:PORT',
                        help='run the tasks on Dask: local:N starts a local cluster of N worker '
                             'processes on 127.0.0.1; tcp://HOST:PORT uses a running scheduler '
                             '(default: local processes, see --workers)')
    parser.add_argument('--workers', type=positive_int,
                        help='local worker processes without --scheduler (default: every core;'
                             ' 1 = in this process)')
    parser.add_argument('--task-points', type=positive_int, default=128,
                        help='grid points per task, sigma axis not counted (default 128)')
    parser.add_argument('--direction', choices=('up', 'down'), default='up',
                        help='order of the continuation along sigma (default up)')
    parser.add_argument('--min-periods', type=positive_int, default=20)
    parser.add_argument('--max-periods', type=positive_int, default=600)
    parser.add_argument('--tol', type=float, default=1e-5,
                        help='relative change of the per-period amplitude that counts as '
                             'settled (default 1e-5)')
    parser.add_argument('--settle', type=positive_int, default=4,
                        help='consecutive settled periods (default 4)')
    parser.add_argument('--stall', type=int, default=30, metavar='PERIODS',
                        help='stop a point whose per-period amplitude change, judged over the '
                             'last PERIODS periods, does not contract fast enough to settle '
                             'within --max-periods (class 3, no steady amplitude); 0 = off '
                             '(default 30)')
    parser.add_argument('--control', choices=('continuous', 'sampled'), default='continuous',
                        help='control law: the ideal delayed feedback or the sampled one (zero'
                             '-order hold per step, what the ROS loop does)')
    parser.add_argument('--quantities', default='', metavar='NAME[,NAME]',
                        help='extra quantities: rightmost_root (rightmost characteristic root '
                             'of the equilibrium; the PNG then draws the stability boundary), '
                             'max_multiplier (largest Floquet multiplier of each settled orbit;'
                             ' slow: tens of ms a point)')
    parser.add_argument('--plot-quantity', choices=PLOTTED, default=None,
                        help='heatmap quantity (default: reduction when a controller parameter'
                             ' is an axis, else amplitude)')
    parser.add_argument('--progress', action='store_true',
                        help='show the progress bar even when stderr is not a terminal')


def build_spec(args):
    """Return the :class:`MapSpec` of the command line (UsageError on bad input)."""
    from gear_ros.core.maps import MapSpec, parse_axis
    if not args.vary:
        raise UsageError('give at least one --vary NAME=START:STOP:N')
    if not (math.isfinite(args.tol) and args.tol > 0.0):
        raise UsageError(f'--tol must be positive, got {args.tol}')
    if args.min_periods > args.max_periods:
        raise UsageError('--min-periods must not exceed --max-periods')
    extras = tuple(q.strip() for q in args.quantities.split(',') if q.strip())
    plant, ctrl = resolve(args)
    try:
        axes = [parse_axis(text) for text in args.vary]
        return MapSpec.build(plant, ctrl, axes, direction=args.direction,
                             task_points=args.task_points, control=args.control, extras=extras,
                             min_periods=args.min_periods, max_periods=args.max_periods,
                             tol=args.tol, settle=args.settle, stall=args.stall)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _scheduler(text):
    if text is None:
        return None
    if text.startswith('local:'):
        n = text.split(':', 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise UsageError(f'--scheduler local:N needs N >= 1, got {text!r}')
        return text
    if text.startswith('tcp://') and ':' in text[6:]:
        return text
    raise UsageError(f'--scheduler expects local:N or tcp://HOST:PORT, got {text!r}')


def plot_map(spec, data, path, quantity):
    """Write a heatmap (1-D: a curve) with the diverged boundary and the zero-reduction line."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    names = spec.names
    values = [np.asarray(v) for _, v in spec.axes]
    label = {'amplitude': 'half peak-to-peak amplitude', 'first_harmonic':
             'first-harmonic amplitude', 'reduction': 'reduction vs no control (1 - A/A0)',
             'periods': 'forcing periods run', 'response_class':
             'class: 0 periodic, 1 not settled, 2 diverged, 3 not settling',
             'amplitude_last': 'half peak-to-peak of the last periods run (any class)',
             'rightmost_root': 'Re of the rightmost root (equilibrium)',
             'max_multiplier': 'largest Floquet multiplier |mu|'}[quantity]

    if len(names) == 1:
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(values[0], data[quantity], '.-')
        div = data['diverged']
        if np.any(div):
            ax.plot(values[0][div], np.zeros(int(div.sum())), 'rx', label='diverged')
            ax.legend()
        ax.set_xlabel(names[0])
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    else:
        slices = [()] if len(names) == 2 else [
            (i,) for i in sorted(set(np.linspace(0, spec.shape[0] - 1, 4).astype(int)))]
        fig, axes = plt.subplots(1, len(slices), figsize=(6 * len(slices), 5), squeeze=False)
        for ax, s in zip(axes[0], slices):
            yv, xv = values[-2], values[-1]
            z = data[quantity][s]
            mesh = ax.pcolormesh(xv, yv, z, shading='nearest',
                                 cmap='RdBu' if quantity == 'reduction' else 'viridis')
            if quantity == 'reduction':
                lim = np.nanmax(np.abs(z)) if np.any(np.isfinite(z)) else 1.0
                mesh.set_clim(-lim, lim)
            fig.colorbar(mesh, ax=ax, label=label)
            div = data['diverged'][s].astype(float)
            if len(xv) > 1 and len(yv) > 1:
                if 0.0 < div.mean() < 1.0:
                    ax.contour(xv, yv, div, levels=[0.5], colors='red', linewidths=1.5)
                red = data['reduction'][s]
                if np.any(red > 0) and np.any(red < 0):
                    ax.contour(xv, yv, np.where(np.isfinite(red), red, np.nan), levels=[0.0],
                               colors='k', linewidths=1.0, linestyles='--')
                if 'rightmost_root' in data:
                    root = data['rightmost_root'][s]
                    if np.nanmax(root) > 0.0 > np.nanmin(root):
                        ax.contour(xv, yv, root, levels=[0.0], colors='magenta',
                                   linewidths=2.0)
            ax.set_xlabel(names[-1])
            ax.set_ylabel(names[-2])
            title = f'{names[0]} = {values[0][s[0]]:.4g}' if s else ''
            ax.set_title(title + ('  ' if title else '')
                         + 'red: diverged, dashed: reduction 0'
                         + (', magenta: stability boundary (roots)' if 'rightmost_root' in data
                            else ''), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args):
    """Run the verb."""
    from gear_ros.core import maps
    spec = build_spec(args)
    scheduler = _scheduler(args.scheduler)
    quantity = args.plot_quantity or (
        'reduction' if set(spec.names) & maps._CTRL_FIELDS else 'amplitude')
    if quantity not in spec.quantities:
        raise UsageError(f'--plot-quantity {quantity} is not computed: add it to --quantities')
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f'--out must be a folder, got the file {args.out}')
    args.out.mkdir(parents=True, exist_ok=True)
    store_path = args.out / 'map.zarr'
    try:
        store = maps.MapStore(store_path, spec)
    except maps.MapMismatch as exc:
        raise UsageError(str(exc)) from None
    todo = len(store.missing())
    total = len(spec.tasks())
    bar = progress(range(total), total=total, desc='map', enabled=True if args.progress else None)
    bar.update(total - todo)
    t0 = time.perf_counter()
    try:
        maps.run_map(spec, store_path, scheduler=scheduler, workers=args.workers,
                     on_task=lambda task, done, n: bar.update(1))
    finally:
        bar.close()
    elapsed = time.perf_counter() - t0
    data = store.read()
    plot_map(spec, data, args.out / 'map.png', quantity)
    info = maps.summary(store)
    info.update({'store': str(store_path), 'tasks_computed_now': todo, 'seconds': elapsed,
                 'backend': scheduler or f'local processes ({args.workers or os.cpu_count()})',
                 'plot': str(args.out / 'map.png'), 'plot_quantity': quantity})
    (args.out / 'summary.json').write_text(json.dumps(info, indent=1) + '\n')
    amp = info.get('amplitude', {})
    print(f'map {" x ".join(map(str, spec.shape))} ({", ".join(spec.names)}): '
          f'{todo} of {total} tasks computed in {elapsed:.1f} s; amplitude '
          f'{amp.get("min", float("nan")):.4g}..{amp.get("max", float("nan")):.4g}; '
          f'{info["classes"][maps.CLASSES[2]]} diverged, '
          f'{info["classes"][maps.CLASSES[1]] + info["classes"][maps.CLASSES[3]]} not settled '
          f'(no steady amplitude); wrote {args.out}')
    return 0
