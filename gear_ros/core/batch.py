"""
Batch RK4 kernel: many parameter sets advanced in lock step, structure of arrays.

The single-run kernel (:func:`gear_ros.core.dde._run_to_steady`) integrates one trajectory at a
time; this module advances a whole batch of parameter sets that share the forcing frequency
and the step ``dt``, so that every member takes the same steps and the same whole forcing
periods. Per RK stage the inner loop runs over the members (parameters, tap plans, states and
delay lines stored member by member in contiguous arrays), which lets LLVM vectorise it, and
``cos(w t + phi)`` is computed once per stage for the whole batch when the members share the
forcing phase ``phi`` (a fresh start; a continued sweep carries one phase per member).

Contract: for every member the arithmetic is the single-run kernel's, operation for operation
(same expressions, same order, no fast-math), so a member's amplitude, mean, period count and
flags equal those of :func:`gear_ros.core.steady_batch` / :func:`gear_ros.core.frequency_sweep`
bit for bit (tested). Only the ``continuous`` control law is implemented here.

Besides the half peak-to-peak amplitude the kernel returns the first harmonic: the amplitude
``hypot(a, b)`` of the least-squares fit ``x ~ m + a cos(w t + phi) + b sin(w t + phi)`` over
the samples of the same settled periods (a fit, not a DFT: the period is not a whole number of
steps, and the fit has no leakage from the mean).
"""
import math

from gear_ros.core.dde import (_check, _plan, _substep, as_tuple, BHI, BLO, BMID, CONTINUOUS,
                               D1, D2, DT, ENABLED, ETA, F, F0, G1, G2, KF, N_P, OMEGA, pack,
                               PHI, TAUD, TAUV, UMAX, XLIM)
from gear_ros.core.history import capacity_for
from gear_ros.core.params import with_updates
from gear_ros.core.sweep import DEFAULTS
from numba import njit
import numpy as np

# Rows of the per-member float table Q (tap plans: s, w0..w3 of the mid / end lookups of x / x').
(Q_ETA, Q_D1, Q_D2, Q_F0, Q_F, Q_KF, Q_G1, Q_G2, Q_UMAX, Q_EN, Q_XLIM, Q_TAUD, Q_TAUV, Q_PHI,
 Q_BLO, Q_BHI) = range(16)
Q_TAP = 16            # 4 lookups (mid x, mid v, end x, end v) x (s, w0, w1, w2, w3)
N_Q = Q_TAP + 20
# Rows of the output table (one column per member).
(O_AMP, O_MEAN, O_PERIODS, O_CONV, O_DIV, O_STEPS) = range(6)
O_SUMS = 6            # n, sum c, sum s, sum cc, sum ss, sum cs, sum x, sum xc, sum xs
N_OUT = O_SUMS + 9


def _tables(P_rows):
    """Per-member tables (Q, tap offsets) from packed parameter vectors, one row per member."""
    B = P_rows.shape[0]
    Q = np.zeros((N_Q, B))
    M = np.zeros((4, B), dtype=np.int64)
    cols = {Q_ETA: ETA, Q_D1: D1, Q_D2: D2, Q_F0: F0, Q_F: F, Q_KF: KF, Q_G1: G1, Q_G2: G2,
            Q_UMAX: UMAX, Q_EN: ENABLED, Q_XLIM: XLIM, Q_TAUD: TAUD, Q_TAUV: TAUV, Q_PHI: PHI,
            Q_BLO: BLO, Q_BHI: BHI}
    for row, col in cols.items():
        Q[row] = P_rows[:, col]
    _fill_taps(P_rows, Q, M)
    return Q, M


@njit(cache=True)
def _fill_taps(P_rows, Q, M):
    for i in range(P_rows.shape[0]):
        _, mid, end = _plan(as_tuple(P_rows[i]), CONTINUOUS)
        for n, tap in enumerate((mid[0], mid[1], end[0], end[1])):
            m, s, w0, w1, w2, w3 = tap
            M[n, i] = m
            Q[Q_TAP + 5 * n, i] = s
            Q[Q_TAP + 5 * n + 1, i] = w0
            Q[Q_TAP + 5 * n + 2, i] = w1
            Q[Q_TAP + 5 * n + 3, i] = w2
            Q[Q_TAP + 5 * n + 4, i] = w3


