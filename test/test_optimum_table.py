"""
Optimum tables: the path, the lookup between points, the files, and what the search makes of them.

The lookup is checked on hand-made tables (exact interpolation); a built table is checked
against a brute-force 4^4 grid of the same model (a different method: the table's optima
must be at least as good), and a search from the table against the full search (grid +
Nelder-Mead) at a point between two table points.
"""
from dataclasses import replace
import json

from gear_ros.core.params import ControllerParams, PlantParams
from gear_ros.loop import optimum_table as ot
from gear_ros.loop import table_builder
from gear_ros.loop.profiles import load_profile, parse_profile
from gear_ros.loop.tuner import (Model, model_cost, Safety, search, SearchRequest, Tuner,
                                 TunerParams)
import numpy as np
import pytest

PLANT = PlantParams()
CTRL = ControllerParams()
PARAMS = TunerParams()
LO, HI = PARAMS.box()


def hand_table(optima_a, optima_b, a=(0.0, 0.215, 0.2, 0.2), b=(0.1, 0.215, 0.2, 0.2)):
    key = ot.table_key(PLANT, CTRL, PARAMS, 'ideal')
    return ot.OptimumTable(key, [a, b], [optima_a, optima_b])


def theta(z):
    return LO + np.asarray(z, float) * (HI - LO)


def test_path_points_cut_every_ramp_and_keep_one_point_per_hold():
    pts = ot.path_points(load_profile('run_up'), PLANT, 0.1)
    sigmas = [p[0] for p in pts]
    assert sigmas == pytest.approx(np.linspace(-0.3, 0.3, 7))
    assert all(p[1:] == (PLANT.f0, PLANT.f, PLANT.kf) for p in pts)
    step = ot.path_points(load_profile('load_step'), PLANT, 0.01)
    # the step's two knots at one time are two points, the return step too, nothing between
    assert [(round(p[2], 6), round(p[1], 6)) for p in step] == [
        (0.2, 0.215), (0.4, 0.3), (0.2, 0.215)]
    fine = ot.path_points(load_profile('run_up'), PLANT, 0.007)
    gaps = np.abs(np.diff(np.array(fine), axis=0)).max(axis=1)
    assert gaps.max() <= 0.007 + 1e-12 and len(fine) == 1 + int(np.ceil(0.6 / 0.007))


@pytest.mark.parametrize('spacing', [0.0, -1.0, float('nan')])
def test_path_points_refuse_a_bad_spacing(spacing):
    with pytest.raises(ValueError, match='spacing'):
        ot.path_points(load_profile('run_up'), PLANT, spacing)


def test_path_points_are_bounded():
    with pytest.raises(ValueError, match='more than'):
        ot.path_points(load_profile('run_up'), PLANT, 1e-5)


def test_candidates_interpolate_the_same_basin_and_keep_the_ends():
    za, zb = np.array([0.9, 0.1, 0.5, 0.1]), np.array([0.9, 0.1, 0.3, 0.2])
    other = np.array([0.2, 0.8, 0.5, 0.9])          # a basin only the first end has
    table = hand_table([(theta(za), 0.14), (theta(other), 0.2)], [(theta(zb), 0.13)])
    cands = table.candidates((0.025, 0.215, 0.2, 0.2), reach=0.01)
    # a quarter of the way: the paired basin first, interpolated exactly
    assert cands[0] == pytest.approx(theta(0.75 * za + 0.25 * zb))
    assert any(np.allclose(c, theta(other)) for c in cands)     # the near end's own optima
    assert any(np.allclose(c, theta(zb)) for c in cands)        # and the far end's
    # three quarters: the pair is interpolated from the other end, to the same point
    cands = table.candidates((0.075, 0.215, 0.2, 0.2), reach=0.01)
    assert cands[0] == pytest.approx(theta(0.25 * za + 0.75 * zb))
    assert table.candidates((0.05, 0.3, 0.2, 0.2), reach=0.01) == []       # off the path
    assert table.candidates((0.05, 0.215 + 0.009, 0.2, 0.2), reach=0.01)   # within reach


def test_unmatched_basins_are_not_interpolated():
    za, zb = np.array([0.1, 0.1, 0.1, 0.1]), np.array([0.9, 0.9, 0.9, 0.9])
    table = hand_table([(theta(za), 0.14)], [(theta(zb), 0.13)])
    cands = table.candidates((0.05, 0.215, 0.2, 0.2), reach=0.01)
    assert len(cands) == 2
    assert all(np.allclose(c, theta(za)) or np.allclose(c, theta(zb)) for c in cands)


def test_a_table_file_round_trips(tmp_path):
    table = hand_table([(theta([0.5] * 4), 0.14)], [(theta([0.6] * 4), 0.13)])
    table.save(tmp_path / 'sub' / 't.json')
    back = ot.OptimumTable.load(tmp_path / 'sub' / 't.json')
    assert back.path == str(tmp_path / 'sub' / 't.json')
    np.testing.assert_array_equal(back.points, table.points)
    assert back.optima[1][0][0] == pytest.approx(theta([0.6] * 4))
    assert back.mismatches(CTRL, PARAMS, 'ideal', PLANT) == []
    assert not list(tmp_path.glob('sub/*.tmp'))


