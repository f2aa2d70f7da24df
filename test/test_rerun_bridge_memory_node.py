"""
The Rerun bridge's memory stays flat however long it runs (issue 11, finding 6).

It grew 12 MB per minute live (344 to 456 MB in 9 minutes): Rerun's file sink kept a manifest
entry for every chunk, for the footer it writes at the end. The bridge now writes no footer by
default. A child process feeds a :class:`RerunSink` opened as the bridge opens it (its command
line defaults, its batching) with minutes of 1 kHz state and force messages on a fake clock,
as fast as it can, and reports its resident memory after the first and the last simulated
minute. With the footer the growth is about 14 MB per simulated minute; without it, noise.
"""
import json
import subprocess
import sys

SCRIPT = r"""
import json, sys
import numpy as np
from gear_ros.io.rerun_sink import close_recording, open_recording, RerunSink
from gear_ros.nodes import rerun_bridge

def rss_mb():
    with open('/proc/self/status') as f:
        return next(int(l.split()[1]) for l in f if l.startswith('VmRSS:')) / 1024

opts = rerun_bridge.build_parser().parse_args(['--save', sys.argv[1]])
rec = open_recording(save=opts.save, footer=opts.footer)
now = [0.0]
sink = RerunSink(rec, flush_interval_s=0.05, batch_size=500, phase_interval_s=0.2,
                 phase_max_per_batch=1, phase_points=1000, clock=lambda: now[0])
k, rss = 0, []
for minute in range(int(sys.argv[2])):
    for flush in range(1200):              # a flush every 50 ms of wall time
        for _ in range(50):                # 1 kHz
            k += 1
            sink.add_sample(k * 10_000_000, np.sin(k * 1e-3), np.cos(k * 1e-3), 0.1,
                            k * 1_000_000)
            sink.add_force(k * 10_000_000, 0.1, k * 1_000_000)
        now[0] += 0.05
        sink.flush_if_due()
    rss.append(rss_mb())
close_recording(rec)
print(json.dumps({'rss': rss, 'footer': opts.footer}))
"""


def test_bridge_recording_memory_is_flat(tmp_path):
    minutes = 4
    res = subprocess.run([sys.executable, '-c', SCRIPT, str(tmp_path / 'soak.rrd'),
                          str(minutes)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout.strip().splitlines()[-1])
    rss = report['rss']
    assert report['footer'] is False
    growth = rss[-1] - rss[0]
    assert growth < 5.0 * (minutes - 1), f'grew {growth:.1f} MB over {minutes - 1} minutes: {rss}'
