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
    _norms: tuple = field(init=False, repr=False, compare=False, default=())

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
        mats = tuple(merged[t] for t in taus)
        object.__setattr__(self, '_merged', (A0, taus, mats))
        object.__setattr__(self, '_norms', tuple(float(np.linalg.norm(A, 2))
                                                 for A in (A0,) + mats))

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
        taus, norms = self._merged[1], self._norms
        return float(norms[0] + sum(n * math.exp(-real_part * t)
                                    for t, n in zip(taus, norms[1:])))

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
        try:
            tr = np.trace(np.linalg.solve(D, dD), axis1=1, axis2=2)
        except np.linalg.LinAlgError:            # some lambda is a root to machine precision
            tr = np.empty(D.shape[0], dtype=complex)
            for i in range(D.shape[0]):
                try:
                    tr[i] = np.trace(np.linalg.solve(D[i], dD[i]))
                except np.linalg.LinAlgError:
                    tr[i] = np.inf               # step 0: it is already a root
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
    """
    Polished collocation eigenvalues, rightmost first, and the disc they are trusted in.

    The disc ``|lambda| <= 2 max(radius, N / (4 tau_max))`` holds every root right of the
    axis and the eigenvalues the Chebyshev collocation resolves at ``N``.
    """
    ev = np.linalg.eigvals(system.generator(N))
    disc = 2.0 * max(system.radius(), 0.25 * N / system.tau_max)
    ev = ev[np.abs(ev) <= disc]
    ev = ev[np.argsort(-ev.real, kind='stable')][:max(2 * count, 8)]
    # Newton from a resolved eigenvalue converges in a few steps; the rest are spurious.
    roots, ok = polish(system, ev, maxiter=12)
    roots = _unique(roots[ok])
    return roots[np.abs(roots) <= disc], disc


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
        How many rightmost roots to return at most (always every root right of the axis);
        fewer when fewer lie in the disc the collocation resolves (see Notes).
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
    resolution is raised by half until the ``count`` rightmost polished roots agree with the
    previous resolution's to ``tol``, compared inside 0.8 times the disc the coarser resolution
    resolves, ``|lambda| <= 2 max(radius, N / (4 tau_max))``. That disc always holds every root
    right of the axis (:meth:`LinearDDE.radius`); only roots inside it are returned.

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
    prev, disc = _candidates(system, N, count)
    diff = math.inf
    while True:
        N_next = min(max_N, int(math.ceil(N * 1.5)))
        roots, disc_next = _candidates(system, N_next, count)
        # Compare inside the coarser resolution's disc (with a margin against edge flicker).
        inner = 0.8 * disc
        roots = roots[np.abs(roots) <= inner]
        diff = _set_distance(prev[np.abs(prev) <= inner], roots, count)
        if diff <= tol * (1.0 + np.max(np.abs(roots[:count]), initial=0.0)) or N_next == max_N:
            break
        prev, N, disc = roots, N_next, disc_next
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


# ----------------------------------------------------------------------------------------------
# Many settings at once: stability charts and margins.


def lagrange_rows(N, s):
    """Return Lagrange weights at each of the points ``s`` (shape (K,)), shape (K, N + 1)."""
    x, _ = chebyshev(N)
    s = np.asarray(s, dtype=float)
    k = np.arange(N + 1)
    b = np.where((k == 0) | (k == N), 0.5, 1.0) * (-1.0) ** k
    d = s[:, None] - x[None, :]
    hit = np.abs(d) < 1e-15
    with np.errstate(divide='ignore', invalid='ignore'):
        q = b / d
        w = q / q.sum(axis=1, keepdims=True)
    rows = hit.any(axis=1)
    w[rows] = hit[rows].astype(float)
    return w


def _equilibria(plant, g1):
    """Feedback-shifted equilibria for an array of ``g1`` (continued per distinct value)."""
    g1 = np.asarray(g1, dtype=float)
    values, inverse = np.unique(g1, return_inverse=True)
    xe = np.array([equilibrium(plant, float(g)) for g in values])
    return xe[inverse].reshape(g1.shape)