@pytest.mark.parametrize('mutate, message', [
    (lambda d: d.update(version=99), 'version'),
    (lambda d: d['optima'].pop(), 'one optima list per point'),
    (lambda d: d['optima'][0][0].__setitem__(0, [5.0, 0.0, 0.1, 0.1]), 'outside the box'),
    (lambda d: d['points'][0].__setitem__(0, 'x'), 'expected numbers'),
    (lambda d: d['key'].pop('box'), 'box'),
    (lambda d: d['optima'].__setitem__(0, [[[0.1, 0.0, 0.1, 0.1], 0.1]] * 7), 'at most'),
])
def test_a_bad_table_file_is_one_line_and_no_table(tmp_path, mutate, message):
    data = hand_table([(theta([0.5] * 4), 0.14)], [(theta([0.6] * 4), 0.13)]).to_json()
    mutate(data)
    path = tmp_path / 'bad.json'
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message) as err:
        ot.OptimumTable.load(path)
    assert '\n' not in str(err.value) and str(path) in str(err.value)


def test_a_table_that_is_not_json_or_too_big_is_refused(tmp_path, monkeypatch):
    (tmp_path / 'a.json').write_text('{not json')
    with pytest.raises(ValueError, match='a.json'):
        ot.OptimumTable.load(tmp_path / 'a.json')
    monkeypatch.setattr(ot, 'MAX_FILE_BYTES', 10)
    (tmp_path / 'b.json').write_text(json.dumps({'version': 1}))
    with pytest.raises(ValueError, match='more than 10'):
        ot.OptimumTable.load(tmp_path / 'b.json')


def test_a_table_fits_only_its_plant_box_margin_and_model():
    table = hand_table([(theta([0.5] * 4), 0.14)], [(theta([0.6] * 4), 0.13)])
    assert table.mismatches(CTRL, PARAMS, 'ideal', PLANT) == []
    # the operating point is not part of the key
    assert table.mismatches(CTRL, PARAMS, 'ideal', replace(PLANT, sigma=0.2, f=0.3)) == []
    assert 'plant' in table.mismatches(CTRL, PARAMS, 'ideal', replace(PLANT, d1=0.3))[0]
    assert 'box' in table.mismatches(CTRL, replace(PARAMS, g1_max=0.4), 'ideal')[0]
    assert 'min_margin' in table.mismatches(CTRL, replace(PARAMS, min_margin=0.1), 'ideal')[0]
    assert 'model' in table.mismatches(CTRL, PARAMS, 'lab')[0]
    with pytest.raises(ValueError, match='does not fit'):
        Tuner(replace(PARAMS, g1_max=0.4), CTRL, table=table)


@pytest.fixture(scope='module')
def built():
    points = [(0.0, PLANT.f0, PLANT.f, PLANT.kf), (0.02, PLANT.f0, PLANT.f, PLANT.kf)]
    return table_builder.build_table(PLANT, CTRL, PARAMS, points, 'ideal', workers=1)


def test_built_optima_beat_a_brute_force_grid(built):
    axes = [np.linspace(0.0, 1.0, 4)] * 4
    grid = np.array(np.meshgrid(*axes, indexing='ij')).reshape(4, -1).T
    for op, optima in zip(built.points, built.optima):
        plant = replace(PLANT, **dict(zip(ot.OPERATING, op)))
        brute = model_cost(Model(), Safety(PARAMS.min_margin), CTRL, plant,
                           list(LO + grid * (HI - LO))).min()
        costs = [c for _, c in optima]
        assert costs == sorted(costs) and len(costs) >= 1
        assert costs[0] <= brute * (1 + 1e-9)
        # and the stored cost is the model's at the stored setting
        again = model_cost(Model(), Safety(PARAMS.min_margin), CTRL, plant, [optima[0][0]])[0]
        assert again == pytest.approx(costs[0], rel=1e-12)


def test_a_search_from_the_table_matches_the_full_search_for_far_fewer_runs(built):
    plant = replace(PLANT, sigma=0.01)
    req = SearchRequest(plant=plant, ctrl=CTRL, params=PARAMS)
    full = search(req, Model(), Safety(PARAMS.min_margin), table=False)
    fast = search(req, Model(), Safety(PARAMS.min_margin), table=built)
    assert fast.from_table and not full.from_table
    assert fast.value <= full.value * 1.005
    assert fast.evaluations < full.evaluations / 2
    # a plant the table was not built for: the full search, not the table
    other = search(replace(req, plant=replace(plant, d1=0.3)), Model(),
                   Safety(PARAMS.min_margin), table=built)
    assert not other.from_table


def test_table_for_builds_once_then_reads_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    calls = []
    real = table_builder.build_table

    def counting(*args, **kw):
        calls.append(args)
        return real(*args, **kw)

    monkeypatch.setattr(table_builder, 'build_table', counting)
    profile = parse_profile({'segments': [{'duration': 10.0, 'sigma': 0.01}]}, 'tiny', PLANT)
    points = ot.path_points(profile, PLANT, 0.01)
    first = table_builder.table_for(PLANT, CTRL, PARAMS, points)
    again = table_builder.table_for(PLANT, CTRL, PARAMS, points)
    assert len(calls) == 1 and again.path == first.path
    assert str(tmp_path) in first.path
    np.testing.assert_array_equal(again.points, first.points)
    table_builder.table_for(PLANT, CTRL, replace(PARAMS, min_margin=0.02), points)  # new key
    assert len(calls) == 2
