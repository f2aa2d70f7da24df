"""
The emulated loop offline: plant + sensor + delayed-feedback controller + actuator + load.

Per step ``k`` (what the plant and controller nodes do in lockstep, in the same order):

1. the plant's state ``(x_k, v_k)`` goes through the sensor: ``(xm_k, vm_k, dropped)``;
2. the controller pushes ``(k dt, xm_k, vm_k)`` into its delay buffer of measured samples and
   computes the command for step ``k + n`` (lookahead ``n``; on the first sample, the commands
   for steps ``0 .. n`` at once), ``u = g1 xm(t - tau_d) + g2 vm(t - tau_v)`` from
   :func:`gear_ros.core.history.tap_x` / :func:`~gear_ros.core.history.tap_v` at positions
   counted in steps from the newest sample, as ``gear_ros.nodes.controller`` computes them;
3. the actuator turns the command for step ``k`` into the applied force; the load adds its
   random fluctuation; the plant holds their sum over the step (``DDEStepper.step(u)``'s
   compiled RK4, external force).

With ideal chains (the defaults) the result equals ``core.dde.solve(control='sampled')`` bit for
bit, for any lookahead up to the shorter delay. The same compiled steps run in
:class:`PlantChains` (a few microseconds per call from Python) so a lockstep loop over DDS can
equal :func:`solve_loop` bit for bit with every chain on.
"""
from dataclasses import dataclass
import math

from gear_ros.core.dde import (_check, _feedback, _phase, _plan, _rk4, as_tuple, EXTERNAL, pack,
                               RUNNING)
from gear_ros.core.history import buf_push, capacity_for, grid_tap, tap_v, tap_x
from gear_ros.core.params import check_fields, NO_CONTROL, param
from gear_ros.loop.actuator import (actuator_state, actuator_step, ActuatorChain,
                                    as_actuator_tuple, IDEAL_ACTUATOR, pack_actuator)
from gear_ros.loop.load import (IDEAL_LOAD, load_state, load_step, LoadChain, pack_load,
                                validate_load)
from gear_ros.loop.sensor import (as_sensor_tuple, IDEAL_SENSOR, pack_sensor, sensor_state,
                                  sensor_step, SensorChain, T_DROPPED)
from numba import njit, prange
import numpy as np


@dataclass(frozen=True)
class ChainSeed:
    """The seed of every draw of the chains (a ROS parameter ``seed``; read-only)."""

    seed: int = param(0, 'Seed of every random draw: draw = f(seed, stream, step)',
                      bounds=(0, 2 ** 63 - 1), read_only=True)


def validate_seed(p):
    """Return every problem with ``p`` in words; empty means valid."""
    errors = check_fields(p)
    if not errors and not isinstance(p.seed, int):
        errors.append(f'seed must be a whole number, got {p.seed!r}')
    return errors


