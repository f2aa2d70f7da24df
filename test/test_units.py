"""Physical units: scales from the study's gear data, conversions both ways, the clock."""
import math

from gear_ros.core.units import DEFAULT_UNITS, disc_inertia, GearData, GearUnits
from gear_ros.loop.presets import actuator_from_physical, load_from_physical, sensor_from_physical
from gear_ros.loop.sensor import pack_sensor, S_SIGX
import pytest


def test_scales_from_the_study_data_by_hand():
    # Independent arithmetic: solid steel discs of pitch radius rb / cos 20 deg, 20 mm wide.
    rho, w = 7850.0, 0.02
    r1, r2 = 41.68e-3 / math.cos(math.pi / 9), 79.39e-3 / math.cos(math.pi / 9)
    i1 = math.pi * rho * w * r1 ** 4 / 2
    i2 = math.pi * rho * w * r2 ** 4 / 2
    # equivalent mass along the line of action: 1 / m_e = rb1^2 / I1 + rb2^2 / I2
    m_e = 1.0 / (41.68e-3 ** 2 / i1 + 79.39e-3 ** 2 / i2)
    u = GearUnits.from_gear()
    assert u.m_e == pytest.approx(m_e, rel=1e-12)
    assert u.omega_n == pytest.approx(math.sqrt(5.5e7 / m_e), rel=1e-12)
    assert u.length == 3e-5 and u.force == pytest.approx(1650.0)
    assert u.time == pytest.approx(1.0 / u.omega_n)
    assert disc_inertia(1.0, 1.0, 2.0 / math.pi) == pytest.approx(1.0)


def test_given_inertias_override_the_discs():
    u = GearUnits.from_gear(I1=1e-3, I2=4e-3)
    assert u.m_e == pytest.approx(1e-3 * 4e-3 / (1e-3 * 79.39e-3 ** 2 + 4e-3 * 41.68e-3 ** 2))
    with pytest.raises(ValueError):
        GearUnits.from_gear(face_width=-1.0)
    with pytest.raises(TypeError):
        GearUnits.from_gear(GearData(), nope=1.0)


def test_conversions_round_trip_and_clock():
    u = DEFAULT_UNITS
    assert u.from_um(u.um(0.37)) == pytest.approx(0.37)
    assert u.from_ms(u.ms(2.5)) == pytest.approx(2.5)
    assert u.from_hz(u.hz(0.68)) == pytest.approx(0.68)
    assert u.from_newton(u.newton(0.2)) == pytest.approx(0.2)
    assert u.um(1.0) == pytest.approx(30.0)                 # x = 1 is one backlash
    assert u.newton(1.0) == pytest.approx(5.5e7 * 3e-5)
    # 1 kHz with dt = 0.01: 10 time units per wall second = 10 / omega_n physical seconds
    assert u.physical_seconds_per_wall_second(1000.0, 0.01) == pytest.approx(10.0 / u.omega_n)
    assert u.slowdown(1000.0, 0.01) == pytest.approx(u.omega_n / 10.0)
    assert 1000.0 < u.slowdown(1000.0, 0.01) < 1300.0


def test_physical_specs_convert():
    u = DEFAULT_UNITS
    s = sensor_from_physical(u, noise_rms_um=0.3, noise_density_um_rthz=0.01, rate_hz=20e3,
                             cutoff_hz=5e3, filter_order=1, delay_ms=0.05)
    assert s.noise_rms == pytest.approx(0.01)
    assert s.rate == pytest.approx(20e3 / u.omega_n)
    assert s.cutoff == pytest.approx(2 * math.pi * 5e3 / u.omega_n)
    assert s.delay == pytest.approx(0.05e-3 * u.omega_n)
    # density: sigma^2 = rms^2 + nd^2 fs / 2 holds in physical units after conversion
    sig = pack_sensor(s, 0.01)[S_SIGX]
    sig_um = math.sqrt(0.3 ** 2 + 0.01 ** 2 * 20e3 / 2)
    assert u.um(sig) == pytest.approx(sig_um, rel=1e-9)
    a = actuator_from_physical(u, u_max_n=825.0, stroke_um=30.0, stiffness_n_per_um=55.0,
                               bandwidth_hz=u.hz(1.0), order=1, slew_n_per_s=1650.0)
    assert a.u_max == pytest.approx(0.5)
    assert a.stiffness * a.stroke == pytest.approx(30.0 * 55.0 / 1650.0)
    assert a.bandwidth == pytest.approx(1.0)
    assert a.slew_rate == pytest.approx(u.time)
    ld = load_from_physical(u, sigma_n=165.0, tau_c_ms=u.ms(2.0))
    assert ld.sigma == pytest.approx(0.1) and ld.tau_c == pytest.approx(2.0)
