"""
The controller follows the plant's static load ``f0`` into its stability model, as ``d1``.

An operating profile steps and ramps the plant's ``f0`` (lockstep, fake clock, no ROS). The
states name the load in force (:class:`gear_ros.loop.identity.PlantIdentity`); the
controller's model (and so its diagnostics' rightmost root) must take a step at once and the
end of a ramp exactly, a ramp at a bounded number of stability requests, without a new force
law, and keep the plant's load when a parameter change brings the node's own ``f0``. The roots
are checked against ``core.stability`` called directly with the plant's load.
"""
import math

from gear_ros.core import load_scenario, with_updates
from gear_ros.core import stability as st
from gear_ros.core.params import PlantTiming
from gear_ros.loop.controller_loop import F0_SETTLE_STATES, F0_STEP
from gear_ros.loop.identity import PlantIdentity
from gear_ros.loop.inprocess import InProcessLoop
from gear_ros.loop.profiles import parse_profile
from gear_ros.loop.stability_monitor import InlineExecutor, StabilityMonitor
import pytest

DT = 0.05
HOLD = 100                                  # steps per segment (5 time units)
PROFILE = {'name': 'load', 'start': {'f0': 0.215}, 'segments': [
    {'duration': HOLD * DT},                                     # 0.215
    {'duration': HOLD * DT, 'f0': 0.3, 'shape': 'step'},         # a load step
    {'duration': HOLD * DT, 'f0': 0.25},                         # a ramp down by 0.05
    {'duration': 2 * HOLD * DT}]}                                # held


def make_loop():
    """Return ``(loop, plant, ctrl, monitor, seen)``: ``seen`` gets ``(k, f0 sent, model f0)``."""
    plant, ctrl = load_scenario('optimal')
    plant = with_updates(plant, dt=DT)
    monitor = StabilityMonitor(InlineExecutor(), samples=51)
    loop = InProcessLoop(plant, ctrl, PlantTiming(mode='lockstep', wait_for_subscribers=0),
                         profile=parse_profile(PROFILE, base=plant), stability=monitor)
    c, seen = loop.controller, []
    on_state = c.on_state

    def watched(k, x, v, identity=None):
        on_state(k, x, v, identity)
        seen.append((k, identity.f0, c.plant.f0, monitor.submitted))
    c.on_state = watched
    return loop, plant, ctrl, monitor, seen


def run_to(loop, k):
    """Run until the controller has seen the state of step ``k`` (it is a lookahead behind)."""
    while loop.controller.k_newest < k:
        loop.run_lockstep(1)


def root(plant, ctrl, f0):
    return st.equilibrium_stability(with_updates(plant, f0=f0), ctrl).spectrum.rightmost


def test_identity_carries_the_load_and_older_plants_parse_without_it():
    ident = PlantIdentity('ab12cd34', 0.01, 0.463, 0.3)
    assert PlantIdentity.parse(ident.encode()) == ident
    old = PlantIdentity.parse('plant:ab12cd34;dt=0.01;d1=0.463')
    assert old.run_id == 'ab12cd34' and math.isnan(old.f0)
    assert PlantIdentity.parse('plant:ab12cd34;dt=0.01;d1=0.463;f0=x') is None


