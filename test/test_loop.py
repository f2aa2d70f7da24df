"""
The loop layer on a fake clock: schedule, stalls, late commands, timeouts, stray messages.

Everything here is exact: the plant and controller loops of the nodes run in one process
(:class:`gear_ros.loop.inprocess.InProcessLoop`) over a simulated link on a
:class:`gear_ros.loop.FakeClock`, so each test asserts exact steps and counts. dt = 0.05 and
200 steps per second: one step every 5 ms; the optimal scenario's shorter delay (T/4) is 46
steps, the automatic lookahead (230 ms).
"""
import math
import threading

from gear_ros.core import load_scenario, solve, with_updates
from gear_ros.core.params import ControllerTiming, PlantTiming
from gear_ros.loop import CommandQueue, FakeClock, PlantLoop
from gear_ros.loop.commands import MAX_AHEAD
from gear_ros.loop.controller_loop import RESYNC_STATES
from gear_ros.loop.inprocess import InProcessLoop, solve_lockstep
import numpy as np
import pytest

DT = 0.05
RATE = 200.0
PERIOD = 1.0 / RATE
LATENCY = 0.002          # each way: the round trip is 4 ms, under one step


@pytest.fixture(scope='module')
def optimal():
    plant, ctrl = load_scenario('optimal')
    return with_updates(plant, dt=DT), ctrl


@pytest.fixture(scope='module')
def reference(optimal):
    plant, ctrl = optimal
    return solve(plant, ctrl, t_end=3000 * DT, control='sampled')


def realtime(optimal, **kw):
    plant, ctrl = optimal
    timing = PlantTiming(mode='realtime', rate_hz=RATE, **kw.pop('timing', {}))
    ctrl_timing = ControllerTiming(**kw.pop('ctrl_timing', {}))
    kw.setdefault('state_latency', LATENCY)
    kw.setdefault('force_latency', LATENCY)
    return InProcessLoop(plant, ctrl, timing, ctrl_timing, **kw)


def applied_forces(loop):
    """Return the force held over each step k (the effort of the state at k + 1)."""
    _, _, _, u = loop.trajectory()
    return u[1:]


def test_lockstep_equals_the_offline_sampled_solution_bit_for_bit(optimal, reference):
    plant, ctrl = optimal
    t, x, v, u = solve_lockstep(plant, ctrl, 3000)
    assert np.array_equal(t, reference.t)
    assert np.array_equal(x, reference.x) and np.array_equal(v, reference.v)
    assert np.array_equal(u, reference.u)


@pytest.mark.parametrize('name', ['baseline', 'poor', 'none'])
def test_lockstep_equals_sampled_for_other_scenarios(name):
    plant, ctrl = load_scenario(name)
    plant = with_updates(plant, dt=DT)
    ref = solve(plant, ctrl, t_end=800 * DT, control='sampled')
    _, x, v, _ = solve_lockstep(plant, ctrl, 800)
    assert np.array_equal(x, ref.x) and np.array_equal(v, ref.v)


def test_realtime_with_lookahead_is_the_offline_solution_and_on_schedule(optimal, reference):
    loop = realtime(optimal)
    loop.run_steps(3000)
    k, x, v, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)]) and np.array_equal(v, reference.v[:len(v)])
    plant = loop.plant
    assert plant.commands.stats['late'] == 0 and plant.stats['overruns'] == 0
    assert loop.controller.lookahead_steps == 46
    # Started once the first force was there, then exactly one step per 5 ms.
    assert plant.clock.now() == pytest.approx(plant.running_since + 2999 * PERIOD, abs=1e-9)


def test_lookahead_zero_adds_exactly_one_step_of_delay(optimal):
    loop = realtime(optimal, ctrl_timing={'lookahead': 0.0})
    loop.run_steps(400)
    plant = loop.plant
    # Step 0 waits for its force; every later command comes 4 ms after its deadline.
    assert plant.commands.stats['late'] == 399
    assert plant.late_steps[:3] == [1, 2, 3]
    sent = {}
    loop.controller._send = lambda j, u, xd, vd, orig=loop.controller._send: (
        sent.__setitem__(j, u), orig(j, u, xd, vd))
    loop.run_steps(50)
    u = applied_forces(loop)
    for j in range(401, 449):
        assert u[j] == sent[j - 1]                  # held: the command of the step before


