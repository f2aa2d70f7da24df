"""Maps on a Dask LocalCluster: the local result bit for bit; a killed worker loses nothing."""
import os
import signal
import threading
import time

from gear_ros.core import load_scenario
from gear_ros.core import maps
import numpy as np
import pytest

distributed = pytest.importorskip('distributed')


@pytest.fixture(scope='module')
def client():
    cluster = maps.local_cluster(2)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def _spec(n=4, periods=40, task_points=1):
    plant, ctrl = load_scenario('baseline')
    return maps.MapSpec.build(plant, ctrl, [('g1', np.linspace(-0.3, 0.3, n)),
                                            ('sigma', [-0.05, 0.0])],
                              task_points=task_points, min_periods=20, max_periods=periods)


def _same(a, b):
    return all(np.array_equal(a[k], b[k], equal_nan=True) for k in maps.QUANTITIES)


def test_two_worker_cluster_equals_the_local_run(tmp_path, client):
    spec = _spec()
    local = maps.run_map(spec, tmp_path / 'local.zarr', workers=1).read()
    dask = maps.run_map(spec, tmp_path / 'dask.zarr', client=client).read()
    assert _same(local, dask)
    info = client.scheduler_info()['workers']
    assert len(info) == 2 and all(w['host'] == '127.0.0.1' for w in info.values())


def test_a_worker_killed_mid_map_loses_nothing(tmp_path, client):
    spec = _spec(n=8, periods=120)
    local = maps.run_map(spec, tmp_path / 'local.zarr', workers=1).read()
    killed = []
    stop = threading.Event()

    def kill_a_busy_worker():
        """SIGKILL the first worker seen running a map task (polls the scheduler)."""
        while not stop.is_set():
            busy = {w: keys for w, keys in client.processing().items()
                    if any('gear-map' in str(k) for k in keys)}
            if busy:
                victim = sorted(busy)[0]
                pid = client.run(os.getpid, workers=[victim])[victim]
                os.kill(pid, signal.SIGKILL)
                killed.append((victim, len(busy[victim])))
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    killer.start()
    seen = []
    try:
        store = maps.run_map(spec, tmp_path / 'dask.zarr', client=client,
                             on_task=lambda task, done, total: seen.append(done))
    finally:
        stop.set()
        killer.join(timeout=30)
    assert killed and killed[0][1] >= 1                     # killed while running a task
    assert seen[-1] == len(spec.tasks()) and store.done_mask().all()
    assert _same(local, store.read())


def test_a_running_scheduler_by_address(tmp_path, client):
    spec = _spec(n=2)
    address = client.scheduler.address
    assert address.startswith('tcp://127.0.0.1:')
    local = maps.run_map(spec, tmp_path / 'local.zarr', workers=1).read()
    remote = maps.run_map(spec, tmp_path / 'tcp.zarr', scheduler=address).read()
    assert _same(local, remote)
