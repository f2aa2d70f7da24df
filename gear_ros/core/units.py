"""
Physical units of the dimensionless gear model, from the study's gear data plus what it lacks.

The study gives teeth ``z1 = 21, z2 = 40``, base radii ``rb1 = 41.68 mm, rb2 = 79.39 mm``, the
mean mesh stiffness ``k0 = 5.5e7 N/m`` and the backlash ``b = 0.03 mm``, but no inertias. With
a face width and a density (solid steel discs of pitch radius ``rb / cos(alpha)``), or the
inertias themselves, the equivalent mass of the pair along the line of action is

    m_e = I1 I2 / (I1 rb2^2 + I2 rb1^2)

and the scales of the dimensionless model are

* length: ``b`` (``x = 1`` is one backlash, 30 um);
* time: ``1 / omega_n``, ``omega_n = sqrt(k0 / m_e)`` (one dimensionless time unit);
* force: ``k0 b`` (the force that deflects the mesh by one backlash);
* velocity ``b omega_n``; frequency: a dimensionless angular frequency ``w`` is
  ``w omega_n / (2 pi)`` Hz (the linear natural frequency is ``sqrt(d1) omega_n``).

Clock. The emulation's sim time is dimensionless: one sim second is one time unit, i.e.
``1 / omega_n`` physical seconds. At ``rate_hz`` steps per wall second with step ``dt`` it runs
``rate_hz * dt`` time units per wall second, i.e. ``rate_hz * dt / omega_n`` physical seconds
per wall second: :meth:`GearUnits.slowdown` times slower than the physical gear (with the
defaults, 20 mm face width, steel, ``omega_n`` ~ 1.1e4 rad/s: ``dt = 0.01`` at 1 kHz is about
1100 times slower than real time).
"""
from dataclasses import dataclass, replace
import math

from gear_ros.core.params import check_fields, param

STEEL_DENSITY = 7850.0            # kg/m^3 (structural steel, EN 10025 nominal)
PRESSURE_ANGLE_DEG = 20.0         # standard involute pressure angle (ISO 53)


@dataclass(frozen=True)
class GearData:
    """
    The physical gear pair: the study's data and the assumptions it lacks (face width, density).

    ``I1``/``I2`` > 0 override the inertias computed from the discs.
    """

    z1: int = param(21, 'Pinion teeth (study)', 'teeth', (1, 1000))
    z2: int = param(40, 'Gear teeth (study)', 'teeth', (1, 1000))
    rb1: float = param(41.68e-3, 'Pinion base circle radius (study)', 'm', (1e-4, 10.0))
    rb2: float = param(79.39e-3, 'Gear base circle radius (study)', 'm', (1e-4, 10.0))
    k0: float = param(5.5e7, 'Mean mesh stiffness (study)', 'N/m', (1.0, 1e12))
    backlash: float = param(0.03e-3, 'Backlash b (study): the length scale', 'm', (1e-9, 1.0))
    face_width: float = param(20e-3, 'Face width (assumed: the study gives none)', 'm',
                              (1e-4, 10.0))
    density: float = param(STEEL_DENSITY, 'Density of both wheels (assumed steel)', 'kg/m^3',
                           (1.0, 1e5))
    pressure_angle_deg: float = param(PRESSURE_ANGLE_DEG, 'Pressure angle (pitch = rb / cos)',
                                      'deg', (5.0, 45.0))
    I1: float = param(0.0, 'Pinion inertia (0 = solid disc from face width and density)',
                      'kg m^2', (0.0, 1e6))
    I2: float = param(0.0, 'Gear inertia (0 = solid disc from face width and density)', 'kg m^2',
                      (0.0, 1e6))


def validate_gear(g):
    """Return every problem with ``g`` in words; empty means valid."""
    return check_fields(g)


def disc_inertia(radius, face_width, density):
    """Return the polar inertia ``pi rho w r^4 / 2`` of a solid disc [kg m^2]."""
    return 0.5 * math.pi * density * face_width * radius ** 4


