"""The Rerun bridge places the real controller node's setting on the stability chart."""
import time

from gear_ros.core import ControllerParams, PlantParams
from gear_ros.core import stability as st
from gear_ros.io.rerun_sink import close_recording, open_recording
from gear_ros.nodes.controller import ControllerNode
from gear_ros.nodes.rerun_bridge import RerunBridgeNode
import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from test_rerun_sink import read_entity

pytestmark = pytest.mark.ros
POOR = {'g1': -0.2, 'g2': 0.2, 'tau_d_T': 0.05, 'tau_v_T': 0.05}


def test_operating_point_from_the_controller_diagnostics(ros_context, tmp_path):
    path = tmp_path / 'live.rrd'
    rec = open_recording(save=path, recording_id='live')
    bridge = RerunBridgeNode(rec, context=ros_context)
    bridge.sink.stability_grid = 21
    controller = ControllerNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in POOR.items()])
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (bridge, controller):
        executor.add_node(node)
    try:
        # Diagnostics about once a second; the first may say pending, the next ones the root.
        deadline = time.monotonic() + 120.0             # a guard against a hang only
        while bridge.sink.points < 3:
            assert time.monotonic() < deadline, 'no diagnostics reached the bridge'
            executor.spin_once(timeout_sec=0.1)
    finally:
        bridge.destroy_node()
        close_recording(rec)
        controller.destroy_node()
        executor.shutdown()
    _, _, pos = read_entity(path, '/stability/operating_point', 'Points2D:positions')
    assert len(pos) == 3
    for got in pos:
        np.testing.assert_allclose(got, [[POOR['g1'], POOR['tau_d_T']]], rtol=1e-6)
    _, _, labels = read_entity(path, '/stability/operating_point', 'Points2D:labels')
    z = st.equilibrium_stability(PlantParams(), ControllerParams(**POOR)).spectrum.rightmost
    assert f'UNSTABLE, root {z.real:.4g}{z.imag:+.4g}i' in labels[-1][0]
    sim, _, charts = read_entity(path, '/stability/chart', 'Points2D:positions')
    assert len(charts) == 1 and len(charts[0]) == 21 * 21       # logged once
