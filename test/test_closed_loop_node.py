"""
Plant + controller closed loop over DDS against the offline ``sampled`` solution.

Runs use ``dt = 0.05`` (about 185 steps per forcing period) so that 20 periods take a few
seconds in lockstep; the scenarios are otherwise as in ``config/``.
"""
import collections
import contextlib
import copy
import gc
import math
import os
import signal
import subprocess
import sys
import threading
import time

from gear_ros import topics
from gear_ros.bringup import Bringup, RosClient
from gear_ros.core import (DDEStepper, load_scenario, NO_CONTROL, solve, steady_amplitude,
                           with_updates)
from gear_ros.nodes import conversions
from gear_ros.nodes.controller import ControllerNode
from gear_ros.nodes.plant import PlantNode
from gear_ros.nodes.qos import GEAR_QOS
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from support import wait_until

pytestmark = pytest.mark.ros
DT = 0.05


def scenario(name, **plant_updates):
    plant, ctrl = load_scenario(name)
    return with_updates(plant, dt=DT, **plant_updates), ctrl


def overrides(params):
    return [Parameter(k, value=v) for k, v in params.items()]


class Observer:
    """Collects states and forces in the loop's own context (matched before the plant starts)."""

    def __init__(self, context):
        self.node = rclpy.create_node('observer', context=context)
        deep = copy.copy(GEAR_QOS)
        deep.depth = 10_000
        self._lock = threading.Lock()
        self._states, self._forces = collections.deque(), collections.deque()
        for topic, inbox in ((topics.STATE, self._states),
                             (topics.FEEDBACK_FORCE, self._forces)):
            self.node.create_subscription(
                conversions.STATE_MSG, topic,
                lambda m, inbox=inbox: self._append(inbox, (time.monotonic(), m)), deep)

    def _append(self, inbox, item):
        with self._lock:
            inbox.append(item)

    @property
    def states(self):
        """Return a snapshot of the ``(monotonic s, JointState)`` states received."""
        with self._lock:
            return list(self._states)

    @property
    def forces(self):
        """Return a snapshot of the force commands received."""
        with self._lock:
            return list(self._forces)


@contextlib.contextmanager
def closed_loop(context, plant_params=None, controller_params=None, name='baseline'):
    """Plant, controller and an observer in this process, spun by one executor thread."""
    plant_p, ctrl_p = scenario(name, **(plant_params or {}).get('model', {}))
    common = {**vars(plant_p), **vars(ctrl_p)}
    observer = Observer(context)
    ctrl = ControllerNode(context=context, parameter_overrides=overrides(
        {**common, **(controller_params or {})}))
    plant = PlantNode(context=context, parameter_overrides=overrides(
        {k: v for k, v in {**common, **(plant_params or {})}.items() if k != 'model'}))
    gc.collect()
    gc.freeze()                                       # as the node processes do (run_node)
    executor = SingleThreadedExecutor(context=context)   # one thread: least GIL contention
    for node in (observer.node, ctrl, plant):
        executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield plant, ctrl, plant_p, ctrl_p, observer
    finally:
        executor.shutdown(timeout_sec=2.0)
        thread.join(timeout=5.0)
        plant.destroy_node()
        ctrl.destroy_node()
        observer.node.destroy_node()


def by_step(inbox):
    """Return ``{k: message}`` of collected messages (the last one per stamp)."""
    return {conversions.step_index(conversions.ns_of(m.header.stamp), DT): m
            for _, m in list(inbox)}


def trajectory(states, n):
    """Return arrays x, v, effort for steps 0..n from ``{k: JointState}`` (NaN if missing)."""
    out = np.full((3, n + 1), np.nan)
    for k, m in states.items():
        if k <= n:
            out[:, k] = m.position[0], m.velocity[0], m.effort[0]
    return out


def complete(states, n):
    """Return x, v, effort of steps 0..n; every state must have been seen."""
    x, v, effort = trajectory(states, n)
    assert not np.isnan(x).any(), f'missing states: {np.nonzero(np.isnan(x))[0][:10]}'
    return x, v, effort


