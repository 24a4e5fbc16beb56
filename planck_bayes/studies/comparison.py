"""The posterior of a run against the paper's least squares and the paper.

One study (layer 5 of the README's Layout): the posterior sd of each global
from a run's InferenceData, beside the least squares' formal error, the
least squares' dispersion over a Monte Carlo of the run's own mission, and
the paper's Table 3 figure for the mission's scanning strategy. ``compare``
and ``reproduce`` print it.
"""

from __future__ import annotations

import json

import numpy as np

__all__ = ["posterior_against_lsq"]


def posterior_against_lsq(nc_path, *, realisations: int, workers: int | None = None,
                          progress: bool = False, executor=None) -> list[dict]:
    """One row per global of the run in ``nc_path`` (a RUN.nc of ``sample``).

    Parameters
    ----------
    nc_path : path-like
        The run's InferenceData; it must hold the configuration and the
        least squares' covariance (``sample`` writes both).
    realisations : int
        Of the least-squares Monte Carlo on the run's mission.
    workers, executor, progress
        As :func:`planck_bayes.studies.montecarlo.run_monte_carlo` takes them.

    Returns
    -------
    list of dict
        ``parameter``, ``posterior_sd``, ``lsq_formal_error``,
        ``lsq_mc_dispersion`` and ``paper`` (Table 3), all in arcsec (the
        drifts' over the mission).
    """
    from planck_bayes.bayes.sampling.inference import load_netcdf, summary
    from planck_bayes.studies.montecarlo import NAMES, run_monte_carlo
    from planck_bayes.studies.tables import PAPER_TABLE3
    from planck_bayes.config import Config
    from planck_bayes.units import ARCSEC

    idata = load_netcdf(nc_path, require=("config", "lsq_covariance_arcsec2"))
    posterior = {r["parameter"]: r for r in summary(idata)}
    attrs = idata.posterior.attrs
    config = Config.from_dict(json.loads(attrs["config"]))
    cov = np.array(json.loads(attrs["lsq_covariance_arcsec2"]))
    mc = run_monte_carlo(config, realisations=realisations, max_workers=workers,
                         executor=executor, single_transit=False, progress=progress,
                         description="least-squares Monte Carlo")
    strategy = config.mission.strategy
    return [{"parameter": name,
             "posterior_sd": posterior[name]["sd"],
             "lsq_formal_error": float(np.sqrt(cov[k, k])),
             "lsq_mc_dispersion": float(mc.theta[:, k].std(ddof=1) / ARCSEC),
             "paper": PAPER_TABLE3[name][strategy]}
            for k, name in enumerate(NAMES)]