@njit(cache=True, inline='always')
def _tap_x(bx, bv, i, cnt, mask, m, s, w0, w1, w2, w3):
    """``history.tap_x`` for member ``i`` (rows of ``bx``, ``bv``), as branch-free selects."""
    j = cnt - 1 + m
    i0 = j & mask
    i1 = (j + 1) & mask
    r = w0 * bx[i, i0] + w1 * bv[i, i0] + w2 * bx[i, i1] + w3 * bv[i, i1]
    r = bx[i, i0] if s == 0.0 else r
    return bx[i, 0] if j < 0 else r


@njit(cache=True, inline='always')
def _tap_v(bv, ba, i, cnt, mask, m, s, w0, w1, w2, w3):
    """
    ``history.tap_v`` for member ``i`` with x'' stored at both ends.

    In continuous mode every sample a lookup reads has its x'' set (the newest one gets it at
    the first stage of the step, before any lookup that could reach it), so the three-point
    fallback of ``tap_v`` is never taken there and is left out.
    """
    j = cnt - 1 + m
    i0 = j & mask
    i1 = (j + 1) & mask
    r = w0 * bv[i, i0] + w1 * ba[i, i0] + w2 * bv[i, i1] + w3 * ba[i, i1]
    r = bv[i, i0] if s == 0.0 else r
    return bv[i, 0] if j < 0 else r


@njit(cache=True, inline='always')
def _fb(en, g1, g2, umax, xd, vd):
    """``dde._feedback`` (zero when disabled)."""
    u = g1 * xd + g2 * vd
    if umax > 0.0:
        u = min(max(u, -umax), umax)
    return 0.0 if en == 0.0 else u


@njit(cache=True, inline='always')
def _lookups(Q, M, bx, bv, ba, i, cnt, mask, n):
    """Delayed (x, x') of member ``i`` at lookup ``n`` (0 mid, 1 end) of the current step."""
    q = Q_TAP + 10 * n
    xd = _tap_x(bx, bv, i, cnt, mask, M[2 * n, i], Q[q, i], Q[q + 1, i], Q[q + 2, i],
                Q[q + 3, i], Q[q + 4, i])
    vd = _tap_v(bv, ba, i, cnt, mask, M[2 * n + 1, i], Q[q + 5, i], Q[q + 6, i], Q[q + 7, i],
                Q[q + 8, i], Q[q + 9, i])
    return xd, vd


@njit(cache=True, inline='always')
def _needs_split(blo, bhi, bmid, t, h):
    """Tell whether the step from ``t`` holds a breakpoint strictly inside (as ``dde._rk4``)."""
    if not (bhi > t and blo < t + h):
        return False
    s0 = 0.0
    for b in (blo, bmid, bhi):
        sb = (b - t) / h
        if sb > s0 + 1e-9 and sb < 1.0 - 1e-9:
            return True
    return False


@njit(cache=True)
def _split_step(P, bx, bv, ba, cnt, k, x, v):
    """Take the split branch of ``dde._rk4`` for one member (x'' at the step start set)."""
    h = P[DT]
    t = k * h
    meta = np.array([cnt], dtype=np.int64)
    s0 = 0.0
    xs, vs = x, v
    for b in (P[BLO], P[BMID], P[BHI]):
        sb = (b - t) / h
        if sb > s0 + 1e-9 and sb < 1.0 - 1e-9:
            xs, vs = _substep(P, bx, bv, ba, meta, t, s0, sb, xs, vs)
            s0 = sb
    return _substep(P, bx, bv, ba, meta, t, s0, 1.0, xs, vs)