def test_lockstep_loop_equals_offline_sampled_solution(ros_context):
    periods = 20
    with closed_loop(ros_context, {'mode': 'lockstep'}) as (plant, ctrl, p, c, obs):
        n = int(math.ceil(periods * p.forcing_period / DT))
        assert wait_until(lambda: plant.k >= n)
        assert wait_until(lambda: max(by_step(obs.states), default=-1) >= n)
        late = plant.stats['late']
    ref = solve(p, c, t_end=n * DT, control='sampled')
    x, v, effort = complete(by_step(obs.states), n)
    assert np.max(np.abs(x - ref.x)) <= 1e-12 and np.max(np.abs(v - ref.v)) <= 1e-12
    # effort of state k = force held over step k - 1 (the offline u[k - 1])
    assert effort[0] == 0.0 and np.max(np.abs(effort[1:] - ref.u[:-1])) <= 1e-12
    forces = by_step(obs.forces)
    assert np.max(np.abs([forces[k].effort[0] - ref.u[k] for k in range(n)])) <= 1e-12
    assert late == 0


def replay(p, effort, n):
    """Return x after re-applying the efforts the plant reported, step by step, offline."""
    s = DDEStepper(p, NO_CONTROL, control='sampled')
    xs = [s.x]
    for k in range(n):
        s.step(effort[k + 1])
        xs.append(s.x)
    return np.array(xs)


def _diag_values(client, timeout=15.0, predicate=None):
    msg = client.wait_for(topics.DIAGNOSTICS, lambda m: m.status[0].name.startswith(
        'gear_plant') and (predicate is None or predicate(m.status[0])), timeout=timeout)
    if msg is None:
        return None
    s = msg.status[0]
    return s, {kv.key: kv.value for kv in s.values}


def _realtime_run(domain_id, rate, periods):
    """Run plant and controller processes in realtime; check against offline; return lateness."""
    p, c = scenario('baseline')
    n = int(math.ceil(periods * p.forcing_period / DT))
    with RosClient(domain_id) as client:
        inbox = client.subscribe(topics.STATE)
        with Bringup('baseline', mode='realtime', rate_hz=rate, params={'dt': DT},
                     plant_params={'wait_for_subscribers': 2}, domain_id=domain_id,
                     stop_with_parent=True) as loop:
            assert wait_until(lambda: max(by_step(inbox), default=-1) >= n), loop.alive()
            got = _diag_values(client, predicate=lambda s: int(
                {kv.key: kv.value for kv in s.values}['step']) > n)
            codes = loop.stop()
    assert codes == {'controller': 0, 'plant': 0}
    values = got[1]
    first_late = int(values['first_late_step'])
    first_late = n if first_late < 0 or first_late > n else first_late
    ref = solve(p, c, t_end=n * DT, control='sampled')
    x, v, effort = trajectory(by_step(inbox), n)
    seen = ~np.isnan(x)
    first_seen = int(np.argmax(seen))                 # the plant waited for the observer
    assert seen[first_seen:].all() and first_seen == 0
    # Up to the first late command the realtime loop is the ideal sampled loop ...
    exact = (np.arange(n + 1) <= first_late) & seen
    assert np.max(np.abs(x[exact] - ref.x[exact])) <= 1e-9
    assert np.max(np.abs(v[exact] - ref.v[exact])) <= 1e-9
    # ... and throughout it applied exactly the forces it reports.
    if first_seen == 0:
        assert np.max(np.abs(x - replay(p, effort, n))) <= 1e-12
    print(f'realtime {rate:g} Hz: {values["late_total"]} late commands of '
          f'{values["step"]} steps; exact to 1e-9 up to step {first_late} of {n}')
    return first_late, n


def test_realtime_with_lookahead_matches_offline(domain_id):
    # The loop's timing behaviour is tested on a fake clock (test_loop.py); over DDS: the
    # processes, the wiring and the exactness before any late command (a stall of this busy
    # machine may make commands late; the part before the first one must be exact).
    _realtime_run(domain_id, 200.0, 2)


def _allowed_cpus(pid, tid):
    with open(f'/proc/{pid}/task/{tid}/status') as f:
        return next(line.split()[1] for line in f if line.startswith('Cpus_allowed_list'))


