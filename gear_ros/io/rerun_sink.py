"""
Rerun view of a gear run: time series, phase portrait, amplitude-frequency curve (no rclpy).

:class:`RerunSink` logs into a ``rerun.RecordingStream`` that its caller opened (see
:func:`open_recording`). Timelines: ``sim_time`` (duration, from the message stamps) and
``wall_time`` (timestamp: receipt time live, MCAP log time offline). Entities:

* ``gear/x``, ``gear/v`` (x'), ``gear/u`` (``/gear/state`` effort: the force held over the
  step that ended at the stamp) and ``gear/u_cmd`` (``/gear/feedback_force``: the force
  commanded from its stamp on): scalar series;
* the loop's chains, from the state's other joints when it has them: ``gear/x_measured`` and
  ``gear/v_measured`` (what the sensor delivered, beside ``gear/x`` and ``gear/v``) and
  ``gear/u_applied`` (what the actuator delivered over the step that ended at the stamp,
  beside the commanded ``gear/u_cmd``; ``gear/u`` adds the random load);
* with ``units`` (:class:`gear_ros.core.units.GearUnits`): the same in physical units under
  ``physical/`` (``x_um``, ``x_measured_um``, ``v_mm_s``, ``v_measured_mm_s``, ``u_N``,
  ``u_applied_N``, ``u_cmd_N``, ``amplitude_um``), a third timeline ``physical_time`` (the
  gear's own time: sim time times ``1 / omega_n``) and the scales as text (``physical/units``);
* ``gear/amplitude``: measured amplitude (half peak-to-peak over the whole forcing periods of
  the recent window); ``gear/param_marks``: a marker on the x plot at each parameter change;
* ``phase/trajectory`` (x against x' over the last ``phase_periods`` forcing periods) and
  ``phase/now``; ``response/analytic`` (the study's multiple-scales curve: stable branches
  coloured, unstable grey, re-logged when parameters change) and ``response/measured``
  (current sigma, measured amplitude); ``events``: parameter changes as text;
* ``stability/chart`` (the equilibrium's stability chart over the plane ``stability_plane``,
  default ``(g1, tau_d_T)``: one point per grid node, coloured by the number of roots right of
  the imaginary axis), ``stability/boundary`` (the refined boundary) and
  ``stability/operating_point`` (the controller's current setting, labelled with its rightmost
  root), from the controller's diagnostics (:meth:`RerunSink.add_diagnostics`, live and from a
  recording's ``/diagnostics``; :meth:`RerunSink.set_operating_point`). The chart
  is computed when the first diagnostics arrive and again only when a parameter off the plane
  changes (``core.stability.chart``, ``stability_grid`` points per axis: about 0.3-0.6 s for
  41 x 41 here); the point is logged at each diagnostics message.

Rerun's 2D views draw y downwards, so ``phase`` and ``response`` carry a transform that flips
y (``response``'s also stretches sigma to a square plot, re-logged with each curve); the logged
values are the true ones.
"""
import math
import time

from gear_ros.core import (ControllerParams, field_info, multiple_scales, PlantParams,
                           steady_amplitude, validate_controller, validate_plant, with_updates)
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

APP_ID = 'gear_ros'
SIM_TIME = 'sim_time'
WALL_TIME = 'wall_time'
PHYSICAL_TIME = 'physical_time'

X, V, U, U_CMD = 'gear/x', 'gear/v', 'gear/u', 'gear/u_cmd'
XM, VM, UA = 'gear/x_measured', 'gear/v_measured', 'gear/u_applied'
PX, PXM, PV, PVM = ('physical/x_um', 'physical/x_measured_um', 'physical/v_mm_s',
                    'physical/v_measured_mm_s')
PU, PUA, PUC, PAMP = ('physical/u_N', 'physical/u_applied_N', 'physical/u_cmd_N',
                      'physical/amplitude_um')
UNITS_TEXT = 'physical/units'
AMPLITUDE, MARKS = 'gear/amplitude', 'gear/param_marks'
PHASE, TRAJECTORY, NOW = 'phase', 'phase/trajectory', 'phase/now'
RESPONSE, ANALYTIC, MEASURED = 'response', 'response/analytic', 'response/measured'
EVENTS = 'events'
STABILITY, CHART, BOUNDARY, OPERATING_POINT = ('stability', 'stability/chart',
                                               'stability/boundary',
                                               'stability/operating_point')
CHART_RANGE = {'g1': (-1.0, 1.0), 'g2': (-1.0, 1.0), 'tau_d_T': (0.0, 1.0),
               'tau_v_T': (0.0, 1.0)}
CONTROLLER_STATUS = 'gear_controller: feedback'      # the controller's diagnostics status
_COUNT_COLORS = ((214, 234, 214), (250, 200, 190), (235, 120, 100), (200, 50, 40),
                 (140, 20, 20))

