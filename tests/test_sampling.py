"""Sampling: resume gives the same chain, other settings are refused, a
killed chunk leaves the file readable, too few walkers are raised, and
the sampler recovers a known Gaussian (with a negative control)."""

import emcee
import numpy as np
import pytest

from planck_bayes.errors import InputError
from planck_bayes.bayes.inference import load_netcdf, save_netcdf, summary, to_inference_data
from planck_bayes.bayes.sampling import ConvergenceWarning, SamplerSettings, run_sampler

MEAN = np.array([1.0, -2.0, 0.5])
SD = np.array([0.1, 2.0, 0.01])


def gaussian(p):
    return -0.5 * np.sum(((np.atleast_2d(p) - MEAN) / SD) ** 2, axis=1)


def run(path, max_steps, *, identity=None, n_walkers=12, **kw):
    settings = SamplerSettings(n_walkers=n_walkers, max_steps=max_steps, check_every=100, seed=3,
                               **kw)
    return run_sampler(gaussian, MEAN + 0.1 * SD, np.diag(SD**2), names=["a", "b", "c"], path=path,
                       settings=settings, identity=identity or {"data": "toy"}, progress=False)


def test_resume_gives_the_same_chain(tmp_path):
    with pytest.warns(ConvergenceWarning):
        whole = run(tmp_path / "a.h5", 600)
    with pytest.warns(ConvergenceWarning):
        run(tmp_path / "b.h5", 300)
    with pytest.warns(ConvergenceWarning):
        resumed = run(tmp_path / "b.h5", 600)
    assert whole.chain.shape == (600, 12, 3)
    assert np.array_equal(whole.chain, resumed.chain)
    assert np.array_equal(whole.log_prob, resumed.log_prob)
    # emcee's own reader reads the file
    assert emcee.backends.HDFBackend(str(tmp_path / "a.h5"), read_only=True).iteration == 600


def test_other_configuration_refused(tmp_path):
    with pytest.warns(ConvergenceWarning):
        run(tmp_path / "a.h5", 200)
    with pytest.raises(InputError, match="data was 'toy', now 'other'"):
        run(tmp_path / "a.h5", 400, identity={"data": "other"})


def test_killed_chunk_leaves_file_readable(tmp_path, monkeypatch):
    with pytest.warns(ConvergenceWarning):
        run(tmp_path / "a.h5", 200)
    real = emcee.EnsembleSampler.run_mcmc

    def dies(self, *a, **k):
        real(self, a[0], 10, **{x: v for x, v in k.items() if x != "progress"})
        raise KeyboardInterrupt

    monkeypatch.setattr(emcee.EnsembleSampler, "run_mcmc", dies)
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "a.h5", 400)
    monkeypatch.undo()
    b = emcee.backends.HDFBackend(str(tmp_path / "a.h5"), read_only=True)
    assert b.iteration == 200 and b.get_chain().shape == (200, 12, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.h5"]


def test_too_few_walkers_raised_with_a_notice(tmp_path):
    with pytest.warns(UserWarning, match="too few"):
        r = run(tmp_path / "a.h5", 100, n_walkers=4)
    assert r.chain.shape[1] >= 8


def test_recovers_a_gaussian_and_negative_control(tmp_path):
    """Mean and sd of a known Gaussian within 4 Monte Carlo errors; the same
    test against a wrong sd must fail."""
    r = run(tmp_path / "a.h5", 4000, n_walkers=16, tau_factor=30, tau_rtol=0.05)
    assert r.converged
    x = r.samples().reshape(-1, 3)
    ess = x.shape[0] * r.thin / np.max(r.tau)
    err_mean = SD / np.sqrt(ess)
    err_sd = SD / np.sqrt(2 * ess)
    assert np.all(np.abs(x.mean(0) - MEAN) < 4 * err_mean)
    assert np.all(np.abs(x.std(0) - SD) < 4 * err_sd)
    assert not np.all(np.abs(x.std(0) - 1.2 * SD) < 4 * err_sd)
    idata = to_inference_data(r.samples(), r.log_prob[r.burn::r.thin], r.acceptance, r.names,
                              tau=r.tau, attrs={"truth": "none"})
    path = save_netcdf(idata, tmp_path / "a.nc")
    rows = summary(load_netcdf(path), truth={"a": 1.0})
    assert [row["parameter"] for row in rows] == ["a", "b", "c"]
    assert rows[0]["truth"] == 1.0 and rows[0]["hdi_low"] < 1.0 < rows[0]["hdi_high"]
    assert all(row["r_hat"] < 1.05 and row["ess_bulk"] > 200 for row in rows)
