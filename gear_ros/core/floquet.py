"""
Forced periodic response: the orbit by Fourier collocation, its Floquet multipliers.

The periodic orbit ``x_p`` (period ``Tf = 2 pi / w`` of the forcing and mesh stiffness) of

    x'' + eta x' + (1 + kf cos(w t)) (d1 x + d2 x^3) = f0 + f cos(w t) + g1 x(t - tau_d)
                                                       + g2 x'(t - tau_v)

is found by Newton's method on the equation collocated at ``M`` equispaced points of one
period, with spectral differentiation and delays as exact phase shifts of the trigonometric
interpolant; the start comes from a steady-state simulation (``core.dde.solve``).

Its stability follows from the variational equation, periodic with ``Tf``:

    y'' + eta y' + q(t) y = g1 y(t - tau_d) + g2 y'(t - tau_v),
    q(t) = (1 + kf cos(w t)) (d1 + 3 d2 x_p(t)^2).

The multipliers are the eigenvalues of the monodromy operator (the map of the history on
``[-tau_max, 0]`` to the history one period later), discretised by Chebyshev collocation in the
manner of Breda, Maset and Vermiglio: the history on ``N + 1`` Chebyshev points of
``[-tau_max, 0]``, the solution over one period on ``M + 1`` Chebyshev points of ``[0, Tf]``,
the equation collocated there. The orbit is stable when every multiplier has ``|mu| < 1``.
Saturation (``u_max``) is not part of the analysis.
"""
from dataclasses import dataclass
import math

from gear_ros.core.stability import chebyshev, feedback_gains, lagrange_rows
import numpy as np

DEFAULT_TOL = 1e-6
SMALL = 1e-3


def _fourier_matrices(M, period):
    """Spectral first derivative on ``M`` equispaced points (``M`` odd) of one period."""
    if M % 2 == 0:
        raise ValueError('M must be odd')
    k = np.fft.fftfreq(M, d=1.0 / M)
    w = 2.0 * math.pi / period
    eye = np.eye(M)
    F = np.fft.fft(eye, axis=0)
    D = np.real(np.fft.ifft((1j * w * k)[:, None] * F, axis=0))
    return D, k, w


def _shift_matrix(M, k, w, tau):
    """Matrix of ``x -> x(t - tau)`` on the trigonometric interpolant."""
    F = np.fft.fft(np.eye(M), axis=0)
    return np.real(np.fft.ifft(np.exp(-1j * k * w * tau)[:, None] * F, axis=0))


