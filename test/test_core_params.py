"""Parameter validation in words, and the scenario presets / params files."""
from dataclasses import fields
import math
import re

from gear_ros.core import (ControllerParams, field_info, load_scenario, params_from_dict,
                           PlantParams, read_params_file, scenario_path, SCENARIOS,
                           static_equilibrium, validate_controller, validate_plant, with_updates)
import pytest

PLANT = PlantParams()


def _validate(params):
    if isinstance(params, PlantParams):
        return validate_plant(params)
    return validate_controller(params, PLANT)


def _bad_values(f):
    """Invalid values for a field with their expected wording."""
    if isinstance(f.default, bool):
        return [(1, 'true or false'), ('yes', 'true or false'), (None, 'true or false')]
    lo, hi = f.metadata['bounds']
    span = hi - lo
    return [(math.nan, 'finite'), (math.inf, 'finite'), (-math.inf, 'finite'),
            (lo - 0.01 * span, 'outside'), (hi + 0.01 * span, 'outside'),
            ('0.1', 'number'), (None, 'number'), (True, 'number'), ([0.1], 'number')]


@pytest.mark.parametrize('cls', [PlantParams, ControllerParams])
def test_defaults_are_valid_and_fields_carry_metadata(cls):
    assert _validate(cls()) == []
    for name, info in field_info(cls).items():
        assert info['doc'] and isinstance(info['read_only'], bool), name
        # Numbers carry a unit ('1': dimensionless); a flag has none (no "[1]" on enabled).
        assert bool(info['unit']) == (info['type'] in (int, float)), name
        if info['type'] is float:
            lo, hi = info['bounds']
            assert lo <= info['default'] <= hi, name


@pytest.mark.parametrize('cls', [PlantParams, ControllerParams])
def test_every_invalid_value_is_reported_in_words(cls):
    for f in fields(cls):
        for value, words in _bad_values(f):
            errors = _validate(cls(**{f.name: value}))
            assert len(errors) == 1, (f.name, value, errors)
            assert f.name in errors[0] and words in errors[0], (f.name, value, errors)
            assert '\n' not in errors[0]


def test_several_problems_are_all_reported():
    errors = validate_plant(PlantParams(eta=-1.0, kf=math.nan, dt='fast'))
    assert len(errors) == 3
    assert [e.split()[0].split('=')[0] for e in errors] == ['eta', 'kf', 'dt']


def test_bounds_are_inclusive():
    for cls in (PlantParams, ControllerParams):
        for f in fields(cls):
            if isinstance(f.default, float):
                for edge in f.metadata['bounds']:
                    plant = PlantParams(**{f.name: edge}) if cls is PlantParams else PLANT
                    ctrl = ControllerParams(**{f.name: edge}) if cls is ControllerParams else (
                        ControllerParams())
                    errors = validate_plant(plant) if cls is PlantParams else [
                        e for e in validate_controller(ctrl, plant) if 'outside' in e]
                    assert not [e for e in errors if 'outside' in e], (f.name, edge, errors)


def test_cross_field_rules():
    # Forcing frequency not positive.
    errors = validate_plant(PlantParams(d1=0.09, sigma=-0.4))
    assert len(errors) == 1 and 'sigma' in errors[0] and '<= 0' in errors[0]
    # A step coarser than T/20 (T = 2 pi / sqrt(10) = 1.99).
    errors = validate_plant(PlantParams(d1=10.0, dt=0.1))
    assert len(errors) == 1 and 'dt=0.1' in errors[0] and 'T/20' in errors[0]
    # Delays beyond the history, delays shorter than one step.
    ctrl = ControllerParams(tau_d_T=1.5, tau_v_T=0.0005, max_delay_T=1.0)
    errors = validate_controller(ctrl, PLANT)
    assert len(errors) == 2
    assert 'tau_d_T=1.5' in errors[0] and 'max_delay_T=1' in errors[0]
    assert 'tau_v_T=0.0005' in errors[1] and 'shorter than one step' in errors[1]
    # The same delay is fine with a finer step, and 0 means no delay.
    assert validate_controller(with_updates(ctrl, tau_d_T=1.0),
                               with_updates(PLANT, dt=0.001)) == []
    assert validate_controller(ControllerParams(tau_d_T=0.0, tau_v_T=0.0), PLANT) == []


def test_with_updates_rejects_unknown_names():
    assert with_updates(PLANT, eta=0.2).eta == 0.2
    with pytest.raises(ValueError, match='unknown parameter.*zeta'):
        with_updates(PLANT, zeta=0.1)


def test_static_equilibrium_solves_the_cubic():
    for d1, d2, f0 in [(0.463, 0.01604, 0.215), (0.463, 0.0, 0.215), (1.0, -0.05, -0.8)]:
        x = static_equilibrium(d1, d2, f0)
        assert d1 * x + d2 * x ** 3 == pytest.approx(f0, abs=1e-12)
    x = PLANT.static_x                            # hardening: just below f0 / d1 = 0.4644
    assert PLANT.d1 * x + PLANT.d2 * x ** 3 == pytest.approx(PLANT.f0, abs=1e-12)
    assert 0.45 < x < PLANT.f0 / PLANT.d1


