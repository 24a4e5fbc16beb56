"""Sampling the posterior with emcee, in memory, until converged.

:func:`sample` runs emcee in chunks of ``check_every`` steps, in memory,
and checks convergence after each chunk. With a
:class:`~planck_bayes.bayes.sampling.backend.ChainFile` every chunk is then appended
to an HDF5 file with the state a resume needs (emcee's random state, the
convergence checks), so a run stopped by ``max_steps``, killed, or stopped
by a full disk resumes where it was and ends at the same step with the same
chain as an uninterrupted run; a finished run is read back without touching
the file (its checksums verified: planck_bayes/bayes/sampling/backend.py).
Without a backend nothing touches the disk.

Convergence, checked when the step count ``N`` is a multiple of
``check_every`` (so at the same steps whether resumed or not), with tau
the integrated autocorrelation time of each parameter (emcee's estimator,
over the whole chain, averaged over walkers):

1. ``N > tau_factor * max(tau)`` (``tau_factor = 50``, emcee's advice for
   a tau estimate to be trusted);
2. the effective sample size of every parameter after burn-in,
   ``walkers * (N - burn) / tau``, is at least ``min_ess`` (1000);
3. every tau has changed by less than ``tau_rtol`` (5 %) of itself since
   the previous check. The estimate of tau itself has a statistical error of
   about 10 % at 50 tau with 32 walkers (Sokal's ``sqrt(2 (2M + 1) / n)``
   with a window ``M = 5 tau``), and the check-to-check change about a third
   of that; 5 % catches a tau still growing with the chain (a transient) but
   is met by a stationary one, where 1 % was met only by chance.

The proposal (``move``) is by default emcee's differential evolution
(``DEMove``): on the six globals of the default mission, a near-Gaussian
posterior, its tau is about 20 steps against 60 for the stretch move, with
the same posterior.

At ``max_steps`` the run stops with a :class:`ConvergenceWarning` (and
a stop at a step that is not a check does not check). Burn-in is
``2 max(tau)`` (at most half the chain), thinning ``min(tau) / 2``: samples
spaced by half the shortest tau, which keeps nearly all the information.
"""

from __future__ import annotations

import logging
import signal
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import emcee
import numpy as np

from planck_bayes.bayes.sampling.backend import ChainFile, Checkpoint, identity_difference
from planck_bayes.errors import InputError
from planck_bayes.config import SamplingConfig

log = logging.getLogger(__name__)

__all__ = ["SamplerResult", "sample", "run_steps", "autocorrelation_time", "initial_walkers",
           "ConvergenceWarning", "settings_difference", "burn_thin"]

settings_difference = identity_difference


class ConvergenceWarning(UserWarning):
    """The chain reached ``max_steps`` before the convergence criterion."""


@dataclass
class SamplerResult:
    """A finished (or stopped) run.

    Attributes
    ----------
    chain : ndarray, shape (steps, walkers, ndim)
    log_prob : ndarray, shape (steps, walkers)
    acceptance : ndarray, shape (walkers,)
        Fraction of accepted proposals per walker.
    tau : ndarray, shape (ndim,)
        Integrated autocorrelation time [steps] at the last check (if
        converged) or of the whole chain.
    converged : bool
    burn, thin : int
        Burn-in [steps] and thinning of :meth:`samples`.
    names : list of str
    path : Path or None
        The chain file (None in memory).
    history : list of (int, ndarray)
        Step count and tau of each convergence check.
    ess : ndarray, shape (ndim,)
        ``walkers * (steps - burn) / tau``.
    """

    chain: np.ndarray
    log_prob: np.ndarray
    acceptance: np.ndarray
    tau: np.ndarray
    converged: bool
    burn: int
    thin: int
    names: list
    path: Path | None = None
    history: list = field(default_factory=list)
    ess: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.chain)

    def samples(self) -> np.ndarray:
        """Post-burn-in, thinned samples, shape (draws, walkers, ndim)."""
        return self.chain[self.burn::self.thin]

    def to_inference_data(self, **extra):
        """arviz data of :meth:`samples` (``extra``: ``observed``, ``attrs``,
        see :func:`planck_bayes.bayes.sampling.inference.to_inference_data`)."""
        from planck_bayes.bayes.sampling.inference import to_inference_data

        extra.setdefault("tau", self.tau)
        extra.setdefault("steps", np.arange(len(self.chain))[self.burn::self.thin])
        return to_inference_data(self.samples(), self.log_prob[self.burn::self.thin],
                                 self.acceptance, self.names, **extra)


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


