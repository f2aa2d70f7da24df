"""
Parameter maps: a 1- to 3-D grid of steady-state runs, split into tasks, stored in Zarr.

A map is a :class:`MapSpec`: base parameters, up to three axes (any plant or controller field,
``sigma`` included), the steady-state settings and, when ``sigma`` is an axis, the sweep
direction. Along ``sigma`` every point continues from the previous one's end state (history,
state and forcing phase carried, as :func:`gear_ros.core.frequency_sweep` does), so a task
always holds whole ``sigma`` columns; the other axes are split into tasks of about
``task_points`` grid points. A task is a pure function of the spec and its index
(:func:`compute_task`), computed by the batch kernel, so the result does not depend on which
process or machine computed it, nor on the order.

Quantities per grid point: half peak-to-peak ``amplitude``, ``first_harmonic``, ``mean``,
``periods``, ``converged``, ``diverged``, ``response_class`` (:data:`CLASSES`) and
``reduction = 1 - amplitude / amplitude_ref``, where the reference is the same point with the
feedback off (``enabled = False``: no control), continued along ``sigma`` the same way. The
steady quantities are NaN where the point did not settle (class 1 or 3): ``amplitude_last``
keeps the half peak-to-peak of the last ``settle`` periods run, whatever the class. Optional
(:data:`EXTRAS`): ``rightmost_root``, the real part of the rightmost characteristic root of the
feedback-shifted equilibrium (:func:`gear_ros.core.stability.batch_roots`; negative: the
equilibrium is stable), and ``max_multiplier``, the largest Floquet multiplier modulus of the
periodic orbit at a settled point (:mod:`gear_ros.core.floquet`, the orbit's Newton started
from the map's own first-harmonic fit; NaN where the point did not settle or no orbit was
found).

Settling (``stall``, default 30 periods): a point whose per-period amplitude change does not
contract fast enough to settle within ``max_periods`` (judged over the last ``stall`` periods,
:func:`gear_ros.core.batch._stalled`) is stopped and given class 3, not a steady amplitude.

The Zarr store (:class:`MapStore`, zarr imported lazily) has one array per quantity, chunked
task by task, and a ``done`` array with one element per task, written after the task's data: a
map interrupted at any moment resumes with the missing tasks only. Dask and zarr are never
imported by ``gear_ros.core`` itself.
"""
from dataclasses import asdict, dataclass, fields
import hashlib
import itertools
import json
import math

from gear_ros.core.params import ControllerParams, PlantParams, with_updates
from gear_ros.core.sweep import DEFAULTS
import numpy as np

MAX_POINTS = 10 ** 7
MAX_AXES = 3
TASK_POINTS = 128
CLASSES = {0: 'periodic (settled)', 1: 'not settled within max_periods', 2: 'diverged',
           3: 'not settling (stopped early: the amplitude does not contract fast enough)'}
FLOAT_QUANTITIES = ('amplitude', 'first_harmonic', 'mean', 'reduction', 'amplitude_ref',
                    'amplitude_last')
QUANTITIES = FLOAT_QUANTITIES + ('periods', 'converged', 'diverged', 'response_class')
EXTRAS = ('rightmost_root', 'max_multiplier')
MAP_DEFAULTS = {**DEFAULTS, 'stall': 30}
CONTROLS = ('continuous', 'sampled')
_DTYPES = {'periods': 'int32', 'converged': 'bool', 'diverged': 'bool', 'response_class': 'int8'}
FORMAT = 2
_PLANT_FIELDS = {f.name for f in fields(PlantParams)}
_CTRL_FIELDS = {f.name for f in fields(ControllerParams)}


def parse_axis(text):
    """
    Parse ``NAME=START:STOP:COUNT`` (or ``NAME=v1,v2,...``) into ``(name, values)``.

    Raises
    ------
    ValueError
        With a one-line reason.

    """
    name, sep, rest = text.partition('=')
    name = name.strip()
    if not sep or not name or not rest.strip():
        raise ValueError(f'--vary expects NAME=START:STOP:COUNT or NAME=v1,v2,..., got {text!r}')
    try:
        if ':' in rest:
            parts = rest.split(':')
            if len(parts) != 3:
                raise ValueError
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if count < 1 or (count > 1 and not start < stop):
                raise ValueError
            values = np.linspace(start, stop, count)
        else:
            values = np.array([float(v) for v in rest.split(',') if v.strip()])
    except ValueError:
        raise ValueError(f'--vary {name}: expected START:STOP:COUNT with START < STOP and '
                         f'COUNT >= 1, or v1,v2,..., got {rest!r}') from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise ValueError(f'--vary {name}: expected finite values, got {rest!r}')
    return name, values


