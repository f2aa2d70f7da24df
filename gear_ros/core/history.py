"""
Delay line: a fixed-capacity ring of (t, x, x') samples with cubic Hermite lookup.

The kernels are compiled with numba and shared by the offline integrator (``dde.py``) and the
controller node, so a closed loop over ROS and the offline ``sampled`` solution evaluate the
same arithmetic. Linear interpolation would cap RK4 at second order; cubic Hermite keeps four.

Lookup of ``x`` on ``[t_j, t_j+1]`` uses ``x`` and ``x'`` at both ends. Lookup of ``x'`` uses
``x''`` at both ends when stored (the integrator stores it), otherwise three-point estimates from
samples ``j-1, j, j+1``. Either way a lookup depends only on samples at or before ``t_j+1``, so
its value never changes when newer samples arrive (what lets a controller compute ahead).
History for ``t < t0`` is constant (jitcdde's ``constant_past``): the first sample's state.
"""
import math

from numba import njit
import numpy as np

# meta[0]: samples pushed so far; newest global index = meta[0] - 1, slot = index & (cap - 1).
_COUNT = 0


@njit(cache=True, inline='always')
def hermite_weights(s, h):
    """Weights of (y0, dy0, y1, dy1) for cubic Hermite on [t0, t0 + h] at t0 + s h."""
    s2 = s * s
    s3 = s2 * s
    return 2.0 * s3 - 3.0 * s2 + 1.0, (s3 - 2.0 * s2 + s) * h, 3.0 * s2 - 2.0 * s3, (s3 - s2) * h


@njit(cache=True, inline='always')
def hermite(s, h, y0, dy0, y1, dy1):
    """Cubic Hermite on [t0, t0 + h] at t0 + s h from values and slopes at both ends."""
    w0, w1, w2, w3 = hermite_weights(s, h)
    return w0 * y0 + w1 * dy0 + w2 * y1 + w3 * dy1


@njit(cache=True, inline='always')
def slopes3(h1, h2, ym, y0, y1):
    """Three-point slopes at the middle and last of samples spaced h1, h2 (2nd order)."""
    d0 = -h2 / (h1 * (h1 + h2)) * ym + (h2 - h1) / (h1 * h2) * y0 + h1 / (h2 * (h1 + h2)) * y1
    d1 = (h2 / (h1 * (h1 + h2)) * ym - (h1 + h2) / (h1 * h2) * y0
          + (h1 + 2.0 * h2) / (h2 * (h1 + h2)) * y1)
    return d0, d1


@njit(cache=True, inline='always')
def buf_push(bt, bx, bv, ba, meta, t, x, v, a):
    """Append a sample (t strictly increasing)."""
    n = meta[_COUNT]
    cap = bt.shape[0]
    if n > 0 and not t > bt[(n - 1) & (cap - 1)]:
        raise ValueError('sample time must increase strictly')
    i = n & (cap - 1)
    bt[i] = t
    bx[i] = x
    bv[i] = v
    ba[i] = a
    meta[_COUNT] = n + 1


@njit(cache=True, inline='always')
def buf_set_accel(ba, meta, a):
    """Set x'' of the newest sample (the integrator knows it one stage later)."""
    ba[(meta[_COUNT] - 1) & (ba.shape[0] - 1)] = a


@njit(cache=True)
def _locate(bt, n, cap, tq):
    """Return global j with t_j <= tq < t_j+1 (j = newest - 1 when tq is the newest time)."""
    lo = max(0, n - cap)
    hi = n - 1
    t_lo = bt[lo & (cap - 1)]
    t_hi = bt[hi & (cap - 1)]
    if hi == lo:
        return lo
    # Uniform-spacing guess, then walk: O(1) for the integrator's fixed step.
    j = lo + int((tq - t_lo) / (t_hi - t_lo) * (hi - lo))
    j = min(max(j, lo), hi - 1)
    while j > lo and bt[j & (cap - 1)] > tq:
        j -= 1
    while j < hi - 1 and bt[(j + 1) & (cap - 1)] <= tq:
        j += 1
    return j


@njit(cache=True)
def buf_lookup(bt, bx, bv, ba, meta, tq):
    """Return (x, x') at ``tq``; raise ValueError outside the held span."""
    n = meta[_COUNT]
    cap = bt.shape[0]
    if n == 0:
        raise ValueError('delay buffer is empty')
    newest = n - 1
    if tq > bt[newest & (cap - 1)]:
        raise ValueError('lookup time is newer than the newest sample')
    oldest = max(0, n - cap)
    if tq < bt[oldest & (cap - 1)]:
        if oldest == 0:
            return bx[0], bv[0]          # constant history before t0
        raise ValueError('lookup time is older than the buffer holds (delay beyond the buffer)')
    if n == 1:
        return bx[0], bv[0]
    j = _locate(bt, n, cap, tq)
    i0 = j & (cap - 1)
    i1 = (j + 1) & (cap - 1)
    h = bt[i1] - bt[i0]
    s = (tq - bt[i0]) / h
    if s == 0.0:
        return bx[i0], bv[i0]
    x = hermite(s, h, bx[i0], bv[i0], bx[i1], bv[i1])
    a0 = ba[i0]
    a1 = ba[i1]
    if not (math.isfinite(a0) and math.isfinite(a1)):
        if j > oldest:
            im = (j - 1) & (cap - 1)
            a0, a1 = slopes3(bt[i0] - bt[im], h, bv[im], bv[i0], bv[i1])
        else:
            a0 = (bv[i1] - bv[i0]) / h
            a1 = a0
    v = hermite(s, h, bv[i0], a0, bv[i1], a1)
    return x, v


