"""Table printing shared by the benchmarks (each names the machine load it ran under)."""
import math
import os
import sys
import time


def load_average():
    """Return the 1/5/15-minute load averages as text."""
    return '/'.join(f'{v:.2f}' for v in os.getloadavg())


def print_table(title, header, rows):
    """Print ``rows`` under ``header`` with the title, the load average and the core count."""
    print(f'\n{title}   (load average 1/5/15 min: {load_average()}, {os.cpu_count()} cores)')
    cols = [header] + rows
    widths = [max(len(str(r[i])) for r in cols) for i in range(len(header))]
    for k, r in enumerate(cols):
        print('  '.join(str(c).rjust(w) if i else str(c).ljust(w)
                        for i, (c, w) in enumerate(zip(r, widths))))
        if k == 0:
            print('  '.join('-' * w for w in widths))
    sys.stdout.flush()


def best_time(fn, repeats):
    """Return ``(best wall seconds of repeats calls, the last result)``."""
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out
