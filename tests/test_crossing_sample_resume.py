"""``sample`` of a crossing table keeps its chain in CHAINS_DIR/RUN.h5: a
rerun of the same inputs resumes it to the very chain of an uninterrupted
run, and a changed prior or detector set is refused, naming what changed."""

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
pytestmark = pytest.mark.slow  # three samplings of a short crossing table: 2-5 s each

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


def test_a_rerun_resumes_to_the_uninterrupted_chain(table, tmp_path):
    whole = _sampled(table, tmp_path / "whole", 40)
    first = _sampled(table, tmp_path / "resumed", 20)
    assert first.result.steps == 20 and first.h5_path.exists()
    resumed = _sampled(table, tmp_path / "resumed", 40)
    assert resumed.result.steps == whole.result.steps == 40
    assert np.array_equal(resumed.result.chain, whole.result.chain)
    assert np.array_equal(resumed.result.log_prob, whole.result.log_prob)
    assert np.array_equal(resumed.result.chain[:20], first.result.chain)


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


def test_the_command_writes_the_chain_and_resumes_it(table, tmp_path, capsys):
    chains = tmp_path / "c"
    argv = ["-q", "sample", str(table), "--chains-dir", str(chains), "--no-progress"]
    assert main([*argv, "--max-steps", "20"]) == 0
    assert (chains / "lb.h5").exists() and (chains / "lb.nc").exists()
    out = capsys.readouterr().out
    assert "20 steps" in out and "lb.h5" in out
    assert main([*argv, "--max-steps", "30"]) == 0
    assert "30 steps" in capsys.readouterr().out
