"""
Independent reference solutions for the numerics-core tests and benchmarks (test-only).

Nothing here calls the core's integrator kernels: the references are jitcdde (adaptive
Bogacki-Shampine with its own Hermite past, compiled C), a plain-Python RK4 sampled loop around
``gear_ros.core.DelayBuffer`` (what the controller node runs), exact linear frequency responses,
and small helpers (observed order, consistent initial state).
"""
import math
from pathlib import Path
import shutil

from gear_ros.core import DelayBuffer, with_updates
import numpy as np
from scipy.optimize import brentq

# jitcdde control parameters, in order (one compiled module serves every parameter set).
PAR_NAMES = ('d1', 'd2', 'eta', 'f0', 'f', 'kf', 'w', 'phi', 'g1', 'g2', 'tau_d', 'tau_v')
MODULE_NAME = 'gear_ref_dde'
_BUILT = []            # modules compiled by this process (a name compiles once per process)


def observed_orders(errors):
    """Return ``log2(e_k / e_k+1)`` for errors at step sizes halved each time."""
    e = np.asarray(errors, dtype=float)
    return np.log2(e[:-1] / e[1:])


def gains(ctrl):
    """Return ``(g1, g2)`` as applied (zero when the controller is disabled)."""
    return (ctrl.g1, ctrl.g2) if ctrl.enabled else (0.0, 0.0)


def consistent_x0(plant, ctrl):
    """
    Constant history state ``x0`` (``x' = 0``) with ``x''(0+) = 0``.

    With it, x, x', x'' and x''' of the solution are continuous at t = 0 (the forcing phase
    is 0 there, so its slope is zero too): the first derivative jump is in x'''', and its
    propagations through the delays do not limit a 4th-order method.
    """
    g1, _ = gains(ctrl)

    def rhs(x):
        return (1.0 + plant.kf) * (plant.d1 * x + plant.d2 * x ** 3) - g1 * x - plant.f0 - plant.f

    return brentq(rhs, -20.0, 20.0, xtol=1e-15)


def linear_amplitude(plant, ctrl, omega):
    """
    Exact steady amplitude of the linear delayed oscillator (d2 = kf = 0).

    ``|f| / |-w^2 + i eta w + d1 - g1 e^{-i w tau_d} - i w g2 e^{-i w tau_v}|``.
    """
    g1, g2 = gains(ctrl)
    w = np.asarray(omega, dtype=float)
    tau_d, tau_v = ctrl.tau_d(plant), ctrl.tau_v(plant)
    den = (-w ** 2 + 1j * plant.eta * w + plant.d1 - g1 * np.exp(-1j * w * tau_d)
           - 1j * w * g2 * np.exp(-1j * w * tau_v))
    return abs(plant.f) / np.abs(den)


def linear_mean(plant, ctrl):
    """Steady mean of the linear delayed oscillator: ``f0 / (d1 - g1)``."""
    return plant.f0 / (plant.d1 - gains(ctrl)[0])


