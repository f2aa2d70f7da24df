"""``gear-ros analyze`` shows the operating point a profile plays (the plant's diagnostics)."""
import json
import math

from gear_ros.cli import main as cli_main
from gear_ros.core.params import ControllerParams, PlantParams, PlantTiming
from gear_ros.io import bag_io
from gear_ros.loop.inprocess import InProcessLoop
from gear_ros.loop.profiles import parse_profile
import pytest

pytestmark = pytest.mark.ros            # diagnostics are written as rclpy messages
T0 = 1_700_000_000_000_000_000


def test_analyze_reports_the_recorded_operating_point(tmp_path, capsys):
    conversions = pytest.importorskip('gear_ros.nodes.conversions')
    profile = parse_profile({'name': 'ramp', 'start': {'sigma': -0.1}, 'segments': [
        {'duration': 10.0, 'sigma': 0.1}, {'duration': 10.0, 'f': 0.4, 'shape': 'step'}]})
    plant = PlantParams(dt=0.05)
    loop = InProcessLoop(plant, ControllerParams(),
                         PlantTiming(mode='lockstep', wait_for_subscribers=0), profile=profile)
    path = tmp_path / 'run.mcap'
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic('/gear/state', 'sensor_msgs/msg/JointState')
        w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        for _ in range(10):
            loop.run_lockstep(40)
            _, _, values = loop.plant.diagnostics()
            ns = round(loop.plant.k * plant.dt * 1e9)
            w.write('/diagnostics', conversions.diagnostics(
                ns, 'gear_plant: loop', conversions.OK, 'running', values), T0 + ns)
        ks, xs, _, _ = loop.trajectory()
        for k, x in zip(ks, xs):
            ns = round(k * plant.dt * 1e9)
            msg = {'header': {'stamp': {'sec': ns // 10**9, 'nanosec': ns % 10**9}},
                   'name': ['gear_mesh'], 'position': [float(x)], 'velocity': [0.0],
                   'effort': [0.0]}
            w.write('/gear/state', msg, T0 + ns)
    assert cli_main(['analyze', '--json', str(path)]) == 0
    points = json.loads(capsys.readouterr().out)['operating_points']
    assert len(points) == 10
    for p in points:
        assert p['sigma'] == pytest.approx(
            profile.values_at(plant, min(p['t'], 10.0) + 0.5 * plant.dt)['sigma'], abs=1e-5)
    assert points[0]['profile'] == 'ramp' and points[-1]['f'] == 0.4
    assert {0, 1} <= {p['profile_segment'] for p in points}
    assert cli_main(['analyze', str(path)]) == 0
    out = capsys.readouterr().out
    assert 'profile ramp' in out and 'profile segment 1' in out
    assert math.isfinite(points[-1]['kf'])
