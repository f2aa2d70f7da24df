"""
ROS-free numerics core: parameters, delay line, DDE integrator, analysis, sweeps.

The names below are imported on first use (PEP 562), so that ``gear_ros.core.params`` (and a
command line that only needs the parameter metadata) does not load numba and the kernels.
"""
import importlib

_EXPORTS = {
    'gear_ros.core.dde': ['DDEResult', 'DDEStepper', 'solve'],
    'gear_ros.core.history': ['capacity_for', 'DelayBuffer'],
    'gear_ros.core.params': ['check_fields', 'ControllerParams', 'ControllerTiming',
                             'field_info', 'NO_CONTROL', 'param', 'PlantParams', 'PlantTiming',
                             'static_equilibrium', 'validate_controller',
                             'validate_controller_timing', 'validate_plant', 'validate_timing',
                             'with_updates'],
    'gear_ros.core.scenarios': ['load_scenario', 'params_from_dict', 'preset',
                                'read_params_file', 'scenario_path', 'SCENARIOS'],
    'gear_ros.core.sweep': ['frequency_sweep', 'numeric_response', 'NumericResponse',
                            'steady_amplitude', 'steady_batch', 'SweepResult'],
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
SUBMODULES = ('dde', 'history', 'multiple_scales', 'params', 'scenarios', 'study_check',
              'sweep')

__all__ = sorted(_WHERE) + ['multiple_scales']


def __getattr__(name):
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name]), name)
    elif name in SUBMODULES:
        value = importlib.import_module(f'{__name__}.{name}')
    else:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
