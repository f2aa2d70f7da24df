"""
Batch RK4 kernel: many parameter sets advanced in lock step, structure of arrays.

The single-run kernel (:func:`gear_ros.core.dde._run_to_steady`) integrates one trajectory at a
time; this module advances a whole batch of parameter sets that share the forcing frequency
and the step ``dt``, so that every member takes the same steps and the same whole forcing
periods. The members' parameters, tap plans and states are stored member by member in
contiguous arrays, and each step runs in passes over the members (stage 1, the delayed
lookups, stages 2-4, the accept), most of which LLVM vectorises. A delayed lookup depends only
on samples at or before the end of its interval, so it is computed once, as soon as that
interval is complete, and kept in a per-member ring at the step that will read it: the steps
read one contiguous entry per lookup instead of searching the delay line. ``cos(w t + phi)`` is
computed once per stage for the whole batch when the members share the forcing phase ``phi``
(a fresh start; a continued sweep carries one phase per member).

Contract: for every member the arithmetic is the single-run kernel's, operation for operation
(same expressions, same order, no fast-math), so a member's amplitude, mean, period count and
flags equal those of :func:`gear_ros.core.steady_batch` / :func:`gear_ros.core.frequency_sweep`
bit for bit (tested), for both control laws (``continuous``, ``sampled``). The optional
``stall`` stop (off by default) ends members that cannot settle within ``max_periods``; it
changes nothing for the other members.

Besides the half peak-to-peak amplitude the kernel returns the first harmonic: the amplitude
``hypot(a, b)`` of the least-squares fit ``x ~ m + a cos(w t + phi) + b sin(w t + phi)`` over
the samples of the same settled periods (a fit, not a DFT: the period is not a whole number of
steps, and the fit has no leakage from the mean).
"""
import math

from gear_ros.core.dde import (_check, _plan, _substep, as_tuple, BHI, BLO, BMID, CONTINUOUS,
                               D1, D2, DT, ENABLED, ETA, F, F0, G1, G2, KF, MODES, N_P, OMEGA,
                               pack, PHI, TAUD, TAUV, UMAX, XLIM)
from gear_ros.core.history import capacity_for, slopes3
from gear_ros.core.params import with_updates
from gear_ros.core.sweep import DEFAULTS
from numba import njit
import numpy as np

# Rows of the per-member float table Q; each tap (one delayed lookup) has 5 rows: s, w0..w3.
(Q_ETA, Q_D1, Q_D2, Q_F0, Q_F, Q_KF, Q_G1, Q_G2, Q_UMAX, Q_EN, Q_XLIM, Q_TAUD, Q_TAUV, Q_PHI,
 Q_BLO, Q_BHI) = range(16)
Q_TAP = 16
N_TAPS = 4            # continuous: mid x, mid x', end x, end x'; sampled: start x, start x'
N_Q = Q_TAP + 5 * N_TAPS
# Rows of the output table (one column per member).
(O_AMP, O_MEAN, O_PERIODS, O_CONV, O_DIV, O_STEPS, O_STALL, O_LAST) = range(8)
O_SUMS = 8            # n, sum c, sum s, sum cc, sum ss, sum cs, sum x, sum xc, sum xs
N_OUT = O_SUMS + 9


def _tables(P_rows, mode):
    """Per-member tables (Q, tap lags) from packed parameter vectors, one row per member."""
    B = P_rows.shape[0]
    Q = np.zeros((N_Q, B))
    M = np.zeros((N_TAPS, B), dtype=np.int64)
    cols = {Q_ETA: ETA, Q_D1: D1, Q_D2: D2, Q_F0: F0, Q_F: F, Q_KF: KF, Q_G1: G1, Q_G2: G2,
            Q_UMAX: UMAX, Q_EN: ENABLED, Q_XLIM: XLIM, Q_TAUD: TAUD, Q_TAUV: TAUV, Q_PHI: PHI,
            Q_BLO: BLO, Q_BHI: BHI}
    for row, col in cols.items():
        Q[row] = P_rows[:, col]
    _fill_taps(P_rows, mode, Q, M)
    return Q, M


