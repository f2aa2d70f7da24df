"""
Fixed-step RK4 for the gear delay differential equation (numba-compiled).

Equation (``PlantParams``), with ``c = cos(w t + phi)``::

    x'' = -eta x' - (1 + kf c) (d1 x + d2 x^3) + f0 + f c + u(t)
    u(t) = g1 x(t - tau_d) + g2 x'(t - tau_v)        (ControllerParams.feedback)

Control modes:

* ``continuous``: the delayed terms are read from the Hermite history at every RK stage (the
  ideal DDE, 4th order in ``dt``; needs each nonzero delay >= ``dt``). The constant history
  makes x'' jump at t = 0; that jump reaches the right-hand side at tau_v (a kink), tau_d and
  2 tau_v, so the steps holding those times are split there (as jitcdde steps on
  discontinuities), which keeps 4th order when the delays are not multiples of ``dt``.
* ``sampled``: the feedback is computed once per step from samples ``(t, x, x')`` and held over
  the step (zero-order hold: a digital controller, what the ROS loop does; 1st order in ``dt``
  as a model of the continuous law, exact as a model of the loop).
* external force: ``DDEStepper.step(u)`` holds a given ``u`` over the step (the plant node).

History for ``t <= 0`` is the constant initial state (default: static equilibrium, ``x' = 0``).
Time is ``k * dt`` (never accumulated), so runs are reproducible step for step.
"""
from dataclasses import dataclass
import math

from gear_ros.core.history import buf_push, buf_set_accel, capacity_for, grid_tap, tap_v, tap_x
from gear_ros.core.params import NO_CONTROL, validate_controller, validate_plant
from numba import njit
import numpy as np

CONTINUOUS, SAMPLED, EXTERNAL = 0, 1, 2
MODES = {'continuous': CONTINUOUS, 'sampled': SAMPLED}
RUNNING, DIVERGED = 0, 1
STATUS = {RUNNING: 'running', DIVERGED: 'diverged'}

# Layout of the packed parameter vector P.
(D1, D2, ETA, F0, F, KF, OMEGA, PHI, G1, G2, TAUD, TAUV, UMAX, ENABLED, XLIM, DT,
 BLO, BMID, BHI, KF2, KF3) = range(21)
N_P = 21
# Layout of the state vector S: step index, x, x', last force, status.
SK, SX, SV, SU, SST = range(5)


