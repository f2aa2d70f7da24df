"""Argument helpers shared by the ``gear-ros`` verbs."""
import argparse
from dataclasses import asdict, fields
import math
import sys

from gear_ros.cli import UsageError


def add_scenario_arguments(parser):
    """``--scenario NAME|FILE`` and repeatable ``--set name=value``."""
    parser.add_argument('--scenario', default='baseline',
                        help='preset name (baseline, none, optimal, poor, automotive, industrial,'
                             ' aerospace) or a ROS params .yaml file (default: baseline)')
    parser.add_argument('--set', dest='overrides', action='append', default=[],
                        metavar='NAME=VALUE',
                        help='override one plant or controller parameter (repeatable), e.g. '
                             'g1=0.2 tau_d_T=0.25 enabled=false')


def parse_value(text, default):
    """Parse ``text`` as the type of ``default`` (bool or float)."""
    if isinstance(default, bool):
        low = text.strip().lower()
        if low in ('true', '1', 'yes', 'on'):
            return True
        if low in ('false', '0', 'no', 'off'):
            return False
        raise ValueError(f'expected true or false, got {text!r}')
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f'expected a number, got {text!r}') from None
    if not math.isfinite(value):
        raise ValueError(f'expected a finite number, got {text!r}')
    return value


def resolve(args, extra=None):
    """Return validated ``(plant, ctrl)`` from ``--scenario``, ``--set`` and ``extra`` updates."""
    from gear_ros.core import (ControllerParams, load_scenario, PlantParams, validate_controller,
                               validate_plant, with_updates)
    try:
        plant, ctrl = load_scenario(args.scenario)
    except (ValueError, FileNotFoundError) as exc:
        raise UsageError(str(exc)) from None
    plant_defaults = {f.name: f.default for f in fields(PlantParams)}
    ctrl_defaults = {f.name: f.default for f in fields(ControllerParams)}
    plant_kw, ctrl_kw = {}, {}
    for item in list(args.overrides) + [f'{k}={v}' for k, v in (extra or {}).items()]:
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or not name:
            raise UsageError(f'--set expects NAME=VALUE, got {item!r}')
        if name in plant_defaults:
            target, default = plant_kw, plant_defaults[name]
        elif name in ctrl_defaults:
            target, default = ctrl_kw, ctrl_defaults[name]
        else:
            known = ', '.join(list(plant_defaults) + list(ctrl_defaults))
            raise UsageError(f'unknown parameter {name!r} (known: {known})')
        try:
            target[name] = parse_value(text, default)
        except ValueError as exc:
            raise UsageError(f'{name}: {exc}') from None
    plant = with_updates(plant, **plant_kw)
    ctrl = with_updates(ctrl, **ctrl_kw)
    errors = validate_plant(plant) or validate_controller(ctrl, plant)
    if errors:
        raise UsageError('; '.join(errors))
    return plant, ctrl


def params_dict(plant, ctrl):
    """JSON-ready parameters, with the derived natural and forcing periods."""
    return {'plant': asdict(plant), 'controller': asdict(ctrl),
            'derived': {'omega0': plant.omega0, 'T': plant.period, 'omega': plant.omega,
                        'forcing_period': plant.forcing_period, 'x_static': plant.static_x,
                        'tau_d': ctrl.tau_d(plant), 'tau_v': ctrl.tau_v(plant)}}


def positive_int(text):
    """Argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a whole number, got {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'expected at least 1, got {value}')
    return value


def progress(iterable, total=None, desc=None, enabled=None):
    """Wrap ``iterable`` in a tqdm bar on stderr when it is a terminal (or when asked)."""
    from tqdm import tqdm
    show = sys.stderr.isatty() if enabled is None else enabled
    return tqdm(iterable, total=total, desc=desc, disable=not show, leave=False)


def verb_args(module, **values):
    """
    Return the parsed arguments another verb ``module`` would get, with ``values`` set.

    Every option takes its default from the verb's own parser, so a verb run from another
    (``demo`` runs ``analyze``, ``figures``, ``claims``) never misses an option added later.
    """
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    defaults = {a.dest: a.default for a in parser._actions if a.dest != 'help'}
    unknown = sorted(set(values) - set(defaults))
    if unknown:
        raise ValueError(f'{module.NAME} has no option {", ".join(unknown)}')
    return argparse.Namespace(**{**defaults, **values})


def add_units_arguments(parser):
    """``--units`` and ``--face-width-mm MM``: show physical units beside the dimensionless."""
    parser.add_argument('--units', action='store_true',
                        help="also show physical units (um, ms, Hz, N) from the study's gear "
                             'data, 20 mm face width, steel (gear_ros.core.units)')
    parser.add_argument('--face-width-mm', type=float, metavar='MM',
                        help='face width for the physical scales (the study gives none; '
                             'implies --units)')


def units_from_args(args):
    """Return the ``GearUnits`` asked for by :func:`add_units_arguments`, or None."""
    from gear_ros.core.units import GearUnits
    try:
        return GearUnits.from_options(getattr(args, 'units', False),
                                      getattr(args, 'face_width_mm', None))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
