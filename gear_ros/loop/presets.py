"""
Sensor/actuator/load presets in physical units: a realistic lab rig and a degraded one.

Each preset is a dict of physical specs (um, ms, Hz, N); :func:`preset` converts it with the
gear's :class:`~gear_ros.core.units.GearUnits` and :func:`yaml_fragment` writes the ROS
parameter fragment (dimensionless, floats as floats) the config files can merge.

Sources of the lab values (catalogue figures; check the current datasheets before relying on
them):

* Transmission error from two optical angle encoders (Heidenhain RON 886 class: 36 000 lines,
  system accuracy +-1 arcsec), ``TE = rb1 th1 - rb2 th2``; 4096-fold interpolation of the
  0.01 deg signal period gives ~4e-8 rad, i.e. ~3 nm at rb2 = 79.39 mm (resolution 0.005 um),
  interpolation noise ~0.01 um RMS (assumed). Counter card sampling at 50 kHz with a 2nd-order
  10 kHz input filter and one sample of transport delay (assumed DAQ figures). Velocity
  derived from the displacement, low-passed at 5 kHz.
* Piezo stack: PI P-888.91 PICMA (catalogue: 38 um travel, 3600 N blocking force, 100 N/um
  stiffness, 40 kHz resonance); open-loop hysteresis 10-15 % of the travel (PI's figure for
  PICMA stacks) as Bouc-Wen alpha = 0.12 with a ~10 N loop; amplifier: peak current 2 A into
  ~19 uF gives ~1e5 V/s, i.e. ~3e6 N/s force slew at 3600 N / 120 V; small-signal bandwidth
  5 kHz (order 2, assumed); 10 us of DAC/processing dead time (assumed); the controller uses
  at most half the blocking force (1800 N, preloaded stack).
* Load: random torque fluctuation of 5 N RMS at the mesh with 0.5 ms correlation (assumed).
"""
import math

from gear_ros.core.units import DEFAULT_UNITS
from gear_ros.loop.actuator import ActuatorParams
from gear_ros.loop.load import LoadParams
from gear_ros.loop.sensor import SensorParams


def sensor_from_physical(units=DEFAULT_UNITS, *, noise_rms_um=0.0, noise_density_um_rthz=0.0,
                         bias_um=0.0, bias_walk_um_rts=0.0, resolution_um=0.0, rate_hz=0.0,
                         filter_order=0, cutoff_hz=0.0, filter_damping=1.0 / math.sqrt(2.0),
                         delay_ms=0.0, dropout=0.0, derive_velocity=False,
                         derive_cutoff_hz=0.0, v_noise_rms_mm_s=0.0, v_bias_mm_s=0.0,
                         v_resolution_mm_s=0.0):
    """
    Return :class:`gear_ros.loop.sensor.SensorParams` from a spec in physical units.

    Displacements in um (``noise_density_um_rthz`` in um/sqrt(Hz), ``bias_walk_um_rts`` in
    um/sqrt(s)), velocities in mm/s, frequencies and rates in Hz, delays in ms.
    """
    u = units
    v_scale = u.length * u.omega_n * 1e3          # mm/s per dimensionless velocity
    return SensorParams(
        noise_rms=u.from_um(noise_rms_um),
        # sigma^2 = nd^2 fs / 2: physical fs = rate * omega_n, so nd scales by sqrt(omega_n)
        noise_density=u.from_um(noise_density_um_rthz) * math.sqrt(u.omega_n),
        bias=u.from_um(bias_um),
        bias_walk=u.from_um(bias_walk_um_rts) * math.sqrt(u.time),
        resolution=u.from_um(resolution_um), rate=u.rate_from_hz(rate_hz),
        filter_order=int(filter_order), cutoff=u.from_hz(cutoff_hz),
        filter_damping=filter_damping, delay=u.from_ms(delay_ms), dropout=dropout,
        derive_velocity=bool(derive_velocity), derive_cutoff=u.from_hz(derive_cutoff_hz),
        v_noise_rms=v_noise_rms_mm_s / v_scale, v_bias=v_bias_mm_s / v_scale,
        v_resolution=v_resolution_mm_s / v_scale)


