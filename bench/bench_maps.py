"""
Benchmark parameter maps: the batch kernel, local workers, Dask, a 101 x 101 map.

1. Kernel: the same cases (g1 x tau_d, fixed number of periods so the work is equal) through
   ``steady_batch`` on one numba thread (the single-trajectory kernel) and ``batch_steady``
   (the batch kernel) at several batch sizes: CPU ns per RK4 step per trajectory, ratio.
2. Local workers: one fixed-work map on 1 and 2 local processes (wall time, ratio).
3. Dask: the same map on a LocalCluster of 2 workers vs 2 local processes (wall time, ratio).
4. ``--full``: the 101 x 101 steady-amplitude map (g1 x tau_d_T at sigma = 0, default
   settings: points that cannot settle stop after 30 periods, class 3) on every core, and
   with ``--no-stall`` the same map without the stop (every point up to 600 periods).

Each comparison runs side by side in this one process; the machine is shared, so the load
average is printed with every table and ratios matter more than absolute times. Targets
(issue 15): batch >= 4x single per core, 2 workers >= 1.8x one, Dask within 10 % of local
processes on a map of 30 s or more, the 101 x 101 map <= 60 s on 2 cores.
"""
import argparse
from pathlib import Path
import resource
import shutil
import sys
import tempfile
import time

from gear_ros.core import load_scenario, steady_batch, with_updates
from gear_ros.core import maps
from gear_ros.core.batch import batch_steady
import numba
import numpy as np
from tables import print_table as _table


def kernel(repeats, n_cases, periods):
    """Table 1: single-trajectory vs batch kernel, CPU time per step, on one thread."""
    numba.set_num_threads(1)
    plant, ctrl = load_scenario('baseline')
    side = int(np.ceil(np.sqrt(n_cases)))
    cases = [(plant, with_updates(ctrl, g1=a, tau_d_T=b))
             for a in np.linspace(-0.3, 0.3, side) for b in np.linspace(0.02, 1.0, side)]
    cases = cases[:n_cases]
    opts = {'min_periods': periods, 'max_periods': periods}
    steady_batch(cases[:2], **opts)
    batch_steady(cases[:2], **opts)
    steps = len(cases) * periods * round(plant.forcing_period / plant.dt)
    runs = [('single-trajectory kernel (steady_batch, 1 thread)',
             lambda: steady_batch(cases, **opts))]
    runs += [(f'batch kernel, batch of {bs}',
              (lambda bs=bs: batch_steady(cases, batch_size=bs, **opts)))
             for bs in (8, 16, 32, 64)]
    best = {}
    for _ in range(repeats):                      # interleaved: the load hits all alike
        for name, fn in runs:
            t0 = time.process_time()
            fn()
            best[name] = min(best.get(name, np.inf), time.process_time() - t0)
    ref = best[runs[0][0]]
    rows = [[name, f'{best[name] / steps * 1e9:.1f}', f'{ref / best[name]:.2f}x']
            for name, _ in runs]
    same = all(np.array_equal(steady_batch(cases, **opts)[k], batch_steady(cases, **opts)[k],
                              equal_nan=True) for k in ('amplitude', 'mean', 'periods'))
    rows.append(['(batch results equal to the single kernel bit for bit)', '', str(same)])
    _table(f'1. kernel: {len(cases)} trajectories x {periods} periods ({steps:.3g} steps), '
           f'best of {repeats}, CPU time', ['kernel', 'ns/step', 'vs single'], rows)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def _map_spec(side, periods):
    plant, ctrl = load_scenario('baseline')
    return maps.MapSpec.build(plant, ctrl, [('g1', np.linspace(-0.3, 0.3, side)),
                                            ('tau_d_T', np.linspace(0.02, 1.0, side))],
                              task_points=side, min_periods=periods, max_periods=periods)


