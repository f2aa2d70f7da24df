"""
Closed-loop benchmark: plant + controller processes in realtime and lockstep; prints a table.

For each case the loop runs as two processes (``gear_ros.bringup``) on a private domain; the
figures come from the plant's ``/diagnostics`` (what a user sees) and from ``/proc`` (CPU):

* achieved rate: steps per wall second over the measured window;
* late: commands not there at the start of their step, as a fraction of the steps;
* round trip: state published -> force for it received, from the plant's command lead
  (deadline of a step minus the arrival of its force): ``rtt = lookahead / rate - lead``
  (p99 from the lead's 1st percentile); in lockstep without lookahead a step is one round trip;
* CPU: user + system time of each node process per wall second (1.0 = one core);
* stalls, paused: realtime steps that started more than ``max_lag`` late (the plant or the VM
  stalled), and the wall time sim time paused for them (the achieved rate includes it).

Realtime cases run with plant and controller on one CPU (bring-up's default) and, for
comparison, free on both CPUs; ``realtime 1 kHz, lab chains`` runs the plant with the ``lab``
sensor/actuator/load preset (``gear_ros.loop.presets``, as ``gear-ros bringup --chains lab``).
Targets on the 2-core machine: 1 kHz with < 0.1 % late, with and without the lab chains;
lockstep >= 3000 steps/s.
Run: ``.venv/bin/python bench/bench_loop.py [--seconds 10] [--cases 0 5] [--domain N]``. Not a
test: timing is noisy; the load average (``uptime``) is printed before and after.
"""
import argparse
import os
import sys
import tempfile
import time

from gear_ros import topics
from gear_ros.bringup import Bringup, RosClient
from gear_ros.core import load_scenario
from gear_ros.loop import presets


def _lab_chains():
    return presets.chain_parameters(*presets.preset('lab'))


# (label, plant mode, rate, controller parameters, loop CPUs: see Bringup, plant parameters)
CASES = [
    ('realtime 1 kHz', 'realtime', 1000.0, {}, 'auto', {}),
    ('realtime 1 kHz, 2 CPUs', 'realtime', 1000.0, {}, None, {}),
    ('realtime 2 kHz', 'realtime', 2000.0, {}, 'auto', {}),
    ('lockstep', 'lockstep', None, {}, 'auto', {}),
    ('lockstep, lookahead 0', 'lockstep', None, {'lookahead': 0.0}, 'auto', {}),
    ('realtime 1 kHz, lab chains', 'realtime', 1000.0, {}, 'auto', _lab_chains()),
]
TICK = os.sysconf('SC_CLK_TCK')


def _load():
    return '/'.join(f'{v:.2f}' for v in os.getloadavg())


