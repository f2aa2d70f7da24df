"""
Actuator chain: the controller's command in, the force the plant holds over the step out.

Stepped once per plant step ``k`` (``apply(k, u_cmd_k) -> u_applied_k``), in the order of a
piezo stack driven by a voltage amplifier:

1. dead time of whole steps (a ring buffer; before the start the command is 0);
2. saturation ``|c| <= u_max`` (the amplifier's voltage range; today's ``ControllerParams.u_max``
   belongs here);
3. slew-rate limit ``|c_k - c_{k-1}| <= slew_rate dt`` (the amplifier's current limit);
4. hysteresis (Bouc-Wen, rate independent): ``y = c - h``,
   ``dh = alpha dc - beta |dc| h - gamma dc |h|``, integrated exactly along each step's
   monotone change of ``c`` (piecewise linear in ``h`` on each sign of ``h``);
5. bandwidth: unit-gain low-pass of order 1 or 2 (corner ``bandwidth``) driven by the held
   ``y``; the output is the exact mean of the analog force over the step (so the plant, which
   holds one force per step, receives the same impulse);
6. stroke limit: ``|u| <= stiffness * stroke`` (the stack's blocked force: it cannot push
   harder than its stiffness times its free stroke).

The defaults are ideal: ``apply`` returns ``u_cmd`` unchanged, bit for bit. Nothing here is
random. Units: force in ``k0 b`` (the plant's dimensionless force), time in ``1 / omega_n``.
"""
from dataclasses import dataclass
import math

from gear_ros.core.params import check_fields, param, TIME
from gear_ros.loop.sensor import _check_read_only, ANGULAR, delay_steps, LENGTH, lowpass_ss
from numba import njit
import numpy as np

FORCE = 'k0 b (dimensionless force)'
INV_FORCE = '1 / (k0 b)'
SLEW = 'k0 b per time unit'
STIFFNESS = 'k0 (mesh stiffness units)'


@dataclass(frozen=True)
class ActuatorParams:
    """Force actuator between the controller and the plant; ideal defaults."""

    dead_time: float = param(0.0, 'Dead time (rounded to whole steps)', TIME, (0.0, 100.0), True)
    u_max: float = param(0.0, 'Command saturation |u| <= u_max (0 = none)', FORCE, (0.0, 100.0))
    slew_rate: float = param(0.0, 'Slew-rate limit on the command (0 = none)', SLEW, (0.0, 1e6))
    bw_alpha: float = param(0.0, 'Bouc-Wen hysteresis gain alpha (0 = no hysteresis)',
                            bounds=(0.0, 1.0))
    bw_beta: float = param(0.0, 'Bouc-Wen beta (loop shape; beta > |gamma|)', INV_FORCE,
                           (0.0, 1e6))
    bw_gamma: float = param(0.0, 'Bouc-Wen gamma (loop shape)', INV_FORCE, (-1e6, 1e6))
    order: int = param(0, 'Bandwidth low-pass order: 0 (none), 1 or 2', bounds=(0, 2),
                       read_only=True)
    bandwidth: float = param(0.0, 'Bandwidth (corner frequency) of the force response', ANGULAR,
                             (0.0, 1e5))
    damping: float = param(1.0 / math.sqrt(2.0), 'Damping ratio of the order-2 response',
                           bounds=(0.05, 5.0))
    stroke: float = param(0.0, 'Free stroke (0 = no stroke limit)', LENGTH, (0.0, 1e3))
    stiffness: float = param(0.0, 'Actuator stiffness (blocked force = stiffness * stroke)',
                             STIFFNESS, (0.0, 1e3))


IDEAL_ACTUATOR = ActuatorParams()


def validate_actuator(p, dt):
    """Return every problem with ``p`` at plant step ``dt`` in words; empty means valid."""
    errors = check_fields(p)
    if errors:
        return errors
    if p.order and p.bandwidth <= 0.0:
        errors.append(f'order={p.order} needs a bandwidth > 0')
    if p.bw_alpha > 0.0 and not p.bw_beta > abs(p.bw_gamma):
        errors.append(f'Bouc-Wen needs beta > |gamma| (bounded loop), got beta={p.bw_beta:g}, '
                      f'gamma={p.bw_gamma:g}')
    if (p.stroke > 0.0) != (p.stiffness > 0.0):
        errors.append('stroke and stiffness go together (both 0: no stroke limit)')
    return errors


def mean_zoh(A, B, C, h):
    """
    Exact discretisation for a held input, with the output's mean over each step.

    Returns ``(Phi, G, Cm, Dm)``: ``s_{k+1} = Phi s_k + G u_k`` and the mean of ``C s`` over
    step ``k`` is ``Cm . s_k + Dm u_k``.
    """
    from scipy.linalg import expm
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A
    M[:n, n] = B
    M[n + 1, :n] = C
    E = expm(M * h)
    return E[:n, :n], E[:n, n], E[n + 1, :n] / h, E[n + 1, n] / h


# Packed layout.
(A_DEAD, A_UMAX, A_SLEW, A_ALPHA, A_BETA, A_GAMMA, A_ORDER, A_P00, A_P01, A_P10, A_P11, A_G0,
 A_G1, A_C0, A_C1, A_D, A_FMAX) = range(17)
N_PA = 17
# State layout: slewed command, hysteresis state, filter states, step expected next.
B_C, B_H, B_S0, B_S1, B_K = range(5)
N_SA = 5