def test_plant_stall_pauses_sim_time_and_nothing_is_late(optimal, reference):
    loop = realtime(optimal, plant_stalls={1000: 0.5})
    loop.run_steps(2500)
    plant = loop.plant
    assert plant.stats['overruns'] == 1
    # The stall came while step 1000 was taken: step 1001 starts 0.5 s - 5 ms behind.
    assert plant.stats['paused_ms'] == pytest.approx(500.0 - 1e3 * PERIOD, abs=1e-6)
    assert plant.commands.stats['late'] == 0
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)])
    assert any('schedule restarted' in text for _, _, text in loop.logs)


def test_without_the_pause_a_plant_stall_makes_commands_late(optimal):
    loop = realtime(optimal, plant_stalls={1000: 0.5}, timing={'max_lag': 10.0})
    loop.run_steps(2500)
    assert loop.plant.stats['overruns'] == 0
    late = loop.plant.commands.stats['late']
    assert late > 0
    # Deterministic: the same stall gives the same count again.
    again = realtime(optimal, plant_stalls={1000: 0.5}, timing={'max_lag': 10.0})
    again.run_steps(2500)
    assert again.plant.commands.stats['late'] == late


@pytest.mark.parametrize('max_lag, overruns', [(0.194, 1), (0.196, 0)])
def test_max_lag_edge(optimal, max_lag, overruns):
    # After a 0.2 s stall in step 800, step 801 starts 0.195 s behind its deadline.
    loop = realtime(optimal, plant_stalls={800: 0.2}, timing={'max_lag': max_lag})
    loop.run_steps(1500)
    assert loop.plant.stats['overruns'] == overruns
    assert loop.plant.commands.stats['late'] == 0   # 0.2 s < 230 ms of lookahead either way


def test_controller_stall_within_the_lookahead_costs_nothing(optimal, reference):
    loop = realtime(optimal, controller_stalls=[(3.0, 3.2)])
    loop.run_steps(2000)
    assert loop.plant.commands.stats['late'] == 0
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)])


def test_controller_stall_beyond_the_lookahead_makes_exactly_these_steps_late(optimal):
    a, b = 3.0007, 3.4013      # longer than the lookahead, shorter than the timeout; no ties
    loop = realtime(optimal, controller_stalls=[(a, b)])
    loop.run_steps(2000)
    plant = loop.plant
    start = plant.running_since - loop.t0          # step k is due at start + k * PERIOD
    n = loop.controller.lookahead_steps
    stall_end = b + LATENCY                          # when the backlog's forces arrive
    expected = [j for j in range(2000)
                if start + j * PERIOD < stall_end - 1e-12
                and start + (j - n) * PERIOD + LATENCY >= a - 1e-12]
    assert plant.late_steps == expected
    assert plant.stats['overruns'] == 0              # the plant itself was on time


def test_both_stalled_together_pause_and_stay_exact(optimal, reference):
    # One CPU stalled: the plant freezes at step 1000 for 0.6 s, the controller with it.
    probe = realtime(optimal)
    probe.run_steps(1000)
    t_stall = probe.plant.clock.now() - probe.t0
    loop = realtime(optimal, plant_stalls={1000: 0.6},
                    controller_stalls=[(t_stall, t_stall + 0.6)])
    loop.run_steps(2500)
    assert loop.plant.stats['overruns'] == 1 and loop.plant.commands.stats['late'] == 0
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)])


def test_timeout_gives_zero_force_and_the_loop_closes_again(optimal):
    loop = realtime(optimal, controller_stalls=[(3.0, 4.5)])
    loop.run_steps(1500)
    plant = loop.plant
    assert plant.commands.stats['timeouts'] == 1
    u = applied_forces(loop)
    zero = np.flatnonzero(u == 0.0)
    start = plant.running_since - loop.t0          # step k is due at start + k * PERIOD
    due = start + np.arange(len(u)) * PERIOD
    handled = np.flatnonzero(due + LATENCY < 3.0)   # states the controller saw before it stalled
    last_arrival = due[handled[-1]] + 2 * LATENCY   # the last force before the silence
    back = 4.5 + LATENCY                            # the backlog's forces arrive
    expected = np.flatnonzero((due - last_arrival > 0.5) & (due < back))
    assert zero.size > 0 and np.array_equal(zero, expected)
    messages = [text for _, _, text in loop.logs]
    assert sum('no force command for 0.5 s' in m for m in messages) == 1
    assert sum('force commands are back' in m for m in messages) == 1


