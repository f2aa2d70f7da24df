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


def _p(default, doc, unit=DIMENSIONLESS, bounds=None, read_only=False):
    return field(default=default, metadata={
        'doc': doc, 'unit': unit, 'bounds': bounds, 'read_only': read_only})


@dataclass(frozen=True)
class PlantParams:
    """
    Mathieu-Duffing gear mesh with cubic backlash, study baseline values.

    Notes
    -----
    ``x'' + eta x' + (1 + kf cos(w t)) (d1 x + d2 x^3) = f0 + f cos(w t) + u``,
    ``w = sqrt(d1) + sigma``. ``eta = 2 xi`` with the study's damping ratio ``xi = 0.08``.

    """

    d1: float = _p(0.463, 'Linear coefficient of the cubic backlash fit g(x)', bounds=(1e-3, 10.0))
    d2: float = _p(0.01604, 'Cubic coefficient of the backlash fit g(x)', bounds=(-1.0, 1.0))
    eta: float = _p(0.16, 'Viscous damping coefficient (2 * damping ratio xi)', bounds=(0.0, 5.0))
    f0: float = _p(0.215, 'Static load', bounds=(-5.0, 5.0))
    f: float = _p(0.2, 'Dynamic load amplitude', bounds=(0.0, 5.0))
    kf: float = _p(0.2, 'Mesh stiffness fluctuation amplitude', bounds=(0.0, 0.99))
    sigma: float = _p(0.0, 'Detuning: forcing frequency w = sqrt(d1) + sigma',
                      unit='rad per unit time', bounds=(-0.6, 0.6))
    dt: float = _p(0.01, 'Integration step', unit=TIME, bounds=(1e-4, 0.1), read_only=True)
    x_limit: float = _p(1e3, 'Divergence bound on |x| (integration stops beyond it)',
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

    g1: float = _p(0.1, 'Displacement feedback gain', bounds=(-2.0, 2.0))
    g2: float = _p(0.1, 'Velocity feedback gain', bounds=(-2.0, 2.0))
    tau_d_T: float = _p(1.0 / 9.0, 'Displacement feedback delay tau_d', unit=PERIOD,
                        bounds=(0.0, 4.0))
    tau_v_T: float = _p(1.0 / 9.0, 'Velocity feedback delay tau_v', unit=PERIOD,
                        bounds=(0.0, 4.0))
    u_max: float = _p(0.0, 'Saturation |u| <= u_max (0 = no saturation)', bounds=(0.0, 100.0))
    enabled: bool = _p(True, 'Feedback on (false: u = 0, open loop)')
    max_delay_T: float = _p(1.0, 'History length: upper bound of both delays', unit=PERIOD,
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


def static_equilibrium(d1, d2, f0):
    """Return the real root of ``d1 x + d2 x^3 = f0`` nearest the linear estimate ``f0 / d1``."""
    import numpy as np
    roots = np.roots([d2, 0.0, d1, -f0]) if d2 != 0.0 else np.array([f0 / d1])
    real = roots[np.abs(roots.imag) < 1e-9].real
    return float(real[np.argmin(np.abs(real - f0 / d1))])


def field_info(cls):
    """Return ``{name: metadata dict + 'default' + 'type'}`` for a params dataclass."""
    return {f.name: dict(f.metadata, default=f.default, type=type(f.default)) for f in fields(cls)}


def _check_fields(params):
    errors = []
    for f in fields(params):
        value = getattr(params, f.name)
        kind = type(f.default)
        if kind is bool:
            if not isinstance(value, bool):
                errors.append(f'{f.name} must be true or false, got {value!r}')
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            errors.append(f'{f.name} must be a number, got {value!r}')
            continue
        if not math.isfinite(value):
            errors.append(f'{f.name} must be finite, got {value!r}')
            continue
        lo, hi = f.metadata['bounds'] or (-math.inf, math.inf)
        if not lo <= value <= hi:
            errors.append(f'{f.name}={value!r} is outside [{lo:g}, {hi:g}] ({f.metadata["unit"]})')
    return errors


def validate_plant(p):
    """Return every problem with ``p`` in words; an empty list means valid."""
    errors = _check_fields(p)
    if errors:
        return errors
    if p.omega <= 0.0:
        errors.append(f'sigma={p.sigma:g} makes the forcing frequency w = sqrt(d1) + sigma <= 0')
    if p.dt > p.period / 20.0:
        errors.append(f'dt={p.dt:g} is coarser than T/20 = {p.period / 20.0:g}')
    return errors


def validate_controller(c, plant=PlantParams()):
    """Return every problem with ``c`` (against ``plant``) in words; empty means valid."""
    errors = _check_fields(c)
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