@njit(cache=True)
def _fill_taps(P_rows, mode, Q, M):
    """
    Tap plans per member, and each tap's lag: how many steps ahead its value is known.

    A lookup at step k of the interval ``[j, j + 1]`` (``j = k + m``, ``m`` from the plan) is
    fixed once sample ``j + 1`` and its x'' exist, i.e. at step ``j + 1``: ``-1 - m`` steps
    ahead; a lookup on a sample itself (``s = 0``) once sample ``j`` exists, ``-m`` ahead.
    """
    for i in range(P_rows.shape[0]):
        start, mid, end = _plan(as_tuple(P_rows[i]), mode)
        taps = (mid[0], mid[1], end[0], end[1]) if mode == CONTINUOUS else (
            start[0], start[1], start[0], start[1])
        for n, tap in enumerate(taps):
            m, s, w0, w1, w2, w3 = tap
            M[n, i] = max(0, -m if s == 0.0 else -1 - m)     # zero delay: the tap is unused
            Q[Q_TAP + 5 * n, i] = s
            Q[Q_TAP + 5 * n + 1, i] = w0
            Q[Q_TAP + 5 * n + 2, i] = w1
            Q[Q_TAP + 5 * n + 3, i] = w2
            Q[Q_TAP + 5 * n + 4, i] = w3


@njit(cache=True, inline='always')
def _fb(en, g1, g2, umax, xd, vd):
    """``dde._feedback`` (zero when disabled)."""
    u = g1 * xd + g2 * vd
    if umax > 0.0:
        u = min(max(u, -umax), umax)
    return 0.0 if en == 0.0 else u


@njit(cache=True, inline='always')
def _accel(eta, d1, d2, f0, f, kf, c, x, v, u):
    """``dde._accel`` without the mesh harmonics (the batch runs none), same operations."""
    return -eta * v - (1.0 + kf * c) * (d1 * x + d2 * x * x * x) + f0 + f * c + u


@njit(cache=True, inline='always')
def _put(D, Q, M, row, mask, n, i, fresh, y0, dy0, y1, dy1):
    """
    Store tap ``n`` of member ``i`` for the step it serves, from the interval just completed.

    ``(y0, dy0)`` belong to the sample before the newest, ``(y1, dy1)`` to the newest: the
    same Hermite sum as ``history.tap_x`` / ``tap_v``, operation for operation.
    """
    q = Q_TAP + 5 * n
    s = Q[q, i]
    if s == 0.0:
        D[i, n, (row + M[n, i]) & mask] = y1
    elif not fresh:
        D[i, n, (row + M[n, i]) & mask] = (Q[q + 1, i] * y0 + Q[q + 2, i] * dy0
                                           + Q[q + 3, i] * y1 + Q[q + 4, i] * dy1)


@njit(cache=True, inline='always')
def _hermite4(H, Q, i, xo, vo, ao, x, v, a):
    """
    Continuous taps of member ``i`` on the interval from ``(xo, vo, ao)`` to ``(x, v, a)``.

    ``history.tap_x`` / ``tap_v`` (x'' stored) operation for operation; a tap on the newest
    sample itself (``s = 0``) is that sample.
    """
    for n in range(N_TAPS):
        q = Q_TAP + 5 * n
        if n % 2 == 0:
            r = Q[q + 1, i] * xo + Q[q + 2, i] * vo + Q[q + 3, i] * x + Q[q + 4, i] * v
            H[n, i] = x if Q[q, i] == 0.0 else r
        else:
            r = Q[q + 1, i] * vo + Q[q + 2, i] * ao + Q[q + 3, i] * v + Q[q + 4, i] * a
            H[n, i] = v if Q[q, i] == 0.0 else r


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


@njit(cache=True, inline='never')
def _split_member(P_rows, bx, bv, ba, cap, i, cnt, k, x, v):
    """:func:`_split_step` for member ``i`` (a call kept out of the step loop's body)."""
    return _split_step(as_tuple(P_rows[i]), bx[i, :cap], bv[i, :cap], ba[i, :cap], cnt, k, x, v)


@njit(cache=True, inline='always')
def _swap1(a, i, j):
    a[i], a[j] = a[j], a[i]