def _xe_near(plant, g1, x):
    """Newton on ``(d1 - g1) x + d2 x^3 = f0`` from nearby equilibria ``x`` (vectorised)."""
    x = np.array(x, dtype=float)
    for _ in range(30):
        r = (plant.d1 - g1) * x + plant.d2 * x ** 3 - plant.f0
        dx = r / (plant.d1 - g1 + 3.0 * plant.d2 * x ** 2)
        x = x - dx
        if np.all(np.abs(dx) <= 1e-15 * (1.0 + np.abs(x))):
            break
    return x


def _settings(plant, ctrl, size, updates):
    """Arrays ``g1, g2, tau_d, tau_v`` (time units) of ``size`` settings with ``updates``."""
    g1, g2 = feedback_gains(ctrl)
    base = {'g1': g1, 'g2': g2, 'tau_d_T': ctrl.tau_d_T, 'tau_v_T': ctrl.tau_v_T}
    unknown = sorted(set(updates) - set(PARAMETERS))
    if unknown:
        raise ValueError(f'unknown chart parameter(s) {", ".join(unknown)} (known: '
                         f'{", ".join(PARAMETERS)})')
    out = {k: np.broadcast_to(np.asarray(updates.get(k, v), dtype=float), (size,)).copy()
           for k, v in base.items()}
    if not ctrl.enabled and ({'g1', 'g2'} & set(updates)):
        raise ValueError('the controller is disabled: enable it to vary g1 or g2')
    if np.any(out['tau_d_T'] < 0.0) or np.any(out['tau_v_T'] < 0.0):
        raise ValueError('delays must be >= 0')
    return out['g1'], out['g2'], out['tau_d_T'] * plant.period, out['tau_v_T'] * plant.period


def _gear_newton(eta, ke, g1, g2, tau_d, tau_v, lam, maxiter=40, tol=1e-14):
    lam = np.array(lam, dtype=complex)
    ok = np.zeros(lam.shape, dtype=bool)
    for _ in range(maxiter):
        with np.errstate(all='ignore'):
            h, dh = gear_characteristic(lam, eta, ke, g1, g2, tau_d, tau_v)
            step = h / dh
        step = np.where(np.isfinite(step) & ~ok, step, 0.0)
        lam = lam - step
        ok |= np.abs(step) <= tol * (1.0 + np.abs(lam))
        if ok.all():
            break
    return lam, ok


@dataclass(frozen=True)
class BatchSpectrum:
    """Rightmost polished roots of many gear settings (see :func:`batch_roots`)."""

    roots: np.ndarray          # (K, keep) complex, rightmost first; nan where none
    abscissa: np.ndarray       # (K,) max Re lambda
    n_unstable: np.ndarray     # (K,) distinct roots with Re lambda > 0
    xe: np.ndarray             # (K,) equilibria
    N: int


def batch_roots(plant, ctrl, size, updates, N=None, keep=12):
    """
    Rightmost characteristic roots of ``size`` gear settings in one batched computation.

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The setting every case starts from.
    size : int
        Number of cases.
    updates : dict
        Arrays (or scalars) of any of ``g1``, ``g2``, ``tau_d_T``, ``tau_v_T``.
    N : int, optional
        Collocation resolution for every case; default :func:`chart_resolution` of the
        largest ``gear_root_bound * tau_max`` among the cases.
    keep : int
        Roots kept per case.

    Returns
    -------
    BatchSpectrum

    """
    g1, g2, tau_d, tau_v = _settings(plant, ctrl, size, updates)
    xe = _equilibria(plant, g1)
    ke = plant.d1 + 3.0 * plant.d2 * xe ** 2
    tmax = np.maximum(tau_d, tau_v)
    ode = tmax == 0.0
    tmax = np.where(ode, 1.0, tmax)
    bound = gear_root_bound(plant.eta, ke, g1, g2)
    if N is None:
        N = chart_resolution(bound * np.where(ode, 0.0, tmax))
    lam = np.empty((size, keep), dtype=complex)
    pool = _pool()
    chunks = [slice(i, min(size, i + CHUNK)) for i in range(0, size, CHUNK)]
    parts = pool.map(lambda sl: _batch_chunk(plant.eta, ke[sl], g1[sl], g2[sl], tau_d[sl],
                                             tau_v[sl], tmax[sl], bound[sl], N, keep), chunks)
    for sl, part in zip(chunks, parts):
        lam[sl] = part
    with np.errstate(invalid='ignore'):
        n_u = np.sum(lam.real > 0.0, axis=1)
    return BatchSpectrum(lam, np.nanmax(np.where(np.isnan(lam.real), -np.inf, lam.real), axis=1),
                         n_u, xe, N)


