"""Parameter maps: grid to parameters, Zarr store and resume, CLI (no Dask here)."""
import json

from gear_ros.cli import main
from gear_ros.core import frequency_sweep, load_scenario, steady_batch, with_updates
from gear_ros.core import maps
import numpy as np
import pytest

SHORT = {'min_periods': 20, 'max_periods': 40, 'stall': 0}


def _spec(axes, task_points=2, **kw):
    plant, ctrl = load_scenario('baseline')
    return maps.MapSpec.build(plant, ctrl, axes, task_points=task_points, **{**SHORT, **kw})


def test_parse_axis():
    name, values = maps.parse_axis('g1=-0.4:0.4:5')
    assert name == 'g1' and np.array_equal(values, np.linspace(-0.4, 0.4, 5))
    assert maps.parse_axis('tau_d_T=0.1,0.25')[1].tolist() == [0.1, 0.25]
    for bad in ('g1', 'g1=', 'g1=1:0:5', 'g1=0:1', 'g1=0:1:x', 'g1=a,b', 'g1=0:1:0'):
        with pytest.raises(ValueError):
            maps.parse_axis(bad)


def test_spec_checks_axes_size_and_values():
    with pytest.raises(ValueError, match='10\\^7'):
        _spec([('g1', np.linspace(-0.1, 0.1, 4000)), ('g2', np.linspace(-0.1, 0.1, 4000))])
    with pytest.raises(ValueError, match='distinct'):
        _spec([('g1', [0.0]), ('g1', [0.1])])
    with pytest.raises(ValueError, match='cannot vary'):
        _spec([('dt', [0.01])])
    with pytest.raises(ValueError, match='outside'):
        _spec([('g1', [0.0, 9.0])])
    spec = _spec([('g1', np.linspace(0, 0.2, 5)), ('sigma', [0.0, 0.1, 0.2])], task_points=2)
    assert spec.chunks == (2, 3) and spec.task_grid == (3, 1)
    assert maps.MapSpec.from_json(spec.to_json()) == spec


def test_tasks_compute_each_grid_point_with_its_parameters():
    plant, ctrl = load_scenario('baseline')
    g1, td = np.array([-0.2, 0.1, 0.3]), np.array([0.1, 0.3])
    spec = _spec([('g1', g1), ('tau_d_T', td)], task_points=3)
    got = {}
    for task in spec.tasks():
        res = maps.compute_task(spec, task)
        for name, arr in res.items():
            got.setdefault(name, np.full(spec.shape, np.nan))[spec.slices(task)] = arr
    cases = [(plant, with_updates(ctrl, g1=a, tau_d_T=b)) for a in g1 for b in td]
    ref = steady_batch(cases, **SHORT)
    settled = ref['converged']
    assert settled.any() and not settled.all()
    assert np.array_equal(got['amplitude_last'].ravel(), ref['amplitude'])
    # A point that did not settle has no steady amplitude (NaN), only its last one.
    assert np.array_equal(got['amplitude'].ravel(), np.where(settled, ref['amplitude'], np.nan),
                          equal_nan=True)
    assert np.array_equal(got['periods'].ravel(), ref['periods'])
    off = steady_batch([(plant, with_updates(ctrl, enabled=False))], **SHORT)['amplitude'][0]
    assert np.array_equal(got['reduction'].ravel(),
                          np.where(settled, 1.0 - ref['amplitude'] / off, np.nan), equal_nan=True)
    assert np.array_equal(got['response_class'].ravel(), np.where(settled, 0, 1))


def test_sigma_axis_is_a_continuation_sweep_per_point():
    plant, ctrl = load_scenario('baseline')
    sigma, g2 = np.array([-0.1, 0.0, 0.1]), np.array([-0.2, 0.1])
    spec = _spec([('sigma', sigma), ('g2', g2)], task_points=1, direction='down')
    assert spec.chunks == (3, 1)
    for task in spec.tasks():
        res = maps.compute_task(spec, task)
        j = task[1]
        # The map's kernels measure the settle window (frequency_sweep's window_half_p2p).
        ref = frequency_sweep(plant, with_updates(ctrl, g2=float(g2[j])), sigma, 'down',
                              classify=False, **SHORT)
        assert np.array_equal(res['amplitude_last'][:, 0], ref.window_half_p2p)
        assert np.array_equal(res['amplitude'][:, 0],
                              np.where(ref.converged, ref.window_half_p2p, np.nan),
                              equal_nan=True)
        off = frequency_sweep(plant, with_updates(ctrl, enabled=False), sigma, 'down',
                              classify=False, **SHORT)
        assert np.array_equal(res['amplitude_ref'][:, 0],
                              np.where(off.converged, off.window_half_p2p, np.nan),
                              equal_nan=True)


