"""``gear-ros response --numeric``: JSON per point, and the figure showing the same numbers."""
import json
import math

from gear_ros import plots
from gear_ros.cli import response
from gear_ros.cli._common import verb_args
from gear_ros.core import floquet as fl
from gear_ros.core import load_scenario, with_updates
import numpy as np
import pytest

POINT_KEYS = {'sigma', 'class', 'section_period', 'half_p2p', 'first_harmonic', 'harmonics',
              'harmonic_content', 'envelope_half_p2p', 'max_abs_multiplier',
              'leading_multiplier', 'stable', 'converged'}


def _run(monkeypatch, capsys, tmp_path, **kw):
    figures = []
    monkeypatch.setattr(plots, 'save', lambda fig, path: figures.append(fig))
    args = verb_args(response, numeric=True, json=True, plot=tmp_path / 'r.png', **kw)
    assert response.run(args) == 0
    return json.loads(capsys.readouterr().out), figures[0]


def _markers(ax, marker):
    """Return (x, y) of every marker-only line with ``marker``, concatenated."""
    xs, ys = [], []
    for line in ax.get_lines():
        if line.get_marker() == marker and line.get_linestyle() in ('None', 'none', ''):
            xs.append(line.get_xdata())
            ys.append(line.get_ydata())
    return np.concatenate(xs) if xs else np.array([]), np.concatenate(ys) if ys else np.array([])


def _values(points, key):
    return np.array([np.nan if p[key] is None else p[key] for p in points])


def test_torus_points_are_marked_in_json_and_figure(monkeypatch, capsys, tmp_path):
    out, fig = _run(monkeypatch, capsys, tmp_path, overrides=['g2=-0.3', 'tau_v_T=0.5'],
                    sigma='-0.3:-0.2:3', no_continuation=True)
    num = out['curves'][0]['numeric']
    assert out['quantities']['analytic'] == 'first_harmonic'
    up = num['up']
    assert all(set(p) == POINT_KEYS for p in up + num['down'])
    for p in up:
        assert p['class'] == 'quasi-periodic'
        assert p['half_p2p'] is None and p['first_harmonic'] is None
        assert p['max_abs_multiplier'] is None and p['stable'] is None
        assert p['envelope_half_p2p'] > 5.0
    assert num['branch'] is None and num['branch_note'] == 'not asked for'
    ax_h1, ax_pp, _ = fig.axes
    # Each axis names one amplitude.
    assert ax_h1.get_ylabel() == plots.FIRST_HARMONIC and ax_pp.get_ylabel() == plots.HALF_P2P
    # Not periodic: crosses at the envelope, only on the half peak-to-peak axis.
    x, y = _markers(ax_pp, 'x')
    env = _values(up + num['down'], 'envelope_half_p2p')
    assert np.allclose(np.sort(y), np.sort(env))
    assert _markers(ax_h1, 'x')[0].size == 0
    # No steady point is drawn for them.
    assert np.isnan(_markers(ax_pp, '^')[1]).all() and np.isnan(_markers(ax_h1, '^')[1]).all()


def test_periodic_json_matches_the_orbit_and_the_plotted_points(monkeypatch, capsys, tmp_path):
    out, fig = _run(monkeypatch, capsys, tmp_path, overrides=['g2=-0.2', 'tau_v_T=0.5'],
                    sigma='0:0.08:3')
    num = out['curves'][0]['numeric']
    plant, ctrl = load_scenario('baseline')
    ctrl = with_updates(ctrl, g2=-0.2, tau_v_T=0.5)
    for p in num['up']:
        assert p['class'] == 'periodic' and p['stable'] is True
        assert p['max_abs_multiplier'] < 1.0
        assert p['harmonics'][1] == p['first_harmonic']
        h = np.array(p['harmonics'])
        assert p['harmonic_content'] == pytest.approx(math.sqrt(np.sum(h[2:] ** 2)) / h[1])
    # An independent orbit (Newton from its own simulation) at the first point.
    p0 = with_updates(plant, sigma=0.0)
    orbit = fl.periodic_orbit(p0, ctrl)
    assert num['up'][0]['half_p2p'] == pytest.approx(orbit.amplitude, abs=2e-5)
    assert num['up'][0]['first_harmonic'] == pytest.approx(orbit.first_harmonic, abs=2e-5)
    assert num['up'][0]['max_abs_multiplier'] == pytest.approx(
        fl.multipliers(p0, ctrl, orbit=orbit).radius, abs=1e-6)
    # The two folds, with an unstable branch between them, in JSON and on the figure.
    kinds = [b['kind'] for b in num['bifurcations']]
    assert kinds == ['fold', 'fold']
    branch = num['branch']
    assert not all(branch['stable']) and any(branch['stable'])
    ax_h1, ax_pp, _ = fig.axes
    for ax, key in ((ax_pp, 'half_p2p'), (ax_h1, 'first_harmonic')):
        x, y = _markers(ax, '^')
        assert np.allclose(y, _values(num['up'], key))
        x, y = _markers(ax, 'v')
        assert np.allclose(y, _values(num['down'], key))
        fx, fy = _markers(ax, 'o')
        assert np.allclose(sorted(fy), sorted(b[key] for b in num['bifurcations']))
        dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == '--'
                  and ln.get_linewidth() > 1.2]
        assert dashed and {ln.get_color() for ln in dashed} == {response.COLORS[0]}
    # The branch's unstable part is what is dashed (half peak-to-peak axis).
    unstable = np.array(branch['half_p2p'])[~np.array(branch['stable'])]
    drawn = np.concatenate([ln.get_ydata() for ln in ax_pp.get_lines()
                            if ln.get_linestyle() == '--' and ln.get_linewidth() > 1.2])
    assert np.isin(unstable, drawn).all()


def test_no_continuation_needs_numeric():
    from gear_ros.cli import UsageError
    args = verb_args(response, no_continuation=True)
    with pytest.raises(UsageError, match='--no-continuation needs --numeric'):
        response.run(args)