def test_a_late_burst_is_logged_once(optimal):
    loop = realtime(optimal, controller_stalls=[(3.0, 3.5)])
    loop.run_steps(1500)
    warnings = [t for side, level, t in loop.logs if side == 'plant' and 'late (step' in t]
    ends = [t for side, level, t in loop.logs if side == 'plant' and 'on time again' in t]
    assert len(warnings) == 1 and len(ends) == 1
    assert f'{loop.plant.commands.stats["late"]} late' in ends[0]


def test_gain_change_applies_from_the_next_force_computed(optimal, reference):
    plant, ctrl = optimal
    loop = realtime(optimal)
    loop.run_steps(600)
    newest = loop.controller.k_newest
    last = loop.controller.last_cmd
    loop.controller.set_params(ctrl=with_updates(ctrl, g1=0.0))
    loop.run_steps(900)
    (first, new_ctrl, n), = loop.controller.changes
    assert first == last + 1 and new_ctrl.g1 == 0.0 and first > newest
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x[:first + 1], reference.x[:first + 1])
    assert not np.array_equal(x[first + 2:1400], reference.x[first + 2:1400])


def test_plant_parameter_change_applies_from_the_next_step(optimal):
    plant, _ = optimal
    loop = realtime(optimal)
    loop.run_steps(300)
    loop.plant.set_params(plant=with_updates(plant, sigma=0.05))
    loop.run_steps(200)
    assert loop.plant.stats['restarts'] == 0 and loop.plant.k == 500
    assert loop.plant.stepper.plant.sigma == 0.05
    assert loop.plant.commands.stats['late'] == 0


def test_reset_restarts_plant_and_controller_from_t0(optimal, reference):
    loop = realtime(optimal)
    loop.run_steps(300)
    loop.plant.request_reset()
    loop.run_steps(400)
    assert loop.plant.stats['restarts'] == 1
    ks = [k for k, *_ in loop.states]
    back = ks.index(0, 1)                          # the state stream went back to step 0
    assert ks[back - 1] == 299                     # step 300 was never published
    assert loop.controller.stats['restarts'] == 1
    assert loop.plant.commands.stats['late'] == 0
    x = np.array([x for _, x, _, _ in loop.states[back:]])
    assert np.array_equal(x, reference.x[:len(x)])  # the same run again from the start


def test_future_stamped_state_is_ignored_without_back_fill(optimal, reference):
    loop = realtime(optimal)
    loop.run_steps(500)
    commands = loop.controller.stats['commands']
    loop.inject_state(loop.clock.now(), 200_000, 0.5, 0.0, loop.plant.identity)
    loop.run_steps(1000)
    c = loop.controller.stats
    assert c['ahead_states'] == 1 and c['restarts'] == 0
    assert c['commands'] - commands == 1000         # one force per step, nothing back-filled
    assert loop.plant.commands.stats['late'] == 0
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)])


def test_past_stamped_state_does_not_restart_the_history(optimal, reference):
    loop = realtime(optimal)
    loop.run_steps(800)
    loop.inject_state(loop.clock.now(), 5, 0.5, 0.0, loop.plant.identity)
    loop.run_steps(500)
    assert loop.controller.stats['stale_states'] == 1
    assert loop.controller.stats['restarts'] == 0
    assert loop.plant.commands.stats['late'] == 0
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)])


def test_a_plant_that_really_jumped_is_followed_after_a_run_of_states(optimal):
    plant, ctrl = optimal
    loop = realtime(optimal)
    loop.run_steps(500)
    now = loop.clock.now()
    for i in range(RESYNC_STATES):
        loop.inject_state(now, 100_000 + i, 0.4, 0.0, loop.plant.identity)
    loop.clock.advance(0.0)
    loop._drain(now)
    assert loop.controller.stats['restarts'] == 1
    assert loop.controller.k_newest == 100_000 + RESYNC_STATES - 1


def test_future_stamped_force_is_rejected_and_cannot_drag_max_lag(optimal, reference):
    loop = realtime(optimal, plant_stalls={1500: 0.5})
    loop.run_steps(1000)
    k = loop.plant.k
    now = loop.clock.now()
    me = (loop.plant.run_id, loop.controller.controller_id)    # a buggy partner, even
    loop.inject_force(now, k + 10_000_000, 0.3, me)  # beyond any lookahead: rejected
    loop.inject_force(now, k + MAX_AHEAD - 10, 0.3, me)  # inside the window: not contiguous
    loop.run_steps(1500)
    stats = loop.plant.commands.stats
    assert stats['rejected_ahead'] == 1
    assert loop.plant.stats['overruns'] == 1        # the stall still pauses sim time
    assert stats['late'] == 0
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)])
    assert sum('rejected 1 force command' in t for _, _, t in loop.logs) == 1