def test_interrupted_map_resumes_from_the_done_mask(tmp_path):
    spec = _spec([('g1', np.linspace(-0.2, 0.3, 4)), ('tau_d_T', [0.1, 0.3])], task_points=2)
    seen = []

    def stop_after_two(task, done, total):
        seen.append(task)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        maps.run_map(spec, tmp_path / 'a.zarr', workers=1, on_task=stop_after_two)
    store = maps.MapStore(tmp_path / 'a.zarr', spec)
    missing = store.missing()
    assert store.done_mask().sum() == 2 and len(missing) == 2
    again = []
    maps.run_map(spec, tmp_path / 'a.zarr', workers=1,
                 on_task=lambda task, done, total: again.append((task, done, total)))
    assert [t for t, _, _ in again] == missing                 # only the missing tasks
    assert sorted(seen + [t for t, _, _ in again]) == spec.tasks()
    assert again[-1][1:] == (4, 4)
    fresh = maps.run_map(spec, tmp_path / 'b.zarr', workers=1).read()
    resumed = maps.MapStore(tmp_path / 'a.zarr', spec).read()
    for name in maps.QUANTITIES:
        assert np.array_equal(resumed[name], fresh[name], equal_nan=True), name
    for task in spec.tasks():                                  # the store holds every task
        direct = maps.compute_task(spec, task)
        for name in maps.QUANTITIES:
            assert np.array_equal(resumed[name][spec.slices(task)], direct[name],
                                  equal_nan=True), name
    calls = []
    maps.run_map(spec, tmp_path / 'a.zarr', workers=1, on_task=lambda *a: calls.append(a))
    assert calls == []                                         # complete: nothing to do


def test_a_store_of_another_map_is_refused(tmp_path):
    spec = _spec([('g1', [0.0, 0.1])])
    maps.MapStore(tmp_path / 'm.zarr', spec)
    other = _spec([('g1', [0.0, 0.2])])
    with pytest.raises(maps.MapMismatch, match='differs in: axes'):
        maps.MapStore(tmp_path / 'm.zarr', other)


def test_local_processes_give_the_in_process_result(tmp_path):
    spec = _spec([('g1', np.linspace(-0.2, 0.3, 3)), ('sigma', [0.0, 0.05])], task_points=1)
    one = maps.run_map(spec, tmp_path / 'one.zarr', workers=1).read()
    two = maps.run_map(spec, tmp_path / 'two.zarr', workers=2).read()
    for name in maps.QUANTITIES:
        assert np.array_equal(one[name], two[name], equal_nan=True), name


def _cli(*argv):
    try:
        return main(['map', *argv])
    except SystemExit as exc:
        return exc.code


def test_cli_writes_store_plot_and_summary(tmp_path, capsys):
    out = tmp_path / 'run'
    argv = ['--vary', 'g1=-0.2:0.2:3', '--vary', 'tau_d_T=0.1:0.3:2', '--out', str(out),
            '--max-periods', '40', '--task-points', '2', '--workers', '1']
    assert _cli(*argv) == 0
    info = json.loads((out / 'summary.json').read_text())
    assert info['shape'] == [3, 2] and info['tasks_done'] == info['tasks'] == 3
    assert info['plot_quantity'] == 'reduction'
    assert (out / 'map.png').stat().st_size > 1000 and (out / 'map.zarr').is_dir()
    assert '0 of 3 tasks' not in capsys.readouterr().out
    assert _cli(*argv) == 0                                    # complete: nothing recomputed
    assert json.loads((out / 'summary.json').read_text())['tasks_computed_now'] == 0
    assert '0 of 3 tasks' in capsys.readouterr().out
    assert _cli(*argv[:-6], '--max-periods', '50', '--workers', '1') == 2
    assert 'holds a different map' in capsys.readouterr().err


