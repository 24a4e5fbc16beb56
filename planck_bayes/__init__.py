"""planck_bayes: geometric calibration of a spinning CMB satellite from
planet transits (Harrison & van Leeuwen), by the paper's least squares and
by Bayesian inference.

The public API, imported on first use::

    Config, load_config                       configuration (TOML)
    RingTable                                 the mission layer: a ring table and its planets
    read_attitude, observer_of                a mission's attitude table; its [orbit] observer
    simulate, read_simulation                 detection lists
    Observations                              detections joined with their ring table
    solve, solve_single_transit               the paper's least squares
    run_monte_carlo                           its Monte Carlo
    Posterior, build_posterior                the posterior (and its least-squares start)
    ForwardExpansion, RingNoise               its stand-in model and noise operator
    MarginalOffsets                           the whole focal plane, offsets marginalised
    to_posterior_gauge                        a truth carried into the posterior's gauge
    sample, ChainFile                         emcee in memory; the resumable chain file
    sample_posterior                          the job: detections in, chains and arviz out
    corner_plot, trace_plot                   figures of a run
    coverage                                  coverage over noise realisations of one truth
    run_validation, ValidationOptions         simulation-based calibration (planck-bayes validate)
    forecast, Grid                            mission planning: expected posterior sd over a grid
"""

__version__ = "0.1.0"

_API = {
    "Config": "config.loader", "load_config": "config.loader",
    "RingTable": "mission.rings",
    "read_attitude": "mission.attitude", "observer_of": "mission.orbit",
    "simulate": "simulation.simulator", "read_simulation": "simulation.storage",
    "Observations": "detections.observations",
    "solve": "lsq.method", "solve_single_transit": "lsq.method",
    "run_monte_carlo": "studies.montecarlo",
    "Posterior": "bayes.posterior.density", "MarginalOffsets": "bayes.posterior.marginal",
    "build_posterior": "bayes.job", "ForwardExpansion": "bayes.model.surrogate",
    "RingNoise": "bayes.noise.operator", "corner_plot": "bayes.sampling.plots", "trace_plot": "bayes.sampling.plots",
    "sample": "bayes.sampling.driver", "ChainFile": "bayes.sampling.backend",
    "sample_posterior": "bayes.job", "to_posterior_gauge": "bayes.model.gauge",
    "coverage": "studies.coverage",
    "run_validation": "studies.validation_run", "ValidationOptions": "studies.validate",
    "forecast": "studies.forecast", "Grid": "studies.forecast",
}

__all__ = ["__version__", *_API]


def __getattr__(name):
    if name in _API:
        import importlib

        return getattr(importlib.import_module(f".{_API[name]}", __name__), name)
    raise AttributeError(f"module 'planck_bayes' has no attribute {name!r}")
