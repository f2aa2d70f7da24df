"""
Steady-state amplitude: of a trajectory, of many parameter sets, and along frequency sweeps.

"Amplitude" is the half peak-to-peak of x about its mean over whole forcing periods in steady
state (the mean is offset by the static load). Steady state is detected, not assumed: whole
periods are integrated until ``settle`` consecutive per-period amplitudes agree to ``tol``.

Along a sweep every settled point is also classified (periodic, period-n, quasi-periodic,
chaotic: :mod:`gear_ros.core.response_class`), measured twice (half peak-to-peak and the
harmonics ``|X_k|`` of the forcing frequency, the first harmonic among them), and judged by
the Floquet multipliers of the periodic orbit it settled on (:mod:`gear_ros.core.floquet`).
A point that is not periodic has no steady amplitude: ``half_p2p`` and ``first_harmonic`` are
NaN there, its class says why, ``envelope`` says how far it swings.
"""
from dataclasses import dataclass
import math

from gear_ros.core.dde import (_check, _History, _run, _run_to_steady, MODES, N_P, OMEGA,
                               pack, RUNNING, SK, SST, SU, SV, SX)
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


CLASS_RECORD = 16          # forcing periods recorded per point for the first class test
LONG_RECORD = 128          # ... and when the first test finds no repeating section
HARMONICS = 5              # harmonics 0..HARMONICS reported per point
ORBIT_M = 63               # collocation points of the periodic orbit behind the multipliers
MATCH = 1e-3               # the orbit must reproduce the simulated period to this (max |dx|)


@dataclass(frozen=True)
class SweepResult:
    """
    One continuation sweep in the detuning: per point, what the response is and its amplitudes.

    Attributes
    ----------
    sigma : ndarray
        Detuning of each point (in the given order; ``direction`` says which way it was run).
    half_p2p : ndarray
        Steady half peak-to-peak of ``x``; NaN where the sweep diverged and where the response
        is not periodic (quasi-periodic, chaotic): those have no steady amplitude.
    first_harmonic : ndarray
        Amplitude ``|X_1|`` of ``x`` at the forcing frequency (NaN as ``half_p2p``).
    harmonics : ndarray, shape (n, HARMONICS + 1)
        ``|X_k|``, ``k = 0..HARMONICS`` (``k = 0``: the mean), NaN as ``half_p2p``.
    envelope : ndarray
        Half peak-to-peak over the classified record whatever the class (how far a
        non-periodic response swings); NaN where it diverged.
    window_half_p2p : ndarray
        Half peak-to-peak over the last ``settle`` periods of the steady-state test, whatever
        the class (what this field held before classes existed; the batch kernels compute it).
    mean, periods, converged : ndarray
        Mid level of the window, periods run, whether the steady-state test passed.
    response : ndarray of str
        ``'periodic'``, ``'period-n'`` (``section_period`` > 1), ``'quasi-periodic'``,
        ``'chaotic'``, ``'diverged'``; ``''`` when not classified (``classify=False``).
    section_period : ndarray of int
        Period of the stroboscopic section in forcing periods (0: none).
    radius : ndarray
        Largest Floquet multiplier modulus of the period-1 orbit the point settled on; NaN
        where not computed (not period-1, ``stability=False``, ``control='sampled'``, active
        saturation, or Newton's orbit does not reproduce the simulated one).
    leading : ndarray of complex
        That multiplier.
    direction : str
        ``'up'`` or ``'down'``.

    """

    sigma: np.ndarray
    half_p2p: np.ndarray
    first_harmonic: np.ndarray
    harmonics: np.ndarray
    envelope: np.ndarray
    window_half_p2p: np.ndarray
    mean: np.ndarray
    periods: np.ndarray
    converged: np.ndarray
    response: np.ndarray
    section_period: np.ndarray
    radius: np.ndarray
    leading: np.ndarray
    direction: str

    @property
    def amplitude(self):
        """Steady half peak-to-peak (``half_p2p``; NaN where there is none)."""
        return self.half_p2p

    @property
    def stable(self):
        """Return ``radius < 1`` per point: stable by the multipliers (False where unknown)."""
        return np.nan_to_num(self.radius, nan=np.inf) < 1.0

    @property
    def harmonic_content(self):
        """Return ``sqrt(sum_{k >= 2} |X_k|^2) / |X_1|`` per point (NaN where not periodic)."""
        with np.errstate(all='ignore'):
            return np.sqrt(np.sum(self.harmonics[:, 2:] ** 2, axis=1)) / self.harmonics[:, 1]

    @property
    def steady(self):
        """Return True where the response is periodic (period 1 or n)."""
        return np.isin(self.response, ('periodic', 'period-n'))

    def transitions(self):
        """
        Class changes between neighbouring points, in the order the sweep ran them.

        Returns ``[(index_from, index_to, class_from, class_to)]``.
        """
        order = np.arange(self.sigma.size)
        if self.direction == 'down':
            order = order[::-1]
        out = []
        for a, b in zip(order, order[1:]):
            if self.response[a] != self.response[b] and self.response[b]:
                out.append((int(a), int(b), str(self.response[a]), str(self.response[b])))
        return out


