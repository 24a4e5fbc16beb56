"""Shared fixtures: one short simulated mission for the posterior's tests;
and the tests that share a module's fixture kept on one xdist worker."""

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


def pytest_collection_modifyitems(config, items):
    """The tests that share one of the module-scoped fixtures a test module
    names in ``XDIST_SHARED`` (the expensive ones: a Monte Carlo of Tables
    2-5, a simulated mission) are put in one ``xdist_group`` per module
    and fixture, so that under ``-n`` (pyproject's ``--dist loadgroup``)
    one worker builds the fixture once, instead of each worker that draws
    one of its tests building it again. Every other test is scheduled on
    its own; without ``-n`` the marks do nothing.

    Raises
    ------
    pytest.UsageError
        Where a name in ``XDIST_SHARED`` is not a fixture of its module
        (renamed or removed) or not module-scoped.
    """
    for item in items:
        module = getattr(item, "module", None)
        shared = getattr(module, "XDIST_SHARED", ())
        info = getattr(item, "_fixtureinfo", None)
        if not shared or info is None:
            continue
        path = item.nodeid.split("::")[0]
        used = []
        for name in shared:
            defs = info.name2fixturedefs.get(name) if name in info.names_closure else None
            if not hasattr(module, name) or (defs and defs[-1].scope != "module"):
                raise pytest.UsageError(f"{path}: XDIST_SHARED names {name!r}, not a "
                                        "module-scoped fixture of the module")
            if defs:
                used.append(name)
        if used:
            item.add_marker(pytest.mark.xdist_group(f"{path}::{used[0]}"))