@dataclass(frozen=True)
class PeriodicOrbit:
    """
    Periodic orbit sampled at ``M`` equispaced points of one forcing period.

    ``t`` starts at 0 (forcing phase ``cos(w t)``); ``residual`` is the largest collocation
    residual; ``converged`` says whether Newton's method converged.
    """

    t: np.ndarray
    x: np.ndarray
    period: float
    residual: float
    converged: bool
    newton_steps: int

    def coefficients(self):
        """Return the FFT of the samples (the trigonometric interpolant's coefficients)."""
        return np.fft.fft(self.x) / self.x.size

    def __call__(self, t):
        """Evaluate the trigonometric interpolant at times ``t``."""
        c = self.coefficients()
        M = self.x.size
        k = np.fft.fftfreq(M, d=1.0 / M)
        if M % 2 == 0:
            k[M // 2] = 0.0
        w = 2.0 * math.pi / self.period
        t = np.asarray(t, dtype=float)
        return np.real(np.exp(1j * w * np.multiply.outer(t, k)) @ c)

    def derivative(self, t, order=1):
        """Evaluate the ``order``-th time derivative of the interpolant at ``t``."""
        c = self.coefficients()
        M = self.x.size
        k = np.fft.fftfreq(M, d=1.0 / M)
        if M % 2 == 0:
            k[M // 2] = 0.0
        w = 2.0 * math.pi / self.period
        t = np.asarray(t, dtype=float)
        return np.real(np.exp(1j * w * np.multiply.outer(t, k)) @ (c * (1j * w * k) ** order))

    def extrema(self):
        """
        Return ``(t_max, x_max, t_min, x_min)`` of the interpolant.

        Located on a dense grid, then refined by Newton's method on ``x'(t) = 0``.
        """
        t = np.linspace(0.0, self.period, 16 * self.x.size, endpoint=False)
        xs = self(t)
        out = []
        for i in (int(np.argmax(xs)), int(np.argmin(xs))):
            ti = t[i]
            for _ in range(20):
                step = self.derivative(ti, 1) / self.derivative(ti, 2)
                ti -= step
                if abs(step) < 1e-14 * self.period:
                    break
            out += [float(ti), float(self(ti))]
        return tuple(out)

    @property
    def amplitude(self):
        """Half peak-to-peak of the orbit (extrema refined by Newton's method)."""
        _, hi, _, lo = self.extrema()
        return 0.5 * (hi - lo)

    @property
    def mean_level(self):
        """Return the mid-point of the extrema (the offset half peak-to-peak is measured from)."""
        _, hi, _, lo = self.extrema()
        return 0.5 * (hi + lo)

    def harmonics(self, count=5):
        """Return the amplitudes of harmonics ``0..count`` (``0``: the mean)."""
        c = self.coefficients()
        amps = 2.0 * np.abs(c[:count + 1])
        amps[0] = abs(c[0].real)
        return amps

    @property
    def first_harmonic(self):
        """Amplitude of the first harmonic ``|x_1| * 2``."""
        return 2.0 * float(abs(self.coefficients()[1]))


def _residual_and_jacobian(plant, ctrl, x, D, S_d, S_v, c):
    g1, g2 = feedback_gains(ctrl)
    q = 1.0 + plant.kf * c
    Dx = D @ x
    r = (D @ Dx + plant.eta * Dx + q * (plant.d1 * x + plant.d2 * x ** 3) - plant.f0
         - plant.f * c - g1 * (S_d @ x) - g2 * (S_v @ Dx))
    J = (D @ D + plant.eta * D + np.diag(q * (plant.d1 + 3.0 * plant.d2 * x ** 2))
         - g1 * S_d - g2 * (S_v @ D))
    return r, J


def periodic_orbit(plant, ctrl, M=129, x_guess=None, tol=1e-12, maxiter=50, settle_periods=200):
    """
    Periodic orbit of the forced equation by Newton's method on its Fourier collocation.

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The setting (``control`` is the continuous delayed law).
    M : int
        Odd number of collocation points over one period.
    x_guess : callable or ndarray, optional
        Start: a function of ``t`` or ``M`` samples. Default: the last period of a simulation
        of ``settle_periods`` forcing periods from the static equilibrium.
    tol : float
        Stop when the Newton step is below ``tol`` (max norm).
    maxiter : int
        Newton steps at most.
    settle_periods : int
        Length of the default start's simulation.

    Returns
    -------
    PeriodicOrbit

    """
    Tf = plant.forcing_period
    t = np.arange(M) * Tf / M
    if x_guess is None:
        from gear_ros.core.dde import solve
        res = solve(plant, ctrl, periods=settle_periods)
        if res.status != 'finished':
            raise ValueError(f'the simulation that starts the orbit search {res.message}')
        n = int(round(Tf / plant.dt)) + 2
        tt, xx = res.t[-n:], res.x[-n:]
        start = tt[-1] - Tf
        # Phase: the simulation's t is the forcing's t; shift sample times into its window.
        k0 = math.floor(start / Tf) + 1
        ts = k0 * Tf + t
        ts = np.where(ts > tt[-1], ts - Tf, ts)
        x = np.interp(ts, tt, xx)
    elif callable(x_guess):
        x = np.asarray(x_guess(t), dtype=float)
    else:
        x = np.asarray(x_guess, dtype=float)
        if x.shape != (M,):
            raise ValueError(f'x_guess must hold M = {M} samples')
    D, k, w = _fourier_matrices(M, Tf)
    S_d = _shift_matrix(M, k, w, ctrl.tau_d(plant))
    S_v = _shift_matrix(M, k, w, ctrl.tau_v(plant))
    c = np.cos(w * t)
    converged = False
    steps = 0
    for steps in range(1, maxiter + 1):
        r, J = _residual_and_jacobian(plant, ctrl, x, D, S_d, S_v, c)
        dx = np.linalg.solve(J, r)
        x = x - dx
        if not np.all(np.isfinite(x)):
            break
        if np.max(np.abs(dx)) <= tol * (1.0 + np.max(np.abs(x))):
            converged = True
            break
    r, _ = _residual_and_jacobian(plant, ctrl, x, D, S_d, S_v, c)
    return PeriodicOrbit(t, x, Tf, float(np.max(np.abs(r))), converged, steps)


@dataclass(frozen=True)
class Multipliers:
    """
    Floquet multipliers of a periodic orbit, largest modulus first.

    ``N``, ``M``: resolutions (history, period) of the accepted result; ``discrepancy``: the
    largest change of the leading multipliers from the previous resolution; ``converged``:
    ``discrepancy <= tol``.
    """

    mu: np.ndarray
    N: int
    M: int
    discrepancy: float
    converged: bool

    @property
    def radius(self):
        """Return the largest modulus."""
        return float(np.abs(self.mu[0]))

    @property
    def stable(self):
        """Return True when every multiplier lies inside the unit circle."""
        return self.radius < 1.0


def monodromy(plant, ctrl, q, N, M):
    """
    Collocated monodromy matrix of ``y'' + eta y' + q(t) y = g1 y(t-tau_d) + g2 y'(t-tau_v)``.

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        ``eta``, the forcing period and the feedback.
    q : callable
        Stiffness ``q(t)`` over one period ``[0, Tf]``.
    N, M : int
        Chebyshev resolution of the history on ``[-tau_max, 0]`` and of one period.

    Returns
    -------
    ndarray, shape (2 (N + 1), 2 (N + 1))
        Maps the history ``(y, y')`` at the Chebyshev points of ``[-tau_max, 0]`` to the
        history at the same points one period later (``N = 0`` without delays).

    """
    g1, g2 = feedback_gains(ctrl)
    tau_d, tau_v = ctrl.tau_d(plant), ctrl.tau_v(plant)
    h = plant.forcing_period
    tau = max(tau_d if g1 != 0.0 else 0.0, tau_v if g2 != 0.0 else 0.0)
    if tau == 0.0:
        N = 0
        g1, g2, tau_d, tau_v = g1, g2, 0.0, 0.0
    xs, Dx = chebyshev(M)
    ts = h * (1.0 - xs) / 2.0                     # t_0 = 0 ... t_M = h
    Ds = Dx * (-2.0 / h)
    if N > 0:
        xh, _ = chebyshev(N)
        th = tau * (xh - 1.0) / 2.0               # theta_0 = 0 ... theta_N = -tau
    else:
        th = np.zeros(1)
    nu, nh = M + 1, th.size
    # Unknowns: (y, y') at t_1..t_M; knowns: history (y, y') at theta_0..theta_N, where the
    # solution's t_0 = 0 value equals the history's theta_0 = 0 value.
    rows = 2 * M
    Lu = np.zeros((rows, 2 * nu))
    Lh = np.zeros((rows, 2 * nh))
    qi = q(ts[1:])
    for eq_i, i in enumerate(range(1, nu)):
        r0, r1 = 2 * eq_i, 2 * eq_i + 1
        Lu[r0, 0::2] += Ds[i]                      # y' = v
        Lu[r0, 2 * i + 1] -= 1.0
        Lu[r1, 1::2] += Ds[i]                      # v' = -q y - eta v + feedback
        Lu[r1, 2 * i] += qi[eq_i]
        Lu[r1, 2 * i + 1] += plant.eta
        for gain, delay, comp in ((g1, tau_d, 0), (g2, tau_v, 1)):
            if gain == 0.0:
                continue
            s = ts[i] - delay
            if s >= 0.0:
                w = lagrange_rows(M, np.array([1.0 - 2.0 * s / h]))[0]
                Lu[r1, comp::2] -= gain * w
            else:
                w = lagrange_rows(N, np.array([1.0 + 2.0 * s / tau]))[0]
                Lh[r1, comp::2] += gain * w
    # Move the t_0 unknowns (= history at theta_0) to the right-hand side.
    Lh[:, 0:2] -= Lu[:, 0:2]
    A = Lu[:, 2:]
    sol = np.linalg.solve(A, Lh)                   # (2M, 2 nh): unknowns t_1..t_M
    full = np.zeros((2 * nu, 2 * nh))
    full[0:2, 0:2] = np.eye(2)
    full[2:, :] = sol
    # New history at theta_k + h: from the new segment when >= 0, else from the old history.
    U = np.zeros((2 * nh, 2 * nh))
    for k in range(nh):
        s = th[k] + h
        if s >= 0.0:
            w = lagrange_rows(M, np.array([1.0 - 2.0 * s / h]))[0]
            for comp in (0, 1):
                U[2 * k + comp] = w @ full[comp::2]
        else:
            w = lagrange_rows(N, np.array([1.0 + 2.0 * s / tau]))[0]
            for comp in (0, 1):
                U[2 * k + comp, comp::2] = w
    return U


def orbit_stiffness(plant, orbit):
    """Return ``q(t) = (1 + kf cos(w t)) (d1 + 3 d2 x_p(t)^2)`` of ``orbit``."""
    w = plant.omega

    def q(t):
        x = orbit(t)
        return (1.0 + plant.kf * np.cos(w * t)) * (plant.d1 + 3.0 * plant.d2 * x ** 2)
    return q


def multipliers(plant, ctrl, q=None, orbit=None, count=6, tol=DEFAULT_TOL, N=None, M=None,
                max_size=400):
    """
    Floquet multipliers of the variational equation, with a convergence check.

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The setting.
    q : callable, optional
        Stiffness ``q(t)``; default from ``orbit`` (:func:`orbit_stiffness`).
    orbit : PeriodicOrbit, optional
        Default :func:`periodic_orbit` of the setting.
    count : int
        Leading multipliers compared between resolutions.
    tol : float
        Agreement demanded of the leading multipliers.
    N, M : int, optional
        Starting resolutions (history, period).
    max_size : int
        Largest resolution tried.

    Returns
    -------
    Multipliers

    Notes
    -----
    Both resolutions are raised by half until the ``count`` largest multipliers agree with the
    previous resolution's to ``tol`` (multipliers below ``SMALL`` in modulus, far inside the
    unit circle, are not compared: the collocation resolves them poorly and they decide
    nothing). ``ValueError`` when the orbit did not converge.

    """
    if q is None:
        orbit = periodic_orbit(plant, ctrl) if orbit is None else orbit
        if not orbit.converged:
            raise ValueError(f'no periodic orbit: Newton did not converge (residual '
                             f'{orbit.residual:.2g}); the response may be quasi-periodic, '
                             'chaotic or unbounded')
        q = orbit_stiffness(plant, orbit)
    tau_T = max(ctrl.tau_d_T, ctrl.tau_v_T)
    h_T = plant.forcing_period / plant.period
    N = int(N or max(8, math.ceil(12 * tau_T) + 8))
    M = int(M or max(10, math.ceil(12 * h_T) + 10))
    prev = None
    diff = math.inf
    while True:
        mu = np.linalg.eigvals(monodromy(plant, ctrl, q, N, M))
        mu = mu[np.argsort(-np.abs(mu), kind='stable')]
        if prev is not None:
            # Multipliers far inside the unit circle decide nothing: not compared.
            k = min(count, max(np.sum(np.abs(mu) > SMALL), np.sum(np.abs(prev) > SMALL), 1))
            a, b = mu[:min(k, mu.size)], prev[:min(k, prev.size)]
            d = np.abs(a[:, None] - b[None, :])
            diff = float(max(d.min(axis=1).max(), d.min(axis=0).max()))
            if diff <= tol or max(N, M) >= max_size:
                break
        prev = mu
        N, M = min(max_size, int(math.ceil(1.5 * N))), min(max_size, int(math.ceil(1.5 * M)))
    return Multipliers(mu[:max(count, 1)], N, M, diff, diff <= tol)


def classify_crossing(mu_a, mu_b):
    """
    Name how the leading multiplier leaves (or enters) the unit circle between two orbits.

    Returns ``'fold'`` (a real multiplier through +1), ``'period-doubling'`` (through -1),
    ``'Neimark-Sacker'`` (a complex pair through the circle) or ``''`` when the count of
    multipliers outside the unit circle does not change.
    """
    out_a = np.abs(mu_a) > 1.0
    out_b = np.abs(mu_b) > 1.0
    if out_a.sum() == out_b.sum():
        return ''
    lead = mu_b if out_b.sum() > out_a.sum() else mu_a
    z = lead[np.argmax(np.abs(lead))]
    if abs(z.imag) > 1e-6 * abs(z):
        return 'Neimark-Sacker'
    return 'fold' if z.real > 0.0 else 'period-doubling'


def _phase_residual(plant, ctrl, x, sigma, Dh, k, c):
    """Residual and Jacobian of the collocated equation in the phase ``s = w t`` at ``sigma``."""
    g1, g2 = feedback_gains(ctrl)
    w = plant.omega0 + sigma
    M = x.size
    S_d = _shift_matrix(M, k, 1.0, w * ctrl.tau_d(plant))
    S_v = _shift_matrix(M, k, 1.0, w * ctrl.tau_v(plant))
    D = w * Dh
    q = 1.0 + plant.kf * c
    Dx = D @ x
    r = (D @ Dx + plant.eta * Dx + q * (plant.d1 * x + plant.d2 * x ** 3) - plant.f0
         - plant.f * c - g1 * (S_d @ x) - g2 * (S_v @ Dx))
    J = (D @ D + plant.eta * D + np.diag(q * (plant.d1 + 3.0 * plant.d2 * x ** 2))
         - g1 * S_d - g2 * (S_v @ D))
    return r, J


@dataclass(frozen=True)
class Branch:
    """
    A branch of periodic orbits continued in the detuning by pseudo-arclength.

    Attributes
    ----------
    sigma : ndarray
        Detuning of each point.
    amplitude, first_harmonic, mean : ndarray
        Half peak-to-peak (extrema refined), first-harmonic amplitude, mid level of the orbit.
    radius : ndarray
        Largest multiplier modulus (``< 1``: stable).
    leading : ndarray of complex
        The largest-modulus multiplier.
    stable : ndarray of bool
        Every multiplier inside the unit circle.
    events : list of (index, str)
        Stability changes between points ``index - 1`` and ``index``: ``'fold'``,
        ``'period-doubling'`` or ``'Neimark-Sacker'``.
    samples : ndarray, shape (n, M)
        Each orbit at the phases ``w t = 2 pi j / M`` (:meth:`orbit` rebuilds it).

    """

    sigma: np.ndarray
    amplitude: np.ndarray
    first_harmonic: np.ndarray
    mean: np.ndarray
    radius: np.ndarray
    leading: np.ndarray
    stable: np.ndarray
    events: list
    samples: np.ndarray = None

    def orbit(self, plant, index):
        """Return point ``index`` as a :class:`PeriodicOrbit` (``plant``: the setting)."""
        from gear_ros.core.params import with_updates
        p = with_updates(plant, sigma=float(self.sigma[index]))
        M = self.samples.shape[1]
        return PeriodicOrbit(np.arange(M) * p.forcing_period / M, self.samples[index].copy(),
                             p.forcing_period, 0.0, True, 0)


def continue_branch(plant, ctrl, sigma_range, start_sigma=None, M=63, step=0.01, max_points=600,
                    tol=1e-10, stability=True):
    """
    Continue periodic orbits in the detuning through folds (pseudo-arclength).

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        The setting (``plant.sigma`` is replaced by the continuation parameter).
    sigma_range : (float, float)
        Continue until the detuning leaves this interval.
    start_sigma : float, optional
        Where to start, from a simulated steady state (default: the lower end).
    M : int
        Odd number of collocation points per period.
    step : float
        Arclength step in the scaled space ``(x / sqrt(M), sigma)``.
    max_points : int
        Points at most.
    tol : float
        Newton tolerance.
    stability : bool
        Compute the Floquet multipliers of every point.

    Returns
    -------
    Branch
        Unstable parts (between folds) included; ``stable`` from the multipliers.

    Notes
    -----
    Unknowns ``(x, sigma)``: the orbit's samples at phases ``2 pi j / M`` and the detuning;
    equations: the collocated equation (in the phase, so the period enters through ``w``) and
    ``dot(tangent, (x, sigma) - predicted) = 0``. The tangent is the null vector of the
    Jacobian ``[R_x, R_sigma]`` (``R_sigma`` by central differences).

    """
    from gear_ros.core.params import with_updates
    lo, hi = sigma_range
    s0 = lo if start_sigma is None else start_sigma
    p0 = with_updates(plant, sigma=float(s0))
    orbit = periodic_orbit(p0, ctrl, M=M)
    if not orbit.converged:
        raise ValueError(f'no periodic orbit at sigma = {s0:g} to start from')
    Dh, k, _ = _fourier_matrices(M, 2.0 * math.pi)
    c = np.cos(2.0 * math.pi * np.arange(M) / M)
    scale = math.sqrt(M)

    def F(u):
        r, J = _phase_residual(plant, ctrl, u[:-1], u[-1], Dh, k, c)
        d = 1e-7
        rp, _ = _phase_residual(plant, ctrl, u[:-1], u[-1] + d, Dh, k, c)
        rm, _ = _phase_residual(plant, ctrl, u[:-1], u[-1] - d, Dh, k, c)
        return r, np.hstack([J, ((rp - rm) / (2 * d))[:, None]])

    def tangent(A, prev=None):
        # Null vector of the M x (M + 1) Jacobian, in scaled coordinates.
        W = np.diag(np.r_[np.full(M, 1.0 / scale), 1.0])
        _, _, vt = np.linalg.svd(A @ np.linalg.inv(W))
        t = np.linalg.solve(W, vt[-1])
        t = t / np.linalg.norm(W @ t)
        if prev is not None and np.dot(W @ t, W @ prev) < 0:
            t = -t
        elif prev is None and t[-1] < 0:
            t = -t
        return t, W

    u = np.r_[orbit.x, s0]
    _, A = F(u)
    tvec, W = tangent(A)
    points = [u.copy()]
    h = step
    while len(points) < max_points:
        pred = u + h * tvec
        v = pred.copy()
        ok = False
        for _ in range(15):
            r, A = F(v)
            G = np.r_[r, np.dot(W @ tvec, W @ (v - pred))]
            JJ = np.vstack([A, (W @ W @ tvec)[None, :]])
            dv = np.linalg.solve(JJ, G)
            v = v - dv
            if np.max(np.abs(dv)) < tol * (1.0 + np.max(np.abs(v))):
                ok = True
                break
        if not ok:
            h *= 0.5
            if h < 1e-6:
                break
            continue
        tvec, _ = tangent(A, tvec)
        u = v
        points.append(u.copy())
        h = min(step, 1.5 * h)
        if not lo <= u[-1] <= hi:
            break
    pts = np.array(points)
    sig = pts[:, -1]
    amp, h1, mean = [], [], []
    radius, leading, stable = [], [], []
    for row in pts:
        p = with_updates(plant, sigma=float(np.clip(row[-1], -0.6, 0.6)))
        o = PeriodicOrbit(np.arange(M) * p.forcing_period / M, row[:-1], p.forcing_period, 0.0,
                          True, 0)
        amp.append(o.amplitude)
        h1.append(o.first_harmonic)
        mean.append(o.mean_level)
        if stability:
            mu = multipliers(p, ctrl, orbit=o).mu
            radius.append(abs(mu[0]))
            leading.append(mu[0])
            stable.append(abs(mu[0]) < 1.0)
    events = []
    if stability:
        for i in range(1, len(stable)):
            if stable[i] != stable[i - 1]:
                z = leading[i] if not stable[i] else leading[i - 1]
                if abs(z.imag) > 1e-6 * abs(z):
                    events.append((i, 'Neimark-Sacker'))
                else:
                    events.append((i, 'fold' if z.real > 0.0 else 'period-doubling'))
    nan = np.full(len(points), np.nan)
    return Branch(sig, np.array(amp), np.array(h1), np.array(mean),
                  np.array(radius) if stability else nan,
                  np.array(leading) if stability else nan.astype(complex),
                  np.array(stable) if stability else np.zeros(len(points), bool), events,
                  pts[:, :-1].copy())


__all__ = ['Branch', 'Multipliers', 'PeriodicOrbit', 'classify_crossing', 'continue_branch',
           'monodromy', 'multipliers', 'orbit_stiffness', 'periodic_orbit']
