"""
Parameters of the gear plant and of the delayed-feedback controller (ROS-free).

One frozen dataclass per concern. Every field carries its unit, a description, its valid range
and whether it may change at run time; the same metadata feeds the ROS parameter descriptors,
the YAML scenario files and the docs. Time is the study's dimensionless time: ``T`` below is
the natural period ``2 pi / sqrt(d1)`` (about 9.2341), and delays are given in units of ``T``
(``tau_d_T = 0.25`` is the study's ``T/4``).
"""
from dataclasses import dataclass, field, fields, replace
import math

# Units used in the metadata.
DIMENSIONLESS = '1'
TIME = 'dimensionless time (1 = 1 s of sim time)'
PERIOD = 'natural periods T'


def param(default, doc, unit=None, bounds=None, read_only=False, choices=None):
    """
    Return a dataclass field carrying its parameter metadata (the one field helper).

    ``unit`` defaults to dimensionless for numbers and to none for flags and words;
    ``bounds`` is an inclusive ``(lo, hi)``; ``choices`` lists the allowed words;
    ``read_only`` means settable at start only. ROS descriptors, params files, the CLI and the
    docs all read this metadata.
    """
    if unit is None:
        unit = '' if isinstance(default, (bool, str)) else DIMENSIONLESS
    return field(default=default, metadata={
        'doc': doc, 'unit': unit, 'bounds': bounds, 'read_only': read_only,
        'choices': tuple(choices) if choices else None})


@dataclass(frozen=True)
class PlantParams:
    """
    Mathieu-Duffing gear mesh with cubic backlash, study baseline values.

    Notes
    -----
    ``x'' + eta x' + (1 + kf cos(w t)) (d1 x + d2 x^3) = f0 + f cos(w t) + u``,
    ``w = sqrt(d1) + sigma``. ``eta = 2 xi`` with the study's damping ratio ``xi = 0.08``.

    """

    d1: float = param(0.463, 'Linear coefficient of the cubic backlash fit g(x)',
                      bounds=(1e-3, 10.0))
    d2: float = param(0.01604, 'Cubic coefficient of the backlash fit g(x)', bounds=(-1.0, 1.0))
    eta: float = param(0.16, 'Viscous damping coefficient (2 * damping ratio xi)',
                       bounds=(0.0, 5.0))
    f0: float = param(0.215, 'Static load', bounds=(-5.0, 5.0))
    f: float = param(0.2, 'Dynamic load amplitude', bounds=(0.0, 5.0))
    kf: float = param(0.2, 'Mesh stiffness fluctuation amplitude', bounds=(0.0, 0.99))
    sigma: float = param(0.0, 'Detuning: forcing frequency w = sqrt(d1) + sigma',
                         unit='rad per unit time', bounds=(-0.6, 0.6))
    dt: float = param(0.01, 'Integration step', unit=TIME, bounds=(1e-4, 0.1), read_only=True)
    x_limit: float = param(1e3, 'Divergence bound on |x| (integration stops beyond it)',
                           bounds=(1.0, 1e12))

    @property
    def omega0(self):
        """Natural frequency ``sqrt(d1)``."""
        return math.sqrt(self.d1)

    @property
    def period(self):
        """Natural period ``T = 2 pi / sqrt(d1)``."""
        return 2.0 * math.pi / self.omega0

    @property
    def omega(self):
        """Return the forcing (and mesh stiffness) frequency ``sqrt(d1) + sigma``."""
        return self.omega0 + self.sigma

    @property
    def forcing_period(self):
        """Return the forcing period ``2 pi / omega``."""
        return 2.0 * math.pi / self.omega

    @property
    def static_x(self):
        """Return the static equilibrium ``x_s`` with ``g(x_s) = f0`` (the real root)."""
        return static_equilibrium(self.d1, self.d2, self.f0)


@dataclass(frozen=True)
class ControllerParams:
    """Time-delay feedback ``u(t) = g1 x(t - tau_d) + g2 x'(t - tau_v)``, optionally saturated."""

    g1: float = param(0.1, 'Displacement feedback gain', bounds=(-2.0, 2.0))
    g2: float = param(0.1, 'Velocity feedback gain', bounds=(-2.0, 2.0))
    tau_d_T: float = param(1.0 / 9.0, 'Displacement feedback delay tau_d', unit=PERIOD,
                           bounds=(0.0, 4.0))
    tau_v_T: float = param(1.0 / 9.0, 'Velocity feedback delay tau_v', unit=PERIOD,
                           bounds=(0.0, 4.0))
    u_max: float = param(0.0, 'Saturation |u| <= u_max (0 = no saturation)', bounds=(0.0, 100.0))
    enabled: bool = param(True, 'Feedback on (false: u = 0, open loop)')
    max_delay_T: float = param(1.0, 'History length: upper bound of both delays', unit=PERIOD,
                               bounds=(0.01, 4.0), read_only=True)

    def tau_d(self, plant):
        """Displacement delay in time units."""
        return self.tau_d_T * plant.period

    def tau_v(self, plant):
        """Velocity delay in time units."""
        return self.tau_v_T * plant.period

    def feedback(self, x_delayed, v_delayed):
        """Return the control force from the delayed displacement and velocity."""
        if not self.enabled:
            return 0.0
        u = self.g1 * x_delayed + self.g2 * v_delayed
        if self.u_max > 0.0:
            u = min(max(u, -self.u_max), self.u_max)
        return u