_STABLE = (31, 119, 180)
_UNSTABLE = (160, 160, 160)
_STYLE = {X: ('x', (31, 119, 180)), V: ("x'", (255, 127, 14)),
          U: ('u on the plant (applied + load)', (44, 160, 44)),
          U_CMD: ('u commanded', (150, 190, 150)), AMPLITUDE: ('amplitude', (148, 103, 189)),
          XM: ('x measured', (23, 190, 207)), VM: ("x' measured", (188, 189, 34)),
          UA: ('u applied (actuator)', (214, 39, 40))}
_PHYSICAL_STYLE = {PX: ('x [um]', _STYLE[X][1]), PXM: ('x measured [um]', _STYLE[XM][1]),
                   PV: ("x' [mm/s]", _STYLE[V][1]), PVM: ("x' measured [mm/s]", _STYLE[VM][1]),
                   PU: ('u on the plant [N]', _STYLE[U][1]),
                   PUA: ('u applied [N]', _STYLE[UA][1]), PUC: ('u commanded [N]',
                                                                _STYLE[U_CMD][1]),
                   PAMP: ('amplitude [um]', _STYLE[AMPLITUDE][1])}
_PLANT_FIELDS = frozenset(field_info(PlantParams))
_CTRL_FIELDS = frozenset(field_info(ControllerParams))
_SIGMA_BOUNDS = field_info(PlantParams)['sigma']['bounds']
NS = 1_000_000_000
MAX_CHANGE_TEXT = 4000      # characters of parameter changes queued before a sample


def default_blueprint(window_s=60.0, physical=False):
    """
    Return the layout: x, x', u over the last ``window_s`` of sim time; phase; response; log.

    True and measured share a view, commanded and applied too; ``physical``: two more views,
    x and the forces in um and N.
    """
    scroll = rrb.VisibleTimeRange(
        SIM_TIME, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-float(window_s)),
        end=rrb.TimeRangeBoundary.cursor_relative())
    views = [
        rrb.TimeSeriesView(name='x: transmission error, true and measured', origin='/',
                           contents=[f'/{X}', f'/{XM}', f'/{AMPLITUDE}', f'/{MARKS}'],
                           time_ranges=scroll),
        rrb.TimeSeriesView(name="x': velocity, true and measured", origin='/',
                           contents=[f'/{V}', f'/{VM}'], time_ranges=scroll),
        rrb.TimeSeriesView(name='u: feedback force, commanded and applied', origin='/',
                           contents=[f'/{U_CMD}', f'/{UA}', f'/{U}'], time_ranges=scroll)]
    if physical:
        views += [
            rrb.TimeSeriesView(name='x [um], true and measured', origin='/',
                               contents=[f'/{PX}', f'/{PXM}', f'/{PAMP}'], time_ranges=scroll),
            rrb.TimeSeriesView(name='u [N], commanded and applied', origin='/',
                               contents=[f'/{PUC}', f'/{PUA}', f'/{PU}'], time_ranges=scroll)]
    series = rrb.Vertical(*views)
    right = rrb.Vertical(
        rrb.Spatial2DView(name="phase portrait (x, x')", origin='/', contents=[f'/{PHASE}/**']),
        rrb.Spatial2DView(name='amplitude vs detuning sigma', origin='/',
                          contents=[f'/{RESPONSE}/**']),
        rrb.Spatial2DView(name='equilibrium stability chart', origin='/',
                          contents=[f'/{STABILITY}/**']),
        rrb.TextLogView(name='parameter changes', origin=f'/{EVENTS}'),
        row_shares=[2, 2, 2, 1])
    return rrb.Blueprint(rrb.Horizontal(series, right, column_shares=[3, 2]),
                         rrb.TimePanel(timeline=SIM_TIME, state='collapsed'),
                         rrb.BlueprintPanel(state='collapsed'),
                         rrb.SelectionPanel(state='collapsed'))


