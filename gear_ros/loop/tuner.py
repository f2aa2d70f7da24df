"""
Online tuning of the delayed feedback (g1, g2, tau_d_T, tau_v_T) from the measured vibration.

ROS-free: the host (the offline run :func:`run_tuning`, the tuner node) feeds the measured
displacement ``x`` and the operating point the plant runs at (its ``PlantParams``), and applies
the settings the tuner returns. Everything is in sim time and forcing periods, so a run in
lockstep is deterministic.

Cost. Samples are cut into forcing periods (the plant's forcing period at the start of each).
Per period: the half peak-to-peak of ``x`` (``cost='amplitude'``, the package's "amplitude")
or the RMS of ``x`` about the period's mean (``cost='rms'``). A *window* is
``window_periods`` whole periods; its cost is that measure over the whole window. After each
applied change ``settle_periods`` periods are discarded (the transient) before a window counts.

Methods (``method``):

* ``es``, extremum seeking, per forcing period, in box-normalised coordinates
  ``z = (theta - lo) / (hi - lo)``: the applied setting is ``z_hat + a sin(2 pi n / P_i)``
  with one dither period ``P_i = es_period * (1, 1.25, 1.5, 1.75)[i]`` per parameter (all
  longer than the forcing period), the per-period cost ``J_n = log(cost_n)`` is high-passed
  (``J_n - L_n``, ``L`` a first-order low-pass with weight ``es_highpass``), demodulated with
  each dither and integrated: ``z_hat_i -= es_gain * hp_n * sin(2 pi n / P_i)``. ``z_hat``
  stays within ``[a, 1 - a]`` so the dither stays in the box. (Written here: the loop is a
  dozen lines, and no maintained Python package implements a discrete ES loop with these
  safety hooks.)
* ``model``: at the measured operating point ``(sigma, f0, f, kf)`` the offline model (the
  steady amplitude of ``core.solve``'s ``sampled`` law at the plant's ``dt``,
  ``core.sweep.steady_batch``) is minimised over the box by scipy's bounded Nelder-Mead,
  started from the last optimum (warm start) and, on the first and every ``GRID_EVERY``-th
  optimisation, also from the best point of a 3^4 grid (a warm start alone stays in its
  basin); the best result wins. A search that ran out of its ``model_evals`` budget goes on
  from its result at the next window (at a constant operating point too). Settings that fail
  the safety test cost ``UNSAFE_COST``. It re-optimises when the operating point moves by more
  than ``model_retune``; the applied setting moves toward the optimum under the rate limits,
  window by window.

Safety (both methods, every setting before it is applied):

* the feedback-shifted equilibrium must be stable with margin: its rightmost characteristic
  root (``core.stability.equilibrium_stability``, exact for the linearised DDE) must have
  ``Re lambda <= -min_margin``; a rate-limited step that fails is halved up to
  ``HALVINGS`` times, else the setting is held (counted ``unsafe_rejected``);
* rate limits: each parameter moves at most ``rate_<name>`` per forcing period since the
  last applied setting;
* rollback: when a window's cost exceeds ``rollback_factor`` times the cost of the last good
  window and the setting differs from that window's, the last good setting is applied again
  (``rollbacks``); the reference is then taken afresh;
* ``apply='log'`` computes and records every decision but applies nothing.
"""
from dataclasses import dataclass, fields, replace
import math

from gear_ros.core.params import check_fields, param
import numpy as np

TUNED = ('g1', 'g2', 'tau_d_T', 'tau_v_T')
METHODS = ('es', 'model')
APPLY = ('live', 'log')
COSTS = ('amplitude', 'rms')
UNSAFE_COST = 1e3
HALVINGS = 4
DITHER_RATIOS = (1.0, 1.25, 1.5, 1.75)
GRID_EVERY = 5              # model: the 3^4 grid on every 5th optimisation (and the first)
MODEL_SETTINGS = {'min_periods': 15, 'max_periods': 150, 'tol': 1e-3, 'settle': 3}
PERIODS = 'forcing periods'


