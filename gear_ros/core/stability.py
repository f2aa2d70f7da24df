"""
Exact stability of linear delay equations and of the gear's feedback-shifted equilibrium.

A linear retarded DDE ``z' = A0 z + sum_j A_j z(t - tau_j)`` (``z`` in R^n, delays
``tau_j > 0``) is stable when every root of its characteristic function

    h(lambda) = det(lambda I - A0 - sum_j A_j exp(-lambda tau_j))

has a negative real part. The rightmost roots are found as in DDE-BIFTOOL (Breda, Maset and
Vermiglio): the infinitesimal generator of the solution semigroup is collocated on ``N + 1``
Chebyshev points of ``[-tau_max, 0]``, its eigenvalues approximate the roots, and Newton's method
on ``h`` polishes them. ``N`` is raised until the polished rightmost roots agree between two
resolutions, and every root with ``Re lambda >= 0`` is known to lie in the disc
``|lambda| <= ||A0|| + sum_j ||A_j||`` (spectral norms), which the collocation must resolve.

The gear equation about its equilibrium. With ``f = 0`` and ``kf = 0`` (no forcing, no mesh
stiffness modulation: the time-invariant part of the model) the feedback
``u = g1 x(t - tau_d) + g2 x'(t - tau_v)`` shifts the static equilibrium to ``xe`` with

    (d1 - g1) xe + d2 xe^3 = f0,

and a small deviation ``y = x - xe`` obeys

    y'' + eta y' + k_e y = g1 y(t - tau_d) + g2 y'(t - tau_v),   k_e = d1 + 3 d2 xe^2,

    h(lambda) = lambda^2 + eta lambda + k_e - g1 exp(-lambda tau_d) - g2 lambda exp(-lambda tau_v).

With ``kf > 0`` the equilibrium is not a solution of the full equation (the modulated
stiffness acts on the static deflection); the periodic response and its Floquet multipliers
answer that case. Saturation (``u_max``) is not part of the linearisation.
"""
from dataclasses import dataclass, field
import functools
import math

import numpy as np

DEFAULT_TOL = 1e-10
PARAMETERS = ('g1', 'g2', 'tau_d_T', 'tau_v_T')