@njit(cache=True)
def _swap(i, j, Q, M, P_rows, D, bx, bv, ba, lanes, hi, lo, sums, perm):
    """Exchange members ``i`` and ``j`` in every per-member array."""
    for r in range(Q.shape[0]):
        Q[r, i], Q[r, j] = Q[r, j], Q[r, i]
    for r in range(M.shape[0]):
        M[r, i], M[r, j] = M[r, j], M[r, i]
    for r in range(P_rows.shape[1]):
        P_rows[i, r], P_rows[j, r] = P_rows[j, r], P_rows[i, r]
    for n in range(D.shape[1]):
        for r in range(D.shape[2]):
            D[i, n, r], D[j, n, r] = D[j, n, r], D[i, n, r]
    for r in range(bx.shape[1]):
        bx[i, r], bx[j, r] = bx[j, r], bx[i, r]
        bv[i, r], bv[j, r] = bv[j, r], bv[i, r]
        ba[i, r], ba[j, r] = ba[j, r], ba[i, r]
    for r in range(hi.shape[0]):
        hi[r, i], hi[r, j] = hi[r, j], hi[r, i]
        lo[r, i], lo[r, j] = lo[r, j], lo[r, i]
        for c in range(sums.shape[1]):
            sums[r, c, i], sums[r, c, j] = sums[r, c, j], sums[r, c, i]
    for r in range(lanes.shape[0]):
        lanes[r, i], lanes[r, j] = lanes[r, j], lanes[r, i]
    _swap1(perm, i, j)


@njit(cache=True, inline='always')
def _stalled(hi, lo, i, p, R, stall, settle, tol, max_periods):
    """
    Tell whether member ``i`` cannot settle within ``max_periods`` at its current rate.

    Over the last ``stall`` periods the changes of the per-period amplitude are split in two
    halves; with ``e1``, ``e2`` their largest changes, the change shrinks by ``e2 / e1`` per
    ``d`` periods (the halves' distance). Stalled: no contraction (``e2 >= e1``: beating,
    quasi-periodic or chaotic motion, a growing oscillation) or, extrapolating that rate from
    the second half's start, the change reaches the settling threshold only after 1.5
    ``max_periods`` (the margin: a transient is seldom exactly geometric).
    """
    half = (stall - 1) // 2
    e1 = 0.0
    e2 = 0.0
    for n in range(stall - 1):
        q = p - stall + 1 + n
        d = abs(0.5 * (hi[q % R, i] - lo[q % R, i]) - 0.5 * (hi[(q - 1) % R, i]
                                                             - lo[(q - 1) % R, i]))
        if n < half:
            e1 = max(e1, d)
        elif n >= stall - 1 - half:
            e2 = max(e2, d)
    last = (p - 1) % R
    scale = max(abs(0.5 * (hi[last, i] - lo[last, i])), 1e-6) * tol
    if not e2 > scale:
        return False
    if e2 >= e1:
        return True
    dist = stall - 1 - half
    rate = math.log(e2 / e1) / dist              # per period (< 0)
    settles_at = p - half + math.log(scale / e2) / rate + settle
    return settles_at > 1.5 * max_periods


