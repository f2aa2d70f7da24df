"""
Local only means local only: no DDS socket answers from beyond loopback (issue 11, finding 4).

A network namespace joined to this one by a veth pair stands for another host: addresses in a
private /30 that exist only between the two ends, and its own ``/dev/shm`` (another host shares
no memory). A gear_ros node (the controller) runs here with the default environment
(:func:`gear_ros.rosenv.ros_env`); a peer in the namespace names this end as its static peer
(``ROS_STATIC_PEERS``) and tries to list the nodes and ``set_parameters``, as the finding's
``ros2 param set /gear_controller g1 0.5`` did. With the defaults it must not reach the node;
with the documented opt-out (``GEAR_ROS_NETWORK=hosts``) it must, which shows that the test
can fail. Both ends keep discovery off the real network (LOCALHOST here, the namespace has no
other interface). Needs root and ``ip netns``; skipped with the reason otherwise. The
namespace and the veth pair are removed in a ``finally``.
"""
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

from gear_ros import rosenv
from gear_ros.bringup import RosClient
import pytest

from support import wait_until

PEER = Path(__file__).with_name('netns_peer.py')
OCTET = 4 * (os.getpid() % 60)                  # a /30 of our own in 10.213.7.0/24
HERE, THERE = f'10.213.7.{OCTET + 1}', f'10.213.7.{OCTET + 2}'
NS = f'gear_net_{os.getpid()}'
VETH_HERE, VETH_THERE = f'gh{os.getpid()}'[:15], f'gt{os.getpid()}'[:15]


def ip(*args, ns=None):
    cmd = (['ip', 'netns', 'exec', ns, 'ip'] if ns else ['ip']) + list(args)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=30)


def _cannot_run():
    if os.geteuid() != 0:
        return 'needs root (ip netns add)'
    if shutil.which('ip') is None:
        return 'needs the ip command (iproute2)'
    probe = ip('netns', 'add', f'{NS}_probe')
    if probe.returncode:
        return f'ip netns add failed: {probe.stderr.strip()}'
    ip('netns', 'del', f'{NS}_probe')
    return None


@pytest.fixture(scope='module')
def namespace():
    """Yield the namespace's name once the veth pair is up; remove both in any case."""
    reason = _cannot_run()
    if reason:
        pytest.skip(reason)
    try:
        for args, ns in [(('netns', 'add', NS), None),
                         (('link', 'add', VETH_HERE, 'type', 'veth', 'peer', 'name',
                           VETH_THERE), None),
                         (('link', 'set', VETH_THERE, 'netns', NS), None),
                         (('addr', 'add', f'{HERE}/30', 'dev', VETH_HERE), None),
                         (('link', 'set', VETH_HERE, 'up'), None),
                         (('addr', 'add', f'{THERE}/30', 'dev', VETH_THERE), NS),
                         (('link', 'set', VETH_THERE, 'up'), NS),
                         (('link', 'set', 'lo', 'up'), NS)]:
            res = ip(*args, ns=ns)
            if res.returncode:
                pytest.skip(f'ip {" ".join(args)}: {res.stderr.strip()}')
        ping = subprocess.run(['ip', 'netns', 'exec', NS, 'ping', '-c', '1', '-W', '5', HERE],
                              capture_output=True, text=True, timeout=30)
        assert ping.returncode == 0 or shutil.which('ping') is None, ping.stdout + ping.stderr
        yield NS
    finally:
        ip('netns', 'del', NS)                   # takes the veth pair with it
        ip('link', 'del', VETH_HERE)             # in case it was never moved


def clean_env(**extra):
    """Return this process's environment without any DDS profile, plus ``extra``."""
    env = {k: v for k, v in os.environ.items()
           if k not in rosenv.PROFILE_VARS + (rosenv.NETWORK_VAR, 'ROS_STATIC_PEERS')}
    env.update(extra)
    return env


def run_peer(ns, domain_id, seconds):
    """Run the stranger in ``ns`` with its own /dev/shm; return its JSON answer."""
    env = clean_env(ROS_DOMAIN_ID=str(domain_id), ROS_STATIC_PEERS=HERE,
                    ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    script = 'mount -t tmpfs -o size=64m tmpfs /dev/shm && exec "$@"'
    res = subprocess.run(['ip', 'netns', 'exec', ns, 'sh', '-c', script, 'sh', sys.executable,
                          str(PEER), str(seconds)],
                         env=env, capture_output=True, text=True, timeout=seconds + 120)
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith('{')]
    assert res.returncode == 0 and lines, res.stdout + res.stderr
    return json.loads(lines[-1])


def start_controller(env, domain_id):
    proc = subprocess.Popen([sys.executable, '-m', 'gear_ros.nodes.controller', '--ros-args',
                             '--log-level', 'warn'],
                            env=rosenv.ros_env(base=env, domain_id=domain_id),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    with RosClient(domain_id=domain_id, name='gear_netns_check') as client:
        def reachable():
            assert proc.poll() is None, proc.stdout.read()
            try:
                return 'g1' in client.get_parameters('gear_controller', ['g1'], timeout=2.0)
            except TimeoutError:
                return False
        assert wait_until(reachable, timeout=120.0, poll=0.5), 'controller not up locally'
    return proc


def stop(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_defaults_keep_the_node_out_of_reach(namespace, domain_id):
    env = clean_env(ROS_AUTOMATIC_DISCOVERY_RANGE='')        # empty counts as unset
    assert rosenv.ros_env(base=env)['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    proc = start_controller(env, domain_id)
    try:
        answer = run_peer(namespace, domain_id, seconds=20.0)
    finally:
        stop(proc)
    assert answer == {'found': False, 'set': None}


def test_opt_out_reaches_the_node(namespace, domain_id):
    env = clean_env(GEAR_ROS_NETWORK='hosts', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    assert not any(v in rosenv.ros_env(base=env) for v in rosenv.PROFILE_VARS)
    proc = start_controller(env, domain_id)
    try:
        answer = run_peer(namespace, domain_id, seconds=90.0)
    finally:
        stop(proc)
    assert answer['set'] is True, answer
