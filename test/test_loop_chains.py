"""Sensor/actuator/load chains: each element against an independent solution; the loop offline."""
import math

from gear_ros.core import DDEStepper, DelayBuffer, load_scenario, solve, with_updates
from gear_ros.core.history import grid_v, grid_x
from gear_ros.loop.actuator import ActuatorChain, ActuatorParams, bouc_wen, validate_actuator
from gear_ros.loop.load import LoadChain, LoadParams
from gear_ros.loop.offline import lookahead_limit, monte_carlo, PlantChains, solve_loop
from gear_ros.loop.presets import preset, yaml_fragment
from gear_ros.loop.rng import _mulhilo, LOAD, mulhilo_split, normals, raw_block, SENSOR, uniforms
from gear_ros.loop.sensor import SensorChain, SensorParams, validate_sensor
from numba import njit
import numpy as np
import pytest
from scipy.integrate import solve_ivp
import yaml

DT = 0.01


@pytest.mark.parametrize('seed, stream, step, block', [
    (0, 0, 1, 0), (5, 7, 4, 0), (2 ** 63 - 1, SENSOR, 123456789, 1), (42, LOAD, 2 ** 40, 3),
    (2 ** 64 - 1, 2 ** 64 - 1, 2 ** 64 - 1, 2 ** 64 - 1)])
def test_philox_equals_numpy(seed, stream, step, block):
    # numpy increments the counter before drawing: counter c yields the block of c + 1.
    counter = np.array([step - 1, block, 0, 0], dtype=np.uint64)
    gen = np.random.Philox(key=np.array([seed, stream], dtype=np.uint64), counter=counter)
    np.testing.assert_array_equal(raw_block(seed, stream, step, block), gen.random_raw(4))


@njit
def _both_mulhilo(a, b):
    return _mulhilo(a, b), mulhilo_split(a, b)


def test_mulhilo_is_the_128_bit_product():
    rng = np.random.default_rng(1)
    for a, b in rng.integers(0, 2 ** 64, size=(200, 2), dtype=np.uint64):
        fast, split = _both_mulhilo(a, b)
        exact = int(a) * int(b)
        assert fast == split == (exact >> 64, exact & (2 ** 64 - 1))


def test_draws_are_uniform_and_normal_and_keyed():
    u = np.array([uniforms(3, SENSOR, k, 0) for k in range(20000)]).ravel()
    assert 0.0 < u.min() and u.max() <= 1.0
    assert abs(u.mean() - 0.5) < 4 * math.sqrt(1 / 12 / u.size)
    z = np.array([normals(3, SENSOR, k, 0) for k in range(20000)]).ravel()
    assert abs(z.mean()) < 4 / math.sqrt(z.size)
    assert abs(z.var() - 1.0) < 4 * math.sqrt(2 / z.size)
    assert normals(3, SENSOR, 7, 0) == normals(3, SENSOR, 7, 0) != normals(4, SENSOR, 7, 0)


def _ideal_runs():
    for name in ('baseline', 'optimal'):
        plant, ctrl = load_scenario(name)
        yield plant, ctrl


@pytest.mark.parametrize('la', [0, 1, None])
def test_ideal_chains_equal_solve_sampled_bit_for_bit(la):
    for plant, ctrl in _ideal_runs():
        ref = solve(plant, ctrl, periods=30, control='sampled')
        res = solve_loop(plant, ctrl, periods=30, lookahead=la)
        for a, b in ((res.x, ref.x), (res.v, ref.v), (res.u, ref.u), (res.x_measured, ref.x),
                     (res.u_command, ref.u), (res.u_applied, ref.u)):
            np.testing.assert_array_equal(a, b)
        assert not res.dropped.any()


