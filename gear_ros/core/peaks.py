"""
Resonance peaks located by refinement, not by a parabola through grid points.

Continuation sweeps that keep their states, then a golden-section search on the detuning with
re-simulation. A sweep over a coarse sigma grid only brackets the peak. :func:`refine_peak`
searches the bracket ``[sigma_(i-1), sigma_(i+1)]`` around the sweep's largest amplitude by
golden section on ``-A(sigma)``, where every ``A(sigma)`` is a new steady state continued from
the nearest already computed state *before* it in the sweep direction (history, state and
forcing phase, as :func:`gear_ros.core.sweep.frequency_sweep` carries them). So the branch the
sweep followed is followed into the bracket: where the peak sits next to a jump (the branch
ends at a fold just past its maximum), points past the fold fall to the other branch and the
search closes in on the branch's maximum from the side where the branch still exists. No
parabola is fitted through a jump (where it overshoots: :func:`parabola_peak`).

Tolerance: the search stops when the bracket is shorter than ``xatol`` in sigma (default
``1e-4``, about 1/150 of the claims grid step); the peak reported is the largest amplitude
actually simulated, each one a steady state to the sweep's ``tol`` (relative change of the
per-period amplitude, default 1e-5). On a smooth peak the amplitude error from the sigma
tolerance is second order (``A'' xatol^2 / 8``, below 1e-7 here); at a fold it is first order,
``A'(sigma) xatol`` on the branch side.
"""
from dataclasses import dataclass
import math
from types import SimpleNamespace

from gear_ros.core.dde import _check, _History, _run_to_steady, MODES, OMEGA, pack, RUNNING, \
    SK, SST
from gear_ros.core.params import NO_CONTROL, with_updates
from gear_ros.core.sweep import DEFAULTS, sweep_with_states
import numpy as np

XATOL = 1e-4
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0          # 0.618...
MAX_EVALUATIONS = 60
STEADY_KINDS = ('periodic', 'period-n')     # responses with a steady amplitude


@dataclass
class State:
    """A continued state: delay-line arrays, state vector and forcing phase at a sigma."""

    sigma: float
    arrays: tuple
    S: np.ndarray
    phi: float
    fresh: bool                                    # the constant initial history (t = 0)

    def copy(self):
        """Return a deep copy: the kernels write into the arrays."""
        return State(self.sigma, tuple(a.copy() for a in self.arrays), self.S.copy(), self.phi,
                     self.fresh)


def initial_state(plant, ctrl, sigma):
    """Return the constant static history the sweeps start from."""
    hist = _History(plant, ctrl, plant.static_x, 0.0)
    return State(float(sigma), hist.arrays, np.array([0.0, plant.static_x, 0.0, 0.0, RUNNING]),
                 0.0, True)


def continue_to(state, plant, ctrl, sigma, control='continuous', **settings):
    """
    Run to the steady state at ``sigma`` from ``state`` (left untouched).

    Returns ``(amplitude, mean, periods, converged, end_state)``; ``end_state`` is ``None``
    where the run diverged (amplitude NaN). Bit for bit the arithmetic of one point of
    :func:`gear_ros.core.sweep.frequency_sweep`.
    """
    opts = {**DEFAULTS, **settings}
    s = state.copy()
    p = with_updates(plant, sigma=float(sigma))
    _check(p, ctrl, control)
    P = pack(p, ctrl, s.phi, breakpoints=s.fresh)
    amp, mean, n, conv = _run_to_steady(P, MODES[control], *s.arrays, s.S, opts['min_periods'],
                                        opts['max_periods'], opts['tol'], opts['settle'])
    if s.S[SST] != RUNNING:
        return math.nan, math.nan, n, False, None
    t_end = s.S[SK] * p.dt
    s.arrays[0][:] -= t_end                     # _History.shift: a new segment starts at t = 0
    s.S[SK] = 0.0
    s.phi = math.fmod(s.phi + P[OMEGA] * t_end, 2.0 * math.pi)
    s.sigma, s.fresh = float(sigma), False
    return amp, mean, n, conv, s