CHUNK = 256


@functools.lru_cache(maxsize=1)
def _pool():
    from concurrent.futures import ThreadPoolExecutor
    import os
    return ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)))


def gear_root_bound(eta, ke, g1, g2):
    """
    Return a bound on ``|lambda|`` of every gear root with ``Re lambda >= 0``.

    Notes
    -----
    There ``|exp(-lambda tau)| <= 1``, so ``|lambda|^2 - eta |lambda| - |k_e|
    <= |g1| + |g2| |lambda|``: ``|lambda|`` is at most the positive root of
    ``r^2 - (eta + |g2|) r - (|k_e| + |g1|)``.

    """
    b = eta + np.abs(g2)
    return 0.5 * (b + np.sqrt(b * b + 4.0 * (np.abs(ke) + np.abs(g1))))


def chart_resolution(bound_times_delay):
    """Collocation resolution used for a batch: resolves ``|lambda| tau_max`` up to the max."""
    return int(min(200, max(16, math.ceil(0.75 * np.max(bound_times_delay, initial=0.0)) + 14)))


def _batch_chunk(eta, ke, g1, g2, tau_d, tau_v, tmax, bound, N, keep):
    """Collocate, solve and polish one chunk of cases (rows of the batch)."""
    size = ke.size
    x, Dx = chebyshev(N)
    m = 2 * (N + 1)
    G = np.empty((size, m, m))
    G[:] = np.kron(Dx, np.eye(2))
    G *= (2.0 / tmax)[:, None, None]
    G[:, :2, :] = 0.0
    G[:, 0, 1] = 1.0
    G[:, 1, 0] = -ke
    G[:, 1, 1] = -eta
    G[:, 1, 0::2] += g1[:, None] * lagrange_rows(N, 1.0 - 2.0 * tau_d / tmax)
    G[:, 1, 1::2] += g2[:, None] * lagrange_rows(N, 1.0 - 2.0 * tau_v / tmax)
    ev = np.linalg.eigvals(G)
    trust = np.maximum(2.0 * bound, 0.25 * N / tmax)
    re = np.where(np.abs(ev) <= trust[:, None], ev.real, -np.inf)
    idx = np.argsort(-re, axis=1)[:, :keep]
    cand = np.take_along_axis(ev, idx, axis=1)
    valid = np.isfinite(np.take_along_axis(re, idx, axis=1))
    col = (slice(None), None)
    lam, ok = _gear_newton(eta, ke[col], g1[col], g2[col], tau_d[col], tau_v[col], cand)
    lam = np.where(valid & ok, lam, complex(math.nan, math.nan))
    # Distinct roots per case, rightmost first.
    key = np.where(np.isnan(lam.real), -np.inf, np.round(lam.real, 9))
    order = np.lexsort((-np.round(lam.imag, 9), -key), axis=1)
    lam = np.take_along_axis(lam, order, axis=1)
    dup = np.zeros(lam.shape, dtype=bool)
    for j in range(1, keep):
        near = np.abs(lam[:, j:j + 1] - lam[:, :j]) <= 1e-8 * (1.0 + np.abs(lam[:, j:j + 1]))
        dup[:, j] = np.any(near, axis=1)
    lam = np.where(dup, complex(math.nan, math.nan), lam)
    key = np.where(np.isnan(lam.real), -np.inf, lam.real)
    order = np.argsort(-key, axis=1, kind='stable')
    return np.take_along_axis(lam, order, axis=1)