def cpu_seconds(pid):
    """Return user + system CPU seconds of process ``pid`` (and its threads)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def values(status):
    return {kv.key: kv.value for kv in status.values}


def plant_status(client, timeout=30.0, after_step=-1):
    msg = client.wait_for(topics.DIAGNOSTICS, lambda m: m.status[0].name.startswith(
        'gear_plant') and int(values(m.status[0])['step']) > after_step, timeout=timeout)
    return None if msg is None else values(msg.status[0])


def controller_status(client, timeout=30.0):
    msg = client.wait_for(topics.DIAGNOSTICS, lambda m: m.status[0].name.startswith(
        'gear_controller'), timeout=timeout)
    return None if msg is None else values(msg.status[0])


def run_case(label, mode, rate, controller_params, seconds, log_dir, loop_cpus='auto',
             plant_params=None, domain_id=None):
    """Run one case; return a dict of figures."""
    with Bringup('baseline', mode=mode, rate_hz=rate, controller_params=controller_params,
                 plant_params=plant_params, loop_cpus=loop_cpus, domain_id=domain_id,
                 log_dir=os.path.join(log_dir, label.replace(' ', '_').replace(',', ''))) as loop:
        with RosClient(loop.domain_id) as client:
            first = plant_status(client, timeout=60.0, after_step=0)
            ctrl = controller_status(client)
            if first is None or ctrl is None:
                return {'case': label, 'error': f'no diagnostics (alive: {loop.alive()})'}
            pids = {name: p.pid for name, p in loop.processes.items()}
            start = plant_status(client)
            wall0 = time.monotonic()
            cpu0 = {n: cpu_seconds(pid) for n, pid in pids.items()}
            behind = 0.0
            end = start
            while time.monotonic() - wall0 < seconds:
                end = plant_status(client)
                behind = max(behind, float(end['max_behind_ms']))
            wall = time.monotonic() - wall0
            cpu = {n: (cpu_seconds(pid) - cpu0[n]) / wall for n, pid in pids.items()}
        codes = loop.stop()
    steps = int(end['steps_total']) - int(start['steps_total'])
    late = int(end['late_total']) - int(start['late_total'])
    n = int(ctrl['lookahead_steps'])
    achieved = steps / wall if steps else 0.0       # both ends: a diagnostics message received
    rtt50 = rtt99 = float('nan')
    if mode == 'realtime':
        period_ms = 1e3 / rate
        rtt50 = n * period_ms - float(end['command_lead_p50_ms'])
        rtt99 = n * period_ms - float(end['command_lead_p01_ms'])
    elif n == 0 and achieved:
        rtt50 = 1e3 / achieved                    # lockstep without lookahead: one per step
    return {'case': label, 'rate': achieved, 'target': rate or 0.0, 'late': late,
            'steps': steps, 'late_pct': 100.0 * late / steps if steps else float('nan'),
            'rtt50': rtt50, 'rtt99': rtt99, 'lookahead': n,
            'cpu_plant': cpu.get('plant', float('nan')),
            'cpu_ctrl': cpu.get('controller', float('nan')),
            'overruns': int(end['overruns_total']) - int(start['overruns_total']),
            'paused': float(end['paused_ms_total']) - float(start['paused_ms_total']),
            'behind': behind, 'codes': codes,
            'sensor_samples': (int(end['sensor_samples_total'])
                               - int(start['sensor_samples_total']))}


def print_table(rows):
    head = (f'{"case":27} {"steps/s":>9} {"target":>7} {"late %":>8} {"lookahead":>9} '
            f'{"rtt p50 ms":>10} {"rtt p99 ms":>10} {"cpu plant":>9} {"cpu ctrl":>8} '
            f'{"max behind ms":>13} {"stalls":>6} {"paused ms":>9} {"sensed":>9}')
    print(head)
    print('-' * len(head))
    for r in rows:
        if 'error' in r:
            print(f'{r["case"]:27} {r["error"]}')
            continue
        print(f'{r["case"]:27} {r["rate"]:9.0f} {r["target"]:7.0f} {r["late_pct"]:8.3f} '
              f'{r["lookahead"]:9d} {r["rtt50"]:10.2f} {r["rtt99"]:10.2f} '
              f'{r["cpu_plant"]:9.2f} {r["cpu_ctrl"]:8.2f} {r["behind"]:13.1f} '
              f'{r["overruns"]:6d} {r["paused"]:9.1f} {r["sensor_samples"]:9d}')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='measured window per case')
    parser.add_argument('--cases', nargs='+', type=int, help='indices into the case list')
    parser.add_argument('--domain', type=int, help='ROS_DOMAIN_ID for every case (default: a '
                        'private one per case)')
    args = parser.parse_args(argv)
    if not 0.5 <= args.seconds <= 600.0:
        parser.error('--seconds must be in [0.5, 600]')
    cases = [CASES[i] for i in args.cases] if args.cases else CASES
    rows = []
    load_before = _load()
    with tempfile.TemporaryDirectory(prefix='bench_loop_') as log_dir:
        for label, mode, rate, ctrl, cpus, plant_params in cases:
            rows.append(run_case(label, mode, rate, ctrl, args.seconds, log_dir, cpus,
                                 plant_params, args.domain))
            print(f'  done: {label}', file=sys.stderr)
    print(f'closed loop, baseline scenario, dt = {load_scenario("baseline")[0].dt:g}, '
          f'{args.seconds:g} s per case, executor '
          f'{os.environ.get("GEAR_ROS_EXECUTOR", "events")}, '
          f'load average {load_before} before, {_load()} after ({os.cpu_count()} cores)')
    print_table(rows)
    ok_rt = next((r for r in rows if r['case'] == 'realtime 1 kHz' and 'error' not in r), None)
    ok_ls = next((r for r in rows if r['case'] == 'lockstep' and 'error' not in r), None)
    if ok_rt:
        print(f'target 1 kHz with < 0.1 % late: {"met" if ok_rt["late_pct"] < 0.1 else "NOT met"}'
              f' ({ok_rt["late_pct"]:.3f} %)')
    for r in rows:
        if r['case'] == 'realtime 1 kHz, lab chains' and 'error' not in r:
            print(f'target 1 kHz with the lab chains, < 0.1 % late: '
                  f'{"met" if r["late_pct"] < 0.1 else "NOT met"} ({r["late_pct"]:.3f} %)')
    if ok_ls:
        print(f'target lockstep >= 3000 steps/s: {"met" if ok_ls["rate"] >= 3000 else "NOT met"}'
              f' ({ok_ls["rate"]:.0f})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
