"""The Bayesian job on a crossing table (a continuous scan): the crossing
posterior's mode and Laplace covariance, then emcee from that Gaussian
until converged, its chain kept in ``chains/RUN.h5`` (resumed by a rerun of
the same inputs and settings, as the ring job's) and the arviz data in
``chains/RUN.nc``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
from planck_bayes.bayes.sampling.backend import ChainFile
from planck_bayes.bayes.sampling.driver import SamplerResult, sample
from planck_bayes.bayes.sampling.inference import save_netcdf, summary
from planck_bayes.config import Config
from planck_bayes.units import ARCSEC

__all__ = ["CrossingRun", "attitude_sha256", "crossing_chain_identity", "file_sha256",
           "sample_crossing_posterior"]


@dataclass
class CrossingRun:
    """What :func:`sample_crossing_posterior` produced."""

    idata: object
    result: SamplerResult
    posterior: CrossingPosterior
    #: The Laplace approximation at the mode [arcsec], (ndim,) and (ndim,).
    mode: np.ndarray
    sd: np.ndarray
    h5_path: Path
    nc_path: Path

    def summary(self) -> list[dict]:
        """One row per parameter, with the Laplace mode and sd beside emcee's."""
        rows = summary(self.idata)
        for r, m, s in zip(rows, self.mode, self.sd):
            r["laplace_mode"], r["laplace_sd"] = float(m), float(s)
        return rows


def crossing_chain_identity(table_sha256: str, config: Config, *, detectors,
                            ring_errors: bool) -> dict:
    """What the crossing posterior depends on, as a chain file's identity
    (the sampler adds its settings): the crossing table's digest (which
    carries the mission), the ``[priors]`` in full, the sampled detectors
    and the ring-error switch."""
    return {"crossing_table_sha256": str(table_sha256),
            "priors": json.loads(json.dumps(dataclasses.asdict(config.priors), default=str)),
            "detectors": list(detectors), "ring_errors": bool(ring_errors)}


def attitude_sha256(crossings) -> str:
    """Digest of the crossings' attitude where it is a stream (its time
    stamps, quaternions and the crossings' epochs on it); ``"law"`` where it
    is the scanning law's, which the table's mission fixes."""
    from planck_bayes.model.local_attitude import StreamAttitude

    a = crossings.attitude
    if not isinstance(a, StreamAttitude):
        return "law"
    h = hashlib.sha256()
    for arr in (a.times_s, a.quaternions, a.epoch_s):
        h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    return h.hexdigest()[:16]


def file_sha256(path) -> str:
    """The first 16 hex digits of the SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def _truth_arcsec(truth: dict | None, post) -> dict | None:
    """The crossing table's truth for the posterior's parameters [arcsec].
    Under the gauge prior (every detector sampled: ``post.gauge`` not None)
    it is carried into the posterior's gauge first
    (:func:`~planck_bayes.bayes.model.gauge.to_posterior_gauge`: the
    sampled offsets' mean and rotation moved into the globals); otherwise
    as simulated."""
    if truth is None:
        return None
    cal, offs = truth["calibration_arcsec"], truth["detector_offsets_arcsec"]
    detectors = list(post.detectors)
    globals_ = np.array([float(cal[f"{n}_arcsec"]) for n in post.names[:6]])
    dx = np.array([float(offs[d][0]) for d in detectors])
    dy = np.array([float(offs[d][1]) for d in detectors])
    if post.gauge is not None:
        from planck_bayes.bayes.model.gauge import to_posterior_gauge
        from planck_bayes.model.geometry import CalibrationParameters

        fp = post.obs.focal_plane
        calibration = CalibrationParameters.from_arcsec(**dict(zip(post.names[:6], globals_)))
        gauged = to_posterior_gauge(calibration, dx * ARCSEC, dy * ARCSEC, x=fp.x[post.sampled],
                                    y=fp.y[post.sampled], gauge=post.gauge,
                                    boresight=post.obs.boresight, clock=post.obs.clock)
        globals_ = gauged.calibration.as_vector() / ARCSEC
        dx, dy = gauged.dx / ARCSEC, gauged.dy / ARCSEC
    out = dict(zip(post.names[:6], map(float, globals_)))
    for d, a, b in zip(detectors, dx, dy):
        out[f"dx[{d}]"], out[f"dy[{d}]"] = float(a), float(b)
    return out


def sample_crossing_posterior(crossings, config: Config, *, table_sha256: str, truth=None,
                              run: str = "run", chains_dir="chains", detectors=(),
                              ring_errors: bool = True, seed: int | None = None,
                              progress: bool = False, max_steps: int | None = None) -> CrossingRun:
    """Sample the posterior of a crossing list; write RUN.h5 and RUN.nc.

    Parameters
    ----------
    crossings : CrossingList
    config : Config
        Its ``[priors]``, ``[sampling]`` and seed are used.
    table_sha256 : str
        Digest of the crossing table (:func:`file_sha256`): with the
        priors, detectors and settings, the chain's identity.
    truth : dict, optional
        The table's truth (``read_crossings``'), for the summary's column.
    run, chains_dir : str, path
        ``chains_dir/run.h5`` and ``.nc``.
    detectors : sequence of str
        Whose offsets are sampled.
    ring_errors : bool
        The noise operator's nuisances marginalised (False: independent).
    seed : int, optional
        The sampler's seed (default ``config.seed``).
    progress : bool
    max_steps : int, optional
        Overrides ``sampling.max_steps`` (raising it continues a stopped run).

    Raises
    ------
    InputError
        RUN.h5 holds a chain of other inputs or settings, or is not a chain.
    """
    post = CrossingPosterior(crossings, detectors=tuple(detectors), priors=config.priors,
                             ring_errors=ring_errors)
    x, _ = post.mode()
    post = post.recentred(x)
    mode, cov = post.mode()
    seed = config.seed if seed is None else int(seed)
    identity = crossing_chain_identity(table_sha256, config, detectors=detectors,
                                       ring_errors=ring_errors)
    identity["attitude_sha256"] = attitude_sha256(crossings)
    chains_dir = Path(chains_dir)
    h5 = chains_dir / f"{run}.h5"
    result = sample(post, mode, cov, names=post.names, settings=config.sampling, seed=seed,
                    backend=ChainFile(h5, identity), progress=progress, max_steps=max_steps)
    sd = np.sqrt(np.diag(cov))
    idata = result.to_inference_data(parameter_data={
        "truth": _truth_arcsec(truth, post),
        "laplace_mode": dict(zip(post.names, mode)), "laplace_sd": dict(zip(post.names, sd))})
    nc = save_netcdf(idata, chains_dir / f"{run}.nc")
    return CrossingRun(idata=idata, result=result, posterior=post, mode=mode, sd=sd,
                       h5_path=h5, nc_path=nc)