@njit(cache=True)
def _batch_to_steady(mode, cap, P_rows, Q, M, D, bx, bv, ba, lanes, nn, omega, h, shared,
                     min_periods, max_periods, tol, settle, stall, out, perm):
    """
    Run every member to steady state (``dde._run_to_steady`` per member, in lock step).

    ``lanes`` rows: x, x' (newest sample), x, x', x'' (the one before), x' (the one before
    that), start-of-step delayed x, x' (continuous: the end lookups of the step before).
    ``D[i, n, r]``: tap ``n`` of member ``i`` for the step ``r`` steps from now (a ring per
    member and tap, mask ``cap - 1``), stored as soon as its interval is complete: each member
    writes and reads its rings sequentially in time (a few cache lines in use per member) and
    the steps never read the delay line. ``bx``, ``bv``, ``ba``: the delay line itself, kept
    only while a member still has a step to split at a breakpoint.

    Members finished (settled, diverged, out of periods, stalled) are swapped to the end of
    the arrays so the loops run over the first ``n_act`` only; ``perm[i]`` is the original index
    of the member now in column/row ``i``. Results go to ``out[:, perm[i]]``.
    """
    xs, vs, xp, vp, ap, vpp, xde, vde = (lanes[0], lanes[1], lanes[2], lanes[3], lanes[4],
                                         lanes[5], lanes[6], lanes[7])
    B = xs.shape[0]
    mask = cap - 1
    cont = mode == CONTINUOUS
    period = 2.0 * math.pi / omega
    R = max(settle + 1, stall)
    hi = np.empty((R, B))
    lo = np.empty((R, B))
    sums = np.zeros((R, 9, B))
    tsum = np.zeros((R, 6))
    okv = np.empty(B, dtype=np.bool_)
    A1 = np.zeros(B)
    H = np.empty((N_TAPS, B))
    W = np.empty((4, B))
    c1a = np.empty(B)
    c2a = np.empty(B)
    c4a = np.empty(B)
    s4a = np.empty(B)
    split_any_hi = -math.inf
    if cont:
        for i in range(B):
            split_any_hi = max(split_any_hi, Q[Q_BHI, i])
    n_act = B
    k = 0.0
    ik = 0
    c2s = 0.0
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
            row = ik & mask
            raw = split_any_hi + h > t
            # Forcing phase at the stages: once for the batch when it shares phi.
            if shared:
                c2s = math.cos(omega * (t + 0.5 * h) + phi0)
                arg = omega * ((k + 1.0) * h) + phi0
                c4s = math.cos(arg)
                s4s = math.sin(arg)
            else:
                for i in range(n_act):
                    ph = Q[Q_PHI, i]
                    c2a[i] = math.cos(omega * (t + 0.5 * h) + ph)
                    arg = omega * ((k + 1.0) * h) + ph
                    c4a[i] = math.cos(arg)
                    s4a[i] = math.sin(arg)
            if cont:
                # Stage 1 (contiguous per-member arrays: vectorised). The start lookups are the
                # end lookups of the step before.
                for i in range(n_act):
                    x = xs[i]
                    v = vs[i]
                    u1 = _fb(Q[Q_EN, i], Q[Q_G1, i], Q[Q_G2, i], Q[Q_UMAX, i],
                             x if Q[Q_TAUD, i] == 0.0 else xde[i],
                             v if Q[Q_TAUV, i] == 0.0 else vde[i])
                    A1[i] = _accel(Q[Q_ETA, i], Q[Q_D1, i], Q[Q_D2, i], Q[Q_F0, i], Q[Q_F, i],
                                   Q[Q_KF, i], c1a[i], x, v, u1)
                # The interval ending at the newest sample is complete (its x'' known): every
                # lookup falling in it, for whichever later step, is fixed now (vectorised).
                for i in range(n_act):
                    _hermite4(H, Q, i, xp[i], vp[i], ap[i], xs[i], vs[i], A1[i])
                # ... and stored in the rings at the step it serves (a scatter: scalar).
                for i in range(n_act):
                    fresh = nn[i] == 0
                    for n in range(N_TAPS):
                        if Q[Q_TAP + 5 * n, i] == 0.0 or not fresh:
                            D[i, n, (row + M[n, i]) & mask] = H[n, i]
                if raw:
                    for i in range(n_act):
                        ba[i, nn[i] & mask] = A1[i]
                # Stages 2 to 4 (contiguous arrays and one row of each ring: vectorised).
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
                    c2 = c2s if shared else c2a[i]
                    c4 = c4s if shared else c4a[i]
                    x = xs[i]
                    v = vs[i]
                    a1 = A1[i]
                    xm = D[i, 0, row]
                    vm = D[i, 1, row]
                    xe = D[i, 2, row]
                    ve = D[i, 3, row]
                    x2 = x + 0.5 * h * v
                    v2 = v + 0.5 * h * a1
                    u2 = _fb(en, g1, g2, umax, x2 if zd else xm, v2 if zv else vm)
                    a2 = _accel(eta, d1, d2, f0, f, kf, c2, x2, v2, u2)
                    x3 = x + 0.5 * h * v2
                    v3 = v + 0.5 * h * a2
                    u3 = _fb(en, g1, g2, umax, x3 if zd else xm, v3 if zv else vm)
                    a3 = _accel(eta, d1, d2, f0, f, kf, c2, x3, v3, u3)
                    x4 = x + h * v3
                    v4 = v + h * a3
                    u4 = _fb(en, g1, g2, umax, x4 if zd else xe, v4 if zv else ve)
                    a4 = _accel(eta, d1, d2, f0, f, kf, c4, x4, v4, u4)
                    W[0, i] = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
                    W[1, i] = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
                    W[2, i] = xe
                    W[3, i] = ve
                if raw:
                    for i in range(n_act):
                        if _needs_split(Q[Q_BLO, i], Q[Q_BHI, i], P_rows[i, BMID], t, h):
                            xnew, vnew = _split_member(P_rows, bx, bv, ba, cap, i, nn[i] + 1, k,
                                                       xs[i], vs[i])
                            W[0, i] = xnew
                            W[1, i] = vnew
                for i in range(n_act):
                    xde[i] = W[2, i]
                    vde[i] = W[3, i]
            else:
                # Sampled: the force from the step-start lookups, held over the step. x'' is
                # not stored: x' lookups take three-point slopes (history.tap_v), known once
                # the interval's end sample exists.
                for i in range(n_act):
                    eta = Q[Q_ETA, i]
                    d1 = Q[Q_D1, i]
                    d2 = Q[Q_D2, i]
                    f0 = Q[Q_F0, i]
                    f = Q[Q_F, i]
                    kf = Q[Q_KF, i]
                    c1 = c1a[i]
                    c2 = c2s if shared else c2a[i]
                    c4 = c4s if shared else c4a[i]
                    x = xs[i]
                    v = vs[i]
                    fresh = nn[i] == 0
                    _put(D, Q, M, row, mask, 0, i, fresh, xp[i], vp[i], x, v)
                    if nn[i] >= 2:
                        s0, s1 = slopes3(h, h, vpp[i], vp[i], v)
                    else:
                        s0 = (v - vp[i]) / h
                        s1 = s0
                    _put(D, Q, M, row, mask, 1, i, fresh, vp[i], s0, v, s1)
                    u = _fb(Q[Q_EN, i], Q[Q_G1, i], Q[Q_G2, i], Q[Q_UMAX, i],
                            x if Q[Q_TAUD, i] == 0.0 else D[i, 0, row],
                            v if Q[Q_TAUV, i] == 0.0 else D[i, 1, row])
                    a1 = _accel(eta, d1, d2, f0, f, kf, c1, x, v, u)
                    x2 = x + 0.5 * h * v
                    v2 = v + 0.5 * h * a1
                    a2 = _accel(eta, d1, d2, f0, f, kf, c2, x2, v2, u)
                    x3 = x + 0.5 * h * v2
                    v3 = v + 0.5 * h * a2
                    a3 = _accel(eta, d1, d2, f0, f, kf, c2, x3, v3, u)
                    x4 = x + h * v3
                    v4 = v + h * a3
                    a4 = _accel(eta, d1, d2, f0, f, kf, c4, x4, v4, u)
                    W[0, i] = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
                    W[1, i] = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
                    A1[i] = a1
            # Accept the step.
            for i in range(n_act):
                xnew = W[0, i]
                vnew = W[1, i]
                c4 = c4s if shared else c4a[i]
                ok = math.isfinite(xnew) and math.isfinite(vnew) and abs(xnew) <= Q[Q_XLIM, i]
                okv[i] = ok
                if ok:
                    vpp[i] = vp[i]
                    xp[i] = xs[i]
                    vp[i] = vs[i]
                    ap[i] = A1[i]
                    xs[i] = xnew
                    vs[i] = vnew
                    nn[i] += 1
                    if raw:
                        r = nn[i] & mask
                        bx[i, r] = xnew
                        bv[i, r] = vnew
                    if xnew > hi[slot, i]:
                        hi[slot, i] = xnew
                    if xnew < lo[slot, i]:
                        lo[slot, i] = xnew
                    s4 = s4s if shared else s4a[i]
                    sums[slot, 6, i] += xnew
                    sums[slot, 7, i] += xnew * c4
                    sums[slot, 8, i] += xnew * s4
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
            k += 1.0
            ik += 1
            # Diverged members leave the batch at once (the single-run kernel returns there).
            i = 0
            while i < n_act:
                if okv[i]:
                    i += 1
                    continue
                o = perm[i]
                out[O_AMP, o] = math.nan
                out[O_MEAN, o] = math.nan
                out[O_LAST, o] = math.nan
                out[O_PERIODS, o] = p
                out[O_CONV, o] = 0.0
                out[O_DIV, o] = 1.0
                out[O_STALL, o] = 0.0
                out[O_STEPS, o] = k - 1.0
                for c in range(9):
                    out[O_SUMS + c, o] = math.nan
                n_act -= 1
                if i != n_act:
                    _swap(i, n_act, Q, M, P_rows, D, bx, bv, ba, lanes, hi, lo, sums, perm)
                    _swap1(nn, i, n_act)
                    _swap1(okv, i, n_act)
                    _swap1(c1a, i, n_act)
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
            stalled = (not ok and stall > 0 and p >= max(min_periods, stall)
                       and p < max_periods
                       and _stalled(hi, lo, i, p, R, stall, settle, tol, max_periods))
            if not (ok or p >= max_periods or stalled):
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
            out[O_LAST, o] = out[O_AMP, o]
            out[O_MEAN, o] = 0.5 * (x_max + x_min)
            out[O_PERIODS, o] = p
            out[O_CONV, o] = 1.0 if (p < max_periods or ok) and not stalled else 0.0
            out[O_DIV, o] = 0.0
            out[O_STALL, o] = 1.0 if stalled else 0.0
            out[O_STEPS, o] = k
            n_act -= 1
            if i != n_act:
                _swap(i, n_act, Q, M, P_rows, D, bx, bv, ba, lanes, hi, lo, sums, perm)
                _swap1(nn, i, n_act)
                _swap1(c1a, i, n_act)


