"""
Build optimum tables (:mod:`gear_ros.loop.optimum_table`) with the tuner's own search.

:func:`build_table` runs :func:`gear_ros.loop.tuner.search` at every point of the path: the
3^4 grid and Nelder-Mead (``BUILD_EVALS`` evaluations each) from the best distinct
candidates, plus the previous point's optima as starts, so a basin is followed along the
path; ``workers`` processes take contiguous pieces of it. :func:`table_for` keeps tables in
a cache directory, keyed by everything they depend on.
"""
from concurrent.futures import ProcessPoolExecutor
import hashlib
import json
import multiprocessing
import os
from pathlib import Path

from gear_ros.loop.optimum_table import MAX_OPTIMA, MAX_POINTS, OPERATING, OptimumTable, \
    table_key, VERSION
from gear_ros.loop.tuner import search, SearchRequest
import numpy as np

BUILD_EVALS = 120           # Nelder-Mead evaluations per local search while building


def _digest(key):
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def default_table_path(key, points):
    """Return the cache file of a table: ``$XDG_CACHE_HOME/gear_ros/optimum_tables/<hash>``."""
    root = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return root / 'gear_ros' / 'optimum_tables' / (
        _digest({'key': key, 'points': np.round(np.asarray(points), 12).tolist(),
                 'version': VERSION, 'evals': BUILD_EVALS}) + '.json')


def _build_piece(args):
    """Optima at consecutive points (one worker's piece): continuation along the path."""
    from dataclasses import replace
    plant, ctrl, params, model_spec, points = args
    params = replace(params, model_evals=BUILD_EVALS)
    out, previous = [], ()
    for op in points:
        at = replace(plant, **dict(zip(OPERATING, op)))
        res = search(SearchRequest(plant=at, ctrl=ctrl, params=params, starts=previous,
                                   grid=True, model=model_spec), table=False)
        optima = [(th, c) for th, c in res.optima][:MAX_OPTIMA]
        out.append(optima)
        previous = tuple(th for th, _ in optima)
    return out


def build_table(plant, ctrl, params, points, model_spec='ideal', workers=1):
    """
    Return the :class:`OptimumTable` of ``points`` (operating points, in path order).

    ``plant``, ``ctrl``: all but the operating point and the tuned values; ``params``: the
    tuner's (its box and margin; the method is ``model``); ``model_spec``: ``ideal`` or a
    chain preset (:func:`gear_ros.loop.tuner.model_for`). ``workers`` processes take
    contiguous pieces of the path (each continues its optima along its piece).
    """
    from dataclasses import replace
    points = [tuple(float(v) for v in op) for op in points]
    if not 0 < len(points) <= MAX_POINTS:
        raise ValueError(f'a table needs 1 to {MAX_POINTS} points, got {len(points)}')
    params = replace(params, method='model')
    workers = max(1, min(int(workers), len(points)))
    cuts = np.linspace(0, len(points), workers + 1).round().astype(int)
    pieces = [(plant, ctrl, params, model_spec, points[a:b]) for a, b in zip(cuts, cuts[1:])]
    if workers == 1:
        done = [_build_piece(pieces[0])]
    else:
        ctx = multiprocessing.get_context('spawn')
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            done = list(pool.map(_build_piece, pieces))
    optima = [per for piece in done for per in piece]
    return OptimumTable(table_key(plant, ctrl, params, model_spec), points, optima)


def table_for(plant, ctrl, params, points, model_spec='ideal', workers=1, path=None):
    """
    Return the table of ``points`` from ``path`` (default: the cache), building it if absent.

    A cached table is used only when it fits (:meth:`OptimumTable.mismatches`) and has the
    same points; otherwise it is built and written there.
    """
    key = table_key(plant, ctrl, params, model_spec)
    path = Path(path) if path else default_table_path(key, points)
    if path.exists():
        table = OptimumTable.load(path)
        if not table.mismatches(ctrl, params, model_spec, plant) and np.allclose(
                table.points, np.asarray(points, float).reshape(-1, len(OPERATING))):
            return table
    table = build_table(plant, ctrl, params, points, model_spec, workers)
    table.save(path)
    return table


__all__ = ['build_table', 'default_table_path', 'table_for']
