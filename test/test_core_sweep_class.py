"""Sweep points: classes, both amplitudes and Floquet labels, checked by direct simulation."""
import math

from gear_ros.core import floquet as fl
from gear_ros.core import (frequency_sweep, load_scenario, numeric_response, solve,
                           steady_amplitude, with_updates)
from gear_ros.core import response_class as rc
from gear_ros.core.dde import _run, pack, RUNNING
from gear_ros.core.history import buf_push, capacity_for
import numpy as np
import pytest

BASE_PLANT, BASE_CTRL = load_scenario('baseline')
# g2 = -0.2 with tau_v = T/2 (the study's industrial kind of setting): two folds near
# sigma = 0.02 and 0.046, the middle branch between them unstable.
BISTABLE = with_updates(BASE_CTRL, g2=-0.2, tau_v_T=0.5)
# g2 = -0.3, tau_v = T/2: the equilibrium is unstable (a root at +0.013 + 0.65i), the
# self-excited oscillation beats with the forcing away from resonance: a torus.
TORUS = with_updates(BASE_CTRL, g2=-0.3, tau_v_T=0.5)


def _from_orbit(plant, ctrl, orbit, periods, dx):
    """Integrate from the orbit's own history (every delay covered), x(0) moved by ``dx``."""
    h = plant.dt
    cap = capacity_for(ctrl.max_delay_T * plant.period, h)
    bt, bx, bv = np.zeros(cap), np.zeros(cap), np.zeros(cap)
    ba = np.full(cap, np.nan)
    meta = np.zeros(1, dtype=np.int64)
    steps = int(math.ceil(max(ctrl.tau_d(plant), ctrl.tau_v(plant)) / h)) + 3
    for k in range(-steps, 1):
        t = k * h
        x = float(orbit(t)) + (dx if k == 0 else 0.0)
        buf_push(bt, bx, bv, ba, meta, t, x, float(orbit.derivative(t)),
                 float(orbit.derivative(t, 2)))
    S = np.array([0.0, float(orbit(0.0)) + dx, float(orbit.derivative(0.0)), 0.0, RUNNING])
    n = int(round(periods * plant.forcing_period / h))
    out = np.empty((3, n))
    done = _run(pack(plant, ctrl, 0.0, breakpoints=False), 0, bt, bx, bv, ba, meta, S, n,
                out[0], out[1], out[2])
    t = np.arange(1, done + 1) * h
    return t, out[0, :done], out[1, :done]