# Rows of BatchState.lanes (see _batch_to_steady).
(L_X, L_V, L_XP, L_VP, L_AP, L_VPP, L_XDE, L_VDE) = range(8)


class BatchState:
    """
    State of a batch of trajectories, one column (or row) per member.

    Starts from each member's constant history ``(x0, 0)`` at ``t = 0``; a continued sweep
    passes the same state from one detuning to the next (its time restarts at 0 each segment,
    as ``frequency_sweep`` shifts its history). Holds the newest samples (``lanes``), the sample
    count ``n``, the ring ``D`` of lookups already fixed for coming steps (indexed by each
    member's own step count), and the delay line ``bx``, ``bv``, ``ba`` (only needed, and only
    kept, while steps still split at breakpoints: the start of a fresh run).
    """

    def __init__(self, x0, cap):
        x0 = np.asarray(x0, dtype=float)
        n = x0.size
        self.cap = cap
        self.lanes = np.zeros((8, n))
        self.lanes[L_X] = x0
        self.n = np.zeros(n, dtype=np.int64)
        self.D = np.full((n, N_TAPS, cap), np.nan)
        # Rows of cap samples (a power of two), padded so that the members' rows, and the
        # three arrays, start in different cache sets.
        self.bx = np.zeros((n, cap + 8))
        self.bv = np.zeros((n, cap + 24))
        self.ba = np.full((n, cap + 40), np.nan)
        self.bx[:, 0] = x0

    _MEMBER_AXIS = {'lanes': 1, 'n': 0, 'D': 0, 'bx': 0, 'bv': 0, 'ba': 0}

    def take(self, idx):
        """Return the members ``idx`` as a new state (copies)."""
        sub = BatchState.__new__(BatchState)
        sub.cap = self.cap
        for name, axis in self._MEMBER_AXIS.items():
            setattr(sub, name, np.take(getattr(self, name), idx, axis=axis))
        return sub

    def put(self, idx, sub):
        """Write the members of ``sub`` back at ``idx``."""
        for name, axis in self._MEMBER_AXIS.items():
            arr = getattr(self, name)
            index = [slice(None)] * arr.ndim
            index[axis] = idx
            arr[tuple(index)] = getattr(sub, name)