def actuator_from_physical(units=DEFAULT_UNITS, *, dead_time_ms=0.0, u_max_n=0.0,
                           slew_n_per_s=0.0, bw_alpha=0.0, bw_beta_per_n=0.0,
                           bw_gamma_per_n=0.0, order=0, bandwidth_hz=0.0,
                           damping=1.0 / math.sqrt(2.0), stroke_um=0.0,
                           stiffness_n_per_um=0.0):
    """
    Return :class:`gear_ros.loop.actuator.ActuatorParams` from a spec in physical units.

    Forces in N, slew in N/s, Bouc-Wen ``beta``/``gamma`` in 1/N, bandwidth in Hz, dead time
    in ms, stroke in um, stiffness in N/um.
    """
    u = units
    k0 = u.force / u.length                        # N/m: the mesh stiffness
    return ActuatorParams(
        dead_time=u.from_ms(dead_time_ms), u_max=u.from_newton(u_max_n),
        slew_rate=slew_n_per_s / u.force * u.time, bw_alpha=bw_alpha,
        bw_beta=bw_beta_per_n * u.force, bw_gamma=bw_gamma_per_n * u.force, order=int(order),
        bandwidth=u.from_hz(bandwidth_hz), damping=damping, stroke=u.from_um(stroke_um),
        stiffness=stiffness_n_per_um * 1e6 / k0)


def load_from_physical(units=DEFAULT_UNITS, *, sigma_n=0.0, tau_c_ms=1.0, kf2=0.0, kf3=0.0):
    """Return :class:`gear_ros.loop.load.LoadParams` from a load RMS in N and tau_c in ms."""
    return LoadParams(sigma=units.from_newton(sigma_n), tau_c=units.from_ms(tau_c_ms), kf2=kf2,
                      kf3=kf3)


LAB_RIG = {
    'sensor': {'noise_rms_um': 0.01, 'resolution_um': 0.005, 'rate_hz': 50e3,
               'filter_order': 2, 'cutoff_hz': 10e3, 'delay_ms': 0.02,
               'derive_velocity': True, 'derive_cutoff_hz': 5e3},
    'actuator': {'dead_time_ms': 0.01, 'u_max_n': 1800.0, 'slew_n_per_s': 3e6,
                 'bw_alpha': 0.12, 'bw_beta_per_n': 0.01, 'bw_gamma_per_n': 0.002,
                 'order': 2, 'bandwidth_hz': 5e3, 'stroke_um': 38.0,
                 'stiffness_n_per_um': 100.0},
    'load': {'sigma_n': 5.0, 'tau_c_ms': 0.5},
}

# Cheaper parts, worse wiring: a 10 kHz sensor with 0.3 um noise, 0.1 um steps, 1 % lost
# samples and a drifting bias; a 1 kHz first-order actuator with 0.1 ms dead time.
DEGRADED = {
    'sensor': {'noise_rms_um': 0.3, 'resolution_um': 0.1, 'bias_um': 0.2,
               'bias_walk_um_rts': 0.5, 'rate_hz': 10e3, 'filter_order': 1, 'cutoff_hz': 2e3,
               'delay_ms': 0.2, 'dropout': 0.01, 'derive_velocity': True,
               'derive_cutoff_hz': 1e3},
    'actuator': {'dead_time_ms': 0.1, 'u_max_n': 200.0, 'slew_n_per_s': 5e5, 'bw_alpha': 0.15,
                 'bw_beta_per_n': 0.01, 'bw_gamma_per_n': 0.002, 'order': 1,
                 'bandwidth_hz': 1e3},
    'load': {'sigma_n': 20.0, 'tau_c_ms': 1.0},
}

PRESETS = {'ideal': {'sensor': {}, 'actuator': {}, 'load': {}}, 'lab': LAB_RIG,
           'degraded': DEGRADED}