@dataclass(frozen=True)
class PointClass:
    """What :func:`classify_point` found for one settled sweep point."""

    kind: str
    section_period: int
    half_p2p: float
    harmonics: np.ndarray
    envelope: float
    radius: float
    leading: complex


def _record(P, mode, hist, S, periods, period, dt):
    """Integrate ``periods`` more forcing periods on copies of the history and state."""
    arrays = [a.copy() for a in hist.arrays]
    S = S.copy()
    n = int(math.ceil(periods * period / dt)) + 2
    out = np.empty((3, n + 1))
    out[:, 0] = S[SX], S[SV], S[SU]
    k0 = S[SK]
    done = _run(P, mode, *arrays, S, n, out[0, 1:], out[1, 1:], out[2, 1:])
    t = (k0 + np.arange(done + 1)) * dt
    return t, out[0, :done + 1], out[1, :done + 1], out[2, :done + 1], done == n


def _orbit_from_record(plant, ctrl, t, x, phi):
    """
    Periodic orbit by Newton's method started from the record's last forcing period.

    The record's forcing is ``cos(w t + phi)``; the orbit's is ``cos(w s)``: ``s = t + phi/w``.
    Returns the orbit and the largest difference between it and the last recorded period.
    """
    from gear_ros.core import floquet
    Tf, w = plant.forcing_period, plant.omega
    s = np.arange(ORBIT_M) * Tf / ORBIT_M
    t_last = s - phi / w
    t_last = t_last + Tf * np.ceil((t[-1] - Tf - t_last) / Tf)
    orbit = floquet.periodic_orbit(plant, ctrl, M=ORBIT_M, x_guess=np.interp(t_last, t, x))
    tail = t >= t[-1] - Tf
    gap = float(np.max(np.abs(orbit(t[tail] + phi / w) - x[tail]))) if orbit.converged else \
        math.inf
    return orbit, gap


def _multipliers(plant, ctrl, orbit):
    from gear_ros.core import floquet
    m = floquet.multipliers(plant, ctrl, orbit=orbit)
    return m.radius, complex(m.mu[0])


def classify_point(plant, ctrl, P, mode, hist, S, phi, stability=True):
    """
    Classify the response a sweep point settled on and measure its amplitudes.

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The point's setting.
    P, mode, hist, S : kernel parameter vector, mode, ``_History`` and state after settling
        (copied, not advanced: the sweep continues from its own state).
    phi : float
        Forcing phase offset of the segment (``cos(w t + phi)``).
    stability : bool
        Floquet multipliers of the orbit the point settled on (period 1, continuous law).

    Returns
    -------
    PointClass

    Notes
    -----
    ``CLASS_RECORD`` periods are recorded and their stroboscopic section tested for repetition
    (:func:`gear_ros.core.response_class.classify`). A section that does not repeat every
    period is either a slow transient (a slowly decaying alternation passes for period 2 over
    a short record) or a response that is not period 1: when Newton's method started from the last
    period finds an orbit whose multipliers are inside the unit circle and the section
    approaches that orbit over ``LONG_RECORD`` periods, the point is periodic (a slowly
    attracting orbit, its amplitudes from the orbit); otherwise ``LONG_RECORD`` periods are
    classified (period-n; quasi-periodic: a few spectral lines in the section; chaotic:
    broadband).

    """
    from gear_ros.core import response_class as rc
    Tf, dt = plant.forcing_period, plant.dt
    t, x, v, u, ok = _record(P, mode, hist, S, CLASS_RECORD, Tf, dt)
    if not ok:
        return PointClass('diverged', 0, math.nan, np.full(HARMONICS + 1, math.nan), math.nan,
                          math.nan, complex(math.nan))
    cls = rc.classify(t, x, v, Tf, section=CLASS_RECORD, max_period=CLASS_RECORD // 2,
                      count=HARMONICS)
    exact = mode == MODES['continuous'] and not (
        ctrl.enabled and ctrl.u_max > 0.0 and np.nanmax(np.abs(u)) >= ctrl.u_max * (1 - 1e-9))
    radius, lead = math.nan, complex(math.nan)
    if cls.kind == 'periodic':
        if stability and exact:
            orbit, gap = _orbit_from_record(plant, ctrl, t, x, phi)
            if gap <= MATCH * (1.0 + cls.half_p2p):
                radius, lead = _multipliers(plant, ctrl, orbit)
        return PointClass('periodic', 1, cls.half_p2p, cls.harmonics, cls.half_p2p, radius,
                          lead)
    # Not period 1 within CLASS_RECORD: a slow transient (a decaying alternation even looks
    # like period 2 there) or a response that is not period 1.
    t, x, v, u, ok = _record(P, mode, hist, S, LONG_RECORD, Tf, dt)
    if not ok:
        return PointClass('diverged', 0, math.nan, np.full(HARMONICS + 1, math.nan), math.nan,
                          math.nan, complex(math.nan))
    if exact:
        orbit, gap = _orbit_from_record(plant, ctrl, t, x, phi)
        if orbit.converged:
            radius, lead = _multipliers(plant, ctrl, orbit)
            if radius < 1.0 and _approaches(orbit, t, x, v, phi, plant):
                h = orbit.harmonics(HARMONICS)
                return PointClass('periodic', 1, orbit.amplitude, h, orbit.amplitude, radius,
                                  lead)
    cls = rc.classify(t, x, v, Tf, section=LONG_RECORD, count=HARMONICS)
    if cls.steady:
        return PointClass(cls.kind, cls.period, cls.half_p2p, cls.harmonics, cls.half_p2p,
                          radius if cls.kind == 'periodic' else math.nan,
                          lead if cls.kind == 'periodic' else complex(math.nan))
    nan = np.full(HARMONICS + 1, math.nan)
    return PointClass(cls.kind, 0, math.nan, nan, cls.half_p2p, math.nan, complex(math.nan))