def open_recording(save=None, connect=None, spawn=False, app_id=APP_ID, recording_id=None,
                   blueprint=None, spawn_port=9876, footer=True, physical=False):
    """
    Return a ``RecordingStream`` sending to a file, a gRPC viewer and/or a spawned viewer.

    ``save``: path of an ``.rrd`` file; ``connect``: a viewer URL
    (``rerun+http://127.0.0.1:9876/proxy``); ``spawn``: start a native viewer. At least one.
    Raises ``ValueError`` (one line) for a bad URL or an unwritable file.

    ``footer``: end the file with Rerun's footer, a manifest of every chunk. The file sink keeps
    that manifest in memory until the file is closed, about 1.4 kB per chunk, i.e. without
    bound for a live recording (the bridge's ~8 chunks per 50 ms flush grew it 12-14 MB per
    minute). ``False`` keeps the sink's memory flat: the file is still a valid stream that
    the viewer and ``rerun.dataframe`` read, but ``rerun rrd verify`` wants the footer
    (``rerun rrd optimize`` adds it afterwards). Offline conversions (a bounded input) keep it.
    ``physical``: the default blueprint gets the views in physical units.
    """
    if not (save or connect or spawn):
        raise ValueError('choose a sink: save to a file, connect to a viewer URL, or spawn one')
    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    rec.set_log_time_enabled(False)        # content depends on the data only
    sinks = []
    try:
        if spawn:
            rec.spawn(port=spawn_port, connect=False)
            sinks.append(rr.GrpcSink(f'rerun+http://127.0.0.1:{spawn_port}/proxy'))
        if connect:
            sinks.append(rr.GrpcSink(connect))
        if save:
            sinks.append(rr.FileSink(str(save), write_footer=bool(footer)))
        rec.set_sinks(*sinks, default_blueprint=blueprint or default_blueprint(
            physical=physical))
    except (RuntimeError, OSError) as exc:
        raise ValueError(' '.join(str(exc).split())) from None
    return rec


def close_recording(rec, timeout_s=30.0):
    """Flush ``rec`` and close its sinks (an ``.rrd`` gets its footer)."""
    rec.flush(timeout_sec=timeout_s)
    rec.disconnect()


def _times(t_ns, wall_ns, units=None):
    t_ns = np.asarray(t_ns, np.int64)
    columns = [rr.TimeColumn(SIM_TIME, duration=t_ns.view('timedelta64[ns]')),
               rr.TimeColumn(WALL_TIME,
                             timestamp=np.asarray(wall_ns, np.int64).view('datetime64[ns]'))]
    if units is not None:
        physical = np.rint(t_ns * units.time).astype(np.int64)
        columns.append(rr.TimeColumn(PHYSICAL_TIME, duration=physical.view('timedelta64[ns]')))
    return columns


def _strips_array(x, y, picks):
    """Return the Arrow ``LineStrip2D`` array of strips ``(x[p], y[p])`` for each ``p``."""
    idx = np.concatenate(picks)
    xy = np.empty((idx.size, 2), dtype=np.float32)
    xy[:, 0], xy[:, 1] = x[idx], y[idx]
    offsets = np.zeros(len(picks) + 1, dtype=np.int32)
    np.cumsum([p.size for p in picks], out=offsets[1:])
    inner = pa.FixedSizeListArray.from_arrays(pa.array(xy.ravel()), 2)
    kind = rr.components.LineStrip2DBatch._ARROW_DATATYPE
    return pa.ListArray.from_arrays(pa.array(offsets), inner.cast(kind.value_type), type=kind)


def analytic_strips(plant, ctrl, sigma, variant='study'):
    """
    Return ``(strips, stable)``: the response curve cut where stability or root count changes.

    Each strip is an ``(k, 2)`` array of ``(sigma, amplitude)``; ``stable`` a bool per strip.
    """
    r = multiple_scales.response(plant, ctrl, sigma, variant)
    finite = np.isfinite(r.amplitude)
    count = finite.sum(axis=1)
    strips, stable = [], []
    for j in range(r.amplitude.shape[1]):
        ok = finite[:, j]
        key = np.where(ok, r.stable[:, j].astype(int) + 10 * count, -1)
        cuts = np.flatnonzero(np.diff(key) != 0) + 1
        for run in np.split(np.arange(len(key)), cuts):
            if run.size >= 2 and ok[run[0]]:
                strips.append(np.column_stack((r.sigma[run], r.amplitude[run, j])))
                stable.append(bool(r.stable[run[0], j]))
    return strips, stable


def _describe(params, keys=None):
    info = field_info(type(params))
    keys = sorted(info) if keys is None else keys
    return ', '.join(f'{k}={getattr(params, k):g}' if isinstance(getattr(params, k), float)
                     else f'{k}={getattr(params, k)}' for k in keys)