@njit(cache=True)
def _swap(i, j, cap, Q, M, P_rows, bx, bv, ba, cnt, xs, vs, xde, vde, hi, lo, sums, perm):
    """Exchange members ``i`` and ``j`` in every per-member array."""
    for r in range(Q.shape[0]):
        Q[r, i], Q[r, j] = Q[r, j], Q[r, i]
    for r in range(M.shape[0]):
        M[r, i], M[r, j] = M[r, j], M[r, i]
    for r in range(P_rows.shape[1]):
        P_rows[i, r], P_rows[j, r] = P_rows[j, r], P_rows[i, r]
    for r in range(cap):
        bx[i, r], bx[j, r] = bx[j, r], bx[i, r]
        bv[i, r], bv[j, r] = bv[j, r], bv[i, r]
        ba[i, r], ba[j, r] = ba[j, r], ba[i, r]
    for r in range(hi.shape[0]):
        hi[r, i], hi[r, j] = hi[r, j], hi[r, i]
        lo[r, i], lo[r, j] = lo[r, j], lo[r, i]
        for c in range(sums.shape[1]):
            sums[r, c, i], sums[r, c, j] = sums[r, c, j], sums[r, c, i]
    cnt[i], cnt[j] = cnt[j], cnt[i]
    xs[i], xs[j] = xs[j], xs[i]
    vs[i], vs[j] = vs[j], vs[i]
    xde[i], xde[j] = xde[j], xde[i]
    vde[i], vde[j] = vde[j], vde[i]
    perm[i], perm[j] = perm[j], perm[i]


