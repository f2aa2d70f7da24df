"""Scenario presets: ROS params files in ``config/`` that the core reads without ROS."""
from dataclasses import fields
import os
from pathlib import Path
import sys

from gear_ros.core.params import (ControllerParams, PlantParams, validate_controller,
                                  validate_plant)
import yaml

SCENARIOS = ('baseline', 'none', 'optimal', 'poor', 'automotive', 'industrial', 'aerospace')
# Node-level parameters a params file may also hold (timing, not model).
NODE_KEYS = {'mode', 'rate_hz', 'command_timeout', 'publish_clock', 'lookahead', 'use_sim_time'}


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


def params_from_dict(values, source='parameters'):
    """Build validated ``(PlantParams, ControllerParams)`` from a flat name -> value dict."""
    plant_names = {f.name: f for f in fields(PlantParams)}
    ctrl_names = {f.name: f for f in fields(ControllerParams)}
    errors = []
    plant_kw, ctrl_kw = {}, {}
    for name, value in values.items():
        f = plant_names.get(name) or ctrl_names.get(name)
        if f is None:
            if name not in NODE_KEYS:
                errors.append(f'unknown parameter {name!r}')
            continue
        if isinstance(f.default, float) and (isinstance(value, bool)
                                             or not isinstance(value, float)):
            errors.append(f'{name} must be a floating-point value (write {value!r} as a float, '
                          f'e.g. 1.0), got {type(value).__name__}')
            continue
        (plant_kw if name in plant_names else ctrl_kw)[name] = value
    if errors:
        raise ValueError(f'{source}: ' + '; '.join(errors))
    plant = PlantParams(**plant_kw)
    ctrl = ControllerParams(**ctrl_kw)
    errors = validate_plant(plant) or validate_controller(ctrl, plant)
    if errors:
        raise ValueError(f'{source}: ' + '; '.join(errors))
    return plant, ctrl


def load_scenario(name_or_path):
    """Return ``(PlantParams, ControllerParams)`` of a preset name or params file."""
    path = scenario_path(name_or_path)
    return params_from_dict(read_params_file(path), source=str(path))
