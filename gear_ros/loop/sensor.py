"""
Sensor chain: the plant's true state ``(x_k, x'_k)`` in, the controller's measurement out.

Stepped once per plant step ``k`` (``measure(k, x_k, v_k) -> (xm_k, vm_k, dropped)``), in the
order a real measurement takes:

1. anti-alias low-pass (analog, order 1 or 2, cutoff ``cutoff``) on the continuous signal,
   discretised exactly for an input that is linear between steps (first-order hold): its
   samples equal the analog filter's response at ``t = k dt`` for a piecewise-linear input;
2. sample-and-hold at the sensor rate ``rate`` (samples at the steps where ``floor(k rate dt)``
   advances; every step when ``rate = 0``);
3. at each sample: bias (constant + random walk), Gaussian noise (RMS and/or density, the
   density counted over the sensor's Nyquist band ``rate / 2``), quantisation to
   ``resolution`` (round to the nearest multiple);
4. dropout with probability ``dropout``: the sample is lost, the output holds the last
   delivered sample, the loss is counted;
5. velocity: measured (its own channel through steps 1-4) or derived from the delivered
   displacement samples (backward difference, then an exact first-order low-pass);
6. transport delay of whole steps (a ring buffer; before the start the output is the initial
   state, matching the constant history of the plant).

Every draw is keyed by ``(seed, step, stream)`` (:mod:`gear_ros.loop.rng`), so the output at
step ``k`` depends only on the seed and the inputs up to ``k``. The defaults are ideal: then
``measure`` returns ``(x_k, v_k)`` unchanged, bit for bit.

Units are the plant's dimensionless ones: displacement in backlash units ``b``, time in
``1 / omega_n``, frequencies in rad per time unit (:mod:`gear_ros.core.units` converts).
"""
from dataclasses import dataclass
import math

from gear_ros.core.params import check_fields, param, TIME
from gear_ros.loop.rng import box_muller, SENSOR, uniforms
from numba import njit
import numpy as np

LENGTH = 'backlash b (x units)'
VELOCITY = 'b per time unit'
RATE = 'samples per time unit'
ANGULAR = 'rad per time unit'
DENSITY = 'b per sqrt(1 / time unit)'
WALK = 'b per sqrt(time unit)'
WALK_V = 'b / time unit per sqrt(time unit)'
DENSITY_V = 'b / time unit per sqrt(1 / time unit)'


@dataclass(frozen=True)
class SensorParams:
    """
    Displacement (and velocity) sensor between the plant and the controller; ideal defaults.

    Notes
    -----
    Per delivered sample ``xm = Q(LP[x](t_k) + b_k + s n_k)``, ``b_{k+1} = b_k + w sqrt(Ts) m_k``
    with ``s^2 = noise_rms^2 + noise_density^2 rate / 2``, ``n, m ~ N(0, 1)``, ``Q`` rounding to
    ``resolution``, ``Ts = 1 / rate``.

    """

    noise_rms: float = param(0.0, 'Displacement noise RMS per sample', LENGTH, (0.0, 10.0))
    noise_density: float = param(0.0, 'Displacement noise density (white, over rate / 2)',
                                 DENSITY, (0.0, 10.0))
    bias: float = param(0.0, 'Displacement bias at t = 0', LENGTH, (-10.0, 10.0))
    bias_walk: float = param(0.0, 'Displacement bias random walk intensity', WALK, (0.0, 10.0))
    resolution: float = param(0.0, 'Displacement quantisation step (0 = none)', LENGTH,
                              (0.0, 10.0))
    rate: float = param(0.0, 'Sample rate (0 = every plant step; at most 1 / dt)', RATE,
                        (0.0, 1e4), True)
    filter_order: int = param(0, 'Anti-alias low-pass order: 0 (none), 1 or 2', bounds=(0, 2),
                              read_only=True)
    cutoff: float = param(0.0, 'Anti-alias cutoff (corner) frequency', ANGULAR, (0.0, 1e5))
    filter_damping: float = param(1.0 / math.sqrt(2.0), 'Damping ratio of the order-2 low-pass '
                                  '(0.7071: Butterworth)', bounds=(0.05, 5.0))
    delay: float = param(0.0, 'Transport delay (rounded to whole steps)', TIME, (0.0, 100.0),
                         True)
    dropout: float = param(0.0, 'Probability that a sample is lost (the last one is held)',
                           bounds=(0.0, 0.99))
    derive_velocity: bool = param(False, 'Velocity derived from the displacement samples (true) '
                                  'or measured (false)', read_only=True)
    derive_cutoff: float = param(0.0, 'Low-pass cutoff on the derived velocity (0 = none)',
                                 ANGULAR, (0.0, 1e5))
    v_noise_rms: float = param(0.0, 'Velocity noise RMS per sample (measured velocity)', VELOCITY,
                               (0.0, 10.0))
    v_noise_density: float = param(0.0, 'Velocity noise density (measured velocity)', DENSITY_V,
                                   (0.0, 10.0))
    v_bias: float = param(0.0, 'Velocity bias at t = 0 (measured velocity)', VELOCITY,
                          (-10.0, 10.0))
    v_bias_walk: float = param(0.0, 'Velocity bias random walk (measured velocity)', WALK_V,
                               (0.0, 10.0))
    v_resolution: float = param(0.0, 'Velocity quantisation step (0 = none)', VELOCITY,
                                (0.0, 10.0))