def pack(plant, ctrl, phi=0.0, breakpoints=True, mesh_harmonics=(0.0, 0.0)):
    """
    Return the parameter vector the kernels take.

    ``breakpoints``: the run starts from the constant history, so x'' jumps at t = 0 and the
    steps holding tau_v, 2 tau_v and tau_d are split (a continued run has no such jumps).
    ``mesh_harmonics``: ``(kf2, kf3)``, the mesh stiffness's 2nd and 3rd harmonics
    (``gear_ros.loop.load.LoadParams``); zero leaves every result unchanged, bit for bit.
    """
    P = np.empty(N_P)
    P[D1], P[D2], P[ETA] = plant.d1, plant.d2, plant.eta
    P[F0], P[F], P[KF] = plant.f0, plant.f, plant.kf
    P[OMEGA], P[PHI] = plant.omega, phi
    P[G1], P[G2] = ctrl.g1, ctrl.g2
    P[TAUD], P[TAUV] = ctrl.tau_d(plant), ctrl.tau_v(plant)
    P[UMAX], P[ENABLED] = ctrl.u_max, float(ctrl.enabled)
    P[XLIM], P[DT] = plant.x_limit, plant.dt
    tau_d, tau_v = P[TAUD], P[TAUV]
    times = [b for b in (tau_v, 2.0 * tau_v, tau_d) if b > 0.0] if ctrl.enabled else []
    times = sorted(times) if breakpoints and times else [-1.0]
    P[BLO], P[BMID], P[BHI] = times[0], times[len(times) // 2], times[-1]
    P[KF2], P[KF3] = mesh_harmonics
    return P


@njit(cache=True, inline='always')
def _accel(P, c, x, v, u):
    """
    Return x'' given the forcing phase term c = cos(w t + phi).

    The mesh stiffness ``1 + kf c + kf2 cos(2 th) + kf3 cos(3 th)`` takes its harmonics from
    ``c = cos(th)`` (Chebyshev: ``2 c^2 - 1``, ``4 c^3 - 3 c``); with ``kf2 = kf3 = 0`` they add
    ``+0.0``, which leaves the result unchanged bit for bit.
    """
    stiff = (1.0 + P[KF] * c) + (P[KF2] * (2.0 * c * c - 1.0) + P[KF3] * c * (4.0 * c * c - 3.0))
    return -P[ETA] * v - stiff * (P[D1] * x + P[D2] * x * x * x) + P[F0] + P[F] * c + u


@njit(cache=True, inline='always')
def _feedback(P, xd, vd):
    if P[ENABLED] == 0.0:
        return 0.0
    u = P[G1] * xd + P[G2] * vd
    if P[UMAX] > 0.0:
        u = min(max(u, -P[UMAX]), P[UMAX])
    return u


@njit(cache=True, inline='always')
def _delayed(P, bx, bv, ba, meta, c, x, v):
    """
    Feedback at stage offset ``c`` (in steps, 0 <= c <= 1) of the current step.

    The delayed state comes from the history (samples at ``k dt``); a zero delay uses the
    current stage state ``(x, v)``.
    """
    h = P[DT]
    taps = (grid_tap(c - P[TAUD] / h, h), grid_tap(c - P[TAUV] / h, h))
    return _delayed_at(P, bx, bv, ba, meta[0], taps, x, v)


@njit(cache=True, inline='always')
def as_tuple(P):
    """P as a tuple of scalars: loads the compiler can keep in registers (arrays may alias)."""
    return (P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9], P[10], P[11], P[12],
            P[13], P[14], P[15], P[16], P[17], P[18], P[19], P[20])


@njit(cache=True)
def _substep(P, bx, bv, ba, meta, t, s0, s1, x, v):
    """RK4 from offset s0 to s1 (in steps) of the step starting at t (continuous law)."""
    h = P[DT]
    hs = (s1 - s0) * h
    sm = 0.5 * (s0 + s1)
    ca = math.cos(P[OMEGA] * (t + s0 * h) + P[PHI])
    cb = math.cos(P[OMEGA] * (t + sm * h) + P[PHI])
    cc = math.cos(P[OMEGA] * (t + s1 * h) + P[PHI])
    a1 = _accel(P, ca, x, v, _delayed(P, bx, bv, ba, meta, s0, x, v))
    x2 = x + 0.5 * hs * v
    v2 = v + 0.5 * hs * a1
    a2 = _accel(P, cb, x2, v2, _delayed(P, bx, bv, ba, meta, sm, x2, v2))
    x3 = x + 0.5 * hs * v2
    v3 = v + 0.5 * hs * a2
    a3 = _accel(P, cb, x3, v3, _delayed(P, bx, bv, ba, meta, sm, x3, v3))
    x4 = x + hs * v3
    v4 = v + hs * a3
    a4 = _accel(P, cc, x4, v4, _delayed(P, bx, bv, ba, meta, s1, x4, v4))
    return (x + hs / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4),
            v + hs / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))


@njit(cache=True, inline='always')
def _shifted(tap):
    """Return the same point seen one sample later (from the next step)."""
    m, s, w0, w1, w2, w3 = tap
    return m - 1, s, w0, w1, w2, w3


@njit(cache=True, inline='always')
def _plan(P, mode):
    """
    Delay lookups of a run: (x, x') taps at offsets 0, 1/2 and 1 of every step.

    The delays and ``dt`` are fixed for a run, so the taps are too. In ``continuous`` mode the
    start taps are the end taps one sample on: stage 1 of a step then repeats stage 4 of the
    step before exactly, and the kernels carry that force over instead of computing it again.
    """
    h = P[DT]
    rd = -P[TAUD] / h
    rv = -P[TAUV] / h
    mid = (grid_tap(0.5 + rd, h), grid_tap(0.5 + rv, h))
    end = (grid_tap(1.0 + rd, h), grid_tap(1.0 + rv, h))
    if mode == CONTINUOUS:
        start = (_shifted(end[0]), _shifted(end[1]))
    else:
        start = (grid_tap(rd, h), grid_tap(rv, h))
    return start, mid, end


