"""
Exact stability with the linear parts of the sensor and actuator chains.

The gear linearised about its feedback-shifted equilibrium (:func:`gear_ros.core.stability.
linearise`: ``y'' + eta y' + k_e y = u_plant``, ``f = kf = 0``) is extended to the augmented
state ``z = (y, y', sensor filter states, derived-velocity filter state, actuator filter
states)`` and stays a linear retarded DDE ``z' = A0 z + sum_j A_j z(t - tau_j)``, whose
rightmost roots :func:`gear_ros.core.stability.rightmost_roots` computes (collocation, Newton,
the same convergence check). What enters, in the order of the chains
(:mod:`gear_ros.loop.sensor`, :mod:`gear_ros.loop.actuator`):

* anti-alias low-pass (order 1 or 2, ``cutoff``, ``filter_damping``): extra states on the
  displacement and, when the velocity is measured, on the velocity (exact: the filter is
  analog);
* sample-and-hold at the sensor rate ``rate`` (``Ts = 1 / rate``): a delay of
  ``(Ts - dt) / 2``, i.e. half a sample beyond the per-step sampling that the plain analysis
  already treats as continuous (the zero-order hold ``(1 - e^{-s Ts}) / (s Ts)`` has phase
  ``e^{-s Ts / 2}`` and gain ``sinc``, here taken as 1: an approximation, good while the
  crossing frequencies stay well below ``pi / Ts``; 0 with ``rate = 0``);
* derived velocity: the backward difference of successive samples ``(x_k - x_{k-1}) / Ts``
  as the difference of the displacement and its copy delayed by ``Ts`` (exact for the
  difference), then the first-order low-pass ``derive_cutoff`` as one more state;
* transport delay (``delay``, whole steps) and dead time (``dead_time``, whole steps): added to
  both feedback delays (exact);
* actuator bandwidth (``order`` 1 or 2, ``bandwidth``, ``damping``): extra states between the
  command and the force on the plant (exact for the analog filter; the step mean the plant
  holds, like the per-step hold of the force, is left out as in the plain analysis).

Left out (not linear, or zero for an infinitesimal perturbation): noise, bias, quantisation,
dropout, saturation ``u_max``, slew-rate and stroke limits, and Bouc-Wen hysteresis (its
small-signal gain about ``h = 0`` would be ``1 - alpha``, but the loop is not smooth there).
Every chain has unit gain at zero frequency (the derived velocity zero), so the equilibrium
``xe`` is the plain analysis's. With ideal chains the system is exactly
:func:`gear_ros.core.stability.linearise`'s.
"""
from dataclasses import dataclass, replace
import math

from gear_ros.core import stability as st
from gear_ros.loop.actuator import ActuatorParams, validate_actuator
from gear_ros.loop.sensor import delay_steps, SensorParams, validate_sensor
import numpy as np

CHAIN_PARAMETERS = st.PARAMETERS


@dataclass(frozen=True)
class ChainLinearisation:
    """The augmented linear DDE and what its states and added delays are."""

    system: st.LinearDDE
    states: tuple
    sensor_delay: float          # transport delay + hold, added to both feedback delays
    dead_time: float
    hold: float
    sample_period: float
    xe: float


def _filter(order, cutoff, damping):
    """Return ``(A, B)`` of the unit-gain low-pass, scaled states (``y``, ``y' / wc``)."""
    if order == 1:
        return np.array([[-cutoff]]), np.array([cutoff])
    return (np.array([[0.0, cutoff], [-cutoff, -2.0 * damping * cutoff]]),
            np.array([0.0, cutoff]))