@dataclass(frozen=True)
class TunerParams:
    """What the tuner does, its box, its safety rules (every field a tuner node parameter)."""

    active: bool = param(True, 'Tuning on (false: measure and report only)')
    method: str = param('model', 'Tuning method: es (extremum seeking) or model (offline '
                        'model at the measured operating point)', choices=METHODS)
    apply: str = param('live', 'Apply policy: live (set the controller) or log (decide and '
                       'record only)', choices=APPLY)
    cost: str = param('amplitude', 'Measured cost: amplitude (half peak-to-peak of x) or rms '
                      '(of x about its mean)', choices=COSTS)
    window_periods: int = param(4, 'Forcing periods per cost window', unit=PERIODS,
                                bounds=(1, 1000))
    settle_periods: int = param(4, 'Periods discarded after an applied change', unit=PERIODS,
                                bounds=(0, 1000))
    g1_min: float = param(0.0, 'Box: lower bound of g1', bounds=(-2.0, 2.0))
    g1_max: float = param(0.3, 'Box: upper bound of g1', bounds=(-2.0, 2.0))
    g2_min: float = param(-0.3, 'Box: lower bound of g2', bounds=(-2.0, 2.0))
    g2_max: float = param(0.1, 'Box: upper bound of g2', bounds=(-2.0, 2.0))
    tau_d_T_min: float = param(0.05, 'Box: lower bound of tau_d_T', unit='T', bounds=(0.0, 4.0))
    tau_d_T_max: float = param(0.5, 'Box: upper bound of tau_d_T', unit='T', bounds=(0.0, 4.0))
    tau_v_T_min: float = param(0.05, 'Box: lower bound of tau_v_T', unit='T', bounds=(0.0, 4.0))
    tau_v_T_max: float = param(0.75, 'Box: upper bound of tau_v_T', unit='T', bounds=(0.0, 4.0))
    rate_g1: float = param(0.02, 'Rate limit of g1', unit='per forcing period',
                           bounds=(0.0, 10.0))
    rate_g2: float = param(0.02, 'Rate limit of g2', unit='per forcing period',
                           bounds=(0.0, 10.0))
    rate_tau_d_T: float = param(0.02, 'Rate limit of tau_d_T', unit='T per forcing period',
                                bounds=(0.0, 10.0))
    rate_tau_v_T: float = param(0.02, 'Rate limit of tau_v_T', unit='T per forcing period',
                                bounds=(0.0, 10.0))
    min_margin: float = param(0.01, 'Stability margin: rightmost root Re(lambda) <= '
                              '-min_margin', bounds=(0.0, 1.0))
    rollback_factor: float = param(1.5, 'Roll back when a window costs more than this times '
                                   'the last good one', bounds=(1.0, 100.0))
    es_gain: float = param(0.3, 'Extremum seeking: integrator gain (box fraction per period '
                           'per unit log-cost)', bounds=(0.0, 100.0))
    es_dither: float = param(0.015, 'Extremum seeking: dither amplitude (box fraction)',
                             bounds=(0.0, 0.25))
    es_period: float = param(10.0, 'Extremum seeking: dither period of g1 (the others 1.25, '
                             '1.5, 1.75 times it)', unit=PERIODS, bounds=(2.0, 1000.0))
    es_highpass: float = param(0.2, 'Extremum seeking: low-pass weight of the high-pass '
                               'filter per period', bounds=(0.0, 1.0))
    model_retune: float = param(0.01, 'Model: re-optimise when sigma, f0, f or kf moved this '
                                'much', bounds=(0.0, 10.0))
    model_evals: int = param(60, 'Model: Nelder-Mead evaluations per optimisation',
                             bounds=(1, 10000))

    def box(self):
        """Return ``(lo, hi)`` arrays over ``TUNED``."""
        lo = np.array([getattr(self, f'{n}_min') for n in TUNED])
        hi = np.array([getattr(self, f'{n}_max') for n in TUNED])
        return lo, hi

    def rates(self):
        """Return the rate limits over ``TUNED`` (per forcing period)."""
        return np.array([getattr(self, f'rate_{n}') for n in TUNED])