@njit(cache=True, inline='always')
def _delayed_at(P, bx, bv, ba, count, taps, x, v):
    """Feedback from the history at ``taps``; a zero delay uses the stage state ``(x, v)``."""
    if P[ENABLED] == 0.0:
        return 0.0
    xd = x if P[TAUD] == 0.0 else tap_x(bx, bv, count, taps[0])
    vd = v if P[TAUV] == 0.0 else tap_v(bv, ba, count, taps[1], P[DT])
    return _feedback(P, xd, vd)


@njit(cache=True, inline='always')
def _phase(P, k):
    """Return cos(w t + phi) at t = k dt (one expression for every caller: reproducible)."""
    return math.cos(P[OMEGA] * (k * P[DT]) + P[PHI])


@njit(cache=True, inline='always')
def _rk4(P, plan, mode, u_ext, bt, bx, bv, ba, meta, k, x, v, c1, u1):
    """
    One step from (k, x, v), pushing the new sample unless ``mode`` is EXTERNAL.

    ``c1`` is ``_phase(P, k)``; ``u1`` the force at the step start when known (NaN: compute).
    Returns (ok, x, v, u applied, phase at the step end, force at the step end or NaN).
    """
    h = P[DT]
    t = k * h
    c2 = math.cos(P[OMEGA] * (t + 0.5 * h) + P[PHI])
    c4 = _phase(P, k + 1.0)
    start, mid, end = plan
    count = meta[0]
    if mode == EXTERNAL:
        u1 = u_ext
    elif math.isnan(u1):
        u1 = _delayed_at(P, bx, bv, ba, count, start, x, v)
    a1 = _accel(P, c1, x, v, u1)
    x2 = x + 0.5 * h * v
    v2 = v + 0.5 * h * a1
    u2 = u1
    u3 = u1
    u4 = u1
    if mode == CONTINUOUS:
        buf_set_accel(ba, meta, a1)
        # Split a step holding a breakpoint of the t = 0 derivative jump (x'' jumps there):
        # tau_v (kink of the right-hand side), tau_d and 2 tau_v (jumps in its 2nd derivative).
        s0 = 0.0
        xs, vs = x, v
        split = False
        if P[BHI] > t and P[BLO] < t + h:          # one compare pair per step otherwise
            for b in (P[BLO], P[BMID], P[BHI]):
                sb = (b - t) / h
                if sb > s0 + 1e-9 and sb < 1.0 - 1e-9:
                    xs, vs = _substep(P, bx, bv, ba, meta, t, s0, sb, xs, vs)
                    s0 = sb
                    split = True
        if split:
            xn, vn = _substep(P, bx, bv, ba, meta, t, s0, 1.0, xs, vs)
            if not (math.isfinite(xn) and math.isfinite(vn) and abs(xn) <= P[XLIM]):
                return False, x, v, u1, c4, math.nan
            buf_push(bt, bx, bv, ba, meta, (k + 1.0) * h, xn, vn, math.nan)
            return True, xn, vn, u1, c4, math.nan
        u2 = _delayed_at(P, bx, bv, ba, count, mid, x2, v2)
    a2 = _accel(P, c2, x2, v2, u2)
    x3 = x + 0.5 * h * v2
    v3 = v + 0.5 * h * a2
    # Both delays nonzero: the delayed state is independent of the stage state.
    carry = P[TAUD] > 0.0 and P[TAUV] > 0.0
    if mode == CONTINUOUS:
        u3 = u2 if carry else _delayed_at(P, bx, bv, ba, count, mid, x3, v3)
    a3 = _accel(P, c2, x3, v3, u3)
    x4 = x + h * v3
    v4 = v + h * a3
    if mode == CONTINUOUS:
        u4 = _delayed_at(P, bx, bv, ba, count, end, x4, v4)
    a4 = _accel(P, c4, x4, v4, u4)
    xn = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    vn = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    if not (math.isfinite(xn) and math.isfinite(vn) and abs(xn) <= P[XLIM]):
        return False, x, v, u1, c4, math.nan
    if mode != EXTERNAL:
        buf_push(bt, bx, bv, ba, meta, (k + 1.0) * h, xn, vn, math.nan)
    return True, xn, vn, u1, c4, u4 if mode == CONTINUOUS and carry else math.nan


