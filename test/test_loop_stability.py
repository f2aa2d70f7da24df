"""
Live stability in the controller loop (ROS-free, fake clock): what its diagnostics carry.

The values are compared with ``core.stability`` called directly, the unstable verdict with
the growth rate of a direct simulation, and the control path with a worker that has not
answered yet (the loop keeps commanding, the report says pending).
"""
from concurrent.futures import Future
import math
import os
import signal

from gear_ros.core import load_scenario, solve, with_updates
from gear_ros.core import stability as st
from gear_ros.core.params import ControllerTiming
from gear_ros.loop import FakeClock
from gear_ros.loop.controller_loop import ControllerLoop
from gear_ros.loop.stability_monitor import (InlineExecutor, MARGIN_NAMES, StabilityMonitor)
import numpy as np
import pytest

SAMPLES = 201


class HeldExecutor:
    """Accept tasks, run them only when told (a worker that is still busy)."""

    def __init__(self):
        self.tasks = []

    def submit(self, fn, *args):
        future = Future()
        self.tasks.append((future, fn, args))
        return future

    def finish(self):
        for future, fn, args in self.tasks:
            future.set_result(fn(*args))
        self.tasks = []

    def shutdown(self, wait=True, cancel_futures=False):
        pass


def controller(plant, ctrl, executor):
    sent = []
    loop = ControllerLoop(plant, ctrl, ControllerTiming(), lambda j, u, xd, vd:
                          sent.append(j), FakeClock(),
                          stability=StabilityMonitor(executor, samples=SAMPLES))
    return loop, sent


def feed(loop, ks, xe):
    for k in ks:
        loop.on_state(k, xe + 0.01 * math.sin(0.3 * k), 0.0)


@pytest.mark.parametrize('scenario', ['optimal', 'poor'])
def test_report_equals_core_stability(scenario):
    plant, ctrl = load_scenario(scenario)
    loop, _ = controller(plant, ctrl, InlineExecutor())
    feed(loop, range(5), plant.static_x)
    rep = loop.stability_report()
    ref = st.equilibrium_stability(plant, ctrl)
    z = ref.spectrum.rightmost
    assert rep['stability'] == ('stable' if ref.stable else 'UNSTABLE')
    assert rep['rightmost_root_real'] == pytest.approx(z.real, abs=1e-10)
    assert rep['rightmost_root_imag'] == pytest.approx(abs(z.imag), abs=1e-10)
    assert rep['n_unstable_roots'] == ref.spectrum.n_unstable
    margins = st.margins(plant, ctrl, MARGIN_NAMES, samples=SAMPLES)
    assert rep['margins'] == 'ready'
    for name, m in margins.items():
        assert rep[f'margin_{name}'] == m.distance
        for side in ('below', 'above'):
            got, want = rep[f'boundary_{name}_{side}'], getattr(m, side)
            assert (math.isnan(got) and math.isnan(want)) or got == pytest.approx(want), name