def validate_tuner(p):
    """Return the problems with ``p`` in words (empty: valid)."""
    errors = check_fields(p)
    if errors:
        return errors
    for n in TUNED:
        if getattr(p, f'{n}_min') >= getattr(p, f'{n}_max'):
            errors.append(f'{n}_min={getattr(p, f"{n}_min"):g} must be below '
                          f'{n}_max={getattr(p, f"{n}_max"):g}')
    return errors


def setting_of(ctrl):
    """Return the tuned values of ``ctrl`` as an array over ``TUNED``."""
    return np.array([getattr(ctrl, n) for n in TUNED], dtype=float)


def with_setting(ctrl, theta):
    """Return ``ctrl`` with the tuned values ``theta``."""
    return replace(ctrl, **{n: float(v) for n, v in zip(TUNED, theta)})


def operating_point(plant):
    """Return ``(sigma, f0, f, kf)``: what the model method re-optimises for."""
    return (plant.sigma, plant.f0, plant.f, plant.kf)


class Safety:
    """The stability test of a setting at a plant (cached: it depends on d1, d2, eta, f0)."""

    def __init__(self, min_margin):
        self.min_margin = min_margin
        self._cache = {}

    def abscissa(self, plant, ctrl):
        """Return the rightmost root's real part of the equilibrium (NaN: no equilibrium)."""
        from gear_ros.core.stability import equilibrium_stability
        key = (plant.d1, plant.d2, plant.eta, plant.f0, plant.dt) + tuple(setting_of(ctrl)) + (
            ctrl.enabled,)
        if key not in self._cache:
            try:
                res = equilibrium_stability(plant, ctrl)
                a = res.spectrum.abscissa if res.spectrum.converged or res.stable else math.nan
                a = a if res.stable or not math.isnan(a) else math.nan
            except ValueError:
                a = math.nan
            if len(self._cache) > 100000:
                self._cache.clear()
            self._cache[key] = a
        return self._cache[key]

    def safe(self, plant, ctrl):
        """Return True when the equilibrium is stable with ``min_margin``."""
        a = self.abscissa(plant, ctrl)
        return math.isfinite(a) and a <= -self.min_margin


class Model:
    """The offline model's cost of a setting at an operating point (``steady_batch``)."""

    def __init__(self, control='sampled', settings=None):
        self.control = control
        self.settings = dict(MODEL_SETTINGS, **(settings or {}))
        self.evaluations = 0

    def costs(self, plant, ctrls, cost='amplitude'):
        """Return the steady cost of every setting in ``ctrls`` at ``plant`` (NaN: diverged)."""
        from gear_ros.core.sweep import steady_batch
        if cost != 'amplitude':
            raise ValueError('the model method evaluates the amplitude cost only')
        self.evaluations += len(ctrls)
        out = steady_batch([(plant, c) for c in ctrls], control=self.control, **self.settings)
        return out['amplitude']


@dataclass
class Decision:
    """One tuner decision: the setting to apply (None: keep), why, and the window's cost."""

    t: float
    setting: tuple
    reason: str
    cost: float