def test_queue_holds_at_most_the_window():
    q = CommandQueue(command_timeout=1.0, now=0.0)
    for j in range(0, 3 * MAX_AHEAD):
        q.accept(j, 1.0, 0.0)
    assert len(q) == MAX_AHEAD + 1
    assert q.stats['rejected_ahead'] == 3 * MAX_AHEAD - (MAX_AHEAD + 1)
    assert q.contiguous_end(0) == MAX_AHEAD


def test_rate_the_plant_cannot_reach_is_reported(optimal):
    # Every step costs 1.5 periods: the schedule cannot hold 200 steps/s.
    stalls = {k: 1.5 * PERIOD for k in range(1, 3000)}
    loop = realtime(optimal, plant_stalls=stalls)
    loop.plant.diagnostics()
    loop.run_steps(1200)
    level, message, values = loop.plant.diagnostics()
    assert level == 'warn' and 'rate_hz = 200 not reached' in message
    assert not values['rate_reached'] and values['achieved_rate_hz'] < 0.9 * RATE
    fine = realtime(optimal)
    fine.plant.diagnostics()
    fine.run_steps(1200)
    level, _, values = fine.plant.diagnostics()
    assert level == 'ok' and values['rate_reached']
    assert values['late_fraction'] == 0.0


def test_late_fraction_is_a_fraction(optimal):
    loop = realtime(optimal, ctrl_timing={'lookahead': 0.0})
    loop.plant.diagnostics()
    loop.run_steps(500)
    _, _, values = loop.plant.diagnostics()
    assert 0.9 < values['late_fraction'] <= 1.0


def test_divergence_stops_the_loop_until_a_reset(optimal):
    plant, ctrl = optimal
    loop = InProcessLoop(with_updates(plant, x_limit=2.0), ctrl,
                         PlantTiming(mode='realtime', rate_hz=RATE), controller=True,
                         state_latency=LATENCY, force_latency=LATENCY)
    loop.run_steps(100)
    loop.plant.set_params(plant=with_updates(plant, x_limit=2.0, f=5.0))
    loop.run_steps(5000)                           # returns at the divergence
    assert loop.plant.status == 'diverged' and loop.plant.k < 5000
    k_div = loop.plant.k
    stop = threading.Event()
    for _ in range(10):
        loop.plant.cycle(stop)                     # waits for a reset, takes no step
    assert loop.plant.k == k_div
    assert all(abs(x) <= 2.0 for _, x, _, _ in loop.states)
    level, message, _ = loop.plant.diagnostics()
    assert level == 'error' and 'diverged' in message
    loop.plant.set_params(plant=with_updates(plant, x_limit=2.0))
    loop.run_steps(50)
    assert loop.plant.status == 'running'


def test_fake_clock_never_goes_back():
    clock = FakeClock()
    with pytest.raises(ValueError):
        clock.advance(-1.0)
    stop = threading.Event()
    stop.set()
    t = clock.now()
    assert clock.wait(stop, 5.0) and clock.now() == t


def test_plant_loop_alone_counts_nothing_late_without_commands(optimal):
    plant, _ = optimal
    published = []
    clock = FakeClock()
    loop = PlantLoop(plant, PlantTiming(mode='fast', wait_for_controller=0.0), clock,
                     lambda *s: published.append(s))
    stop = threading.Event()
    for _ in range(300):
        loop.cycle(stop)
    assert loop.k == 300 and loop.commands.stats['late'] == 0
    assert [s[0] for s in published] == list(range(300))


def test_a_command_that_came_after_its_deadline_is_late_then_held():
    q = CommandQueue(command_timeout=1.0, now=0.0)
    q.accept(4, 0.25, arrival=0.0)
    assert q.take(4, due=0.1) == (0.25, False)
    q.accept(5, 1.0, arrival=0.35)                 # the plant was behind: came after 0.3
    assert q.take(5, due=0.3) == (0.25, True)      # late: the force there in time is held
    assert q.take(6, due=0.4) == (1.0, True)       # from then on the newest one is held
    assert q.stats['late'] == 2 and q.late_steps == [5, 6]
    assert q.take(7, due=1.5) == (0.0, False)      # nothing for 1 s: timed out, not late
    assert q.timed_out and q.stats['timeouts'] == 1


