"""Stability charts and margins: contour counts, exact boundary points, direct simulation."""
from gear_ros.core import load_scenario, PlantParams, solve, with_updates
from gear_ros.core import stability as st
import numpy as np
import pytest

PLANES = [('g1', (-1.0, 1.0), 'tau_d_T', (0.0, 1.0)),
          ('g2', (-1.0, 1.0), 'tau_v_T', (0.0, 1.0)),
          ('g1', (-1.0, 1.0), 'g2', (-1.0, 1.0)),
          ('tau_d_T', (0.0, 1.0), 'tau_v_T', (0.0, 1.0))]


@pytest.fixture(scope='module')
def charts():
    plant, ctrl = load_scenario('baseline')
    out = {}
    for xn, xr, yn, yr in PLANES:
        c = ctrl if xn != 'tau_d_T' else with_updates(ctrl, g1=0.3, g2=-0.3)
        out[(xn, yn)] = (c, st.chart(plant, c, xn, np.linspace(*xr, 21), yn,
                                     np.linspace(*yr, 21)))
    return plant, out


def _at(ctrl, names, point):
    return with_updates(ctrl, **{n: float(v) for n, v in zip(names, point)})


@pytest.mark.parametrize('plane', [p[0::2] for p in PLANES])
def test_chart_counts_match_the_contour_count_and_the_collocation(charts, plane):
    plant, out = charts
    ctrl, ch = out[tuple(plane)]
    X, Y = np.meshgrid(ch.x, ch.y)
    rng = np.random.default_rng(1)
    assert (ch.n_unstable == 0).any() and (ch.n_unstable > 0).any()      # both sides present
    for i in rng.choice(X.size, 25, replace=False):
        c = _at(ctrl, ch.names, (X.ravel()[i], Y.ravel()[i]))
        system = st.linearise(plant, c)
        assert ch.n_unstable.ravel()[i] == st.argument_count(system)
        assert ch.n_unstable.ravel()[i] == st.rightmost_roots(system).n_unstable


@pytest.mark.parametrize('plane', [p[0::2] for p in PLANES])
def test_boundary_points_have_a_root_on_the_axis_at_the_crossing_frequency(charts, plane):
    plant, out = charts
    ctrl, ch = out[tuple(plane)]
    assert ch.boundary.shape[0] >= 10
    for point, omega in list(zip(ch.boundary, ch.omega))[::3]:
        r = st.rightmost_roots(st.linearise(plant, _at(ctrl, ch.names, point)))
        on_axis = r.roots[np.abs(r.roots.real) < 1e-9]
        assert on_axis.size, (point, r.roots[:2])
        assert np.min(np.abs(np.abs(on_axis.imag) - omega)) < 1e-9
        assert r.abscissa == pytest.approx(0.0, abs=1e-9)       # it is the rightmost root


def _envelope_ratio(plant, ctrl, xe):
    """Late over early peak deviation of the full unforced plant from xe + 1e-4."""
    res = solve(plant, ctrl, t_end=250.0, x0=xe + 1e-4)
    if res.status != 'finished':
        return np.inf
    y = np.abs(res.x - xe)
    early = y[(res.t > 20) & (res.t < 60)].max()
    late = y[res.t > 210].max()
    return late / early


def test_chart_agrees_with_direct_simulation_on_both_sides_of_the_boundary(charts):
    """The full nonlinear plant (f = kf = 0) about its shifted equilibrium, both sides."""
    plant0, out = charts
    plant = with_updates(plant0, f=0.0, kf=0.0)
    checked = 0
    for plane in [('g1', 'tau_d_T'), ('g2', 'tau_v_T')]:
        ctrl, ch = out[plane]
        for point in ch.boundary[::max(1, ch.boundary.shape[0] // 4)][:4]:
            for dx in (-0.08, 0.08):
                for axis in (0, 1):
                    p = np.array(point, dtype=float)
                    p[axis] += dx * (1.0 if axis == 0 else 0.5)
                    if p[1] < 0.02 or abs(p[0]) > 1:
                        continue
                    c = _at(ctrl, ch.names, p)
                    r = st.equilibrium_stability(plant, c)
                    if abs(r.spectrum.abscissa) < 0.01:
                        continue                   # too close to tell in a short run
                    ratio = _envelope_ratio(plant, c, r.xe)
                    assert (ratio < 1.0) == r.stable, (plane, p, r.spectrum.abscissa, ratio)
                    checked += 1
    assert checked >= 12


def test_margins_reach_the_boundary_and_only_stable_settings_lie_between():
    plant, ctrl = load_scenario('baseline')
    m = st.margins(plant, ctrl, samples=401)
    assert set(m) == set(st.PARAMETERS)
    found = 0
    for name, mg in m.items():
        for edge in (mg.below, mg.above):
            if not np.isfinite(edge):
                continue
            found += 1
            r = st.rightmost_roots(st.linearise(plant, with_updates(ctrl, **{name: edge})))
            assert r.abscissa == pytest.approx(0.0, abs=1e-9)
            between = np.linspace(mg.value, edge, 9)[1:-1]
            counts = st.unstable_counts(plant, ctrl, between.size, {name: between})
            assert np.all(counts == 0)
    assert found >= 3
    assert m['g1'].below < 0.0 < m['g1'].value                  # negative g1 destabilises


def test_margins_of_an_unstable_setting_point_to_where_it_is_stabilised():
    plant, ctrl = load_scenario('poor')
    assert not st.equilibrium_stability(plant, ctrl).stable
    m = st.margins(plant, ctrl, names=('g2',), samples=401)['g2']
    assert np.isfinite(m.below) and m.below < m.value
    c = with_updates(ctrl, g2=m.below - 0.02)
    assert st.equilibrium_stability(plant, c).stable


def test_counts_from_the_axis_match_the_quadratic_without_delay():
    plant = PlantParams()
    g1 = np.linspace(-1.0, 1.0, 41)
    g2 = np.linspace(-1.0, 1.0, 41)
    G1, G2 = np.meshgrid(g1, g2)
    ctrl = with_updates(load_scenario('baseline')[1], tau_d_T=0.0, tau_v_T=0.0)
    counts = st.unstable_counts(plant, ctrl, G1.size, {'g1': G1.ravel(), 'g2': G2.ravel()})
    xe = np.array([st.equilibrium(plant, g) for g in G1.ravel()])
    damping = plant.eta - G2.ravel()
    stiff = plant.d1 + 3 * plant.d2 * xe ** 2 - G1.ravel()
    exact = np.where(stiff < 0, 1, np.where(damping < 0, 2, 0))
    assert np.array_equal(counts, exact)


def test_bad_chart_requests_are_rejected():
    plant, ctrl = load_scenario('baseline')
    with pytest.raises(ValueError, match='differ'):
        st.chart(plant, ctrl, 'g1', [0, 1], 'g1', [0, 1])
    with pytest.raises(ValueError, match='unknown'):
        st.chart(plant, ctrl, 'eta', [0, 1], 'g1', [0, 1])
    with pytest.raises(ValueError, match='increasing'):
        st.chart(plant, ctrl, 'g2', [1, 0], 'g1', [0, 1])
