"""ROS-free numerics core: parameters, delay line, DDE integrator, analysis, sweeps."""
from gear_ros.core import multiple_scales
from gear_ros.core.dde import DDEResult, DDEStepper, solve
from gear_ros.core.history import capacity_for, DelayBuffer
from gear_ros.core.params import (ControllerParams, field_info, NO_CONTROL, PlantParams,
                                  static_equilibrium, validate_controller, validate_plant,
                                  with_updates)
from gear_ros.core.scenarios import (load_scenario, params_from_dict, read_params_file,
                                     scenario_path, SCENARIOS)
from gear_ros.core.sweep import frequency_sweep, steady_amplitude, steady_batch, SweepResult

__all__ = [
    'ControllerParams', 'DDEResult', 'DDEStepper', 'DelayBuffer', 'NO_CONTROL', 'PlantParams',
    'SCENARIOS', 'SweepResult', 'capacity_for', 'field_info', 'frequency_sweep',
    'load_scenario', 'multiple_scales', 'params_from_dict', 'read_params_file', 'scenario_path',
    'solve', 'static_equilibrium', 'steady_amplitude', 'steady_batch', 'validate_controller',
    'validate_plant', 'with_updates',
]
