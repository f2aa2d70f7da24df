"""
The study's multiple-scales primary-resonance result, and a harmonic-balance check of it.

Both give the steady amplitude ``a`` of primary resonance through

    a^2 [ (M - gamma a^2)^2 + N^2 ] = F^2                           (cubic in z = a^2)

with a branch stable when ``N > 0`` and ``(M - 3 gamma a^2)(M - gamma a^2) + N^2 > 0``.

``variant='study'`` is the study's formula exactly as written (``MODEL.md``)::

    M = 2 w0 sigma - 3 d2 f0^2 + g2 w0 sin(w0 tau_v) + g1 cos(w0 tau_d)
    N = 2 w0 mu - w0 g2 cos(w0 tau_v) + g1 sin(w0 tau_d),   mu = eta / 2
    F = f0 w0^2 kf - f,   gamma = 3 d2 / 4,   w0 = sqrt(d1)

Expanding its sextic, ``a^6 - 8M/(3 d2) a^4 + 16/(9 d2^2) (M^2 + N^2) a^2 - 16/(9 d2^2) F^2``,
gives the same polynomial, and the stability condition divided by ``(2 w0)^2`` is the study's.

``variant='harmonic_balance'`` is ours: one harmonic about the feedback-shifted equilibrium
``xe`` (``(d1 - g1) xe + d2 xe^3 = f0``; ``xe = x_s`` without displacement feedback), at the
forcing frequency ``w`` instead of ``w0``, with the quadratic term that the static load creates
(``3 d2 xe y^2``) folded into the cubic coefficient through the mean and second harmonic it
drives::

    k = d1 + 3 d2 xe^2,  M = w^2 - k + g1 cos(w tau_d) + g2 w sin(w tau_v)
    N = eta w + g1 sin(w tau_d) - g2 w cos(w tau_v),   F = f - kf g(xe) = f - kf (f0 + g1 xe)
    gamma = 3 d2 / 4 - (3 d2 xe)^2 (1 / (k - g1) - 1 / (6 k))

The differences from the study: the static offset enters as ``xe`` (0.464 without feedback)
not ``f0`` (0.215), and the mesh-stiffness modulation acting on the static deflection gives
the forcing ``kf g(xe)``, not ``kf f0 w0^2``. The numerical solution of the full equation
decides between them (``gear-ros claims``).
"""
from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import brentq

VARIANTS = ('study', 'harmonic_balance')


@dataclass(frozen=True)
class Response:
    """Amplitude-frequency response: up to three branches per detuning, ascending."""

    sigma: np.ndarray
    amplitude: np.ndarray          # (n, 3), NaN where a branch does not exist
    stable: np.ndarray             # (n, 3) bool, False where no branch
    M: np.ndarray
    N: np.ndarray
    F: float
    gamma: float
    variant: str

    @property
    def max_stable(self):
        """Largest stable amplitude per detuning (NaN if none)."""
        a = np.where(self.stable, self.amplitude, np.nan)
        with np.errstate(all='ignore'):
            return np.where(np.isnan(a).all(axis=1), np.nan, np.nanmax(
                np.where(np.isnan(a), -np.inf, a), axis=1))


def coefficients(plant, ctrl, sigma, variant='study'):
    """
    Return ``(M, N, F, gamma)``; ``M`` and ``N`` are arrays over ``sigma``.

    The controller's ``enabled`` switch is honoured (disabled: g1 = g2 = 0); saturation is not
    part of the analysis.
    """
    if variant not in VARIANTS:
        raise ValueError(f'variant must be one of {", ".join(VARIANTS)}, got {variant!r}')
    sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
    g1, g2 = (ctrl.g1, ctrl.g2) if ctrl.enabled else (0.0, 0.0)
    tau_d, tau_v = ctrl.tau_d(plant), ctrl.tau_v(plant)
    w0 = plant.omega0
    if variant == 'study':
        mu = plant.eta / 2.0
        M = (2.0 * w0 * sigma - 3.0 * plant.d2 * plant.f0 ** 2
             + g2 * w0 * math.sin(w0 * tau_v) + g1 * math.cos(w0 * tau_d))
        N = np.full_like(sigma, 2.0 * w0 * mu - w0 * g2 * math.cos(w0 * tau_v)
                         + g1 * math.sin(w0 * tau_d))
        return M, N, plant.f0 * w0 ** 2 * plant.kf - plant.f, 0.75 * plant.d2
    from gear_ros.core.stability import equilibrium
    xe = equilibrium(plant, g1)
    k = plant.d1 + 3.0 * plant.d2 * xe ** 2
    w = w0 + sigma
    M = w ** 2 - k + g1 * np.cos(w * tau_d) + g2 * w * np.sin(w * tau_v)
    N = plant.eta * w + g1 * np.sin(w * tau_d) - g2 * w * np.cos(w * tau_v)
    # Quadratic term 3 d2 xe y^2 eliminated through the mean (static stiffness k - g1, the
    # feedback acts at zero frequency) and the second harmonic (stiffness k - 4 k near w^2 = k).
    alpha2 = 3.0 * plant.d2 * xe
    gamma = 0.75 * plant.d2 - alpha2 ** 2 * (1.0 / (k - g1) - 1.0 / (6.0 * k))
    return M, N, plant.f - plant.kf * (plant.f0 + g1 * xe), gamma


