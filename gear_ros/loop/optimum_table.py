"""
Offline optima along an operating path, for the model tuner to start from (ROS-free).

A table holds, at operating points ``(sigma, f0, f, kf)`` along a path (the knots of an
operating profile, sampled at most ``spacing`` apart in each value: :func:`path_points`), the
distinct local optima of the tuner's model over the tuner's box (safe settings only), best
first. :mod:`gear_ros.loop.table_builder` computes them.

The tuner (methods ``model`` and ``bo``) asks :meth:`OptimumTable.candidates` at the operating
point it optimises for: on the path segment nearest to it (within ``reach``) the optima of its
two ends, each paired with the nearest optimum of the other end (the same basin) and
interpolated linearly, then the ends' own optima. The search re-evaluates them at the actual
point and polishes from the best, which costs tens of model runs instead of the grid's
hundreds: what lets the realtime tuner keep up.

A table fits a tuner only for the plant and controller it was built for (every field but the
operating point), the same box and margin and the same model (:meth:`OptimumTable.mismatches`).
Files are JSON (``version``, ``key``, ``points``, ``optima``), bounded (``MAX_POINTS``,
``MAX_OPTIMA``, ``MAX_FILE_BYTES``), and checked whole on load: a bad file is one
``ValueError`` line and no table.
"""
from dataclasses import asdict
import json
import math
import os
from pathlib import Path

from gear_ros.core.stability import PARAMETERS as TUNED
import numpy as np

OPERATING = ('sigma', 'f0', 'f', 'kf')
VERSION = 1
MAX_POINTS = 2000
MAX_OPTIMA = 6              # optima kept per point
MAX_FILE_BYTES = 8 << 20
MATCH = 0.25                # box fraction (max norm): two ends' optima are one basin


def path_points(profile, base, spacing=0.01):
    """
    Return the operating points along ``profile`` played on ``base``, in order.

    Every ramp between two knots (:meth:`~gear_ros.loop.profiles.Profile.knots`) is cut
    into the fewest equal pieces no longer than ``spacing`` in any of ``OPERATING``; a step
    gives its two ends only (nothing between is played); equal consecutive points (a hold)
    appear once. Raises ``ValueError``
    for a ``spacing`` that is not positive or for more than ``MAX_POINTS`` points.
    """
    if not spacing > 0.0:
        raise ValueError(f'spacing must be positive, got {spacing!r}')
    knots = [(t, tuple(float(v.get(n, getattr(base, n))) for n in OPERATING))
             for t, v in profile.knots(base)]
    points = [knots[0][1]]
    for (ta, a), (tb, b) in zip(knots, knots[1:]):
        a, b = np.array(a), np.array(b)
        steps = int(math.ceil(np.max(np.abs(b - a)) / spacing - 1e-9))
        steps = min(steps, 1) if tb == ta else steps
        for i in range(1, steps + 1):
            points.append(tuple(float(v) for v in a + (b - a) * i / steps))
            if len(points) > MAX_POINTS:
                raise ValueError(f'the path has more than {MAX_POINTS} points at spacing '
                                 f'{spacing:g}: use a larger spacing')
    return points


def table_key(plant, ctrl, params, model_spec):
    """Return what a table depends on, as plain data (everything but the operating point)."""
    lo, hi = params.box()
    return {'plant': {k: v for k, v in asdict(plant).items() if k not in OPERATING},
            'ctrl': {k: v for k, v in asdict(ctrl).items() if k not in TUNED},
            'box': [lo.tolist(), hi.tolist()], 'min_margin': params.min_margin,
            'model': model_spec}


