"""Shared fixtures: one short simulated mission for the posterior's tests."""

import pytest

from planck_bayes.config import Config

# a short mission: the autumn 2008 transit of Jupiter and Neptune's
SHORT = Config().override(mission__start="2008-09-15", mission__n_rings=1500)


@pytest.fixture(scope="session")
def short_mission():
    """(prepared mission, observations, least-squares result) of SHORT."""
    from planck_bayes.detections.observations import Observations
    from planck_bayes.lsq.method import solve
    from planck_bayes.simulation.simulator import prepare, simulate

    prep = prepare(SHORT)
    sim = simulate(SHORT, prepared=prep)
    obs = Observations.from_simulation(sim)
    return prep, obs, solve(obs, focal_plane=False)


def realistic_beams():
    """examples/realistic.toml's real beams alone: its ``[beams]`` and
    ``[priors.beams]``, with ``[noise]``, ``[drift]``, ``[truth]``
    ``drift_arcsec`` and the noise keys of ``[priors]`` (widths,
    hyperparameters, ring gain, amplitude floor, drift prior) at their
    defaults: the real beams alone, the instrument of the beam tests and of
    docs/robustness.md's figures (the file also switches the pointing noise
    and a non-linear drift on)."""
    from dataclasses import replace
    from pathlib import Path

    from planck_bayes.config import (DriftConfig, NoiseConfig, PriorsConfig,
                                             load_config)

    cfg = load_config(Path(__file__).resolve().parents[1] / "examples" / "realistic.toml")
    return replace(cfg, noise=NoiseConfig(), drift=DriftConfig(),
                   truth=replace(cfg.truth, drift_arcsec=Config().truth.drift_arcsec),
                   priors=replace(PriorsConfig(), beams=cfg.priors.beams))