@njit(cache=True)
def _step(P, mode, u_ext, bt, bx, bv, ba, meta, S):
    """Advance the state vector S by one step; False (S unchanged, status set) on divergence."""
    P = as_tuple(P)
    k = S[SK]
    ok, x, v, u, _, _ = _rk4(P, _plan(P, mode), mode, u_ext, bt, bx, bv, ba, meta, k, S[SX],
                             S[SV], _phase(P, k), math.nan)
    if not ok:
        S[SST] = DIVERGED
        return False
    S[SK] += 1.0
    S[SX] = x
    S[SV] = v
    S[SU] = u
    return True


@njit(cache=True)
def _run(P, mode, bt, bx, bv, ba, meta, S, n_steps, out_x, out_v, out_u):
    """Take up to n_steps steps, writing the state after each; return steps taken."""
    P = as_tuple(P)
    plan = _plan(P, mode)
    k, x, v = S[SK], S[SX], S[SV]
    c, u_next = _phase(P, k), math.nan
    for i in range(n_steps):
        ok, x, v, u, c, u_next = _rk4(P, plan, mode, 0.0, bt, bx, bv, ba, meta, k, x, v, c,
                                      u_next)
        if not ok:
            S[SST] = DIVERGED
            n_steps = i
            break
        k += 1.0
        out_x[i] = x
        out_v[i] = v
        out_u[i] = u
    S[SK], S[SX], S[SV] = k, x, v
    if n_steps:
        S[SU] = out_u[n_steps - 1]
    return n_steps


@njit(cache=True)
def _run_to_steady(P, mode, bt, bx, bv, ba, meta, S, min_periods, max_periods, tol, settle):
    """
    Integrate whole forcing periods until the per-period amplitude settles.

    Returns (amplitude, mean, periods run, converged). Amplitude and mean come from the max and
    min of x over the last ``settle`` periods once ``settle`` consecutive periods agree to ``tol``.
    """
    P = as_tuple(P)
    plan = _plan(P, mode)
    h = P[DT]
    period = 2.0 * math.pi / P[OMEGA]
    hi = np.empty(max_periods)
    lo = np.empty(max_periods)
    t_start = S[SK] * h
    u = S[SU]
    ok = False
    p = 0
    k, x, v = S[SK], S[SX], S[SV]
    c, u_next = _phase(P, k), math.nan
    while p < max_periods:
        x_max = -math.inf
        x_min = math.inf
        t_end = t_start + (p + 1) * period
        while k * h < t_end - 1e-12:
            ok, x, v, u, c, u_next = _rk4(P, plan, mode, 0.0, bt, bx, bv, ba, meta, k, x, v,
                                          c, u_next)
            if not ok:
                S[SST] = DIVERGED
                return math.nan, math.nan, p, False
            k += 1.0
            x_max = max(x_max, x)
            x_min = min(x_min, x)
        S[SK], S[SX], S[SV], S[SU] = k, x, v, u
        hi[p] = x_max
        lo[p] = x_min
        p += 1
        if p >= max(min_periods, settle + 1):
            ok = True
            ref = 0.5 * (hi[p - 1] - lo[p - 1])
            scale = max(abs(ref), 1e-6) * tol
            for q in range(p - settle, p):
                a_q = 0.5 * (hi[q] - lo[q])
                a_prev = 0.5 * (hi[q - 1] - lo[q - 1])
                if abs(a_q - a_prev) > scale:
                    ok = False
                    break
            if ok:
                break
    first = max(0, p - settle)
    x_max = -math.inf
    x_min = math.inf
    for q in range(first, p):
        x_max = max(x_max, hi[q])
        x_min = min(x_min, lo[q])
    converged = p < max_periods or ok
    return 0.5 * (x_max - x_min), 0.5 * (x_max + x_min), p, converged