@njit(cache=True)
def _batch_to_steady(P_rows, Q, M, cap, bx, bv, ba, cnt, xs, vs, omega, h, shared,
                     min_periods, max_periods, tol, settle, out, perm):
    """
    Run every member to steady state (``dde._run_to_steady`` per member, in lock step).

    Members finished (settled, diverged or out of periods) are swapped to the end of the
    arrays so the loops run over the first ``n_act`` only; ``perm[i]`` is the original index of
    the member now in column/row ``i``. Results go to ``out[:, perm[i]]``.
    """
    B = xs.shape[0]
    mask = cap - 1
    period = 2.0 * math.pi / omega
    R = settle + 1
    hi = np.empty((R, B))
    lo = np.empty((R, B))
    sums = np.zeros((R, 9, B))
    tsum = np.zeros((R, 6))
    xde = np.empty(B)
    vde = np.empty(B)
    xn = np.empty(B)
    vn = np.empty(B)
    a1v = np.empty(B)
    xma = np.empty(B)
    vma = np.empty(B)
    okv = np.empty(B, dtype=np.bool_)
    c1a = np.empty(B)
    c2a = np.empty(B)
    c4a = np.empty(B)
    s4a = np.empty(B)
    split_any_hi = -math.inf
    for i in range(B):
        split_any_hi = max(split_any_hi, Q[Q_BHI, i])
    # Start lookups (dde._plan: the start taps are the end taps seen one sample later).
    for i in range(B):
        xd, vd = _lookups(Q, M, bx, bv, ba, i, cnt[i] - 1, mask, 1)
        xde[i] = xd
        vde[i] = vd
    n_act = B
    k = 0.0
    c4s = 0.0
    s4s = 0.0
    phi0 = Q[Q_PHI, 0]
    for i in range(B):
        c1a[i] = math.cos(omega * (k * h) + Q[Q_PHI, i])
    p = 0
    while p < max_periods and n_act > 0:
        slot = p % R
        for c in range(6):
            tsum[slot, c] = 0.0
        for i in range(n_act):
            hi[slot, i] = -math.inf
            lo[slot, i] = math.inf
            for c in range(9):
                sums[slot, c, i] = 0.0
        t_end = (p + 1) * period
        while k * h < t_end - 1e-12:
            t = k * h
            # Forcing phase at the stages: once for the batch when it shares phi.
            if shared:
                c2s = math.cos(omega * (t + 0.5 * h) + phi0)
                arg = omega * ((k + 1.0) * h) + phi0
                c4s = math.cos(arg)
                s4s = math.sin(arg)
                for i in range(n_act):
                    c2a[i] = c2s
                    c4a[i] = c4s
                    s4a[i] = s4s
            else:
                for i in range(n_act):
                    ph = Q[Q_PHI, i]
                    c2a[i] = math.cos(omega * (t + 0.5 * h) + ph)
                    arg = omega * ((k + 1.0) * h) + ph
                    c4a[i] = math.cos(arg)
                    s4a[i] = math.sin(arg)
            # Stage 1 (contiguous arrays only: vectorised).
            for i in range(n_act):
                x = xs[i]
                v = vs[i]
                c1 = c1a[i]
                u1 = _fb(Q[Q_EN, i], Q[Q_G1, i], Q[Q_G2, i], Q[Q_UMAX, i],
                         x if Q[Q_TAUD, i] == 0.0 else xde[i],
                         v if Q[Q_TAUV, i] == 0.0 else vde[i])
                a1v[i] = (-Q[Q_ETA, i] * v - (1.0 + Q[Q_KF, i] * c1)
                          * (Q[Q_D1, i] * x + Q[Q_D2, i] * x * x * x)
                          + Q[Q_F0, i] + Q[Q_F, i] * c1 + u1)
            # x'' of the newest sample, then the delay-line lookups (gathers: scalar loop).
            for i in range(n_act):
                c = cnt[i]
                ba[i, (c - 1) & mask] = a1v[i]
                xm, vm = _lookups(Q, M, bx, bv, ba, i, c, mask, 0)
                xe, ve = _lookups(Q, M, bx, bv, ba, i, c, mask, 1)
                xma[i] = xm
                vma[i] = vm
                xde[i] = xe
                vde[i] = ve
            # Stages 2 to 4 and the new state (contiguous arrays only: vectorised).
            for i in range(n_act):
                eta = Q[Q_ETA, i]
                d1 = Q[Q_D1, i]
                d2 = Q[Q_D2, i]
                f0 = Q[Q_F0, i]
                f = Q[Q_F, i]
                kf = Q[Q_KF, i]
                g1 = Q[Q_G1, i]
                g2 = Q[Q_G2, i]
                umax = Q[Q_UMAX, i]
                en = Q[Q_EN, i]
                zd = Q[Q_TAUD, i] == 0.0
                zv = Q[Q_TAUV, i] == 0.0
                c2 = c2a[i]
                c4 = c4a[i]
                x = xs[i]
                v = vs[i]
                a1 = a1v[i]
                xm = xma[i]
                vm = vma[i]
                x2 = x + 0.5 * h * v
                v2 = v + 0.5 * h * a1
                u2 = _fb(en, g1, g2, umax, x2 if zd else xm, v2 if zv else vm)
                a2 = -eta * v2 - (1.0 + kf * c2) * (d1 * x2 + d2 * x2 * x2 * x2) + f0 + f * c2 + u2
                x3 = x + 0.5 * h * v2
                v3 = v + 0.5 * h * a2
                u3 = _fb(en, g1, g2, umax, x3 if zd else xm, v3 if zv else vm)
                a3 = -eta * v3 - (1.0 + kf * c2) * (d1 * x3 + d2 * x3 * x3 * x3) + f0 + f * c2 + u3
                x4 = x + h * v3
                v4 = v + h * a3
                u4 = _fb(en, g1, g2, umax, x4 if zd else xde[i], v4 if zv else vde[i])
                a4 = -eta * v4 - (1.0 + kf * c4) * (d1 * x4 + d2 * x4 * x4 * x4) + f0 + f * c4 + u4
                xn[i] = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
                vn[i] = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            if split_any_hi > t:
                for i in range(n_act):
                    if _needs_split(Q[Q_BLO, i], Q[Q_BHI, i], P_rows[i, BMID], t, h):
                        P = as_tuple(P_rows[i])
                        xnew, vnew = _split_step(P, bx[i, :cap], bv[i, :cap], ba[i, :cap],
                                                 cnt[i], k, xs[i], vs[i])
                        xn[i] = xnew
                        vn[i] = vnew
            # Accept the step (contiguous: vectorised), then push the samples (scatter).
            for i in range(n_act):
                xnew = xn[i]
                vnew = vn[i]
                ok = math.isfinite(xnew) and math.isfinite(vnew) and abs(xnew) <= Q[Q_XLIM, i]
                okv[i] = ok
                c4 = c4a[i]
                s4 = s4a[i]
                xs[i] = xnew if ok else xs[i]
                vs[i] = vnew if ok else vs[i]
                hi[slot, i] = xnew if (ok and xnew > hi[slot, i]) else hi[slot, i]
                lo[slot, i] = xnew if (ok and xnew < lo[slot, i]) else lo[slot, i]
                xw = xnew if ok else 0.0
                sums[slot, 6, i] += xw
                sums[slot, 7, i] += xw * c4
                sums[slot, 8, i] += xw * s4
                c1a[i] = c4
            # Sums of the fit's basis: once for the batch when it shares the phase.
            if shared:
                tsum[slot, 0] += 1.0
                tsum[slot, 1] += c4s
                tsum[slot, 2] += s4s
                tsum[slot, 3] += c4s * c4s
                tsum[slot, 4] += s4s * s4s
                tsum[slot, 5] += c4s * s4s
            else:
                for i in range(n_act):
                    c4 = c4a[i]
                    s4 = s4a[i]
                    w = 1.0 if okv[i] else 0.0
                    sums[slot, 0, i] += w
                    sums[slot, 1, i] += w * c4
                    sums[slot, 2, i] += w * s4
                    sums[slot, 3, i] += w * (c4 * c4)
                    sums[slot, 4, i] += w * (s4 * s4)
                    sums[slot, 5, i] += w * (c4 * s4)
            for i in range(n_act):
                if okv[i]:
                    slot_new = cnt[i] & mask
                    bx[i, slot_new] = xn[i]
                    bv[i, slot_new] = vn[i]
                    cnt[i] += 1
            k += 1.0
            # Diverged members leave the batch at once (the single-run kernel returns there).
            i = 0
            while i < n_act:
                if okv[i]:
                    i += 1
                    continue
                o = perm[i]
                out[O_AMP, o] = math.nan
                out[O_MEAN, o] = math.nan
                out[O_PERIODS, o] = p
                out[O_CONV, o] = 0.0
                out[O_DIV, o] = 1.0
                out[O_STEPS, o] = k - 1.0
                for c in range(9):
                    out[O_SUMS + c, o] = math.nan
                n_act -= 1
                if i != n_act:
                    _swap(i, n_act, cap, Q, M, P_rows, bx, bv, ba, cnt, xs, vs, xde, vde, hi, lo,
                          sums, perm)
                    okv[i], okv[n_act] = okv[n_act], okv[i]
                    c1a[i], c1a[n_act] = c1a[n_act], c1a[i]
        p += 1
        if p < max(min_periods, settle + 1) and p < max_periods:
            continue
        i = 0
        while i < n_act:
            ok = False
            if p >= max(min_periods, settle + 1):
                ok = True
                last = (p - 1) % R
                ref = 0.5 * (hi[last, i] - lo[last, i])
                scale = max(abs(ref), 1e-6) * tol
                for q in range(p - settle, p):
                    a_q = 0.5 * (hi[q % R, i] - lo[q % R, i])
                    a_prev = 0.5 * (hi[(q - 1) % R, i] - lo[(q - 1) % R, i])
                    if abs(a_q - a_prev) > scale:
                        ok = False
                        break
            if not (ok or p >= max_periods):
                i += 1
                continue
            first = max(0, p - settle)
            x_max = -math.inf
            x_min = math.inf
            o = perm[i]
            for c in range(9):
                out[O_SUMS + c, o] = 0.0
            for q in range(first, p):
                x_max = max(x_max, hi[q % R, i])
                x_min = min(x_min, lo[q % R, i])
                for c in range(9):
                    if shared and c < 6:
                        out[O_SUMS + c, o] += tsum[q % R, c]
                    else:
                        out[O_SUMS + c, o] += sums[q % R, c, i]
            out[O_AMP, o] = 0.5 * (x_max - x_min)
            out[O_MEAN, o] = 0.5 * (x_max + x_min)
            out[O_PERIODS, o] = p
            out[O_CONV, o] = 1.0 if (p < max_periods or ok) else 0.0
            out[O_DIV, o] = 0.0
            out[O_STEPS, o] = k
            n_act -= 1
            if i != n_act:
                _swap(i, n_act, cap, Q, M, P_rows, bx, bv, ba, cnt, xs, vs, xde, vde, hi, lo, sums,
                      perm)
                c1a[i], c1a[n_act] = c1a[n_act], c1a[i]