def _gear_arrays(plant, ctrl, size, updates):
    g1, g2, tau_d, tau_v = _settings(plant, ctrl, size, updates)
    xe = _equilibria(plant, g1)
    ke = plant.d1 + 3.0 * plant.d2 * xe ** 2
    return g1, g2, tau_d, tau_v, xe, ke


def _axis_limit(eta, ke, g1, g2):
    """``W`` with ``|h(i w) + w^2| < w^2 / 2`` for every ``w >= W`` (so arg h stays near pi)."""
    b = eta + np.abs(g2)
    return b + np.sqrt(b * b + 2.0 * (np.abs(ke) + np.abs(g1))) + 1e-3


def _winding_counts(eta, ke, g1, g2, tau_d, tau_v, max_refine=3):
    """Roots right of the axis from the phase of ``h(i w)``, ``0 <= w <= W``; -1: on the axis."""
    W = _axis_limit(eta, ke, g1, g2)
    out = np.full(ke.shape, -1, dtype=int)
    todo = np.arange(ke.size)
    M = int(max(64, np.ceil(np.max(W * np.maximum(tau_d, tau_v), initial=0.0) / 0.2) + 64))
    for _ in range(max_refine + 1):
        if todo.size == 0:
            break
        col = (todo, None)
        w = W[todo, None] * np.linspace(0.0, 1.0, M)[None, :]
        h, _ = gear_characteristic(1j * w, eta, ke[col], g1[col], g2[col], tau_d[col],
                                   tau_v[col])
        with np.errstate(all='ignore'):
            dphi = np.angle(h[:, 1:] / h[:, :-1])
        good = np.all(np.abs(dphi) < np.pi / 3, axis=1) & np.all(h != 0.0, axis=1)
        arg = np.angle(h[:, :1]) + np.cumsum(dphi, axis=1)[:, -1:]
        start = np.angle(h[:, 0])
        end = arg[:, 0]
        # The limit arg h(i inf) is pi + 2 pi m, within pi / 6 of arg h(i W).
        limit = np.pi + 2.0 * np.pi * np.round((end - np.pi) / (2.0 * np.pi))
        count = np.round(1.0 - (limit - start) / np.pi).astype(int)
        ok = good & (count >= 0)
        out[todo[ok]] = count[ok]
        todo = todo[~ok]
        M *= 2
    return out


def unstable_counts(plant, ctrl, size, updates):
    """
    Count the characteristic roots right of the imaginary axis for many gear settings.

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The setting every case starts from.
    size : int
        Number of cases.
    updates : dict
        Arrays (or scalars) of any of ``g1``, ``g2``, ``tau_d_T``, ``tau_v_T``.

    Returns
    -------
    ndarray of int, shape (size,)
        The count of roots with ``Re lambda > 0``.

    Notes
    -----
    The argument principle on the right half-plane for the retarded quasi-polynomial ``h``
    of degree 2: ``Z = 1 - Delta arg h(i w) / pi`` over ``0 <= w < inf``. Beyond ``W``
    (:func:`_axis_limit`) ``h(i w) = -w^2 (1 + e)`` with ``|e| < 1/2``, which fixes the
    limit; on ``[0, W]`` the phase is sampled until every step is below ``pi / 3``.
    Independent of the collocation (it evaluates ``h`` on the axis only), except for cases with
    a root so near the axis that the sampling cannot resolve the phase: those take the count
    of :func:`batch_roots` (collocation, Newton-polished roots).

    """
    g1, g2, tau_d, tau_v, xe, ke = _gear_arrays(plant, ctrl, size, updates)
    out = np.empty(size, dtype=int)
    for i in range(0, size, 2048):
        sl = slice(i, min(size, i + 2048))
        out[sl] = _winding_counts(plant.eta, ke[sl], g1[sl], g2[sl], tau_d[sl], tau_v[sl])
    near = np.nonzero(out < 0)[0]
    if near.size:
        # A root within sampling of the axis: count the polished collocation roots instead.
        upd = {k: np.broadcast_to(np.asarray(v, dtype=float), (size,))[near]
               for k, v in updates.items()}
        out[near] = batch_roots(plant, ctrl, near.size, upd).n_unstable
    return out


