"""
Operating profiles: the plant's speed and load over sim time (ROS-free).

A profile is a YAML mapping::

    name: run_up                     # optional (default: the file name)
    description: ...                 # optional
    start: {sigma: -0.3}             # optional: values at t = 0 (else the scenario's)
    segments:                        # played one after the other from t = 0
      - {duration: 200.0}            # hold everything for 200 time units
      - {duration: 2000.0, sigma: 0.3}            # ramp sigma linearly to 0.3
      - {duration: 100.0, f: 0.4, shape: step}    # jump f to 0.4, hold for 100
      - {duration: 300.0, f0: 0.3, kf: 0.1}       # ramp f0 and kf together

Each segment lasts ``duration`` (sim time, dimensionless, > 0) and names the values
(``PROFILE_PARAMS``: ``sigma``, ``f0``, ``f``, ``kf``) it ends at: ``shape: ramp`` (default)
moves them linearly from their value at the segment start, ``shape: step`` jumps at the
segment start and holds. Values a segment does not name hold. After the last segment every
value holds. A profile is validated once, whole: every value reached must make a valid
``PlantParams`` with the scenario it is played on (a ramp between two valid values is valid:
every bound is an interval), sizes are bounded (``MAX_SEGMENTS``, ``MAX_DURATION``); errors
are one line each.

Playing (:class:`ProfilePlayer`): the plant holds its parameters constant over a step, the
values of the step's midpoint ``(k + 1/2) dt``. A change of ``sigma`` keeps the forcing phase
continuous (``DDEStepper.set_params(keep_phase=True)``): the phase is the integral of the
frequency, exact at every step boundary for a linear ramp (midpoint rule), not ``w(t) t``.
"""
from dataclasses import dataclass, replace
import math
from pathlib import Path

from gear_ros.core.params import PlantParams, validate_plant
import yaml

PROFILE_PARAMS = ('sigma', 'f0', 'f', 'kf')
SHAPES = ('ramp', 'step')
MAX_SEGMENTS = 256
MAX_DURATION = 1e7            # total sim time of a profile
MAX_FILE_BYTES = 1 << 20


def profile_dir():
    """Return the directory of the profile presets (``config/profiles``)."""
    from gear_ros.core.scenarios import config_dir
    return config_dir() / 'profiles'


@dataclass(frozen=True)
class Segment:
    """One segment: ``duration`` long, ending at ``targets`` (ramp) or jumping to them (step)."""

    duration: float
    targets: tuple = ()           # ((name, value), ...)
    shape: str = 'ramp'


@dataclass(frozen=True)
class Profile:
    """A validated list of segments (see the module doc); build with :func:`parse_profile`."""

    name: str
    segments: tuple
    start: tuple = ()             # ((name, value), ...)
    description: str = ''

    @property
    def duration(self):
        """Return the total sim time the segments span."""
        return sum(s.duration for s in self.segments)

    @property
    def names(self):
        """Return the plant parameters the profile sets, in ``PROFILE_PARAMS`` order."""
        named = {n for n, _ in self.start}
        for s in self.segments:
            named.update(n for n, _ in s.targets)
        return tuple(n for n in PROFILE_PARAMS if n in named)

    def knots(self, base):
        """
        Return ``[(t, values)]``: the values at every segment boundary, from ``base`` on.

        A ``step`` segment contributes two knots at its start (before and after the jump).
        """
        values = {n: getattr(base, n) for n in self.names}
        values.update(dict(self.start))
        t = 0.0
        out = [(t, dict(values))]
        for s in self.segments:
            if s.shape == 'step':
                values.update(dict(s.targets))
                out.append((t, dict(values)))
            else:
                values.update(dict(s.targets))
            t += s.duration
            out.append((t, dict(values)))
        return out

    def values_at(self, base, t):
        """Return ``{name: value}`` of the profile's parameters at sim time ``t``."""
        knots = self.knots(base)
        if t <= 0.0:
            # a step at t = 0 applies from t = 0 on
            last = 0
            while last + 1 < len(knots) and knots[last + 1][0] <= 0.0:
                last += 1
            return dict(knots[last][1])
        for (ta, va), (tb, vb) in zip(knots, knots[1:]):
            if ta < t <= tb and tb > ta:
                s = (t - ta) / (tb - ta)
                return {n: va[n] + s * (vb[n] - va[n]) for n in va}
        return dict(knots[-1][1])

    def plant_at(self, base, t):
        """Return ``base`` with the profile's values at ``t``."""
        return replace(base, **self.values_at(base, t))

    def plant_ahead(self, base, now, then):
        """
        Return ``base`` with the values at ``then``, or just before the first step after ``now``.

        What a tuner may plan for: ramps are followed ahead, a step (a load change) is not
        anticipated (it comes as a surprise, as an unplanned one would).
        """
        t = then
        start = 0.0
        for seg in self.segments:
            if seg.shape == 'step' and now < start < t:
                t = start
                break
            start += seg.duration
        return self.plant_at(base, t)

    def check(self, base=PlantParams()):
        """Return the problems of playing this profile on ``base`` (empty: it can be played)."""
        errors = []
        for i, (t, values) in enumerate(self.knots(base)):
            problems = validate_plant(replace(base, **values))
            if problems:
                errors.append(f'profile {self.name!r} at t = {t:g}: ' + '; '.join(problems))
                break
        return errors


def _number(value, where):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{where} must be a number, got {value!r}')
    if not math.isfinite(value):
        raise ValueError(f'{where} must be finite, got {value!r}')
    return float(value)


