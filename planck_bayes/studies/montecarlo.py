"""Monte Carlo of the least-squares method: R noise realisations of one
mission, through any :class:`concurrent.futures.Executor`.

Realisation ``k`` is seeded by the ``k``-th child of
``SeedSequence(config.seed).spawn(R)`` (the truth stays that of
``config.seed``), so the results do not depend on how many workers ran
them, nor in which order they finished. Realisations are sent to the
executor in chunks; each worker process prepares the mission (ephemeris,
candidates) once and keeps it.

A process pool is the default; a ``dask.distributed`` client's
``get_executor()`` or ``mpi4py.futures.MPIPoolExecutor`` work unchanged.
"""

from __future__ import annotations

import json
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass

import numpy as np

from planck_bayes._executors import executor_workers, process_pool
from planck_bayes._threads import blas_threads, fixed_blas_threads
from planck_bayes.config import Config
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.lsq.method import solve, solve_single_transit
from planck_bayes.detections.observations import Observations
from planck_bayes.simulation.simulator import prepare, simulate

__all__ = ["MonteCarloResult", "run_monte_carlo", "realisation", "map_realisations", "per_config"]

NAMES = CalibrationParameters.NAMES
SINGLE_NAMES = ("psi_ref0", "alpha_frp0", "rho0")

_PREPARED: dict = {}


def per_config(store: dict, config: Config, build):
    """``build(config)``, kept in ``store`` for the last configuration seen
    (a worker process runs many realisations of one configuration)."""
    key = json.dumps(config.to_dict(), sort_keys=True)
    if key not in store:
        store.clear()
        store[key] = build(config)
    return store[key]


def _prepared(config: Config):
    return per_config(_PREPARED, config, prepare)


def realisation(config: Config, seed: np.random.SeedSequence, *, single_transit: bool = True,
                bias=None, correct_diameter: bool = False) -> dict:
    """Simulate and solve one noise realisation.

    Returns
    -------
    dict
        ``theta``, ``err`` (shape (6,), rad), ``converged``, ``dx``,
        ``dy``, ``dx_err``, ``dy_err`` (shape (n_det,), rad) and, if
        ``single_transit``, ``single`` = {transit key: (estimates, errors)}
        for psi_ref0, alpha_frp0, rho0, the key being ``planet#k`` for the
        k-th transit of that planet.
    """
    prep = _prepared(config)
    sim = simulate(config, prepared=prep, noise_seed=seed)
    obs = Observations.from_simulation(sim, focal_plane=prep.geometry.focal_plane)
    res = solve(obs, bias=bias, correct_diameter=correct_diameter)
    out = {
        "theta": res.calibration.as_vector(),
        "err": np.array([res.errors[n] for n in NAMES]),
        "cov": res.covariance,
        "converged": res.converged,
        "dx": res.focal_plane.dx, "dy": res.focal_plane.dy,
        "dx_err": res.focal_plane.dx_err, "dy_err": res.focal_plane.dy_err,
    }
    if single_transit:
        single, seen = {}, {}
        for k, planet in enumerate(obs.transit_planet):
            seen[planet] = seen.get(planet, 0) + 1
            r = solve_single_transit(obs, k, correct_diameter=correct_diameter)
            single[f"{planet}#{seen[planet]}"] = (
                np.array([getattr(r.calibration, n) for n in SINGLE_NAMES]),
                np.array([r.errors[n] for n in SINGLE_NAMES]),
            )
        out["single"] = single
    return out


def _chunk(fn, config_dict: dict, indices, seeds, options, blas: int):
    """One task: realisations ``indices`` with the parent's BLAS thread
    count ``blas`` (:mod:`planck_bayes._threads`)."""
    config = Config.from_dict(config_dict)
    with fixed_blas_threads(blas):
        return [(i, fn(config, s, **options)) for i, s in zip(indices, seeds)]