def _edge_h(plant, ctrl, names, pa, pb, xa, s, omega):
    """``h(i omega)`` at ``p = pa + s (pb - pa)`` (arrays over edges)."""
    T = plant.period
    g1, g2 = feedback_gains(ctrl)
    vals = {'g1': g1, 'g2': g2, 'tau_d_T': ctrl.tau_d_T, 'tau_v_T': ctrl.tau_v_T}
    vals = {k: np.full(s.shape, float(v)) for k, v in vals.items()}
    extra = (None,) * (s.ndim - 1)
    for k, name in enumerate(names):
        a, b = pa[(slice(None), k) + extra], pb[(slice(None), k) + extra]
        vals[name] = a + s * (b - a)
    xa = np.broadcast_to(xa[(slice(None),) + extra], s.shape)
    xe = _xe_near(plant, vals['g1'], xa) if 'g1' in names else xa
    ke = plant.d1 + 3.0 * plant.d2 * xe ** 2
    h, dh = gear_characteristic(1j * omega, plant.eta, ke, vals['g1'], vals['g2'],
                                vals['tau_d_T'] * T, vals['tau_v_T'] * T)
    return h, dh


def crossings(plant, ctrl, names, pa, pb, maxiter=30):
    """
    Points where a characteristic root crosses the imaginary axis on segments ``pa -> pb``.

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        Fixed values of the other parameters.
    names : sequence of str
        The parameters that vary (from ``g1``, ``g2``, ``tau_d_T``, ``tau_v_T``).
    pa, pb : ndarray, shape (E, len(names))
        Segment ends (the stability count should differ between them).
    maxiter : int
        Newton iterations at most.

    Returns
    -------
    s : ndarray
        Fraction along each segment of the crossing (NaN where none was found in [0, 1]).
    omega : ndarray
        Crossing frequency ``omega >= 0``: ``h(i omega) = 0`` there.

    Notes
    -----
    Newton's method on the complex equation ``h(i omega; p(s)) = 0`` in the two real
    unknowns ``(omega, s)``, from the minimum of ``|h| / (1 + omega^2)`` over a sample grid.

    """
    pa = np.atleast_2d(np.asarray(pa, dtype=float))
    pb = np.atleast_2d(np.asarray(pb, dtype=float))
    E = pa.shape[0]
    if E == 0:
        return np.zeros(0), np.zeros(0)
    names = list(names)
    size = E
    upd_a = {n: pa[:, k] for k, n in enumerate(names)}
    upd_b = {n: pb[:, k] for k, n in enumerate(names)}
    ga, g2a, tda, tva, xa, kea = _gear_arrays(plant, ctrl, size, upd_a)
    gb, g2b, tdb, tvb, _, keb = _gear_arrays(plant, ctrl, size, upd_b)
    W = np.maximum(_axis_limit(plant.eta, kea, ga, g2a), _axis_limit(plant.eta, keb, gb, g2b))
    tmax = np.maximum.reduce([tda, tva, tdb, tvb])
    M = int(max(64, np.ceil(np.max(W * tmax, initial=0.0) / 0.1) + 64))
    S = np.linspace(0.0, 1.0, 17)
    best = np.full(E, np.inf)
    s = np.zeros(E)
    om = np.zeros(E)
    wgrid = np.linspace(0.0, 1.0, M)[None, :] * W[:, None]
    for sv in S:
        sv_arr = np.full(E, sv)
        h, _ = _edge_h(plant, ctrl, names, pa, pb, xa, sv_arr[:, None] * np.ones((1, M)),
                       wgrid)
        score = np.abs(h) / (1.0 + wgrid ** 2)
        j = np.argmin(score, axis=1)
        val = score[np.arange(E), j]
        better = val < best
        best[better], s[better], om[better] = val[better], sv, wgrid[better, j[better]]
    ds = 1e-7
    for _ in range(maxiter):
        h, dh = _edge_h(plant, ctrl, names, pa, pb, xa, s, om)
        hp, _ = _edge_h(plant, ctrl, names, pa, pb, xa, s + ds, om)
        hm, _ = _edge_h(plant, ctrl, names, pa, pb, xa, s - ds, om)
        hw = 1j * dh                                    # d h(i omega) / d omega
        hs = (hp - hm) / (2.0 * ds)
        det = hw.real * hs.imag - hs.real * hw.imag
        with np.errstate(all='ignore'):
            dw = (-h.real * hs.imag + hs.real * h.imag) / det
            dsv = (-hw.real * h.imag + hw.imag * h.real) / det
        dw = np.where(np.isfinite(dw), dw, 0.0)
        dsv = np.where(np.isfinite(dsv), dsv, 0.0)
        om, s = om + dw, s + dsv
        if np.all((np.abs(dw) < 1e-13) & (np.abs(dsv) < 1e-13)):
            break
    h, _ = _edge_h(plant, ctrl, names, pa, pb, xa, s, om)
    bad = ~((np.abs(h) < 1e-9 * (1.0 + om ** 2)) & (s >= -1e-9) & (s <= 1.0 + 1e-9))
    s = np.where(bad, np.nan, np.clip(s, 0.0, 1.0))
    return s, np.where(bad, np.nan, np.abs(om))


