"""Batches, tuning and sweeps on a Dask cluster equal the local results.

Dask is a test dependency (the ``test`` extra installs it): without it these tests fail.
"""

from __future__ import annotations

import numpy as np
import pytest
from dask.distributed import Client, LocalCluster

import tdeadrc
from tdeadrc.sim.executor import DaskExecutor
from tdeadrc.studies.sweep import sweep
from tdeadrc.studies.tune import tune


@pytest.fixture(scope="module")
def client():
    # threads in this process, reached over TCP on loopback (so it has a tcp:// address)
    cluster = LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                           protocol="tcp", host="127.0.0.1", scheduler_port=0,
                           dashboard_address=None)
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


def _same(a, b):
    assert np.array_equal(a.values, b.values)
    assert np.array_equal(a.valid, b.valid) and np.array_equal(a.status, b.status)
    assert np.array_equal(a.steps, b.steps)
    assert np.array_equal(a.metrics, b.metrics, equal_nan=True)
    assert a.metric_names == b.metric_names and a.errors == b.errors


def test_batch_on_dask_equals_local(client, paper_scenario):
    scn = paper_scenario("paper-4.2")
    params = {"eta": [0.001, 0.01, 2.0, 0.1, 0.5, 0.001, 0.02],
              "tau_s": [0.1, 0.1, 0.1, 0.11, 0.1, 0.12, 0.1],
              "c": [0.7645, 0.8, 0.7645, 0.7, -1.0, 0.7645, 0.9]}
    local = tdeadrc.simulate_batch(scn, params, controller="TDE-PESO-ADRC", keep="y",
                                   on_invalid="mark")
    remote = tdeadrc.simulate_batch(scn, params, controller="TDE-PESO-ADRC", keep="y",
                                    on_invalid="mark", executor=client, chunk_size=3)
    _same(local, remote)
    assert np.array_equal(local.y, remote.y)
    assert local.status_names()[2] == "diverged" and not local.valid[4]


def test_scheduler_address_and_tuning(client, paper_scenario):
    scn = paper_scenario("paper-4.1")
    kw = dict(controller="ADRC-DI", seed=3, maxiter=3, popsize=5)
    bounds = {"c": (0.3, 1.5), "h1": (0.3, 2.0), "g0": (0.1, 0.6)}
    local = tune(scn, bounds, **kw)
    with DaskExecutor(client.scheduler.address, chunk_size=4) as ex:
        remote = tune(scn, bounds, executor=ex, **kw)
        assert ex.client is not None
    assert ex.client is None                     # a client made from an address is closed
    assert local.best == remote.best and local.objective == remote.objective
    assert [h["best"] for h in local.history] == [h["best"] for h in remote.history]
    ga_l = tune(scn, bounds, method="ga", **{**kw, "popsize": 12})
    ga_r = tune(scn, bounds, method="ga", executor=client, **{**kw, "popsize": 12})
    assert ga_l.best == ga_r.best


def test_sweep_on_dask_equals_local(client, paper_scenario):
    scn = paper_scenario("paper-4.1")
    grid = ["eta=1e-3:1:4:log", "L=0.001,0.003"]
    local = sweep(scn, grid, controllers=["TDE-ADRC", "TDE-PESO-ADRC"])
    remote = sweep(scn, grid, controllers=["TDE-ADRC", "TDE-PESO-ADRC"], executor=client)
    for c in local.controllers:
        _same(local.batches[c], remote.batches[c])
    assert local.rows() == remote.rows()


def test_nonlinear_plant_batch_on_dask_equals_local(client):
    # the pendulum's compiled loop is built from its expressions on the worker side too
    scn = tdeadrc.load_scenario("plant-pendulum", ["simulation.t_final=2.0"])
    params = {"plant.params.l": [0.4, 0.5, 0.6, 0.7]}
    local = tdeadrc.simulate_batch(scn, params, controller="TDE-ADRC", keep="y")
    remote = tdeadrc.simulate_batch(scn, params, controller="TDE-ADRC", keep="y",
                                    executor=client, chunk_size=2)
    _same(local, remote)
    assert np.array_equal(local.y, remote.y)