def sampled_loop(plant, ctrl, n_steps, x0=None, stepper=None):
    """
    Run the sampled (zero-order hold) control loop in plain Python.

    Each step: look the delayed state up in a :class:`DelayBuffer` of the measured samples,
    compute ``u = g1 x(t - tau_d) + g2 x'(t - tau_v)`` once, then take one classical RK4 step
    of the plant with ``u`` held; push the new sample. With ``stepper`` (a
    ``DDEStepper(control='sampled')``) the plant step is ``stepper.step(u)`` instead of the
    local RK4: the plant-node / controller-node split. Returns ``(t, x, v, u)`` arrays.
    """
    h = plant.dt
    w = plant.omega
    x = plant.static_x if x0 is None else float(x0)
    v = 0.0
    buf = DelayBuffer.for_delay(ctrl.max_delay_T * plant.period, h, 0.0, x, v)
    tau_d, tau_v = ctrl.tau_d(plant), ctrl.tau_v(plant)

    def accel(t, xx, vv, u):
        c = math.cos(w * t)
        g = plant.d1 * xx + plant.d2 * xx ** 3
        return plant.f0 + plant.f * c + u - plant.eta * vv - (1.0 + plant.kf * c) * g

    xs, vs, us = [x], [v], []
    for k in range(n_steps):
        t = k * h
        xd = buf.lookup(t - tau_d)[0] if tau_d > 0.0 else x
        vd = buf.lookup(t - tau_v)[1] if tau_v > 0.0 else v
        u = ctrl.feedback(xd, vd)
        if stepper is not None:
            x, v = stepper.step(u)
        else:
            k1x, k1v = v, accel(t, x, v, u)
            k2x, k2v = v + 0.5 * h * k1v, accel(t + 0.5 * h, x + 0.5 * h * k1x,
                                                v + 0.5 * h * k1v, u)
            k3x, k3v = v + 0.5 * h * k2v, accel(t + 0.5 * h, x + 0.5 * h * k2x,
                                                v + 0.5 * h * k2v, u)
            k4x, k4v = v + h * k3v, accel(t + h, x + h * k3x, v + h * k3v, u)
            x = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            v = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        buf.push((k + 1) * h, x, v)
        xs.append(x)
        vs.append(v)
        us.append(u)
    return np.arange(n_steps + 1) * h, np.array(xs), np.array(vs), np.array(us)


def build_jitcdde(directory):
    """
    Compile the gear DDE with jitcdde once per process; return the module file path.

    The first call compiles into ``directory``; later calls return that file while it exists.

    Every model quantity is a control parameter (delays included), so one module serves all
    parameter sets; the numeric delays are handed to each integrator for
    ``step_on_discontinuities``.
    """
    for built in _BUILT:
        if built.is_file():
            return built
    name = f'{MODULE_NAME}{len(_BUILT)}'
    target = Path(directory) / f'{name}.so'
    from jitcdde import jitcdde, t, y
    from jitcxde_common.modules import get_module_path
    import symengine
    d1, d2, eta, f0, f, kf, w, phi, g1, g2, tau_d, tau_v = symbols = symengine.symbols(
        PAR_NAMES)
    c = symengine.cos(w * t + phi)
    rhs = [y(1),
           -eta * y(1) - (1 + kf * c) * (d1 * y(0) + d2 * y(0) ** 3) + f0 + f * c
           + g1 * y(0, t - tau_d) + g2 * y(1, t - tau_v)]
    dde = jitcdde(rhs, control_pars=symbols, delays=[1.0, 1.0], max_delay=1.0, verbose=False)
    # simplify=False: symengine's simplify needs sympy, which is not installed.
    dde.compile_C(simplify=False, modulename=name)
    # save_compiled() would recompile with simplify on: copy the built module instead.
    shutil.copy(get_module_path(name, dde._tmpfile()), target)
    _BUILT.append(target)
    return target