@dataclass(frozen=True)
class Chart:
    """
    Stability chart of the equilibrium in a plane of two controller parameters.

    Attributes
    ----------
    names : tuple of str
        ``(x_name, y_name)``.
    x, y : ndarray
        Grid values (``x`` along columns, ``y`` along rows).
    n_unstable : ndarray of int, shape (len(y), len(x))
        Roots right of the axis at each grid point.
    boundary : ndarray, shape (B, 2)
        Points ``(x, y)`` of the stability boundary, refined on the grid edges where the count
        changes (Newton on the crossing condition).
    omega : ndarray, shape (B,)
        Crossing frequency ``omega`` of the root on the axis at each boundary point.
    count_change : ndarray of int, shape (B, 2)
        Counts at the two ends of each refined edge.

    """

    names: tuple
    x: np.ndarray
    y: np.ndarray
    n_unstable: np.ndarray
    boundary: np.ndarray
    omega: np.ndarray
    count_change: np.ndarray

    @property
    def stable(self):
        """Return the boolean stability map (``n_unstable == 0``)."""
        return self.n_unstable == 0


def chart(plant, ctrl, x_name, x_values, y_name, y_values):
    """
    Stability chart of the feedback-shifted equilibrium over ``x_values`` x ``y_values``.

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        Values of every parameter not on the chart.
    x_name, y_name : str
        Two different names from ``g1``, ``g2``, ``tau_d_T``, ``tau_v_T``.
    x_values, y_values : array_like
        Grid values, each strictly increasing.

    Returns
    -------
    Chart

    """
    if x_name == y_name:
        raise ValueError('the two chart parameters must differ')
    for name in (x_name, y_name):
        if name not in PARAMETERS:
            raise ValueError(f'unknown chart parameter {name!r} (known: {", ".join(PARAMETERS)})')
    xv = np.asarray(x_values, dtype=float)
    yv = np.asarray(y_values, dtype=float)
    for v, name in ((xv, x_name), (yv, y_name)):
        if v.ndim != 1 or v.size < 2 or np.any(np.diff(v) <= 0) or not np.all(np.isfinite(v)):
            raise ValueError(f'{name} values must be a strictly increasing 1-D grid of >= 2')
    X, Y = np.meshgrid(xv, yv)
    counts = unstable_counts(plant, ctrl, X.size, {x_name: X.ravel(), y_name: Y.ravel()})
    counts = counts.reshape(X.shape)
    stable = counts == 0
    edges = []
    horiz = stable[:, 1:] != stable[:, :-1]
    for i, j in zip(*np.nonzero(horiz)):
        edges.append(((X[i, j], Y[i, j]), (X[i, j + 1], Y[i, j + 1]),
                      (counts[i, j], counts[i, j + 1])))
    vert = stable[1:, :] != stable[:-1, :]
    for i, j in zip(*np.nonzero(vert)):
        edges.append(((X[i, j], Y[i, j]), (X[i + 1, j], Y[i + 1, j]),
                      (counts[i, j], counts[i + 1, j])))
    if edges:
        pa = np.array([e[0] for e in edges])
        pb = np.array([e[1] for e in edges])
        change = np.array([e[2] for e in edges])
        s, om = crossings(plant, ctrl, (x_name, y_name), pa, pb)
        pts = pa + s[:, None] * (pb - pa)
        keep = np.isfinite(s)
    else:
        pts, om, change, keep = np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2), int), []
    return Chart((x_name, y_name), xv, yv, counts, pts[keep], om[keep], change[keep])