def _stall_run(domain_id, rate, stall):
    """Run the loop, SIGSTOP both processes for ``stall`` s; return (before, after, states)."""
    def values(s):
        return {kv.key: kv.value for kv in s.values}

    with RosClient(domain_id) as client:
        inbox = client.subscribe(topics.STATE)
        with Bringup('baseline', mode='realtime', rate_hz=rate, params={'dt': DT},
                     plant_params={'wait_for_subscribers': 2}, domain_id=domain_id,
                     stop_with_parent=True) as loop:
            got = _diag_values(client, timeout=60.0,
                               predicate=lambda s: int(values(s)['step']) > rate)
            assert got is not None, loop.alive()
            before = got[1]
            pids = [loop.processes[name].pid for name in ('plant', 'controller')]
            # Bring-up pins both to one CPU (every thread), so that a stall stops both alike.
            cpus = {_allowed_cpus(pid, tid) for pid in pids for tid in os.listdir(
                f'/proc/{pid}/task')}
            assert cpus == {loop.loop_cpus} if len(os.sched_getaffinity(0)) > 1 else True
            for pid in pids:
                os.kill(pid, signal.SIGSTOP)
            time.sleep(stall)
            for pid in pids:
                os.kill(pid, signal.SIGCONT)
            _, after = _diag_values(client, predicate=lambda s: int(
                values(s)['step']) > int(before['step']) + 2 * rate)
            n = int(after['step'])
            assert wait_until(lambda: max(by_step(inbox), default=-1) >= n)
            codes = loop.stop()
    assert codes == {'controller': 0, 'plant': 0}
    return before, after, by_step(inbox)


def test_a_stall_of_both_processes_pauses_sim_time(domain_id):
    # SIGSTOP plant and controller together (a VM stall) for five times the lookahead: the
    # plant restarts its schedule instead of racing through steps whose forces cannot exist.
    # Which steps are late then is the loop's business (test_loop.py, on a fake clock); here:
    # the signals, the pinning, the pause, and exactness up to the first late command.
    rate, stall = 200.0, 0.5                          # 20 steps of lookahead = 100 ms
    p, c = scenario('baseline')
    before, after, states = _stall_run(domain_id, rate, stall)
    assert int(after['overruns_total']) > int(before['overruns_total'])
    paused = float(after['paused_ms_total']) - float(before['paused_ms_total'])
    assert paused >= 0.8e3 * stall
    n = int(after['step'])
    first_late = int(after['first_late_step'])
    exact = n if first_late < 0 else min(first_late, n)
    ref = solve(p, c, t_end=exact * DT, control='sampled')
    x, v, _ = complete(states, exact)
    assert np.max(np.abs(x - ref.x)) <= 1e-9 and np.max(np.abs(v - ref.v)) <= 1e-9
    print(f'stall of {stall:g} s: sim time paused {paused:.0f} ms; '
          f'{after["late_total"]} late commands')


def test_gain_change_via_service_changes_amplitude_as_offline(ros_context, domain_id):
    half = 10
    with RosClient(domain_id) as client, \
            closed_loop(ros_context, {'mode': 'lockstep'}) as (plant, ctrl, p, c, obs):
        n_half = int(math.ceil(half * p.forcing_period / DT))
        assert wait_until(lambda: plant.k >= n_half)
        result = client.set_parameters('gear_controller', g1=0.3)    # as `ros2 param set`
        assert result == {'g1': (True, '')}
        assert client.get_parameters('gear_controller', ['g1']) == {'g1': 0.3}
        assert wait_until(lambda: ctrl.changes)
        (switch, new_ctrl, _), = ctrl.changes          # the first step with the new gain
        n = switch + n_half
        assert wait_until(lambda: plant.k >= n)
        assert wait_until(lambda: max(by_step(obs.states), default=-1) >= n)
    assert new_ctrl == with_updates(c, g1=0.3) and switch > n_half
    stepper = DDEStepper(p, c, control='sampled')     # offline, gain switched at that step
    xs = [stepper.x]
    for k in range(n):
        if k == switch:
            stepper.set_params(ctrl=new_ctrl)
        stepper.step()
        xs.append(stepper.x)
    ref = np.array(xs)
    x, _, _ = complete(by_step(obs.states), n)
    assert np.max(np.abs(x - ref)) <= 1e-12
    t = np.arange(n + 1) * DT
    window = int(math.ceil(5 * p.forcing_period / DT))
    before, after = slice(switch - window, switch), slice(n + 1 - window, n + 1)
    a_before, _ = steady_amplitude(t[before], x[before], p.forcing_period)
    a_after, _ = steady_amplitude(t[after], x[after], p.forcing_period)
    r_before, _ = steady_amplitude(t[before], ref[before], p.forcing_period)
    r_after, _ = steady_amplitude(t[after], ref[after], p.forcing_period)
    print(f'steady amplitude, g1 0.1 -> 0.3 at step {switch}: {a_before:.5f} -> '
          f'{a_after:.5f} (offline {r_before:.5f} -> {r_after:.5f})')
    assert a_before == pytest.approx(r_before, abs=1e-9)
    assert a_after == pytest.approx(r_after, abs=1e-9)
    assert abs(a_after - a_before) > 0.01 * a_before