class Tuner:
    """
    The tuner (see the module doc): :meth:`feed` samples, get back :class:`Decision` s.

    ``ctrl``: the controller parameters in force (their untuned fields are kept).
    ``model``: a :class:`Model` (the ``model`` method needs it; default: one is made).
    """

    def __init__(self, params, ctrl, model=None):
        errors = validate_tuner(params)
        if errors:
            raise ValueError('; '.join(errors))
        self.params = params
        self.ctrl = ctrl                       # the setting in force (applied last)
        self.model = model or Model()
        self.safety = Safety(params.min_margin)
        self.lo, self.hi = params.box()
        self.stats = {'periods': 0, 'windows': 0, 'applied': 0, 'unsafe_rejected': 0,
                      'rollbacks': 0, 'optimisations': 0, 'trials': 0}
        self.history = []                      # per window: dict (see :meth:`_window_done`)
        self.best = None                       # (cost, setting tuple, operating point)
        self.cost = math.nan
        self._buf_t, self._buf_x = [], []
        self._period_start = None
        self._period_len = None
        self._periods = []                     # (hi, lo, sum, sumsq, n) per period
        self._settle = 0
        self._last_apply_period = 0
        self._good = None                      # (cost, ctrl) of the last good window
        self._z_hat = None
        self._lp = None
        self._target = None                    # model: (operating point, theta)
        self._seed = None
        self._refine = False
        self.last_events = []

    # ---- configuration at run time ----
    def set_params(self, params):
        """Use new tuner parameters (from the next period); the state is kept."""
        errors = validate_tuner(params)
        if errors:
            raise ValueError('; '.join(errors))
        switched = params.method != self.params.method
        self.params = params
        self.safety.min_margin = params.min_margin
        self.lo, self.hi = params.box()
        if switched:
            self._z_hat, self._lp, self._target = None, None, None

    def set_ctrl(self, ctrl):
        """Follow a setting changed outside the tuner (by hand, or refused by the controller)."""
        self.ctrl = ctrl
        self._z_hat, self._target, self._good = None, None, None
        self._settle = self.params.settle_periods

    @property
    def state(self):
        """Return the tuner's state for reports: method, best, current cost, trials, counts."""
        best = None if self.best is None else {
            'cost': self.best[0], **dict(zip(TUNED, self.best[1])),
            'operating_point': dict(zip(('sigma', 'f0', 'f', 'kf'), self.best[2]))}
        return {'method': self.params.method, 'apply': self.params.apply,
                'active': self.params.active, 'cost': self.cost, 'best': best,
                'setting': dict(zip(TUNED, setting_of(self.ctrl).tolist())), **self.stats}

    # ---- input ----
    def feed(self, t, x, plant):
        """
        Take samples ``x`` at sim times ``t`` (ascending) measured at ``plant``.

        Returns the decisions made (each whole period may make one; ``setting`` None: keep).
        """
        decisions = []
        for ti, xi in zip(np.asarray(t, float), np.asarray(x, float)):
            if self._period_start is None:
                self._period_start, self._period_len = ti, plant.forcing_period
            if ti >= self._period_start + self._period_len - 1e-9 and self._buf_x:
                d = self._period_done(plant, ti)
                if d is not None:
                    decisions.append(d)
                self._period_start, self._period_len = ti, plant.forcing_period
            self._buf_x.append(xi)
        return decisions

    def _measure(self, hi, lo, s, s2, n):
        if self.params.cost == 'amplitude':
            return 0.5 * (hi - lo)
        mean = s / n
        return math.sqrt(max(s2 / n - mean * mean, 0.0))

    def _period_done(self, plant, t):
        xs = np.asarray(self._buf_x)
        self._buf_x = []
        self.stats['periods'] += 1
        n_period = self.stats['periods']
        if not np.all(np.isfinite(xs)):
            return None
        self._periods.append((xs.max(), xs.min(), xs.sum(), (xs * xs).sum(), xs.size))
        self.last_events = []
        if self._settle > 0:
            self._settle -= 1
            self._periods = []
            return None
        per_period = self._measure(*self._periods[-1])
        if not self.params.active:
            self._periods = self._periods[-self.params.window_periods:]
            return None
        if self.params.method == 'es':
            return self._es_step(plant, t, per_period, n_period)
        if len(self._periods) < self.params.window_periods:
            return None
        return self._window_done(plant, t, n_period)

    def _window_cost(self):
        w = self._periods[-self.params.window_periods:]
        hi = max(p[0] for p in w)
        lo = min(p[1] for p in w)
        s = sum(p[2] for p in w)
        s2 = sum(p[3] for p in w)
        n = sum(p[4] for p in w)
        self._periods = []
        return self._measure(hi, lo, s, s2, n)

    # ---- bookkeeping shared by the methods ----
    def _check_rollback(self, plant, t, cost):
        """Return a rollback decision when the cost grew too much, else None."""
        op = operating_point(plant)
        theta = tuple(setting_of(self.ctrl))
        # best so far: the lowest window cost at the current operating point
        if self.best is None or cost < self.best[0] or max(
                abs(a - b) for a, b in zip(op, self.best[2])) > self.params.model_retune:
            self.best = (cost, theta, op)
        if self._good is None:
            self._good = (cost, self.ctrl)
            return None
        good_cost, good_ctrl = self._good
        if cost > self.params.rollback_factor * good_cost:
            if setting_of(good_ctrl).tolist() != list(theta):
                self.stats['rollbacks'] += 1
                self.last_events.append('rollback')
                self._good = None
                self._z_hat, self._target = None, None
                return self._apply(good_ctrl, t, 'rollback', cost, force=True)
            self._good = (cost, self.ctrl)         # no setting to blame: a new reference
            return None
        self._good = (cost, self.ctrl)             # the reference: the last window that passed
        return None

    def _limit(self, theta):
        """Clip ``theta`` to the box and the rate limits since the last applied setting."""
        theta = np.clip(theta, self.lo, self.hi)
        elapsed = max(1, self.stats['periods'] - self._last_apply_period)
        cur = setting_of(self.ctrl)
        step = np.clip(theta - cur, -self.params.rates() * elapsed,
                       self.params.rates() * elapsed)
        return cur + step

    def _safe_step(self, plant, theta):
        """Return the rate-limited, safe setting toward ``theta`` (None: hold)."""
        cur = setting_of(self.ctrl)
        cand = self._limit(theta)
        for _ in range(HALVINGS + 1):
            if np.array_equal(cand, cur):
                return None
            if self.safety.safe(plant, with_setting(self.ctrl, cand)):
                return cand
            cand = cur + 0.5 * (cand - cur)
        self.stats['unsafe_rejected'] += 1
        self.last_events.append('unsafe_rejected')
        return None

    def _apply(self, ctrl, t, reason, cost, force=False):
        self.stats['trials'] += 1
        if self.params.apply == 'live':
            self.ctrl = ctrl
            self.stats['applied'] += 1
            self._last_apply_period = self.stats['periods']
            self._settle = self.params.settle_periods if (
                force or self.params.method == 'model') else 0
        return Decision(t, tuple(setting_of(ctrl)), reason, cost)

    # ---- extremum seeking (per period) ----
    def _es_step(self, plant, t, cost, n):
        p = self.params
        self._periods = self._periods[-p.window_periods:]
        self.cost = cost
        self.stats['windows'] += 1
        measured = tuple(setting_of(self.ctrl))          # the setting this cost measured
        d = self._check_rollback(plant, t, cost) if len(self._periods) >= p.window_periods \
            else None
        self.history.append({'t': t, 'cost': cost, 'op': operating_point(plant),
                             'setting': measured, 'events': list(self.last_events)})
        if d is not None:
            return d
        a = p.es_dither
        span = self.hi - self.lo
        if self._z_hat is None:
            self._z_hat = np.clip((setting_of(self.ctrl) - self.lo) / span, a, 1.0 - a)
            self._lp = math.log(max(cost, 1e-12))
            self._es_n = 0
        j = math.log(max(cost, 1e-12))
        hp = j - self._lp
        self._lp += p.es_highpass * (j - self._lp)
        self._es_n += 1
        k = self._es_n
        periods = p.es_period * np.array(DITHER_RATIOS)
        s_now = np.sin(2.0 * math.pi * (k - 1) / periods)      # the dither this cost measured
        self._z_hat = np.clip(self._z_hat - p.es_gain * hp * s_now, a, 1.0 - a)
        z = self._z_hat + a * np.sin(2.0 * math.pi * k / periods)
        theta = self.lo + z * span
        cand = self._safe_step(plant, theta)
        if cand is None:
            # unsafe (or no move): dither on about the setting in force, which is safe
            self._z_hat = np.clip((setting_of(self.ctrl) - self.lo) / span, a, 1.0 - a)
            return None
        return self._apply(with_setting(self.ctrl, cand), t, 'es', cost)

    # ---- model-based (per window) ----
    def _window_done(self, plant, t, n):
        p = self.params
        cost = self._window_cost()
        self.cost = cost
        self.stats['windows'] += 1
        measured = tuple(setting_of(self.ctrl))          # the setting this cost measured
        d = self._check_rollback(plant, t, cost)
        self.history.append({'t': t, 'cost': cost, 'op': operating_point(plant),
                             'setting': measured, 'events': list(self.last_events)})
        if d is not None:
            return d
        op = operating_point(plant)
        moved = self._target is None or max(
            abs(a - b) for a, b in zip(op, self._target[0])) > p.model_retune
        if moved or self._refine:
            self._target = (op, self.optimise(plant))
        cand = self._safe_step(plant, self._target[1])
        if cand is None:
            return None
        return self._apply(with_setting(self.ctrl, cand), t, 'model', cost)

    def model_cost(self, plant, thetas):
        """Model cost of each setting in ``thetas`` at ``plant``; unsafe ones cost UNSAFE_COST."""
        ctrls = [with_setting(self.ctrl, th) for th in thetas]
        safe = [self.safety.safe(plant, c) for c in ctrls]
        out = np.full(len(ctrls), UNSAFE_COST)
        idx = [i for i, s in enumerate(safe) if s]
        if idx:
            amp = self.model.costs(plant, [ctrls[i] for i in idx])
            out[idx] = np.where(np.isfinite(amp), amp, UNSAFE_COST)
        return out

    def optimise(self, plant):
        """Return the model optimum over the box at ``plant`` (safe settings only)."""
        from scipy.optimize import minimize
        self.stats['optimisations'] += 1
        span = self.hi - self.lo
        starts = []
        if self._seed is not None:
            z = (self._seed - self.lo) / span
            starts.append((self.model_cost(plant, [self._seed])[0], z))
        if self._seed is None or self.stats['optimisations'] % GRID_EVERY == 1:
            # the grid again now and then: a warm start stays in its basin
            axes = [np.linspace(0.0, 1.0, 3)] * len(TUNED)
            grid = np.array(np.meshgrid(*axes, indexing='ij')).reshape(len(TUNED), -1).T
            costs = self.model_cost(plant, self.lo + grid * span)
            starts.append((costs.min(), grid[int(np.argmin(costs))]))

        def f(z):
            return float(self.model_cost(plant, [self.lo + np.clip(z, 0, 1) * span])[0])

        best = None
        for _, z0 in starts:                 # one local search per start, the best result
            signs = np.where(z0 < 0.5, 1.0, -1.0)
            simplex = [z0] + [np.clip(z0 + 0.15 * signs[i] * np.eye(len(TUNED))[i], 0.0, 1.0)
                              for i in range(len(TUNED))]
            res = minimize(f, z0, method='Nelder-Mead', bounds=[(0.0, 1.0)] * len(TUNED),
                           options={'maxfev': self.params.model_evals,
                                    'initial_simplex': simplex, 'xatol': 1e-3, 'fatol': 1e-4})
            if best is None or res.fun < best.fun:
                best = res
        # the search stopped at its budget: continue it from there at the next window
        self._refine = bool(best.nfev >= self.params.model_evals)
        theta = self.lo + np.clip(best.x, 0.0, 1.0) * span
        self._seed = theta
        return theta


def field_names():
    """Return the names of the :class:`TunerParams` fields."""
    return [f.name for f in fields(TunerParams)]
