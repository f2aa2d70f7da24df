"""
Run every ``bench/bench_*.py`` in turn, each in its own process, and print its tables.

Extra arguments are passed to every script (e.g. ``--repeats 3``). Exit status 1 if any
script failed; the others still run.
"""
import os
from pathlib import Path
import subprocess
import sys
import time


def main(argv=None):
    args = sys.argv[1:] if argv is None else argv
    scripts = sorted(Path(__file__).resolve().parent.glob('bench_*.py'))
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
