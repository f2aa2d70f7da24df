"""
Run every ``bench/bench_*.py`` in turn, each in its own process, and print its tables.

Extra arguments are passed to every script (e.g. ``--repeats 3``). Exit status 1 if any
script failed; the others still run. Long scripts (:data:`LONG`: the 30-minute soak) run only
with ``--long`` (not passed on).
"""
import os
from pathlib import Path
import subprocess
import sys
import time

LONG = ('bench_soak.py', 'bench_tuner_realtime.py')   # optional: minutes to hours


def main(argv=None):
    args = list(sys.argv[1:] if argv is None else argv)
    long = '--long' in args
    args = [a for a in args if a != '--long']
    scripts = sorted(p for p in Path(__file__).resolve().parent.glob('bench_*.py')
                     if long or p.name not in LONG)
    failed = []
    for script in scripts:
        print(f'=== {script.name}   (load average: '
              f'{"/".join(f"{v:.2f}" for v in os.getloadavg())})', flush=True)
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, str(script), *args])
        status = 'ok' if res.returncode == 0 else f'FAILED (exit {res.returncode})'
        print(f'=== {script.name}: {status} in {time.perf_counter() - t0:.1f} s\n', flush=True)
        if res.returncode:
            failed.append(script.name)
    if not scripts:
        print('no bench/bench_*.py scripts found')
    if failed:
        print('failed: ' + ', '.join(failed))
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