@dataclass(frozen=True)
class LinearDDE:
    """
    Linear retarded DDE ``z' = A0 z + sum_j A_j z(t - tau_j)``.

    Parameters
    ----------
    A0 : ndarray, shape (n, n)
        Undelayed coefficient matrix.
    delays : tuple of float
        Delays ``tau_j >= 0``; a zero delay is folded into ``A0``, equal delays are merged.
    coefficients : tuple of ndarray
        ``A_j``, one (n, n) matrix per delay.

    """

    A0: np.ndarray
    delays: tuple = ()
    coefficients: tuple = ()
    _merged: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self):
        A0 = np.atleast_2d(np.asarray(self.A0, dtype=float)).copy()
        n = A0.shape[0]
        if A0.shape != (n, n):
            raise ValueError(f'A0 must be square, got shape {A0.shape}')
        if len(self.delays) != len(self.coefficients):
            raise ValueError('give one coefficient matrix per delay')
        merged = {}
        for tau, A in zip(self.delays, self.coefficients):
            A = np.atleast_2d(np.asarray(A, dtype=float))
            tau = float(tau)
            if A.shape != (n, n):
                raise ValueError(f'delay matrices must be {n}x{n}, got {A.shape}')
            if not (math.isfinite(tau) and tau >= 0.0):
                raise ValueError(f'delays must be finite and >= 0, got {tau!r}')
            if not np.all(np.isfinite(A)):
                raise ValueError('coefficients must be finite')
            if tau == 0.0:
                A0 = A0 + A
            elif np.any(A != 0.0):
                merged[tau] = merged.get(tau, 0.0) + A
        if not np.all(np.isfinite(A0)):
            raise ValueError('A0 must be finite')
        taus = tuple(sorted(merged))
        object.__setattr__(self, '_merged', (A0, taus, tuple(merged[t] for t in taus)))

    @property
    def n(self):
        """Return the state dimension."""
        return self._merged[0].shape[0]

    @property
    def tau_max(self):
        """Return the largest nonzero delay (0 for an ODE)."""
        taus = self._merged[1]
        return taus[-1] if taus else 0.0

    def radius(self, real_part=0.0):
        """
        Return a bound on ``|lambda|`` of every root with ``Re lambda >= real_part``.

        Notes
        -----
        A root satisfies ``lambda v = (A0 + sum_j A_j exp(-lambda tau_j)) v``, hence
        ``|lambda| <= ||A0|| + sum_j ||A_j|| exp(-real_part tau_j)`` (spectral norms).

        """
        A0, taus, mats = self._merged
        return float(np.linalg.norm(A0, 2) + sum(
            np.linalg.norm(A, 2) * math.exp(-real_part * t) for t, A in zip(taus, mats)))

    def delta(self, lam):
        """
        Return ``Delta(lambda)`` and ``Delta'(lambda)``, shape (m, n, n), for roots ``lam``.

        ``Delta(lambda) = lambda I - A0 - sum_j A_j exp(-lambda tau_j)``.
        """
        A0, taus, mats = self._merged
        lam = np.atleast_1d(np.asarray(lam, dtype=complex))
        eye = np.eye(self.n)
        D = lam[:, None, None] * eye - A0
        dD = np.broadcast_to(eye, D.shape).astype(complex)
        for t, A in zip(taus, mats):
            e = np.exp(-lam * t)[:, None, None]
            D = D - e * A
            dD = dD + (t * e) * A
        return D, dD

    def characteristic(self, lam):
        """Return ``h(lambda) = det Delta(lambda)`` (complex array like ``lam``)."""
        D, _ = self.delta(lam)
        return np.linalg.det(D).reshape(np.shape(lam))

    def newton_step(self, lam):
        """Return ``h / h'`` at ``lam`` (Jacobi's formula ``h'/h = tr(Delta^-1 Delta')``)."""
        D, dD = self.delta(lam)
        if self.n == 1:
            return D[:, 0, 0] / dD[:, 0, 0]
        if self.n == 2:
            a, b, c, d = D[:, 0, 0], D[:, 0, 1], D[:, 1, 0], D[:, 1, 1]
            da, db, dc, dd = dD[:, 0, 0], dD[:, 0, 1], dD[:, 1, 0], dD[:, 1, 1]
            h = a * d - b * c
            dh = da * d + a * dd - db * c - b * dc
            return h / dh
        tr = np.trace(np.linalg.solve(D, dD), axis1=1, axis2=2)
        return 1.0 / tr

    def generator(self, N):
        """
        Return the pseudospectral collocation of the infinitesimal generator, (n(N+1))^2.

        Notes
        -----
        The state is the history ``phi`` on ``[-tau_max, 0]``, sampled at the Chebyshev points
        ``theta_k = tau_max (cos(pi k / N) - 1) / 2``, ``k = 0..N`` (``theta_0 = 0``). Rows
        ``k >= 1`` differentiate the interpolant, ``phi'(theta_k)``; row ``k = 0`` is the
        equation, ``A0 phi(0) + sum_j A_j phi(-tau_j)``, with ``phi(-tau_j)`` read off the
        interpolant by barycentric Lagrange weights.

        """
        A0, taus, mats = self._merged
        n = self.n
        if not taus:
            return A0.copy()
        tau = taus[-1]
        x, Dx = chebyshev(N)
        out = np.kron(Dx * (2.0 / tau), np.eye(n))
        top = np.zeros((n, n * (N + 1)))
        top[:, :n] = A0
        for t, A in zip(taus, mats):
            w = lagrange_row(N, 1.0 - 2.0 * t / tau)
            top += np.kron(w[None, :], A)
        out[:n, :] = top
        return out