def pack_actuator(p, dt):
    """Return the parameter vector of the compiled actuator step (validates ``p``)."""
    errors = validate_actuator(p, dt)
    if errors:
        raise ValueError('; '.join(errors))
    P = np.zeros(N_PA)
    P[A_DEAD] = delay_steps(p.dead_time, dt)
    P[A_UMAX] = p.u_max
    P[A_SLEW] = p.slew_rate * dt
    P[A_ALPHA], P[A_BETA], P[A_GAMMA] = p.bw_alpha, p.bw_beta, p.bw_gamma
    P[A_ORDER] = p.order
    if p.order:
        phi, g, cm, dm = mean_zoh(*lowpass_ss(p.order, p.bandwidth, p.damping), dt)
        P[A_P00:A_P11 + 1] = phi.ravel()
        P[A_G0], P[A_G1] = g
        P[A_C0], P[A_C1] = cm
        P[A_D] = dm
    P[A_FMAX] = p.stiffness * p.stroke
    return P


def actuator_state(p, dt):
    """Return ``(state, ring)`` at rest (zero command and force) before step 0."""
    cap = 1 << delay_steps(p.dead_time, dt).bit_length()
    return np.zeros(N_SA), np.zeros(cap)


@njit(cache=True, inline='always')
def bouc_wen(h, c0, c1, alpha, beta, gamma):
    """
    Bouc-Wen state after the input moves monotonically from ``c0`` to ``c1`` (exact, n = 1).

    Along the path length ``l`` (``dc = s dl``, ``s = sign(c1 - c0)``),
    ``dh/dl = s alpha - (beta + gamma s sign(h)) h``: linear on each sign of ``h``, solved in
    closed form, switching where ``h`` crosses 0. Needs ``beta > |gamma|``.
    """
    d = c1 - c0
    if d == 0.0 or alpha == 0.0:
        return h
    s = 1.0 if d > 0.0 else -1.0
    lam = abs(d)
    if h * s < 0.0:                          # against the motion: relax to 0 first
        c = beta - gamma
        h_inf = s * alpha / c
        l0 = math.log((h - h_inf) / (-h_inf)) / c
        if lam <= l0:
            return h_inf + (h - h_inf) * math.exp(-c * lam)
        lam -= l0
        h = 0.0
    c = beta + gamma
    h_inf = s * alpha / c
    return h_inf + (h - h_inf) * math.exp(-c * lam)


@njit(cache=True, inline='always')
def actuator_step(P, S, ring, k, u_cmd):
    """
    One actuator step (``P`` a tuple from :func:`pack_actuator`); return the force over step k.

    Steps must come in order from 0.
    """
    mask = ring.shape[0] - 1
    ring[int(k) & mask] = u_cmd
    c = ring[(int(k) - int(P[A_DEAD])) & mask] if k >= P[A_DEAD] else 0.0
    if P[A_UMAX] > 0.0:
        c = min(max(c, -P[A_UMAX]), P[A_UMAX])
    if P[A_SLEW] > 0.0:
        c = min(max(c, S[B_C] - P[A_SLEW]), S[B_C] + P[A_SLEW])
    y = c
    if P[A_ALPHA] > 0.0:
        S[B_H] = bouc_wen(S[B_H], S[B_C], c, P[A_ALPHA], P[A_BETA], P[A_GAMMA])
        y = c - S[B_H]
    S[B_C] = c
    if P[A_ORDER] > 0.0:
        s0 = S[B_S0]
        s1 = S[B_S1]
        u = P[A_C0] * s0 + P[A_C1] * s1 + P[A_D] * y
        S[B_S0] = P[A_P00] * s0 + P[A_P01] * s1 + P[A_G0] * y
        S[B_S1] = P[A_P10] * s0 + P[A_P11] * s1 + P[A_G1] * y
    else:
        u = y
    if P[A_FMAX] > 0.0:
        u = min(max(u, -P[A_FMAX]), P[A_FMAX])
    S[B_K] = k + 1.0
    return u


@njit(cache=True, inline='always')
def as_actuator_tuple(P):
    """Return the packed vector as a tuple of scalars."""
    return (P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9], P[10], P[11], P[12],
            P[13], P[14], P[15], P[16])


@njit(cache=True)
def _apply(P, S, ring, k, u_cmd):
    return actuator_step(as_actuator_tuple(P), S, ring, k, u_cmd)


class ActuatorChain:
    """
    Per-step actuator for the plant node (the same compiled step as the offline loop).

    Parameters
    ----------
    params : ActuatorParams
        The actuator.
    dt : float
        Plant step.

    """

    def __init__(self, params, dt):
        self._P = pack_actuator(params, dt)
        self.params, self.dt = params, dt
        self._S, self._ring = actuator_state(params, dt)

    def set_params(self, params):
        """Use ``params`` from the next step on (read-only fields must stay; state is kept)."""
        _check_read_only(self.params, params)
        self._P = pack_actuator(params, self.dt)
        self.params = params

    def apply(self, k, u_cmd):
        """Return the force held over step ``k`` for the command ``u_cmd`` of step ``k``."""
        if k != int(self._S[B_K]):
            raise ValueError(f'actuator expects step {int(self._S[B_K])}, got {k}')
        return _apply(self._P, self._S, self._ring, float(k), float(u_cmd))

    @property
    def hysteresis_state(self):
        """Return the Bouc-Wen state ``h``."""
        return float(self._S[B_H])
