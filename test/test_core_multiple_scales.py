"""Multiple-scales response: roots, the study's sextic, branch counts, stability, peak."""
import math

from gear_ros.core import ControllerParams, load_scenario, NO_CONTROL, PlantParams, with_updates
from gear_ros.core import multiple_scales as ms
import numpy as np
import pytest

STRONG = with_updates(PlantParams(), f=0.6)          # bistable without control
CASES = [('baseline', None), ('none', None), ('optimal', None), ('strong', STRONG)]


def _case(name, plant):
    if plant is not None:
        return plant, NO_CONTROL
    return load_scenario(name)


def _study_mn(plant, ctrl, sigma):
    """M, N, F straight from MODEL.md (an independent transcription)."""
    w0, mu, d2, f0 = math.sqrt(plant.d1), plant.eta / 2.0, plant.d2, plant.f0
    g1, g2 = (ctrl.g1, ctrl.g2) if ctrl.enabled else (0.0, 0.0)
    tau_d, tau_v = ctrl.tau_d_T * 2 * math.pi / w0, ctrl.tau_v_T * 2 * math.pi / w0
    M = 2 * w0 * sigma - 3 * d2 * f0 ** 2 + (g2 * w0 * math.sin(w0 * tau_v)
                                             + g1 * math.cos(w0 * tau_d))
    N = 2 * w0 * mu - w0 * g2 * math.cos(w0 * tau_v) + g1 * math.sin(w0 * tau_d)
    return M, N, f0 * w0 ** 2 * plant.kf - plant.f


def _sextic(plant, M, N, F):
    """Coefficients in ``a`` (highest first) of the study's sextic as written in MODEL.md."""
    d2 = plant.d2
    return [1.0, 0.0, -8 * M / (3 * d2), 0.0, 16 / (9 * d2 ** 2) * (N ** 2 + M ** 2), 0.0,
            -16 / (9 * d2 ** 2) * F ** 2]


@pytest.mark.parametrize('variant', ms.VARIANTS)
@pytest.mark.parametrize('name, plant', CASES)
def test_roots_satisfy_the_amplitude_equation(name, plant, variant):
    plant, ctrl = _case(name, plant)
    sig = np.linspace(-0.4, 0.6, 501)
    r = ms.response(plant, ctrl, sig, variant)
    a = r.amplitude
    assert a.shape == (sig.size, 3)
    z = a ** 2
    lhs = z * ((r.M[:, None] - r.gamma * z) ** 2 + r.N[:, None] ** 2)
    ok = ~np.isnan(a)
    assert ok[:, 0].all()                        # at least one branch everywhere
    assert np.allclose(lhs[ok], r.F ** 2, rtol=1e-9, atol=0)
    assert np.all(np.diff(a, axis=1)[ok[:, 1:]] > 0)       # ascending


@pytest.mark.parametrize('name, plant', CASES)
def test_study_roots_solve_the_sextic_as_written(name, plant):
    plant, ctrl = _case(name, plant)
    sig = np.linspace(-0.4, 0.6, 201)
    r = ms.response(plant, ctrl, sig, 'study')
    for i, s in enumerate(sig):
        M, N, F = _study_mn(plant, ctrl, s)
        assert r.M[i] == pytest.approx(M, abs=1e-14) and r.N[i] == pytest.approx(N, abs=1e-14)
        assert r.F == pytest.approx(F, abs=1e-14)
        c = _sextic(plant, M, N, F)
        for a in r.amplitude[i][~np.isnan(r.amplitude[i])]:
            terms = np.array(c) * a ** np.arange(6, -1, -1)
            assert abs(terms.sum()) <= 1e-9 * np.abs(terms).sum()