def sweep(plant, ctrl=NO_CONTROL, sigma=(), direction='up', control='continuous', **settings):
    """
    Sweep as :func:`gear_ros.core.sweep.frequency_sweep` does, keeping the state at each point.

    Returns ``(SweepResult, states)``; ``states[i]`` is the :class:`State` after ``sigma[i]``
    (``None`` where not reached or diverged). Points are classified (a point that is not
    periodic has no steady amplitude: NaN), without the multipliers, which no peak reads.
    """
    if direction not in ('up', 'down'):
        raise ValueError(f"direction must be 'up' or 'down', got {direction!r}")
    result, kept = sweep_with_states(plant, ctrl, sigma, direction, control, stability=False,
                                     **settings)
    return result, [None if k is None else State(*k, False) for k in kept]


@dataclass(frozen=True)
class Peak:
    """A refined peak: where, how large, how it was found."""

    sigma: float
    amplitude: float
    method: str                     # 'golden' (refined), 'edge' (max at the grid's end), 'none'
    bracket: tuple                  # (lo, hi) searched
    evaluations: int
    xatol: float
    first_harmonic: float = math.nan  # |X_1| of the response at ``sigma`` (not refined itself)


def classify_state(state, plant, ctrl, control='continuous'):
    """
    Classify the response a continued :class:`State` settled on and measure its amplitudes.

    :func:`gear_ros.core.sweep.classify_point` on a copy of the state (a ``CLASS_RECORD``-period
    record, longer where it is not period 1; no Floquet multipliers). Returns its ``PointClass``.
    """
    from gear_ros.core.sweep import classify_point
    p = with_updates(plant, sigma=float(state.sigma))
    _check(p, ctrl, control)
    P = pack(p, ctrl, state.phi, breakpoints=state.fresh)
    return classify_point(p, ctrl, P, MODES[control], SimpleNamespace(arrays=state.arrays),
                          state.S, state.phi, stability=False)