def chain_system(plant, ctrl, sensor=SensorParams(), actuator=ActuatorParams(), xe=None):
    """
    Return the :class:`ChainLinearisation` of the loop with the chains' linear parts.

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The setting (a disabled controller: zero gains).
    sensor, actuator : SensorParams, ActuatorParams
        The chains (validated against ``plant.dt``; ``ValueError`` names the problems).
    xe : float, optional
        The equilibrium (default :func:`gear_ros.core.stability.equilibrium`).

    """
    errors = validate_sensor(sensor, plant.dt) + validate_actuator(actuator, plant.dt)
    if errors:
        raise ValueError('; '.join(errors))
    dt = plant.dt
    g1, g2 = st.feedback_gains(ctrl)
    xe = st.equilibrium(plant, g1) if xe is None else float(xe)
    ke = plant.d1 + 3.0 * plant.d2 * xe ** 2
    names = ['y', "y'"]
    blocks = []                                   # (first index, A, B, input column)

    def add(prefix, order, cutoff, damping, source):
        A, B = _filter(order, cutoff, damping)
        first = len(names)
        names.extend(f'{prefix}{i}' for i in range(order))
        blocks.append((first, A, B, source))
        return first

    xf = 0
    if sensor.filter_order:
        xf = add('sensor x filter ', sensor.filter_order, sensor.cutoff,
                 sensor.filter_damping, 0)
    Ts = 1.0 / min(sensor.rate, 1.0 / dt) if sensor.rate > 0.0 else dt
    hold = max(Ts - dt, 0.0) / 2.0
    w_state = None
    if sensor.derive_velocity:
        if sensor.derive_cutoff > 0.0:
            w_state = len(names)
            names.append('derived velocity filter')
            # The sensor updates it once per sample from the newest difference,
            # w_k = a w_{k-1} + (1 - a) raw_k, a = exp(-wd Ts): the analog low-pass advanced
            # by half a sample (to first order in wd Ts; 20 deg of phase at the degraded
            # preset's Ts = 1.13 and omega = 0.68).
            vm = [(w_state, 1.0, -Ts / 2.0)]
        else:
            vm = [(xf, 1.0 / Ts, 0.0), (xf, -1.0 / Ts, Ts)]
    elif sensor.filter_order:
        vf = add('sensor v filter ', sensor.filter_order, sensor.cutoff,
                 sensor.filter_damping, 1)
        vm = [(vf, 1.0, 0.0)]
    else:
        vm = [(1, 1.0, 0.0)]
    xm = [(xf, 1.0, 0.0)]
    a_first = None
    if actuator.order:
        Aa, Ba = _filter(actuator.order, actuator.bandwidth, actuator.damping)
        a_first = len(names)
        names.extend(f'actuator filter {i}' for i in range(actuator.order))
    n = len(names)
    A0 = np.zeros((n, n))
    A0[0, 1] = 1.0
    A0[1, 0], A0[1, 1] = -ke, -plant.eta
    for first, A, B, source in blocks:
        k = A.shape[0]
        A0[first:first + k, first:first + k] = A
        A0[first:first + k, source] += B
    delayed = {}

    def put(tau, row, col, value):
        M = delayed.setdefault(tau, np.zeros((n, n)))
        M[row, col] += value

    if w_state is not None:
        wd = sensor.derive_cutoff
        A0[w_state, w_state] = -wd
        A0[w_state, xf] += wd / Ts
        put(Ts, w_state, xf, -wd / Ts)
    sensor_delay = delay_steps(sensor.delay, dt) * dt + hold
    dead = delay_steps(actuator.dead_time, dt) * dt
    shift = sensor_delay + dead
    # The command u(t) = g1 xm(t - tau_d - shift) + g2 vm(t - tau_v - shift) drives the
    # plant's y'' row, or the actuator filter's input.
    if a_first is None:
        targets = [(1, 1.0)]
    else:
        k = actuator.order
        A0[a_first:a_first + k, a_first:a_first + k] = Aa
        A0[1, a_first] += 1.0
        targets = [(a_first + i, b) for i, b in enumerate(Ba) if b != 0.0]
    for gain, tau, terms in ((g1, ctrl.tau_d(plant), xm), (g2, ctrl.tau_v(plant), vm)):
        if gain == 0.0:
            continue
        for col, coef, extra in terms:
            for row, b in targets:
                put(max(tau + shift + extra, 0.0), row, col, gain * coef * b)
    taus = tuple(sorted(delayed))
    system = st.LinearDDE(A0, taus, tuple(delayed[t] for t in taus))
    return ChainLinearisation(system, tuple(names), sensor_delay, dead, hold, Ts, xe)


START_N = 16