class JitcddeReference:
    """
    Integrate the gear DDE with jitcdde from the constant history ``(x0, 0)`` at t = 0.

    Parameters
    ----------
    module : path
        From :func:`build_jitcdde`.
    plant, ctrl : PlantParams, ControllerParams
        Saturation is not supported (``u_max`` must be 0).
    rtol, atol : float
        jitcdde's error tolerances.
    x0 : float, optional
        Constant history; default the static equilibrium.

    """

    def __init__(self, module, plant, ctrl, rtol=1e-10, atol=1e-10, x0=None, propagations=3):
        from jitcdde import jitcdde
        import symengine
        if ctrl.u_max > 0.0 and ctrl.enabled:
            raise ValueError('the jitcdde reference has no saturation')
        self.plant, self.ctrl = plant, ctrl
        g1, g2 = gains(ctrl)
        self.tau = (ctrl.tau_d(plant), ctrl.tau_v(plant))
        max_delay = max(self.tau + (plant.dt,))
        self.dde = jitcdde(n=2, module_location=str(module),
                           control_pars=symengine.symbols(PAR_NAMES),
                           delays=list(self.tau), max_delay=max_delay, verbose=False)
        x0 = plant.static_x if x0 is None else float(x0)
        self.dde.constant_past([x0, 0.0], time=0.0)
        self._pars = {'d1': plant.d1, 'd2': plant.d2, 'eta': plant.eta, 'f0': plant.f0,
                      'f': plant.f, 'kf': plant.kf, 'w': plant.omega, 'phi': 0.0, 'g1': g1,
                      'g2': g2, 'tau_d': self.tau[0], 'tau_v': self.tau[1]}
        self.dde.set_parameters([self._pars[n] for n in PAR_NAMES])
        self.dde.set_integration_parameters(rtol=rtol, atol=atol, first_step=plant.dt,
                                            max_step=1.0)
        self.dde.step_on_discontinuities(propagations=propagations)

    @property
    def t(self):
        """Return the integrator time (after the discontinuity handling at the start)."""
        return self.dde.t

    def states(self, times):
        """Return ``(x, v)`` arrays at increasing ``times`` (all >= :attr:`t`)."""
        out = np.array([self.dde.integrate(float(tq)) for tq in times])
        return out[:, 0], out[:, 1]

    def set_omega(self, omega):
        """Change the forcing frequency keeping the forcing phase continuous at :attr:`t`."""
        t_now = self.dde.t
        p = self._pars
        p['phi'] = math.fmod(p['phi'] + (p['w'] - omega) * t_now, 2.0 * math.pi)
        p['w'] = omega
        # set_parameters() flags the past as unhandled; the solution stays smooth here
        # (no derivative jump: only the parameters change, and the forcing stays continuous
        # in value; its slope changes by (w_old - w_new) f sin(.), a small kink we accept as
        # an ordinary continuation would).
        self.dde.set_parameters([p[n] for n in PAR_NAMES])
        self.dde.initial_discontinuities_handled = True


def jitcdde_steady(ref, min_periods=20, max_periods=600, tol=1e-5, settle=4,
                   samples_per_period=200):
    """
    Whole forcing periods with jitcdde until ``settle`` per-period amplitudes agree to ``tol``.

    The same criterion as ``gear_ros.core.sweep`` (max and min of x per period, here from
    ``samples_per_period`` samples refined by a parabola through the extreme sample and its
    neighbours). Returns ``(amplitude, mean, periods)``.
    """
    period = 2.0 * math.pi / ref._pars['w']
    t0 = ref.t
    his, los = [], []
    for p in range(max_periods):
        ts = t0 + period * (p + np.arange(1, samples_per_period + 1) / samples_per_period)
        x, _ = ref.states(ts)
        his.append(_parabolic_extreme(x, np.argmax(x)))
        los.append(_parabolic_extreme(x, np.argmin(x)))
        n = len(his)
        if n >= max(min_periods, settle + 1):
            amps = 0.5 * (np.array(his[-settle - 1:]) - np.array(los[-settle - 1:]))
            if np.all(np.abs(np.diff(amps)) <= max(abs(amps[-1]), 1e-6) * tol):
                break
    hi, lo = max(his[-settle:]), min(los[-settle:])
    return 0.5 * (hi - lo), 0.5 * (hi + lo), len(his)


def jitcdde_sweep(module, plant, ctrl, sigma, direction, rtol, **steady):
    """
    Do ``frequency_sweep``'s work with jitcdde: one reference, each point continuing the last.

    Returns arrays ``(amplitude, mean)`` indexed like ``sigma``.
    """
    amp, mean = np.full(len(sigma), np.nan), np.full(len(sigma), np.nan)
    order = range(len(sigma)) if direction == 'up' else reversed(range(len(sigma)))
    ref = None
    for i in order:
        p = with_updates(plant, sigma=float(sigma[i]))
        if ref is None:
            ref = JitcddeReference(module, p, ctrl, rtol=rtol, atol=rtol)
        else:
            ref.set_omega(p.omega)
        amp[i], mean[i], _ = jitcdde_steady(ref, **steady)
    return amp, mean


def _parabolic_extreme(x, i):
    if i == 0 or i == len(x) - 1:
        return float(x[i])
    a, b, c = x[i - 1], x[i], x[i + 1]
    den = a - 2.0 * b + c
    return float(b - 0.125 * (c - a) ** 2 / den) if den != 0.0 else float(b)