def burn_thin(tau, steps: int) -> tuple[int, int]:
    """Burn-in ``ceil(2 max tau)`` (at most half the chain), thinning
    ``max(1, floor(min tau / 2))``."""
    tau = np.asarray(tau, dtype=float)
    if not np.any(np.isfinite(tau)):
        return steps // 2, 1
    burn = int(min(np.ceil(2 * np.nanmax(tau)), steps // 2))
    return burn, max(1, int(0.5 * np.nanmin(tau)))


def _ess(tau, steps, walkers):
    burn, _ = burn_thin(tau, steps)
    return walkers * (steps - burn) / np.asarray(tau, dtype=float)


def _converged(settings: SamplingConfig, tau, tau_prev, steps, walkers) -> bool:
    if tau_prev is None or not np.all(np.isfinite(tau)):
        return False
    return bool(steps > settings.tau_factor * np.max(tau)
                and np.min(_ess(tau, steps, walkers)) >= settings.min_ess
                and np.all(np.abs(tau - tau_prev) < settings.tau_rtol * tau))


def _moves(move: str):
    """emcee's proposal: ``"de"``, differential evolution (``DEMove``), or
    ``"stretch"``, emcee's default. (Not the mixture with ``DESnookerMove``
    of emcee's documentation: with it the standard deviations of a 6-D
    Gaussian came out 5 % low, persistently, over 6000 steps.)"""
    if move == "stretch":
        return None
    if move == "de":
        return emcee.moves.DEMove()
    raise InputError("sampling.move", move, 'must be "de" or "stretch"')


def _walkers(requested, ndim):
    if requested >= 2 * ndim + 2:
        return requested
    n = 2 * ndim + 2
    warnings.warn(f"{requested} walkers are too few for {ndim} parameters "
                  f"(emcee needs at least 2 ndim); using {n}", UserWarning, stacklevel=3)
    return n


class _DeferredInterrupt:
    """Ctrl-C during sampling, taken at the next checkpoint.

    A KeyboardInterrupt raised inside the log-probability would pass
    through emcee's wrapper, which prints its own traceback; so the first
    SIGINT only sets a flag, and :meth:`check` raises KeyboardInterrupt
    after the current chunk of steps is saved (a second SIGINT raises at
    once). Only in the main thread, where signal handlers can be set.
    """

    def __init__(self):
        self.flag = False
        self.installed = threading.current_thread() is threading.main_thread()
        if self.installed:
            self.previous = signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum, frame):
        if self.flag:
            raise KeyboardInterrupt
        self.flag = True

    def check(self):
        if self.flag:
            raise KeyboardInterrupt

    def restore(self):
        if self.installed:
            previous = signal.default_int_handler if self.previous is None else self.previous
            signal.signal(signal.SIGINT, previous)
            self.installed = False


def sample(log_prob, start, cov, *, names=None, settings: SamplingConfig | None = None,
           seed: int = 0, backend: ChainFile | None = None, progress: bool = False,
           max_steps: int | None = None) -> SamplerResult:
    """Run emcee until converged or ``max_steps`` (module docstring).

    Parameters
    ----------
    log_prob : callable
        Vectorised log-probability, (W, ndim) -> (W,), e.g. a
        :class:`~planck_bayes.bayes.posterior.density.Posterior`; its ``names`` are
        used when ``names`` is not given.
    start : ndarray, shape (ndim,)
        Centre of the walkers' start (e.g. the least-squares solution).
    cov : ndarray, shape (ndim, ndim)
        Covariance about it; walkers start from N(start, cov / 4).
    names : list of str, optional
    settings : SamplingConfig, optional
        The ``[sampling]`` section (default: its defaults).
    seed : int
        Seeds the start and emcee's random state.
    backend : ChainFile, optional
        Where the chain is kept and resumed from.
    progress : bool
        A progress bar (tqdm).
    max_steps : int, optional
        Overrides ``settings.max_steps`` (not part of the run's identity:
        raising it continues a stopped run).

    Returns
    -------
    SamplerResult

    Raises
    ------
    InputError
        A chain file written for another configuration, or not a chain.

    Warns
    -----
    ConvergenceWarning
        Stopped at ``max_steps`` before converging.
    """
    settings = SamplingConfig() if settings is None else settings
    names = list(getattr(log_prob, "names", None) if names is None else names)
    ndim = len(names)
    max_steps = settings.max_steps if max_steps is None else int(max_steps)
    walkers = _walkers(settings.n_walkers, ndim)
    run_identity = {
        "names": names, "n_walkers": walkers, "seed": int(seed),
        "tau_factor": settings.tau_factor, "tau_rtol": settings.tau_rtol,
        "min_ess": settings.min_ess, "check_every": settings.check_every,
        "move": settings.move,
    }
    stored = backend.read(run_identity) if backend is not None else None
    sampler = emcee.EnsembleSampler(walkers, ndim, log_prob, vectorize=True,
                                    moves=_moves(settings.move))
    # emcee wraps the log-probability to pickle its args (there are none here)
    # and prints a traceback for anything it raises, a second Ctrl-C's
    # KeyboardInterrupt included: called directly, the interrupt is one line
    if getattr(sampler.log_prob_fn, "f", None) is log_prob and not (
            getattr(sampler.log_prob_fn, "args", None) or getattr(sampler.log_prob_fn, "kwargs", None)):
        sampler.log_prob_fn = log_prob
    if stored is None:
        rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
        emcee_seed = int(rng.integers(2**32 - 1))
        coords = initial_walkers(start, cov, walkers, rng, log_prob)
        state = emcee.State(coords, random_state=np.random.RandomState(emcee_seed).get_state())
        chunks, lps = [], []
        point = Checkpoint(steps=0, accepted=np.zeros(walkers), random_state=state.random_state)
    else:
        chain, lp, point = stored
        state = emcee.State(chain[-1], log_prob=lp[-1], random_state=point.random_state)
        chunks, lps = [chain], [lp]
    bar = _bar(max_steps, point.steps, progress)
    interrupt = _DeferredInterrupt()
    try:
        while not point.converged and point.steps < max_steps:
            n = min(settings.check_every - point.steps % settings.check_every,
                    max_steps - point.steps)
            sampler.reset()
            state = sampler.run_mcmc(state, n, progress=False)
            chunks.append(sampler.get_chain())
            lps.append(sampler.get_log_prob())
            point = Checkpoint(steps=point.steps + n,
                               accepted=point.accepted + sampler.backend.accepted,
                               random_state=state.random_state, history=list(point.history))
            if point.steps % settings.check_every == 0:
                chunks = [np.concatenate(chunks)]
                tau = emcee.autocorr.integrated_time(chunks[0], tol=0, quiet=True)
                prev = point.history[-1][1] if point.history else None
                point.history.append((point.steps, tau))
                point.converged = _converged(settings, tau, prev, point.steps, walkers)
                log.debug("step %d: tau max %.1f steps (%.1f tau in the chain), acceptance %.2f%s",
                          point.steps, float(np.max(tau)), point.steps / float(np.max(tau)),
                          float(np.mean(point.accepted)) / point.steps,
                          ", converged" if point.converged else "")
            if backend is not None:
                backend.append(chunks[-1][-n:], lps[-1][-n:], point)
            if bar is not None:
                bar.update(n)
            interrupt.check()  # after the chunk is saved: a rerun resumes from here
    finally:
        interrupt.restore()
        if bar is not None:
            bar.close()
    chain = np.concatenate(chunks) if chunks else np.empty((0, walkers, ndim))
    lp = np.concatenate(lps) if lps else np.empty((0, walkers))
    if point.converged:
        tau = point.history[-1][1]
    else:
        tau = emcee.autocorr.integrated_time(chain, tol=0, quiet=True)
        _warn_unconverged(settings, tau, point, walkers)
    burn, thin = burn_thin(tau, len(chain))
    return SamplerResult(chain=chain, log_prob=lp, acceptance=point.accepted / max(point.steps, 1),
                         tau=tau, converged=point.converged, burn=burn, thin=thin, names=names,
                         path=None if backend is None else backend.path, history=point.history,
                         ess=_ess(tau, len(chain), walkers))


def run_steps(log_prob, start, cov, *, steps: int, walkers: int, rng, move: str = "de",
              scale: float = 0.5) -> np.ndarray:
    """A fixed number of emcee steps, no convergence rule and no file: the
    short chains of ``validate`` and the coverage benchmark.

    The walkers start from N(start, scale^2 cov) (:func:`initial_walkers`),
    then emcee's random state is seeded from the next draw of ``rng``.

    Returns
    -------
    ndarray, shape (steps, walkers, ndim)
    """
    p0 = initial_walkers(start, cov, walkers, rng, log_prob, scale=scale)
    state = emcee.State(p0, random_state=np.random.RandomState(
        int(rng.integers(2**32 - 1))).get_state())
    sampler = emcee.EnsembleSampler(walkers, p0.shape[1], log_prob, vectorize=True,
                                    moves=_moves(move))
    sampler.run_mcmc(state, steps, progress=False)
    return sampler.get_chain()


def autocorrelation_time(chain) -> np.ndarray:
    """emcee's integrated autocorrelation time of each parameter, without
    its warning that a short chain's estimate is rough (for a chain whose
    tau is a check on record, not a convergence test)."""
    emcee_log = logging.getLogger("emcee")
    level = emcee_log.level
    emcee_log.setLevel(logging.ERROR)
    try:
        return emcee.autocorr.integrated_time(chain, quiet=True)
    finally:
        emcee_log.setLevel(level)


def _warn_unconverged(settings, tau, point, walkers):
    n = point.steps
    change = "n/a"
    if len(point.history) >= 2:
        a, b = point.history[-2][1], point.history[-1][1]
        change = f"{np.max(np.abs(b - a) / b):.3f}"
    warnings.warn(
        f"not converged after {n} steps: need more than {settings.tau_factor:g} tau "
        f"(now {n / np.max(tau):.0f}), ESS >= {settings.min_ess:g} "
        f"(now {np.min(_ess(tau, n, walkers)):.0f}) and tau stable to {settings.tau_rtol:g} "
        f"(last change {change}); raise --max-steps", ConvergenceWarning, stacklevel=3)


def _bar(total, done, progress):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=done, desc="emcee", unit="step")
