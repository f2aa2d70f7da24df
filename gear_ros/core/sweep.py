"""
Steady-state amplitude: of a trajectory, of many parameter sets, and along frequency sweeps.

"Amplitude" is the half peak-to-peak of x about its mean over whole forcing periods in steady
state (the mean is offset by the static load). Steady state is detected, not assumed: whole
periods are integrated until ``settle`` consecutive per-period amplitudes agree to ``tol``.
"""
from dataclasses import dataclass
import math

from gear_ros.core.dde import (_check, _History, _run_to_steady, MODES, N_P, OMEGA, pack,
                               RUNNING, SK, SST)
from gear_ros.core.history import buf_push, capacity_for
from gear_ros.core.params import NO_CONTROL, with_updates
from numba import njit, prange
import numpy as np

DEFAULTS = {'min_periods': 20, 'max_periods': 600, 'tol': 1e-5, 'settle': 4}


def steady_amplitude(t, x, period, periods=None):
    """
    Return ``(amplitude, mean)`` of ``x`` over the last whole ``periods`` of ``period``.

    ``periods=None`` takes every whole period in the record.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size < 2 or t.shape != x.shape:
        raise ValueError('t and x must be equal-length arrays of at least two samples')
    whole = int(math.floor((t[-1] - t[0]) / period + 1e-9))
    if whole < 1:
        raise ValueError(f'the record ({t[-1] - t[0]:.4g}) is shorter than one period '
                         f'({period:.4g})')
    n = whole if periods is None else min(int(periods), whole)
    window = x[t >= t[-1] - n * period - 1e-9]
    hi, lo = float(window.max()), float(window.min())
    return 0.5 * (hi - lo), 0.5 * (hi + lo)


@dataclass(frozen=True)
class SweepResult:
    """Steady amplitude per detuning along one sweep direction (NaN where it diverged)."""

    sigma: np.ndarray
    amplitude: np.ndarray
    mean: np.ndarray
    periods: np.ndarray
    converged: np.ndarray
    direction: str


def frequency_sweep(plant, ctrl=NO_CONTROL, sigma=(), direction='up', control='continuous',
                    **settings):
    """
    Sweep the detuning, each point continuing from the previous end state.

    The forcing phase stays continuous across points (``cos(w t + phi)``, ``phi`` carried),
    and the whole history is carried, so a branch is followed until it ends (jumps show).
    ``direction='down'`` runs the given sigma values from last to first.
    """
    _check(plant, ctrl, control)
    opts = {**DEFAULTS, **settings}
    sig = np.asarray(sigma, dtype=float)
    order = np.arange(sig.size) if direction == 'up' else np.arange(sig.size)[::-1]
    if direction not in ('up', 'down'):
        raise ValueError(f"direction must be 'up' or 'down', got {direction!r}")
    out = np.full((4, sig.size), np.nan)
    x0 = plant.static_x
    hist = _History(plant, ctrl, x0, 0.0)
    S = np.array([0.0, x0, 0.0, 0.0, RUNNING])
    phi = 0.0
    for i in order:
        p = with_updates(plant, sigma=float(sig[i]))
        _check(p, ctrl, control)
        P = pack(p, ctrl, phi, breakpoints=(i == order[0]))
        amp, mean, n, conv = _run_to_steady(P, MODES[control], *hist.arrays, S,
                                            opts['min_periods'], opts['max_periods'],
                                            opts['tol'], opts['settle'])
        out[:, i] = amp, mean, n, conv
        if S[SST] != RUNNING:
            break                         # diverged: the rest of the sweep has no state
        t_end = S[SK] * p.dt
        hist.shift(t_end)
        S[SK] = 0.0
        phi = math.fmod(phi + P[OMEGA] * t_end, 2.0 * math.pi)
    return SweepResult(sig, out[0], out[1], out[2], out[3] == 1.0, direction)


@njit(cache=True)
def _steady_one(P, mode, cap, x0, min_periods, max_periods, tol, settle, row):
    """One case of :func:`_steady_batch` (a call: the prange body then has one exit)."""
    bt = np.zeros(cap)
    bx = np.zeros(cap)
    bv = np.zeros(cap)
    ba = np.full(cap, np.nan)
    meta = np.zeros(1, dtype=np.int64)
    buf_push(bt, bx, bv, ba, meta, 0.0, x0, 0.0, math.nan)
    S = np.array([0.0, x0, 0.0, 0.0, 0.0])
    amp, mean, n, conv = _run_to_steady(P, mode, bt, bx, bv, ba, meta, S, min_periods,
                                        max_periods, tol, settle)
    row[0] = amp
    row[1] = mean
    row[2] = n
    row[3] = 1.0 if conv else 0.0
    row[4] = S[4]


@njit(cache=True, parallel=True)
def _steady_batch(Pm, mode, cap, x0s, min_periods, max_periods, tol, settle, out):
    for i in prange(Pm.shape[0]):
        _steady_one(Pm[i], mode, cap, x0s[i], min_periods, max_periods, tol, settle, out[i])


def steady_batch(cases, control='continuous', **settings):
    """
    Steady amplitude for many ``(plant, ctrl)`` pairs in one compiled, parallel call.

    Each case starts from its static equilibrium. Returns a structured dict of arrays:
    ``amplitude``, ``mean``, ``periods``, ``converged``, ``diverged``.
    """
    opts = {**DEFAULTS, **settings}
    cases = list(cases)
    for plant, ctrl in cases:
        _check(plant, ctrl, control)
    Pm = np.array([pack(p, c) for p, c in cases]).reshape(-1, N_P)
    cap = max([capacity_for(c.max_delay_T * p.period, p.dt) for p, c in cases] or [3])
    x0s = np.array([p.static_x for p, _ in cases])
    out = np.zeros((len(cases), 5))
    _steady_batch(Pm, MODES[control], cap, x0s, opts['min_periods'], opts['max_periods'],
                  opts['tol'], opts['settle'], out)
    diverged = out[:, 4] != RUNNING
    amp = np.where(diverged, np.nan, out[:, 0])
    return {'amplitude': amp, 'mean': np.where(diverged, np.nan, out[:, 1]),
            'periods': out[:, 2].astype(int), 'converged': out[:, 3] == 1.0,
            'diverged': diverged}


__all__ = ['steady_amplitude', 'frequency_sweep', 'steady_batch', 'SweepResult']
