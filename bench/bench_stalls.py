"""
How long this machine stalls a plain process: the floor under every realtime figure.

Two loops without ROS, one after the other: a 1 kHz sleep loop (absolute deadlines, as the
plant's) and a busy loop reading the clock. A gap is the wall time between two iterations; a
gap longer than the lookahead (102 ms at 1 kHz for the baseline delays) cannot be ridden out
by any controller. Prints gaps over 10 and 50 ms, the longest, and the 1-min load average.

Run: ``.venv/bin/python bench/bench_stalls.py [--seconds 20]``. Not a test: it measures the VM.
"""
import argparse
import os
import sys
import time

PERIOD_S = 0.001


def sleep_loop(seconds):
    """Return the gaps (s) between iterations of a sleep loop paced at 1 kHz."""
    gaps, base = [], time.monotonic()
    prev = base
    for k in range(int(seconds / PERIOD_S)):
        delay = base + k * PERIOD_S - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        now = time.monotonic()
        gaps.append(now - prev)
        prev = now
    return gaps


def busy_loop(seconds):
    """Return the gaps (s) over 1 ms between clock reads of a busy loop."""
    gaps, end = [], time.monotonic() + seconds
    prev = time.monotonic()
    while prev < end:
        now = time.monotonic()
        if now - prev > PERIOD_S:
            gaps.append(now - prev)
        prev = now
    return gaps


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=20.0, help='per loop (default 20)')
    args = parser.parse_args(argv)
    if not 1.0 <= args.seconds <= 600.0:
        parser.error('--seconds must be in [1, 600]')
    print(f'{"loop":12} {"seconds":>7} {"gaps > 10 ms":>12} {"gaps > 50 ms":>12} '
          f'{"longest ms":>10}  load')
    for name, loop in (('sleep 1 kHz', sleep_loop), ('busy', busy_loop)):
        gaps = loop(args.seconds)
        longest = max(gaps, default=0.0)
        print(f'{name:12} {args.seconds:7.0f} {sum(g > 0.01 for g in gaps):12d} '
              f'{sum(g > 0.05 for g in gaps):12d} {1e3 * longest:10.1f}  '
              f'{os.getloadavg()[0]:.2f}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