def _start_lookups(state, Q, M, mode):
    """
    Fill the lookups that fall in the constant history of members that have not started.

    A lookup at step ``k`` reads the constant past ``(x0, x'0)`` when ``k + m < 0``, i.e. for
    the first ``lag`` steps (``lag + 1`` when it interpolates, ``s != 0``).
    """
    fresh = np.flatnonzero(state.n == 0)
    x0 = state.lanes[L_X, fresh]
    v0 = state.lanes[L_V, fresh]
    state.D[fresh] = np.nan
    for n in range(N_TAPS):
        first = M[n, fresh] + (Q[Q_TAP + 5 * n, fresh] != 0.0)
        value = x0 if n % 2 == 0 else v0
        for col, count, val in zip(fresh, first, value):
            state.D[col, n, :count] = val
    state.lanes[L_XDE, fresh] = x0
    state.lanes[L_VDE, fresh] = v0


def _run_rows(P_rows, state, opts, mode=CONTINUOUS):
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
    Q, M = _tables(P_rows, mode)
    _start_lookups(state, Q, M, mode)
    cap = state.cap
    mask = cap - 1
    # Each member's ring as seen from its current step (entry 0 = now).
    rows = (np.arange(cap)[None, :] + state.n[:, None]) & mask
    cols = np.arange(n)[:, None]
    # Rows padded by a cache line: the members' and taps' rings start in different cache sets.
    D = np.empty((n, N_TAPS, cap + 8))
    D[:, :, :cap] = state.D[cols, :, rows].transpose(0, 2, 1)
    perm = np.arange(n, dtype=np.int64)
    lanes = np.ascontiguousarray(state.lanes)
    _batch_to_steady(mode, cap, P_rows, Q, M, D, state.bx, state.bv, state.ba, lanes, state.n,
                     omega, h, shared, int(opts['min_periods']), int(opts['max_periods']),
                     float(opts['tol']), int(opts['settle']), int(opts.get('stall', 0)), out,
                     perm)
    inv = np.empty_like(perm)
    inv[perm] = np.arange(n)
    state.lanes[...] = lanes[:, inv]
    state.n[...] = state.n[inv]
    for name in ('bx', 'bv', 'ba'):
        arr = getattr(state, name)
        arr[...] = arr[inv]
    state.D[cols, :, rows] = D[inv, :, :cap].transpose(0, 2, 1)
    return out