@dataclass(frozen=True)
class Margin:
    """
    Distance from a setting to the stability boundary along one parameter.

    ``below`` / ``above`` are the nearest parameter values where the equilibrium changes
    stability (NaN: none within ``bounds``), ``omega_below`` / ``omega_above`` the crossing
    frequencies there; ``distance`` is the smaller of the two distances (inf if none).
    """

    name: str
    value: float
    below: float
    above: float
    omega_below: float
    omega_above: float
    bounds: tuple

    @property
    def distance(self):
        """Return the distance to the nearer boundary (inf if none within bounds)."""
        d = [abs(self.value - b) for b in (self.below, self.above) if math.isfinite(b)]
        return min(d) if d else math.inf


def margins(plant, ctrl, names=PARAMETERS, samples=801, bounds=None):
    """
    Stability margins of the equilibrium along each of ``names`` (others fixed).

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The setting.
    names : sequence of str
        Parameters to vary one at a time.
    samples : int
        Grid points over each parameter's range, where stability is counted; the first change
        each side of the current value is refined by :func:`crossings`.
    bounds : dict, optional
        ``{name: (lo, hi)}``; default the ``ControllerParams`` field bounds.

    Returns
    -------
    dict
        ``{name: Margin}``. A boundary closer than one grid step to another may be missed
        (two crossings inside one step).

    """
    from gear_ros.core.params import ControllerParams, field_info
    info = field_info(ControllerParams)
    out = {}
    g1, g2 = feedback_gains(ctrl)
    current = {'g1': g1, 'g2': g2, 'tau_d_T': ctrl.tau_d_T, 'tau_v_T': ctrl.tau_v_T}
    for name in names:
        if name not in PARAMETERS:
            raise ValueError(f'unknown parameter {name!r} (known: {", ".join(PARAMETERS)})')
        lo, hi = (bounds or {}).get(name, info[name]['bounds'])
        v0 = current[name]
        grid = np.unique(np.concatenate([np.linspace(lo, hi, samples), [v0]]))
        counts = unstable_counts(plant, ctrl, grid.size, {name: grid})
        stable = counts == 0
        k0 = int(np.searchsorted(grid, v0))
        found = {}
        for side, rng in (('above', range(k0, grid.size - 1)), ('below', range(k0, 0, -1))):
            found[side] = (math.nan, math.nan)
            for k in rng:
                k2 = k + 1 if side == 'above' else k - 1
                if stable[k] != stable[k2]:
                    s, om = crossings(plant, ctrl, [name], [[grid[k]]], [[grid[k2]]])
                    val = grid[k] + s[0] * (grid[k2] - grid[k])
                    if not math.isfinite(val):
                        val = 0.5 * (grid[k] + grid[k2])
                    found[side] = (float(val), float(om[0]))
                    break
        out[name] = Margin(name, float(v0), found['below'][0], found['above'][0],
                           found['below'][1], found['above'][1], (lo, hi))
    return out


__all__ = ['BatchSpectrum', 'Chart', 'EquilibriumStability', 'LinearDDE', 'Margin',
           'PARAMETERS', 'Spectrum', 'argument_count', 'batch_roots', 'chart', 'chebyshev',
           'crossings', 'equilibrium', 'equilibrium_stability', 'feedback_gains',
           'gear_characteristic', 'gear_root_bound', 'lagrange_row', 'lagrange_rows',
           'linearise', 'margins', 'polish', 'rightmost_roots', 'unstable_counts']