class OptimumTable:
    """Optima along a path of operating points (see the module doc); one ``key`` fits."""

    def __init__(self, key, points, optima, path=None):
        """``points``: (n, 4) operating points; ``optima``: per point ``[(theta, cost)]``."""
        self.key = key
        self.points = np.asarray(points, float).reshape(-1, len(OPERATING))
        self.optima = [[(np.asarray(th, float), float(c)) for th, c in per]
                       for per in optima]
        self.path = path
        lo, hi = key['box']
        self._lo, self._span = np.array(lo), np.array(hi) - np.array(lo)

    def __len__(self):
        """Return the number of operating points."""
        return len(self.points)

    def mismatches(self, ctrl, params, model_spec, plant=None):
        """Return why this table does not fit (empty: it fits); ``plant`` None: not checked."""
        want = table_key(plant or _any_plant(), ctrl, params, model_spec)
        names = ('plant',) * (plant is not None) + ('ctrl', 'box', 'min_margin', 'model')
        return [f'{name} differs (table {self.key[name]!r}, tuner {want[name]!r})'
                for name in names if _norm(want[name]) != _norm(self.key[name])]

    def fits_plant(self, plant):
        """Return True when ``plant`` is the table's plant but for the operating point."""
        return _norm({k: v for k, v in asdict(plant).items() if k not in OPERATING}) == \
            _norm(self.key['plant'])

    def candidates(self, op, reach):
        """
        Return the settings to start from at operating point ``op`` (empty: not covered).

        The segment of the path nearest to ``op`` (max norm, within ``reach`` of it): each
        end's optimum paired with the other end's nearest one within ``MATCH`` of the box,
        interpolated at ``op``'s place on the segment (best pair first), then the ends' own
        optima, nearer end first; no two closer than 1e-9.
        """
        op = np.asarray(op, float)
        if not len(self.points):
            return []
        best = None
        for i in range(max(1, len(self.points) - 1)):
            a = self.points[i]
            b = self.points[min(i + 1, len(self.points) - 1)]
            d = b - a
            dd = float(d @ d)
            w = 0.0 if dd == 0.0 else float(np.clip((op - a) @ d / dd, 0.0, 1.0))
            dist = float(np.max(np.abs(op - (a + w * d))))
            if best is None or dist < best[0]:
                best = (dist, i, min(i + 1, len(self.points) - 1), w)
        dist, i, j, w = best
        if dist > reach:
            return []
        near, far = (self.optima[i], self.optima[j]) if w <= 0.5 else (
            self.optima[j], self.optima[i])
        wf = w if w <= 0.5 else 1.0 - w          # the weight of the far end
        pairs = self._pairs(near, far, wf) + self._pairs(far, near, 1.0 - wf)
        pairs.sort(key=lambda pc: pc[0])
        out = []
        for th in [th for _, th in pairs] + [th for th, _ in near] + [th for th, _ in far]:
            if all(np.max(np.abs(th - o)) > 1e-9 for o in out):
                out.append(th)
        return out

    def _pairs(self, ends, others, w_other):
        """Return ``[(cost, theta)]``: each of ``ends`` with its basin in ``others``, mixed."""
        out = []
        for th, c in ends:
            z = (th - self._lo) / self._span
            dist = [np.max(np.abs((o - self._lo) / self._span - z)) for o, _ in others]
            if dist and min(dist) <= MATCH:
                o, oc = others[int(np.argmin(dist))]
                out.append(((1 - w_other) * c + w_other * oc, (1 - w_other) * th + w_other * o))
        return out

    # ---- files ----
    def to_json(self):
        """Return the table as JSON-ready data."""
        return {'version': VERSION, 'key': self.key, 'points': self.points.tolist(),
                'optima': [[[th.tolist(), c] for th, c in per] for per in self.optima]}

    def save(self, path):
        """Write the table to ``path`` (atomically: a temporary file, then a rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + '.tmp')
        tmp.write_text(json.dumps(self.to_json()))
        os.replace(tmp, path)
        self.path = str(path)

    @classmethod
    def load(cls, path):
        """Read a table written by :meth:`save`; raise ``ValueError`` (one line) if it is bad."""
        path = Path(path)
        try:
            size = path.stat().st_size
            if size > MAX_FILE_BYTES:
                raise ValueError(f'{size} bytes, more than {MAX_FILE_BYTES}')
            data = json.loads(path.read_text())
            table = cls.from_json(data)
        except (OSError, ValueError, TypeError, KeyError) as exc:
            raise ValueError(f'optimum table {path}: {exc}'.splitlines()[0]) from None
        table.path = str(path)
        return table

    @classmethod
    def from_json(cls, data):
        """Return the table of :meth:`to_json` data; raise ``ValueError`` if it is not one."""
        if not isinstance(data, dict) or data.get('version') != VERSION:
            raise ValueError(f'not an optimum table of version {VERSION}')
        key, points, optima = data['key'], data['points'], data['optima']
        for name in ('plant', 'ctrl', 'box', 'min_margin', 'model'):
            if name not in key:
                raise ValueError(f'key has no {name!r}')
        lo, hi = (np.asarray(b, float) for b in key['box'])
        if lo.shape != (4,) or hi.shape != (4,) or not np.all(hi > lo):
            raise ValueError('box must be two lists of 4 numbers, lower below upper')
        if not isinstance(points, list) or not 0 < len(points) <= MAX_POINTS \
                or len(optima) != len(points):
            raise ValueError(f'needs 1 to {MAX_POINTS} points, one optima list per point')
        pts = np.asarray(_numbers(points), float)
        if pts.shape != (len(points), len(OPERATING)) or not np.all(np.isfinite(pts)):
            raise ValueError('every point must be 4 finite numbers (sigma, f0, f, kf)')
        clean = []
        for k, per in enumerate(optima):
            if not isinstance(per, list) or len(per) > MAX_OPTIMA:
                raise ValueError(f'point {k}: at most {MAX_OPTIMA} optima')
            row = []
            for th, c in per:
                th, c = np.asarray(_numbers(th), float), _numbers(c)
                if th.shape != (4,) or not np.all(np.isfinite(th)) or not np.all(
                        (th >= lo - 1e-12) & (th <= hi + 1e-12)) or not math.isfinite(c):
                    raise ValueError(f'point {k}: an optimum outside the box or not finite')
                row.append((th, float(c)))
            clean.append(row)
        return cls(key, pts, clean)


def _numbers(value):
    """Return ``value`` if it is a number or nested lists of numbers, else raise ValueError."""
    if isinstance(value, list):
        for v in value:
            _numbers(v)
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'expected numbers, found {type(value).__name__}')
    return value


def _norm(value):
    """Round floats (JSON round trips) so keys compare by value."""
    return json.loads(json.dumps(value, sort_keys=True))


def _any_plant():
    from gear_ros.core.params import PlantParams
    return PlantParams()


__all__ = ['OptimumTable', 'path_points', 'table_key']