def test_a_load_step_and_the_end_of_a_ramp_reach_the_stability_model():
    loop, plant, ctrl, monitor, seen = make_loop()
    c = loop.controller
    run_to(loop, HOLD + 20)
    # The step: taken with the first state that carries it.
    first = next(i for i, (_, sent, _, _) in enumerate(seen) if sent == 0.3)
    assert seen[first - 1][2] == 0.215 and seen[first][2] == 0.3
    rep = c.stability_report()
    z = root(plant, ctrl, 0.3)
    assert rep['rightmost_root_real'] == pytest.approx(z.real, abs=1e-10)
    assert rep['rightmost_root_imag'] == pytest.approx(z.imag, abs=1e-10)
    assert abs(root(plant, ctrl, 0.215).real - z.real) > 1e-4    # the load matters
    run_to(loop, 5 * HOLD + 20)
    # The ramp 0.3 -> 0.25: never more than F0_STEP behind, a request per F0_STEP at most.
    assert max(abs(model - sent) for _, sent, model, _ in seen) < F0_STEP
    ramp = [row for row in seen if 0.25 < row[1] < 0.3]
    assert len(ramp) >= HOLD - 2
    requests = ramp[-1][3] - ramp[0][3]
    assert 2 <= requests <= math.ceil(0.05 / F0_STEP)
    # Held at 0.25: followed exactly once the plant has held it for F0_SETTLE_STATES.
    end = next(i for i, row in enumerate(seen) if row[1] == pytest.approx(0.25, abs=1e-12))
    held = seen[end:end + F0_SETTLE_STATES]
    assert all(row[1] == held[0][1] for row in held)
    assert held[-2][2] != held[0][1] and held[-1][2] == held[0][1]
    rep = c.stability_report()
    assert rep['rightmost_root_real'] == pytest.approx(root(plant, ctrl, held[0][1]).real,
                                                       abs=1e-10)
    # The model only: the force law never changed, the other model parameters are kept.
    assert len(c.changes) == 0
    assert (c.plant.d1, c.plant.d2, c.plant.eta) == (plant.d1, plant.d2, plant.eta)
    logs = [t for side, _, t in loop.logs if 'following the plant: f0' in t]
    assert 'f0 = 0.3 ' in logs[0] and len(logs) == requests + 2    # step, ramp, end


def test_a_parameter_change_keeps_the_plants_load():
    loop, plant, ctrl, _, seen = make_loop()
    c = loop.controller
    run_to(loop, HOLD + 10)
    assert c.plant.f0 == 0.3
    # What the node does on `ros2 param set g1`: its whole snapshot, its own f0 = 0.215.
    before = len(seen)
    c.set_params(plant=plant, ctrl=with_updates(ctrl, g1=0.15))
    run_to(loop, c.k_newest + 1)
    assert all(model != 0.215 for _, _, model, _ in seen[before:])    # not even for a state
    assert c.ctrl.g1 == 0.15 and c.plant.f0 == c.followed_f0 == pytest.approx(0.3, abs=F0_STEP)
    z = root(plant, with_updates(ctrl, g1=0.15), c.plant.f0)
    assert c.stability_report()['rightmost_root_real'] == pytest.approx(z.real, abs=1e-10)


def test_a_new_plant_run_is_followed_at_once_an_older_plant_not_at_all():
    from gear_ros.core.params import ControllerTiming
    from gear_ros.loop import FakeClock
    from gear_ros.loop.controller_loop import ControllerLoop
    plant, ctrl = load_scenario('optimal')
    plant = with_updates(plant, dt=DT)
    sent, clock = [], FakeClock()
    ctl = ControllerLoop(plant, ctrl, ControllerTiming(), lambda *a: sent.append(a), clock)
    old = PlantIdentity.parse('plant:0ldplant;dt=0.05;d1=0.463')    # says nothing of f0
    for k in range(3):
        ctl.on_state(k, 0.4, 0.0, old)
    assert sent and ctl.plant.f0 == 0.215 and ctl.followed_f0 is None
    for run, f0 in (('plant0a', 0.215), ('plant0b', 0.2153)):       # 0.2153: within F0_STEP
        clock.advance(2.0)                          # the one before fell silent: a new run
        for k in range(3):
            ctl.on_state(k, 0.4, 0.0, PlantIdentity(run, DT, plant.d1, f0))
            assert ctl.partner == run and ctl.plant.f0 == ctl.followed_f0 == f0
    # A parameter change waiting for the next state, and that state brings a load step.
    ctl.set_params(plant=plant, ctrl=with_updates(ctrl, g1=0.15))
    ctl.on_state(3, 0.4, 0.0, PlantIdentity('plant0b', DT, plant.d1, 0.3))
    assert ctl.ctrl.g1 == 0.15 and ctl.plant.f0 == ctl.followed_f0 == 0.3