IDEAL_SENSOR = SensorParams()


def _check_read_only(old, new):
    """Raise ``ValueError`` when ``new`` changes a read-only field of ``old``."""
    from dataclasses import fields
    changed = [f.name for f in fields(old) if f.metadata['read_only']
               and getattr(old, f.name) != getattr(new, f.name)]
    if changed:
        raise ValueError(f'read-only (fixed for a run): {", ".join(changed)}')


def delay_steps(delay, dt):
    """Return a delay in whole steps (nearest; ``1e-9`` slack so ``3 dt`` gives 3)."""
    return int(math.floor(delay / dt + 0.5 + 1e-9))


def validate_sensor(p, dt):
    """Return every problem with ``p`` at plant step ``dt`` in words; empty means valid."""
    errors = check_fields(p)
    if errors:
        return errors
    if p.filter_order and p.cutoff <= 0.0:
        errors.append(f'filter_order={p.filter_order} needs a cutoff > 0')
    if p.rate * dt > 1.0 + 1e-12:
        errors.append(f'rate={p.rate:g} is above the step rate 1 / dt = {1.0 / dt:g}')
    if 0.0 < p.rate < 1e-6 / dt:
        errors.append(f'rate={p.rate:g} is too low (below 1e-6 / dt)')
    return errors


def lowpass_ss(order, cutoff, damping):
    """
    State space ``(A, B, C)`` of the unit-gain analog low-pass (order 1 or 2), 2 states.

    Order 1: ``y' = wc (u - y)``; order 2: ``y'' + 2 z wc y' + wc^2 y = wc^2 u``. Order 1 is
    padded with an unused second state so every filter has the same shape.
    """
    if order == 1:
        A = np.array([[-cutoff, 0.0], [0.0, -1.0]])
        B = np.array([cutoff, 0.0])
    else:
        A = np.array([[0.0, 1.0], [-cutoff ** 2, -2.0 * damping * cutoff]])
        B = np.array([0.0, cutoff ** 2])
    return A, B, np.array([1.0, 0.0])


def foh(A, B, h):
    """
    Exact discretisation of ``s' = A s + B u`` for ``u`` linear over each step (first-order hold).

    Returns ``(Phi, G0, G1)`` with ``s_{k+1} = Phi s_k + G0 u_k + G1 u_{k+1}``.
    """
    from scipy.linalg import expm
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A
    M[:n, n] = B
    M[n, n + 1] = 1.0
    E = expm(M * h)
    phi, ga, gb = E[:n, :n], E[:n, n], E[:n, n + 1] / h
    return phi, ga - gb, gb


# Packed parameter layout.
(S_ORDER, S_P00, S_P01, S_P10, S_P11, S_G00, S_G01, S_G10, S_G11, S_RATIO, S_SIGX, S_SIGV,
 S_WALKX, S_WALKV, S_RESX, S_RESV, S_DROP, S_DERIVE, S_DCUT, S_DELAY, S_DT) = range(21)
N_PS = 21
# State layout.
(T_FX0, T_FX1, T_FV0, T_FV1, T_UX, T_UV, T_HX, T_HV, T_BX, T_BV, T_KLAST, T_XLAST, T_DV,
 T_DROPPED, T_SAMPLES, T_K, T_FLOOR) = range(17)
