"""Shared fixtures: one short simulated mission for the posterior's tests."""

import pytest

from planck_bayes.mission.config import Config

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