def _values(mapping, where, allowed):
    unknown = sorted(set(mapping) - set(allowed))
    if unknown:
        raise ValueError(f'{where}: unknown key(s) {", ".join(map(str, unknown))} (allowed: '
                         f'{", ".join(allowed)})')
    return tuple((n, _number(mapping[n], f'{where}: {n}')) for n in PROFILE_PARAMS
                 if n in mapping)


def parse_profile(data, name='profile', base=None):
    """
    Return the :class:`Profile` a YAML-loaded mapping describes; ``ValueError`` (one line) if not.

    ``base``: the plant it will be played on (its values are checked); None checks against the
    defaults.
    """
    if not isinstance(data, dict):
        raise ValueError(f'profile {name!r}: expected a mapping with "segments", got '
                         f'{type(data).__name__}')
    unknown = sorted(set(data) - {'name', 'description', 'start', 'segments'})
    if unknown:
        raise ValueError(f'profile {name!r}: unknown key(s) {", ".join(map(str, unknown))}')
    name = str(data.get('name', name))
    start = data.get('start') or {}
    if not isinstance(start, dict):
        raise ValueError(f'profile {name!r}: start must be a mapping of {PROFILE_PARAMS}')
    start = _values(start, f'profile {name!r} start', PROFILE_PARAMS)
    raw = data.get('segments')
    if not isinstance(raw, list) or not raw:
        raise ValueError(f'profile {name!r}: segments must be a non-empty list')
    if len(raw) > MAX_SEGMENTS:
        raise ValueError(f'profile {name!r}: {len(raw)} segments, at most {MAX_SEGMENTS}')
    segments = []
    for i, seg in enumerate(raw):
        where = f'profile {name!r} segment {i}'
        if not isinstance(seg, dict):
            raise ValueError(f'{where}: expected a mapping, got {seg!r}')
        if 'duration' not in seg:
            raise ValueError(f'{where}: duration is missing')
        duration = _number(seg['duration'], f'{where}: duration')
        if not duration > 0.0:
            raise ValueError(f'{where}: duration must be > 0, got {duration:g}')
        shape = seg.get('shape', 'ramp')
        if shape not in SHAPES:
            raise ValueError(f'{where}: shape must be one of {", ".join(SHAPES)}, got {shape!r}')
        targets = _values({k: v for k, v in seg.items() if k not in ('duration', 'shape')},
                          where, PROFILE_PARAMS + ('duration', 'shape'))
        segments.append(Segment(duration, targets, shape))
    profile = Profile(name, tuple(segments), start, str(data.get('description', '')))
    if profile.duration > MAX_DURATION:
        raise ValueError(f'profile {name!r}: lasts {profile.duration:g}, at most '
                         f'{MAX_DURATION:g}')
    errors = profile.check(base or PlantParams())
    if errors:
        raise ValueError(errors[0])
    return profile


def load_profile(name_or_path, base=None):
    """Load a preset (``run_up``, ``load_step``: ``config/profiles/<name>.yaml``) or a file."""
    text = str(name_or_path)
    path = Path(text)
    if not path.suffix and not path.exists():
        path = profile_dir() / f'{text}.yaml'
        if not path.is_file():
            names = sorted(p.stem for p in profile_dir().glob('*.yaml'))
            raise ValueError(f'unknown profile {text!r} (presets: {", ".join(names)}; or a '
                             'YAML file)')
    if not path.is_file():
        raise ValueError(f'no profile file {text!r}')
    if path.stat().st_size > MAX_FILE_BYTES:
        raise ValueError(f'profile file {text!r} is larger than {MAX_FILE_BYTES} bytes')
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f'profile file {text!r} is not valid YAML: '
                         f'{str(exc).splitlines()[0]}') from None
    return parse_profile(data, path.stem, base)


class ProfilePlayer:
    """
    The values of a profile per plant step, for the plant loop.

    :meth:`plant_for_step` returns the plant parameters to hold over step ``k`` (the
    profile's values at ``(k + 1/2) dt`` on ``base``), or None when they equal those of the
    step before (nothing to apply). :meth:`rebase` takes a new base plant (a parameter
    change of the fields the profile does not set).
    """

    def __init__(self, profile, base):
        self.profile = profile
        self.base = base
        self._knots = profile.knots(base)
        self._last = None
        self._segment = 0

    def rebase(self, base):
        """Play on ``base`` from now on (values the profile sets are the profile's)."""
        errors = self.profile.check(base)
        if errors:
            raise ValueError(errors[0])
        self.base = base
        self._knots = self.profile.knots(base)
        self._last = None

    def values_for_step(self, k):
        """Return ``{name: value}`` held over step ``k``."""
        t = (k + 0.5) * self.base.dt
        knots = self._knots
        # segment lookup from the last one (steps advance one at a time)
        i = self._segment if self._segment < len(knots) - 1 else 0
        if knots[i][0] > t:
            i = 0
        while i + 1 < len(knots) and knots[i + 1][0] < t:
            i += 1
        self._segment = i
        if i + 1 >= len(knots):
            return dict(knots[-1][1])
        (ta, va), (tb, vb) = knots[i], knots[i + 1]
        if tb <= ta:
            return dict(vb)
        s = (t - ta) / (tb - ta)
        return {n: va[n] + s * (vb[n] - va[n]) for n in va}

    def plant_for_step(self, k):
        """Return the plant for step ``k``, or None when it is that of the last call."""
        values = self.values_for_step(k)
        if values == self._last:
            return None
        self._last = values
        return replace(self.base, **values)

    def segment_index(self, t):
        """Return the index of the segment holding sim time ``t`` (-1 once past the end)."""
        end = 0.0
        for i, s in enumerate(self.profile.segments):
            end += s.duration
            if t < end:
                return i
        return -1