def test_rejected_values_leave_parameters_and_trajectory(ros_context, domain_id):
    names = {'gear_plant': ['f', 'eta', 'dt', 'x_limit', 'mode', 'sigma'],
             'gear_controller': ['g1', 'g2', 'tau_d_T', 'lookahead', 'max_delay_T']}
    bad = {'gear_plant': {'f': math.nan, 'eta': 1, 'dt': 0.02, 'x_limit': 0.1,
                          'mode': 'fast', 'sigma': math.inf},
           'gear_controller': {'g1': math.nan, 'g2': 5.0, 'tau_d_T': 2.0, 'lookahead': 3.0,
                               'max_delay_T': 2.0}}
    with RosClient(domain_id) as client, \
            closed_loop(ros_context, {'mode': 'lockstep'}) as (plant, ctrl, p, c, obs):
        n = int(math.ceil(8 * p.forcing_period / DT))
        assert wait_until(lambda: plant.k >= 200)
        before = {node: client.get_parameters(node, ns) for node, ns in names.items()}
        for node, values in bad.items():
            results = client.set_parameters(node, **values)
            assert all(not ok and reason for ok, reason in results.values()), results
        after = {node: client.get_parameters(node, ns) for node, ns in names.items()}
        assert wait_until(lambda: plant.k >= n)
        assert wait_until(lambda: max(by_step(obs.states), default=-1) >= n)
        assert ctrl.changes == [] and plant.stats['restarts'] == 0
    assert after == before
    ref = solve(p, c, t_end=n * DT, control='sampled')
    x, _, _ = complete(by_step(obs.states), n)
    assert np.max(np.abs(x - ref.x)) <= 1e-12


def test_poor_scenario_behaves_as_offline(ros_context):
    periods = 20
    with closed_loop(ros_context, {'mode': 'lockstep'}, name='poor') as (
            plant, ctrl, p, c, obs):
        n = int(math.ceil(periods * p.forcing_period / DT))
        assert wait_until(lambda: plant.k >= n)
        assert wait_until(lambda: max(by_step(obs.states), default=-1) >= n)
        status = plant.status
    ref = solve(p, c, t_end=n * DT, control='sampled')
    x, _, _ = complete(by_step(obs.states), n)
    assert np.max(np.abs(x - ref.x)) <= 1e-12
    # With the study's parameters the offline solution does not diverge: the equilibrium is
    # unstable and x grows into a large limit cycle (|x| ~ 22). The loop does exactly that.
    assert ref.status == 'finished' and status == 'running'
    per = int(round(p.forcing_period / DT))
    first, last = np.ptp(ref.x[:per]) / 2, np.ptp(ref.x[-per:]) / 2
    assert np.ptp(x[-per:]) / 2 == pytest.approx(last, abs=1e-9)
    assert last > 10.0 * first


def test_divergence_is_detected_reported_and_never_published(ros_context, domain_id):
    limit = 10.0                                      # the poor case passes |x| = 10 ...
    with RosClient(domain_id) as client:
        client.subscribe(topics.DIAGNOSTICS)
        with closed_loop(ros_context, {'mode': 'lockstep', 'model': {'x_limit': limit}},
                         name='poor') as (plant, ctrl, p, c, obs):
            ref = solve(p, c, t_end=200.0, control='sampled')
            assert ref.status == 'diverged'           # ... so offline stops, at this step:
            assert wait_until(lambda: plant.status == 'diverged')
            k_div = plant.k
            assert wait_until(lambda: any(
                s.level == conversions.ERROR and 'diverged' in s.message
                for _, m in client.snapshot(topics.DIAGNOSTICS) for s in m.status))
            time.sleep(0.3)
            assert plant.k == k_div
    assert k_div == len(ref.t) - 1
    xs = np.array([[m.position[0], m.velocity[0], m.effort[0]] for _, m in obs.states])
    assert np.all(np.isfinite(xs)) and np.max(np.abs(xs[:, 0])) <= limit
    assert max(by_step(obs.states)) == k_div
    x, _, _ = complete(by_step(obs.states), k_div)
    assert np.max(np.abs(x - ref.x)) <= 1e-12