@dataclass(frozen=True)
class MapSpec:
    """
    A parameter map: what to compute (not how).

    Parameters
    ----------
    plant, ctrl : PlantParams, ControllerParams
        Base parameters; each axis overrides one field.
    axes : tuple of (str, tuple of float)
        One to three axes, each a field name and its values (all distinct names).
    settings : tuple of (str, value)
        Steady-state settings (``min_periods``, ``max_periods``, ``tol``, ``settle``).
    direction : str
        ``'up'`` or ``'down'``: the order in which ``sigma`` is continued.
    task_points : int
        Grid points per task, not counting the ``sigma`` axis (which a task holds whole).
    control : str
        ``'continuous'`` or ``'sampled'`` control law.
    extras : tuple of str
        Optional quantities from :data:`EXTRAS`.

    """

    plant: PlantParams
    ctrl: ControllerParams
    axes: tuple
    settings: tuple = tuple(sorted(MAP_DEFAULTS.items()))
    direction: str = 'up'
    task_points: int = TASK_POINTS
    control: str = 'continuous'
    extras: tuple = ()

    def __post_init__(self):
        """Check the axes, the size and every grid point's parameters."""
        names = [a[0] for a in self.axes]
        if not 1 <= len(names) <= MAX_AXES:
            raise ValueError(f'a map has 1 to {MAX_AXES} axes, got {len(names)}')
        if len(set(names)) != len(names):
            raise ValueError(f'axes must be distinct, got {", ".join(names)}')
        fixed = ('dt', 'enabled', 'max_delay_T')
        for name in names:
            if name not in _PLANT_FIELDS | _CTRL_FIELDS or name in fixed:
                raise ValueError(f'cannot vary {name!r} (choose plant or controller '
                                 'parameters other than dt, enabled, max_delay_T)')
        if self.direction not in ('up', 'down'):
            raise ValueError(f"direction must be 'up' or 'down', got {self.direction!r}")
        if self.n_points > MAX_POINTS:
            raise ValueError(f'the map has {self.n_points} points, more than the limit of '
                             f'{MAX_POINTS} (10^7)')
        if self.task_points < 1:
            raise ValueError('task_points must be at least 1')
        if self.control not in CONTROLS:
            raise ValueError(f'control must be one of {", ".join(CONTROLS)}, got '
                             f'{self.control!r}')
        bad = [e for e in self.extras if e not in EXTRAS]
        if bad or len(set(self.extras)) != len(self.extras):
            raise ValueError(f'extra quantities must be distinct names from '
                             f'{", ".join(EXTRAS)}, got {", ".join(self.extras)}')
        stall = dict(self.settings).get('stall', 0)
        if stall and stall < 5:
            raise ValueError(f'stall must be 0 (off) or at least 5 periods, got {stall}')
        from gear_ros.core.params import validate_controller, validate_plant
        for name, values in self.axes:               # bounds of every value, one at a time
            for value in (min(values), max(values)):
                plant, ctrl = self._apply({name: value})
                errors = validate_plant(plant) or validate_controller(ctrl, plant)
                if errors:
                    raise ValueError(f'{name}={value:g}: ' + '; '.join(errors))

    @classmethod
    def build(cls, plant, ctrl, axes, direction='up', task_points=TASK_POINTS,
              control='continuous', extras=(), **settings):
        """Return a spec from ``axes`` as ``[(name, values), ...]`` and settings keywords."""
        unknown = sorted(set(settings) - set(MAP_DEFAULTS))
        if unknown:
            raise ValueError(f'unknown setting(s) {", ".join(unknown)}')
        opts = {**MAP_DEFAULTS, **settings}
        axes = tuple((str(n), tuple(float(v) for v in np.ravel(vals))) for n, vals in axes)
        return cls(plant, ctrl, axes, tuple(sorted(opts.items())), direction, int(task_points),
                   str(control), tuple(str(e) for e in extras))

    @property
    def quantities(self):
        """Return the names stored: :data:`QUANTITIES`, then the extras."""
        return QUANTITIES + self.extras

    @property
    def names(self):
        """Return the axis names."""
        return tuple(a[0] for a in self.axes)

    @property
    def shape(self):
        """Return the grid shape."""
        return tuple(len(a[1]) for a in self.axes)

    @property
    def n_points(self):
        """Return the number of grid points."""
        return int(np.prod(self.shape))

    @property
    def sigma_axis(self):
        """Return the index of the ``sigma`` axis, or None."""
        return self.names.index('sigma') if 'sigma' in self.names else None

    @property
    def chunks(self):
        """Return the task (and Zarr chunk) shape: ``sigma`` whole, the rest ~``task_points``."""
        out = [1] * len(self.axes)
        budget = self.task_points
        for i in reversed(range(len(self.axes))):
            if i == self.sigma_axis:
                out[i] = self.shape[i]
                continue
            out[i] = max(1, min(self.shape[i], budget))
            budget = max(1, budget // out[i])
        return tuple(out)

    @property
    def task_grid(self):
        """Return the number of tasks along each axis."""
        return tuple(-(-n // c) for n, c in zip(self.shape, self.chunks))

    def tasks(self):
        """Return every task index (a tuple, one entry per axis), in C order."""
        return list(itertools.product(*(range(n) for n in self.task_grid)))

    def slices(self, task):
        """Return the grid slices a task covers."""
        return tuple(slice(t * c, min((t + 1) * c, n))
                     for t, c, n in zip(task, self.chunks, self.shape))

    def _apply(self, values):
        plant_kw = {k: v for k, v in values.items() if k in _PLANT_FIELDS}
        ctrl_kw = {k: v for k, v in values.items() if k in _CTRL_FIELDS}
        return with_updates(self.plant, **plant_kw), with_updates(self.ctrl, **ctrl_kw)

    def fingerprint(self):
        """JSON-ready description: a store made for another spec is refused."""
        return {'format': FORMAT, 'axes': [{'name': n, 'values': list(v)} for n, v in self.axes],
                'plant': asdict(self.plant), 'controller': asdict(self.ctrl),
                'settings': dict(self.settings), 'direction': self.direction,
                'chunks': list(self.chunks), 'control': self.control,
                'extras': list(self.extras)}

    def to_json(self):
        """Return the spec as a JSON string (what tasks ship to workers)."""
        return json.dumps({**self.fingerprint(), 'task_points': self.task_points})

    @classmethod
    def from_json(cls, text):
        """Inverse of :meth:`to_json`."""
        d = json.loads(text)
        return cls(PlantParams(**d['plant']), ControllerParams(**d['controller']),
                   tuple((a['name'], tuple(a['values'])) for a in d['axes']),
                   tuple(sorted(d['settings'].items())), d['direction'], d['task_points'],
                   d['control'], tuple(d['extras']))


def compute_task(spec, task):
    """
    Compute one task: every quantity on the task's sub-grid (pure; any process, any order).

    Parameters
    ----------
    spec : MapSpec or str
        The map (or its :meth:`MapSpec.to_json`).
    task : tuple of int
        Task index (see :meth:`MapSpec.tasks`).

    Returns
    -------
    dict of numpy.ndarray
        One array per name in :data:`QUANTITIES`, shaped like the task's sub-grid.

    """
    from gear_ros.core.batch import batch_steady, batch_sweep
    if isinstance(spec, str):
        spec = MapSpec.from_json(spec)
    task = tuple(int(t) for t in task)
    sl = spec.slices(task)
    sub_axes = [(name, np.asarray(values)[s]) for (name, values), s in zip(spec.axes, sl)]
    sub_shape = tuple(len(v) for _, v in sub_axes)
    s_ax = spec.sigma_axis
    other = [i for i in range(len(sub_axes)) if i != s_ax]
    opts = dict(spec.settings)
    points = list(itertools.product(*(range(len(sub_axes[i][1])) for i in other)))
    cases, refs, ref_of = [], {}, []
    for pt in points:
        values = {sub_axes[i][0]: float(sub_axes[i][1][j]) for i, j in zip(other, pt)}
        plant, ctrl = spec._apply(values)
        cases.append((plant, ctrl))
        ref_of.append(refs.setdefault(plant, len(refs)))
    ref_ctrl = ControllerParams(g1=0.0, g2=0.0, enabled=False, max_delay_T=spec.ctrl.max_delay_T)
    all_cases = cases + [(plant, ref_ctrl) for plant in refs]
    sigmas = [None]
    if s_ax is None:
        res = batch_steady(all_cases, control=spec.control, **opts)
        res = {k: v[:, None] for k, v in res.items()}
    else:
        sigmas = sub_axes[s_ax][1]
        res = batch_sweep(all_cases, sigmas, spec.direction, control=spec.control, **opts)
    n = len(cases)
    settled = res['converged']
    out = {k: v[:n] for k, v in res.items()}
    out['amplitude_last'] = out['amplitude']
    for name in ('amplitude', 'first_harmonic', 'mean'):
        out[name] = np.where(settled[:n], out[name], np.nan)
    ref_idx = n + np.asarray(ref_of, dtype=int)
    out['amplitude_ref'] = np.where(settled[ref_idx], res['amplitude'][ref_idx], np.nan)
    with np.errstate(divide='ignore', invalid='ignore'):
        out['reduction'] = 1.0 - out['amplitude'] / out['amplitude_ref']
    out['response_class'] = np.select([out['diverged'], out['converged'], out['stalled']],
                                      [2, 0, 3], 1)
    if 'rightmost_root' in spec.extras:
        out['rightmost_root'] = np.repeat(_rightmost(cases)[:, None], len(sigmas), axis=1)
    if 'max_multiplier' in spec.extras:
        out['max_multiplier'] = _max_multiplier(cases, sigmas, out)
    # Rows are the non-sigma points in C order, columns sigma: back to the task's grid order.
    order = other + ([s_ax] if s_ax is not None else [])
    inner = tuple(sub_shape[i] for i in other)
    if s_ax is not None:
        inner += (sub_shape[s_ax],)
    result = {}
    for name in spec.quantities:
        arr = np.asarray(out[name]).reshape(inner if s_ax is not None else inner + (1,))
        if s_ax is None:
            arr = arr[..., 0]
        arr = np.transpose(arr, np.argsort(order)) if s_ax is not None else arr
        result[name] = arr.astype(_DTYPES.get(name, 'float64'))
    return result


def _rightmost(cases):
    """Real part of the rightmost characteristic root per case (grouped by plant)."""
    from gear_ros.core.stability import batch_roots
    out = np.full(len(cases), np.nan)
    groups = {}
    for i, (plant, ctrl) in enumerate(cases):
        groups.setdefault((plant, ctrl.enabled), []).append(i)
    for (plant, enabled), idx in groups.items():
        ctrls = [cases[i][1] for i in idx]
        updates = {name: np.array([getattr(c, name) for c in ctrls])
                   for name in ('g1', 'g2', 'tau_d_T', 'tau_v_T')}
        if not enabled:
            updates = {k: v for k, v in updates.items() if k.startswith('tau')}
        out[idx] = batch_roots(plant, ctrls[0], len(idx), updates).abscissa
    return out


def _max_multiplier(cases, sigmas, out):
    """
    Largest Floquet multiplier modulus at each settled point (NaN elsewhere).

    The orbit's Newton iteration starts from the map's fit ``m + a cos th + b sin th`` of the
    settled window (``th = w t``, the forcing phase), so no extra simulation is run.
    """
    from gear_ros.core.floquet import multipliers, periodic_orbit
    res = np.full((len(cases), len(sigmas)), np.nan)
    for i, (plant, ctrl) in enumerate(cases):
        for j, sigma in enumerate(sigmas):
            if not out['converged'][i, j]:
                continue
            p = plant if sigma is None else with_updates(plant, sigma=float(sigma))
            m, a, b = (float(out[k][i, j]) for k in ('fit_mean', 'fit_cos', 'fit_sin'))
            w = p.omega
            orbit = periodic_orbit(p, ctrl, x_guess=lambda t: m + a * np.cos(w * t)
                                   + b * np.sin(w * t))
            if orbit.converged:
                res[i, j] = multipliers(p, ctrl, orbit=orbit).radius
    return res


class MapMismatch(ValueError):
    """An existing store was made for another map."""


class MapStore:
    """
    The Zarr store of a map: quantities chunked by task, and a per-task ``done`` mask.

    Opening an existing store checks that it was made for the same spec (else
    :class:`MapMismatch`); its completed tasks are kept.
    """

    def __init__(self, path, spec):
        import zarr
        self.spec = spec
        self.path = str(path)
        fp = json.loads(json.dumps(spec.fingerprint()))
        group = zarr.open_group(self.path, mode='a')
        old = group.attrs.get('gear_ros_map')
        if old is not None:
            if old != fp:
                diff = sorted(k for k in set(old) | set(fp) if old.get(k) != fp.get(k))
                raise MapMismatch(f'{self.path} holds a different map (differs in: '
                                  f'{", ".join(diff)}); use another --out or delete it')
        else:
            for name in spec.quantities:
                dtype = _DTYPES.get(name, 'float64')
                fill = math.nan if dtype == 'float64' else (False if dtype == 'bool' else 0)
                group.create_array(name, shape=spec.shape, chunks=spec.chunks, dtype=dtype,
                                   fill_value=fill, dimension_names=spec.names,
                                   overwrite=True)
            group.create_array('done', shape=spec.task_grid, chunks=(1,) * len(spec.shape),
                               dtype='bool', fill_value=False, overwrite=True)
            for name, values in spec.axes:
                group.create_array(f'axis_{name}', data=np.asarray(values, dtype=float),
                                   overwrite=True)
            group.attrs['gear_ros_map'] = fp
            group.attrs['classes'] = {str(k): v for k, v in CLASSES.items()}
        self.group = group

    def done_mask(self):
        """Return the ``done`` mask (one boolean per task)."""
        return np.asarray(self.group['done'][...], dtype=bool)

    def missing(self):
        """Return the tasks not yet stored, in C order."""
        done = self.done_mask()
        return [t for t in self.spec.tasks() if not done[t]]

    def write(self, task, result):
        """Store one task's result; the ``done`` flag goes last (a crash leaves it unset)."""
        sl = self.spec.slices(task)
        for name in self.spec.quantities:
            self.group[name][sl] = result[name]
        self.group['done'][tuple(slice(t, t + 1) for t in task)] = True

    def read(self):
        """Return every quantity as a numpy array (NaN / fill where not computed)."""
        return {name: np.asarray(self.group[name][...]) for name in self.spec.quantities}


def warm_up():
    """Load (or compile once) the batch kernel's numba cache in this process."""
    from gear_ros.core.batch import batch_steady, batch_sweep
    plant = PlantParams()
    ctrl = ControllerParams()
    for control in CONTROLS:
        batch_steady([(plant, ctrl)], control=control, min_periods=1, max_periods=1, settle=1)
        batch_sweep([(plant, ctrl)], [0.0, 0.01], control=control, min_periods=1,
                    max_periods=1, settle=1)


def _local_init():
    warm_up()


def _run_task(spec_json, task):
    return task, compute_task(spec_json, task)


def _iter_local(spec, tasks, workers):
    """Yield ``(task, result)`` as tasks finish, on ``workers`` local processes."""
    if workers <= 1:
        for task in tasks:
            yield task, compute_task(spec, task)
        return
    from concurrent.futures import as_completed, ProcessPoolExecutor
    import multiprocessing
    text = spec.to_json()
    # fork: the children start with the compiled kernel in memory (spawn would re-import and
    # reload the numba cache in each, seconds on a loaded machine). The kernel is serial, so
    # no numba thread pool is forked; where fork is missing, spawn + warm-up.
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context('fork' if 'fork' in methods else 'spawn')
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                             initializer=_local_init) as pool:
        futures = [pool.submit(_run_task, text, task) for task in tasks]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()


def _dask_plugin():
    from distributed import WorkerPlugin

    class WarmNumba(WorkerPlugin):
        """Load the numba cache of the batch kernel when a worker starts (and restarts)."""

        name = 'gear_ros-warm-numba'

        def setup(self, worker):
            warm_up()

    return WarmNumba()


def local_cluster(n_workers):
    """Start a Dask LocalCluster on 127.0.0.1: processes, one thread each, no dashboard."""
    from distributed import LocalCluster
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                        host='127.0.0.1', dashboard_address=None, worker_dashboard_address=None,
                        silence_logs=40)


def _iter_dask(spec, tasks, client):
    """Yield ``(task, result)`` as the cluster finishes them (lost workers: tasks re-run)."""
    from distributed import as_completed
    client.register_plugin(_dask_plugin())
    text = spec.to_json()
    tag = hashlib.sha1(text.encode()).hexdigest()[:12]
    futures = [client.submit(_run_task, text, task, retries=3,
                             key=f'gear-map-{tag}-{"-".join(map(str, task))}')
               for task in tasks]
    try:
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.cancel(futures)


def run_map(spec, path, scheduler=None, workers=None, on_task=None, client=None):
    """
    Compute the missing tasks of a map into the Zarr store at ``path``; return the store.

    Parameters
    ----------
    spec : MapSpec
        The map.
    path : str or pathlib.Path
        Zarr store (a directory); an existing one must hold the same spec.
    scheduler : str or None
        None: local processes (``workers``).
        ``'local:N'``: a Dask LocalCluster of N single-threaded worker processes on
        127.0.0.1. ``'tcp://HOST:PORT'``: an existing Dask scheduler.
    workers : int or None
        Local worker processes (default: every core; 1 = in this process).
    on_task : callable or None
        Called as ``on_task(task, n_done, n_total)`` after each task is stored (the
        progress bar; raising KeyboardInterrupt there stops the map, stored tasks kept).
    client : distributed.Client or None
        Use this client (and its cluster) instead of ``scheduler``.

    Raises
    ------
    MapMismatch
        When ``path`` holds another map.

    """
    import os
    store = MapStore(path, spec)
    tasks = store.missing()
    total = len(spec.tasks())
    done = total - len(tasks)
    if not tasks:
        return store
    warm_up()              # compile once here, so that workers load the cache
    owned = None
    if client is None and scheduler is not None:
        from distributed import Client
        if scheduler.startswith('local:'):
            owned = local_cluster(int(scheduler.split(':', 1)[1]))
            client = Client(owned)
        else:
            client = Client(scheduler)
    try:
        if client is not None:
            results = _iter_dask(spec, tasks, client)
        else:
            results = _iter_local(spec, tasks, workers or os.cpu_count() or 1)
        for task, result in results:
            store.write(tuple(task), result)
            done += 1
            if on_task is not None:
                on_task(tuple(task), done, total)
    finally:
        if owned is not None:
            client.close()
            owned.close()
        elif client is not None and scheduler is not None:
            client.close()
    return store


def summary(store):
    """Return a JSON-ready summary of a stored map (counts, extremes and where they are)."""
    spec = store.spec
    data = store.read()
    done = store.done_mask()
    computed = np.zeros(spec.shape, dtype=bool)
    for task in spec.tasks():
        if done[task]:
            computed[spec.slices(task)] = True
    cls = data['response_class']
    out = {'shape': list(spec.shape), 'axes': list(spec.names), 'points': spec.n_points,
           'points_done': int(computed.sum()), 'tasks': int(done.size),
           'tasks_done': int(done.sum()), 'chunks': list(spec.chunks),
           'classes': {CLASSES[k]: int(np.sum(computed & (cls == k))) for k in CLASSES}}

    def where(flat):
        idx = np.unravel_index(flat, spec.shape)
        return {n: float(spec.axes[a][1][i]) for a, (n, i) in enumerate(zip(spec.names, idx))}

    for name in ('amplitude', 'first_harmonic', 'reduction') + spec.extras:
        v = data[name]
        if np.any(np.isfinite(v)):
            lo, hi = int(np.nanargmin(v)), int(np.nanargmax(v))
            out[name] = {'min': float(v.flat[lo]), 'at_min': where(lo),
                         'max': float(v.flat[hi]), 'at_max': where(hi)}
    return out


__all__ = ['CLASSES', 'CONTROLS', 'EXTRAS', 'MAP_DEFAULTS', 'MAX_POINTS', 'MapMismatch',
           'MapSpec', 'MapStore', 'QUANTITIES',
           'compute_task', 'local_cluster', 'parse_axis', 'run_map', 'summary', 'warm_up']
