"""DelayBuffer: Hermite lookup accuracy, causality, constant history, errors, ring, spacing."""
import math

from gear_ros.core import capacity_for, DelayBuffer
import numpy as np
import pytest


def _cubic(t):
    return 0.3 - 1.2 * t + 0.7 * t ** 2 - 0.25 * t ** 3


def _cubic_v(t):
    return -1.2 + 1.4 * t - 0.75 * t ** 2


def _cubic_a(t):
    return 1.4 - 1.5 * t


def _fill(times, x, v, a=None, capacity=64):
    buf = DelayBuffer(capacity, times[0], x(times[0]), v(times[0]))
    if a is not None:
        buf.a[0] = a(times[0])          # the first sample's x'' (push() takes it for the rest)
    for t in times[1:]:
        buf.push(t, x(t), v(t), math.nan if a is None else a(t))
    return buf


def _query_times(times, per_interval=7):
    s = np.linspace(0.0, 1.0, per_interval)
    return np.concatenate([t0 + s * (t1 - t0) for t0, t1 in zip(times[:-1], times[1:])])


@pytest.mark.parametrize('uniform', [True, False])
def test_hermite_is_exact_for_cubics_with_stored_accel(uniform):
    rng = np.random.default_rng(1)
    times = (np.arange(20) * 0.1 if uniform
             else np.cumsum(rng.uniform(0.02, 0.3, 20)) - 0.5)
    buf = _fill(times, _cubic, _cubic_v, _cubic_a)
    for tq in _query_times(times):
        x, v = buf.lookup(tq)
        assert x == pytest.approx(_cubic(tq), abs=1e-13)
        assert v == pytest.approx(_cubic_v(tq), abs=1e-13)


@pytest.mark.parametrize('uniform', [True, False])
def test_velocity_without_accel_is_exact_for_cubics_past_the_first_interval(uniform):
    # Three-point slopes of x' are exact for a quadratic x' (cubic x), uniform or not.
    rng = np.random.default_rng(2)
    times = (np.arange(20) * 0.1 if uniform
             else np.cumsum(rng.uniform(0.02, 0.3, 20)))
    buf = _fill(times, _cubic, _cubic_v)
    for tq in _query_times(times[1:]):
        x, v = buf.lookup(tq)
        assert x == pytest.approx(_cubic(tq), abs=1e-13)
        assert v == pytest.approx(_cubic_v(tq), abs=1e-12)


def _max_error(h, with_accel, n=40):
    times = 1.0 + np.arange(n) * h
    buf = _fill(times, np.sin, np.cos, (lambda t: -np.sin(t)) if with_accel else None)
    q = _query_times(times[2:], 11)
    got = np.array([buf.lookup(t) for t in q])
    return (np.max(np.abs(got[:, 0] - np.sin(q))), np.max(np.abs(got[:, 1] - np.cos(q))))


def test_hermite_error_orders_for_a_smooth_function():
    hs = [0.2, 0.1, 0.05]
    with_a = np.array([_max_error(h, True) for h in hs])
    without = np.array([_max_error(h, False) for h in hs])
    order = np.log2(with_a[:-1] / with_a[1:])
    assert np.all((order > 3.8) & (order < 4.2)), order          # x and x' with x''
    order_v = np.log2(without[:-1, 1] / without[1:, 1])
    assert np.all((order_v > 2.8) & (order_v < 3.3)), order_v    # x' from 3-point slopes
    assert np.allclose(without[:, 0], with_a[:, 0], rtol=0, atol=0)   # x needs no x''


def test_lookups_do_not_change_when_newer_samples_arrive():
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.05, 0.15, 30))
    buf = DelayBuffer(64, times[0], math.sin(times[0]), math.cos(times[0]))
    seen = {}
    for t in times[1:]:
        for tq, value in seen.items():
            assert buf.lookup(tq) == value
        buf.push(t, math.sin(t), math.cos(t))
        for tq in np.linspace(buf.oldest_t - 0.3, buf.newest_t, 9):
            seen.setdefault(float(tq), buf.lookup(tq))
    assert len(seen) > 200


def test_constant_history_before_the_first_sample():
    buf = DelayBuffer(8, t0=2.0, x0=0.464, v0=-0.1)
    assert buf.lookup(2.0) == (0.464, -0.1)
    buf.push(2.5, 1.0, 3.0)
    for tq in (-100.0, 0.0, 1.999999):
        assert buf.lookup(tq) == (0.464, -0.1)
    assert buf.lookup(2.0) == (0.464, -0.1)


def test_too_new_and_too_old_lookups_raise():
    buf = DelayBuffer(8, 0.0, 1.0, 0.0)
    for k in range(1, 5):
        buf.push(0.1 * k, 1.0 + k, 0.0)
    with pytest.raises(ValueError, match='newer'):
        buf.lookup(0.4 + 1e-9)
    for k in range(5, 20):
        buf.push(0.1 * k, 1.0 + k, 0.0)
    assert len(buf) == 8 and buf.capacity == 8
    assert buf.oldest_t == pytest.approx(1.2) and buf.newest_t == pytest.approx(1.9)
    with pytest.raises(ValueError, match='older'):
        buf.lookup(1.2 - 1e-9)
    with pytest.raises(ValueError, match='older'):
        buf.lookup(-5.0)                          # the constant past is gone after a wrap
    assert buf.lookup(buf.oldest_t) == (13.0, 0.0)
    assert buf.lookup(buf.newest_t) == (20.0, 0.0)


def test_ring_overwrite_keeps_the_newest_samples_exact():
    buf = DelayBuffer(16, 0.0, _cubic(0.0), _cubic_v(0.0))
    buf.a[0] = _cubic_a(0.0)
    times = np.arange(1, 100) * 0.05
    for t in times:
        buf.push(t, _cubic(t), _cubic_v(t), _cubic_a(t))
    held = times[-16:]
    assert len(buf) == 16 and buf.oldest_t == held[0] and buf.newest_t == held[-1]
    for tq in _query_times(held, 5):
        x, v = buf.lookup(tq)
        assert x == pytest.approx(_cubic(tq), abs=1e-12)
        assert v == pytest.approx(_cubic_v(tq), abs=1e-12)


def test_push_must_advance_time_and_capacity_must_be_a_power_of_two():
    buf = DelayBuffer(4, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='increase'):
        buf.push(1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='increase'):
        buf.push(0.5, 0.0, 0.0)
    for bad in (3, 6, 100, 2):
        with pytest.raises(ValueError, match='power of two'):
            DelayBuffer(bad)


def test_for_delay_holds_max_delay_of_history():
    max_delay, dt = 9.2341, 0.01
    buf = DelayBuffer.for_delay(max_delay, dt)
    assert buf.capacity == capacity_for(max_delay, dt) >= max_delay / dt + 2
    for k in range(1, 5000):
        buf.push(k * dt, math.sin(k * dt), math.cos(k * dt))
    t_now = buf.newest_t
    x, _ = buf.lookup(t_now - max_delay)
    assert x == pytest.approx(math.sin(t_now - max_delay), abs=1e-9)