def chain_stability(plant, ctrl, sensor=SensorParams(), actuator=ActuatorParams(), count=6,
                    tol=st.DEFAULT_TOL, check=True):
    """
    Return ``(ChainLinearisation, Spectrum)``: rightmost roots of the augmented system.

    Notes
    -----
    The collocation starts at ``N = 16`` and is raised until two resolutions agree (the
    derived velocity's difference term makes the generic root bound, and with it the default
    start, large: ``N`` about 120 for the lab chains, 0.5-1 s instead of 20-50 ms). The
    count of roots right of the axis is then checked by the argument principle
    (:func:`gear_ros.core.stability.argument_count`, which evaluates ``det Delta`` on the
    boundary of the half-disc holding every such root); on a disagreement the roots are
    computed again from the default, conservative start. ``check=False`` skips that (the
    margin scans), and so does a root so near the axis that the contour would need more than
    ``2^14`` points (the collocation's polished roots decide then).

    """
    lin = chain_system(plant, ctrl, sensor, actuator)
    sp = st.rightmost_roots(lin.system, count=count, tol=tol, N=START_N)
    agree = True
    if check:
        try:
            agree = st.argument_count(lin.system, max_points=2 ** 14) == sp.n_unstable
        except ValueError:                    # a root near the axis: the collocation decides
            pass
    if not agree:
        sp = st.rightmost_roots(lin.system, count=count, tol=tol)
    return lin, sp


def _setting(ctrl, name, value):
    if name in ('g1', 'g2'):
        return replace(ctrl, enabled=True, **{name: value})
    return replace(ctrl, **{name: value})


def linear_parts(sensor, actuator):
    """
    Return ``(sensor, actuator)`` with what the analysis leaves out switched off.

    Noise, bias, quantisation, dropout, saturation, slew-rate and stroke limits and the
    Bouc-Wen hysteresis (see the module doc): what is left is exactly the augmented system.
    """
    return (replace(sensor, noise_rms=0.0, resolution=0.0, bias=0.0, bias_walk=0.0,
                    dropout=0.0),
            replace(actuator, u_max=0.0, slew_rate=0.0, bw_alpha=0.0, stroke=0.0,
                    stiffness=0.0))


def abscissa(plant, ctrl, sensor, actuator, tol=1e-9):
    """Return the spectral abscissa with the chains (NaN when there is no equilibrium)."""
    try:
        _, sp = chain_stability(plant, ctrl, sensor, actuator, count=2, tol=tol, check=False)
    except ValueError:
        return math.nan
    return sp.abscissa


def chain_margins(plant, ctrl, sensor=SensorParams(), actuator=ActuatorParams(),
                  names=CHAIN_PARAMETERS, bounds=None, samples=41):
    """
    Nearest stability boundaries along each of ``names`` with the chains (others fixed).

    Returns ``{name: core.stability.Margin}`` (crossing frequencies NaN: not computed).
    Along each parameter the spectral abscissa is sampled on ``samples`` points of
    ``bounds`` (default: g1, g2 in -1..1, delays 0..1 T) outward from the current value; the
    first sign change each side is refined by Brent's method on the abscissa (continuous in
    the parameter). A boundary closer than one sample to another may be missed.
    """
    from scipy.optimize import brentq
    bounds = {'g1': (-1.0, 1.0), 'g2': (-1.0, 1.0), 'tau_d_T': (0.0, 1.0),
              'tau_v_T': (0.0, 1.0), **(bounds or {})}
    g1, g2 = st.feedback_gains(ctrl)
    base = replace(ctrl, g1=g1, g2=g2, enabled=True)
    current = {'g1': g1, 'g2': g2, 'tau_d_T': ctrl.tau_d_T, 'tau_v_T': ctrl.tau_v_T}
    out = {}
    for name in names:
        lo, hi = bounds[name]
        v0 = current[name]

        def f(v, name=name):
            return abscissa(plant, _setting(base, name, v), sensor, actuator)

        a0 = f(v0)
        found = {}
        for side, end in (('below', lo), ('above', hi)):
            found[side] = math.nan
            if (end - v0) * (1 if side == 'above' else -1) <= 0.0:
                continue
            steps = max(2, int(round(samples * abs(end - v0) / (hi - lo))))
            grid = np.linspace(v0, end, steps + 1)
            prev_v, prev_a = v0, a0
            for v in grid[1:]:
                a = f(v)
                if math.isfinite(a) and math.isfinite(prev_a) and (a < 0.0) != (prev_a < 0.0):
                    found[side] = float(brentq(f, prev_v, v, xtol=1e-10))
                    break
                prev_v, prev_a = v, a
        out[name] = st.Margin(name, float(v0), found['below'], found['above'], math.nan,
                              math.nan, (lo, hi))
    return out