def _distance_per_period(plant, orbit, t, x, v):
    """
    ``|x - x_orbit|`` once per forcing period (stroboscopic).

    ``x`` between samples by cubic Hermite interpolation (with the slopes ``v``): linear
    interpolation would err by ``dt^2 x'' / 8 ~ 2e-5`` here, more than the perturbation.
    """
    Tf = plant.forcing_period
    n = int(t[-1] // Tf) - 1
    px, _ = rc.poincare_section(t, x, v, Tf, n)
    ends = t[-1] - Tf * np.arange(n)[::-1]
    return np.abs(px - orbit(ends))


@pytest.fixture(scope='module')
def bistable():
    sigma = np.array([0.0, 0.04, 0.08])
    return sigma, numeric_response(BASE_PLANT, BISTABLE, sigma, step=0.05)


def test_an_orbit_labelled_unstable_grows_away_and_a_stable_one_returns(bistable):
    """The branch's multipliers against the simulated distance from a perturbed orbit."""
    _, nr = bistable
    b = nr.branch
    mid = np.flatnonzero(~b.stable & (b.radius > 1.05))
    assert mid.size, 'the middle branch must be there, labelled unstable'
    i = int(mid[mid.size // 2])
    j = int(np.argmin(np.where(b.stable, np.abs(b.sigma - b.sigma[i]), np.inf)))
    for k, grows in ((i, True), (j, False)):
        plant = with_updates(BASE_PLANT, sigma=float(b.sigma[k]))
        orbit = b.orbit(BASE_PLANT, k)
        m = fl.multipliers(plant, BISTABLE, orbit=orbit)
        assert m.radius == pytest.approx(b.radius[k], rel=1e-6)
        t, x, v = _from_orbit(plant, BISTABLE, orbit, 60, 1e-5)
        d = _distance_per_period(plant, orbit, t, x, v)
        if grows:
            assert d[-1] > 1e3 * d[0]
            # Before it leaves the linear range it grows like |mu|^n.
            lin = np.flatnonzero((d > 1e-4) & (d < 1e-2))
            assert lin.size > 10
            ratio = math.exp(np.polyfit(lin, np.log(d[lin]), 1)[0])
            assert ratio == pytest.approx(b.radius[k], rel=0.02)
        else:
            assert d[-1] < 1e-2 * d[0] and b.radius[k] < 1.0


def test_sweep_labels_and_jumps_agree_with_the_folds(bistable):
    sigma, nr = bistable
    up, down = nr.up, nr.down
    assert list(up.response) == list(down.response) == ['periodic'] * 3
    assert up.stable.all() and down.stable.all()
    # Up follows the upper branch past 0.04 and drops after the upper fold; down stays low at
    # 0.04 and jumps up after the lower fold.
    assert up.half_p2p[1] > 3.0 * down.half_p2p[1]
    folds = sorted(b['sigma'] for b in nr.bifurcations() if b['kind'] == 'fold')
    assert len(folds) == 2 and [b['kind'] for b in nr.bifurcations()] == ['fold', 'fold']
    assert sigma[0] < folds[0] < sigma[1] < folds[1] < sigma[2]
    # The folds are where the branch turns (sigma extremes of its middle part).
    br = nr.branch
    turns = np.flatnonzero(np.diff(np.sign(np.diff(br.sigma)))) + 1
    assert np.allclose(sorted(br.sigma[turns]), folds, atol=1e-4)
    by_sigma = sorted(nr.bifurcations(), key=lambda b: b['sigma'])
    amp_turns = br.amplitude[turns][np.argsort(br.sigma[turns])]
    assert np.allclose([b['half_p2p'] for b in by_sigma], amp_turns, atol=0.03)
    # Each sweep point is on the branch, at a stable part, with the branch's multiplier.
    for sw in (up, down):
        for s, a, r in zip(sw.sigma, sw.half_p2p, sw.radius):
            k = np.argmin(np.hypot(br.sigma - s, (br.amplitude - a) / 10))
            assert br.stable[k] and abs(br.amplitude[k] - a) < 0.05
            assert abs(br.radius[k] - r) < 0.05


def test_periodic_points_give_both_amplitudes_of_their_orbit():
    sigma = np.array([-0.3, 0.0, 0.1])
    sw = frequency_sweep(BASE_PLANT, BASE_CTRL, sigma)
    assert list(sw.response) == ['periodic'] * 3 and sw.stable.all()
    for i, s in enumerate(sigma):
        p = with_updates(BASE_PLANT, sigma=float(s))
        orbit = fl.periodic_orbit(p, BASE_CTRL)            # Newton from its own simulation
        assert sw.half_p2p[i] == pytest.approx(orbit.amplitude, abs=2e-5)
        assert sw.first_harmonic[i] == pytest.approx(orbit.first_harmonic, abs=2e-5)
        assert np.allclose(sw.harmonics[i, :4], orbit.harmonics(3), atol=2e-5)
        assert sw.radius[i] == pytest.approx(fl.multipliers(p, BASE_CTRL).radius, abs=1e-6)
    # Near sigma = -0.3 the harmonics matter: the two amplitudes differ.
    assert sw.half_p2p[0] - sw.first_harmonic[0] > 0.05 * sw.first_harmonic[0]


def test_a_torus_is_marked_and_has_no_steady_amplitude():
    """Independent check: the spectrum of a long run holds a line that is no harmonic."""
    p = with_updates(BASE_PLANT, sigma=-0.3)
    run = solve(p, TORUS, periods=700)
    assert run.success
    Tf = p.forcing_period
    keep = run.t > run.t[-1] - 512 * Tf
    t, x = run.t[keep], run.x[keep]
    spec = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size)))
    freq = np.fft.rfftfreq(x.size, p.dt) * Tf             # in multiples of the forcing's
    k = int(np.argmax(spec))
    ratio = freq[k]
    # The strongest line is not a harmonic nor a subharmonic (n / q, q <= 8) of the forcing.
    dist = min(abs(ratio - n / q) for q in range(1, 9) for n in range(0, 8 * q + 1))
    assert dist > 4.0 / 512
    sw = frequency_sweep(p, TORUS, [-0.3])
    assert sw.response[0] == 'quasi-periodic' and not sw.steady[0]
    assert math.isnan(sw.half_p2p[0]) and math.isnan(sw.first_harmonic[0])
    assert math.isnan(sw.amplitude[0]) and np.isnan(sw.harmonics[0]).all()
    assert math.isnan(sw.radius[0]) and not sw.stable[0]
    envelope, _ = steady_amplitude(t, x, Tf)
    assert sw.envelope[0] == pytest.approx(envelope, rel=0.05)
    # The settle test saw it too, but that alone used to be reported as an amplitude.
    assert math.isfinite(sw.window_half_p2p[0])


def test_a_slowly_attracting_orbit_is_periodic_not_a_torus():
    """g2 = -0.25, tau_v = T/2, sigma = 0.15: |mu| = 0.98, a short run still spirals in."""
    ctrl = with_updates(BASE_CTRL, g2=-0.25, tau_v_T=0.5)
    p = with_updates(BASE_PLANT, sigma=0.15)
    short = solve(p, ctrl, periods=400)
    keep = short.t > 150 * p.forcing_period
    assert rc.classify(short.t[keep], short.x[keep], short.v[keep],
                       p.forcing_period).kind != 'periodic'
    # Cut the steady-state test short: the point then enters classification far from its orbit.
    sw = frequency_sweep(p, ctrl, [0.15], max_periods=20)
    assert not sw.converged[0]
    assert sw.response[0] == 'periodic' and 0.95 < sw.radius[0] < 1.0
    long = solve(p, ctrl, periods=2500)
    tail = long.t > long.t[-1] - 128 * p.forcing_period
    cls = rc.classify(long.t[tail], long.x[tail], long.v[tail], p.forcing_period)
    assert cls.kind == 'periodic'
    assert sw.half_p2p[0] == pytest.approx(cls.half_p2p, abs=1e-4)


def test_unclassified_sweep_keeps_the_old_numbers_and_classes_do_not_move_the_sweep():
    sigma = np.linspace(-0.3, 0.3, 5)
    plain = frequency_sweep(BASE_PLANT, TORUS, sigma, classify=False)
    full = frequency_sweep(BASE_PLANT, TORUS, sigma)
    assert np.array_equal(plain.window_half_p2p, full.window_half_p2p, equal_nan=True)
    assert np.array_equal(plain.half_p2p, plain.window_half_p2p, equal_nan=True)
    assert set(plain.response) == {''}
    odd = ~full.steady
    assert odd.any() and np.isnan(full.half_p2p[odd]).all()
    assert np.isfinite(full.envelope).all()