@functools.lru_cache(maxsize=64)
def chebyshev(N):
    """
    Return the Chebyshev-Lobatto points ``x_k = cos(pi k / N)`` and differentiation matrix.

    Trefethen's ``cheb`` (Spectral Methods in MATLAB), diagonal by negative row sums.
    """
    if N < 1:
        raise ValueError(f'N must be >= 1, got {N}')
    k = np.arange(N + 1)
    x = np.cos(np.pi * k / N)
    c = np.where((k == 0) | (k == N), 2.0, 1.0) * (-1.0) ** k
    X = x[:, None] - x[None, :]
    D = np.outer(c, 1.0 / c) / (X + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    x.setflags(write=False)
    D.setflags(write=False)
    return x, D


def lagrange_row(N, s):
    """Return the Lagrange interpolation weights at ``s`` in [-1, 1] on the Chebyshev points."""
    x, _ = chebyshev(N)
    hit = np.nonzero(np.abs(x - s) < 1e-15)[0]
    w = np.zeros(N + 1)
    if hit.size:
        w[hit[0]] = 1.0
        return w
    k = np.arange(N + 1)
    b = np.where((k == 0) | (k == N), 0.5, 1.0) * (-1.0) ** k
    q = b / (s - x)
    return q / q.sum()


@dataclass(frozen=True)
class Spectrum:
    """
    Rightmost characteristic roots of a linear DDE.

    Attributes
    ----------
    roots : ndarray of complex
        Polished roots, rightmost first (conjugate pairs both listed, positive imaginary part
        first).
    n_unstable : int
        Number of roots with ``Re lambda > 0``, multiplicity counted once per listed root.
    N : int
        Collocation resolution of the accepted result.
    converged : bool
        The polished rightmost roots agreed to ``tol`` at ``N`` and a finer resolution, and
        the disc holding every root right of the axis was resolved.
    discrepancy : float
        Largest difference between the two resolutions' polished rightmost roots.
    residual : float
        Largest ``|h(lambda)|`` over the returned roots, relative to ``1 + |lambda|^n``.
    message : str
        What was checked, in words.

    """

    roots: np.ndarray
    n_unstable: int
    N: int
    converged: bool
    discrepancy: float
    residual: float
    message: str

    @property
    def rightmost(self):
        """Return the rightmost root (``nan`` when none was found)."""
        return self.roots[0] if self.roots.size else complex(math.nan, math.nan)

    @property
    def abscissa(self):
        """Return the spectral abscissa ``max Re lambda``."""
        return float(self.rightmost.real)

    @property
    def stable(self):
        """Return True when every root lies left of the imaginary axis."""
        return self.n_unstable == 0 and self.abscissa < 0.0


def polish(system, lam, tol=1e-14, maxiter=40):
    """
    Newton's method on the characteristic function from the guesses ``lam``.

    Returns
    -------
    roots : ndarray of complex
        Polished values (same shape as ``lam``).
    ok : ndarray of bool
        True where the last Newton step fell below ``tol (1 + |lambda|)``.

    """
    lam = np.atleast_1d(np.asarray(lam, dtype=complex)).copy()
    ok = np.zeros(lam.shape, dtype=bool)
    active = np.ones(lam.shape, dtype=bool)
    for _ in range(maxiter):
        if not active.any():
            break
        with np.errstate(all='ignore'):
            step = system.newton_step(lam[active])
        step = np.where(np.isfinite(step), step, 0.0)
        lam[active] -= step
        done = np.abs(step) <= tol * (1.0 + np.abs(lam[active]))
        idx = np.nonzero(active)[0]
        ok[idx[done]] = True
        active[idx[done]] = False
    return lam, ok


def _initial_N(system):
    """Resolution that resolves the disc of roots right of the axis (a heuristic start)."""
    return int(min(400, max(12, math.ceil(0.75 * system.radius() * system.tau_max) + 12)))


def _candidates(system, N, count):
    """Collocation eigenvalues, polished, deduplicated, rightmost first."""
    ev = np.linalg.eigvals(system.generator(N))
    if system.tau_max == 0.0:
        return np.sort_complex(ev)[::-1], ev
    # Eigenvalues the collocation resolves: modulus well inside the Chebyshev resolution.
    trust = max(system.radius(), 0.25 * N / system.tau_max)
    ev = ev[np.abs(ev) <= 2.0 * trust]
    ev = ev[np.argsort(-ev.real, kind='stable')][:max(2 * count, 8)]
    roots, ok = polish(system, ev)
    roots = roots[ok]
    return _unique(roots), ev


def _unique(roots, tol=1e-8):
    roots = roots[np.argsort(-roots.real, kind='stable')]
    kept = []
    for r in roots:
        if all(abs(r - k) > tol * (1.0 + abs(r)) for k in kept):
            kept.append(r)
    kept = np.array(kept, dtype=complex)
    # Rightmost first; within equal real parts (a conjugate pair) positive imaginary first.
    order = np.lexsort((-kept.imag, -np.round(kept.real, 10))) if kept.size else []
    return kept[order]


def rightmost_roots(system, count=6, tol=DEFAULT_TOL, N=None, max_N=400):
    """
    Rightmost characteristic roots of ``system`` with a convergence check.

    Parameters
    ----------
    system : LinearDDE
        The equation.
    count : int
        How many rightmost roots to return (at least every root right of the axis).
    tol : float
        Agreement demanded between two resolutions.
    N : int, optional
        Starting resolution (default from the root bound and the largest delay).
    max_N : int
        Largest resolution tried.

    Returns
    -------
    Spectrum

    Notes
    -----
    At resolution ``N`` the generator's eigenvalues are polished by Newton's method; the
    resolution is raised by half until the ``count`` rightmost polished roots (and every root
    right of the axis) agree with the previous resolution's to ``tol``.

    """
    if count < 1:
        raise ValueError(f'count must be >= 1, got {count}')
    if system.tau_max == 0.0:
        ev = np.linalg.eigvals(system.generator(1))
        roots = _unique(ev.astype(complex))
        res = _residual(system, roots)
        return Spectrum(roots[:count], int(np.sum(roots.real > 0.0)), 0, True, 0.0, res,
                        'no delay: eigenvalues of A0')
    N = _initial_N(system) if N is None else int(N)
    prev, _ = _candidates(system, N, count)
    diff = math.inf
    while True:
        N_next = min(max_N, int(math.ceil(N * 1.5)))
        roots, _ = _candidates(system, N_next, count)
        diff = _set_distance(prev, roots, count)
        if diff <= tol * (1.0 + np.max(np.abs(roots[:count]), initial=0.0)) or N_next == max_N:
            break
        prev, N = roots, N_next
    converged = diff <= tol * (1.0 + np.max(np.abs(roots[:count]), initial=0.0))
    n_unstable = int(np.sum(roots.real > 0.0))
    out = roots[:max(count, n_unstable)]
    res = _residual(system, out)
    msg = (f'collocation N = {N} and {N_next}: rightmost {out.size} polished roots agree to '
           f'{diff:.1e}' + ('' if converged else f' (not {tol:.0e}: not converged)'))
    return Spectrum(out, n_unstable, N_next, bool(converged), float(diff), res, msg)


def _set_distance(a, b, count):
    """Largest distance from each of the ``count`` first roots of either set to the other."""
    if a.size == 0 or b.size == 0:
        return 0.0 if a.size == b.size else math.inf
    a, b = a[:count], b[:count]
    if a.size != b.size:
        return math.inf
    d = np.abs(a[:, None] - b[None, :])
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def _residual(system, roots):
    if roots.size == 0:
        return 0.0
    h = np.abs(system.characteristic(roots))
    return float(np.max(h / (1.0 + np.abs(roots) ** system.n)))


def argument_count(system, real_part=0.0, points=4096, max_points=2 ** 20):
    """
    Count the roots with ``Re lambda > real_part`` by the argument principle.

    Parameters
    ----------
    system : LinearDDE
        The equation.
    real_part : float
        Abscissa of the contour's straight side.
    points : int
        Starting number of contour samples; doubled until every phase step is below pi/4.
    max_points : int
        Largest number of samples.

    Returns
    -------
    int
        The winding number of ``h`` around 0 along the boundary of the half-disc
        ``Re lambda > real_part``, ``|lambda - real_part| < R`` with ``R`` beyond
        :meth:`LinearDDE.radius` (so the half-disc holds every such root).

    Notes
    -----
    Independent of the collocation: it evaluates ``h`` only. A root on the contour makes the
    count ill-defined (``ValueError``).

    """
    R = 1.5 * system.radius(real_part) + 1.0
    n = int(points)
    while True:
        s = np.linspace(0.0, 1.0, n + 1)
        # Straight side from real_part - iR to real_part + iR, then the arc back.
        seg = real_part + 1j * R * (2.0 * s - 1.0)
        arc = real_part + R * np.exp(1j * np.pi * (0.5 - s[1:]))
        z = np.concatenate([seg, arc])
        h = system.characteristic(z)
        if np.any(np.abs(h) == 0.0):
            raise ValueError('a root lies on the contour')
        dphi = np.angle(h[1:] / h[:-1])
        if np.max(np.abs(dphi)) < np.pi / 4 or n >= max_points:
            break
        n *= 2
    if np.max(np.abs(dphi)) >= np.pi / 4:
        raise ValueError('contour too coarse: a root lies on or near the contour')
    return int(round(-dphi.sum() / (2.0 * np.pi)))


# ----------------------------------------------------------------------------------------------
# The gear equation about its feedback-shifted equilibrium.


def feedback_gains(ctrl):
    """Return ``(g1, g2)`` as the plant sees them (0, 0 when the controller is disabled)."""
    return (ctrl.g1, ctrl.g2) if ctrl.enabled else (0.0, 0.0)


def equilibrium(plant, g1):
    """
    Return the feedback-shifted equilibrium ``xe``: ``(d1 - g1) xe + d2 xe^3 = f0``.

    Parameters
    ----------
    plant : PlantParams
        ``d1``, ``d2``, ``f0`` are used.
    g1 : float
        Displacement feedback gain.

    Returns
    -------
    float
        The equilibrium continued in ``g1`` from the static one (``g1 = 0``, ``g(x_s) = f0``)
        by Newton's method in small steps of ``g1``.

    Raises
    ------
    ValueError
        When the branch folds (tangent stiffness ``d1 - g1 + 3 d2 xe^2`` reaches 0) before
        ``g1``.

    """
    d1, d2, f0 = plant.d1, plant.d2, plant.f0
    x = plant.static_x
    steps = max(1, int(math.ceil(abs(g1) / 0.02)))
    for g in np.linspace(0.0, g1, steps + 1)[1:]:
        for _ in range(60):
            r = (d1 - g) * x + d2 * x ** 3 - f0
            dr = d1 - g + 3.0 * d2 * x ** 2
            if abs(dr) < 1e-12:
                raise ValueError(f'the equilibrium branch folds at g1 = {g:.4g}')
            dx = r / dr
            x -= dx
            if abs(dx) <= 1e-15 * (1.0 + abs(x)):
                break
        else:
            raise ValueError(f'no equilibrium found at g1 = {g:.4g} (branch folds)')
    return float(x)


def linearise(plant, ctrl, xe=None):
    """
    Return the linearisation about the feedback-shifted equilibrium as a :class:`LinearDDE`.

    State ``z = (y, y')``, ``y = x - xe``; ``kf`` and ``f`` are ignored (see module notes).
    """
    g1, g2 = feedback_gains(ctrl)
    xe = equilibrium(plant, g1) if xe is None else xe
    ke = plant.d1 + 3.0 * plant.d2 * xe ** 2
    A0 = np.array([[0.0, 1.0], [-ke, -plant.eta]])
    Ad = np.array([[0.0, 0.0], [g1, 0.0]])
    Av = np.array([[0.0, 0.0], [0.0, g2]])
    return LinearDDE(A0, (ctrl.tau_d(plant), ctrl.tau_v(plant)), (Ad, Av))


@dataclass(frozen=True)
class EquilibriumStability:
    """Equilibrium, its linearisation's stiffness and the rightmost characteristic roots."""

    xe: float
    ke: float
    spectrum: Spectrum

    @property
    def stable(self):
        """Return True when the equilibrium is asymptotically stable."""
        return self.spectrum.stable


def equilibrium_stability(plant, ctrl, count=6, tol=DEFAULT_TOL):
    """Rightmost roots of the gear equation linearised about its feedback-shifted equilibrium."""
    xe = equilibrium(plant, feedback_gains(ctrl)[0])
    system = linearise(plant, ctrl, xe)
    ke = plant.d1 + 3.0 * plant.d2 * xe ** 2
    return EquilibriumStability(xe, ke, rightmost_roots(system, count=count, tol=tol))


def gear_characteristic(lam, eta, ke, g1, g2, tau_d, tau_v):
    """Return ``h`` and ``dh/dlambda`` of the gear quasi-polynomial (all arguments broadcast)."""
    ed = np.exp(-lam * tau_d)
    ev = np.exp(-lam * tau_v)
    h = lam * lam + eta * lam + ke - g1 * ed - g2 * lam * ev
    dh = 2.0 * lam + eta + g1 * tau_d * ed - g2 * ev + g2 * tau_v * lam * ev
    return h, dh


__all__ = ['EquilibriumStability', 'LinearDDE', 'PARAMETERS', 'Spectrum', 'argument_count',
           'chebyshev', 'equilibrium', 'equilibrium_stability', 'feedback_gains',
           'gear_characteristic', 'lagrange_row', 'linearise', 'polish', 'rightmost_roots']
