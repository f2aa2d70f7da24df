"""
Soak benchmark: the whole bring-up for a long run; RSS per process and late commands.

Plant and controller in realtime mode, with the MCAP recorder and the Rerun bridge (what
``gear-ros bringup --record F.mcap --rerun F.rrd`` runs), on a private domain, for
``--minutes`` (default 30). Every ``--every`` seconds a row: the resident memory of each node
process (``VmRSS`` from ``/proc/PID/status``), the plant's steps and late commands so far
(``steps_total`` and ``late_total`` from its ``/diagnostics``) and the sizes of the two files.
At the end: each process's RSS at the first and the last row and its growth per minute over
the second half (rows before the plant's first step and the first half excluded: imports,
compilation, first allocations), the late commands and the
recording's message count (``gear_ros.io.bag_io.describe`` of the finished MCAP).

A process that grows steadily shows here long before it matters; the bridge used to grow
12 MB per minute (Rerun's file sink kept every chunk's manifest entry for the footer).
Run: ``.venv/bin/python bench/bench_soak.py [--minutes 30] [--every 60] [--keep DIR]``.
Long: ``bench/run_all.py`` runs it only with ``--long``. Not a test: figures, no verdict.
"""
import argparse
import math
import os
from pathlib import Path
import shutil
import sys
import tempfile
import time

from gear_ros import topics
from gear_ros.bringup import Bringup, RosClient
from gear_ros.io import bag_io


def rss_mb(pid):
    """Return the resident set size of process ``pid`` in MB (nan once it is gone)."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def plant_totals(inbox):
    """Return ``(steps_total, late_total)`` of the newest plant status in ``inbox`` (or None)."""
    for _, msg in reversed(inbox):
        for status in msg.status:
            if status.name.startswith('gear_plant'):
                values = {kv.key: kv.value for kv in status.values}
                if 'late_total' in values:
                    return int(float(values.get('steps_total', 'nan'))), int(values['late_total'])
    return None


def slope_per_minute(rows, name):
    """Least-squares growth of ``name``'s RSS in MB per minute over the second half of ``rows``."""
    half = [(r['t'], r['rss'][name]) for r in rows[len(rows) // 2:]
            if math.isfinite(r['rss'][name])]
    if len(half) < 2:
        return math.nan
    n = len(half)
    mt = sum(t for t, _ in half) / n
    mv = sum(v for _, v in half) / n
    var = sum((t - mt) ** 2 for t, _ in half)
    return 60.0 * sum((t - mt) * (v - mv) for t, v in half) / var if var else math.nan


def file_mb(path):
    try:
        return path.stat().st_size / 1e6
    except OSError:
        return math.nan


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--minutes', type=float, default=30.0, help='run length (default 30)')
    parser.add_argument('--every', type=float, default=60.0, metavar='S',
                        help='seconds between rows (default 60)')
    parser.add_argument('--scenario', default='baseline')
    parser.add_argument('--rate', type=float, default=None, metavar='HZ',
                        help='plant rate (default: the plant default, 1000)')
    parser.add_argument('--keep', metavar='DIR',
                        help='write the MCAP, the .rrd and the logs to DIR and keep them')
    args, _ = parser.parse_known_args(argv)
    if not (args.minutes > 0 and args.every > 0):
        parser.error('--minutes and --every must be positive')
    out = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='gear_soak_'))
    out.mkdir(parents=True, exist_ok=True)
    mcap, rrd = out / 'soak.mcap', out / 'soak.rrd'
    for path in (mcap, rrd):
        if path.exists():
            path.unlink()
    rows = []
    loop = Bringup(args.scenario, mode='realtime', rate_hz=args.rate, record=mcap, rerun=rrd,
                   log_dir=out / 'logs')
    try:
        loop.start()
        names = list(loop.processes)
        pids = {n: p.pid for n, p in loop.processes.items()}
        print(f'bench_soak: {args.minutes:g} min, scenario {args.scenario}, realtime, '
              f'domain {loop.domain_id}, ' + ', '.join(f'{n} {pids[n]}' for n in names)
              + f'; files in {out}', flush=True)
        head = (f'{"min":>6} ' + ' '.join(f'{n + " MB":>16}' for n in names)
                + f' {"steps":>10} {"late":>7} {"mcap MB":>8} {"rrd MB":>8}')
        print(head, flush=True)
        with RosClient(domain_id=loop.domain_id, name='gear_soak') as client:
            inbox = client.subscribe(topics.DIAGNOSTICS, keep=100)
            t0 = time.monotonic()
            end = t0 + 60.0 * args.minutes
            next_row = t0 + min(10.0, args.every)       # a first row once started
            while True:
                exited = loop.wait(max(0.0, min(next_row, end) - time.monotonic()))
                if exited is not None:
                    print(f'bench_soak: {exited} exited with code '
                          f'{loop.processes[exited].poll()}', flush=True)
                    break
                now = time.monotonic()
                totals = plant_totals(inbox) or (-1, -1)
                row = {'t': now - t0, 'rss': {n: rss_mb(pids[n]) for n in names},
                       'steps': totals[0], 'late': totals[1]}
                rows.append(row)
                print(f'{row["t"] / 60:6.1f} '
                      + ' '.join(f'{row["rss"][n]:16.1f}' for n in names)
                      + f' {row["steps"]:10d} {row["late"]:7d} {file_mb(mcap):8.1f}'
                      f' {file_mb(rrd):8.1f}', flush=True)
                if now >= end:
                    break
                next_row = now + args.every
    finally:
        codes = loop.stop()
    print('bench_soak: stopped, exit codes ' + ', '.join(f'{n} {c}' for n, c in codes.items()))
    rows = [r for r in rows if r['steps'] > 0]          # the loop running (compiled, matched)
    if rows:
        first, last = rows[0], rows[-1]
        print(f'{"process":>14} {"RSS start MB":>13} {"RSS end MB":>11} {"MB/min (2nd half)":>18}')
        for n in first['rss']:
            print(f'{n:>14} {first["rss"][n]:13.1f} {last["rss"][n]:11.1f} '
                  f'{slope_per_minute(rows, n):18.2f}')
        print(f'late commands: {last["late"]} of {last["steps"]} steps over '
              f'{last["t"] / 60:.1f} min')
    try:
        summary = bag_io.describe(mcap)
        print(f'recording: {summary.message_count} messages in {summary.chunk_count} chunks, '
              f'{summary.size_bytes / 1e6:.1f} MB')
    except (bag_io.BagError, OSError) as exc:
        print(f'recording: {exc}')
    if not args.keep:
        shutil.rmtree(out, ignore_errors=True)
    return 0 if all(c == 0 for c in codes.values()) else 1


if __name__ == '__main__':
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    sys.exit(main())