def test_a_second_plant_on_the_topics_is_ignored_and_reported(optimal, reference):
    from gear_ros.loop.identity import PlantIdentity
    loop = realtime(optimal)
    loop.run_steps(500)
    other = PlantIdentity('0ther0ne', DT, optimal[0].d1)
    now = loop.clock.now()
    for i in range(50):                             # its own run, far behind ours
        loop.inject_state(now + i * PERIOD, 10 + i, 0.3, 0.0, other)
    loop.inject_state(now, 400, 0.3, 0.0)          # and a hand-made state: no identity
    loop.run_steps(1000)
    c = loop.controller.stats
    assert c['foreign_states'] == 51 and c['restarts'] == 0 and c['stale_states'] == 0
    assert loop.plant.commands.stats['late'] == 0
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)])
    reports = [t for side, _, t in loop.logs if side == 'controller' and 'another plant' in t]
    assert len(reports) == 1 and '0ther0ne' in reports[0]


def test_forces_for_another_run_or_from_another_controller_are_ignored(optimal, reference):
    loop = realtime(optimal)
    loop.run_steps(500)
    k, now = loop.plant.k, loop.clock.now()
    loop.inject_force(now, k + 3, 99.0, ('0ldrun00', loop.controller.controller_id))
    loop.inject_force(now, k + 4, 99.0, (loop.plant.run_id, 'intruder'))
    loop.inject_force(now, k + 5, 99.0)            # ros2 topic pub: no sender at all
    loop.run_steps(500)
    assert loop.plant.stats['foreign_commands'] == 3
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)])


def test_a_silent_partner_is_replaced_by_a_restarted_one(optimal):
    from gear_ros.loop.identity import PlantIdentity
    loop = realtime(optimal)
    loop.run_steps(300)
    loop.clock.advance(0.01)                        # its last states arrive ...
    loop.clock.advance(1.5)                         # ... then our plant falls silent
    new = PlantIdentity('newplant', DT, optimal[0].d1)
    loop.inject_state(loop.clock.now(), 0, 0.4, 0.0, new)
    loop._drain(loop.clock.now())
    assert loop.controller.partner == 'newplant' and loop.controller.k_newest == 0
    assert loop.controller.last_cmd == loop.controller.lookahead_steps


def test_a_plant_with_another_dt_is_refused(optimal):
    plant, ctrl = optimal
    loop = InProcessLoop(with_updates(plant, dt=0.02), ctrl,
                         PlantTiming(mode='realtime', rate_hz=RATE, wait_for_controller=0.2),
                         controller=False)
    from gear_ros.loop import ControllerLoop
    sent = []
    ctl = ControllerLoop(plant, ctrl, ControllerTiming(), lambda *a: sent.append(a),
                         loop.clock, log=lambda level, text: loop.logs.append(('c', level, text)))
    ctl.on_state(0, 0.46, 0.0, loop.plant.identity)
    ctl.on_state(1, 0.46, 0.0, loop.plant.identity)
    assert sent == [] and ctl.stats['refused_states'] == 2
    assert 'dt = 0.02' in ctl.refused and 'dt = 0.05' in ctl.refused
    assert sum(level == 'error' for _, level, _ in loop.logs) == 1


def test_the_controller_follows_a_change_of_d1(optimal):
    plant, _ = optimal
    loop = realtime(optimal)
    loop.run_steps(300)
    tau_d = loop.controller.tau_d
    loop.plant.set_params(plant=with_updates(plant, d1=0.5))
    loop.run_steps(300)
    assert loop.controller.plant.d1 == 0.5 and loop.controller.refused is None
    period = 2 * np.pi / np.sqrt(0.5)
    assert loop.controller.tau_d == pytest.approx(0.25 * period) != tau_d
    assert loop.plant.commands.stats['late'] == 0
    assert any('following the plant: d1 = 0.5' in t for _, _, t in loop.logs)


def _lab():
    from gear_ros.loop.presets import preset
    return preset('lab')