class BatchState:
    """
    State of a batch of trajectories: delay lines (one row per member), ``x``, ``x'``, counts.

    Starts from each member's constant history ``(x0, 0)`` at ``t = 0``; a continued sweep
    passes the same state from one detuning to the next (its time restarts at 0 each segment,
    as ``frequency_sweep`` shifts its history).
    """

    def __init__(self, x0, cap):
        x0 = np.asarray(x0, dtype=float)
        n = x0.size
        # Rows of cap samples (a power of two), padded so that the members' rows, and the
        # three arrays, start in different cache sets (a stride of cap doubles would put the
        # same slot of every member in one set: conflict misses).
        self.cap = cap
        self.bx = np.zeros((n, cap + 8))
        self.bv = np.zeros((n, cap + 24))
        self.ba = np.full((n, cap + 40), np.nan)
        self.bx[:, 0] = x0
        self.cnt = np.ones(n, dtype=np.int64)
        self.x = x0.copy()
        self.v = np.zeros(n)

    def take(self, idx):
        """Return the members ``idx`` as a new state (copies)."""
        sub = BatchState.__new__(BatchState)
        sub.cap = self.cap
        for name in ('bx', 'bv', 'ba', 'cnt', 'x', 'v'):
            setattr(sub, name, getattr(self, name)[idx].copy())
        return sub

    def put(self, idx, sub):
        """Write the members of ``sub`` back at ``idx``."""
        for name in ('bx', 'bv', 'ba', 'cnt', 'x', 'v'):
            getattr(self, name)[idx] = getattr(sub, name)


