"""
Recorder throughput from live topics: offered rate vs recorded rate and drops (target 20k/s).

For each offered rate a fresh recorder process (``python -m gear_ros.nodes.recorder``) and a
publisher process (this script with ``--publish``) run in their own LOCALHOST domain. The
publisher floods ``sensor_msgs/JointState`` (reliable, keep-last ``--pub-depth``; a sequence
number in ``header.stamp.sec``) at the rate for ``--seconds``; then the
recorder is stopped with SIGINT and the file is counted with the mcap reader. Drops = sent -
recorded (by sequence number). ``rec us/msg``: recorder process CPU (all its threads) while the
publisher runs, per message recorded (start-up excluded); ``pub us/msg``: publisher process CPU
(start-up included) per message sent; ``load``: 1-min load average (the machine is shared:
drops track other load).

A reliable writer can repair a lost sample only while it still holds it, and this VM stalls a
process for up to hundreds of ms now and then (``bench_stalls.py``): a receive thread
descheduled for longer than the writer's history lasts loses samples in the middleware, not in
the recorder. The default publisher
history therefore holds the same span as the loop's topics do (``GEAR_QOS``: 4000 samples,
4 s at 1 kHz): 4 s of messages at the offered rate. ``--pub-depth N`` sets it (e.g. 4000, the
loop's depth itself: 0.2 s at 20k/s). ``--baseline FILE`` also runs another recorder
script (e.g. an older ``recorder_node.py``) at each rate, alternating with the current one, so
both are measured under the same load.

Run: ``.venv/bin/python bench/bench_recorder.py [--rates 5000 10000 20000 40000] [--seconds 3]
[--pub-depth N] [--baseline FILE] [--repeat N]``.
"""
import argparse
import os
from pathlib import Path
import signal
import struct
import subprocess
import sys
import tempfile
import time

PY = sys.executable
TOPIC = '/bench/state'
HISTORY_S = 4              # default publisher history: seconds of messages at the offered rate