@pytest.mark.parametrize('name', ['lab', 'degraded'])
def test_lockstep_with_the_chains_is_the_offline_loop_bit_for_bit(optimal, name):
    from gear_ros.loop.offline import solve_loop
    from gear_ros.loop.presets import preset
    plant, ctrl = optimal
    sensor, actuator, load = preset(name)
    ref = solve_loop(plant, ctrl, sensor, actuator, load, t_end=1500 * DT, seed=7)
    loop = InProcessLoop(plant, ctrl, PlantTiming(mode='lockstep', wait_for_subscribers=0),
                         chains=(sensor, actuator, load, 7))
    loop.run_lockstep(1500)
    k, x, v, u = (a[:1501] for a in loop.trajectory())
    assert np.array_equal(x, ref.x) and np.array_equal(v, ref.v)
    measured = {k: (xm, vm, uc) for k, xm, vm, uc in loop.measured}
    xm = np.array([measured[i][0] for i in range(1501)])
    assert np.array_equal(xm, ref.x_measured)
    assert not np.array_equal(xm, ref.x)            # the sensor is not ideal ...
    u_cmd = np.array([measured[i + 1][2] for i in range(1500)])
    assert np.array_equal(u_cmd, ref.u_command[:1500])
    assert np.array_equal(u[1:], (ref.u_applied + ref.load)[:1500])   # ... nor the actuator
    applied = dict(loop.applied)                    # published beside the total (joint 3)
    assert np.array_equal([applied[i + 1] for i in range(1500)], ref.u_applied[:1500])
    assert applied[0] == 0.0


def test_the_diagnostics_count_the_sensor_samples_and_dropouts(optimal):
    # What tells a user (and bench_loop) that the chains are on: the lab sensor samples at
    # 50 kHz, about one plant step in 23; the degraded one also loses 1 % of its samples.
    from gear_ros.loop.presets import preset
    plant, ctrl = optimal
    counts = {}
    for name in ('ideal', 'lab', 'degraded'):
        loop = InProcessLoop(plant, ctrl, PlantTiming(mode='lockstep', wait_for_subscribers=0),
                             chains=preset(name) + (7,))
        loop.run_lockstep(3000)
        _, _, values = loop.plant.diagnostics()
        counts[name] = (values['sensor_samples_total'], values['sensor_dropped_total'],
                        loop.plant.chains.sensor.samples, loop.plant.k)
    assert counts['ideal'][0] == counts['ideal'][3] + 1 and counts['ideal'][1] == 0
    steps = counts['lab'][3]
    ratio = preset('lab')[0].rate * plant.dt
    assert counts['lab'][0] == math.floor(steps * ratio) + 1 and counts['lab'][1] == 0
    assert 0 < counts['degraded'][1] < counts['degraded'][0]
    assert all(c[0] == c[2] for c in counts.values())


def test_realtime_with_the_chains_and_lookahead_is_the_offline_loop(optimal):
    from gear_ros.loop.offline import solve_loop
    plant, ctrl = optimal
    sensor, actuator, load = _lab()
    ref = solve_loop(plant, ctrl, sensor, actuator, load, t_end=2000 * DT, seed=3)
    loop = realtime(optimal, chains=(sensor, actuator, load, 3))
    loop.run_steps(2000)
    assert loop.plant.commands.stats['late'] == 0
    _, x, _, _ = loop.trajectory()
    assert np.array_equal(x, ref.x[:len(x)])


def test_ideal_chains_change_nothing(optimal, reference):
    from gear_ros.loop.actuator import IDEAL_ACTUATOR
    from gear_ros.loop.load import IDEAL_LOAD
    from gear_ros.loop.sensor import IDEAL_SENSOR
    loop = realtime(optimal, chains=(IDEAL_SENSOR, IDEAL_ACTUATOR, IDEAL_LOAD, 123))
    loop.run_steps(1500)
    _, x, v, _ = loop.trajectory()
    assert np.array_equal(x, reference.x[:len(x)]) and np.array_equal(v, reference.v[:len(v)])
    assert all(xm == x_ and vm == v_ for (_, x_, v_, _), (_, xm, vm, _) in
               zip(loop.states, loop.measured))


def test_a_chain_change_applies_from_the_next_step(optimal):
    from dataclasses import replace
    sensor, actuator, load = _lab()
    loop = realtime(optimal, chains=(sensor, actuator, load, 1))
    loop.run_steps(400)
    k = loop.plant.k
    loop.plant.set_chains(actuator=replace(actuator, u_max=0.01))
    loop.run_steps(400)
    u = applied_forces(loop)
    assert np.max(np.abs(u[:k])) > 0.01             # before: the lab actuator's force
    loads = np.abs(u[k + 1:]) - 0.01
    assert loads.max() < 0.1                         # after: saturated at 0.01 (+ the load)