def _cpu():
    """CPU seconds of this process and of every child process reaped so far."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _timed_map(spec, **kw):
    """Wall time, CPU time (this process and its reaped children) and the map."""
    tmp = tempfile.mkdtemp(prefix='bench_maps_')
    try:
        t0, c0 = time.perf_counter(), _cpu()
        store = maps.run_map(spec, Path(tmp) / 'm.zarr', **kw)
        return time.perf_counter() - t0, _cpu() - c0, store.read()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def workers(side, periods):
    """Tables 2 and 3: 1 vs 2 local processes, then Dask local:2 vs 2 local processes."""
    spec = _map_spec(side, periods)
    maps.warm_up()
    one, cpu1, r1 = _timed_map(spec, workers=1)
    two, cpu2, r2 = _timed_map(spec, workers=2)
    dask, cpu3, r3 = _timed_map(spec, scheduler='local:2')
    from distributed import Client
    cluster = maps.local_cluster(2)
    client = Client(cluster)
    client.register_plugin(maps._dask_plugin())             # warm before the clock starts
    t0, c0 = time.perf_counter(), _cpu()
    warm, _, r4 = _timed_map(spec, client=client)
    client.close()
    cluster.close()                                         # reaps the workers: CPU counted
    cpu4 = _cpu() - c0
    wall4 = time.perf_counter() - t0
    same = all(np.array_equal(r1[k], r[k], equal_nan=True) for r in (r2, r3, r4)
               for k in maps.QUANTITIES)
    n_tasks = len(spec.tasks())
    _table(f'2. local workers: {side} x {side} map, {periods} periods per point, {n_tasks} tasks'
           f' (results identical: {same}); CPU = all processes',
           ['run', 'wall s', 'speed-up', 'CPU s', 'CPU / wall'],
           [['1 process (in this one)', f'{one:.1f}', '1.00x', f'{cpu1:.1f}',
             f'{cpu1 / one:.2f}'],
            ['2 worker processes', f'{two:.1f}', f'{one / two:.2f}x', f'{cpu2:.1f}',
             f'{cpu2 / two:.2f}']])
    _table('3. Dask LocalCluster (2 workers, 1 thread each) vs 2 local processes',
           ['run', 'wall s', 'vs local', 'CPU s', 'CPU / wall'],
           [['2 local processes (fork, start-up included)', f'{two:.1f}', '1.00', f'{cpu2:.1f}',
             f'{cpu2 / two:.2f}'],
            ['Dask --scheduler local:2 (cluster start-up included)', f'{dask:.1f}',
             f'{dask / two:.2f}', f'{cpu3:.1f}', f'{cpu3 / dask:.2f}'],
            ['Dask, cluster already running (as tcp://)', f'{warm:.1f}', f'{warm / two:.2f}',
             f'{cpu4:.1f} (incl. stop)', f'{cpu4 / wall4:.2f}']])


def full_map(no_stall):
    """Table 4: the 101 x 101 map at sigma = 0, default steady-state settings, every core."""
    plant, ctrl = load_scenario('baseline')
    axes = [('g1', np.linspace(-0.4, 0.4, 101)), ('tau_d_T', np.linspace(0.0, 1.0, 101))]
    maps.warm_up()
    rows = []
    for stall in (30, 0) if no_stall else (30,):
        spec = maps.MapSpec.build(plant, ctrl, axes, stall=stall)
        wall, cpu, res = _timed_map(spec)
        cls = res['response_class']
        rows.append([f'stall = {stall}', f'{wall:.1f}', f'{cpu:.1f}', int((cls == 0).sum()),
                     int((cls == 1).sum()), int((cls == 3).sum()), int((cls == 2).sum()),
                     f'{res["periods"].mean():.0f}'])
    _table('4. 101 x 101 map (g1 x tau_d_T, sigma = 0, default settings), every core '
           '(CPU = all processes)',
           ['map', 'wall s', 'CPU s', 'periodic', 'not settled', 'stopped (3)', 'diverged',
            'mean periods'], rows)


def stall_check(side):
    """Table 5: what the stall stop saves and what it loses, against the full run."""
    plant, ctrl = load_scenario('baseline')
    cases = [(plant, with_updates(ctrl, g1=a, tau_d_T=b)) for a in np.linspace(-0.4, 0.4, side)
             for b in np.linspace(0.0, 1.0, side)]
    t0 = time.process_time()
    full = batch_steady(cases)
    t_full = time.process_time() - t0
    t0 = time.process_time()
    quick = batch_steady(cases, stall=30)
    t_quick = time.process_time() - t0
    st = quick['stalled']
    lost = st & full['converged']
    same = all(np.array_equal(quick[k][~st], full[k][~st], equal_nan=True)
               for k in ('amplitude', 'first_harmonic', 'periods', 'converged'))
    _table(f'5. stall stop: {side} x {side} map (g1 x tau_d_T, sigma = 0, default settings), '
           'batch kernel, one process, CPU time',
           ['run', 'CPU s', 'periods run', 'settled', 'stopped', 'stopped but settle later',
            'others unchanged'],
           [['stall = 0 (full)', f'{t_full:.1f}', int(full['periods'].sum()),
             int(full['converged'].sum()), 0, '', ''],
            ['stall = 30', f'{t_quick:.1f}', int(quick['periods'].sum()),
             int(quick['converged'].sum()), int(st.sum()),
             f'{int(lost.sum())} (after {sorted(full["periods"][lost].tolist())} periods)',
             str(same)]])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--cases', type=int, default=128, help='trajectories in table 1')
    parser.add_argument('--periods', type=int, default=30, help='periods per trajectory (1)')
    parser.add_argument('--side', type=int, default=48, help='map side in tables 2 and 3')
    parser.add_argument('--map-periods', type=int, default=500,
                        help='periods per point in tables 2 and 3')
    parser.add_argument('--full', action='store_true', help='also the 101 x 101 map (4)')
    parser.add_argument('--no-stall', action='store_true',
                        help='table 4 also without the stall stop (minutes)')
    parser.add_argument('--skip', default='', help='tables to skip, e.g. 1,2')
    parser.add_argument('--stall-side', type=int, default=21, help='map side in table 5')
    args = parser.parse_args(argv)
    skip = set(args.skip.split(','))
    if '1' not in skip:
        kernel(args.repeats, args.cases, args.periods)
    if '2' not in skip:
        workers(args.side, args.map_periods)
    if '5' not in skip:
        stall_check(args.stall_side)
    if args.full:
        full_map(args.no_stall)
    return 0


if __name__ == '__main__':
    sys.exit(main())