def publish(rate, seconds, wait_s, depth=1000):
    """Be the publisher process: wait for the recorder, flood at ``rate``, print the count."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    pub = node.create_publisher(JointState, TOPIC, QoSProfile(
        depth=depth, reliability=ReliabilityPolicy.RELIABLE))
    template = bytearray(serialize_message(JointState(
        name=['gear_mesh'], position=[0.1], velocity=[0.2], effort=[0.3])))
    deadline = time.monotonic() + wait_s
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    if pub.get_subscription_count() == 0:
        print('SENT 0 0.0 (no recorder matched)', flush=True)
        return 1
    time.sleep(0.3)
    total = int(rate * seconds)
    sent = 0
    t0 = time.perf_counter()
    while sent < total:
        due = min(total, int((time.perf_counter() - t0) * rate) + 1)
        while sent < due:
            struct.pack_into('<i', template, 4, sent)       # header.stamp.sec = sequence
            pub.publish(bytes(template))
            sent += 1
        if sent < total:
            lag = (sent / rate) - (time.perf_counter() - t0)
            if lag > 0.0005:
                time.sleep(lag)
    elapsed = time.perf_counter() - t0
    print(f'SENT {sent} {elapsed:.4f}', flush=True)
    time.sleep(0.5)                                          # let the reliable tail be acked
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def count_file(path):
    """Return (sequence numbers recorded, log-time span in s) for the bench topic."""
    from mcap.reader import make_reader
    seqs, first, last = set(), None, None
    with open(path, 'rb') as f:
        for _, _, message in make_reader(f).iter_messages(topics=[TOPIC]):
            seqs.add(struct.unpack_from('<i', message.data, 4)[0])
            first = message.log_time if first is None else first
            last = message.log_time
    span = (last - first) / 1e9 if first is not None else 0.0
    return seqs, span


def run_rate(rate, seconds, workdir, depth=None, pub_depth=1000, recorder=None):
    """Run one recorder (``recorder``: a script, default the module) + publisher; return a row."""
    import domain_coordinator
    from gear_ros.rosenv import ros_env
    tag = 'current' if recorder is None else Path(recorder).stem
    out = Path(workdir) / f'bench_{tag}_{rate}_{depth}.mcap'
    out.unlink(missing_ok=True)
    cmd = [PY] + (['-m', 'gear_ros.nodes.recorder'] if recorder is None else [str(recorder)])
    with domain_coordinator.domain_id() as domain_id:
        env = ros_env(domain_id=domain_id)
        rec = subprocess.Popen(
            cmd + ['-o', str(out), '--topics', TOPIC]
            + ([] if depth is None else ['--depth', str(depth)]),
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            cpu0, rec0 = _children_cpu(), _process_cpu(rec.pid)
            pub = subprocess.run(
                [PY, __file__, '--publish', str(rate), '--seconds', str(seconds),
                 '--pub-depth', str(pub_depth)],
                env=env, capture_output=True, text=True, timeout=seconds * 4 + 60)
            cpu1, rec_cpu = _children_cpu(), _process_cpu(rec.pid) - rec0
            time.sleep(1.0)
        finally:
            rec.send_signal(signal.SIGINT)
            try:
                log, _ = rec.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                rec.kill()
                log, _ = rec.communicate()
    line = next((ln for ln in pub.stdout.splitlines() if ln.startswith('SENT')), None)
    if line is None or rec.returncode != 0:
        raise RuntimeError(f'rate {rate}: publisher said {pub.stdout!r} {pub.stderr[-500:]!r}; '
                           f'recorder rc={rec.returncode} log={log[-800:]!r}')
    sent, elapsed = int(line.split()[1]), float(line.split()[2])
    seqs, span = count_file(out)
    recorded = len(seqs & set(range(sent)))
    return {'target': rate, 'offered': sent / elapsed if elapsed else 0.0, 'sent': sent,
            'recorded': recorded, 'recorded_rate': recorded / span if span else 0.0,
            'drops': sent - recorded, 'mb': out.stat().st_size / 1e6,
            'rec_us': 1e6 * rec_cpu / max(recorded, 1),
            'pub_us': 1e6 * (cpu1 - cpu0) / max(sent, 1)}


def _children_cpu():
    usage = os.times()
    return usage.children_user + usage.children_system


def _process_cpu(pid):
    """Return the CPU seconds (user + system, all threads) of a running process."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def main(argv=None):
    """Run the table (or, with ``--publish``, be the publisher process)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', type=int, nargs='+', default=[5000, 10000, 20000, 30000])
    parser.add_argument('--seconds', type=float, default=3.0)
    parser.add_argument('--depth', type=int, help='recorder --depth (default: its own)')
    parser.add_argument('--pub-depth', type=int, metavar='N',
                        help='publisher keep-last depth (default: 4 s of messages at the rate, '
                             "the span of the loop topics' history)")
    parser.add_argument('--baseline', type=Path, metavar='FILE',
                        help='also run this recorder script at each rate (alternating)')
    parser.add_argument('--repeat', type=int, default=1, metavar='N',
                        help='run the rates N times (default 1)')
    parser.add_argument('--keep', metavar='DIR', help='write the MCAP files to DIR and keep them')
    parser.add_argument('--publish', type=int, metavar='RATE', help=argparse.SUPPRESS)
    opts = parser.parse_args(argv)
    if opts.publish:
        return publish(opts.publish, opts.seconds, wait_s=30.0, depth=opts.pub_depth)
    if opts.baseline is not None and not opts.baseline.is_file():
        parser.error(f'--baseline {opts.baseline}: no such file')
    recorders = [('current', None)] + ([('baseline', opts.baseline)] if opts.baseline else [])
    print(f'publisher history: {opts.pub_depth or f"{HISTORY_S} s of messages"}')
    print(f'{"recorder":>9} {"target/s":>9} {"offered/s":>10} {"sent":>8} {"recorded":>9} '
          f'{"recorded/s":>11} {"drops":>7} {"drop %":>7} {"MB":>6} {"rec us/msg":>10} '
          f'{"pub us/msg":>10}  load')
    with tempfile.TemporaryDirectory() as tmp:
        workdir = opts.keep or tmp
        for _ in range(opts.repeat):
            for rate in opts.rates:
                for label, script in recorders:
                    r = run_rate(rate, opts.seconds, workdir, opts.depth,
                                 opts.pub_depth or HISTORY_S * rate, script)
                    print(f'{label:>9} {r["target"]:>9} {r["offered"]:>10.0f} {r["sent"]:>8} '
                          f'{r["recorded"]:>9} {r["recorded_rate"]:>11.0f} {r["drops"]:>7} '
                          f'{100.0 * r["drops"] / max(r["sent"], 1):>7.2f} {r["mb"]:>6.1f} '
                          f'{r["rec_us"]:>10.1f} {r["pub_us"]:>10.1f}  '
                          f'{os.getloadavg()[0]:.1f}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