@dataclass(frozen=True)
class LoopResult:
    """
    Trajectory of :func:`solve_loop`: arrays of ``steps + 1`` samples from the initial state.

    ``u_command[k]``, ``u_applied[k]`` and ``load[k]`` are held over step ``k -> k + 1`` (the
    last sample repeats the one before, as in ``DDEResult.u``); ``x_measured[k]`` is what the
    controller received at step ``k``; ``dropped[k]`` whether the sample at ``k`` was lost.
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    x_measured: np.ndarray
    v_measured: np.ndarray
    u_command: np.ndarray
    u_applied: np.ndarray
    load: np.ndarray
    dropped: np.ndarray
    status: str
    message: str

    @property
    def success(self):
        """Return True when the run reached its end without diverging."""
        return self.status == 'finished'

    @property
    def u(self):
        """Return the total force on the plant over each step (applied + load)."""
        return self.u_applied + self.load


def lookahead_limit(plant, ctrl):
    """Return the largest lookahead in whole steps (the shorter delay, rounded down)."""
    if not ctrl.enabled:
        return 0
    return int(math.floor(min(ctrl.tau_d(plant), ctrl.tau_v(plant)) / plant.dt))


def _setup(plant, ctrl, sensor, actuator, load, lookahead):
    _check(plant, ctrl, 'sampled')
    errors = validate_load(load, plant.kf)
    if errors:
        raise ValueError('; '.join(errors))
    n_max = lookahead_limit(plant, ctrl)
    if lookahead is None:
        lookahead = n_max
    if not (isinstance(lookahead, (int, np.integer)) and 0 <= lookahead <= n_max):
        raise ValueError(f'lookahead must be a whole number of steps in [0, {n_max}] '
                         f'(the shorter delay), got {lookahead!r}')
    dt = plant.dt
    P = pack(plant, ctrl, mesh_harmonics=(load.kf2, load.kf3))
    return (P, pack_sensor(sensor, dt), pack_actuator(actuator, dt), pack_load(load, dt),
            int(lookahead), capacity_for(ctrl.max_delay_T * plant.period, dt))


@njit(cache=True, inline='always')
def _command(P, cx, cv, ca, count, tap_d, tap_v_):
    """Return the force from the measured state at the taps (``grid_tap`` plans)."""
    xd = tap_x(cx, cv, count, tap_d)
    vd = tap_v(cv, ca, count, tap_v_, P[15])
    return _feedback(P, xd, vd)


@njit(cache=True)
def _core(P, PS, PA, PL, seed, n, la, cap, x0, v0, SS, ring, SA, aring, SL, store, out,
          win_from):
    """
    Run ``n`` steps of the loop; return ``(steps done, max x, min x from step win_from)``.

    ``store``: write ``out`` rows ``t, x, v, xm, vm, u_cmd, u_applied, load, dropped``.
    """
    P = as_tuple(P)
    PS = as_sensor_tuple(PS)
    PA = as_actuator_tuple(PA)
    PL = (PL[0], PL[1], PL[2])
    h = P[15]
    tau_d = P[10] / h
    tau_v = P[11] / h
    plan = _plan(P, EXTERNAL)
    dbt = np.zeros(1)
    dmeta = np.zeros(1, dtype=np.int64)
    ct = np.zeros(cap)
    cx = np.zeros(cap)
    cv = np.zeros(cap)
    ca = np.full(cap, np.nan)
    cmeta = np.zeros(1, dtype=np.int64)
    ring_n = 1
    while ring_n <= la:                                 # a power of two > la: slots by mask
        ring_n *= 2
    cmask = ring_n - 1
    cmds = np.zeros(ring_n)
    # steady state: the command for k + la from the newest sample k (fixed plans for the run)
    steady_d = grid_tap(la - tau_d, h)
    steady_v = grid_tap(la - tau_v, h)
    x, v = x0, v0
    c = _phase(P, 0.0)
    x_hi = -math.inf
    x_lo = math.inf
    done = n
    for i in range(n + 1):
        k = float(i)
        xm, vm, dropped = sensor_step(PS, SS, ring, seed, k, x, v)
        if i == 0:
            buf_push(ct, cx, cv, ca, cmeta, 0.0, xm, vm, math.nan)
            for j in range(la + 1):
                cmds[j] = _command(P, cx, cv, ca, cmeta[0], grid_tap(j - tau_d, h),
                                   grid_tap(j - tau_v, h))
        else:
            buf_push(ct, cx, cv, ca, cmeta, k * h, xm, vm, math.nan)
            cmds[(i + la) & cmask] = _command(P, cx, cv, ca, cmeta[0], steady_d, steady_v)
        if store:
            out[0, i] = k * h
            out[1, i] = x
            out[2, i] = v
            out[3, i] = xm
            out[4, i] = vm
            out[8, i] = 1.0 if dropped else 0.0
        if i >= win_from:
            x_hi = max(x_hi, x)
            x_lo = min(x_lo, x)
        if i == n:
            break
        u_cmd = cmds[i & cmask]
        ua = actuator_step(PA, SA, aring, k, u_cmd)
        ld = load_step(PL, SL, seed, k)
        ok, xn, vn, _, c, _ = _rk4(P, plan, EXTERNAL, ua + ld, dbt, dbt, dbt, dbt, dmeta, k, x,
                                   v, c, math.nan)
        if store:
            out[5, i] = u_cmd
            out[6, i] = ua
            out[7, i] = ld
        if not ok:
            done = i
            break
        x, v = xn, vn
    return done, x_hi, x_lo


def _states(plant, sensor, actuator, x0, v0):
    SS, ring = sensor_state(sensor, plant.dt, x0, v0)
    SA, aring = actuator_state(actuator, plant.dt)
    return SS, ring, SA, aring, load_state()


def _n_steps(plant, t_end, periods):
    from gear_ros.core.dde import _n_steps as n_steps
    return n_steps(plant, t_end, periods)


def solve_loop(plant, ctrl=NO_CONTROL, sensor=IDEAL_SENSOR, actuator=IDEAL_ACTUATOR,
               load=IDEAL_LOAD, t_end=None, periods=None, lookahead=None, seed=0, x0=None,
               v0=0.0):
    """
    Integrate the emulated loop from the constant history ``(x0, v0)`` (numba-compiled).

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The gear and the delayed feedback (``ctrl.u_max`` still saturates the law itself).
    sensor, actuator, load : SensorParams, ActuatorParams, LoadParams
        The chains (defaults ideal).
    t_end, periods : float
        Run length: exactly one of them (``periods`` in forcing periods).
    lookahead : int, optional
        Steps between a command's computation and its step (default: the largest allowed,
        the shorter delay in whole steps). It changes nothing while no command is late.
    seed : int
        Seed of every random draw.
    x0, v0 : float
        Constant history (default: the static equilibrium at rest).

    Returns
    -------
    LoopResult
        ``status`` is ``'finished'`` or ``'diverged'`` (then the arrays end at the last state).

    """
    P, PS, PA, PL, la, cap = _setup(plant, ctrl, sensor, actuator, load, lookahead)
    n = _n_steps(plant, t_end, periods)
    x0 = plant.static_x if x0 is None else float(x0)
    v0 = float(v0)
    out = np.zeros((9, n + 1))
    done, _, _ = _core(P, PS, PA, PL, int(seed), n, la, cap, x0, v0,
                       *_states(plant, sensor, actuator, x0, v0), True, out, n + 1)
    out = out[:, :done + 1]
    if done:
        out[5:8, done] = out[5:8, done - 1]
    names = ('t', 'x', 'v', 'x_measured', 'v_measured', 'u_command', 'u_applied', 'load')
    arrays = {name: out[i].copy() for i, name in enumerate(names)}
    arrays['dropped'] = out[8] != 0.0
    if done < n:
        msg = (f'diverged at t = {(done + 1) * plant.dt:.4g}: |x| exceeded x_limit = '
               f'{plant.x_limit:g} or became non-finite')
        return LoopResult(**arrays, status='diverged', message=msg)
    return LoopResult(**arrays, status='finished', message=f'{n} steps of dt = {plant.dt:g}')


@njit(cache=True, parallel=True)
def _monte_carlo(P, PS, PA, PL, seeds, n, la, cap, x0, v0, SS, ring, SA, aring, SL, win_from):
    amp = np.empty(seeds.shape[0])
    for i in prange(seeds.shape[0]):
        out = np.zeros((9, 1))
        done, hi, lo = _core(P, PS, PA, PL, seeds[i], n, la, cap, x0, v0, SS.copy(),
                             ring.copy(), SA.copy(), aring.copy(), SL.copy(), False, out,
                             win_from)
        amp[i] = 0.5 * (hi - lo) if done == n else math.nan
    return amp


def monte_carlo(plant, ctrl=NO_CONTROL, sensor=IDEAL_SENSOR, actuator=IDEAL_ACTUATOR,
                load=IDEAL_LOAD, seeds=100, periods=200, steady_periods=20, lookahead=None,
                x0=None):
    """
    Steady amplitude of the true ``x`` for each seed, runs in parallel (numba ``prange``).

    Parameters
    ----------
    plant, ctrl, sensor, actuator, load, lookahead, x0
        As in :func:`solve_loop`.
    seeds : int or array of int
        ``n`` means seeds ``0 .. n-1``.
    periods, steady_periods : int
        Run length and the final window (forcing periods) of the amplitude: half the
        peak-to-peak of ``x`` over that window.

    Returns
    -------
    numpy.ndarray
        One amplitude per seed (NaN where the run diverged).

    """
    P, PS, PA, PL, la, cap = _setup(plant, ctrl, sensor, actuator, load, lookahead)
    seeds = np.arange(seeds, dtype=np.int64) if np.isscalar(seeds) else np.asarray(
        seeds, dtype=np.int64)
    n = _n_steps(plant, None, periods)
    win_from = n - int(round(steady_periods * plant.forcing_period / plant.dt))
    x0 = plant.static_x if x0 is None else float(x0)
    states = _states(plant, sensor, actuator, x0, 0.0)
    return _monte_carlo(P, PS, PA, PL, seeds, n, la, cap, x0, 0.0, *states, max(win_from, 0))


def simulated_rate(plant, ctrl, sensor, actuator, xe, omega, expected):
    """
    Growth rate of ``|x - xe|`` of the unforced emulated loop, kicked off its equilibrium.

    A line through the log of the peaks per oscillation (``omega``: its angular frequency)
    after ``0.4 t_end`` (the faster modes the kick excites have died out by then),
    ``t_end = 20 / |expected|`` (at most 400): a decaying amplitude stays far above rounding;
    a growing one starts at 1e-5 and stays below 1e-2 (linear). The simulation check of the
    chains' characteristic roots (``loop.chain_stability``).
    """
    from gear_ros.core import with_updates
    t_end = min(400.0, 20.0 / abs(expected))
    kick = 1e-2 if expected < 0.0 else 1e-5 * min(1.0, math.exp(6.9 - expected * t_end))
    res = solve_loop(with_updates(plant, f=0.0, kf=0.0), ctrl, sensor, actuator, t_end=t_end,
                     x0=xe + kick)
    t = np.arange(res.x.size) * plant.dt
    y = np.abs(res.x - xe)
    w = int(2.0 * math.pi / omega / plant.dt)
    peaks = [i * w + int(np.argmax(y[i * w:(i + 1) * w]))
             for i in range(int(0.4 * t_end / (w * plant.dt)), y.size // w)]
    return float(np.polyfit(t[peaks], np.log(y[peaks]), 1)[0])


def mean_ci(values, level=0.95):
    """Return ``(mean, half width)`` of the Student-t confidence interval of the mean."""
    from scipy import stats
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size < 2:
        return (float(values.mean()) if values.size else math.nan), math.nan
    half = stats.t.ppf(0.5 + level / 2.0, values.size - 1) * values.std(ddof=1) / math.sqrt(
        values.size)
    return float(values.mean()), float(half)


class PlantChains:
    """
    The chains as the plant node runs them, one call each per step, in this order.

    ``measure(k, x_k, v_k) -> (xm, vm, dropped)`` (publish the measurement to the controller),
    then ``force(k, u_cmd_k) -> u_total`` (hold ``u_total`` over step ``k``:
    ``DDEStepper.step(u_total)``, the stepper built with :attr:`mesh_harmonics`). The same
    compiled steps as :func:`solve_loop`, so the two agree bit for bit.
    """

    def __init__(self, plant, sensor=IDEAL_SENSOR, actuator=IDEAL_ACTUATOR, load=IDEAL_LOAD,
                 seed=0, x0=None, v0=0.0):
        errors = validate_load(load, plant.kf)
        if errors:
            raise ValueError('; '.join(errors))
        x0 = plant.static_x if x0 is None else float(x0)
        self.sensor = SensorChain(sensor, plant.dt, seed, x0, v0)
        self.actuator = ActuatorChain(actuator, plant.dt)
        self.load = LoadChain(load, plant.dt, seed)
        self.mesh_harmonics = (load.kf2, load.kf3)
        self.u_applied = 0.0
        self.load_force = 0.0

    def set_params(self, sensor=None, actuator=None, load=None):
        """Use new chain parameters from the next step (run-time changes; state is kept)."""
        for chain, params in ((self.sensor, sensor), (self.actuator, actuator),
                              (self.load, load)):
            if params is not None:
                chain.set_params(params)

    def measure(self, k, x, v):
        """Return ``(xm, vm, dropped)`` for the true state at step ``k``."""
        return self.sensor.measure(k, x, v)

    def force(self, k, u_cmd):
        """Return the total force to hold over step ``k`` (applied force + random load)."""
        self.u_applied = self.actuator.apply(k, u_cmd)
        self.load_force = self.load.force(k)
        return self.u_applied + self.load_force

    @property
    def dropped(self):
        """Return the number of sensor samples lost so far."""
        return int(self.sensor._S[T_DROPPED])


__all__ = ['ChainSeed', 'LoopResult', 'PlantChains', 'RUNNING', 'lookahead_limit', 'mean_ci',
           'monte_carlo', 'simulated_rate', 'solve_loop', 'validate_seed']