def test_branch_count_matches_the_sextic_roots():
    sig = np.linspace(-0.2, 0.8, 1001)
    r = ms.response(STRONG, NO_CONTROL, sig, 'study')
    counts = []
    for i, s in enumerate(sig):
        roots = np.roots(_sextic(STRONG, *_study_mn(STRONG, NO_CONTROL, s)))
        pos = roots[(roots.real > 0)]
        if np.any((np.abs(pos.imag) > 1e-7) & (np.abs(pos.imag) < 1e-3)):
            continue                              # too near a fold to count reliably
        n = int(np.sum(np.abs(pos.imag) <= 1e-7))
        assert n == np.count_nonzero(~np.isnan(r.amplitude[i])), s
        counts.append(n)
    assert set(counts) == {1, 3} and len(counts) > 900
    # Hardening spring: three branches only above resonance.
    three = sig[np.count_nonzero(~np.isnan(r.amplitude), axis=1) == 3]
    assert three.min() > 0.0


def test_linear_limit_has_one_branch():
    plant = with_updates(PlantParams(), d2=0.0)
    sig = np.linspace(-0.3, 0.3, 61)
    r = ms.response(plant, NO_CONTROL, sig, 'study')
    M, N, F = _study_mn(plant, NO_CONTROL, sig)
    assert np.isnan(r.amplitude[:, 1:]).all()
    assert np.allclose(r.amplitude[:, 0], abs(F) / np.sqrt(M ** 2 + N ** 2), rtol=1e-12)


def _dG_dz(M, N, gamma, z):
    def g(zz):
        return zz * ((M - gamma * zz) ** 2 + N ** 2)

    h = 1e-6 * max(z, 1e-3)
    return (g(z + h) - g(z - h)) / (2 * h)


@pytest.mark.parametrize('variant', ms.VARIANTS)
def test_stability_is_the_slope_of_the_amplitude_equation(variant):
    sig = np.linspace(-0.2, 0.8, 401)
    r = ms.response(STRONG, NO_CONTROL, sig, variant)
    checked = 0
    for i in range(sig.size):
        for j in range(3):
            a = r.amplitude[i, j]
            if np.isnan(a):
                assert not r.stable[i, j]
                continue
            slope = _dG_dz(r.M[i], r.N[i], r.gamma, a * a)
            if abs(slope) < 1e-6 * r.N[i] ** 2:
                continue                          # at a fold
            assert r.stable[i, j] == (slope > 0 and r.N[i] > 0), (sig[i], j)
            checked += 1
        if not np.isnan(r.amplitude[i, 2]):        # three branches: the middle one is unstable
            assert r.stable[i].tolist() == [True, False, True], sig[i]
    assert checked > 400
    assert np.allclose(r.max_stable, np.nanmax(np.where(r.stable, r.amplitude, np.nan), axis=1),
                       equal_nan=True)


def test_study_stability_condition_as_written():
    plant, ctrl = STRONG, NO_CONTROL
    w0, d2 = plant.omega0, plant.d2
    sig = np.linspace(-0.2, 0.8, 401)
    r = ms.response(plant, ctrl, sig, 'study')
    for i in range(sig.size):
        M, N, _ = _study_mn(plant, ctrl, sig[i])
        for j, a in enumerate(r.amplitude[i]):
            if np.isnan(a):
                continue
            cond = ((M / (2 * w0) - 9 * d2 * a ** 2 / (8 * w0))
                    * (M / (2 * w0) - 3 * d2 * a ** 2 / (8 * w0)) + (N / (2 * w0)) ** 2)
            if abs(cond) < 1e-12:
                continue
            assert r.stable[i, j] == (cond > 0 and N > 0)


def test_no_effective_damping_means_nothing_is_stable():
    ctrl = ControllerParams(g1=0.0, g2=0.5, tau_d_T=0.0, tau_v_T=0.0)    # N = 0.109 - 0.34
    r = ms.response(PlantParams(), ctrl, np.linspace(-0.3, 0.3, 31), 'study')
    assert np.all(r.N < 0) and not r.stable.any() and np.isnan(r.max_stable).all()
    assert ms.peak(PlantParams(), ctrl, 'study') == (pytest.approx(math.nan, nan_ok=True),
                                                     math.inf)