def test_killed_controller_falls_back_to_zero_force_and_resumes(domain_id):
    rate, timeout = 250.0, 0.3
    with Bringup('baseline', mode='realtime', rate_hz=rate, domain_id=domain_id,
                 plant_params={'command_timeout': timeout}, stop_with_parent=True) as loop, \
            RosClient(domain_id) as client:
        client.subscribe(topics.STATE)
        got = _diag_values(client, timeout=60.0, predicate=lambda s: s.level == conversions.OK
                           and 'running' in s.message)
        assert got is not None, loop.alive()
        assert wait_until(lambda: any(m.effort[0] != 0.0
                                      for _, m in client.snapshot(topics.STATE)))
        loop.kill('controller')
        killed = time.monotonic()

        def first_zero():
            return next((t for t, m in client.snapshot(topics.STATE) if t > killed
                         and m.effort[0] == 0.0),
                        None)

        assert wait_until(lambda: first_zero() is not None, timeout=10.0)
        to_zero = first_zero() - killed
        status, values = _diag_values(client, predicate=lambda s: 'no force' in s.message)
        assert status.level == conversions.WARN
        step1 = int(values['step'])
        status, values = _diag_values(client, predicate=lambda s: 'no force' in s.message
                                      and int({kv.key: kv.value for kv in s.values}['step'])
                                      > step1)
        assert status is not None                         # it goes on stepping without forces
        loop.start_controller()
        back = _diag_values(client, timeout=60.0, predicate=lambda s: s.level == conversions.OK
                            and float({kv.key: kv.value for kv in s.values}[
                                'commands_taken']) > 0)
        assert back is not None
        resumed = [m.effort[0] for t, m in client.snapshot(topics.STATE)
                   if t > time.monotonic() - 0.5]
        assert resumed and any(u != 0.0 for u in resumed)
        codes = loop.stop()
    print(f'zero force {to_zero:.3f} s after the kill (command_timeout {timeout} s)')
    assert codes['plant'] == 0 and codes['controller'] == 0