def _approaches(orbit, t, x, v, phi, plant):
    """Return True when the section's distance to ``orbit`` halves over the record."""
    from gear_ros.core import response_class as rc
    n = int(math.floor((t[-1] - t[0]) / plant.forcing_period + 1e-9))
    px, pv = rc.poincare_section(t, x, v, plant.forcing_period, n)
    ts = t[-1] - plant.forcing_period * np.arange(n)[::-1] + phi / plant.omega
    d = np.hypot(px - orbit(ts), pv - orbit.derivative(ts))
    q = max(1, n // 8)
    return bool(np.max(d[-q:]) < 0.5 * np.max(d[:q]))


def frequency_sweep(plant, ctrl=NO_CONTROL, sigma=(), direction='up', control='continuous',
                    classify=True, stability=True, **settings):
    """
    Sweep the detuning, each point continuing from the previous end state.

    The forcing phase stays continuous across points (``cos(w t + phi)``, ``phi`` carried),
    and the whole history is carried, so a branch is followed until it ends (jumps show).
    ``direction='down'`` runs the given sigma values from last to first.

    ``classify``: each settled point is classified and measured by :func:`classify_point`
    (on a copy of the state: the sweep itself is unchanged); ``stability``: with the Floquet
    multipliers of the period-1 orbit it settled on. ``classify=False`` reports the window's
    half peak-to-peak as ``half_p2p`` for every bounded point, unclassified (the old
    behaviour, for callers that only need the settle test).
    """
    return sweep_with_states(plant, ctrl, sigma, direction, control, classify, stability,
                             **settings)[0]


def sweep_with_states(plant, ctrl=NO_CONTROL, sigma=(), direction='up', control='continuous',
                      classify=True, stability=True, **settings):
    """
    :func:`frequency_sweep`, also returning the state each point ended in.

    Returns ``(SweepResult, states)``; ``states[i]`` is a
    :class:`gear_ros.core.peaks.State`-shaped tuple ``(sigma, arrays, S, phi)`` copied after
    point ``i`` (``None`` where not reached or diverged): what the next point continues from.
    """
    _check(plant, ctrl, control)
    opts = {**DEFAULTS, **settings}
    sig = np.asarray(sigma, dtype=float)
    order = np.arange(sig.size) if direction == 'up' else np.arange(sig.size)[::-1]
    if direction not in ('up', 'down'):
        raise ValueError(f"direction must be 'up' or 'down', got {direction!r}")
    out = np.full((4, sig.size), np.nan)
    amp = np.full((3, sig.size), np.nan)            # half_p2p, envelope, radius
    harm = np.full((sig.size, HARMONICS + 1), np.nan)
    kind = np.full(sig.size, 'diverged' if classify else '', dtype=object)
    period_n = np.zeros(sig.size, dtype=int)
    lead = np.full(sig.size, complex(math.nan))
    states = [None] * sig.size
    x0 = plant.static_x
    hist = _History(plant, ctrl, x0, 0.0)
    S = np.array([0.0, x0, 0.0, 0.0, RUNNING])
    phi = 0.0
    for i in order:
        p = with_updates(plant, sigma=float(sig[i]))
        _check(p, ctrl, control)
        P = pack(p, ctrl, phi, breakpoints=(i == order[0]))
        a, mean, n, conv = _run_to_steady(P, MODES[control], *hist.arrays, S,
                                          opts['min_periods'], opts['max_periods'],
                                          opts['tol'], opts['settle'])
        out[:, i] = a, mean, n, conv
        if S[SST] != RUNNING:
            break                         # diverged: the rest of the sweep has no state
        if classify:
            pc = classify_point(p, ctrl, P, MODES[control], hist, S, phi, stability)
            amp[:, i] = pc.half_p2p, pc.envelope, pc.radius
            harm[i], kind[i], period_n[i], lead[i] = pc.harmonics, pc.kind, \
                pc.section_period, pc.leading
        else:
            amp[0, i] = amp[1, i] = a
        t_end = S[SK] * p.dt
        hist.shift(t_end)
        S[SK] = 0.0
        phi = math.fmod(phi + P[OMEGA] * t_end, 2.0 * math.pi)
        states[i] = (float(sig[i]), tuple(a.copy() for a in hist.arrays), S.copy(), phi)
    kind = kind.astype(str)
    return SweepResult(sig, amp[0], harm[:, 1].copy(), harm, amp[1], out[0], out[1], out[2],
                       out[3] == 1.0, kind, period_n, amp[2], lead, direction), states


@dataclass(frozen=True)
class NumericResponse:
    """
    Up and down sweeps of one setting and the branch of periodic orbits through them.

    ``branch``: :class:`gear_ros.core.floquet.Branch` continued through folds (its unstable
    parts included), or None with the reason in ``branch_note``.
    """

    up: SweepResult
    down: SweepResult
    branch: object
    branch_note: str

    def bifurcations(self):
        """
        Stability changes along the branch, located where ``|mu|`` crosses 1.

        Returns a list of dicts: ``kind`` (``'fold'``, ``'period-doubling'``,
        ``'Neimark-Sacker'``), ``sigma``, ``half_p2p``, ``first_harmonic`` (linear
        interpolation between the two branch points around the crossing) and ``leading``
        (the multiplier outside the circle at the nearer point).
        """
        b = self.branch
        if b is None:
            return []
        out = []
        for i, kind in b.events:
            r0, r1 = b.radius[i - 1], b.radius[i]
            s = float(np.clip((1.0 - r0) / (r1 - r0), 0.0, 1.0)) if r1 != r0 else 0.5
            at = {name: float(getattr(b, field)[i - 1] + s * (getattr(b, field)[i]
                                                              - getattr(b, field)[i - 1]))
                  for name, field in (('sigma', 'sigma'), ('half_p2p', 'amplitude'),
                                      ('first_harmonic', 'first_harmonic'))}
            lead = b.leading[i] if r1 > r0 else b.leading[i - 1]
            out.append({'kind': kind, **at, 'leading': complex(lead)})
        return out


def numeric_response(plant, ctrl, sigma, control='continuous', continuation=True,
                     step=0.05, **settings):
    """
    Up and down :func:`frequency_sweep` plus the continued branch of periodic orbits.

    The branch (:func:`gear_ros.core.floquet.continue_branch`, Floquet multipliers per point)
    starts at the first up-sweep point that is periodic and stable and runs up in sigma to
    the end of the grid; only the continuous law has one (``control='sampled'``: None).
    """
    from gear_ros.core import floquet
    sig = np.asarray(sigma, dtype=float)
    up = frequency_sweep(plant, ctrl, sig, 'up', control, **settings)
    down = frequency_sweep(plant, ctrl, sig, 'down', control, **settings)
    branch, note = None, ''
    if not continuation:
        note = 'not asked for'
    elif control != 'continuous':
        note = 'the multipliers are those of the continuous law: no branch for sampled control'
    else:
        start = np.flatnonzero((up.response == 'periodic') & up.stable)
        if start.size == 0:
            note = 'no stable periodic point to start from'
        else:
            s0 = float(sig[start[0]])
            try:
                branch = floquet.continue_branch(plant, ctrl, (float(sig.min()),
                                                               float(sig.max())),
                                                 start_sigma=s0, step=step)
                note = f'continued from sigma = {s0:g}'
            except ValueError as exc:
                note = f'continuation from sigma = {s0:g} failed: {exc}'
    return NumericResponse(up, down, branch, note)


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


__all__ = ['classify_point', 'frequency_sweep', 'numeric_response', 'NumericResponse',
           'PointClass', 'steady_amplitude', 'steady_batch',
           'SweepResult']
