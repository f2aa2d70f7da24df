"""
The tuner node over DDS (private domain): lockstep plant + controller + tuner in one process.

Wiring only (the tuner's rules are tested without ROS in test_tuner.py): the tuner's live
decisions reach the controller through its parameter service, every setting sent is stable
with the margin, the state is published, and the apply policy switches at run time.
"""
import threading

from gear_ros.core import load_scenario, with_updates
from gear_ros.core.stability import equilibrium_stability
from gear_ros.loop.tuner import TUNED, with_setting
from gear_ros.nodes import conversions
from gear_ros.nodes.controller import ControllerNode
from gear_ros.nodes.plant import PlantNode
from gear_ros.nodes.qos import DIAGNOSTICS_QOS
from gear_ros.nodes.tuner import TunerNode
import pytest
from rcl_interfaces.msg import ParameterEvent
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_parameter_events
from support import wait_until

pytestmark = pytest.mark.ros
DT = 0.05


def test_tuner_node_sets_the_controller_through_its_service(ros_context):
    plant_p, ctrl_p = load_scenario('baseline')
    plant_p = with_updates(plant_p, dt=DT)
    common = {**vars(plant_p), **vars(ctrl_p)}
    params = [Parameter(k, value=v) for k, v in common.items()]
    tuner_params = [Parameter(k, value=v) for k, v in common.items() if k != 'enabled'] + [
        Parameter('window_periods', value=2), Parameter('settle_periods', value=1),
        Parameter('model_evals', value=15)]
    seen, events = [], []
    observer = rclpy.create_node('observer', context=ros_context)
    observer.create_subscription(
        ParameterEvent, '/parameter_events',
        lambda m: events.append({p.name for p in m.changed_parameters})
        if m.node.lstrip('/') == 'gear_controller' else None, qos_profile_parameter_events)
    observer.create_subscription(
        conversions.DIAGNOSTICS_MSG, '/diagnostics',
        lambda m: seen.extend(s for s in m.status if s.name == 'gear_tuner: tuning'),
        DIAGNOSTICS_QOS)
    ctrl = ControllerNode(context=ros_context, parameter_overrides=params)
    tuner = TunerNode(context=ros_context, parameter_overrides=tuner_params)
    plant = PlantNode(context=ros_context, parameter_overrides=params + [
        Parameter('mode', value='lockstep')])
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (observer, ctrl, tuner, plant):
        executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        assert wait_until(lambda: len(tuner.sent) >= 2, timeout=240.0)
        assert tuner.host.searches >= 1         # the model searches ran in the worker
        # each setting reached the controller as one change of all four (atomically)
        assert wait_until(lambda: len(events) >= 2)
        assert all(e == set(TUNED) for e in events if e & set(TUNED))
        assert wait_until(lambda: tuple(getattr(ctrl.loop.ctrl, n) for n in TUNED) in {
            d.setting for d in tuner.sent})
        assert all(ctrl.get_parameter(n).value in {d.setting[i] for d in tuner.sent}
                   for i, n in enumerate(TUNED))
        for d in tuner.sent:
            res = equilibrium_stability(plant_p, with_setting(ctrl_p, d.setting))
            assert res.stable and res.spectrum.abscissa <= -tuner.tuner.params.min_margin

        def last():
            return {kv.key: kv.value for kv in seen[-1].values} if seen else {}

        # the state after the settings went out (an earlier report may still say 0 trials)
        assert wait_until(lambda: int(last().get('trials', 0)) >= 1, timeout=10.0)
        assert last()['method'] == 'model'
        # switch to log only at run time: nothing more is sent
        (res,) = tuner.set_parameters([Parameter('apply', value='log')])
        assert res.successful and tuner.tuner.params.apply == 'log'
        applied, windows = tuner.tuner.stats['applied'], tuner.tuner.stats['windows']
        assert wait_until(lambda: tuner.tuner.stats['windows'] >= windows + 2, timeout=120.0)
        assert tuner.tuner.stats['applied'] == applied
        (bad,) = tuner.set_parameters([Parameter('method', value='pid')])
        assert not bad.successful and tuner.tuner.params.method == 'model'
        # the operating point follows the plant's parameter events (not its 1 Hz diagnostics)
        (res,) = plant.set_parameters([Parameter('sigma', value=0.05)])
        assert res.successful
        assert wait_until(lambda: tuner.plant.sigma == 0.05, timeout=30.0)
    finally:
        executor.shutdown(timeout_sec=2.0)
        thread.join(timeout=5.0)
        for node in (plant, tuner, ctrl, observer):
            node.destroy_node()


def test_tuner_node_plays_the_plant_profile_per_step(ros_context):
    """With ``profile``, the operating point of a sample is the profile's at its step."""
    plant_p, ctrl_p = load_scenario('baseline')
    params = [Parameter(k, value=v) for k, v in {**vars(plant_p), **vars(ctrl_p)}.items()
              if k != 'enabled'] + [Parameter('profile', value='run_up')]
    tuner = TunerNode(context=ros_context, parameter_overrides=params)
    try:
        dt = plant_p.dt
        for k in (0, 5000, 10000 + 7, 150000, 310001, 330000):
            t_mid = (k - 1 + 0.5) * dt          # the step that ended at the stamp k
            # run_up: -0.3 held for 100, ramped to +0.3 over 3000, then held
            expected = -0.3 + 0.6 * min(max(t_mid - 100.0, 0.0), 3000.0) / 3000.0
            assert tuner.plant_at(k).sigma == pytest.approx(expected, abs=1e-12)
            assert tuner.plant_at(k).f == plant_p.f
    finally:
        tuner.destroy_node()


def test_tuner_node_takes_the_chain_model_and_an_optimum_table(ros_context, tmp_path):
    """``model`` and ``optimum_table``: the worker's request names both; bad ones refuse."""
    from dataclasses import replace
    from gear_ros.loop import optimum_table as ot
    from gear_ros.loop.tuner import TunerParams
    plant_p, ctrl_p = load_scenario('baseline')
    params = [Parameter(k, value=v) for k, v in {**vars(plant_p), **vars(ctrl_p)}.items()
              if k != 'enabled']
    lo, hi = TunerParams().box()
    point = (0.0, plant_p.f0, plant_p.f, plant_p.kf)

    def table_file(name, plant, model):
        key = ot.table_key(plant, ctrl_p, TunerParams(), model)
        ot.OptimumTable(key, [point], [[(0.5 * (lo + hi), 0.2)]]).save(tmp_path / name)
        return str(tmp_path / name)

    good = table_file('lab.json', plant_p, 'lab')
    tuner = TunerNode(context=ros_context, parameter_overrides=params + [
        Parameter('model', value='lab'), Parameter('optimum_table', value=good)])
    try:
        assert tuner.tuner.model.spec == 'lab' and tuner.tuner.safety.chains is not None
        req = tuner.tuner.make_request(plant_p)
        assert req.model == 'lab' and req.table == good
    finally:
        tuner.destroy_node()
    for extra, message in (
            ([Parameter('optimum_table', value=good)], 'does not fit: model differs'),
            ([Parameter('optimum_table', value=table_file(
                'other.json', replace(plant_p, d1=0.3), 'ideal'))], 'built for another plant'),
            ([Parameter('optimum_table', value=str(tmp_path / 'none.json'))], 'none.json'),
            ([Parameter('model', value='rig9')], 'unknown chain preset')):
        with pytest.raises(ValueError, match=message) as err:
            TunerNode(context=ros_context, parameter_overrides=params + extra)
        assert '\n' not in str(err.value)