def test_unstable_verdict_matches_the_growth_of_a_direct_simulation():
    plant, ctrl = load_scenario('poor')
    loop, _ = controller(plant, ctrl, InlineExecutor())
    feed(loop, range(3), plant.static_x)
    rep = loop.stability_report()
    assert rep['stability'] == 'UNSTABLE' and rep['n_unstable_roots'] == 2
    rate, omega = rep['rightmost_root_real'], rep['rightmost_root_imag']
    xe = st.equilibrium(plant, ctrl.g1)
    # Unforced (f = kf = 0), a small kick off the equilibrium; envelope per oscillation.
    res = solve(with_updates(plant, f=0.0, kf=0.0), ctrl, t_end=150.0, x0=xe + 1e-4)
    y = np.abs(res.x - xe)
    w = int(2.0 * math.pi / omega / plant.dt)
    peaks = [i * w + int(np.argmax(y[i * w:(i + 1) * w])) for i in range(3, y.size // w)]
    slope = np.polyfit(res.t[peaks], np.log(y[peaks]), 1)[0]
    assert slope > 0.0
    assert slope == pytest.approx(rate, rel=0.02)


def test_a_busy_worker_never_holds_up_a_control_step():
    plant, ctrl = load_scenario('optimal')
    held = HeldExecutor()
    loop, sent = controller(plant, ctrl, held)
    feed(loop, range(50), plant.static_x)
    assert sent[-1] == 49 + loop.n                   # every force went out
    assert loop.stability_report() == {'stability': 'pending', 'margins': 'pending'}
    held.finish()
    rep = loop.stability_report()
    assert rep['stability'] == 'stable' and rep['margins'] == 'ready'


def test_a_new_setting_is_judged_after_it_applies_and_cached():
    plant, ctrl = load_scenario('optimal')
    held = HeldExecutor()
    loop, sent = controller(plant, ctrl, held)
    feed(loop, range(10), plant.static_x)
    held.finish()
    bad = with_updates(ctrl, g1=-0.2, g2=0.2, tau_d_T=0.05, tau_v_T=0.05)   # 'poor'
    loop.set_params(ctrl=bad)
    assert len(held.tasks) == 1                      # asked at once, from the setter
    assert loop.stability_report()['stability'] == 'stable'   # not applied before a state
    feed(loop, range(10, 12), plant.static_x)
    assert loop.stability_report()['stability'] == 'pending'
    held.finish()
    assert loop.stability_report()['stability'] == 'UNSTABLE'
    loop.set_params(ctrl=ctrl)                       # back: cached, nothing new to compute
    feed(loop, range(12, 14), plant.static_x)
    assert held.tasks == [] and loop.stability_report()['stability'] == 'stable'


def test_model_parameters_and_a_followed_d1_change_the_verdict():
    plant, ctrl = load_scenario('optimal')
    loop, _ = controller(plant, ctrl, InlineExecutor())
    feed(loop, range(3), plant.static_x)
    base = loop.stability_report()['rightmost_root_real']
    loop.set_params(plant=with_updates(plant, eta=0.3))
    feed(loop, range(3, 5), plant.static_x)
    damped = loop.stability_report()['rightmost_root_real']
    want = st.equilibrium_stability(with_updates(plant, eta=0.3), ctrl).spectrum.abscissa
    assert damped == pytest.approx(want, abs=1e-10) and damped < base


def test_disabled_controller_is_judged_with_zero_gains():
    plant, ctrl = load_scenario('poor')
    off = with_updates(ctrl, enabled=False)
    loop, _ = controller(plant, off, InlineExecutor())
    feed(loop, range(3), plant.static_x)
    rep = loop.stability_report()
    # Open loop: y'' + eta y' + k_e y = 0, roots -eta/2 +- i sqrt(k_e - eta^2/4).
    ke = plant.d1 + 3.0 * plant.d2 * plant.static_x ** 2
    assert rep['stability'] == 'stable'
    assert rep['rightmost_root_real'] == pytest.approx(-plant.eta / 2.0, abs=1e-10)
    assert rep['rightmost_root_imag'] == pytest.approx(math.sqrt(ke - plant.eta ** 2 / 4.0),
                                                       abs=1e-10)
    assert math.isfinite(rep['margin_g1'])         # how much gain the equilibrium takes


def test_the_worker_process_gives_the_same_report():
    plant, ctrl = load_scenario('poor')
    monitor = StabilityMonitor(samples=SAMPLES)     # the node's: a spawned, niced process
    try:
        monitor.request(plant, ctrl)
        job = next(iter(monitor._jobs.values()))
        job.result(timeout=120)
        rep = monitor.report(plant, ctrl)
    finally:
        monitor.close()
    inline = StabilityMonitor(InlineExecutor(), samples=SAMPLES)
    inline.request(plant, ctrl)
    want = {**inline.report(plant, ctrl), 'roots_ms': rep['roots_ms'],
            'margins_ms': rep['margins_ms']}
    assert {k: repr(v) for k, v in rep.items()} == {k: repr(v) for k, v in want.items()}
    assert monitor.computed_inline == 0


SCRIPT = """
import os, sys
print('BODY', flush=True)                  # no main guard, like the ros2 run scripts
from gear_ros.core import load_scenario
from gear_ros.loop.stability_monitor import StabilityMonitor
monitor = StabilityMonitor(samples=51)
plant, ctrl = load_scenario('poor')
monitor.request(plant, ctrl)
next(iter(monitor._jobs.values())).result(timeout=120)
print('REPORT', monitor.report(plant, ctrl)['stability'], flush=True)
print('WORKER', *[p.pid for p in monitor._executor._processes.values()], flush=True)
os.kill(os.getpid(), 9)
"""


def _alive(pid):
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().split(')')[-1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def test_worker_never_reruns_the_script_and_dies_with_its_parent(tmp_path):
    import subprocess
    import sys
    import time
    script = tmp_path / 'no_guard.py'
    script.write_text(SCRIPT)
    out = tmp_path / 'out.txt'
    with open(out, 'w') as f:                   # a file: a stray worker cannot hold a pipe
        subprocess.run([sys.executable, str(script)], stdout=f, stderr=subprocess.STDOUT,
                       timeout=300)
    lines = out.read_text().splitlines()
    assert lines.count('BODY') == 1, lines      # not run again by spawn
    assert 'REPORT UNSTABLE' in lines
    worker = int(next(line for line in lines if line.startswith('WORKER')).split()[1])
    deadline = time.monotonic() + 60.0          # a guard against a hang, not a timing test
    try:
        while _alive(worker):
            assert time.monotonic() < deadline, 'the worker outlived its SIGKILLed parent'
            time.sleep(0.1)
    finally:
        if _alive(worker):
            os.kill(worker, signal.SIGKILL)