def _check_peak(name, plant, variant):
    plant, ctrl = _case(name, plant)
    s_peak, a_peak = ms.peak(plant, ctrl, variant)
    step = 1e-5
    sig = np.arange(s_peak - 0.05, s_peak + 0.05, step)
    a = ms.response(plant, ctrl, sig, variant).amplitude
    i, j = np.unravel_index(np.nanargmax(a), a.shape)
    assert a[i, j] <= a_peak * (1 + 1e-9)
    assert a[i, j] == pytest.approx(a_peak, rel=1e-8)
    assert abs(sig[i] - s_peak) <= 2 * step
    wide = ms.response(plant, ctrl, np.linspace(-0.6, 0.6, 2001), variant).amplitude
    assert np.nanmax(wide) <= a_peak * (1 + 1e-9)


@pytest.mark.parametrize('name, plant', CASES)
def test_study_peak_is_the_maximum_of_the_curve(name, plant):
    # N does not depend on sigma: the backbone point a = |F| / N is the maximum.
    _check_peak(name, plant, 'study')


@pytest.mark.parametrize('name, plant', CASES)
def test_harmonic_balance_peak_is_the_maximum_of_the_curve(name, plant):
    _check_peak(name, plant, 'harmonic_balance')


def test_harmonic_balance_peak_is_within_two_percent_of_the_maximum():
    # What holds today (and keeps holding after the fix above).
    for name, plant in CASES:
        p, ctrl = _case(name, plant)
        s_peak, a_peak = ms.peak(p, ctrl, 'harmonic_balance')
        a = ms.response(p, ctrl, np.linspace(s_peak - 0.1, s_peak + 0.1, 20001),
                        'harmonic_balance').amplitude
        assert np.nanmax(a) == pytest.approx(a_peak, rel=0.02)


def test_coefficients_honour_enabled_and_reject_unknown_variants():
    plant, ctrl = load_scenario('optimal')
    off = with_updates(ctrl, enabled=False)
    zero = with_updates(ctrl, g1=0.0, g2=0.0)
    for variant in ms.VARIANTS:
        a = ms.coefficients(plant, off, [0.0, 0.1], variant)
        b = ms.coefficients(plant, zero, [0.0, 0.1], variant)
        assert all(np.allclose(x, y) for x, y in zip(a, b))
    with pytest.raises(ValueError, match='variant'):
        ms.coefficients(plant, ctrl, 0.0, 'averaging')


def test_critical_gain_check_as_written():
    plant, ctrl = load_scenario('optimal')
    w0, mu = math.sqrt(plant.d1), plant.eta / 2
    lhs = ctrl.g1 ** 2 + (w0 * ctrl.g2) ** 2
    rhs = 4 * w0 ** 2 * mu ** 2 + 9 * plant.d2 ** 2 * plant.f0 ** 4
    got = ms.critical_gain_check(plant, ctrl)
    assert got[0] == pytest.approx(lhs) and got[1] == pytest.approx(rhs)
    assert got[2] == (lhs < rhs)


@pytest.mark.parametrize('g1', [0.2, 0.3])
def test_harmonic_balance_about_the_shifted_equilibrium_tracks_the_orbits(g1):
    """The first-harmonic peak of the exact orbits (continued in sigma) within 7 %."""
    from gear_ros.core import floquet
    plant, ctrl = load_scenario('baseline')
    ctrl = with_updates(ctrl, g1=g1)
    b = floquet.continue_branch(plant, ctrl, (-0.45, 0.3), start_sigma=-0.45, step=0.05,
                                stability=False)
    i = int(np.argmax(b.first_harmonic))
    assert -0.45 < b.sigma[i] < 0.3                          # an interior peak
    _, a_hb = ms.peak(plant, ctrl, 'harmonic_balance')
    assert a_hb == pytest.approx(b.first_harmonic[i], rel=0.07)
    # The forcing is the mesh-stiffness modulation of the shifted static force g(xe).
    M, N, F, gamma = ms.coefficients(plant, ctrl, 0.0, 'harmonic_balance')
    from gear_ros.core.stability import equilibrium
    xe = equilibrium(plant, g1)
    assert F == pytest.approx(plant.f - plant.kf * (plant.d1 * xe + plant.d2 * xe ** 3),
                              abs=1e-14)
