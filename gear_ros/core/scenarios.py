"""
Scenario presets and ROS params files, read and written without ROS.

A preset holds only what differs from the parameter defaults (:data:`PRESETS`); the files in
``config/`` are generated from them (``make config``, checked by a test), so every file lists
every model and control parameter with its value.
A params file may also hold the nodes' loop settings (:class:`PlantTiming`,
:class:`ControllerTiming`, ``use_sim_time``): they are checked here as the nodes check them, so
a file that the nodes accept is accepted by every reader and the other way round.
"""
from dataclasses import fields
import os
from pathlib import Path
import sys

from gear_ros.core.params import (ControllerParams, ControllerTiming, PlantParams,
                                  PlantTiming, validate_controller, validate_controller_timing,
                                  validate_plant, validate_timing)
import yaml

# name: (description, values that differ from the defaults). Delays the study leaves unset in
# a preset keep the baseline value (T/9).
PRESETS = {
    'baseline': ('Study baseline (its parameter table): g1 = g2 = 0.1, tau_d = tau_v = T/9.', {}),
    'none': ('No control: g1 = g2 = 0 and the controller disabled (open loop).',
             {'g1': 0.0, 'g2': 0.0, 'enabled': False}),
    'optimal': ("Study's 'optimal' time-domain case: g1 = 0.2, g2 = -0.2, tau_d = T/4, "
                'tau_v = T/2.', {'g1': 0.2, 'g2': -0.2, 'tau_d_T': 0.25, 'tau_v_T': 0.5}),
    'poor': ("Study's 'poor' case (claimed to diverge): g1 = -0.2, g2 = 0.2, "
             'tau_d = tau_v = T/20.', {'g1': -0.2, 'g2': 0.2, 'tau_d_T': 0.05, 'tau_v_T': 0.05}),
    'automotive': ('Applications table, automotive gearboxes: g1 = 0.2, g2 = -0.1, tau_d = T/4 '
                   '(tau_v keeps T/9).', {'g1': 0.2, 'g2': -0.1, 'tau_d_T': 0.25}),
    'industrial': ('Applications table, industrial machinery: g1 = 0.15, g2 = -0.15, '
                   'tau_v = T/2 (tau_d keeps T/9).', {'g1': 0.15, 'g2': -0.15, 'tau_v_T': 0.5}),
    'aerospace': ('Applications table, aerospace actuators: g1 = 0.25, g2 = -0.2, tau_d = T/3, '
                  'tau_v = 3T/4.', {'g1': 0.25, 'g2': -0.2, 'tau_d_T': 1.0 / 3.0,
                                    'tau_v_T': 0.75}),
}
SCENARIOS = tuple(PRESETS)
MODEL_GROUPS = (PlantParams, ControllerParams)
LOOP_GROUPS = (PlantTiming, ControllerTiming)
# Loop-level parameters a params file may also hold (timing, not model).
NODE_KEYS = frozenset([f.name for g in LOOP_GROUPS for f in fields(g)] + ['use_sim_time'])


def config_dir():
    """Return the scenario directory: the source tree's ``config/`` or an install's share."""
    candidates = [Path(__file__).resolve().parents[2] / 'config']
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]
    candidates += [Path(p) / 'share' / 'gear_ros' / 'config' for p in prefixes if p]
    for c in candidates:
        if (c / 'baseline.yaml').is_file():
            return c
    raise FileNotFoundError('no gear_ros config directory found (looked in '
                            + ', '.join(str(c) for c in candidates) + ')')


def scenario_path(name_or_path):
    """Resolve a scenario name or a ``.yaml`` path."""
    text = str(name_or_path)
    if text.endswith(('.yaml', '.yml')) or os.sep in text:
        path = Path(text)
    else:
        if text not in SCENARIOS and not (config_dir() / f'{text}.yaml').is_file():
            raise ValueError(f'unknown scenario {text!r} (known: {", ".join(SCENARIOS)})')
        path = config_dir() / f'{text}.yaml'
    if not path.is_file():
        raise ValueError(f'scenario file {path} does not exist')
    return path


