"""The study's equilibrium proxy and design check, judged by exact roots and by simulation."""
from gear_ros.core import ControllerParams, load_scenario, solve, with_updates
from gear_ros.core import stability as st
from gear_ros.core import study_check as sc
import numpy as np


def _grows(plant, ctrl):
    """Direct simulation of the unforced plant (f = kf = 0) from a nudged equilibrium."""
    plant = with_updates(plant, f=0.0, kf=0.0)
    xe = st.equilibrium(plant, ctrl.g1)
    res = solve(plant, ctrl, t_end=400.0, x0=xe + 1e-4)
    if res.status != 'finished':
        return True
    y = np.abs(res.x - xe)
    return y[res.t > 350.0].max() > y[(res.t > 20.0) & (res.t < 70.0)].max()


def test_design_check_is_not_sufficient_and_a_counterexample_grows_in_simulation():
    out = sc.design_check_search(gains=9, delays=9)
    assert out['sufficient'] is False and out['necessary'] is False
    assert out['pass_unstable']['count'] > 0
    plant = load_scenario('baseline')[0]
    for g1, g2, td, tv in out['pass_unstable']['examples'][:2]:
        ctrl = ControllerParams(g1=g1, g2=g2, tau_d_T=td, tau_v_T=tv)
        lhs, rhs, holds = sc.ms.critical_gain_check(plant, ctrl)
        assert holds                                          # it passes the study's check
        assert st.argument_count(st.linearise(plant, ctrl)) > 0
        assert _grows(plant, ctrl)
    for g1, g2, td, tv in out['fail_stable']['examples'][:2]:
        ctrl = ControllerParams(g1=g1, g2=g2, tau_d_T=td, tau_v_T=tv)
        assert not sc.ms.critical_gain_check(plant, ctrl)[2]
        assert not _grows(plant, ctrl)


def test_proxy_misclassifications_are_real():
    plant, ctrl = load_scenario('baseline')
    out = sc.proxy_misclassification(plant, ctrl, 'g1', np.linspace(-1, 1, 17), 'tau_d_T',
                                     np.linspace(0, 1, 17))
    ch, N = out['chart'], out['N']
    wrong = np.argwhere((N > 0) & (ch.n_unstable > 0))
    assert out['proxy_stable_unstable'] == len(wrong) > 0
    assert 0.0 < out['share'] < 1.0
    rng = np.random.default_rng(3)
    for i, j in wrong[rng.choice(len(wrong), 3, replace=False)]:
        c = with_updates(ctrl, g1=float(ch.x[j]), tau_d_T=float(ch.y[i]))
        assert _grows(plant, c), (ch.x[j], ch.y[i])          # the proxy said stable