@pytest.mark.parametrize('argv, message', [
    ([], 'at least one --vary'),
    (['--vary', 'g1=0:1'], 'START:STOP:COUNT'),
    (['--vary', 'nope=0:1:3'], 'cannot vary'),
    (['--vary', 'g1=-0.1:0.1:4000', '--vary', 'g2=-0.1:0.1:4000'], '10^7'),
    (['--vary', 'g1=0:0.1:2', '--scheduler', 'local:x'], 'local:N'),
    (['--vary', 'g1=0:0.1:2', '--scheduler', 'udp://h'], 'tcp://HOST:PORT'),
])
def test_cli_bad_input_is_a_one_line_error(tmp_path, capsys, argv, message):
    assert _cli(*argv, '--out', str(tmp_path / 'x')) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_rightmost_root_is_the_equilibrium_spectrum_of_each_point():
    from gear_ros.core.stability import equilibrium_stability
    plant, ctrl = load_scenario('baseline')
    g1, td = np.array([-0.3, 0.2]), np.array([0.0, 0.4])
    spec = _spec([('g1', g1), ('tau_d_T', td), ('sigma', [0.0, 0.1])], task_points=4,
                 extras=('rightmost_root',))
    res = maps.compute_task(spec, (0, 0, 0))
    assert res['rightmost_root'].shape == (2, 2, 2)
    for i, a in enumerate(g1):
        for j, b in enumerate(td):
            exact = equilibrium_stability(plant, with_updates(ctrl, g1=a, tau_d_T=b))
            assert res['rightmost_root'][i, j, 0] == pytest.approx(exact.spectrum.abscissa,
                                                                   abs=1e-9)
            assert res['rightmost_root'][i, j, 1] == res['rightmost_root'][i, j, 0]
    assert (res['rightmost_root'] > 0).any() and (res['rightmost_root'] < 0).any()


def test_max_multiplier_of_a_linear_plant_is_exp_of_the_rightmost_root():
    # d2 = kf = 0: the variational equation is the equilibrium's linearisation, so the
    # Floquet multipliers are exp(lambda Tf) of its characteristic roots.
    plant, ctrl = load_scenario('baseline')
    plant = with_updates(plant, d2=0.0, kf=0.0)
    spec = maps.MapSpec.build(plant, ctrl, [('g1', [-0.05, 0.1, 0.25])], task_points=3,
                              extras=('rightmost_root', 'max_multiplier'))
    res = maps.compute_task(spec, (0,))
    assert res['converged'].all()
    expected = np.exp(res['rightmost_root'] * plant.forcing_period)
    assert np.allclose(res['max_multiplier'], expected, rtol=1e-5)
    assert np.all(res['max_multiplier'] < 1.0)


def test_cli_extra_quantities_and_the_stability_boundary(tmp_path, capsys):
    out = tmp_path / 'roots'
    argv = ['--vary', 'g1=-0.4:0.4:4', '--vary', 'tau_d_T=0.1:0.6:3', '--out', str(out),
            '--max-periods', '60', '--workers', '1', '--quantities', 'rightmost_root',
            '--plot-quantity', 'rightmost_root']
    assert _cli(*argv) == 0
    info = json.loads((out / 'summary.json').read_text())
    assert info['rightmost_root']['min'] < 0.0 < info['rightmost_root']['max']
    assert (out / 'map.png').stat().st_size > 1000
    capsys.readouterr()
    assert _cli('--vary', 'g1=0:0.1:2', '--out', str(tmp_path / 'y'), '--quantities',
                'roots') == 2
    assert 'extra quantities' in capsys.readouterr().err
    assert _cli('--vary', 'g1=0:0.1:2', '--out', str(tmp_path / 'z'), '--plot-quantity',
                'max_multiplier') == 2
    assert 'add it to --quantities' in capsys.readouterr().err


def test_stalled_points_are_class_3_without_a_steady_amplitude():
    spec = _spec([('g1', [-0.4, 0.0]), ('tau_d_T', [0.5])], task_points=2, max_periods=200,
                 stall=30)
    res = maps.compute_task(spec, (0, 0))
    assert res['response_class'].ravel().tolist() == [3, 0]
    assert np.isnan(res['amplitude'][0, 0]) and np.isnan(res['reduction'][0, 0])
    assert np.isfinite(res['amplitude_last'][0, 0]) and res['periods'][0, 0] < 200
    assert res['amplitude'][1, 0] == res['amplitude_last'][1, 0]