def _run_rows(P_rows, state, opts):
    """
    Run one batch (members sharing omega and dt) to steady state; ``state`` advances in place.

    Returns the output table ``(N_OUT, n)`` in member order.
    """
    n = P_rows.shape[0]
    out = np.full((N_OUT, n), np.nan)
    if n == 0:
        return out
    omega, h = P_rows[0, OMEGA], P_rows[0, DT]
    if np.any(P_rows[:, OMEGA] != omega) or np.any(P_rows[:, DT] != h):
        raise ValueError('a batch needs one forcing frequency and one step dt')
    shared = bool(np.all(P_rows[:, PHI] == P_rows[0, PHI]))
    P_rows = np.ascontiguousarray(P_rows, dtype=float).copy()
    Q, M = _tables(P_rows)
    perm = np.arange(n, dtype=np.int64)
    _batch_to_steady(P_rows, Q, M, state.cap, state.bx, state.bv, state.ba, state.cnt, state.x,
                     state.v, omega, h, shared, int(opts['min_periods']), int(opts['max_periods']),
                     float(opts['tol']), int(opts['settle']), out, perm)
    for name in ('bx', 'bv', 'ba', 'cnt', 'x', 'v'):
        arr = getattr(state, name)
        restored = np.empty_like(arr)
        restored[perm] = arr
        arr[...] = restored
    return out


def first_harmonic(out):
    """
    First-harmonic amplitude per member from the kernel's window sums (NaN where none).

    Solves the normal equations of ``x ~ m + a c + b s`` over the settled window.
    """
    s = out[O_SUMS:O_SUMS + 9].T
    n, sc, ss, scc, sss, scs, sx, sxc, sxs = s.T
    A = np.stack([np.stack([n, sc, ss], -1), np.stack([sc, scc, scs], -1),
                  np.stack([ss, scs, sss], -1)], -2)
    rhs = np.stack([sx, sxc, sxs], -1)
    good = np.all(np.isfinite(s), axis=1) & (n > 3)
    amp = np.full(s.shape[0], np.nan)
    if np.any(good):
        coef = np.linalg.solve(A[good], rhs[good][..., None])[..., 0]
        amp[good] = np.hypot(coef[:, 1], coef[:, 2])
    return amp


def _result(out):
    diverged = out[O_DIV] == 1.0
    return {'amplitude': np.where(diverged, np.nan, out[O_AMP]),
            'first_harmonic': np.where(diverged, np.nan, first_harmonic(out)),
            'mean': np.where(diverged, np.nan, out[O_MEAN]),
            'periods': out[O_PERIODS].astype(int), 'converged': out[O_CONV] == 1.0,
            'diverged': diverged}


def _cap(cases):
    return max(capacity_for(c.max_delay_T * p.period, p.dt) for p, c in cases)