def test_bringup_verb_records_the_run_from_the_start(tmp_path, domain_id):
    from gear_ros.io import bag_io
    from gear_ros.rosenv import ros_env
    out = tmp_path / 'run.mcap'
    cmd = [sys.executable, '-m', 'gear_ros.cli', 'bringup', '--scenario', 'baseline',
           '--mode', 'lockstep', '--duration', '20', '--record', str(out),
           '--log-dir', str(tmp_path / 'logs')]
    done = subprocess.run(cmd, env=ros_env(domain_id=domain_id), capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert f'ROS_DOMAIN_ID={domain_id}' in done.stdout
    steps = [conversions.step_index(conversions.ns_of(m.message.header.stamp), 0.01)
             for m in bag_io.iter_messages(str(out), topics=[topics.STATE])]
    # From t = 0 (the plant waited for the recorder); a recorder that falls more than the QoS
    # depth behind a lockstep burst can lose a few states (the writer keeps only the last 100).
    assert steps[0] == 0 and len(set(steps)) > 0.9 * (max(steps) + 1) and max(steps) > 0
    for argv, why in [(['--scenario', 'nope'], 'unknown scenario'),
                      (['--mode', 'lockstep', '--rate', '500'], 'realtime only'),
                      (['--record', str(tmp_path / 'x.txt')], 'must end in .mcap'),
                      (['--duration', '-1'], 'positive'),
                      (['--loop-cpus', '999'], 'not available'),
                      (['--loop-cpus', 'fast'], 'CPU numbers')]:
        bad = subprocess.run([sys.executable, '-m', 'gear_ros.cli', 'bringup', *argv],
                             env=ros_env(domain_id=domain_id), capture_output=True, text=True,
                             timeout=60)
        assert bad.returncode == 2 and why in bad.stderr, (argv, bad.stderr)
        assert len(bad.stderr.strip().splitlines()) == 1
    bad = subprocess.run([sys.executable, '-m', 'gear_ros.nodes.plant'],
                         env={**ros_env(domain_id=domain_id), 'GEAR_ROS_CPUS': '0,999'},
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        'plant: error: GEAR_ROS_CPUS=0,999: CPU 999 is not available to this process '
        f'(available: {",".join(map(str, sorted(os.sched_getaffinity(0))))})']


def test_lockstep_loop_with_the_lab_chains_equals_the_offline_loop(ros_context, tmp_path):
    # Sensor, actuator and load in the loop over DDS: the plant measures, the controller gets
    # only the measurement, the plant holds actuator + load; the same as solve_loop.
    from dataclasses import fields
    from gear_ros.loop.offline import solve_loop
    from gear_ros.loop.presets import preset
    sensor, actuator, load = preset('lab')
    chain_params = {'seed': 5}
    for prefix, params in (('sensor.', sensor), ('actuator.', actuator), ('load.', load)):
        chain_params.update({prefix + f.name: getattr(params, f.name) for f in fields(params)})
    with closed_loop(ros_context, {'mode': 'lockstep', **chain_params}) as (
            plant, ctrl, p, c, obs):
        n = int(math.ceil(6 * p.forcing_period / DT))
        assert wait_until(lambda: plant.k >= n)
        assert wait_until(lambda: max(by_step(obs.states), default=-1) >= n)
    ref = solve_loop(p, c, sensor, actuator, load, t_end=n * DT, seed=5)
    states = by_step(obs.states)
    x, v, effort = complete(states, n)
    assert np.array_equal(x, ref.x) and np.array_equal(v, ref.v)
    xm = np.array([states[k].position[1] for k in range(n + 1)])
    assert np.array_equal(xm, ref.x_measured) and not np.array_equal(xm, ref.x)
    assert np.array_equal(effort[1:], (ref.u_applied + ref.load)[:n])
    command = np.array([states[k + 1].effort[1] for k in range(n)])
    assert np.array_equal(command, ref.u_command[:n])
    applied = np.array([states[k + 1].effort[2] for k in range(n)])
    assert np.array_equal(applied, ref.u_applied[:n]) and not np.array_equal(applied, command)
    assert list(states[1].name) == [topics.JOINT_NAME, topics.MEASURED_JOINT,
                                    topics.ACTUATOR_JOINT]
    # The states as received, recorded raw (what the recorder writes), read back by the verbs.
    from gear_ros.cli import to_rerun
    from gear_ros.io import bag_io
    from gear_ros.io.state_series import read_state_series
    from rclpy.serialization import serialize_message
    path = tmp_path / 'lab.mcap'
    with bag_io.Ros2McapWriter(path) as w:
        w.add_topic(topics.STATE, to_rerun.JOINT_STATE)
        for k in range(n + 1):
            w.write(topics.STATE, serialize_message(states[k]), 1_000_000 * (k + 1))
    series = read_state_series(path)
    fast = to_rerun.read_run(path, 'rerun')
    for xm, ua in ((series.x_measured, series.u_applied), (fast.xm, fast.u_applied)):
        assert np.array_equal(xm, ref.x_measured) and np.array_equal(ua[1:], ref.u_applied[:n])


def test_a_stray_state_from_ros2_topic_pub_changes_nothing(ros_context):
    # The issue's `ros2 topic pub --once /gear/state ... {stamp: {sec: 10000}}`: a hand-made
    # state from another node while the loop runs. The controller follows its plant run and
    # ignores it (no back-fill, no restart), so the run stays the offline one.
    stray = rclpy.create_node('stray', context=ros_context)
    pub = stray.create_publisher(conversions.STATE_MSG, topics.STATE, GEAR_QOS)
    msg = conversions.STATE_MSG(position=[0.5], velocity=[0.0], effort=[0.0])
    msg.header.stamp.sec = 10000
    try:
        with closed_loop(ros_context, {'mode': 'lockstep'}) as (plant, ctrl, p, c, obs):
            n = int(math.ceil(6 * p.forcing_period / DT))
            assert wait_until(lambda: plant.k >= 200)
            commands = ctrl.stats['commands']
            pub.publish(msg)
            assert wait_until(lambda: ctrl.stats['foreign_states'] >= 1)
            assert wait_until(lambda: plant.k >= n)
            assert wait_until(lambda: n in by_step(obs.states))   # (the stray one is there)
            assert ctrl.stats['restarts'] == 0 and ctrl.stats['ahead_states'] == 0
            assert ctrl.stats['commands'] - commands < n     # one per step, nothing back-filled
    finally:
        stray.destroy_node()
    ref = solve(p, c, t_end=n * DT, control='sampled')
    x, _, _ = complete(by_step(obs.states), n)
    assert np.array_equal(x, ref.x)