def map_realisations(fn, config: Config, realisations: int, options: dict, *,
                     executor: Executor | None = None, max_workers: int | None = None,
                     chunk_size: int | None = None, progress: bool = True,
                     description: str = "realisations") -> list:
    """``[fn(config, seed_k, **options) for k in range(R)]`` through an executor.

    ``seed_k`` is the k-th child of ``SeedSequence(config.seed).spawn(R)``;
    realisations go out in chunks (default about four per worker) and come
    back in order, whatever the executor (default: a process pool of
    ``max_workers``) and however many workers ran them; the chunks follow
    the executor's number of workers
    (:func:`~planck_bayes._executors.executor_workers`). ``fn`` must be a
    module-level function (it is pickled).
    """
    seeds = np.random.SeedSequence(config.seed).spawn(realisations)
    workers = executor_workers(executor, max_workers)
    if chunk_size is None:
        chunk_size = max(1, min(25, realisations // (4 * workers) or 1))
    chunks = [list(range(i, min(i + chunk_size, realisations)))
              for i in range(0, realisations, chunk_size)]
    own = executor is None
    if own:
        executor = process_pool(workers)
    results: list = [None] * realisations
    cfg = config.to_dict()
    try:
        blas = blas_threads()
        futures = [executor.submit(_chunk, fn, cfg, idx, [seeds[i] for i in idx], options, blas)
                   for idx in chunks]
        bar = _progress(realisations, description) if progress else None
        for fut in as_completed(futures):
            done = fut.result()
            for i, r in done:
                results[i] = r
            if bar is not None:
                bar.update(len(done))
        if bar is not None:
            bar.close()
    finally:
        if own:
            executor.shutdown(cancel_futures=True)
    return results


@dataclass(frozen=True)
class MonteCarloResult:
    """Realisations of the least-squares solution.

    Attributes
    ----------
    config : Config
    truth : ndarray, shape (6,) [rad]
    theta, err : ndarray, shape (R, 6) [rad]
        Estimates and formal errors, in :data:`NAMES` order.
    cov : ndarray, shape (R, 6, 6) [rad^2]
        Formal covariance of each realisation.
    converged : ndarray of bool, shape (R,)
    detectors : ndarray of str, shape (D,)
    true_dx, true_dy : ndarray, shape (D,) [rad]
    dx, dy, dx_err, dy_err : ndarray, shape (R, D) [rad]
    single : dict
        ``{transit key: (estimates (R, 3), errors (R, 3))}`` for
        psi_ref0, alpha_frp0, rho0 (instantaneous values).
    """

    config: Config
    truth: np.ndarray
    theta: np.ndarray
    err: np.ndarray
    cov: np.ndarray
    converged: np.ndarray
    detectors: np.ndarray
    true_dx: np.ndarray
    true_dy: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dx_err: np.ndarray
    dy_err: np.ndarray
    single: dict

    @property
    def realisations(self) -> int:
        return len(self.theta)

    def summary(self) -> dict:
        """Per parameter: mean, bias (mean - truth), dispersion and mean
        formal error [rad]."""
        return {
            n: {"mean": float(self.theta[:, k].mean()),
                "bias": float(self.theta[:, k].mean() - self.truth[k]),
                "dispersion": float(self.theta[:, k].std(ddof=1)),
                "formal_error": float(self.err[:, k].mean())}
            for k, n in enumerate(NAMES)
        }

    def covariance(self) -> np.ndarray:
        """Dispersion covariance of the six estimates, shape (6, 6) [rad^2]."""
        return np.cov(self.theta, rowvar=False)

    def formal_covariance(self) -> np.ndarray:
        """Mean formal covariance over the realisations, shape (6, 6)
        [rad^2] (block-diagonal: the phase and boresight fits are apart)."""
        return self.cov.mean(axis=0)


def run_monte_carlo(config: Config, *, realisations: int = 500, executor: Executor | None = None,
                    max_workers: int | None = None, chunk_size: int | None = None,
                    single_transit: bool = True, bias=None, correct_diameter: bool = False,
                    progress: bool = True,
                    description: str = "Monte Carlo") -> MonteCarloResult:
    """Run R realisations of simulate-then-solve.

    Parameters
    ----------
    config : Config
    realisations : int
        R (the paper: 500).
    executor : concurrent.futures.Executor, optional
        Default: a process pool of ``max_workers`` (default: all cores).
    chunk_size : int, optional
        Realisations per task (default: about four tasks per worker).
    single_transit : bool
        Also solve each transit alone (Table 2).
    bias : ndarray, shape (D, 2), optional
        Focal-plane bias to subtract (see :func:`planck_bayes.lsq.method.solve`).
    correct_diameter : bool
        Take the planet's changing diameter out of the cross-scan fits
        (not the paper's method; see :func:`planck_bayes.lsq.method.solve`).
    progress : bool
        A progress bar on standard error.

    Raises
    ------
    ValueError
        For ``realisations < 2``.
    """
    if realisations < 2:
        raise ValueError("realisations must be at least 2 to measure a dispersion")
    options = {"single_transit": single_transit, "bias": bias,
               "correct_diameter": correct_diameter}
    results = map_realisations(realisation, config, realisations, options, executor=executor,
                               max_workers=max_workers, chunk_size=chunk_size,
                               progress=progress, description=description)
    return _collect(config, results)


def _progress(total, description):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=description, unit="real", leave=False)


def _collect(config: Config, results) -> MonteCarloResult:
    prep = _prepared(config)
    truth = prep.truth
    single = {}
    keys = sorted({k for r in results for k in r.get("single", {})},
                  key=lambda k: (k.split("#")[0], int(k.split("#")[1])))
    for key in keys:
        rows = [r["single"][key] for r in results if key in r.get("single", {})]
        single[key] = (np.array([a for a, _ in rows]), np.array([b for _, b in rows]))
    stack = lambda name: np.array([r[name] for r in results])  # noqa: E731
    return MonteCarloResult(
        config=config, truth=truth.calibration.as_vector(),
        theta=stack("theta"), err=stack("err"), cov=stack("cov"), converged=stack("converged"),
        detectors=np.asarray(truth.detectors), true_dx=truth.dx, true_dy=truth.dy,
        dx=stack("dx"), dy=stack("dy"), dx_err=stack("dx_err"), dy_err=stack("dy_err"),
        single=single,
    )