def test_all_presets_load_as_the_study_states():
    T = 2 * math.pi / math.sqrt(0.463)
    expected = {
        'baseline': (0.1, 0.1, T / 9, T / 9, True), 'none': (0.0, 0.0, T / 9, T / 9, False),
        'optimal': (0.2, -0.2, T / 4, T / 2, True), 'poor': (-0.2, 0.2, T / 20, T / 20, True),
        'automotive': (0.2, -0.1, T / 4, T / 9, True),
        'industrial': (0.15, -0.15, T / 9, T / 2, True),
        'aerospace': (0.25, -0.2, T / 3, 3 * T / 4, True)}
    assert set(SCENARIOS) == set(expected)
    for name in SCENARIOS:
        plant, ctrl = load_scenario(name)
        assert plant == PLANT, name
        g1, g2, tau_d, tau_v, enabled = expected[name]
        assert (ctrl.g1, ctrl.g2, ctrl.enabled) == (g1, g2, enabled), name
        assert ctrl.tau_d(plant) == pytest.approx(tau_d, rel=1e-12), name
        assert ctrl.tau_v(plant) == pytest.approx(tau_v, rel=1e-12), name
        assert load_scenario(scenario_path(name)) == (plant, ctrl)


def _write(tmp_path, text, name='s.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


def _one_line_error(path):
    with pytest.raises(ValueError) as info:
        load_scenario(str(path))
    message = str(info.value)
    assert '\n' not in message and str(path) in message
    return message


def test_bad_files_give_one_line_value_errors(tmp_path):
    good = '/**:\n  ros__parameters:\n    g1: 0.2\n'
    assert load_scenario(str(_write(tmp_path, good)))[1].g1 == 0.2
    cases = {
        'bad_yaml': ('/**:\n  ros__parameters: [g1: 0.2\n', 'not valid YAML'),
        'not_mapping': ('- 1\n- 2\n', 'mapping'),
        'no_ros_params': ('/**:\n  params:\n    g1: 0.2\n', 'ros__parameters'),
        'unknown_key': ('/**:\n  ros__parameters:\n    g3: 0.2\n', "unknown parameter 'g3'"),
        'integer': ('/**:\n  ros__parameters:\n    eta: 1\n', 'eta must be a floating-point'),
        'bool_for_float': ('/**:\n  ros__parameters:\n    eta: true\n', 'eta must be a floating'),
        'out_of_range': ('/**:\n  ros__parameters:\n    kf: 1.5\n', 'kf=1.5 is outside'),
        'cross_field': ('/**:\n  ros__parameters:\n    tau_v_T: 2.0\n', 'max_delay_T'),
        'bool_field': ('/**:\n  ros__parameters:\n    enabled: 1\n', 'true or false'),
    }
    for key, (text, words) in cases.items():
        message = _one_line_error(_write(tmp_path, text, f'{key}.yaml'))
        assert words in message, (key, message)


def test_node_keys_are_allowed_and_unknown_scenarios_are_rejected(tmp_path):
    text = '/gear_plant:\n  ros__parameters:\n    rate_hz: 500.0\n    eta: 0.2\n'
    plant, _ = load_scenario(str(_write(tmp_path, text)))
    assert plant.eta == 0.2
    with pytest.raises(ValueError, match='unknown scenario'):
        scenario_path('luxury')
    with pytest.raises(ValueError, match='does not exist'):
        scenario_path(str(tmp_path / 'missing.yaml'))
    with pytest.raises(ValueError, match='unknown parameter'):
        params_from_dict({'zeta': 0.1})
    merged = read_params_file(_write(tmp_path, '/a:\n  ros__parameters:\n    g1: 0.3\n'
                                     '/b:\n  ros__parameters:\n    eta: 0.3\n', 'two.yaml'))
    assert merged == {'g1': 0.3, 'eta': 0.3}


def test_shipped_params_files_are_the_generated_ones(tmp_path):
    from gear_ros.core.scenarios import config_dir, SCENARIOS, write_params_files
    write_params_files(tmp_path)
    for name in SCENARIOS:
        assert (config_dir() / f'{name}.yaml').read_text() == (
            tmp_path / f'{name}.yaml').read_text(), f'config/{name}.yaml: run `make config`'


def test_presets_hold_only_what_differs_from_the_defaults():
    from gear_ros.core.scenarios import PRESETS
    defaults = {f.name: f.default for cls in (PlantParams, ControllerParams)
                for f in fields(cls)}
    for name, (_, values) in PRESETS.items():
        assert all(values[k] != defaults[k] for k in values), name


def test_a_params_file_with_loop_settings_is_accepted_like_the_nodes_do(tmp_path):
    good = {'g1': 0.2, 'max_lag': 0.05, 'wait_for_subscribers': 3, 'wait_for_controller': 2.0,
            'mode': 'lockstep', 'rate_hz': 500.0, 'lookahead': 0.1, 'use_sim_time': False}
    plant, ctrl, timing, loop = params_from_dict(good, with_timing=True)
    assert ctrl.g1 == 0.2 and timing.max_lag == 0.05 and timing.mode == 'lockstep'
    assert loop.lookahead == 0.1
    for bad, why in [({'max_lag': 0.0001}, 'max_lag=0.0001 must be >= 0.001'),
                     ({'mode': 'turbo'}, "mode='turbo' is not one of"),
                     ({'rate_hz': 500}, 'must be a floating-point value'),
                     ({'lookahead': 50.0}, 'exceeds min(tau_d, tau_v)'),
                     ({'wait_for_subscribers': -1}, 'is outside [0, 1000]'),
                     ({'use_sim_time': 1}, 'use_sim_time must be true or false')]:
        with pytest.raises(ValueError, match=re.escape(why)):
            params_from_dict(bad)