def batch_steady(cases, batch_size=32, **settings):
    """
    Steady state of many ``(plant, ctrl)`` pairs with the batch kernel (continuous control).

    Parameters
    ----------
    cases : sequence of (PlantParams, ControllerParams)
        Each starts from its static equilibrium, as in :func:`gear_ros.core.steady_batch`.
        Cases are grouped by forcing frequency and ``dt``; each group runs in batches of at
        most ``batch_size`` members.
    batch_size : int
        Most members advanced together by one kernel call.
    **settings
        ``min_periods``, ``max_periods``, ``tol``, ``settle`` (defaults: ``sweep.DEFAULTS``).

    Returns
    -------
    dict of numpy.ndarray
        ``amplitude`` (half peak-to-peak), ``first_harmonic``, ``mean``, ``periods``,
        ``converged``, ``diverged``; equal bit for bit to ``steady_batch`` on the keys both
        have (NaN amplitudes where diverged).

    """
    opts = {**DEFAULTS, **settings}
    cases = list(cases)
    for plant, ctrl in cases:
        _check(plant, ctrl, 'continuous')
    out = np.full((N_OUT, len(cases)), np.nan)
    groups = {}
    for i, (plant, _) in enumerate(cases):
        groups.setdefault((plant.omega, plant.dt), []).append(i)
    for idx in groups.values():
        for start in range(0, len(idx), batch_size):
            part = idx[start:start + batch_size]
            sub = [cases[i] for i in part]
            P_rows = np.array([pack(p, c) for p, c in sub]).reshape(-1, N_P)
            state = BatchState([p.static_x for p, _ in sub], _cap(sub))
            out[:, part] = _run_rows(P_rows, state, opts)
    return _result(out)


def batch_sweep(cases, sigma, direction='up', batch_size=32, **settings):
    """
    Continuation sweeps along the detuning for many ``(plant, ctrl)`` pairs at once.

    Each case is :func:`gear_ros.core.frequency_sweep` (``plant.sigma`` replaced by each value
    of ``sigma``; history, state and forcing phase carried from point to point; after a
    divergence the rest of that case's sweep is NaN), computed with the batch kernel.

    Returns
    -------
    dict of numpy.ndarray
        As :func:`batch_steady`, each of shape ``(len(cases), len(sigma))``.

    """
    if direction not in ('up', 'down'):
        raise ValueError(f"direction must be 'up' or 'down', got {direction!r}")
    opts = {**DEFAULTS, **settings}
    cases = list(cases)
    sig = np.asarray(sigma, dtype=float)
    order = np.arange(sig.size) if direction == 'up' else np.arange(sig.size)[::-1]
    out = np.full((N_OUT, len(cases), sig.size), np.nan)
    out[O_DIV] = 0.0
    out[O_CONV] = 0.0
    out[O_PERIODS] = 0.0
    groups = {}
    for i, (plant, ctrl) in enumerate(cases):
        _check(plant, ctrl, 'continuous')
        groups.setdefault((plant.omega0, plant.dt), []).append(i)
    for idx in groups.values():
        for start in range(0, len(idx), batch_size):
            part = np.array(idx[start:start + batch_size])
            sub = [cases[i] for i in part]
            state = BatchState([p.static_x for p, _ in sub], _cap(sub))
            phi = np.zeros(len(sub))
            alive = np.ones(len(sub), dtype=bool)
            for n, j in enumerate(order):
                live = np.flatnonzero(alive)
                if live.size == 0:
                    break
                rows = []
                for m in live:
                    p = with_updates(sub[m][0], sigma=float(sig[j]))
                    _check(p, sub[m][1], 'continuous')
                    rows.append(pack(p, sub[m][1], float(phi[m]), breakpoints=(n == 0)))
                P_rows = np.array(rows).reshape(-1, N_P)
                seg = state.take(live)
                res = _run_rows(P_rows, seg, opts)
                state.put(live, seg)
                out[:, part[live], j] = res
                alive[live] = res[O_DIV] != 1.0
                t_end = res[O_STEPS] * P_rows[:, DT]
                phi[live] = np.fmod(phi[live] + P_rows[:, OMEGA] * t_end, 2.0 * math.pi)
    flat = out.reshape(N_OUT, -1)
    return {k: v.reshape(len(cases), sig.size) for k, v in _result(flat).items()}


__all__ = ['BatchState', 'batch_steady', 'batch_sweep', 'first_harmonic']