def _python_lockstep(plant, ctrl, sensor, actuator, load, n, seed, la):
    """Run the plant node and controller node in one Python loop (DelayBuffer, grid_x/v)."""
    chains = PlantChains(plant, sensor, actuator, load, seed)
    stepper = DDEStepper(plant, mesh_harmonics=chains.mesh_harmonics)
    dt = plant.dt
    rd, rv = ctrl.tau_d(plant) / dt, ctrl.tau_v(plant) / dt
    x, v = stepper.x, stepper.v
    cmds, xs, xms = {}, [x], []
    buf = None
    for k in range(n):
        xm, vm, _ = chains.measure(k, x, v)
        xms.append(xm)
        if buf is None:
            buf = DelayBuffer.for_delay(ctrl.max_delay_T * plant.period, dt, 0.0, xm, vm)
            todo = range(0, la + 1)
        else:
            buf.push(k * dt, xm, vm)
            todo = [k + la]
        for j in todo:
            r = j - k
            cmds[j] = ctrl.feedback(grid_x(buf.x, buf.v, buf.meta, r - rd, dt),
                                    grid_v(buf.v, buf.a, buf.meta, r - rv, dt))
        x, v = stepper.step(chains.force(k, cmds.pop(k)))
        xs.append(x)
    return np.array(xs), np.array(xms)


@pytest.mark.parametrize('name', ['lab', 'degraded'])
def test_per_step_chains_equal_offline_bit_for_bit(name):
    plant, ctrl = load_scenario('optimal')
    sensor, actuator, load = preset(name)
    load = with_updates(load, kf2=0.05, kf3=-0.02)
    n = 3000
    res = solve_loop(plant, ctrl, sensor, actuator, load, t_end=n * plant.dt, seed=11)
    x, xm = _python_lockstep(plant, ctrl, sensor, actuator, load, n, 11,
                             lookahead_limit(plant, ctrl))
    np.testing.assert_array_equal(res.x, x)
    np.testing.assert_array_equal(res.x_measured[:-1], xm)
    ideal = solve(plant, ctrl, t_end=n * plant.dt, control='sampled')
    assert np.max(np.abs(res.x - ideal.x)) > 1e-3         # the chains do something


def _run_sensor(params, x, v=None, seed=0, x0=None):
    v = np.zeros_like(x) if v is None else v
    s = SensorChain(params, DT, seed, x[0] if x0 is None else x0, v[0])
    out = np.array([s.measure(k, x[k], v[k]) for k in range(x.size)], dtype=float)
    return out[:, 0], out[:, 1], out[:, 2].astype(bool), s


def test_ideal_sensor_is_identity():
    rng = np.random.default_rng(0)
    x, v = rng.normal(size=500), rng.normal(size=500)
    xm, vm, dropped, _ = _run_sensor(SensorParams(), x, v)
    np.testing.assert_array_equal(xm, x)
    np.testing.assert_array_equal(vm, v)
    assert not dropped.any()


def _foh_step_response(order, wc, zeta, t):
    """Analytic response to an input ramping 0 -> 1 over [0, DT], then 1 (what FOH sees)."""
    def ramp(tt):
        tt = np.maximum(tt, 0.0)
        if order == 1:
            return tt - (1.0 - np.exp(-wc * tt)) / wc
        wd = wc * math.sqrt(1.0 - zeta ** 2)
        e = np.exp(-zeta * wc * tt)
        return (tt - 2.0 * zeta / wc + e * (2.0 * zeta / wc * np.cos(wd * tt)
                                            + (2.0 * zeta ** 2 - 1.0) / wd * np.sin(wd * tt)))
    return (ramp(t) - ramp(t - DT)) / DT


@pytest.mark.parametrize('order, zeta', [(1, 0.7071), (2, 0.7071), (2, 0.3)])
def test_lowpass_step_response_is_analytic(order, zeta):
    wc = 7.0
    n = 400
    x = np.ones(n)
    x[0] = 0.0
    xm, _, _, _ = _run_sensor(SensorParams(filter_order=order, cutoff=wc, filter_damping=zeta),
                              x, x0=0.0)
    t = np.arange(n) * DT
    np.testing.assert_allclose(xm, _foh_step_response(order, wc, zeta, t), atol=1e-12)
    assert abs(xm[-1] - 1.0) < 0.01


def test_quantisation_is_exact_rounding():
    x = np.linspace(-3.0, 3.0, 2001) + 1e-7
    res = 0.037
    xm, _, _, _ = _run_sensor(SensorParams(resolution=res), x)
    n = xm / res
    np.testing.assert_allclose(n, np.round(n), atol=1e-9)
    assert np.all(np.abs(xm - x) <= res / 2 * (1 + 1e-12))
    np.testing.assert_array_equal(np.round(n), np.round(x / res))


