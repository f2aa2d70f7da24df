"""
Random load: an Ornstein-Uhlenbeck force added to ``f cos(w t)``, and mesh-stiffness harmonics.

The load fluctuation ``l`` obeys ``dl = -l / tau_c dt + sigma sqrt(2 / tau_c) dW`` (stationary
standard deviation ``sigma``, correlation time ``tau_c``: autocorrelation
``sigma^2 exp(-|s| / tau_c)``). It is discretised exactly at the plant step,
``l_{k+1} = a l_k + sigma sqrt(1 - a^2) n_{k+1}``, ``a = exp(-dt / tau_c)``, starting from
the stationary law (``l_0 = sigma n_0``), and held over each step like the control force. Each
``n_k`` is a pure function of ``(seed, k)``: normal ``k mod 4`` of the Philox block keyed by
``(seed, LOAD, k // 4)`` (one block, four Box-Muller normals, serves four steps; the block in
use is cached in the state, which changes no value). ``tau_c = 0``: independent draws per step.

Higher harmonics of the mesh stiffness enter the plant's right-hand side,
``1 + kf cos(th) + kf2 cos(2 th) + kf3 cos(3 th)`` with ``th = w t + phi`` (in phase with the
fundamental; a negative coefficient is a harmonic in antiphase), computed from ``cos(th)``
by the Chebyshev identities in :func:`gear_ros.core.dde._accel`.
"""
from dataclasses import dataclass
import math

from gear_ros.core.params import check_fields, param, TIME
from gear_ros.loop.actuator import FORCE
from gear_ros.loop.rng import LOAD, normals
from gear_ros.loop.sensor import _check_read_only
from numba import njit
import numpy as np


@dataclass(frozen=True)
class LoadParams:
    """Random load fluctuation and mesh-stiffness harmonics; ideal defaults (none)."""

    sigma: float = param(0.0, 'Standard deviation of the random load (OU, stationary)', FORCE,
                         (0.0, 10.0))
    tau_c: float = param(1.0, 'Correlation time of the random load (0 = white per step)', TIME,
                         (0.0, 1e6))
    kf2: float = param(0.0, 'Mesh stiffness 2nd harmonic amplitude (cos 2 w t)',
                       bounds=(-0.5, 0.5), read_only=True)
    kf3: float = param(0.0, 'Mesh stiffness 3rd harmonic amplitude (cos 3 w t)',
                       bounds=(-0.5, 0.5), read_only=True)


IDEAL_LOAD = LoadParams()


def validate_load(p, kf=0.0):
    """Return every problem with ``p`` in words (``kf``: the plant's fundamental)."""
    errors = check_fields(p)
    if errors:
        return errors
    if abs(kf) + abs(p.kf2) + abs(p.kf3) >= 1.0:
        errors.append(f'|kf| + |kf2| + |kf3| = {abs(kf) + abs(p.kf2) + abs(p.kf3):g} >= 1: the '
                      'mesh stiffness could become negative')
    return errors


L_A, L_Q, L_SIG = range(3)
N_PL = 3


def pack_load(p, dt):
    """Return ``(a, sigma sqrt(1 - a^2), sigma)`` for the compiled load step."""
    errors = validate_load(p)
    if errors:
        raise ValueError('; '.join(errors))
    a = math.exp(-dt / p.tau_c) if p.tau_c > 0.0 else 0.0
    return np.array([a, p.sigma * math.sqrt(-math.expm1(-2.0 * dt / p.tau_c))
                     if p.tau_c > 0.0 else p.sigma, p.sigma])


N_SL = 7


def load_state():
    """Return the load state before step 0: value, next step, cached block index, 4 normals."""
    S = np.zeros(N_SL)
    S[2] = -1.0
    return S


@njit(cache=True, inline='always')
def load_normal(S, seed, k):
    """Return the standard normal of the load at step ``k`` (block ``k // 4``, cached in S)."""
    b = math.floor(k * 0.25)
    if S[2] != b:
        S[3], S[4], S[5], S[6] = normals(seed, LOAD, b, 0)
        S[2] = b
    return S[3 + int(k - 4.0 * b)]


@njit(cache=True, inline='always')
def load_step(P, S, seed, k):
    """Return the load held over step ``k`` (``S[0]``: the current value, ``S[1]``: next k)."""
    if P[L_SIG] > 0.0:
        z = load_normal(S, seed, k)
        S[0] = P[L_SIG] * z if k == 0 else P[L_A] * S[0] + P[L_Q] * z
    S[1] = k + 1.0
    return S[0]


@njit(cache=True)
def _load(P, S, seed, k):
    return load_step((P[0], P[1], P[2]), S, seed, k)


class LoadChain:
    """Per-step random load for the plant node (the same compiled step as the offline loop)."""

    def __init__(self, params, dt, seed=0):
        self._P = pack_load(params, dt)
        self.params, self.dt, self.seed = params, dt, int(seed)
        self._S = load_state()

    def set_params(self, params):
        """Use ``params`` from the next step on (``kf2``/``kf3`` are read-only: the stepper's)."""
        _check_read_only(self.params, params)
        self._P = pack_load(params, self.dt)
        self.params = params

    def force(self, k):
        """Return the random load held over step ``k`` (steps in order from 0)."""
        if k != int(self._S[1]):
            raise ValueError(f'load expects step {int(self._S[1])}, got {k}')
        return _load(self._P, self._S, self.seed, float(k))