def roots(M, N, F, gamma):
    """
    Positive roots ``a`` of ``a^2 [(M - gamma a^2)^2 + N^2] = F^2``, shape (n, 3), ascending.

    Vectorised through the eigenvalues of the cubic's companion matrices.
    """
    M = np.atleast_1d(np.asarray(M, dtype=float))
    N = np.broadcast_to(np.asarray(N, dtype=float), M.shape)
    out = np.full((M.size, 3), np.nan)
    if gamma == 0.0:
        out[:, 0] = abs(F) / np.sqrt(M ** 2 + N ** 2)
        return out
    # z^3 + c2 z^2 + c1 z + c0 = 0 with z = a^2.
    c2 = -2.0 * M / gamma
    c1 = (M ** 2 + N ** 2) / gamma ** 2
    c0 = np.full_like(M, -F ** 2 / gamma ** 2)
    comp = np.zeros((M.size, 3, 3))
    comp[:, 0, :] = np.stack([-c2, -c1, -c0], axis=1)
    comp[:, 1, 0] = 1.0
    comp[:, 2, 1] = 1.0
    z = np.linalg.eigvals(comp)
    scale = np.maximum(1.0, np.abs(z))
    real = np.where((np.abs(z.imag) <= 1e-7 * scale) & (z.real > 0.0), z.real, np.nan)
    # Polish each real root with two Newton steps on the cubic (eigvals lose digits near
    # double roots), then sort.
    for _ in range(2):
        p = ((real + c2[:, None]) * real + c1[:, None]) * real + c0[:, None]
        dp = (3.0 * real + 2.0 * c2[:, None]) * real + c1[:, None]
        with np.errstate(all='ignore'):
            step = np.where(np.abs(dp) > 1e-300, p / dp, 0.0)
        real = np.where(np.isfinite(step), real - step, real)
    a = np.sort(np.sqrt(real), axis=1)           # NaN sorts last
    out[:, :] = a
    return out


def is_stable(a, M, N, gamma):
    """Stability of steady amplitude(s) ``a`` (NaN -> False)."""
    z = np.asarray(a, dtype=float) ** 2
    M = np.asarray(M, dtype=float)[..., None] if np.ndim(a) > np.ndim(M) else M
    N = np.asarray(N, dtype=float)[..., None] if np.ndim(a) > np.ndim(N) else N
    with np.errstate(invalid='ignore'):
        return (N > 0.0) & ((M - 3.0 * gamma * z) * (M - gamma * z) + N ** 2 > 0.0) & ~np.isnan(z)


def response(plant, ctrl, sigma, variant='study'):
    """Amplitude-frequency response over ``sigma`` (see module docstring)."""
    sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
    M, N, F, gamma = coefficients(plant, ctrl, sigma, variant)
    a = roots(M, N, F, gamma)
    return Response(sigma, a, is_stable(a, M, N, gamma), M, N, F, gamma, variant)


def peak(plant, ctrl, variant='study'):
    """
    Return ``(sigma_peak, a_peak)``: the backbone meets ``a = |F| / N`` (``N > 0``).

    ``(nan, inf)`` when ``N <= 0``: no damping left in the first harmonic, no bounded peak.
    """
    M0, N0, F, gamma = coefficients(plant, ctrl, 0.0, variant)
    if N0[0] <= 0.0 and variant == 'study':
        return math.nan, math.inf
    if variant == 'study':
        a = abs(F) / N0[0]
        return (gamma * a ** 2 - M0[0]) / (2.0 * plant.omega0), a

    def gap(s):
        M, N, _, _ = coefficients(plant, ctrl, s, variant)
        return M[0] - gamma * (F / N[0]) ** 2

    lo, hi = -0.5 * plant.omega0, 0.5 * plant.omega0
    grid = np.linspace(lo, hi, 401)
    vals = np.array([gap(s) for s in grid])
    change = np.nonzero(np.diff(np.sign(vals)))[0]
    if not change.size:
        return math.nan, math.nan
    i = change[np.argmin(np.abs(grid[change]))]
    s = brentq(gap, grid[i], grid[i + 1], xtol=1e-12)
    N = coefficients(plant, ctrl, s, variant)[1][0]
    if N <= 0.0:
        return s, math.inf

    # M and N vary with sigma here: the top of the curve is where dG/dsigma = 0 on G = 0,
    # G = z [(M - gamma z)^2 + N^2] - F^2, i.e. (M - gamma z) M' + N N' = 0.
    def parts(s):
        d = 1e-6
        M, N, _, _ = coefficients(plant, ctrl, [s - d, s, s + d], variant)
        r = N[1] * (N[2] - N[0]) / (M[2] - M[0])
        return M[1], r, F ** 2 / (N[1] ** 2 + r ** 2)

    def top(s):
        M, r, z = parts(s)
        return M - gamma * z + r

    grid = s + np.linspace(-0.1, 0.1, 201)
    vals = np.array([top(g) for g in grid])
    change = np.nonzero(np.diff(np.sign(vals)))[0]
    if not change.size:
        return s, abs(F) / N
    i = change[np.argmin(np.abs(grid[change] - s))]
    s = brentq(top, grid[i], grid[i + 1], xtol=1e-12)
    return s, math.sqrt(parts(s)[2])


def critical_gain_check(plant, ctrl):
    """
    Evaluate the study's quick design check ``g1^2 + (w0 g2)^2 < 4 w0^2 mu^2 + 9 d2^2 f0^4``.

    Returns ``(lhs, rhs, holds)``.
    """
    w0, mu = plant.omega0, plant.eta / 2.0
    lhs = ctrl.g1 ** 2 + (w0 * ctrl.g2) ** 2
    rhs = 4.0 * w0 ** 2 * mu ** 2 + 9.0 * plant.d2 ** 2 * plant.f0 ** 4
    return lhs, rhs, lhs < rhs