NO_CONTROL = ControllerParams(g1=0.0, g2=0.0, enabled=False)

# ---- the loop: how the plant paces steps and how far ahead the controller computes ----
WALL = 's of wall-clock time'
AUTO = -1.0
PLANT_MODES = ('realtime', 'lockstep', 'fast')
LOOP_HISTORY = 4000       # samples each loop topic keeps (the QoS depth of the loop topics)
MAX_LOOKAHEAD_STEPS = LOOP_HISTORY - 2   # forces for k .. k + n go out at once: all must fit
MIN_LAG_S = 0.001         # max_lag: smallest value other than auto
RESYNC_S = 1.0            # max_lag auto with no command held: resynchronise after this


@dataclass(frozen=True)
class PlantTiming:
    """How the plant paces its steps and treats commands (the numerics do not see these)."""

    mode: str = param('realtime', 'Pacing: realtime (rate_hz steps per wall second), lockstep '
                      '(wait for each command), fast (no pacing, no waiting)',
                      choices=PLANT_MODES, read_only=True)
    rate_hz: float = param(1000.0, 'Steps per wall-clock second in realtime mode', 'Hz',
                           (1.0, 20000.0))
    command_timeout: float = param(0.5, 'No command for this long: apply zero force until '
                                   'commands return (realtime and fast modes)', WALL,
                                   (0.001, 3600.0))
    publish_clock: bool = param(True, 'Publish /clock (sim time) with every state')
    wait_for_controller: float = param(
        5.0, 'Realtime and fast modes: at start and after a reset, re-send the first state and '
        'wait up to this long for its force (and wait_for_subscribers) before the clock '
        'starts (0: start at once; lockstep: the wait for subscribers only)', WALL,
        (0.0, 3600.0))
    max_lag: float = param(
        AUTO, 'Realtime: a step starting further than this behind its deadline (a stall) '
        'restarts the schedule from now (sim time pauses; counted as an overrun) instead of '
        'racing through the missed steps; -1 = auto: half the lead of the commands held '
        f'without a gap ({RESYNC_S:g} s while none is)', WALL, (AUTO, 10.0))
    wait_for_subscribers: int = param(
        1, '/gear/state subscriptions (controller, recorder, ...) to wait for before the '
        'first step, so that they see the run from t = 0 (at most wait_for_controller s)',
        bounds=(0, 1000))


@dataclass(frozen=True)
class ControllerTiming:
    """How far ahead of its step the controller computes each force."""

    lookahead: float = param(
        AUTO, 'Compute each force this long before its step (slack for the round trip; '
        'rounded down to whole steps; at most min(tau_d, tau_v) and '
        f'{MAX_LOOKAHEAD_STEPS} steps); -1 = auto: min(tau_d, tau_v, '
        f'{MAX_LOOKAHEAD_STEPS} steps)', TIME, (AUTO, 100.0))


def validate_timing(timing):
    """Return every problem with ``PlantTiming`` ``timing`` in words; empty means valid."""
    errors = check_fields(timing)
    if not errors and timing.max_lag != AUTO and not timing.max_lag >= MIN_LAG_S:
        errors.append(f'max_lag={timing.max_lag:g} must be >= {MIN_LAG_S:g} s (or -1 for auto)')
    return errors


def lookahead_time(plant, ctrl, timing):
    """Return the lookahead in time units that ``ControllerTiming`` ``timing`` asks for."""
    min_tau = min(ctrl.tau_d(plant), ctrl.tau_v(plant))
    la = timing.lookahead
    return min(min_tau, MAX_LOOKAHEAD_STEPS * plant.dt) if la == AUTO else la


def lookahead_steps(plant, ctrl, timing):
    """Return the lookahead in whole steps (never past the shorter delay, even by rounding)."""
    n = int(math.floor(lookahead_time(plant, ctrl, timing) / plant.dt + 1e-9))
    return min(n, int(math.floor(min(ctrl.tau_d(plant), ctrl.tau_v(plant)) / plant.dt)))