def _check(plant, ctrl, mode):
    errors = validate_plant(plant) + validate_controller(ctrl, plant)
    if mode not in MODES:
        errors.append(f'control must be one of {", ".join(MODES)}, got {mode!r}')
    if errors:
        raise ValueError('; '.join(errors))


class _History:
    """Buffer arrays for the kernels, with constant history (x0, v0) at t0 = 0."""

    def __init__(self, plant, ctrl, x0, v0):
        cap = capacity_for(ctrl.max_delay_T * plant.period, plant.dt)
        self.bt = np.zeros(cap)
        self.bx = np.zeros(cap)
        self.bv = np.zeros(cap)
        self.ba = np.full(cap, np.nan)
        self.meta = np.zeros(1, dtype=np.int64)
        buf_push(self.bt, self.bx, self.bv, self.ba, self.meta, 0.0, x0, v0, math.nan)

    @property
    def arrays(self):
        return self.bt, self.bx, self.bv, self.ba, self.meta

    def shift(self, dt_shift):
        """Move every held sample back by ``dt_shift`` (start a new segment at t = 0)."""
        self.bt -= dt_shift


@dataclass(frozen=True)
class DDEResult:
    """Trajectory from :func:`solve`: arrays of equal length, starting at the initial state."""

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    u: np.ndarray
    status: str
    message: str

    @property
    def success(self):
        """Return True when the run reached its end without diverging."""
        return self.status == 'finished'


def _n_steps(plant, t_end, periods):
    if (t_end is None) == (periods is None):
        raise ValueError('give exactly one of t_end or periods')
    if periods is not None:
        t_end = periods * plant.forcing_period
    if not (math.isfinite(t_end) and t_end > 0.0):
        raise ValueError(f'the run length must be positive and finite, got {t_end!r}')
    return int(round(t_end / plant.dt))


def solve(plant, ctrl=NO_CONTROL, t_end=None, periods=None, control='continuous', x0=None,
          v0=0.0):
    """
    Integrate from the constant history ``(x0, v0)`` to ``t_end`` (or whole ``periods``).

    Returns
    -------
    DDEResult
        ``status`` is ``'finished'`` or ``'diverged'`` (then the arrays end at the last finite
        state within ``plant.x_limit``, never NaN).

    """
    _check(plant, ctrl, control)
    n = _n_steps(plant, t_end, periods)
    x0 = plant.static_x if x0 is None else float(x0)
    hist = _History(plant, ctrl, x0, float(v0))
    S = np.array([0.0, x0, float(v0), 0.0, RUNNING])
    out = np.empty((3, n + 1))
    out[:, 0] = x0, v0, math.nan
    done = _run(pack(plant, ctrl), MODES[control], *hist.arrays, S, n, out[0, 1:], out[1, 1:],
                out[2, 1:])
    out = out[:, :done + 1]
    # u[k] is the force over step k -> k+1; the last sample has none yet: repeat the previous.
    out[2, :-1] = out[2, 1:]
    out[2, -1] = out[2, -2] if done else _feedback(pack(plant, ctrl), x0, v0)
    t = np.arange(done + 1) * plant.dt
    if done < n:
        msg = (f'diverged at t = {t[-1] + plant.dt:.4g}: |x| exceeded x_limit = '
               f'{plant.x_limit:g} or became non-finite')
        return DDEResult(t, out[0], out[1], out[2], 'diverged', msg)
    return DDEResult(t, out[0], out[1], out[2], 'finished', f'{n} steps of dt = {plant.dt:g}')


