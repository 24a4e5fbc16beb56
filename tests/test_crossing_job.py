"""The job on a crossing table: ``sample`` keeps its chain in
CHAINS_DIR/RUN.h5 -- a rerun of the same inputs resumes it to the very
chain of an uninterrupted run, a changed prior or detector set is refused,
naming what changed -- and the truth it reports is in the posterior's
gauge."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from planck_bayes.bayes.crossing_job import file_sha256, sample_crossing_posterior
from planck_bayes.cli import main
from planck_bayes.errors import InputError

ROOT = Path(__file__).resolve().parent.parent
#: two days of examples/litebird.toml (Mars, about 30 crossings)
SHORT = ["--config", str(ROOT / "examples" / "litebird.toml"), "--rings", "48"]


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    out = tmp_path_factory.mktemp("crossings") / "lb.ecsv"
    assert main(["-q", "simulate", *SHORT, "-o", str(out)]) == 0
    return out


def _sampled(table, chains_dir, max_steps, config=None, **kw):
    from planck_bayes.simulation.crossing_mission import read_crossings

    crossings, mission_config, truth = read_crossings(table)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # not converged in so few steps
        return sample_crossing_posterior(crossings, config or mission_config,
                                         table_sha256=file_sha256(table), truth=truth, run="r",
                                         chains_dir=chains_dir, max_steps=max_steps, **kw)


@pytest.mark.slow  # samplings of a short crossing table: 2-5 s
def test_a_rerun_resumes_to_the_uninterrupted_chain(table, tmp_path):
    whole = _sampled(table, tmp_path / "whole", 40)
    first = _sampled(table, tmp_path / "resumed", 20)
    assert first.result.steps == 20 and first.h5_path.exists()
    resumed = _sampled(table, tmp_path / "resumed", 40)
    assert resumed.result.steps == whole.result.steps == 40
    assert np.array_equal(resumed.result.chain, whole.result.chain)
    assert np.array_equal(resumed.result.log_prob, whole.result.log_prob)
    assert np.array_equal(resumed.result.chain[:20], first.result.chain)


@pytest.mark.slow  # samplings of a short crossing table: 2-5 s
def test_a_changed_prior_or_detector_set_is_refused(table, tmp_path):
    from dataclasses import replace

    from planck_bayes.simulation.crossing_mission import read_crossings

    _sampled(table, tmp_path, 10)
    _, config, _ = read_crossings(table)
    wider = replace(config, priors=replace(config.priors, global_sd_arcsec=2 * config.priors.global_sd_arcsec))
    with pytest.raises(InputError, match="global_sd_arcsec"):
        _sampled(table, tmp_path, 20, config=wider)
    names = list(np.asarray(read_crossings(table)[0].focal_plane.names).astype(str))
    with pytest.raises(InputError, match="detectors"):
        _sampled(table, tmp_path, 20, detectors=names[:1])


@pytest.mark.slow  # samplings of a short crossing table: 2-5 s
def test_the_command_writes_the_chain_and_resumes_it(table, tmp_path, capsys):
    chains = tmp_path / "c"
    argv = ["-q", "sample", str(table), "--chains-dir", str(chains), "--no-progress"]
    assert main([*argv, "--max-steps", "20"]) == 0
    assert (chains / "lb.h5").exists() and (chains / "lb.nc").exists()
    out = capsys.readouterr().out
    assert "20 steps" in out and "lb.h5" in out
    assert main([*argv, "--max-steps", "30"]) == 0
    assert "30 steps" in capsys.readouterr().out


def test_the_truth_is_reported_in_the_posteriors_gauge():
    """Every detector of tests/_crossing_cases.py sampled (the gauge prior
    on), a truth whose offsets share a 20 arcsec shift along x and -12
    across: carried into the gauge, the truth is within 4 sd of the mode in
    every parameter; as simulated, it is not (the shift sits in the globals
    of the posterior's mean focal plane)."""
    from _crossing_cases import focal_plane, simulate

    from planck_bayes.bayes.crossing_job import _truth_arcsec
    from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
    from planck_bayes.model.geometry import CalibrationParameters
    from planck_bayes.simulation.crossings import CrossingTruth
    from planck_bayes.units import ARCSEC

    fp = focal_plane()
    rng = np.random.default_rng(8)
    cal = CalibrationParameters.from_arcsec(psi_ref0=30, psi_ref1=-8, alpha_frp0=-20,
                                            alpha_frp1=6, rho0=50, rho1=10)
    dx = (20 + 3 * rng.standard_normal(len(fp))) * ARCSEC
    dy = (-12 + 3 * rng.standard_normal(len(fp))) * ARCSEC
    sim = simulate(2, CrossingTruth(cal, dx, dy))
    names = tuple(fp.names)
    post = CrossingPosterior(sim.crossings, detectors=names)
    assert post.gauge is not None
    x, _ = post.mode()
    post = post.recentred(x)
    mode, cov = post.mode()
    sd = np.sqrt(np.diag(cov))
    truth = {"calibration_arcsec": {f"{n}_arcsec": v for n, v in
                                    zip(CalibrationParameters.NAMES, cal.as_vector() / ARCSEC)},
             "detector_offsets_arcsec": {d: (a / ARCSEC, b / ARCSEC)
                                         for d, a, b in zip(names, dx, dy)}}
    gauged = _truth_arcsec(truth, post)
    z = (mode - np.array([gauged[n] for n in post.names])) / sd
    assert np.all(np.abs(z) < 4), dict(zip(post.names, z.round(2)))
    raw = np.concatenate([cal.as_vector(), np.column_stack([dx, dy]).ravel()]) / ARCSEC
    assert np.max(np.abs((mode - raw) / sd)) > 4