class RerunSink:
    """
    Log gear samples to ``rec`` in batches, with the derived views.

    Batched: :meth:`log_samples` / :meth:`log_forces` take arrays (one ``send_columns`` per
    entity). Live: :meth:`add_sample` / :meth:`add_force` buffer one message each and flush
    when ``batch_size`` samples wait or ``flush_interval_s`` of wall time has passed since the
    last flush (call :meth:`flush_if_due` from a timer so quiet topics still flush).
    The phase portrait, the measured amplitude and its point on the response plot are
    re-logged each ``phase_interval_s`` of sim time (``None``: once per forcing period), at
    most ``phase_max_per_batch`` times per batch (``None``: no limit; live use: 1, the newest).

    Memory: what the sink keeps is bounded: the messages of one batch (flushed at
    ``batch_size`` or after ``flush_interval_s``), the last ``phase_periods`` forcing periods of
    samples for the phase portrait and the amplitude, and the text of the parameter changes not
    logged yet (``MAX_CHANGE_TEXT`` characters). The recording's own memory is the sink's
    choice (see :func:`open_recording`, ``footer``).

    ``units``: a :class:`gear_ros.core.units.GearUnits` to log every series in physical units
    too (module doc); None logs the dimensionless ones only.
    """

    def __init__(self, rec, plant=None, ctrl=None, *, phase_periods=3.0, phase_points=1500,
                 phase_interval_s=None, phase_max_per_batch=None, flush_interval_s=0.05,
                 batch_size=500, sigma_range=(-0.4, 0.4), sigma_points=801, variant='study',
                 clock=time.monotonic, wall_clock=time.time_ns, units=None,
                 stability_plane=('g1', 'tau_d_T'), stability_grid=41):
        self._rec = rec
        self.units = units
        self.plant = PlantParams() if plant is None else plant
        self.ctrl = ControllerParams() if ctrl is None else ctrl
        self.phase_periods = float(phase_periods)
        self.phase_points = int(phase_points)
        self.phase_interval_s = phase_interval_s
        self.phase_max_per_batch = phase_max_per_batch
        self.flush_interval_s = float(flush_interval_s)
        self.batch_size = int(batch_size)
        self.sigma_range = tuple(sigma_range)
        self.sigma_points = int(sigma_points)
        self.variant = variant
        self._clock = clock
        self._wall_clock = wall_clock
        self._state = ([], [], [], [], [], [], [], [])  # t, x, v, u, wall, xm, vm, u_applied
        self._force = ([], [], [])               # t, u, wall
        self._last_flush = clock()
        self._change = ('initial parameters: plant ' + _describe(self.plant)
                        + '; controller ' + _describe(self.ctrl), 'INFO')
        self._win = (np.empty(0, np.int64), np.empty(0), np.empty(0))
        self._last_mark = None
        self._last_t = None
        self.samples = 0
        self.forces = 0
        self.updates = 0
        self.changes = 0
        if (len(stability_plane) != 2 or stability_plane[0] == stability_plane[1]
                or not set(stability_plane) <= set(CHART_RANGE)):
            raise ValueError(f'stability_plane must be two different names from '
                             f'{", ".join(CHART_RANGE)}, got {stability_plane!r}')
        self.stability_plane = tuple(stability_plane)
        self.stability_grid = int(stability_grid)
        self._chart_key = None
        self.charts = 0                          # stability charts logged
        self.points = 0                          # operating points logged
        self._log_static()

    # --- setup --------------------------------------------------------------------------------

    def _log_static(self):
        rec = self._rec
        for entity, (name, color) in _STYLE.items():
            rec.log(entity, rr.SeriesLines(names=name, colors=[color]), static=True)
        rec.log(MARKS, rr.SeriesPoints(names='parameter change', colors=[(214, 39, 40)],
                                       markers='cross', marker_sizes=8.0), static=True)
        rec.log(PHASE, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        u = self.units
        if u is not None:
            for entity, (name, color) in _PHYSICAL_STYLE.items():
                rec.log(entity, rr.SeriesLines(names=name, colors=[color]), static=True)
            rec.log(UNITS_TEXT, rr.TextDocument(
                f'x = 1 is {u.length * 1e6:.6g} um (backlash b); one sim second is '
                f'{u.time * 1e6:.6g} us of the gear (1 / omega_n, omega_n = '
                f'{u.omega_n:.6g} rad/s, {u.omega_n / (2.0 * math.pi):.6g} Hz); u = 1 is '
                f'{u.force:.6g} N (k0 b); equivalent mass {u.m_e:.4g} kg.'), static=True)

    # --- parameters ---------------------------------------------------------------------------

    def set_params(self, plant=None, ctrl=None, note=''):
        """Take new parameters; logged (text, marker, curve) at the next sample's time."""
        self._flush_state()                      # earlier samples belong to the old values
        plant = self.plant if plant is None else plant
        ctrl = self.ctrl if ctrl is None else ctrl
        diffs = [f'{k} {getattr(old, k)!r} -> {getattr(new, k)!r}'
                 for old, new in ((self.plant, plant), (self.ctrl, ctrl))
                 for k in field_info(type(new)) if getattr(old, k) != getattr(new, k)]
        if not diffs:
            return False
        self.plant, self.ctrl = plant, ctrl
        text = (f'{note}: ' if note else '') + '; '.join(diffs)
        self._queue_change(text, 'INFO')
        return True

    def update_params(self, values, source=''):
        """
        Apply ``{name: value}`` of plant and controller parameters (others are ignored).

        Invalid combinations are not applied; they are logged as a warning. Returns whether
        anything changed.
        """
        plant_up = {k: _coerce(PlantParams, k, v) for k, v in values.items()
                    if k in _PLANT_FIELDS}
        ctrl_up = {k: _coerce(ControllerParams, k, v) for k, v in values.items()
                   if k in _CTRL_FIELDS}
        if not plant_up and not ctrl_up:
            return False
        plant = with_updates(self.plant, **plant_up)
        ctrl = with_updates(self.ctrl, **ctrl_up)
        errors = validate_plant(plant) + validate_controller(ctrl, plant)
        if errors:
            self._flush_state()
            asked = ', '.join(f'{k}={v!r}' for k, v in {**plant_up, **ctrl_up}.items())
            self._queue_change(f'{source or "parameters"}: ignored {asked}: '
                               + '; '.join(errors), 'WARN')
            return False
        return self.set_params(plant, ctrl, note=source)

    def _queue_change(self, text, level):
        if self._change is not None:
            old_text, old_level = self._change
            text = old_text + ' | ' + text
            level = 'WARN' if 'WARN' in (level, old_level) else level
            if len(text) > MAX_CHANGE_TEXT:          # a flood of changes before any sample
                text = '... ' + text[len(text) - MAX_CHANGE_TEXT:]
        self._change = (text, level)

    def _emit_change(self, t_ns, wall_ns, x):
        text, level = self._change
        self._change = None
        self.changes += 1
        rec = self._rec
        rec.set_time(SIM_TIME, duration=np.timedelta64(int(t_ns), 'ns'))
        rec.set_time(WALL_TIME, timestamp=np.datetime64(int(wall_ns), 'ns'))
        rec.log(EVENTS, rr.TextLog(text, level=level))
        if math.isfinite(x):
            rec.log(MARKS, rr.Scalars(float(x)))
        grid = self._sigma_grid()
        strips, stable = analytic_strips(self.plant, self.ctrl, grid, self.variant)
        if strips:
            top = max(float(np.max(s[:, 1])) for s in strips)
            stretch = min(max(top / (grid[-1] - grid[0]), 0.5), 100.0)
            rec.log(RESPONSE, rr.Transform3D(scale=[stretch, -1.0, 1.0]))   # display only
            rec.log(ANALYTIC, rr.LineStrips2D(
                strips, colors=[_STABLE if s else _UNSTABLE for s in stable],
                labels=['stable' if s else 'unstable' for s in stable],
                radii=rr.components.Radius.ui_points(1.5)))
        else:
            rec.log(ANALYTIC, rr.Clear(recursive=False))

    def _sigma_grid(self):
        lo, hi = self.sigma_range
        s_peak, _ = multiple_scales.peak(self.plant, self.ctrl, self.variant)
        for s in (self.plant.sigma, s_peak):
            if math.isfinite(s):
                lo, hi = min(lo, s - 0.1), max(hi, s + 0.1)
        lo, hi = max(lo, _SIGMA_BOUNDS[0]), min(hi, _SIGMA_BOUNDS[1])
        return np.unique(np.append(np.linspace(lo, hi, self.sigma_points), self.plant.sigma))

    # --- stability chart and operating point ----------------------------------------------

    def add_diagnostics(self, array, wall_ns=None):
        """
        Place the controller's setting from a ``DiagnosticArray`` (see :func:`controller_status`).

        What the live bridge calls per message: the samples buffered so far are logged first
        (the point belongs after them). Returns whether a point was logged.
        """
        found = controller_status(array)
        if found is None:
            return False
        self.flush()
        return self.set_operating_point(found[1], found[0], wall_ns)

    def set_operating_point(self, values, t_ns, wall_ns=None):
        """
        Log the controller's setting on the stability chart (``values``: its diagnostics).

        ``values`` maps the diagnostics keys to their text (``g1``, ``g2``, ``tau_d_T``,
        ``tau_v_T``, ``enabled``, ``stability``, ``rightmost_root_real``/``_imag``,
        ``n_unstable_roots``; ``d1``, ``f0``: the plant model the controller judged with,
        which follows the plant's load, used for the chart when valid, else this sink's).
        Returns False (nothing logged) when the setting is missing or not finite. The chart is
        (re)computed first if a parameter off the plane or the model changed.
        """
        try:
            setting = {k: float(values[k]) for k in CHART_RANGE}
        except (KeyError, TypeError, ValueError):
            return False
        if not all(math.isfinite(v) for v in setting.values()) or min(
                setting['tau_d_T'], setting['tau_v_T']) < 0.0:
            return False
        if str(values.get('enabled', 'True')).lower() == 'false':
            setting['g1'] = setting['g2'] = 0.0          # what the plant sees
        wall_ns = self._wall_clock() if wall_ns is None else int(wall_ns)
        rec = self._rec
        rec.set_time(SIM_TIME, duration=np.timedelta64(int(t_ns), 'ns'))
        rec.set_time(WALL_TIME, timestamp=np.datetime64(wall_ns, 'ns'))
        xn, yn = self.stability_plane
        off = tuple(sorted((k, v) for k, v in setting.items() if k not in (xn, yn)))
        plant = self._judged_plant(values)
        key = (off, plant.d1, plant.d2, plant.eta, plant.f0)
        if key != self._chart_key:
            self._log_chart(setting, plant)
            self._chart_key = key
        try:
            root = complex(float(values['rightmost_root_real']),
                           float(values['rightmost_root_imag']))
            label = (f'{xn}={setting[xn]:.3g}, {yn}={setting[yn]:.3g}: {values["stability"]}, '
                     f'root {root.real:.4g}{root.imag:+.4g}i')
        except (KeyError, TypeError, ValueError):
            label = f'{xn}={setting[xn]:.3g}, {yn}={setting[yn]:.3g}: ' + str(
                values.get('stability', 'not judged'))
        unstable = values.get('stability') == 'UNSTABLE'
        rec.log(OPERATING_POINT, rr.Points2D(
            [[setting[xn], setting[yn]]], colors=[(214, 39, 40) if unstable else (31, 119, 180)],
            labels=[label], radii=rr.components.Radius.ui_points(7.0)))
        self.points += 1
        return True

    def _judged_plant(self, values):
        """Return this sink's plant with the controller's ``d1`` and ``f0`` where valid."""
        try:
            model = {k: float(values[k]) for k in ('d1', 'f0') if k in values}
        except (TypeError, ValueError):
            return self.plant
        if not model or model == {k: getattr(self.plant, k) for k in model}:
            return self.plant
        plant = with_updates(self.plant, **model)
        return self.plant if validate_plant(plant) else plant

    def _log_chart(self, setting, plant):
        from gear_ros.core import stability as st
        xn, yn = self.stability_plane
        ranges = {}
        for name in (xn, yn):
            lo, hi = CHART_RANGE[name]
            ranges[name] = (min(lo, setting[name]), max(hi, setting[name]))
        ctrl = with_updates(self.ctrl, enabled=True, **setting)
        xs = np.linspace(*ranges[xn], self.stability_grid)
        ys = np.linspace(*ranges[yn], self.stability_grid)
        rec = self._rec
        try:
            ch = st.chart(plant, ctrl, xn, xs, yn, ys)
        except ValueError as exc:
            rec.log(CHART, rr.Clear(recursive=False))
            rec.log(EVENTS, rr.TextLog(f'stability chart: {exc}', level='WARN'))
            return
        X, Y = np.meshgrid(ch.x, ch.y)
        counts = np.minimum(ch.n_unstable.ravel(), 2 * (len(_COUNT_COLORS) - 1)) // 2
        colors = np.array(_COUNT_COLORS, dtype=np.uint8)[counts]
        (x0, x1), (y0, y1) = ranges[xn], ranges[yn]
        # Unit square on screen, y up (2D views draw y downwards).
        rec.log(STABILITY, rr.Transform3D(translation=[-x0 / (x1 - x0), y1 / (y1 - y0), 0.0],
                                          scale=[1.0 / (x1 - x0), -1.0 / (y1 - y0), 1.0]))
        rec.log(CHART, rr.Points2D(np.column_stack((X.ravel(), Y.ravel())), colors=colors,
                                   radii=rr.components.Radius.ui_points(3.0)))
        if ch.boundary.size:
            rec.log(BOUNDARY, rr.Points2D(ch.boundary, colors=[(0, 0, 0)],
                                          radii=rr.components.Radius.ui_points(1.5)))
        else:
            rec.log(BOUNDARY, rr.Clear(recursive=False))
        fixed = ', '.join([f'{k}={v:g}' for k, v in setting.items() if k not in (xn, yn)]
                          + [f'{k}={getattr(plant, k):g}' for k in ('d1', 'd2', 'eta', 'f0')])
        rec.log(EVENTS, rr.TextLog(
            f'stability chart over {xn}, {yn} ({fixed}): {100 * np.mean(ch.stable):.1f} % of '
            f'{ch.n_unstable.size} points stable (green: 0 roots right of the axis, red: 2, '
            f'darker: more)', level='INFO'))
        self.charts += 1

    # --- batched path -------------------------------------------------------------------------

    def log_samples(self, t_ns, x, v, u, wall_ns=None, xm=None, vm=None, u_applied=None):
        """
        Log state samples (arrays of equal length; ``t_ns`` sim time in ns).

        ``xm``, ``vm``, ``u_applied``: the state's measured joint and actuator force (None or
        NaN where the recording has none: nothing is logged for a series that is all NaN).
        """
        t = np.asarray(t_ns, dtype=np.int64).ravel()
        x, v, u = (np.asarray(a, dtype=np.float64).ravel() for a in (x, v, u))
        n = t.size
        extra = [(name, np.asarray(a, dtype=np.float64).ravel())
                 for name, a in (('xm', xm), ('vm', vm), ('u_applied', u_applied))
                 if a is not None]
        sizes = [('x', x.size), ('v', v.size), ('u', u.size)] + [(k, a.size) for k, a in extra]
        if any(size != n for _, size in sizes):
            raise ValueError(f'sample arrays differ in length: t {n}, '
                             + ', '.join(f'{k} {size}' for k, size in sizes))
        if n == 0:
            return
        wall = self._wall_array(wall_ns, n)
        if self._change is not None:
            self._emit_change(t[0], wall[0], x[0])
        index = _times(t, wall, self.units)
        extra = dict(extra)
        series = [(X, x), (V, v), (U, u)] + [
            (entity, extra[key]) for entity, key in ((XM, 'xm'), (VM, 'vm'), (UA, 'u_applied'))
            if key in extra and np.isfinite(extra[key]).any()]
        u_ = self.units
        if u_ is not None:
            scale = {X: (PX, u_.um), XM: (PXM, u_.um), V: (PV, u_.mm_per_s),
                     VM: (PVM, u_.mm_per_s), U: (PU, u_.newton), UA: (PUA, u_.newton)}
            series += [(scale[e][0], scale[e][1](values)) for e, values in series]
        for entity, values in series:
            self._rec.send_columns(entity, indexes=index,
                                   columns=rr.Scalars.columns(scalars=values))
        self.samples += n
        starts = np.flatnonzero(np.diff(t) < 0) + 1       # sim time went back: a reset
        for seg in np.split(np.arange(n), starts) if starts.size else [slice(None)]:
            self._update_phase(t[seg], x[seg], v[seg], wall[seg])

    def log_forces(self, t_ns, u, wall_ns=None):
        """Log commanded forces (``/gear/feedback_force``) as ``gear/u_cmd``."""
        t = np.asarray(t_ns, dtype=np.int64).ravel()
        u = np.asarray(u, dtype=np.float64).ravel()
        if u.size != t.size:
            raise ValueError(f'force arrays differ in length: t {t.size}, u {u.size}')
        if t.size == 0:
            return
        wall = self._wall_array(wall_ns, t.size)
        index = _times(t, wall, self.units)
        self._rec.send_columns(U_CMD, indexes=index, columns=rr.Scalars.columns(scalars=u))
        if self.units is not None:
            self._rec.send_columns(PUC, indexes=index,
                                   columns=rr.Scalars.columns(scalars=self.units.newton(u)))
        self.forces += t.size

    def _wall_array(self, wall_ns, n):
        if wall_ns is None:
            return np.full(n, self._wall_clock(), dtype=np.int64)
        wall = np.asarray(wall_ns, dtype=np.int64).ravel()
        if wall.size != n:
            raise ValueError(f'wall_ns has {wall.size} entries for {n} samples')
        return wall

    def _update_phase(self, t, x, v, wall):
        period = self.plant.forcing_period
        period_ns = period * NS
        window_ns = self.phase_periods * period_ns
        interval_ns = (self.phase_interval_s or period) * NS
        if self._last_t is not None and t[0] < self._last_t:
            self._win = (np.empty(0, np.int64), np.empty(0), np.empty(0))
            self._last_mark = None
        marks = np.floor_divide(t, interval_ns).astype(np.int64)
        prev = marks[0] if self._last_mark is None else self._last_mark
        upd = np.flatnonzero(np.diff(np.concatenate(([prev], marks))) != 0)
        if self.phase_max_per_batch is not None:
            upd = upd[upd.size - min(upd.size, self.phase_max_per_batch):]
        wt, wx, wv = (np.concatenate(p) for p in zip(self._win, (t, x, v)))
        offset = wt.size - t.size
        if upd.size:
            ends = offset + upd + 1
            starts = np.searchsorted(wt, wt[ends - 1] - window_ns, side='right')
            picks, amps = [], np.full(upd.size, np.nan)
            for i, (a, b) in enumerate(zip(starts, ends)):
                step = max(1, math.ceil((b - a) / self.phase_points))
                picks.append(np.arange(b - 1, a - 1, -step)[::-1])   # newest point included
                if wt[b - 1] - wt[a] >= period_ns and b - a >= 2:
                    amps[i] = steady_amplitude(wt[a:b] * 1e-9, wx[a:b], period)[0]
            index = _times(t[upd], wall[upd], self.units)
            self._rec.send_columns(TRAJECTORY, indexes=index, columns=rr.LineStrips2D.columns(
                strips=_strips_array(wx, wv, picks)))
            self._rec.send_columns(NOW, indexes=index, columns=rr.Points2D.columns(
                positions=np.column_stack((x[upd], v[upd]))))
            ok = np.isfinite(amps)
            if ok.any():
                index = _times(t[upd][ok], wall[upd][ok], self.units)
                self._rec.send_columns(AMPLITUDE, indexes=index,
                                       columns=rr.Scalars.columns(scalars=amps[ok]))
                if self.units is not None:
                    self._rec.send_columns(PAMP, indexes=index, columns=rr.Scalars.columns(
                        scalars=self.units.um(amps[ok])))
                sig = np.full(int(ok.sum()), self.plant.sigma)
                self._rec.send_columns(MEASURED, indexes=index, columns=rr.Points2D.columns(
                    positions=np.column_stack((sig, amps[ok])),
                    labels=[f'measured a={a:.3f}' for a in amps[ok]]))
            self.updates += upd.size
        keep = wt > wt[-1] - window_ns
        self._win = (wt[keep], wx[keep], wv[keep])
        self._last_mark = marks[-1]
        self._last_t = t[-1]

    # --- per-message path ---------------------------------------------------------------------

    def add_sample(self, t_ns, x, v, u, wall_ns=None, xm=math.nan, vm=math.nan,
                   u_applied=math.nan):
        """Buffer one state sample; flush when the batch is full or the interval has passed."""
        for buf, value in zip(self._state, (t_ns, x, v, u,
                                            self._wall_clock() if wall_ns is None else wall_ns,
                                            xm, vm, u_applied)):
            buf.append(value)
        self.flush_if_due()

    def add_force(self, t_ns, u, wall_ns=None):
        """Buffer one commanded force; flushed like :meth:`add_sample`."""
        for buf, value in zip(self._force,
                              (t_ns, u, self._wall_clock() if wall_ns is None else wall_ns)):
            buf.append(value)
        self.flush_if_due()

    @property
    def pending(self):
        """Buffered samples and forces not logged yet."""
        return len(self._state[0]) + len(self._force[0])

    def flush_if_due(self):
        """Flush if ``batch_size`` messages wait or ``flush_interval_s`` has passed; True if so."""
        waiting = self.pending
        if waiting and (waiting >= self.batch_size
                        or self._clock() - self._last_flush >= self.flush_interval_s):
            self.flush()
            return True
        return False

    def _flush_state(self):
        if self._state[0]:
            t, x, v, u, wall, xm, vm, ua = self._state
            self._state = ([], [], [], [], [], [], [], [])
            self.log_samples(t, x, v, u, wall, xm=xm, vm=vm, u_applied=ua)

    def flush(self):
        """Log everything buffered now."""
        self._flush_state()
        if self._force[0]:
            t, u, wall = self._force
            self._force = ([], [], [])
            self.log_forces(t, u, wall)
        self._last_flush = self._clock()


def parse_stability_plane(text):
    """
    Return the plane ``'X,Y'`` (``--stability-plane``) as a pair of names from CHART_RANGE.

    Raises ValueError (one line) unless it names two different ones of g1, g2, tau_d_T,
    tau_v_T.
    """
    plane = tuple(p.strip() for p in str(text).split(','))
    if len(plane) != 2 or plane[0] == plane[1] or not set(plane) <= set(CHART_RANGE):
        raise ValueError(f'--stability-plane {text}: give two different names from '
                         f'{", ".join(CHART_RANGE)}, e.g. g1,tau_d_T')
    return plane


def controller_status(array):
    """
    Return ``(stamp_ns, {key: text})`` of the controller's status in a ``DiagnosticArray``.

    ``array`` is a message object (rclpy, mcap_ros2) or a dict with the same fields (Rerun's
    MCAP reflection). None when it holds no :data:`CONTROLLER_STATUS`. The stamp is the sim
    time of the newest state the controller had; the values go to
    :meth:`RerunSink.set_operating_point` (the live bridge and ``to-rerun`` alike).
    """
    def get(obj, key):
        return obj[key] if isinstance(obj, dict) else getattr(obj, key)

    for status in get(array, 'status'):
        if str(get(status, 'name')) == CONTROLLER_STATUS:
            stamp = get(get(array, 'header'), 'stamp')
            ns = int(get(stamp, 'sec')) * NS + int(get(stamp, 'nanosec'))
            return ns, {str(get(kv, 'key')): str(get(kv, 'value'))
                        for kv in get(status, 'values')}
    return None


def _coerce(cls, name, value):
    kind = field_info(cls)[name]['type']
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


_PARAMETER_FIELDS = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value'}


def parameter_event_values(event):
    """
    Return ``(node, {name: value})`` of a ``ParameterEvent`` (new and changed parameters).

    ``event`` is a message object (rclpy, mcap_ros2) or a dict with the same fields.
    """
    def get(obj, key):
        return obj[key] if isinstance(obj, dict) else getattr(obj, key)

    values = {}
    for group in ('new_parameters', 'changed_parameters'):
        for p in get(event, group):
            value = get(p, 'value')
            field = _PARAMETER_FIELDS.get(int(get(value, 'type')))
            if field is not None:
                values[str(get(p, 'name'))] = get(value, field)
    return str(get(event, 'node')), values