class DDEStepper:
    """One RK4 step of ``plant.dt`` per :meth:`step`; what the plant node runs per tick."""

    def __init__(self, plant, ctrl=NO_CONTROL, control='sampled', x0=None, v0=0.0,
                 mesh_harmonics=(0.0, 0.0)):
        _check(plant, ctrl, control)
        self._plant, self._ctrl, self._mode = plant, ctrl, MODES[control]
        self._harmonics = tuple(float(h) for h in mesh_harmonics)
        self._x0 = plant.static_x if x0 is None else float(x0)
        self._v0 = float(v0)
        self.reset()

    def reset(self):
        """Return to t = 0 and the initial constant history."""
        self._hist = _History(self._plant, self._ctrl, self._x0, self._v0)
        self._S = np.array([0.0, self._x0, self._v0, 0.0, RUNNING])
        self._phi = 0.0
        self._P = pack(self._plant, self._ctrl, self._phi, mesh_harmonics=self._harmonics)
        self.message = 'running'

    def set_params(self, plant=None, ctrl=None, keep_phase=False):
        """
        Use new parameters from the next step (``dt`` and ``max_delay_T`` are fixed).

        The forcing is ``cos(w t + phi)`` with ``t = k dt``. ``keep_phase=False`` (the
        default, as before) keeps ``phi``, so a change of ``sigma`` (of ``w``) jumps the
        forcing phase at the current step; ``keep_phase=True`` moves ``phi`` so that the
        phase ``w t + phi`` is continuous at the current step: a frequency that changes from
        step to step then integrates its phase (a speed ramp).
        """
        plant = plant or self._plant
        ctrl = ctrl or self._ctrl
        _check(plant, ctrl, 'sampled')
        if plant.dt != self._plant.dt or ctrl.max_delay_T != self._ctrl.max_delay_T:
            raise ValueError('dt and max_delay_T are fixed for the life of a stepper')
        if keep_phase and plant.omega != self._plant.omega:
            t = self._S[SK] * plant.dt
            self._phi = math.remainder(self._phi + (self._plant.omega - plant.omega) * t,
                                       2.0 * math.pi)
        self._plant, self._ctrl = plant, ctrl
        self._P = pack(plant, ctrl, self._phi, mesh_harmonics=self._harmonics)

    @property
    def phi(self):
        """Return the forcing phase offset ``phi`` in ``cos(w t + phi)`` (0 unless moved)."""
        return self._phi

    @property
    def phase(self):
        """Return the forcing phase ``w t + phi`` at the current step, in ``[-pi, pi]``."""
        return math.remainder(self._plant.omega * self.t + self._phi, 2.0 * math.pi)

    def step(self, u=None):
        """Advance one step; ``u`` given: hold that external force over the step."""
        if self._S[SST] != RUNNING:
            raise RuntimeError(f'stepper is {self.status}: {self.message}')
        mode = self._mode if u is None else EXTERNAL
        if mode == EXTERNAL and self._mode != SAMPLED:
            raise ValueError('an external force needs control="sampled"')
        if not _step(self._P, mode, 0.0 if u is None else float(u), *self._hist.arrays,
                     self._S):
            self.message = (f'diverged at t = {self.t + self._plant.dt:.4g}: |x| would exceed '
                            f'x_limit = {self._plant.x_limit:g} or become non-finite')
        return self.x, self.v

    @property
    def plant(self):
        """Return the plant parameters in use."""
        return self._plant

    @property
    def ctrl(self):
        """Return the controller parameters in use."""
        return self._ctrl

    @property
    def k(self):
        """Return the number of steps taken."""
        return int(self._S[SK])

    @property
    def t(self):
        """Time ``k * dt``."""
        return self._S[SK] * self._plant.dt

    @property
    def x(self):
        """Displacement (dynamic transmission error)."""
        return float(self._S[SX])

    @property
    def v(self):
        """Velocity x'."""
        return float(self._S[SV])

    @property
    def u(self):
        """Force applied over the last step."""
        return float(self._S[SU])

    @property
    def status(self):
        """Return ``'running'`` or ``'diverged'``."""
        return STATUS[int(self._S[SST])]
