"""Sampling the posterior with emcee: HDF5 chains that survive
interruption, convergence by the integrated autocorrelation time, and the
result as arviz data.

The chain is written in chunks of ``check_every`` steps. Each chunk is run
on a copy of the chain file, which then replaces the file (a rename), so a
killed process leaves the last complete chunk readable and a rerun resumes
from it (emcee's random state is stored with every step, so a resumed run
gives the same chain as an uninterrupted one). A file written with other
settings is refused, naming the first difference.

Convergence: the chain must be longer than ``tau_factor`` times the largest
integrated autocorrelation time, and every tau must have changed by less
than ``tau_rtol`` (relative) since the previous check; at ``max_steps`` the
run stops with a warning if that is not met. Burn-in is ``2 tau_max``,
thinning ``tau_min / 2``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import emcee
import h5py
import numpy as np

from planck_bayes.errors import InputError

__all__ = ["SamplerSettings", "SamplerResult", "run_sampler", "initial_walkers",
           "ConvergenceWarning", "settings_difference"]


class ConvergenceWarning(UserWarning):
    """The chain reached ``max_steps`` before the convergence criterion."""


@dataclass(frozen=True)
class SamplerSettings:
    """How to sample (defaults in brackets).

    n_walkers [32] (raised to ``2 ndim + 2`` with a notice if too few for
    emcee), tau_factor [50], tau_rtol [0.01], max_steps [20000],
    check_every [250], seed [0].
    """

    n_walkers: int = 32
    tau_factor: float = 50.0
    tau_rtol: float = 0.01
    max_steps: int = 20000
    check_every: int = 250
    seed: int = 0


@dataclass
class SamplerResult:
    """A finished (or stopped) run.

    Attributes
    ----------
    chain : ndarray, shape (steps, walkers, ndim)
    log_prob : ndarray, shape (steps, walkers)
    acceptance : ndarray, shape (walkers,)
    tau : ndarray, shape (ndim,)
    converged : bool
    burn, thin : int
    names : list of str
    path : Path
    """

    chain: np.ndarray
    log_prob: np.ndarray
    acceptance: np.ndarray
    tau: np.ndarray
    converged: bool
    burn: int
    thin: int
    names: list
    path: Path
    history: list = field(default_factory=list)

    def samples(self) -> np.ndarray:
        """Post-burn-in, thinned samples, shape (draws, walkers, ndim)."""
        return self.chain[self.burn::self.thin]


def initial_walkers(center, cov, n_walkers, rng, log_prob, *, scale=0.5, tries=20):
    """Walkers drawn from N(center, scale^2 cov), redrawn until finite.

    Raises
    ------
    InputError
        If no finite log-probability is found around ``center``.
    """
    center = np.asarray(center, dtype=float)
    chol = np.linalg.cholesky(np.asarray(cov, dtype=float) + 1e-30 * np.eye(len(center)))
    p = center + scale * rng.standard_normal((n_walkers, len(center))) @ chol.T
    for _ in range(tries):
        lp = log_prob(p)
        bad = ~np.isfinite(lp)
        if not bad.any():
            return p
        p[bad] = center + scale * rng.standard_normal((bad.sum(), len(center))) @ chol.T
    raise InputError("start", center.tolist(), "no finite log-probability around the start point")


def settings_difference(stored: dict, current: dict):
    """The first key whose value differs, as (key, stored, current), or None."""
    for key in sorted(set(stored) | set(current)):
        if stored.get(key) != current.get(key):
            return key, stored.get(key), current.get(key)
    return None


def _read_settings(path: Path, group: str):
    with h5py.File(path, "r") as f:
        if group not in f:
            return None
        text = f[group].attrs.get("planck_bayes_settings")
        return None if text is None else json.loads(text)


def run_sampler(log_prob, center, cov, *, names, path, settings: SamplerSettings,
                identity: dict, progress=True, group="mcmc") -> SamplerResult:
    """Run (or resume) emcee until converged or ``max_steps``.

    Parameters
    ----------
    log_prob : callable
        Vectorised log-probability, (W, ndim) -> (W,).
    center, cov : ndarray
        Start point and covariance of the walkers (the least-squares
        solution and its covariance).
    names : list of str
    path : path
        The HDF5 chain file (emcee's layout, readable with
        ``emcee.backends.HDFBackend(path, read_only=True)``).
    settings : SamplerSettings
    identity : dict
        What defines the run (data, model switches, priors, parameters,
        walkers, seed): stored in the file; resuming with another identity
        is refused.

    Raises
    ------
    InputError
        Resuming a file written for another configuration.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ndim = len(names)
    n_walkers = settings.n_walkers
    if n_walkers < 2 * ndim + 2:
        n_walkers = 2 * ndim + 2
        if n_walkers % 2:
            n_walkers += 1
        warnings.warn(f"{settings.n_walkers} walkers are too few for {ndim} parameters "
                      f"(emcee needs at least 2 ndim); using {n_walkers}", UserWarning, stacklevel=2)
    ident = dict(identity, n_walkers=n_walkers, names=list(names), seed=settings.seed)
    ident = json.loads(json.dumps(ident))
    if path.exists():
        try:
            stored = _read_settings(path, group)
        except OSError as exc:
            raise InputError("chain file", str(path), f"not a readable HDF5 file ({exc})") from None
        if stored is not None:
            diff = settings_difference(stored, ident)
            if diff is not None:
                key, old, new = diff
                raise InputError(
                    "chain file", str(path),
                    f"written for another configuration: {key} was {old!r}, now {new!r} "
                    "(use another --run name, or delete the file)")
    rng = np.random.default_rng(np.random.SeedSequence(settings.seed))
    tau_prev = None
    history = []
    converged = False
    bar = _bar(settings.max_steps, progress)
    while True:
        done = _iteration(path, group)
        if bar is not None:
            bar.n = done
            bar.refresh()
        if done >= settings.max_steps:
            break
        n = min(settings.check_every, settings.max_steps - done)
        _run_chunk(path, group, log_prob, n, n_walkers, ndim, ident, rng, center, cov)
        backend = emcee.backends.HDFBackend(str(path), name=group, read_only=True)
        tau = backend.get_autocorr_time(tol=0)
        steps = backend.iteration
        history.append((steps, tau.copy()))
        if tau_prev is not None and np.all(np.isfinite(tau)):
            stable = np.all(np.abs(tau - tau_prev) < settings.tau_rtol * tau)
            if stable and steps > settings.tau_factor * np.max(tau):
                converged = True
                break
        tau_prev = tau
    if bar is not None:
        bar.n = _iteration(path, group)
        bar.close()
    backend = emcee.backends.HDFBackend(str(path), name=group, read_only=True)
    chain = backend.get_chain()
    tau = backend.get_autocorr_time(tol=0)
    if not converged:
        warnings.warn(
            f"not converged after {backend.iteration} steps: need more than "
            f"{settings.tau_factor:g} tau (tau_max = {np.max(tau):.0f}) and tau stable to "
            f"{settings.tau_rtol:g}; raise --max-steps", ConvergenceWarning, stacklevel=2)
    burn = int(min(2 * np.max(tau), 0.5 * len(chain)))
    thin = max(1, int(0.5 * np.min(tau)))
    return SamplerResult(chain=chain, log_prob=backend.get_log_prob(),
                         acceptance=backend.accepted / max(backend.iteration, 1), tau=tau,
                         converged=converged, burn=burn, thin=thin, names=list(names), path=path,
                         history=history)


def _bar(total, progress):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="emcee", unit="step")


def _iteration(path: Path, group: str) -> int:
    if not path.exists():
        return 0
    with h5py.File(path, "r") as f:
        return int(f[group].attrs["iteration"]) if group in f else 0


def _run_chunk(path, group, log_prob, n, n_walkers, ndim, ident, rng, center, cov):
    """n more steps on a copy of the file, then rename it over the file."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        if path.exists():
            shutil.copyfile(path, tmp)
        else:
            os.unlink(tmp)
        backend = emcee.backends.HDFBackend(tmp, name=group)
        fresh = not backend.initialized or backend.iteration == 0
        sampler = emcee.EnsembleSampler(n_walkers, ndim, log_prob, vectorize=True, backend=backend)
        if fresh:
            backend.reset(n_walkers, ndim)
            seed = int(rng.integers(2**32 - 1))
            sampler.random_state = np.random.RandomState(seed).get_state()
            start = initial_walkers(center, cov, n_walkers, rng, log_prob)
        else:
            start = None
        with h5py.File(tmp, "a") as f:
            f[group].attrs["planck_bayes_settings"] = json.dumps(ident, sort_keys=True)
        sampler.run_mcmc(start if fresh else backend.get_last_sample(), n, progress=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
