"""
What kind of steady response a trajectory has, and its harmonic content.

* Harmonic content over whole forcing periods: the amplitude of harmonic ``k`` of the forcing
  frequency, ``|X_k|``, from the discrete Fourier transform of an integer number of periods
  (exact for a periodic signal sampled finely enough), beside the half peak-to-peak.
* Class from a stroboscopic Poincare section (``x`` and ``x'`` sampled once per forcing period):
  ``periodic`` (period 1) or ``period-n`` when the section repeats with period ``n``; otherwise
  ``quasi-periodic`` when the spectrum of the section is a few lines (a torus: the section is a
  closed curve, its samples a quasi-periodic sequence), else ``chaotic`` (a broadband section
  spectrum).
"""
from dataclasses import dataclass
import math

import numpy as np

CLASSES = ('periodic', 'period-n', 'quasi-periodic', 'chaotic')


@dataclass(frozen=True)
class ResponseClass:
    """
    Class and harmonic content of a steady response.

    ``kind``: one of ``CLASSES``; ``period``: the section's period in forcing periods (0 if
    none); ``harmonics``: amplitudes of harmonics ``0..K`` of the forcing frequency (index 0 the
    mean); ``half_p2p``: half peak-to-peak over the window; ``line_share``: share of the
    section's spectral power in its strongest lines.
    """

    kind: str
    period: int
    harmonics: np.ndarray
    half_p2p: float
    line_share: float

    @property
    def first_harmonic(self):
        """Return the amplitude at the forcing frequency."""
        return float(self.harmonics[1])

    @property
    def steady(self):
        """Return True for a periodic response (period 1 or n): a steady amplitude exists."""
        return self.kind in ('periodic', 'period-n')


def harmonics(t, x, period, count=5, periods=None):
    """
    Amplitudes of harmonics ``0..count`` of ``1 / period`` over the last whole periods.

    Parameters
    ----------
    t, x : ndarray
        Uniformly sampled record.
    period : float
        Forcing period.
    count : int
        Highest harmonic.
    periods : int, optional
        Whole periods used (default: all whole periods in the record).

    Returns
    -------
    ndarray, shape (count + 1,)
        ``[|mean|, A_1, ..., A_count]`` with ``x ~ mean + sum A_k cos(k w t + phi_k)``.

    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    dt = t[1] - t[0]
    whole = int(math.floor((t[-1] - t[0]) / period + 1e-9))
    n_per = whole if periods is None else min(whole, int(periods))
    if n_per < 1:
        raise ValueError('the record is shorter than one period')
    # Resample the window on an exact grid of whole periods (cubic interpolation would add an
    # error; linear is enough when dt << period and avoids overshoot): 64 samples per harmonic.
    m = max(64 * (count + 1), int(round(period / dt)))
    tw = t[-1] - n_per * period + np.arange(n_per * m) * (period / m)
    xw = np.interp(tw, t, x)
    c = np.fft.rfft(xw) / xw.size
    out = np.empty(count + 1)
    out[0] = abs(c[0].real)
    out[1:] = 2.0 * np.abs(c[n_per * np.arange(1, count + 1)])
    return out


def poincare_section(t, x, v, period, count):
    """
    Return ``(x, v)`` at ``t_end - k period``, ``k = count - 1 .. 0``.

    ``x`` by cubic Hermite interpolation with the slopes ``v``; ``v`` linearly.
    """
    t = np.asarray(t, dtype=float)
    ts = t[-1] - period * np.arange(count)[::-1]
    if ts[0] < t[0]:
        raise ValueError('the record holds fewer than `count` periods')
    i = np.clip(np.searchsorted(t, ts) - 1, 0, t.size - 2)
    h = t[i + 1] - t[i]
    s = (ts - t[i]) / h
    h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
    h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
    xs = h00 * x[i] + h10 * h * v[i] + h01 * x[i + 1] + h11 * h * v[i + 1]
    return xs, np.interp(ts, t, v)


def classify(t, x, v, period, section=128, max_period=8, tol=1e-4, lines=0.99, count=5):
    """
    Classify a steady response from its last ``section`` forcing periods.

    Parameters
    ----------
    t, x, v : ndarray
        Record (after transients), uniformly sampled.
    period : float
        Forcing period.
    section : int
        Poincare points used.
    max_period : int
        Largest section period looked for.
    tol : float
        Repetition tolerance, relative to the section's spread plus one.
    lines : float
        Share of section power in its strongest spectral lines above which a non-periodic
        section counts as quasi-periodic.
    count : int
        Harmonics reported.

    Returns
    -------
    ResponseClass

    """
    px, pv = poincare_section(t, x, v, period, section)
    scale = 1.0 + np.ptp(px) + np.ptp(pv)
    kind, per = '', 0
    for n in range(1, max_period + 1):
        if max(np.max(np.abs(px[n:] - px[:-n])), np.max(np.abs(pv[n:] - pv[:-n]))) <= tol * scale:
            kind, per = ('periodic' if n == 1 else 'period-n'), n
            break
    share = _line_share(px - px.mean())
    if not kind:
        kind = 'quasi-periodic' if share >= lines else 'chaotic'
    whole = int(math.floor((t[-1] - t[0]) / period + 1e-9))
    use = max(1, min(whole, per if per else section))
    h = harmonics(t, x, period, count, periods=use * max(1, 16 // max(use, 1)))
    sel = t >= t[-1] - section * period
    return ResponseClass(kind, per, h, 0.5 * float(np.ptp(x[sel])), share)


def _line_share(s):
    """Share of the power of ``s`` in its 8 strongest (Hann-windowed, 3-bin wide) lines."""
    if not np.any(s):
        return 1.0
    w = np.hanning(s.size)
    p = np.abs(np.fft.rfft(s * w)) ** 2
    total = p.sum()
    taken = 0.0
    p = p.copy()
    for _ in range(8):
        k = int(np.argmax(p))
        lo, hi = max(0, k - 2), min(p.size, k + 3)
        taken += p[lo:hi].sum()
        p[lo:hi] = 0.0
    return float(taken / total)


__all__ = ['CLASSES', 'ResponseClass', 'classify', 'harmonics', 'poincare_section']