N_SS = 17


def pack_sensor(p, dt):
    """Return the parameter vector of the compiled sensor step (validates ``p``)."""
    errors = validate_sensor(p, dt)
    if errors:
        raise ValueError('; '.join(errors))
    P = np.zeros(N_PS)
    P[S_ORDER] = p.filter_order
    if p.filter_order:
        A, B, _ = lowpass_ss(p.filter_order, p.cutoff, p.filter_damping)
        phi, g0, g1 = foh(A, B, dt)
        P[S_P00:S_P11 + 1] = phi.ravel()
        P[S_G00], P[S_G01] = g0
        P[S_G10], P[S_G11] = g1
    ratio = 1.0 if p.rate == 0.0 else min(p.rate * dt, 1.0)
    rate = ratio / dt
    P[S_RATIO] = ratio
    P[S_SIGX] = math.sqrt(p.noise_rms ** 2 + p.noise_density ** 2 * rate / 2.0)
    P[S_SIGV] = math.sqrt(p.v_noise_rms ** 2 + p.v_noise_density ** 2 * rate / 2.0)
    P[S_WALKX] = p.bias_walk * math.sqrt(1.0 / rate)
    P[S_WALKV] = p.v_bias_walk * math.sqrt(1.0 / rate)
    P[S_RESX], P[S_RESV] = p.resolution, p.v_resolution
    P[S_DROP] = p.dropout
    P[S_DERIVE] = float(p.derive_velocity)
    P[S_DCUT] = p.derive_cutoff
    P[S_DELAY] = delay_steps(p.delay, dt)
    P[S_DT] = dt
    return P


def sensor_state(p, dt, x0, v0):
    """Return ``(state, ring)`` at rest on the constant state ``(x0, v0)`` before step 0."""
    S = np.zeros(N_SS)
    S[T_FX0], S[T_FV0] = x0, v0
    S[T_UX], S[T_UV] = x0, v0
    S[T_HX], S[T_HV] = x0, v0
    S[T_BX], S[T_BV] = p.bias, p.v_bias
    S[T_KLAST], S[T_XLAST], S[T_DV] = -1.0, x0, v0
    cap = 1 << delay_steps(p.delay, dt).bit_length()
    ring = np.empty((cap, 2))
    ring[:, 0], ring[:, 1] = x0, v0
    return S, ring


@njit(cache=True, inline='always')
def _quantise(y, res):
    if res > 0.0:
        return res * math.floor(y / res + 0.5)
    return y