def preset(name, units=DEFAULT_UNITS):
    """Return ``(SensorParams, ActuatorParams, LoadParams)`` of preset ``name``."""
    if name not in PRESETS:
        raise ValueError(f'unknown chain preset {name!r} (known: {", ".join(PRESETS)})')
    spec = PRESETS[name]
    return (sensor_from_physical(units, **spec['sensor']),
            actuator_from_physical(units, **spec['actuator']),
            load_from_physical(units, **spec['load']))


def yaml_fragment(name, units=DEFAULT_UNITS, seed=0):
    """
    Return the ROS params YAML of preset ``name`` (``/**: ros__parameters:``), mergeable.

    Parameters are namespaced ``sensor.*``, ``actuator.*``, ``load.*`` plus ``seed``; values
    are dimensionless (floats written as floats), each with its physical spec as a comment.
    """
    from dataclasses import asdict
    spec = PRESETS[name] if name in PRESETS else None
    if spec is None:
        raise ValueError(f'unknown chain preset {name!r} (known: {", ".join(PRESETS)})')
    lines = [f'# Chain preset {name!r} (gear_ros/loop/presets.py: sources there), '
             f'dimensionless; scales: b = {units.length * 1e6:g} um, 1 / omega_n = '
             f'{units.time * 1e6:.4g} us, k0 b = {units.force:g} N.',
             '/**:', '  ros__parameters:', f'    seed: {int(seed)}']
    for pre, params in zip(('sensor', 'actuator', 'load'), preset(name, units)):
        physical = ', '.join(f'{k} = {v}' for k, v in spec[pre].items()) or 'ideal'
        lines.append(f'    # {pre}: {physical}')
        for key, value in asdict(params).items():
            if isinstance(value, bool):
                text = 'true' if value else 'false'
            elif isinstance(value, int):
                text = str(value)
            else:
                text = repr(float(value))
            lines.append(f'    {pre}.{key}: {text}')
    return '\n'.join(lines) + '\n'


CHAIN_GROUPS = (('sensor.', SensorParams), ('actuator.', ActuatorParams), ('load.', LoadParams))


def chain_parameters(sensor, actuator, load, seed=0):
    """Return the flat ROS parameters (``sensor.*``, ``actuator.*``, ``load.*``, ``seed``)."""
    from dataclasses import fields
    out = {'seed': int(seed)}
    for (prefix, _), params in zip(CHAIN_GROUPS, (sensor, actuator, load)):
        out.update({prefix + f.name: getattr(params, f.name) for f in fields(params)})
    return out


def chains_from_parameters(values, dt, kf=0.0, source='parameters'):
    """
    Return validated ``(sensor, actuator, load, seed)`` from flat chain parameters.

    Names outside the chains are ignored (a params file may hold the model too); a bad name
    under a chain's namespace, a bad type or value raises ``ValueError`` naming ``source``.
    """
    from dataclasses import fields
    from gear_ros.loop.actuator import validate_actuator
    from gear_ros.loop.load import validate_load
    from gear_ros.loop.offline import ChainSeed, validate_seed
    from gear_ros.loop.sensor import validate_sensor
    errors, built = [], []
    for prefix, cls in CHAIN_GROUPS:
        names = {f.name: f for f in fields(cls)}
        kw = {}
        for key, value in values.items():
            if not key.startswith(prefix):
                continue
            name = key[len(prefix):]
            f = names.get(name)
            if f is None:
                errors.append(f'unknown parameter {key!r}')
            elif isinstance(f.default, float) and (isinstance(value, bool)
                                                   or not isinstance(value, float)):
                errors.append(f'{key} must be a floating-point value, got {value!r}')
            else:
                kw[name] = value
        built.append(cls(**kw))
    seed = ChainSeed(values.get('seed', 0))
    if not errors:
        sensor, actuator, load = built
        errors = (validate_sensor(sensor, dt) + validate_actuator(actuator, dt)
                  + validate_load(load, kf) + validate_seed(seed))
    if errors:
        raise ValueError(f'{source}: ' + '; '.join(errors))
    return (*built, seed.seed)