def test_sample_and_hold_and_transport_delay():
    n = 1000
    x = np.sin(np.arange(n) * 0.013)
    rate = 13.0                              # samples per time unit: every 100/13 steps
    xm, _, _, s = _run_sensor(SensorParams(rate=rate, delay=0.05), x)
    k = np.arange(n)
    taken = (k == 0) | (np.floor(k * rate * DT) > np.floor((k - 1) * rate * DT))
    assert s.samples == taken.sum()
    held = x[np.maximum.accumulate(np.where(taken, k, 0))]
    np.testing.assert_array_equal(xm[5:], held[:-5])
    np.testing.assert_array_equal(xm[:5], x[0])


def test_noise_rms_and_density_and_bias():
    n = 40000
    x = np.zeros(n)
    p = SensorParams(noise_rms=0.03, noise_density=0.004, bias=0.2)
    xm, _, _, _ = _run_sensor(p, x, seed=3)
    sigma = math.sqrt(0.03 ** 2 + 0.004 ** 2 * (1 / DT) / 2)
    assert abs(xm.mean() - 0.2) < 4 * sigma / math.sqrt(n)
    assert abs(xm.std() / sigma - 1.0) < 4 * math.sqrt(0.5 / n)
    lag1 = np.corrcoef(xm[1:], xm[:-1])[0, 1]
    assert abs(lag1) < 4 / math.sqrt(n)


def test_bias_random_walk_variance():
    seeds, n = 300, 400
    walk = 0.05
    ends = np.array([_run_sensor(SensorParams(bias_walk=walk), np.zeros(n), seed=s)[0][-1]
                     for s in range(seeds)])
    var = walk ** 2 * (n - 1) * DT         # the walk moves after each of n - 1 samples
    assert abs(ends.var() / var - 1.0) < 4 * math.sqrt(2 / seeds)


def test_dropouts_hold_and_are_counted():
    n = 20000
    x = np.arange(n, dtype=float)
    xm, _, dropped, s = _run_sensor(SensorParams(dropout=0.1), x, seed=5)
    assert s.dropped == dropped.sum()
    p = dropped.mean()
    assert abs(p - 0.1) < 4 * math.sqrt(0.09 / n)
    np.testing.assert_array_equal(xm[~dropped], x[~dropped])
    idx = np.flatnonzero(dropped[1:]) + 1
    np.testing.assert_array_equal(xm[idx], xm[idx - 1])


def test_derived_velocity_of_a_ramp_and_filtered():
    n = 3000
    t = np.arange(n) * DT
    x = 0.5 * t
    _, vm, _, _ = _run_sensor(SensorParams(derive_velocity=True, rate=20.0), x,
                              v=np.full(n, 99.0))
    np.testing.assert_allclose(vm[10:], 0.5, rtol=1e-9)
    # filtered: first-order lag of the derivative, exact at the sample instants (every 5 steps)
    _, vf, _, _ = _run_sensor(SensorParams(derive_velocity=True, rate=20.0, derive_cutoff=3.0),
                              x, v=np.zeros(n))
    ks = np.arange(5, n, 5)
    np.testing.assert_allclose(vf[ks], 0.5 * (1 - np.exp(-3.0 * (ks - 0) * DT)), atol=1e-12)


def test_ou_load_variance_and_autocorrelation():
    sigma, tau_c = 0.3, 0.2
    seeds, n = 400, 200
    paths = np.empty((seeds, n))
    for s in range(seeds):
        chain = LoadChain(LoadParams(sigma=sigma, tau_c=tau_c), DT, seed=s)
        paths[s] = [chain.force(k) for k in range(n)]
    var = paths.var(axis=0)
    assert np.all(np.abs(var[[0, 50, 199]] / sigma ** 2 - 1.0) < 5 * math.sqrt(2 / seeds))
    for lag in (1, 10, 40):
        rho = np.mean(paths[:, 100] * paths[:, 100 + lag]) / sigma ** 2
        assert abs(rho - math.exp(-lag * DT / tau_c)) < 5 / math.sqrt(seeds)