def refine_peak(plant, ctrl, result, states, control='continuous', xatol=XATOL, **settings):
    """
    Locate the peak of one sweep direction by golden section with re-simulation.

    Parameters
    ----------
    plant, ctrl, control, settings
        As for the sweep (the same steady-state settings).
    result, states
        A :func:`sweep` result and its states.
    xatol : float
        Stop when the bracket is shorter than this (sigma).

    Returns
    -------
    Peak
        ``method='edge'`` where the sweep's largest amplitude is its first or last point (no
        bracket: the grid value), ``'none'`` where no point is finite. ``first_harmonic`` is
        ``|X_1|`` at the peak's sigma: the sweep's value at a grid point, else measured by
        :func:`classify_state` from the refined end state (the search maximises the half
        peak-to-peak; the first harmonic is measured where that peak is, not searched for).

    """
    if not xatol > 0.0:
        raise ValueError(f'xatol must be > 0, got {xatol}')
    a = result.amplitude
    if not np.any(np.isfinite(a)):
        return Peak(math.nan, math.nan, 'none', (math.nan, math.nan), 0, xatol)
    i = int(np.nanargmax(a))
    up = result.direction == 'up'
    before, after = (i - 1, i + 1) if up else (i + 1, i - 1)
    if not (0 <= before < a.size and 0 <= after < a.size) or states[before] is None:
        return Peak(float(result.sigma[i]), float(a[i]), 'edge',
                    (float(result.sigma[i]), float(result.sigma[i])), 0, xatol,
                    float(result.first_harmonic[i]))
    sign = 1.0 if up else -1.0
    # Continuation starts: every state computed so far, on the branch the sweep followed.
    starts = {float(result.sigma[before]): states[before]}
    if states[i] is not None:
        starts[float(result.sigma[i])] = states[i]
    values = {float(result.sigma[before]): float(a[before]), float(result.sigma[i]): float(a[i])}
    if np.isfinite(a[after]):
        values[float(result.sigma[after])] = float(a[after])

    def amplitude(s):
        if s in values:
            return values[s] if math.isfinite(values[s]) else -math.inf
        origin = max((k for k in starts if sign * (s - k) > 0.0), key=lambda k: sign * k)
        amp, _, _, _, end = continue_to(starts[origin], plant, ctrl, s, control, **settings)
        values[s] = amp
        if end is not None:
            starts[s] = end
        return amp if math.isfinite(amp) else -math.inf

    lo, hi = sorted((float(result.sigma[before]), float(result.sigma[after])))
    c = hi - GOLDEN * (hi - lo)
    d = lo + GOLDEN * (hi - lo)
    fc, fd = amplitude(c), amplitude(d)
    evaluations = 2
    while hi - lo > xatol and evaluations < MAX_EVALUATIONS:
        if fc >= fd:
            hi, d, fd = d, c, fc
            c = hi - GOLDEN * (hi - lo)
            fc = amplitude(c)
        else:
            lo, c, fc = c, d, fd
            d = lo + GOLDEN * (hi - lo)
            fd = amplitude(d)
        evaluations += 1
    bracket = tuple(sorted((float(result.sigma[before]), float(result.sigma[after]))))
    # The largest simulated amplitude whose response is steady: the grid points are classified
    # already (not periodic: NaN); a refined point is classified here, and one that is not
    # periodic (quasi-periodic, chaotic: no steady amplitude) is passed over for the next.
    for s_best in sorted((s for s, v in values.items() if math.isfinite(v)),
                         key=values.get, reverse=True):
        grid = np.flatnonzero(result.sigma == s_best)
        if grid.size:
            return Peak(s_best, values[s_best], 'golden', bracket, evaluations, xatol,
                        float(result.first_harmonic[grid[0]]))
        point = classify_state(starts[s_best], plant, ctrl, control)
        if point.kind in STEADY_KINDS:
            return Peak(s_best, values[s_best], 'golden', bracket, evaluations, xatol,
                        float(point.harmonics[1]))
    raise AssertionError('unreachable: the largest grid point is steady and among the values')


def sweep_peak(plant, ctrl=NO_CONTROL, sigma=(), control='continuous', xatol=XATOL, **settings):
    """
    Up and down sweeps and the refined peak of the direction with the larger amplitude.

    Returns ``(up, down, Peak)``. Where both directions reach the same largest grid value
    (no hysteresis at the peak), the up sweep is refined.
    """
    up, up_states = sweep(plant, ctrl, sigma, 'up', control, **settings)
    down, down_states = sweep(plant, ctrl, sigma, 'down', control, **settings)
    best_up = np.nanmax(up.amplitude) if np.any(np.isfinite(up.amplitude)) else -math.inf
    best_down = np.nanmax(down.amplitude) if np.any(np.isfinite(down.amplitude)) else -math.inf
    if best_down > best_up:
        peak = refine_peak(plant, ctrl, down, down_states, control, xatol, **settings)
    else:
        peak = refine_peak(plant, ctrl, up, up_states, control, xatol, **settings)
    return up, down, peak


def parabola_peak(sigma, a):
    """
    Return ``(sigma, a)`` of the parabola through the grid maximum and its two neighbours.

    The old estimate, kept to compare against (it overshoots where the peak sits at a jump).
    """
    i = int(np.nanargmax(a))
    if 0 < i < a.size - 1 and np.all(np.isfinite(a[i - 1:i + 2])):
        y0, y1, y2 = a[i - 1:i + 2]
        den = y0 - 2 * y1 + y2
        if den < 0:
            d = 0.5 * (y0 - y2) / den
            h = sigma[1] - sigma[0]
            return sigma[i] + d * h, y1 - 0.25 * (y0 - y2) * d
    return sigma[i], a[i]
