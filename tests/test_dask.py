"""Sweeps on a Dask cluster (a LocalCluster with 2 workers) give the local results."""

import numpy as np
import pytest

import jbr
from jbr.metrics import METRIC_NAMES

distributed = pytest.importorskip("distributed")  # the [dask] extra; installed by [test]


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=50)  # any free port: a
                                       # dashboard already on 8787 is no failure
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


AXES = dict(p_feed=[jbr.psig(18), jbr.psig(30), jbr.psig(45)], frequency=[5.0, 7.0])


@pytest.fixture(scope="module")
def local():
    return jbr.sweep(n_cycles=5, progress=False, **AXES)


@pytest.mark.parametrize("how", ["client", "executor"])
def test_dask_sweep_identical_to_local(client, local, how):
    ex = client if how == "client" else client.get_executor()
    remote = jbr.sweep(n_cycles=5, progress=False, executor=ex, chunk_size=2, **AXES)
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(remote[k].values, local[k].values)
    assert bool(remote["success"].all())


def test_dask_operating_map_identical_to_local(client):
    kw = dict(frequency=[6.0, 7.0], m_load=[3.0], n_cycles=5, p_range=(jbr.psig(10), jbr.psig(60)),
              tol=jbr.psig(1.0), progress=False)
    a = jbr.operating_map(**kw)
    b = jbr.operating_map(executor=client, **kw)
    np.testing.assert_array_equal(a["p_feed_min"].values, b["p_feed_min"].values)
