"""RerunSink's stability chart and operating point, read back with Rerun's reader (no ROS)."""
from gear_ros.core import ControllerParams, load_scenario, PlantParams, with_updates
from gear_ros.core import stability as st
from gear_ros.io.rerun_sink import close_recording, open_recording, RerunSink
from gear_ros.loop.stability_monitor import InlineExecutor, StabilityMonitor
import numpy as np
import pytest
from test_rerun_sink import read_entity

NS = 1_000_000_000
WALL0 = 1_700_000_000_000_000_000


def diagnostics(plant, ctrl):
    """Return the controller's diagnostics values as text, as the bridge receives them."""
    monitor = StabilityMonitor(InlineExecutor(), samples=101)
    monitor.request(plant, ctrl)
    values = {'g1': ctrl.g1, 'g2': ctrl.g2, 'tau_d_T': ctrl.tau_d_T, 'tau_v_T': ctrl.tau_v_T,
              'enabled': ctrl.enabled, **monitor.report(plant, ctrl)}
    return {k: f'{v:.6g}' if isinstance(v, float) else str(v) for k, v in values.items()}


def test_chart_once_per_off_plane_setting_and_the_point_each_time(tmp_path):
    path = tmp_path / 'stab.rrd'
    rec = open_recording(save=path, recording_id='stab')
    plant, opt = load_scenario('optimal')
    sink = RerunSink(rec, plant, opt, stability_grid=21)
    poor = ControllerParams(g1=-0.2, g2=0.2, tau_d_T=0.05, tau_v_T=0.05)
    moved = ControllerParams(g1=0.5, g2=-0.2, tau_d_T=0.3, tau_v_T=0.5)   # same g2, tau_v
    for i, ctrl in enumerate((opt, moved, poor)):
        assert sink.set_operating_point(diagnostics(plant, ctrl), i * NS, WALL0 + i * NS)
    assert not sink.set_operating_point({'g1': 'nan', 'g2': '0', 'tau_d_T': '0',
                                         'tau_v_T': '0'}, 3 * NS)
    assert not sink.set_operating_point({'stability': 'pending'}, 3 * NS)
    close_recording(rec)
    sim, _, pos = read_entity(path, '/stability/operating_point', 'Points2D:positions')
    np.testing.assert_array_equal(sim, [0, NS, 2 * NS])
    for got, ctrl in zip(pos, (opt, moved, poor)):
        np.testing.assert_allclose(got, [[ctrl.g1, ctrl.tau_d_T]], rtol=1e-6)
    _, _, labels = read_entity(path, '/stability/operating_point', 'Points2D:labels')
    z = st.equilibrium_stability(plant, poor).spectrum.rightmost
    assert 'UNSTABLE' in labels[2][0] and f'{z.real:.4g}' in labels[2][0]
    assert 'stable' in labels[0][0]
    sim, _, charts = read_entity(path, '/stability/chart', 'Points2D:colors')
    np.testing.assert_array_equal(sim, [0, 2 * NS])        # 'moved' kept g2 and tau_v_T
    xs, ys = np.linspace(-1.0, 1.0, 21), np.linspace(0.0, 1.0, 21)
    for colors, ctrl in zip(charts, (opt, poor)):
        want = st.chart(plant, ctrl, 'g1', xs, 'tau_d_T', ys).n_unstable.ravel()
        got = np.array(colors, dtype=np.uint32)
        assert got.size == 21 * 21
        green = np.uint32((214 << 24) | (234 << 16) | (214 << 8) | 255)
        np.testing.assert_array_equal(got == green, want == 0)
    _, _, boundary = read_entity(path, '/stability/boundary', 'Points2D:positions')
    ch = st.chart(plant, opt, 'g1', xs, 'tau_d_T', ys)
    np.testing.assert_allclose(np.array(boundary[0]), ch.boundary, rtol=1e-6)


def test_bad_plane_is_refused():
    with pytest.raises(ValueError, match='stability_plane'):
        RerunSink(None, PlantParams(), stability_plane=('g1', 'g1'))


def test_the_chart_follows_the_model_the_controller_judged_with(tmp_path):
    # The controller follows the plant's load (f0) and says so in its diagnostics ('d1',
    # 'f0'): the chart is drawn for that model, not the sink's; an invalid one is ignored.
    path = tmp_path / 'model.rrd'
    rec = open_recording(save=path, recording_id='model')
    plant, opt = load_scenario('optimal')
    sink = RerunSink(rec, plant, opt, stability_grid=21)
    loaded = with_updates(plant, f0=0.6, d1=0.5)
    steps = [({}, plant), ({'d1': '0.5', 'f0': '0.6'}, loaded), ({'f0': 'nan'}, plant),
             ({'d1': '0.463', 'f0': '0.215'}, plant), ({'f0': '99'}, plant)]
    for i, (model, _) in enumerate(steps):
        assert sink.set_operating_point({**diagnostics(plant, opt), **model}, i * NS)
    close_recording(rec)
    sim, _, charts = read_entity(path, '/stability/chart', 'Points2D:colors')
    np.testing.assert_array_equal(sim, [0, NS, 2 * NS])      # the same setting, models change
    xs, ys = np.linspace(-1.0, 1.0, 21), np.linspace(0.0, 1.0, 21)
    green = np.uint32((214 << 24) | (234 << 16) | (214 << 8) | 255)
    wants = [st.chart(p, opt, 'g1', xs, 'tau_d_T', ys).n_unstable.ravel() == 0
             for p in (plant, loaded)]
    assert (wants[0] != wants[1]).sum() > 5                  # the model matters here
    for colors, want in zip(charts, wants + wants[:1]):
        np.testing.assert_array_equal(np.array(colors, dtype=np.uint32) == green, want)
    _, _, texts = read_entity(path, '/events', 'TextLog:text')
    assert any('d1=0.5' in t and 'f0=0.6' in t for (t,) in texts)