@njit(cache=True, inline='always')
def sensor_step(P, S, ring, seed, k, x, v):
    """
    One sensor step (``P`` a tuple from :func:`pack_sensor`, ``S`` and ``ring`` state arrays).

    Returns ``(xm, vm, dropped)``: the measurement the controller receives at step ``k`` and
    whether the sample taken at ``k`` (if any) was lost. Steps must come in order from 0.
    """
    h = P[S_DT]
    # 1. analog anti-alias filter (exact FOH: input linear between steps)
    if P[S_ORDER] > 0.0:
        if k > 0:
            f0 = S[T_FX0]
            f1 = S[T_FX1]
            S[T_FX0] = P[S_P00] * f0 + P[S_P01] * f1 + P[S_G00] * S[T_UX] + P[S_G10] * x
            S[T_FX1] = P[S_P10] * f0 + P[S_P11] * f1 + P[S_G01] * S[T_UX] + P[S_G11] * x
            if P[S_DERIVE] == 0.0:              # a derived velocity needs no v channel
                f0 = S[T_FV0]
                f1 = S[T_FV1]
                S[T_FV0] = P[S_P00] * f0 + P[S_P01] * f1 + P[S_G00] * S[T_UV] + P[S_G10] * v
                S[T_FV1] = P[S_P10] * f0 + P[S_P11] * f1 + P[S_G01] * S[T_UV] + P[S_G11] * v
        S[T_UX] = x
        S[T_UV] = v
        yx = S[T_FX0]
        yv = S[T_FV0]
    else:
        yx = x
        yv = v
    # 2. sample-and-hold
    ratio = P[S_RATIO]
    fl = math.floor(k * ratio)
    # floor((k - 1) ratio) is the previous step's floor(k ratio): kept in the state
    take = ratio >= 1.0 or k == 0 or fl > S[T_FLOOR]
    S[T_FLOOR] = fl
    dropped = False
    if take:
        S[T_SAMPLES] += 1.0
        # 3. bias, noise, quantisation
        nx = 0.0
        nv = 0.0
        wx = 0.0
        wv = 0.0
        if P[S_SIGX] > 0.0 or P[S_SIGV] > 0.0 or P[S_WALKX] > 0.0 or P[S_WALKV] > 0.0:
            u0, u1, u2, u3 = uniforms(seed, SENSOR, k, 0)
            nx, nv = box_muller(u0, u1)
            if P[S_WALKX] > 0.0 or P[S_WALKV] > 0.0:
                wx, wv = box_muller(u2, u3)
        xq = _quantise(yx + S[T_BX] + P[S_SIGX] * nx, P[S_RESX])
        vq = _quantise(yv + S[T_BV] + P[S_SIGV] * nv, P[S_RESV])
        S[T_BX] += P[S_WALKX] * wx
        S[T_BV] += P[S_WALKV] * wv
        # 4. dropout
        if P[S_DROP] > 0.0:
            dropped = uniforms(seed, SENSOR, k, 1)[0] <= P[S_DROP]
        if dropped:
            S[T_DROPPED] += 1.0
        else:
            # 5. velocity: measured, or derived from the delivered displacement samples
            if P[S_DERIVE] != 0.0:
                if S[T_KLAST] >= 0.0:
                    gap = (k - S[T_KLAST]) * h
                    raw = (xq - S[T_XLAST]) / gap
                    if P[S_DCUT] > 0.0:
                        a = math.exp(-P[S_DCUT] * gap)
                        S[T_DV] = a * S[T_DV] + (1.0 - a) * raw
                    else:
                        S[T_DV] = raw
                vq = S[T_DV]
            S[T_KLAST] = k
            S[T_XLAST] = xq
            S[T_HX] = xq
            S[T_HV] = vq
    # 6. transport delay
    mask = ring.shape[0] - 1
    i = int(k) & mask
    ring[i, 0] = S[T_HX]
    ring[i, 1] = S[T_HV]
    j = (int(k) - int(P[S_DELAY])) & mask
    S[T_K] = k + 1.0
    return ring[j, 0], ring[j, 1], dropped


@njit(cache=True)
def _measure(P, S, ring, seed, k, x, v):
    return sensor_step(as_sensor_tuple(P), S, ring, seed, k, x, v)


@njit(cache=True, inline='always')
def as_sensor_tuple(P):
    """Return the packed vector as a tuple of scalars (kept in registers by the loop)."""
    return (P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9], P[10], P[11], P[12],
            P[13], P[14], P[15], P[16], P[17], P[18], P[19], P[20])


class SensorChain:
    """
    Per-step sensor for the plant node (the same compiled step as the offline loop).

    Parameters
    ----------
    params : SensorParams
        The sensor.
    dt : float
        Plant step.
    seed : int
        Seed of every draw.
    x0, v0 : float
        The constant state before step 0 (the plant's initial history).

    """

    def __init__(self, params, dt, seed=0, x0=0.0, v0=0.0):
        self._P = pack_sensor(params, dt)
        self.params, self.dt, self.seed = params, dt, int(seed)
        self._S, self._ring = sensor_state(params, dt, float(x0), float(v0))

    def set_params(self, params):
        """Use ``params`` from the next step on (read-only fields must stay; state is kept)."""
        _check_read_only(self.params, params)
        self._P = pack_sensor(params, self.dt)
        self.params = params

    def measure(self, k, x, v):
        """
        Return ``(xm, vm, dropped)`` for step ``k`` from the true state ``(x, v)`` at ``k dt``.

        Raises ``ValueError`` unless ``k`` is the next step (0, 1, 2, ...).
        """
        if k != int(self._S[T_K]):
            raise ValueError(f'sensor expects step {int(self._S[T_K])}, got {k}')
        return _measure(self._P, self._S, self._ring, self.seed, float(k), float(x), float(v))

    @property
    def dropped(self):
        """Return the number of samples lost so far."""
        return int(self._S[T_DROPPED])

    @property
    def samples(self):
        """Return the number of samples taken so far (delivered or lost)."""
        return int(self._S[T_SAMPLES])