def read_params_file(path):
    """Return the merged ``ros__parameters`` of every node entry of a ROS params file."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f'{path}: not valid YAML ({exc.__class__.__name__})') from None
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping of node names to ros__parameters')
    merged = {}
    for node, entry in data.items():
        if not isinstance(entry, dict) or not isinstance(entry.get('ros__parameters'), dict):
            raise ValueError(f'{path}: entry {node!r} has no ros__parameters mapping')
        merged.update(entry['ros__parameters'])
    return merged


def _split(values, source):
    """Sort a flat name -> value dict into ``{dataclass: kwargs}``; raise on bad names/types."""
    owner = {f.name: (g, f) for g in MODEL_GROUPS + LOOP_GROUPS for f in fields(g)}
    errors, groups = [], {g: {} for g in MODEL_GROUPS + LOOP_GROUPS}
    for name, value in values.items():
        if name == 'use_sim_time':
            if not isinstance(value, bool):
                errors.append(f'use_sim_time must be true or false, got {value!r}')
            continue
        if name not in owner:
            errors.append(f'unknown parameter {name!r}')
            continue
        group, f = owner[name]
        if isinstance(f.default, float) and (isinstance(value, bool)
                                             or not isinstance(value, float)):
            errors.append(f'{name} must be a floating-point value (write {value!r} as a float, '
                          f'e.g. 1.0), got {type(value).__name__}')
            continue
        groups[group][name] = value
    if errors:
        raise ValueError(f'{source}: ' + '; '.join(errors))
    return groups


def params_from_dict(values, source='parameters', with_timing=False):
    """
    Build validated ``(PlantParams, ControllerParams)`` from a flat name -> value dict.

    Loop settings in ``values`` are validated as the nodes validate them; ``with_timing=True``
    returns ``(plant, ctrl, PlantTiming, ControllerTiming)``. Raises ``ValueError`` naming
    ``source`` and every problem.
    """
    groups = _split(values, source)
    try:
        built = {g: g(**kw) for g, kw in groups.items()}
    except TypeError as exc:                      # not reachable through _split; be explicit
        raise ValueError(f'{source}: {exc}') from None
    plant, ctrl = built[PlantParams], built[ControllerParams]
    timing, loop = built[PlantTiming], built[ControllerTiming]
    errors = validate_plant(plant) or validate_controller(ctrl, plant)
    errors = errors or validate_timing(timing) + validate_controller_timing(loop, plant, ctrl)
    if errors:
        raise ValueError(f'{source}: ' + '; '.join(errors))
    return (plant, ctrl, timing, loop) if with_timing else (plant, ctrl)


def preset(name):
    """Return ``(PlantParams, ControllerParams)`` of preset ``name`` (from :data:`PRESETS`)."""
    if name not in PRESETS:
        raise ValueError(f'unknown scenario {name!r} (known: {", ".join(SCENARIOS)})')
    return params_from_dict(PRESETS[name][1], source=f'preset {name}')


def _yaml_value(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return repr(float(value))


def params_file_text(name):
    """Return the ``config/<name>.yaml`` text of preset ``name``: every model parameter."""
    description, _ = PRESETS[name]
    plant, ctrl = preset(name)
    lines = [f'# Scenario "{name}": {description}',
             '# Time is dimensionless; delays in natural periods T = 2 pi / sqrt(d1).',
             f'# Load with: --ros-args --params-file config/{name}.yaml (both nodes read it).',
             '# Generated from gear_ros/core/scenarios.py by `make config`: edit presets there.',
             '/**:', '  ros__parameters:']
    for params in (plant, ctrl):
        lines.append(f'    # {type(params).__name__}')
        lines += [f'    {f.name}: {_yaml_value(getattr(params, f.name))}' for f in fields(params)]
    return '\n'.join(lines) + '\n'


def write_params_files(directory):
    """Write every preset's params file into ``directory``; return the paths written."""
    out = []
    for name in SCENARIOS:
        path = Path(directory) / f'{name}.yaml'
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(params_file_text(name))
        out.append(path)
    return out


def load_scenario(name_or_path):
    """Return ``(PlantParams, ControllerParams)`` of a preset name or params file."""
    path = scenario_path(name_or_path)
    return params_from_dict(read_params_file(path), source=str(path))
