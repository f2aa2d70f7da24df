"""
Benchmark the tuner node in realtime: plant + controller + tuner + recorder, run-up profile.

One run of ``gear_ros.bringup`` (private ROS domain, localhost discovery) at 1 kHz with the
``run_up`` profile and ``--tuner METHOD`` (optionally an optimum table, built first and
cached, and the lab chains with the chain model), recorded to MCAP, stopped when the
profile has played (its sim time reached) or after ``--timeout`` wall seconds. From the
recording:

* every forcing period of the true ``x`` (transients included) against the offline optimum
  at its sigma (``bench_tuner.reference``: 3^4 grid + Nelder-Mead, interpolated), from the
  first period within 10 % on;
* every setting the controller took, re-checked (``gear-ros tune --check``'s
  :func:`check_recording`; with the chains the chain-aware abscissa);
* the tuner's diagnostics: searches, the largest sample queue behind the plant, and the
  share of its 1 Hz reports with a search running (how busy its worker was);
* the plant's pace: sim steps per wall second over the run.

Run: ``.venv/bin/python bench/bench_tuner_realtime.py [--method model] [--table-spacing 0.01]
[--chains lab] [--reference-cache FILE]``. Not a test: it takes the profile's length in wall
time (about 330 s at 1 kHz).
"""
import argparse
import math
import os
import tempfile
import time

from bench_tuner import every_period, reference, WITHIN
from gear_ros import topics
from gear_ros.bringup import Bringup, RosClient
from gear_ros.cli.tune import check_recording
from gear_ros.core.params import ControllerParams, PlantParams
from gear_ros.io import bag_io
from gear_ros.io.state_series import read_state_series
from gear_ros.loop.optimum_table import path_points
from gear_ros.loop.presets import preset
from gear_ros.loop.profiles import load_profile
from gear_ros.loop.table_builder import table_for
from gear_ros.loop.tuner import TunerParams
import numpy as np


def tuner_reports(path):
    """Return the tuner's diagnostics values over the recording (one dict per report)."""
    out = []
    for m in bag_io.iter_messages(path, topics=[topics.DIAGNOSTICS]):
        for status in m.message.status:
            if status.name == 'gear_tuner: tuning':
                out.append({kv.key: kv.value for kv in status.values})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--method', default='model', choices=('model', 'bo', 'es'))
    ap.add_argument('--table-spacing', type=float, default=0.01,
                    help='optimum table along the run-up (0: none)')
    ap.add_argument('--chains', default='ideal', choices=('ideal', 'lab', 'degraded'))
    ap.add_argument('--rate', type=float, default=0.1, help='every rate limit per period')
    ap.add_argument('--timeout', type=float, default=900.0, help='wall seconds at most')
    ap.add_argument('--reference-points', type=int, default=25)
    ap.add_argument('--reference-cache')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--keep', help='keep the recording at this path')
    args = ap.parse_args()
    print(f'# bench_tuner_realtime (load {"/".join(f"{v:.2f}" for v in os.getloadavg())}, '
          f'method {args.method}, chains {args.chains}, table spacing {args.table_spacing:g})')
    profile = load_profile('run_up')
    rates = {f'rate_{n}': args.rate for n in ('g1', 'g2', 'tau_d_T', 'tau_v_T')}
    tuner = {'method': args.method, 'profile': 'run_up', **rates}
    plant_params = {'profile': 'run_up'}
    if args.chains != 'ideal':
        from gear_ros.loop.presets import chain_parameters
        plant_params.update(chain_parameters(*preset(args.chains)))
        tuner['model'] = args.chains
    if args.table_spacing > 0 and args.method != 'es':
        t0 = time.perf_counter()
        table = table_for(PlantParams(), ControllerParams(), TunerParams(
            method=args.method, **rates), path_points(profile, PlantParams(),
                                                      args.table_spacing),
            args.chains, workers=args.workers)
        print(f'optimum table: {len(table)} points, {time.perf_counter() - t0:.0f} s '
              f'({table.path})')
        tuner['optimum_table'] = table.path
    sigmas = np.linspace(-0.3, 0.3, args.reference_points)
    ref = reference(sigmas, TunerParams(), args.chains, args.workers, args.reference_cache)

    def optimum_of(sigma):
        return float(np.interp(sigma, sigmas, ref))

    with tempfile.TemporaryDirectory() as tmp:
        path = args.keep or os.path.join(tmp, 'run.mcap')
        t_end = profile.duration
        wall0 = time.monotonic()
        steps_end = int(round(t_end / PlantParams().dt))
        with Bringup('baseline', mode='realtime', record=path, plant_params=plant_params,
                     tuner_params=tuner, log_dir=os.path.join(tmp, 'logs')) as loop, \
                RosClient(loop.domain_id) as client:
            while time.monotonic() - wall0 < args.timeout and loop.alive():
                msg = client.wait_for(topics.DIAGNOSTICS, lambda m: m.status[0].name.startswith(
                    'gear_plant'), timeout=10.0)
                if msg is not None and int({kv.key: kv.value for kv in msg.status[0].values}[
                        'step']) >= steps_end:
                    break
        wall = time.monotonic() - wall0
        series = read_state_series(path)
        reports = tuner_reports(path)
        sensor, actuator, _ = preset(args.chains)
        check = check_recording(path, PlantParams(), ControllerParams(), TunerParams().min_margin,
                                None if args.chains == 'ideal' else (sensor, actuator))
    t, x = series.t, series.x
    print(f'plant: {t[-1]:.0f} sim time units in {wall:.0f} s wall '
          f'({t[-1] / PlantParams().dt / wall:.0f} steps/s; the profile is {t_end:.0f})')
    trace = {'t': t.tolist(), 'x': x.tolist()}
    listed = every_period(trace, profile, optimum_of, 0.0)
    periods = [x for _, _, x in listed]
    first = next((i for i, r in enumerate(periods) if r <= WITHIN), None)
    if first is None:
        print('no forcing period within 10 % of the optimum')
    else:
        rest = periods[first:]
        T0 = PlantParams(sigma=-0.3).forcing_period
        print(f'every forcing period of the true x from the first within 10 % (period '
              f'{first}, t ~ {first * T0:.0f}): {sum(r <= WITHIN for r in rest)} of '
              f'{len(rest)} within 10 %, {sum(r <= 1.25 for r in rest)} within 25 %, max '
              f'{max(rest):.3f}, median {np.median(rest):.3f}; over 10 %: '
              + (', '.join(f't {t:.0f} sigma {sg:+.3f} {x:.2f}x' for t, sg, x in listed[first:]
                           if x > WITHIN) or 'none'))
    searching = [r.get('searching') == 'True' for r in reports]
    waiting = [int(r.get('samples_waiting', 0)) for r in reports]
    last = reports[-1] if reports else {}
    print(f'tuner: {last.get("optimisations", "?")} optimisations, {last.get("applied", "?")} '
          f'applied, {last.get("rollbacks", "?")} rollbacks; a search running in '
          f'{sum(searching)} of {len(searching)} reports; largest queue {max(waiting or [0])} '
          f'samples ({max(waiting or [0]) * PlantParams().dt:.1f} sim time units)')
    print(f'settings the controller took: {len(check["settings"])}, unstable or within the '
          f'margin: {check["unstable"]}, max abscissa {check["max_abscissa"]:.4f}'
          + ('' if args.chains == 'ideal' else ' (chain-aware)'))
    if math.isfinite(check['max_abscissa']) and check['unstable']:
        raise SystemExit(1)


if __name__ == '__main__':
    main()