def test_load_draw_depends_only_on_seed_and_step():
    a = LoadChain(LoadParams(sigma=1.0, tau_c=0.0), DT, seed=9)
    b = LoadChain(LoadParams(sigma=1.0, tau_c=0.0), DT, seed=9)
    la = [a.force(k) for k in range(50)]
    lb = [b.force(k) for k in range(50)]
    assert la == lb and len(set(la)) == 50
    np.testing.assert_array_equal(la, [normals(9, LOAD, k // 4, 0)[k % 4] for k in range(50)])
    with pytest.raises(ValueError):
        a.force(99)


def _bw_reference(c, alpha, beta, gamma):
    """solve_ivp of dh/dt = alpha c' - beta |c'| h - gamma c' |h| along piecewise-linear c."""
    hs = [0.0]
    for k in range(1, c.size):
        rate = c[k] - c[k - 1]
        sol = solve_ivp(lambda t, h: [alpha * rate - beta * abs(rate) * h[0]
                                      - gamma * rate * abs(h[0])], (0.0, 1.0), [hs[-1]],
                        rtol=1e-12, atol=1e-14, method='DOP853')
        hs.append(sol.y[0, -1])
    return np.array(hs)


def test_bouc_wen_loop_equals_solve_ivp():
    alpha, beta, gamma = 0.3, 4.0, 1.5
    k = np.arange(301)
    c = 0.6 * np.sin(2 * math.pi * k / 100.0) * (1 + 0.3 * np.sin(k / 17.0))
    act = ActuatorChain(ActuatorParams(bw_alpha=alpha, bw_beta=beta, bw_gamma=gamma), DT)
    y = np.array([act.apply(i, c[i]) for i in range(c.size)])
    ref = _bw_reference(np.concatenate([[0.0], c]), alpha, beta, gamma)[1:]
    np.testing.assert_allclose(c - y, ref, atol=1e-10)
    assert np.ptp(ref) > 0.05                  # a real loop, not a vanishing one
    assert bouc_wen(0.1, 0.0, 0.0, alpha, beta, gamma) == 0.1


@pytest.mark.parametrize('order, zeta', [(1, 0.7071), (2, 0.7071), (2, 0.4)])
def test_actuator_bandwidth_mean_over_step_is_analytic(order, zeta):
    wb = 5.0
    n = 300
    act = ActuatorChain(ActuatorParams(order=order, bandwidth=wb, damping=zeta), DT)
    y = np.array([act.apply(k, 1.0) for k in range(n)])
    t0 = np.arange(n) * DT

    def integral(tt):          # integral of the analytic step response from 0 to tt
        if order == 1:
            return tt - (1.0 - np.exp(-wb * tt)) / wb
        return _int2(tt, wb, zeta)
    np.testing.assert_allclose(y, (integral(t0 + DT) - integral(t0)) / DT, atol=1e-12)


def _int2(tt, wc, zeta):
    wd = wc * math.sqrt(1.0 - zeta ** 2)
    e = np.exp(-zeta * wc * tt)
    return (tt - 2.0 * zeta / wc + e * (2.0 * zeta / wc * np.cos(wd * tt)
                                        + (2.0 * zeta ** 2 - 1.0) / wd * np.sin(wd * tt)))


def test_actuator_limits_and_dead_time():
    u = np.concatenate([np.zeros(5), np.full(20, 2.0), np.full(20, -2.0)])
    a = ActuatorChain(ActuatorParams(dead_time=0.03), DT)
    np.testing.assert_array_equal([a.apply(k, u[k]) for k in range(u.size)],
                                  np.concatenate([np.zeros(3), u[:-3]]))
    a = ActuatorChain(ActuatorParams(u_max=0.5, slew_rate=30.0), DT)
    y = np.array([a.apply(k, u[k]) for k in range(u.size)])
    assert np.max(np.abs(np.diff(np.concatenate([[0.0], y])))) <= 0.3 + 1e-12
    assert y.max() == 0.5 and y.min() == -0.5
    a = ActuatorChain(ActuatorParams(stroke=0.2, stiffness=2.0), DT)
    assert max(abs(a.apply(k, u[k])) for k in range(u.size)) == pytest.approx(0.4)
    assert validate_actuator(ActuatorParams(order=2), DT)
    assert validate_actuator(ActuatorParams(bw_alpha=0.1, bw_beta=1.0, bw_gamma=2.0), DT)
    assert validate_sensor(SensorParams(rate=1000.0), DT)
    assert validate_sensor(SensorParams(filter_order=1), DT)


def test_mesh_harmonics_against_solve_ivp():
    plant, _ = load_scenario('none')
    kf2, kf3 = 0.08, -0.05
    n = 3000
    res = solve_loop(plant, sensor=SensorParams(), load=LoadParams(kf2=kf2, kf3=kf3),
                     t_end=n * plant.dt)
    w = plant.omega

    def rhs(t, y):
        th = w * t
        stiff = 1 + plant.kf * math.cos(th) + kf2 * math.cos(2 * th) + kf3 * math.cos(3 * th)
        g = plant.d1 * y[0] + plant.d2 * y[0] ** 3
        return [y[1], plant.f0 + plant.f * math.cos(th) - plant.eta * y[1] - stiff * g]
    ref = solve_ivp(rhs, (0, n * plant.dt), [plant.static_x, 0.0], t_eval=res.t, rtol=1e-11,
                    atol=1e-12, method='DOP853')
    np.testing.assert_allclose(res.x, ref.y[0], atol=1e-7)
    plain = solve(plant, t_end=n * plant.dt)
    assert np.max(np.abs(plain.x - res.x)) > 1e-3


def test_monte_carlo_matches_single_runs_and_is_reproducible():
    plant, ctrl = load_scenario('baseline')
    sensor, actuator, load = preset('degraded')
    amps = monte_carlo(plant, ctrl, sensor, actuator, load, seeds=[3, 4], periods=20,
                       steady_periods=5)
    for seed, amp in zip([3, 4], amps):
        r = solve_loop(plant, ctrl, sensor, actuator, load, periods=20, seed=seed)
        n = int(round(5 * plant.forcing_period / plant.dt))
        x = r.x[-n - 1:]
        assert amp == 0.5 * (x.max() - x.min())
    assert amps[0] != amps[1]
    np.testing.assert_array_equal(amps, monte_carlo(plant, ctrl, sensor, actuator, load,
                                                    seeds=[3, 4], periods=20, steady_periods=5))


def test_run_time_changes_apply_from_the_next_step():
    a = ActuatorChain(ActuatorParams(u_max=1.0), DT)
    assert a.apply(0, 2.0) == 1.0
    a.set_params(ActuatorParams(u_max=0.5))
    assert a.apply(1, 2.0) == 0.5
    with pytest.raises(ValueError, match='read-only'):
        a.set_params(ActuatorParams(order=1, bandwidth=1.0))
    s = SensorChain(SensorParams(), DT, x0=0.0)
    assert s.measure(0, 0.26, 0.0)[0] == 0.26
    s.set_params(SensorParams(resolution=0.1))
    assert s.measure(1, 0.26, 0.0)[0] == pytest.approx(0.3)
    with pytest.raises(ValueError, match='read-only'):
        s.set_params(SensorParams(delay=0.05))
    chains = PlantChains(load_scenario('baseline')[0])
    chains.set_params(load=LoadParams(sigma=0.1))
    with pytest.raises(ValueError, match='read-only'):
        chains.set_params(load=LoadParams(kf2=0.1))


def test_presets_are_valid_and_yaml_has_floats():
    for name in ('lab', 'degraded'):
        s, a, ld = preset(name)
        assert not validate_sensor(s, DT) and not validate_actuator(a, DT)
        text = yaml_fragment(name)
        params = yaml.safe_load(text)['/**']['ros__parameters']
        assert params['sensor.noise_rms'] == s.noise_rms and params['actuator.order'] == a.order
        assert isinstance(params['load.kf2'], float) and params['seed'] == 0
    with pytest.raises(ValueError):
        preset('nope')


def test_seed_parameter_validates():
    from gear_ros.loop.offline import ChainSeed, validate_seed
    assert not validate_seed(ChainSeed(7))
    assert validate_seed(ChainSeed(-1)) and validate_seed(ChainSeed(1.5))


def test_loop_imports_without_ros():
    import subprocess
    import sys
    code = ('import sys; sys.modules["rclpy"] = None; import gear_ros.loop.offline, '
            'gear_ros.loop.robustness, gear_ros.core.units; '
            'assert "rclpy" not in [m for m in sys.modules if sys.modules[m] is not None]')
    subprocess.run([sys.executable, '-c', code], check=True, timeout=300)
