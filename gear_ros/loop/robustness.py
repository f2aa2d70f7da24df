"""
What a real loop costs the control: sweeps of one chain element at a time, and Monte Carlo.

Amplitude reduction against sensor noise, actuator bandwidth and sensor delay, the best
``tau_d`` as the sensor delay grows, and Monte Carlo confidence intervals for the presets.

Amplitude: half the peak-to-peak of the true ``x`` over the last ``steady_periods`` forcing
periods (``monte_carlo``). Reduction: ``1 - A_controlled / A_open``, with ``A_open`` the
amplitude without control under the same load. Every random case is averaged over seeds with a
95 % Student-t interval; the seeds run in parallel (numba ``prange``).
"""
from dataclasses import replace
import math

from gear_ros.core.params import NO_CONTROL
from gear_ros.core.units import DEFAULT_UNITS
from gear_ros.loop.actuator import IDEAL_ACTUATOR
from gear_ros.loop.load import IDEAL_LOAD
from gear_ros.loop.offline import mean_ci, monte_carlo
from gear_ros.loop.presets import preset
from gear_ros.loop.sensor import IDEAL_SENSOR
import numpy as np

NOISE_UM = (0.0, 0.1, 0.3, 1.0, 3.0)
BANDWIDTH_HZ = (0.0, 20e3, 10e3, 5e3, 2e3, 1e3, 500.0)     # 0: ideal (infinite)
DELAY_MS = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2)
TAU_D_T = tuple(np.round(np.linspace(0.0, 0.6, 13), 4))


def _amp(plant, ctrl, chains, seeds, periods, steady):
    a = monte_carlo(plant, ctrl, *chains, seeds=seeds, periods=periods,
                    steady_periods=steady)
    return mean_ci(a) if a.size > 1 else (float(a[0]), 0.0)


def study(plant, ctrl, units=DEFAULT_UNITS, seeds=8, periods=100, steady_periods=20,
          mc_seeds=100, mc_periods=200, noise_um=NOISE_UM, bandwidth_hz=BANDWIDTH_HZ,
          delay_ms=DELAY_MS, tau_d_T=TAU_D_T, presets=('lab', 'degraded'), progress=None):
    """
    Run the robustness study; return a JSON-ready dict of arrays (see the module doc).

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The gear and the designed delayed feedback.
    units : GearUnits
        Physical scales (noise in um, bandwidth in Hz, delay in ms).
    seeds, periods, steady_periods : int
        Seeds per random sweep point and run length (forcing periods).
    mc_seeds, mc_periods : int
        The Monte Carlo of each preset.
    noise_um, bandwidth_hz, delay_ms, tau_d_T : sequence of float
        The sweeps (``bandwidth_hz`` 0 = ideal actuator).
    presets : sequence of str
        Chain presets for the Monte Carlo.
    progress : callable, optional
        ``progress(message)`` after each block.

    Returns
    -------
    dict
        ``open``, ``noise``, ``bandwidth``, ``delay``, ``monte_carlo`` entries.

    """
    say = progress or (lambda message: None)
    ideal = (IDEAL_SENSOR, IDEAL_ACTUATOR, IDEAL_LOAD)
    a_open = _amp(plant, NO_CONTROL, ideal, 1, periods, steady_periods)[0]
    a_ideal = _amp(plant, ctrl, ideal, 1, periods, steady_periods)[0]
    out = {'open': {'amplitude': a_open, 'controlled_ideal': a_ideal,
                    'reduction_ideal': 1.0 - a_ideal / a_open}}
    rows = []
    for n_um in noise_um:
        s = replace(IDEAL_SENSOR, noise_rms=units.from_um(n_um))
        m, h = _amp(plant, ctrl, (s, IDEAL_ACTUATOR, IDEAL_LOAD), seeds if n_um else 1,
                    periods, steady_periods)
        rows.append((n_um, m, h))
    out['noise'] = _table(rows, 'noise_um', a_open)
    say('sensor noise done')
    rows = []
    for bw in bandwidth_hz:
        a = (replace(IDEAL_ACTUATOR, order=2, bandwidth=units.from_hz(bw)) if bw
             else IDEAL_ACTUATOR)
        m, h = _amp(plant, ctrl, (IDEAL_SENSOR, a, IDEAL_LOAD), 1, periods, steady_periods)
        rows.append((bw, m, h))
    out['bandwidth'] = _table(rows, 'bandwidth_hz', a_open)
    say('actuator bandwidth done')
    grid = np.full((len(delay_ms), len(tau_d_T)), math.nan)
    for i, d_ms in enumerate(delay_ms):
        s = replace(IDEAL_SENSOR, delay=units.from_ms(d_ms))
        for j, tau in enumerate(tau_d_T):
            c = replace(ctrl, tau_d_T=float(tau), max_delay_T=max(ctrl.max_delay_T, tau))
            grid[i, j] = _amp(plant, c, (s, IDEAL_ACTUATOR, IDEAL_LOAD), 1, periods,
                              steady_periods)[0]
    best = [float(tau_d_T[int(np.nanargmin(r))]) if np.isfinite(r).any() else math.nan
            for r in grid]
    delay_T = [units.from_ms(d) / plant.period for d in delay_ms]
    at_design = []
    for d_ms in delay_ms:
        s = replace(IDEAL_SENSOR, delay=units.from_ms(d_ms))
        at_design.append(_amp(plant, ctrl, (s, IDEAL_ACTUATOR, IDEAL_LOAD), 1, periods,
                              steady_periods)[0])
    out['delay'] = {'delay_ms': list(delay_ms), 'delay_T': delay_T, 'tau_d_T': list(tau_d_T),
                    'amplitude': grid.tolist(), 'best_tau_d_T': best,
                    'amplitude_at_design': at_design,
                    'reduction_at_design': [1.0 - a / a_open for a in at_design],
                    'design_tau_d_T': ctrl.tau_d_T}
    say('sensor delay done')
    mc = {}
    for name in presets:
        chains = preset(name, units)
        a_open_p = np.nanmean(monte_carlo(plant, NO_CONTROL, *chains, seeds=min(mc_seeds, 20),
                                          periods=mc_periods, steady_periods=steady_periods))
        amps = monte_carlo(plant, ctrl, *chains, seeds=mc_seeds, periods=mc_periods,
                           steady_periods=steady_periods)
        m, h = mean_ci(amps)
        red = 1.0 - amps / a_open_p
        rm, rh = mean_ci(red)
        mc[name] = {'amplitude': amps.tolist(), 'mean': m, 'ci95': h,
                    'amplitude_um': units.um(m), 'ci95_um': units.um(h),
                    'open_amplitude': float(a_open_p), 'reduction_mean': rm,
                    'reduction_ci95': rh, 'diverged': int(np.sum(~np.isfinite(amps)))}
        say(f'Monte Carlo {name} done')
    out['monte_carlo'] = mc
    return out


def _table(rows, key, a_open):
    xs, ms, hs = zip(*rows)
    return {key: list(xs), 'amplitude': list(ms), 'ci95': list(hs),
            'reduction': [1.0 - m / a_open for m in ms],
            'reduction_ci95': [h / a_open for h in hs]}