def harmonic_fit(out):
    """
    Least-squares ``x ~ m + a cos(th) + b sin(th)`` per member from the kernel's window sums.

    ``th = w t + phi`` is the forcing phase. Returns ``(m, a, b)`` arrays (NaN where the window
    has no sums, e.g. after a divergence).
    """
    s = out[O_SUMS:O_SUMS + 9].T
    n, sc, ss, scc, sss, scs, sx, sxc, sxs = s.T
    A = np.stack([np.stack([n, sc, ss], -1), np.stack([sc, scc, scs], -1),
                  np.stack([ss, scs, sss], -1)], -2)
    rhs = np.stack([sx, sxc, sxs], -1)
    good = np.all(np.isfinite(s), axis=1) & (n > 3)
    coef = np.full((s.shape[0], 3), np.nan)
    if np.any(good):
        coef[good] = np.linalg.solve(A[good], rhs[good][..., None])[..., 0]
    return coef[:, 0], coef[:, 1], coef[:, 2]


def first_harmonic(out):
    """First-harmonic amplitude ``hypot(a, b)`` per member (see :func:`harmonic_fit`)."""
    _, a, b = harmonic_fit(out)
    return np.hypot(a, b)


def _result(out):
    diverged = out[O_DIV] == 1.0
    m, a, b = harmonic_fit(out)
    nan = np.where(diverged, np.nan, 0.0)
    return {'amplitude': np.where(diverged, np.nan, out[O_AMP]),
            'first_harmonic': np.hypot(a, b) + nan,
            'mean': np.where(diverged, np.nan, out[O_MEAN]),
            'periods': out[O_PERIODS].astype(int), 'converged': out[O_CONV] == 1.0,
            'diverged': diverged, 'stalled': out[O_STALL] == 1.0,
            'fit_mean': m + nan, 'fit_cos': a + nan, 'fit_sin': b + nan}


def _cap(cases):
    return max(capacity_for(c.max_delay_T * p.period, p.dt) for p, c in cases)