@dataclass(frozen=True)
class GearUnits:
    """
    Scales between the dimensionless model and SI units (see the module doc).

    Build with :meth:`from_gear`. ``length`` [m], ``time`` [s], ``force`` [N], ``omega_n``
    [rad/s], ``m_e`` [kg], ``I1``/``I2`` [kg m^2].
    """

    length: float
    time: float
    force: float
    omega_n: float
    m_e: float
    I1: float
    I2: float

    @classmethod
    def from_options(cls, units=False, face_width_mm=None):
        """
        Return the scales the ``--units`` / ``--face-width-mm MM`` options ask for, or None.

        A face width implies units; a bad one raises ValueError naming the option.
        """
        if not (units or face_width_mm is not None):
            return None
        try:
            return cls.from_gear() if face_width_mm is None else cls.from_gear(
                face_width=face_width_mm * 1e-3)
        except ValueError as exc:
            raise ValueError(f'--face-width-mm {face_width_mm:g}: {exc}') from None

    @classmethod
    def from_gear(cls, gear=GearData(), **updates):
        """Return the scales of ``gear`` (``updates``: fields of :class:`GearData` to change)."""
        gear = replace(gear, **updates)
        errors = validate_gear(gear)
        if errors:
            raise ValueError('; '.join(errors))
        cos_a = math.cos(math.radians(gear.pressure_angle_deg))
        i1 = gear.I1 or disc_inertia(gear.rb1 / cos_a, gear.face_width, gear.density)
        i2 = gear.I2 or disc_inertia(gear.rb2 / cos_a, gear.face_width, gear.density)
        m_e = i1 * i2 / (i1 * gear.rb2 ** 2 + i2 * gear.rb1 ** 2)
        omega_n = math.sqrt(gear.k0 / m_e)
        return cls(length=gear.backlash, time=1.0 / omega_n, force=gear.k0 * gear.backlash,
                   omega_n=omega_n, m_e=m_e, I1=i1, I2=i2)

    # dimensionless -> physical
    def um(self, x):
        """Displacement in micrometres."""
        return x * self.length * 1e6

    def ms(self, t):
        """Time in milliseconds."""
        return t * self.time * 1e3

    def hz(self, w):
        """Frequency in Hz of a dimensionless angular frequency ``w``."""
        return w * self.omega_n / (2.0 * math.pi)

    def newton(self, u):
        """Force in newtons."""
        return u * self.force

    def mm_per_s(self, v):
        """Velocity in mm/s."""
        return v * self.length * self.omega_n * 1e3

    # physical -> dimensionless
    def from_um(self, um):
        """Return a displacement given in micrometres."""
        return um * 1e-6 / self.length

    def from_ms(self, ms):
        """Return a time given in milliseconds."""
        return ms * 1e-3 / self.time

    def from_hz(self, hz):
        """Return the dimensionless angular frequency of ``hz`` (for cutoffs, bandwidths)."""
        return 2.0 * math.pi * hz / self.omega_n

    def rate_from_hz(self, hz):
        """Return a sample rate given in Hz, in samples per time unit."""
        return hz / self.omega_n

    def from_newton(self, n):
        """Return a force given in newtons."""
        return n / self.force

    def slowdown(self, rate_hz, dt):
        """Return how many times slower than the physical gear the emulation runs."""
        return self.omega_n / (rate_hz * dt)

    def physical_seconds_per_wall_second(self, rate_hz, dt):
        """Return the physical time the emulation covers per wall second."""
        return rate_hz * dt / self.omega_n

    def summary(self):
        """Return the scales as a dict of SI values (JSON-ready)."""
        return {'length_m': self.length, 'time_s': self.time, 'force_N': self.force,
                'omega_n_rad_s': self.omega_n, 'f_n_Hz': self.omega_n / (2.0 * math.pi),
                'm_e_kg': self.m_e, 'I1_kg_m2': self.I1, 'I2_kg_m2': self.I2}


DEFAULT_UNITS = GearUnits.from_gear()