def capacity_for(max_delay, dt):
    """Return the capacity to look ``max_delay`` back at step ``dt`` (with stencil margin)."""
    need = int(math.ceil(max_delay / dt)) + 4
    return 1 << (need - 1).bit_length()          # a power of two: slots by bit mask


class DelayBuffer:
    """
    Ring buffer of (t, x, x') samples with cubic Hermite lookup at ``t - tau``.

    Parameters
    ----------
    capacity : int
        Samples held (a power of two; see :func:`capacity_for`); older ones are overwritten.
    t0, x0, v0 : float
        First sample; the history before ``t0`` is the constant state ``(x0, v0)``.

    """

    def __init__(self, capacity, t0=0.0, x0=0.0, v0=0.0):
        if capacity < 4 or capacity & (capacity - 1):
            raise ValueError(f'capacity must be a power of two >= 4, got {capacity}')
        self.t = np.zeros(capacity)
        self.x = np.zeros(capacity)
        self.v = np.zeros(capacity)
        self.a = np.full(capacity, np.nan)
        self.meta = np.zeros(1, dtype=np.int64)
        self.push(t0, x0, v0)

    @classmethod
    def for_delay(cls, max_delay, dt, t0=0.0, x0=0.0, v0=0.0):
        """Return a buffer able to look ``max_delay`` back at sample spacing ``dt``."""
        return cls(capacity_for(max_delay, dt), t0, x0, v0)

    def push(self, t, x, v, a=math.nan):
        """Append a sample; ``t`` must be newer than the newest."""
        buf_push(self.t, self.x, self.v, self.a, self.meta, float(t), float(x), float(v),
                 float(a))

    def lookup(self, t):
        """Return ``(x, x')`` at time ``t`` (at most the newest sample time)."""
        return buf_lookup(self.t, self.x, self.v, self.a, self.meta, float(t))

    def __len__(self):
        return int(min(self.meta[_COUNT], self.t.shape[0]))

    @property
    def capacity(self):
        """Return the number of samples held at most."""
        return self.t.shape[0]

    @property
    def newest_t(self):
        """Time of the newest sample."""
        return float(self.t[(self.meta[_COUNT] - 1) & (self.capacity - 1)])

    @property
    def oldest_t(self):
        """Time of the oldest sample still held."""
        return float(self.t[max(0, self.meta[_COUNT] - self.capacity) & (self.capacity - 1)])


@njit(cache=True, inline='always')
def grid_tap(r, h):
    """
    Lookup plan for a point ``r <= 0`` steps from the newest sample, samples spaced exactly ``h``.

    Returns ``(m, s, w0, w1, w2, w3)``: the point lies a fraction ``s`` into the interval that
    starts ``m`` samples from the newest, with its Hermite weights. A fixed delay at a fixed
    stage has one plan for a whole run, so the integrator computes it once.
    """
    m = math.floor(r)
    s = r - m
    w0, w1, w2, w3 = hermite_weights(s, h)
    return int(m), s, w0, w1, w2, w3


@njit(cache=True, inline='always')
def _tap_index(count, cap, m):
    """Global index of the interval start; raise when the buffer no longer holds it."""
    j = count - 1 + m
    if j >= 0 and j < count - cap:
        raise ValueError('lookup time is older than the buffer holds (delay beyond the buffer)')
    return j


@njit(cache=True, inline='always')
def tap_x(bx, bv, count, tap):
    """Return x at the point of ``tap`` (see :func:`grid_tap`), ``count`` samples pushed."""
    m, s, w0, w1, w2, w3 = tap
    cap = bx.shape[0]
    j = _tap_index(count, cap, m)
    if j < 0:
        return bx[0]
    i0 = j & (cap - 1)
    if s == 0.0:
        return bx[i0]
    i1 = (j + 1) & (cap - 1)
    return w0 * bx[i0] + w1 * bv[i0] + w2 * bx[i1] + w3 * bv[i1]


@njit(cache=True, inline='always')
def tap_v(bv, ba, count, tap, h):
    """Return x' at the point of ``tap``; x'' not stored: three-point slopes (2nd order)."""
    m, s, w0, w1, w2, w3 = tap
    cap = bv.shape[0]
    j = _tap_index(count, cap, m)
    if j < 0:
        return bv[0]
    i0 = j & (cap - 1)
    if s == 0.0:
        return bv[i0]
    i1 = (j + 1) & (cap - 1)
    a0 = ba[i0]
    a1 = ba[i1]
    if not (math.isfinite(a0) and math.isfinite(a1)):
        if j > max(0, count - cap):
            a0, a1 = slopes3(h, h, bv[(j - 1) & (cap - 1)], bv[i0], bv[i1])
        else:
            a0 = (bv[i1] - bv[i0]) / h
            a1 = a0
    return w0 * bv[i0] + w1 * a0 + w2 * bv[i1] + w3 * a1


@njit(cache=True, inline='always')
def grid_x(bx, bv, meta, r, h):
    """
    Return x at ``r <= 0`` steps from the newest sample, for samples spaced exactly ``h``.

    The same Hermite arithmetic as :func:`buf_lookup` without a time search (times are ``k h``).
    """
    return tap_x(bx, bv, meta[_COUNT], grid_tap(r, h))


@njit(cache=True, inline='always')
def grid_v(bv, ba, meta, r, h):
    """Return x' at ``r <= 0`` steps from the newest sample (see :func:`grid_x`)."""
    return tap_v(bv, ba, meta[_COUNT], grid_tap(r, h), h)