def _opts(settings, control):
    if control not in MODES:
        raise ValueError(f'control must be one of {", ".join(MODES)}, got {control!r}')
    unknown = sorted(set(settings) - set(DEFAULTS) - {'stall'})
    if unknown:
        raise ValueError(f'unknown setting(s) {", ".join(unknown)}')
    opts = {**DEFAULTS, 'stall': 0, **settings}
    if opts['stall'] and opts['stall'] < 5:
        raise ValueError(f'stall must be 0 (off) or at least 5 periods, got {opts["stall"]}')
    return opts


def batch_steady(cases, batch_size=32, control='continuous', **settings):
    """
    Steady state of many ``(plant, ctrl)`` pairs with the batch kernel.

    Parameters
    ----------
    cases : sequence of (PlantParams, ControllerParams)
        Each starts from its static equilibrium, as in :func:`gear_ros.core.steady_batch`.
        Cases are grouped by forcing frequency and ``dt``; each group runs in batches of at
        most ``batch_size`` members.
    batch_size : int
        Most members advanced together by one kernel call.
    control : str
        ``'continuous'`` or ``'sampled'`` (the control laws of :mod:`gear_ros.core.dde`).
    **settings
        ``min_periods``, ``max_periods``, ``tol``, ``settle`` (defaults: ``sweep.DEFAULTS``);
        ``stall``: 0 (default, off) or a window of periods (>= 5) for stopping members that
        cannot settle within ``max_periods`` (see :func:`_stalled`); they are flagged
        ``stalled`` and not ``converged``.

    Returns
    -------
    dict of numpy.ndarray
        ``amplitude`` (half peak-to-peak), ``first_harmonic``, ``mean``, ``periods``,
        ``converged``, ``diverged``, ``stalled``; with ``stall=0`` equal bit for bit to
        ``steady_batch`` (same ``control``) on the keys both have (NaN amplitudes where
        diverged). The amplitude of a member that did not converge is that of its last
        ``settle`` periods: not a steady amplitude (check ``converged``).

    """
    opts = _opts(settings, control)
    cases = list(cases)
    for plant, ctrl in cases:
        _check(plant, ctrl, control)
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
            out[:, part] = _run_rows(P_rows, state, opts, MODES[control])
    return _result(out)


def batch_sweep(cases, sigma, direction='up', batch_size=32, control='continuous', **settings):
    """
    Continuation sweeps along the detuning for many ``(plant, ctrl)`` pairs at once.

    Each case is :func:`gear_ros.core.frequency_sweep` (``plant.sigma`` replaced by each value
    of ``sigma``; history, state and forcing phase carried from point to point; after a
    divergence the rest of that case's sweep is NaN), computed with the batch kernel
    (``control`` and ``settings`` as :func:`batch_steady`).

    Returns
    -------
    dict of numpy.ndarray
        As :func:`batch_steady`, each of shape ``(len(cases), len(sigma))``.

    """
    if direction not in ('up', 'down'):
        raise ValueError(f"direction must be 'up' or 'down', got {direction!r}")
    opts = _opts(settings, control)
    cases = list(cases)
    sig = np.asarray(sigma, dtype=float)
    order = np.arange(sig.size) if direction == 'up' else np.arange(sig.size)[::-1]
    out = np.full((N_OUT, len(cases), sig.size), np.nan)
    out[O_DIV] = 0.0
    out[O_CONV] = 0.0
    out[O_PERIODS] = 0.0
    groups = {}
    for i, (plant, ctrl) in enumerate(cases):
        _check(plant, ctrl, control)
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
                    _check(p, sub[m][1], control)
                    rows.append(pack(p, sub[m][1], float(phi[m]), breakpoints=(n == 0)))
                P_rows = np.array(rows).reshape(-1, N_P)
                seg = state.take(live)
                res = _run_rows(P_rows, seg, opts, MODES[control])
                state.put(live, seg)
                out[:, part[live], j] = res
                alive[live] = res[O_DIV] != 1.0
                t_end = res[O_STEPS] * P_rows[:, DT]
                phi[live] = np.fmod(phi[live] + P_rows[:, OMEGA] * t_end, 2.0 * math.pi)
    flat = out.reshape(N_OUT, -1)
    return {k: v.reshape(len(cases), sig.size) for k, v in _result(flat).items()}


__all__ = ['BatchState', 'batch_steady', 'batch_sweep', 'first_harmonic', 'harmonic_fit']
