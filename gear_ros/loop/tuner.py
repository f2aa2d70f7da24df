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
applied change the transient is discarded before a window counts: ``settle_periods``
periods, then every period while the transient left (estimated from the last change per
period and the decay per period of the setting's rightmost root) exceeds ``settle_tol`` of
the cost, at most ``settle_max_periods`` in all (:meth:`Tuner._transient`).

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
  ``core.sweep.steady_batch``; or :class:`ChainModel` with the plant's chains) is minimised
  over the box by scipy's bounded Nelder-Mead (:func:`search`), multi-start: the candidates
  are the last optimum (warm start), the local optima found before (up to ``MEMORY``) and,
  whenever the operating point moved, a 3^4 grid; Nelder-Mead runs from the best
  ``GLOBAL_STARTS`` candidates at least ``DISTINCT`` apart, the best result wins (a warm start
  alone stays in its basin when the optimum jumps to another one along a run-up). A search
  that ran out of its ``model_evals`` budget goes on from its result at the next window.
  Settings that fail the safety test cost ``UNSAFE_COST``. It re-optimises when the operating
  point moves by more than ``model_retune``, for the point expected mid-way through the next
  window when the point drifts along a ramp (``model_lookahead``); the applied setting moves
  toward the optimum under the rate limits, window by window. With an optimum table
  (:mod:`gear_ros.loop.optimum_table`) covering the point, its optima interpolated to the
  point replace the grid and the local searches are short (``table_evals``).
* ``bo``: the same model and candidates, minimised by Bayesian optimisation (the
  ``bayesian-optimization`` package: a Gaussian process on the log cost, expected
  improvement, seeded per search: deterministic) instead of grid + Nelder-Mead.

A host that must not wait (the tuner node) sets :attr:`Tuner.deferred`: a window needing a
search then leaves it in :attr:`Tuner.request` (a picklable :class:`SearchRequest`), feeding
stops there, and :meth:`Tuner.complete` takes the :class:`SearchResult` and decides
(:class:`gear_ros.loop.tuner_host.TunerHost` runs it on a worker).

Safety (both methods, every setting before it is applied):

* the feedback-shifted equilibrium must be stable with margin: its rightmost characteristic
  root (``core.stability.equilibrium_stability``, exact for the linearised DDE; with the
  chain model, the augmented system's of ``loop.chain_stability``) must have
  ``Re lambda <= -min_margin``; a rate-limited step that fails is halved up to
  ``HALVINGS`` times, else the setting is held (counted ``unsafe_rejected``);
* rate limits: each parameter moves at most ``rate_<name>`` per forcing period since the
  last applied setting;
* rollback: when a window's cost exceeds ``rollback_factor`` times the cost of the last good
  window and the setting differs from that window's, the last good setting is applied again
  (``rollbacks``); the reference is then taken afresh. The model methods first ask the model:
  a rise it predicted for the setting in force (within ``rollback_factor`` of its steady
  cost: the way from one basin of the optimum to another crosses worse settings) is no
  reason to roll back (event ``expected_rise``); a load change it did not predict is;
* ``apply='log'`` computes and records every decision but applies nothing.
"""
import contextlib
from dataclasses import dataclass, fields, replace
import io
import math
import warnings

from gear_ros.core.params import check_fields, param
import numpy as np

TUNED = ('g1', 'g2', 'tau_d_T', 'tau_v_T')
METHODS = ('es', 'model', 'bo')
APPLY = ('live', 'log')
COSTS = ('amplitude', 'rms')
UNSAFE_COST = 1e3
HALVINGS = 4
DITHER_RATIOS = (1.0, 1.25, 1.5, 1.75)
GLOBAL_STARTS = 3           # model: local searches from the best distinct grid/memory points
MEMORY = 8                  # model: local optima remembered as candidate starts
DISTINCT = 0.1              # box fraction (max norm) between distinct starts / optima
BO_INIT, BO_ITER = 8, 24    # bo: random probes and GP-guided probes per optimisation
BO_ACQ = (1000, 2)          # bo: random points and L-BFGS-B restarts per acquisition
BO_CAP = 10.0               # bo: costs above this (unsafe, diverged) score as this
TRANSIENT_SPAN = 3          # periods whose spread estimates the change of a transient
DRIFT_AGREE = 0.25          # model lookahead: relative agreement of two drifts (a ramp)
TABLE_STARTS = 2            # model with a table: local searches from its best candidates
BO_TABLE_ITER = 8           # bo with a table: GP-guided probes per optimisation
MODEL_SETTINGS = {'min_periods': 15, 'max_periods': 150, 'tol': 1e-3, 'settle': 3}
PERIODS = 'forcing periods'


@dataclass(frozen=True)
class TunerParams:
    """What the tuner does, its box, its safety rules (every field a tuner node parameter)."""

    active: bool = param(True, 'Tuning on (false: measure and report only)')
    method: str = param('model', 'Tuning method: es (extremum seeking), model (offline '
                        'model at the measured operating point, multi-start Nelder-Mead) or '
                        'bo (the same model, Bayesian optimisation)', choices=METHODS)
    apply: str = param('live', 'Apply policy: live (set the controller) or log (decide and '
                       'record only)', choices=APPLY)
    cost: str = param('amplitude', 'Measured cost: amplitude (half peak-to-peak of x) or rms '
                      '(of x about its mean)', choices=COSTS)
    window_periods: int = param(4, 'Forcing periods per cost window', unit=PERIODS,
                                bounds=(1, 1000))
    settle_periods: int = param(4, 'Periods discarded after an applied change', unit=PERIODS,
                                bounds=(0, 1000))
    settle_tol: float = param(0.02, 'After settle_periods, periods are discarded until one '
                              'costs within this fraction of the one before (the transient '
                              'is over); 0: settle_periods only', bounds=(0.0, 1.0))
    settle_max_periods: int = param(20, 'At most this many periods discarded after a change',
                                    unit=PERIODS, bounds=(0, 10000))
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
    min_margin: float = param(0.05, 'Stability margin: rightmost root Re(lambda) <= '
                              '-min_margin (also how fast a transient must decay: 1 / '
                              'min_margin is its longest time constant)', bounds=(0.0, 1.0))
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
    table_evals: int = param(30, 'Model with an optimum table: Nelder-Mead evaluations per '
                             'local search from its candidates', bounds=(1, 10000))
    model_lookahead: bool = param(True, 'Model: optimise for the operating point expected '
                                  'mid-way through the next window (the drift of the last '
                                  'two windows, when they agree: a ramp, not a step)')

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
    """
    The stability test of a setting at a plant (cached: it depends on d1, d2, eta, f0).

    ``chains``: ``(SensorParams, ActuatorParams)`` of the plant's loop: the test is then the
    augmented system's (:func:`gear_ros.loop.chain_stability.abscissa`: filters, bandwidth,
    delays and hold in the equilibrium's linearisation), else the plain equilibrium's.
    """

    def __init__(self, min_margin, chains=None):
        self.min_margin = min_margin
        self.chains = None if chains is None else tuple(chains[:2])
        self._cache = {}

    def abscissa(self, plant, ctrl):
        """Return the rightmost root's real part of the equilibrium (NaN: no equilibrium)."""
        key = (plant.d1, plant.d2, plant.eta, plant.f0, plant.dt) + tuple(setting_of(ctrl)) + (
            ctrl.enabled,)
        if key not in self._cache:
            if len(self._cache) > 100000:
                self._cache.clear()
            self._cache[key] = self._compute(plant, ctrl)
        return self._cache[key]

    def _compute(self, plant, ctrl):
        if self.chains is not None:
            from gear_ros.loop.chain_stability import abscissa
            return abscissa(plant, ctrl, *self.chains)
        from gear_ros.core.stability import equilibrium_stability
        try:
            res = equilibrium_stability(plant, ctrl)
        except ValueError:
            return math.nan
        a = res.spectrum.abscissa if res.spectrum.converged or res.stable else math.nan
        return a if res.stable or not math.isnan(a) else math.nan

    def safe(self, plant, ctrl):
        """Return True when the equilibrium is stable with ``min_margin``."""
        a = self.abscissa(plant, ctrl)
        return math.isfinite(a) and a <= -self.min_margin


class Model:
    """The offline model's cost of a setting at an operating point (``steady_batch``)."""

    spec = 'ideal'               # what :func:`model_for` makes it from (a worker's copy)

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


class ChainModel(Model):
    """
    The model with the plant's sensor, actuator and load chains: ``offline.solve_loop``.

    The cost of a setting is the half peak-to-peak of the *measured* ``x`` over the last
    ``window`` of ``periods`` forcing periods from the static equilibrium (the chains'
    seeded noise included: deterministic). One compiled solve per setting (not batched; its
    cost is in the README's tuner section).
    """

    def __init__(self, sensor, actuator, load, seed=0, periods=100, window=20, spec=None):
        """
        Take the chains (``loop.presets.preset("lab")`` gives the lab rig's).

        ``spec``: the preset name they came from (:func:`model_for` sets it), so that a worker
        process can make the same model; None: chains of its own (no worker searches).
        """
        super().__init__()
        self.spec = spec
        self.chains = (sensor, actuator, load)
        self.seed, self.periods, self.window = int(seed), int(periods), int(window)

    def costs(self, plant, ctrls, cost='amplitude'):
        """Return the steady measured amplitude of every setting (NaN: diverged)."""
        from gear_ros.loop.offline import solve_loop
        if cost != 'amplitude':
            raise ValueError('the model method evaluates the amplitude cost only')
        self.evaluations += len(ctrls)
        n = int(round(self.window * plant.forcing_period / plant.dt))
        out = []
        for c in ctrls:
            r = solve_loop(plant, c, *self.chains, periods=self.periods, seed=self.seed)
            xm = r.x_measured[-n:]
            out.append(0.5 * float(np.ptp(xm)) if r.status == 'finished' else math.nan)
        return np.array(out)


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
    ``model``: a :class:`Model` or a :func:`model_for` spec (``ideal``, ``lab``, ...; the
    model methods use it; default: ideal). ``table``: an
    :class:`~gear_ros.loop.optimum_table.OptimumTable` or its file (the model methods start
    from its optima where it covers the operating point; default: none).
    """

    def __init__(self, params, ctrl, model=None, table=None):
        errors = validate_tuner(params)
        if errors:
            raise ValueError('; '.join(errors))
        self.params = params
        self.ctrl = ctrl                       # the setting in force (applied last)
        self.model = model_for(model) if isinstance(model, str) else (model or Model())
        if isinstance(table, str):
            from gear_ros.loop.optimum_table import OptimumTable
            table = OptimumTable.load(table)
        if table is not None:
            problems = table.mismatches(ctrl, params, self.model.spec)
            if problems:
                raise ValueError(f'optimum table {table.path or ""} does not fit: '
                                 + '; '.join(problems))
        self.table = table
        self.schedule = None                   # (now, then) -> PlantParams at then, or None
        self._ops = []                         # model: (t, operating point) per window
        self.safety = Safety(params.min_margin, getattr(self.model, 'chains', None))
        self.lo, self.hi = params.box()
        self.stats = {'periods': 0, 'windows': 0, 'applied': 0, 'unsafe_rejected': 0,
                      'rollbacks': 0, 'optimisations': 0, 'trials': 0,
                      'model_evaluations': 0, 'transient_periods': 0}
        self.history = []                      # per window: dict (see :meth:`_window_done`)
        self.best = None                       # (cost, setting tuple, operating point)
        self.cost = math.nan
        self._buf_t, self._buf_x = [], []
        self._period_start = None
        self._period_len = None
        self._periods = []                     # (hi, lo, sum, sumsq, n) per period
        self._settle = 0
        self._settling = None                  # (periods discarded, recent period costs)
        self._settled = params.settle_periods  # periods the last transient took
        self._last_apply_period = 0
        self._good = None                      # (cost, ctrl) of the last good window
        self._z_hat = None
        self._lp = None
        self._target = None                    # model: (operating point, theta)
        self._seed = None
        self._refine = False
        self._optima = []                      # model: remembered local optima (theta, cost)
        self._fresh = True                     # model: the next search is at a new point
        self.deferred = False                  # True: the host runs searches (request)
        self.request = None                    # the pending SearchRequest (deferred)
        self._pending = None
        self.consumed = 0                      # samples the last feed() took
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

    def restart_periods(self):
        """Forget the samples of the period and window in progress (a gap in the samples)."""
        self._buf_x, self._periods = [], []
        self._period_start = None

    def set_ctrl(self, ctrl):
        """Follow a setting changed outside the tuner (by hand, or refused by the controller)."""
        self.ctrl = ctrl
        self._z_hat, self._target, self._good = None, None, None
        self._settle, self._settling = self.params.settle_periods, None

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
        With :attr:`deferred` set, it stops after the sample that closed a window needing a
        search (:attr:`request`); :attr:`consumed` says how many samples it took, the host
        feeds the rest after :meth:`complete`.
        """
        decisions = []
        self.consumed = 0
        for ti, xi in zip(np.asarray(t, float), np.asarray(x, float)):
            if self.request is not None:
                break
            self.consumed += 1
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
        per_period = self._measure(*self._periods[-1])
        if self._transient(plant, per_period):
            self.stats['transient_periods'] += 1
            self._periods = []
            return None
        if not self.params.active:
            self._periods = self._periods[-self.params.window_periods:]
            return None
        if self.params.method == 'es':
            return self._es_step(plant, t, per_period, n_period)
        if len(self._periods) < self.params.window_periods:
            return None
        return self._window_done(plant, t, n_period)

    def _transient(self, plant, cost):
        """
        Return True while the period just measured belongs to the transient of a change.

        The first ``settle_periods`` periods after an applied change always do. After them,
        with ``settle_tol`` > 0, a period does while the transient left is estimated above
        ``settle_tol`` of its cost, up to ``settle_max_periods`` periods in all: the
        transient decays by ``q = exp(a T)`` per forcing period ``T``, ``a`` the rightmost
        root's real part of the setting in force (the safety test's), so what is left is
        about ``d q / (1 - q)`` (the geometric tail), ``d`` the spread of the costs of the
        last ``TRANSIENT_SPAN`` periods (a transient that beats with the forcing can give two
        equal periods in a row; three catch it). A setting near the stability boundary
        (``a`` near ``-min_margin``) decays slowly: a small change per period then still
        leaves much of the transient.
        """
        p = self.params
        if self._settle > 0:
            self._settle -= 1
            n, recent = self._settling or (0, ())
            self._settling = (n + 1, (recent + (cost,))[-TRANSIENT_SPAN:])
            return True
        if self._settling is None:
            return False
        n, recent = self._settling
        recent = (recent + (cost,))[-TRANSIENT_SPAN:]
        a = self.safety.abscissa(plant, self.ctrl)
        q = math.exp(a * plant.forcing_period) if math.isfinite(a) and a < 0.0 else 1.0
        left = (max(recent) - min(recent)) * q / (1.0 - q) if q < 1.0 and len(
            recent) == TRANSIENT_SPAN else math.inf
        if p.settle_tol > 0.0 and n < p.settle_max_periods and not left <= \
                p.settle_tol * abs(cost):
            self._settling = (n + 1, recent)
            return True
        self._settled = n
        self._settling = None
        return False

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
        if cost > self.params.rollback_factor * good_cost and self._expected(plant, cost):
            self.last_events.append('expected_rise')
            self._good = (cost, self.ctrl)
            return None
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

    def _expected(self, plant, cost):
        """Return True when the model predicted ``cost`` for the setting in force (model, bo)."""
        if self.params.method == 'es' or self.params.cost != 'amplitude':
            return False
        self.stats['model_evaluations'] += 1
        pred = self.model_cost(plant, [setting_of(self.ctrl)])[0]
        return pred < UNSAFE_COST and cost <= self.params.rollback_factor * pred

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
                force or self.params.method != 'es') else 0
            self._settling = None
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
        self._ops = (self._ops + [(t, operating_point(plant))])[-3:]
        plant = self._expected_plant(plant)
        op = operating_point(plant)
        moved = self._target is None or max(
            abs(a - b) for a, b in zip(op, self._target[0])) > p.model_retune
        if moved or self._refine:
            if self.deferred:
                # the host runs the search (a worker) and calls complete() with the result;
                # feed() takes no sample until then, so the decisions do not depend on when
                self.request = self.make_request(plant, fresh=moved)
                self._pending = (plant, t, cost)
                return None
            self._fresh = moved
            self._target = (op, self.optimise(plant))
        return self._step_to_target(plant, t, cost)

    def _expected_plant(self, plant):
        """
        Return ``plant`` at the operating point expected mid-way through the next window.

        With ``model_lookahead``: ``s + window_periods / 2`` forcing periods ahead, ``s`` the
        periods the last transient took (at least ``settle_periods``). With a
        :attr:`schedule` (``schedule(now, then)``: the operating profile the plant plays,
        :meth:`~gear_ros.loop.profiles.Profile.plant_ahead`, which stops before a step), its
        plant at that time; else, when the drift of the operating point over the last two windows
        agrees (each component within ``DRIFT_AGREE`` of the other: a ramp, not a step), the
        drift extrapolated; otherwise (or when that point is not a valid plant) ``plant``.
        """
        from gear_ros.core.params import validate_plant
        p = self.params
        if not p.model_lookahead:
            return plant
        ahead = (max(p.settle_periods, self._settled) + 0.5 * p.window_periods) \
            * plant.forcing_period
        if self.schedule is not None:
            planned = self.schedule(self._ops[-1][0], self._ops[-1][0] + ahead)
            return planned if planned is not None and not validate_plant(planned) else plant
        if len(self._ops) < 3:
            return plant
        (t0, a), (t1, b), (t2, c) = self._ops
        if t1 <= t0 or t2 <= t1:
            return plant
        d_old = (np.array(b) - np.array(a)) / (t1 - t0)
        d_new = (np.array(c) - np.array(b)) / (t2 - t1)
        if not np.any(d_new) or np.any(
                np.abs(d_new - d_old) > DRIFT_AGREE * np.abs(d_new) + 1e-15):
            return plant
        expected = replace(plant, **dict(zip(('sigma', 'f0', 'f', 'kf'),
                                             (float(v) for v in np.array(c) + d_new * ahead))))
        return plant if validate_plant(expected) else expected

    def _step_to_target(self, plant, t, cost):
        cand = self._safe_step(plant, self._target[1])
        if cand is None:
            return None
        return self._apply(with_setting(self.ctrl, cand), t, self.params.method, cost)

    def model_cost(self, plant, thetas):
        """Model cost of each setting in ``thetas`` at ``plant``; unsafe ones cost UNSAFE_COST."""
        return model_cost(self.model, self.safety, self.ctrl, plant, thetas)

    # ---- the search (synchronous, or deferred to a worker by the host) ----
    def make_request(self, plant, fresh=True):
        """Return the :class:`SearchRequest` of an optimisation at ``plant`` (pure data)."""
        starts = [] if self._seed is None else [self._seed]
        starts += [th for th, _ in self._optima]
        return SearchRequest(plant=plant, ctrl=self.ctrl, params=self.params,
                             starts=tuple(tuple(float(v) for v in th) for th in starts),
                             grid=bool(fresh or self._seed is None),
                             index=self.stats['optimisations'] + 1,
                             model=self.model.spec or '',
                             table='' if self.table is None else (self.table.path or ''))

    def finish(self, result):
        """Take a :class:`SearchResult`: the new target, warm start and remembered optima."""
        self.stats['optimisations'] += 1
        self.stats['model_evaluations'] += result.evaluations
        theta = np.asarray(result.theta, float)
        self._refine = result.exhausted
        self._seed = theta
        found = [(theta, result.value)] + [(np.asarray(th, float), v)
                                           for th, v in result.optima[1:]]
        kept = []
        for th, v in found + self._optima:       # newest first, at least DISTINCT apart
            z = (np.asarray(th) - self.lo) / (self.hi - self.lo)
            if all(np.max(np.abs((np.asarray(k) - self.lo) / (self.hi - self.lo) - z))
                   > DISTINCT for k, _ in kept):
                kept.append((th, v))
        self._optima = kept[:MEMORY]
        return theta

    def complete(self, result):
        """Finish the deferred search of :attr:`request` and decide; return the Decision."""
        if self.request is None:
            raise RuntimeError('no search is pending')
        plant, t, cost = self._pending
        self.request, self._pending = None, None
        self._target = (operating_point(plant), self.finish(result))
        return self._step_to_target(plant, t, cost)

    def optimise(self, plant):
        """Return the model optimum over the box at ``plant`` (safe settings only)."""
        req = self.make_request(plant, self._fresh)
        self._fresh = True
        return self.finish(search(req, self.model, self.safety, self.table or False))


@dataclass(frozen=True)
class SearchRequest:
    """One optimisation of the model at an operating point: all it needs, picklable."""

    plant: object
    ctrl: object
    params: object
    starts: tuple = ()            # settings to start from (warm start, remembered optima)
    grid: bool = True             # also the 3^4 grid (model) or random probes (bo)
    index: int = 1                # the optimisation's number (the bo seed)
    model: str = 'ideal'          # the model (:func:`model_for`): ideal, lab, degraded
    table: str = ''               # an optimum table file (:mod:`optimum_table`), '' none


@dataclass(frozen=True)
class SearchResult:
    """The setting found, its model cost, whether the budget ran out, model evaluations."""

    theta: tuple
    value: float
    exhausted: bool
    evaluations: int
    optima: tuple = ()            # every distinct local optimum found: ((theta, value), ...)
    from_table: bool = False      # the starts came from an optimum table (no grid)


def model_cost(model, safety, ctrl, plant, thetas):
    """Model cost of each setting in ``thetas`` at ``plant``; unsafe ones cost UNSAFE_COST."""
    ctrls = [with_setting(ctrl, th) for th in thetas]
    safe = [safety.safe(plant, c) for c in ctrls]
    out = np.full(len(ctrls), UNSAFE_COST)
    idx = [i for i, s in enumerate(safe) if s]
    if idx:
        amp = model.costs(plant, [ctrls[i] for i in idx])
        out[idx] = np.where(np.isfinite(amp), amp, UNSAFE_COST)
    return out


def _distinct(points, k):
    """Return up to ``k`` of ``points`` ((cost, z) sorted by cost) at least DISTINCT apart."""
    chosen = []
    for c, z in points:
        if c >= UNSAFE_COST:
            break
        if all(np.max(np.abs(z - z2)) > DISTINCT for _, z2 in chosen):
            chosen.append((c, z))
        if len(chosen) == k:
            break
    return chosen


def search(req, model=None, safety=None, table=None):
    """
    Minimise the model over the box at ``req.plant``: the search behind ``model`` and ``bo``.

    ``model``: candidates are the starts (warm start, remembered local optima) and, when
    ``req.grid``, a 3^4 grid; bounded Nelder-Mead runs from the best ``GLOBAL_STARTS``
    distinct candidates (a warm start alone stays in its basin when the optimum jumps to
    another one as the operating point moves), at most ``model_evals`` evaluations each.
    ``bo``: bayes_opt's Gaussian-process optimiser (expected improvement, seeded with
    ``req.index``: deterministic) over the box, probing the starts first, then ``BO_INIT``
    random (on a fresh search) and ``BO_ITER`` guided points, on the log cost; unsafe
    settings score as ``BO_CAP``, so they are never the result.

    With an optimum table (``table``, else the file ``req.table``) that covers the operating
    point (:meth:`~gear_ros.loop.optimum_table.OptimumTable.candidates`), its optima
    interpolated to the point are the first starts, re-evaluated at the point, and replace
    the grid and the random probes: Nelder-Mead runs from the best ``TABLE_STARTS`` with at
    most ``table_evals`` evaluations each, bo makes ``BO_TABLE_ITER`` guided probes.

    Settings that fail the safety test cost ``UNSAFE_COST``; the result is always safe or
    the first start (the setting in force when nothing safe is found). ``optima`` lists
    every distinct local optimum found, best first.
    """
    p = req.params
    model = model or worker_model(req.model)
    safety = safety or worker_safety(p.min_margin, req.model)
    if table is None:
        table = worker_table(req.table)
    lo, hi = p.box()
    span = hi - lo
    before = model.evaluations
    memo = {}

    def f_theta(thetas):
        keys = [tuple(np.round(th, 12)) for th in thetas]
        todo = [i for i, k in enumerate(keys) if k not in memo]
        if todo:
            vals = model_cost(model, safety, req.ctrl, req.plant, [thetas[i] for i in todo])
            for i, v in zip(todo, vals):
                memo[keys[i]] = float(v)
        return np.array([memo[k] for k in keys])

    def f(z):
        return float(f_theta([lo + np.clip(z, 0, 1) * span])[0])

    def to_z(thetas):
        return [np.clip((np.asarray(th, float) - lo) / span, 0.0, 1.0) for th in thetas]

    looked_up = table.candidates(operating_point(req.plant), p.model_retune) if (
        table and not table.mismatches(req.ctrl, p, req.model, req.plant)) else []
    starts = to_z(looked_up) + to_z(req.starts)
    grid = req.grid and not looked_up
    if p.method == 'bo':
        f_theta([lo + z * span for z in starts])
        best_z, exhausted = _bo(req, f, starts, grid,
                                BO_TABLE_ITER if looked_up else BO_ITER)
        found = [(f(best_z), best_z)]
    else:
        if looked_up:
            f_theta([lo + z * span for z in starts])      # one batched model call
        found, exhausted = _nelder_mead(
            f_theta, f, starts, grid, lo, span, p.table_evals if looked_up else p.model_evals,
            TABLE_STARTS if looked_up else GLOBAL_STARTS)
        best_z = found[0][1]
    theta = lo + np.clip(best_z, 0.0, 1.0) * span
    optima = tuple((tuple(float(v) for v in lo + np.clip(z, 0, 1) * span), float(c))
                   for c, z in found if c < UNSAFE_COST)
    return SearchResult(tuple(float(v) for v in theta), f(best_z), exhausted,
                        model.evaluations - before, optima, bool(looked_up))


def _nelder_mead(f_theta, f, starts, grid, lo, span, budget, n_starts):
    """Return ``([(cost, z)] distinct local optima, best first; exhausted)``."""
    from scipy.optimize import minimize
    cands = [(f(z), z) for z in starts]
    if grid or not cands:
        axes = [np.linspace(0.0, 1.0, 3)] * len(TUNED)
        grid = np.array(np.meshgrid(*axes, indexing='ij')).reshape(len(TUNED), -1).T
        costs = f_theta(lo + grid * span)
        cands += list(zip(costs, grid))
    cands.sort(key=lambda c: c[0])
    chosen = _distinct(cands, n_starts) or cands[:1]
    found, exhausted = [], False
    for _, z0 in chosen:                 # one local search per start
        signs = np.where(z0 < 0.5, 1.0, -1.0)
        simplex = [z0] + [np.clip(z0 + 0.15 * signs[i] * np.eye(len(TUNED))[i], 0.0, 1.0)
                          for i in range(len(TUNED))]
        res = minimize(f, z0, method='Nelder-Mead', bounds=[(0.0, 1.0)] * len(TUNED),
                       options={'maxfev': budget, 'initial_simplex': simplex,
                                'xatol': 1e-3, 'fatol': 1e-4})
        if not found or res.fun < found[0][0]:
            exhausted = bool(res.nfev >= budget)
        found.append((float(res.fun), np.clip(np.asarray(res.x), 0.0, 1.0)))
    found.sort(key=lambda c: c[0])
    return _distinct(found, len(found)) or found[:1], exhausted


def _bo(req, f, starts, grid, n_iter):
    from bayes_opt import acquisition, BayesianOptimization

    class Acquisition(acquisition.ExpectedImprovement):
        # the library's defaults (10 000 random points, 10 L-BFGS-B restarts per probe) cost
        # ~1.5 s a probe on this machine; BO_ACQ keeps a probe ~0.25 s
        def suggest(self, gp, target_space, n_random=10000, n_smart=10, fit_gp=True,
                    random_state=None):
            return super().suggest(gp, target_space, n_random=BO_ACQ[0], n_smart=BO_ACQ[1],
                                   fit_gp=fit_gp, random_state=random_state)

    names = [f'z{i}' for i in range(len(TUNED))]

    def target(**kw):
        # log cost, capped: an unsafe setting (UNSAFE_COST) scores as an amplitude of BO_CAP
        c = f(np.array([kw[n] for n in names]))
        return -math.log(min(max(c, 1e-9), BO_CAP))

    opt = BayesianOptimization(
        f=target, pbounds={n: (0.0, 1.0) for n in names}, random_state=req.index, verbose=0,
        allow_duplicate_points=True,
        acquisition_function=Acquisition(xi=0.01, random_state=req.index))
    for z in starts:
        opt.probe(dict(zip(names, z)), lazy=True)
    # the library prints "Data point ... is not unique" to stdout for a point probed again
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter('ignore')
        opt.maximize(init_points=BO_INIT if grid or not starts else 0, n_iter=n_iter)
    best = np.array([opt.max['params'][n] for n in names])
    if f(best) >= UNSAFE_COST:           # nothing safe found: keep the first start
        return (starts[0] if starts else best), False
    return best, False


_WORKER = {}


def model_for(spec):
    """
    Return a new model for ``spec``: ``ideal`` (:class:`Model`) or a chain preset name.

    A chain preset (``lab``, ``degraded``: ``loop.presets``) gives the :class:`ChainModel`
    of those chains; an unknown name raises ``ValueError``.
    """
    if spec == 'ideal':
        return Model()
    from gear_ros.loop.presets import preset
    return ChainModel(*preset(spec), spec=spec)


def worker_model(spec='ideal'):
    """Return this process's model for ``spec`` (a worker keeps one per spec)."""
    models = _WORKER.setdefault('models', {})
    if spec not in models:
        models[spec] = model_for(spec)
    return models[spec]


def worker_table(path):
    """Return this process's optimum table from ``path`` (None for ''; loaded once per file)."""
    if not path:
        return None
    from gear_ros.loop.optimum_table import OptimumTable
    tables = _WORKER.setdefault('tables', {})
    if path not in tables:
        tables[path] = OptimumTable.load(path)
    return tables[path]


def worker_safety(min_margin, spec='ideal'):
    """Return this process's :class:`Safety` for the model ``spec`` at ``min_margin`` (cached)."""
    tests = _WORKER.setdefault('safety', {})
    if spec not in tests:
        tests[spec] = Safety(min_margin, getattr(worker_model(spec), 'chains', None))
    tests[spec].min_margin = min_margin
    return tests[spec]


def field_names():
    """Return the names of the :class:`TunerParams` fields."""
    return [f.name for f in fields(TunerParams)]
