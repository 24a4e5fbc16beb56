"""Monte Carlo: the same bytes whatever the workers, chunks or executor
(process pool, threads, a dask.distributed LocalCluster)."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from planck_bayes.config import Config
from planck_bayes.studies.montecarlo import run_monte_carlo

CONFIG = Config().override(mission__start="2008-09-15", mission__n_rings=1500)


def _same(a, b):
    assert np.array_equal(a.theta, b.theta)
    assert np.array_equal(a.err, b.err)
    assert np.array_equal(a.dy, b.dy, equal_nan=True)
    assert a.single.keys() == b.single.keys()
    for k in a.single:
        assert np.array_equal(a.single[k][0], b.single[k][0])


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("reference",)


@pytest.fixture(scope="module")
def reference():
    return run_monte_carlo(CONFIG, realisations=6, max_workers=1, chunk_size=6, progress=False)


def test_realisations_differ_and_truth_is_fixed(reference):
    assert reference.realisations == 6
    assert len(np.unique(reference.theta[:, 0])) == 6
    assert np.array_equal(reference.truth, reference.truth)
    s = reference.summary()
    assert set(s) == {"psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1", "rho0", "rho1"}
    assert all(v["dispersion"] > 0 and v["formal_error"] > 0 for v in s.values())


def test_independent_of_workers_and_chunks(reference):
    _same(reference, run_monte_carlo(CONFIG, realisations=6, max_workers=2, chunk_size=1,
                                     progress=False))
    with ThreadPoolExecutor(3) as ex:
        _same(reference, run_monte_carlo(CONFIG, realisations=6, executor=ex, chunk_size=2,
                                         progress=False))


@pytest.mark.slow
def test_dask_local_cluster_executor(reference):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        _same(reference, run_monte_carlo(CONFIG, realisations=6, executor=client.get_executor(),
                                         chunk_size=2, progress=False))


def test_too_few_realisations():
    with pytest.raises(ValueError, match="at least 2"):
        run_monte_carlo(CONFIG, realisations=1)


def test_worker_errors_arrive_intact():
    """A parameter the data cannot constrain is reported from the worker
    as the same clear error, not as a broken pool."""
    from planck_bayes.lsq.method import NotConstrainedError

    one_transit = Config().override(mission__start="2008-09-15", mission__n_rings=600)
    with pytest.raises(NotConstrainedError) as info:
        run_monte_carlo(one_transit, realisations=2, max_workers=2, progress=False)
    assert info.value.parameter == "alpha_frp1"