def validate_controller_timing(timing, plant, ctrl):
    """Return every problem with ``ControllerTiming`` ``timing`` for this plant and control."""
    errors = check_fields(timing)
    if errors:
        return errors
    la = timing.lookahead
    min_tau = min(ctrl.tau_d(plant), ctrl.tau_v(plant))
    if la != AUTO and la < 0.0:
        errors.append(f'lookahead={la:g} must be >= 0 (or -1 for auto)')
    elif la != AUTO and la > min_tau * (1.0 + 1e-12):
        errors.append(f'lookahead={la:g} exceeds min(tau_d, tau_v) = {min_tau:g} (time units): '
                      'a force would need a state from its future')
    elif lookahead_steps(plant, ctrl, timing) > MAX_LOOKAHEAD_STEPS:
        errors.append(f'lookahead={la:g} is {lookahead_steps(plant, ctrl, timing)} steps, more '
                      f'than the {MAX_LOOKAHEAD_STEPS} forces the loop topics hold '
                      f'(history {LOOP_HISTORY})')
    return errors


def static_equilibrium(d1, d2, f0):
    """Return the real root of ``d1 x + d2 x^3 = f0`` nearest the linear estimate ``f0 / d1``."""
    import numpy as np
    roots = np.roots([d2, 0.0, d1, -f0]) if d2 != 0.0 else np.array([f0 / d1])
    real = roots[np.abs(roots.imag) < 1e-9].real
    return float(real[np.argmin(np.abs(real - f0 / d1))])


def field_info(cls):
    """Return ``{name: metadata dict + 'default' + 'type'}`` for a params dataclass."""
    return {f.name: dict(f.metadata, default=f.default, type=type(f.default)) for f in fields(cls)}


def check_fields(params):
    """
    Return the problems with the types, finiteness, bounds and choices of ``params``.

    The one field checker: every params dataclass (model, controller, loop timing) goes
    through it; cross-field rules live in the ``validate_*`` functions.
    """
    errors = []
    for f in fields(params):
        value = getattr(params, f.name)
        kind = type(f.default)
        choices = f.metadata.get('choices')
        if kind is bool or kind is str:
            if not isinstance(value, kind):
                errors.append(f'{f.name} must be {"true or false" if kind is bool else "a word"}'
                              f', got {value!r}')
            elif choices and value not in choices:
                errors.append(f'{f.name}={value!r} is not one of {", ".join(choices)}')
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            errors.append(f'{f.name} must be a number, got {value!r}')
            continue
        if kind is int and not isinstance(value, int):
            errors.append(f'{f.name} must be an integer, got {value!r}')
            continue
        if not math.isfinite(value):
            errors.append(f'{f.name} must be finite, got {value!r}')
            continue
        lo, hi = f.metadata['bounds'] or (-math.inf, math.inf)
        if not lo <= value <= hi:
            unit = f' ({f.metadata["unit"]})' if f.metadata['unit'] else ''
            errors.append(f'{f.name}={value!r} is outside [{lo:g}, {hi:g}]{unit}')
    return errors


def validate_plant(p):
    """Return every problem with ``p`` in words; an empty list means valid."""
    errors = check_fields(p)
    if errors:
        return errors
    if p.omega <= 0.0:
        errors.append(f'sigma={p.sigma:g} makes the forcing frequency w = sqrt(d1) + sigma <= 0')
    if p.dt > p.period / 20.0:
        errors.append(f'dt={p.dt:g} is coarser than T/20 = {p.period / 20.0:g}')
    return errors


def validate_controller(c, plant=PlantParams()):
    """Return every problem with ``c`` (against ``plant``) in words; empty means valid."""
    errors = check_fields(c)
    if errors:
        return errors
    for name in ('tau_d_T', 'tau_v_T'):
        tau_T = getattr(c, name)
        if tau_T > c.max_delay_T:
            errors.append(f'{name}={tau_T:g} T exceeds the history length max_delay_T='
                          f'{c.max_delay_T:g} T')
        if 0.0 < tau_T * plant.period < plant.dt:
            errors.append(f'{name}={tau_T:g} T is shorter than one step dt={plant.dt:g} '
                          '(use 0 for no delay)')
    return errors


def with_updates(params, **updates):
    """Return ``params`` with ``updates`` applied (unknown names raise ``ValueError``)."""
    names = {f.name for f in fields(params)}
    unknown = sorted(set(updates) - names)
    if unknown:
        raise ValueError(f'unknown parameter(s) {", ".join(unknown)} for {type(params).__name__}')
    return replace(params, **updates)
