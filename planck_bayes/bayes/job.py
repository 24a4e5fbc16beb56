"""The Bayesian job, end to end: a detection list in, chains and arviz data
out. Least squares gives the sampler's start and the first reference
point of the posterior, which is then rebuilt about its own mode; emcee
samples it (planck_bayes/bayes/sampling/driver.py); the result is saved as
``chains/RUN.h5`` (the emcee chain) and ``chains/RUN.nc`` (arviz).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planck_bayes._threads import with_fixed_blas_threads
from planck_bayes.config import Config
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.bayes.sampling.inference import (save_netcdf, summary, to_inference_data, transit_groups,
                                         width_rows)
from planck_bayes.bayes.posterior.density import GLOBAL_NAMES, Posterior, noise_options
from planck_bayes.errors import FitError, FitWarning, InputError
from planck_bayes.model.beams import nominal_beams
from planck_bayes.model.drift import DriftModel
from planck_bayes.lsq.method import LSQResult, solve
from planck_bayes.detections.observations import Observations
from planck_bayes.bayes.sampling.backend import ChainFile
from planck_bayes.bayes.sampling.driver import SamplerResult, sample
from planck_bayes.units import ARCSEC

log = logging.getLogger(__name__)

__all__ = ["PosteriorSetup", "PosteriorRun", "build_posterior", "find_mode", "ModeSearch",
           "chi2_limit", "fit_chi2",
           "sample_posterior", "truth_arcsec",
           "extended_by_default", "extended_model", "excluded", "ring_loglike_draws",
           "posterior_predictive",
           "detection_data", "data_drift", "chain_identity"]


@dataclass(frozen=True)
class PosteriorSetup:
    """What :func:`build_posterior` builds.

    Attributes
    ----------
    observations : Observations
    lsq : LSQResult
        The paper's least squares on the same detections.
    posterior : Posterior
        Rebuilt about its own mode.
    start : ndarray, shape (ndim,) [arcsec]
        The least-squares estimate in the posterior's parameters (the
        sampler's start).
    start_cov : ndarray, shape (ndim, ndim) [arcsec^2]
        Its covariance (the spread of the sampler's first walkers).
    beams : str
        The beam model used: "circular" or "extended".
    mode_shift : float
        How far the last rebuild moved the mode, in its Laplace sd (the
        largest over the parameters): below 0.5 when the rebuilds
        converged, larger when :data:`_RECENTRE_MAX` of them did not.
    chi2_per_dof : float
        The fit's goodness: ``r^T Pi r`` at the mode over its degrees of
        freedom (the phases and amplitudes less the groups' flat-prior
        amplitudes). About 1 when the model describes the detections
        (0.89-1.08 over 90 validation fits, benchmarks/fit_diagnostics.py);
        a mode far from the truth, or a model that does not describe the
        data (today's circular beams on real beams: 1.5e5), gives far more:
        beyond :func:`chi2_limit` the build is refused, or warned of.
    """

    observations: Observations
    lsq: LSQResult
    posterior: Posterior
    start: np.ndarray
    start_cov: np.ndarray
    beams: str = "circular"
    mode_shift: float = 0.0
    chi2_per_dof: float = float("nan")


@dataclass
class PosteriorRun:
    """What :func:`sample_posterior` produced."""

    idata: object
    result: SamplerResult
    lsq: LSQResult
    posterior: Posterior
    h5_path: Path
    nc_path: Path
    truth: dict | None
    #: The marginalised ring-error widths' posterior
    #: (:meth:`~planck_bayes.bayes.posterior.hyper.WidthMarginal.width_posterior`), or None.
    widths: dict | None = None

    def summary(self) -> list[dict]:
        """One row per parameter (:func:`~planck_bayes.bayes.sampling.inference.summary`),
        then one per marginalised width (:func:`~planck_bayes.bayes.sampling.inference.width_rows`)."""
        return summary(self.idata, truth=self.truth) + width_rows(self.idata)


def truth_arcsec(sim, names, drift=None, *, posterior=None) -> dict | None:
    """The simulation's truth for the parameters ``names`` [arcsec]; a
    non-linear drift's coefficients only when ``drift`` (the fitted
    :class:`~planck_bayes.model.drift.DriftModel`) is the simulation's
    model (another model's coefficients are not comparable).

    With ``posterior`` (the :class:`~planck_bayes.bayes.posterior.density.Posterior`
    the truth is compared with) under the gauge prior (every detector
    sampled: ``posterior.gauge`` not None), the truth is carried into its
    gauge first (:func:`~planck_bayes.bayes.model.gauge.to_posterior_gauge`):
    the sampled offsets' mean and rotation moved into the globals, as the
    posterior's globals describe the mean focal plane. Without a gauge
    prior (the detectors not sampled fix the gauge) the truth is as
    simulated."""
    if sim.truth is None:
        return None
    truth = sim.truth
    calibration, extra = truth.calibration, truth.drift
    offsets = truth.offsets_arcsec()
    if posterior is not None and posterior.gauge is not None:
        from planck_bayes.bayes.model.gauge import to_posterior_gauge

        index = {str(n): k for k, n in enumerate(truth.detectors)}
        k = [index.get(d) for d in posterior.detectors]
        dx = np.array([0.0 if i is None else truth.dx[i] for i in k])
        dy = np.array([0.0 if i is None else truth.dy[i] for i in k])
        fp = posterior.obs.focal_plane
        own = data_drift(sim)
        gauged = to_posterior_gauge(calibration, dx, dy, x=fp.x[posterior.sampled],
                                    y=fp.y[posterior.sampled], gauge=posterior.gauge,
                                    boresight=posterior.obs.boresight,
                                    drift=own if extra.size else None, extra=extra,
                                    clock=posterior.obs.clock)
        calibration, extra = gauged.calibration, gauged.drift
        offsets = dict(offsets)
        offsets.update({d: (a / ARCSEC, b / ARCSEC)
                        for d, a, b in zip(posterior.detectors, gauged.dx, gauged.dy)})
    out = dict(zip(GLOBAL_NAMES, calibration.as_vector() / ARCSEC))
    if drift is not None and drift == data_drift(sim) and extra.size:
        out.update(zip(drift.names[6:], extra.ravel() / ARCSEC))
    for name in names:
        if name.startswith(("dx[", "dy[")):
            det = name[3:-1]
            if det in offsets:
                out[name] = offsets[det][0 if name.startswith("dx") else 1]
    return {k: v for k, v in out.items() if k in names}


_RECENTRE_MAX = 8  # rebuilds of the posterior at its mode, per route of find_mode
#: build_posterior refuses (or warns of) a fit whose chi-square per degree of
#: freedom is more than this many of its standard deviations, sqrt(2 / dof),
#: above 1 (:func:`chi2_limit`).
CHI2_WARN = 5.0


def data_drift(sim, config: Config | None = None) -> DriftModel:
    """The drift model of ``config`` (default: the detection file's
    ``[drift]``) on the mission of ``sim``."""
    config = sim.config if config is None else config
    return DriftModel.from_config(config.drift, sim.config.mission,
                                  mission_days=dataclasses.replace(sim.config, drift=config.drift).drift_span_days)


@with_fixed_blas_threads
def build_posterior(sim, *, detectors=(), ring_errors=True, model_diameter=True,
                    config: Config | None = None, focal_plane=None, beams: str = "auto",
                    drift: DriftModel | None = None, misfit: str = "refuse", start=None):
    """Observations, least-squares start and the posterior of a simulation
    (or of any detection list read with :func:`~planck_bayes.simulation.storage.read_simulation`):
    anything with ``detections``, ``rings`` (the ring table, whose epochs
    place the planets) and ``config`` (the mission). ``focal_plane``
    overrides the one ``sim.config`` selects.

    The posterior is built at the least-squares solution, then rebuilt at
    its own mode (:meth:`Posterior.mode`), where its ring-error responses
    and the groups' amplitudes are accurate enough for the roll
    (see :class:`~planck_bayes.bayes.posterior.density.Posterior`), by
    :func:`find_mode`: from the least-squares start, or, where that start
    is beyond the fit's reach, from the mode of the phases alone.

    ``start``: where the mode search starts [arcsec, the posterior's
    parameters] (default: the least-squares estimate, with the non-linear
    drift coefficients at zero); the returned ``start`` is the least
    squares' all the same.

    ``misfit``: what to do with a fit whose chi-square per degree of
    freedom at the mode is beyond :func:`chi2_limit` and whose mode the two
    routes of :func:`find_mode` do not agree on (a lost mode): "refuse"
    (raise :class:`FitError`) or "warn" (a :class:`FitWarning`, and the
    posterior built there all the same). A misfit both routes agree on is
    the model's (independent detections, a linear drift on a piecewise
    one, circular beams on real ones): built, with a :class:`FitWarning`.

    ``drift``: the calibration's drift model
    (:class:`~planck_bayes.model.drift.DriftModel`); default that of
    ``config``'s ``[drift]`` on the data's mission (:func:`data_drift`).
    The least squares keep the paper's linear model; the non-linear
    coefficients start at zero.

    Returns
    -------
    PosteriorSetup
    """
    config = sim.config if config is None else config
    if beams not in ("auto", "circular", "extended"):
        raise InputError("beams", beams, "must be 'auto', 'circular' or 'extended'")
    if misfit not in ("refuse", "warn"):
        raise InputError("misfit", misfit, "must be 'refuse' or 'warn'")
    obs = Observations.from_tables(sim.detections, sim.rings, sim.config, focal_plane=focal_plane)
    lsq = solve(obs, focal_plane=bool(detectors))
    if beams == "auto":
        beams = "extended" if extended_by_default(sim.config, config) else "circular"
    kw = noise_options(sim.config, config)  # the correlated star tracker, amplitude floor, ring gain
    if beams == "extended":
        obs, beam_kw = extended_model(obs, sim.config, config)
        kw.update(beam_kw)
    drift = data_drift(sim, config) if drift is None else drift
    post = Posterior(obs, detectors=detectors, reference=lsq.calibration,
                     priors=config.priors, ring_errors=ring_errors, model_diameter=model_diameter,
                     drift=drift, **kw)
    center = [lsq.estimate(n) / ARCSEC for n in GLOBAL_NAMES]
    blocks = [lsq.covariance / ARCSEC**2]
    n_extra = post.n_globals - 6
    if n_extra:  # the non-linear coefficients: from zero, 1 arcsec spread
        center += [0.0] * n_extra
        blocks.append(np.eye(n_extra))
    if detectors:
        fp = lsq.focal_plane
        names = list(np.asarray(fp.detectors).astype(str))
        for d in detectors:
            k = names.index(d)
            center += [fp.dx[k] / ARCSEC, fp.dy[k] / ARCSEC]
            blocks.append(fp.cov[k] / ARCSEC**2)
    n = sum(b.shape[0] for b in blocks)
    cov = np.zeros((n, n))
    i = 0
    for b in blocks:
        cov[i:i + len(b), i:i + len(b)] = b
        i += len(b)
    center = np.array(center)

    def phases_alone():
        return Posterior(obs, detectors=detectors, reference=lsq.calibration, priors=config.priors,
                         ring_errors=ring_errors, model_diameter=model_diameter, drift=drift,
                         use_amplitudes=False, beams=kw.get("beams"))

    if start is not None:
        start = np.asarray(start, dtype=float)
        if start.shape != center.shape:
            raise InputError("start", start.shape, f"must have {len(center)} parameters")
    found = find_mode(post, center if start is None else start, phases_alone, beams=beams)
    post, shift, chi2, dof = found.posterior, found.shift, found.chi2_per_dof, found.dof
    if found.verdict != "fit":
        message = (f"the fit does not describe the detections: chi-square per degree of freedom "
                   f"{chi2:.3g} at the mode ({dof} degrees of freedom; about 1 when it does, at most "
                   f"{chi2_limit(dof):.3g} accepted)")
        if found.verdict == "lost":
            apart = found.disagreement
            message += ("; " + ("the mode search's other route found no mode" if np.isnan(apart) else
                                f"the mode search's two routes ended {apart:.3g} sd apart"
                                if apart >= ROUTES_AGREE else "the mode search's routes did not settle")
                        + ": the mode is lost")
            if misfit == "refuse":
                raise FitError(message + "; refused (build_posterior(misfit='warn'), or "
                                         "`planck-bayes sample --accept-misfit`, builds the posterior "
                                         "there all the same)")
        else:
            message += ("; both routes of the mode search reach this mode: the model does not "
                        "describe these data")
        warnings.warn(message, FitWarning, stacklevel=3)  # past with_fixed_blas_threads
    if not shift < 0.5:
        warnings.warn(f"the posterior's mode had not settled after {_RECENTRE_MAX} rebuilds: the "
                      f"last moved it by {shift:.2f} of its sd; the posterior is built there all "
                      f"the same", FitWarning, stacklevel=3)  # past with_fixed_blas_threads
    return PosteriorSetup(observations=obs, lsq=lsq, posterior=post, start=center, start_cov=cov,
                          beams=beams, mode_shift=shift, chi2_per_dof=chi2)


def chi2_limit(dof: int) -> float:
    """The largest chi-square per degree of freedom :func:`build_posterior`
    accepts: :data:`CHI2_WARN` of its standard deviations, sqrt(2 / dof),
    above 1."""
    return 1.0 + CHI2_WARN * np.sqrt(2.0 / dof)


def fit_chi2(post) -> tuple[float, int]:
    """``r^T Pi r`` at the posterior's reference over its degrees of freedom
    (the phases, and the amplitudes where used, less the groups'
    flat-prior amplitudes), and those degrees of freedom."""
    dof = len(post.obs) * (2 if post.use_amplitudes else 1) - post.noise.n_flat()
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        chi2 = float(-2.0 * post.log_likelihood(post.reference_params[None])[0]) / dof
    return (chi2 if np.isfinite(chi2) else float("inf")), dof


@dataclass(frozen=True)
class ModeSearch:
    """What :func:`find_mode` found.

    Attributes
    ----------
    posterior : Posterior
        Rebuilt at the mode.
    shift : float
        How far its last rebuild moved the mode [sd].
    chi2_per_dof : float
        :func:`fit_chi2` there.
    dof : int
    route : str
        "all" or "phases first".
    verdict : str
        "fit": the chi-square is within :func:`chi2_limit`; "misfit": it is
        not, and both routes settle on the same mode (within
        :data:`ROUTES_AGREE` sd in every parameter), so the model, not the
        search, is at fault; "lost": it is not, and the routes end apart,
        one did not settle, or one failed.
    disagreement : float
        The largest distance between the two routes' modes [sd of the
        better], where both ran (NaN where one did not).
    """

    posterior: Posterior
    shift: float
    chi2_per_dof: float
    dof: int
    route: str
    verdict: str
    disagreement: float = float("nan")


#: find_mode's routes agree when their modes are within this many sd.
ROUTES_AGREE = 1.0


def find_mode(post, start, phases_alone, *, beams: str = "") -> ModeSearch:
    """The posterior rebuilt at its mode, by the first of two routes that
    settles and describes the detections:

    1. all the detections from ``start`` (:func:`_settle`);
    2. where that is lost, does not settle or leaves a chi-square beyond
       :func:`chi2_limit` (a start arcmin off, beyond the reach of the
       amplitudes' expansion): the phases alone first
       (``phases_alone()``, a posterior with ``use_amplitudes=False``,
       whose residuals stay nearly linear that far out), then all the
       detections from the phases' mode.

    Where neither passes, the one with the smaller chi-square is returned
    with the verdict of :class:`ModeSearch`: a misfit both routes agree on
    is the model's (a deliberately simpler model, such as independent
    detections), one they disagree on is a lost mode.

    Raises
    ------
    FitError
        Both routes lost the mode (NaN, infinity or a singular Hessian).
    """
    failed = FitError(f"the posterior's mode did not converge from the least-squares start "
                      f"({beams + ' beams' if beams else 'the detections'}): the model does not "
                      f"describe these detections")
    found = []
    for route in ("all", "phases first"):
        try:
            if route == "all":
                settled, shift, cov = _settle(post, start, failed)
            else:
                phases, _, _ = _settle(phases_alone(), start, failed)
                settled, shift, cov = _settle(post, phases.reference_params, failed)
        except FitError:
            log.debug("mode search, route %r: lost (NaN, infinity or a singular Hessian)", route)
            continue
        chi2, dof = fit_chi2(settled)
        log.debug("mode search, route %r: chi-square per dof %.4g (limit %.4g, %d dof), "
                  "last move %.3g sd", route, chi2, chi2_limit(dof), dof, shift)
        if shift < 0.5 and chi2 <= chi2_limit(dof):
            return ModeSearch(settled, shift, chi2, dof, route, "fit")
        found.append((chi2, shift, settled, dof, route, cov))
    if not found:
        raise failed
    best = min(found, key=lambda f: f[0])
    chi2, shift, settled, dof, route, cov = best
    verdict = "fit" if chi2 <= chi2_limit(dof) else "lost"
    apart = float("nan")
    if len(found) == 2:
        a, b = (f[2].reference_params for f in found)
        apart = float(np.max(np.abs(a - b) / np.sqrt(np.diag(cov))))
        if verdict == "lost" and apart < ROUTES_AGREE and all(f[1] < 0.5 for f in found):
            verdict = "misfit"
    return ModeSearch(settled, shift, chi2, dof, route, verdict, apart)


def _settle(post, start, failed):
    """The posterior rebuilt at its mode from ``start``, and again while the
    mode moves by half an sd or more (at most :data:`_RECENTRE_MAX` times).
    Returns it, the last move [sd] and the Laplace covariance at the mode
    [arcsec^2]; raises ``failed`` where the mode is
    lost (a start so far off that the arithmetic gives NaN or infinity is
    one: checked here, not warned of by numpy)."""
    shift, laplace = float("inf"), None
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        try:
            x = post.mode(start)[0]
            for _ in range(_RECENTRE_MAX):
                if not np.all(np.isfinite(x)):
                    raise failed
                post = post.recentred(x)
                x_new, laplace = post.mode(x)
                shift = float(np.max(np.abs(x_new - x) / np.sqrt(np.diag(laplace))))
                if shift < 0.5:
                    break
                x = x_new
        except np.linalg.LinAlgError:
            raise failed from None
    if not np.isfinite(shift):
        raise failed
    return post, shift, laplace


def extended_by_default(mission: Config, config: Config | None = None) -> bool:
    """Whether ``beams="auto"`` means the extended model: the mission's
    ``[beams]`` or the priors' ``[priors.beams]`` is not all defaults."""
    bp = (mission if config is None else config).priors.beams
    return not mission.beams.is_default or bp != type(bp)()


def extended_model(obs, mission: Config, config: Config | None = None):
    """The extended model's observations and Posterior keywords: the
    mission's nominal beams, the ``[priors.beams]`` nuisances, and the
    observations without the detections its exclusion rule leaves out.

    Returns
    -------
    obs : Observations
    kwargs : dict
        ``beams`` and ``beam_priors`` for :class:`Posterior`.
    """
    bp = (mission if config is None else config).priors.beams
    kw = dict(beams=nominal_beams(mission.beams, obs.focal_plane), beam_priors=bp)
    return excluded(obs, bp), kw


def excluded(obs, beam_priors):
    """``obs`` without the detections that ``[priors.beams]`` leaves out:
    those of ``exclude_planets`` in channels above ``exclude_above_ghz``
    (the bolometers' nonlinear response to the brightest planets)."""
    if not beam_priors.exclude_planets:
        return obs
    planets = np.asarray(obs.planets)[obs.planet]
    channel = obs.focal_plane.channel_ghz[obs.det]
    drop = np.isin(planets, beam_priors.exclude_planets) & (channel > beam_priors.exclude_above_ghz)
    return obs.subset(~drop)


def ring_loglike_draws(post, samples, *, chunk: int = 128) -> np.ndarray:
    """:meth:`Posterior.ring_loglike` of every stored draw, shape
    (draws, walkers, R) [nat], ``chunk`` draws at a time (memory: two
    (chunk, N) arrays)."""
    flat = np.asarray(samples).reshape(-1, samples.shape[-1])
    out = np.concatenate([post.ring_loglike(flat[i:i + chunk])
                          for i in range(0, len(flat), chunk)])
    return out.reshape(samples.shape[0], samples.shape[1], -1)


#: About this many replicated data sets go into RUN.nc's posterior_predictive
#: group (every walker, at evenly spaced draws; float64): enough for
#: az.plot_ppc's default 100, and 16 bytes per sample and detection.
PREDICTIVE_SAMPLES = 128


def posterior_predictive(post, samples, rng, *, target: int = PREDICTIVE_SAMPLES) -> dict:
    """Replicated detections (:meth:`Posterior.replicate`) at every walker
    of evenly spaced draws, about ``target`` in all.

    Returns
    -------
    dict
        ``draw_index`` (the draws used, indices into ``samples``),
        ``phase`` [arcsec] and, with amplitudes, ``amplitude`` [K]: each
        (draws used, walkers, N), the names and units of ``observed_data``.
    """
    n_draws, walkers = samples.shape[:2]
    k = min(n_draws, max(1, -(-target // walkers)))
    index = np.unique(np.round(np.linspace(0, n_draws - 1, k)).astype(np.int64))
    phase, amp = post.replicate(samples[index].reshape(-1, samples.shape[2]), rng)
    out = {"draw_index": index,
           "phase": (phase / ARCSEC).reshape(len(index), walkers, -1)}
    if amp is not None:
        out["amplitude"] = amp.reshape(len(index), walkers, -1)
    return out


def detection_data(obs) -> dict:
    """The likelihood's detections as arviz data: ``observed`` (phase
    [arcsec], the unit of every angle in RUN.nc; amplitude [K]),
    ``constant`` (their errors [arcsec], [K]),
    ``detection_coords`` (ring, detector, planet, transit of each) and the
    ``units`` (keywords of :func:`~planck_bayes.bayes.sampling.inference.to_inference_data`)."""
    fp_names = np.asarray(obs.focal_plane.names).astype(str)
    return dict(
        observed={"phase": obs.phase / ARCSEC, "amplitude": np.asarray(obs.amp, dtype=float)},
        constant={"phase_err": obs.phase_err / ARCSEC,
                  "amplitude_err": np.asarray(obs.amp_err, dtype=float)},
        detection_coords={"ring": np.asarray(obs.ring), "detector": fp_names[obs.det],
                          "planet": np.asarray(obs.planets).astype(str)[obs.planet],
                          "transit": np.asarray(obs.transit)},
        units={"phase": "arcsec", "amplitude": "K", "phase_err": "arcsec", "amplitude_err": "K"})


def _canonical(value) -> bytes:
    """``value``'s bytes, the same for equal values whatever their dtype's
    width or byte order: strings (and objects) as a JSON list, integers
    and booleans as little-endian int64, other numbers as float64, after
    a header of the kind and the shape; a masked array's mask follows."""
    a = np.asarray(value)
    if a.dtype.kind in "USO":
        kind, data = "str", json.dumps(a.astype(str).ravel().tolist()).encode()
    elif a.dtype.kind in "iub":
        kind, data = "int", np.ascontiguousarray(a, dtype="<i8").tobytes()
    else:
        kind, data = "float", np.ascontiguousarray(a, dtype="<f8").tobytes()
    out = json.dumps([kind, list(a.shape)]).encode() + data
    if np.ma.isMaskedArray(value):
        out += np.ascontiguousarray(np.ma.getmaskarray(value), dtype="u1").tobytes()
    return out


def _sha256(named) -> str:
    """The first 16 hex digits of sha256 over ``(name, value)`` pairs: each
    name, then :func:`_canonical` of its value."""
    h = hashlib.sha256()
    for name, value in named:
        h.update(json.dumps(str(name)).encode())
        h.update(_canonical(value))
    return h.hexdigest()[:16]


def _table_digest(table) -> str:
    """Digest of every column of an astropy table (by name: name, unit and
    values), not its metadata."""
    return _sha256((f"{name} [{getattr(table[name], 'unit', None) or ''}]", table[name])
                   for name in sorted(table.colnames))


def _focal_plane_digest(focal_plane, beams) -> str:
    """Digest of the focal plane and beams the likelihood uses: every field
    of the :class:`~planck_bayes.mission.focalplane.FocalPlane`, then the
    nominal beams' arrays (None for the table's circular beams)."""
    named = [(f.name, getattr(focal_plane, f.name)) for f in dataclasses.fields(focal_plane)]
    if beams is not None:
        named += [(f"beams.{k}", v) for k, v in beams._asdict().items()]
    return _sha256(named)


def _mission_digest(mission: Config) -> str:
    """Digest of the mission's configuration (sorted JSON) but its
    ``[priors]`` and ``[sampling]``, which the identity holds on their own
    terms (the sampling settings but ``max_steps``)."""
    d = {k: v for k, v in mission.to_dict().items() if k not in ("priors", "sampling")}
    text = json.dumps(d, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def chain_identity(sim, config: Config, post, *, detectors, ring_errors, model_diameter,
                   marginalise_offsets, beams) -> dict:
    """What the posterior of :func:`sample_posterior` depends on, as a chain
    file's identity (:class:`~planck_bayes.bayes.sampling.backend.ChainFile`; the
    sampler adds its settings): digests of the detection list and the
    ring table (every column), of the mission's configuration and of the
    focal plane and beams as used, then the priors and the model options
    in full. A resumed chain is one whose inputs are all the same."""
    return {
        "detection_list_sha256": _table_digest(sim.detections),
        "ring_table_sha256": _table_digest(sim.rings),
        "mission_sha256": _mission_digest(sim.config),
        "focal_plane_sha256": _focal_plane_digest(post.obs.focal_plane, post.beams),
        "detectors": list(detectors),
        "ring_errors": bool(ring_errors),
        "model_diameter": bool(model_diameter),
        "priors": json.loads(json.dumps(config.to_dict()["priors"])),
        "marginalise_offsets": bool(marginalise_offsets and detectors),
        "beams": beams,
        "drift": None if post.drift is None else dataclasses.asdict(post.drift),
        "noise": noise_options(sim.config, config),
    }


@with_fixed_blas_threads
def sample_posterior(sim, *, run: str = "run", chains_dir="chains", detectors=(),
                     ring_errors=True, model_diameter=True, config: Config | None = None,
                     seed: int | None = None, progress=True, max_steps=None,
                     marginalise_offsets: bool = False, beams: str = "auto",
                     drift: DriftModel | None = None, misfit: str = "refuse") -> PosteriorRun:
    """Sample the posterior of a detection list; write RUN.h5 and RUN.nc.

    Parameters
    ----------
    sim : planck_bayes.detections.dataset.Dataset
        Detections, ring table, the mission's configuration, and (for a
        simulation) the truth.
    run : str
        Name of the run: ``chains_dir/run.h5`` and ``chains_dir/run.nc``.
    detectors : sequence of str
        Detectors whose offsets are sampled.
    ring_errors, model_diameter : bool
        Model switches (see :class:`~planck_bayes.bayes.posterior.density.Posterior`).
    config : Config, optional
        Priors and sampling settings (default: the detection file's).
    seed : int, optional
        Sampler seed (default: the configuration's seed).
    marginalise_offsets : bool
        Sample the six globals with the detector offsets marginalised
        analytically, then draw the offsets from their conditional
        (planck_bayes/highdim.py): the way to sample the whole focal
        plane. The chain file then holds the globals only.
    beams : {"auto", "circular", "extended"}
        The beam model (:func:`build_posterior`).

    drift : DriftModel, optional
        The drift model (:func:`build_posterior`; default ``config``'s).
    misfit : {"refuse", "warn"}
        A fit that does not describe the detections is refused before any
        file is written, or sampled with a warning (:func:`build_posterior`).

    RUN.nc holds, beside the posterior, the log-likelihood per ring of
    every stored draw (:func:`ring_loglike_draws`, for ``az.loo``), the
    detections (:func:`detection_data`), the truth and the least-squares
    estimate (docs/bayes.md lists the groups).

    An existing RUN.h5 is resumed when it was written for the same
    inputs (:func:`chain_identity`) and sampling settings, and refused
    otherwise, naming the first difference.

    Raises
    ------
    InputError
        RUN.h5 holds a chain of other inputs or settings, or is not a chain.
    """
    config = sim.config if config is None else config
    if detectors == "all" or detectors == ("all",):
        detectors = tuple(np.asarray(focal_plane_of(sim.config).names).astype(str))
    setup = build_posterior(sim, detectors=detectors, ring_errors=ring_errors,
                            model_diameter=model_diameter, config=config, beams=beams, drift=drift,
                            misfit=misfit)
    post, center, cov = setup.posterior, setup.start, setup.start_cov
    # the walkers start about the posterior's mode, with its Laplace
    # covariance: the least squares can be far off it (78 arcsec in psi_ref0
    # with real beams, docs/robustness.md), and walkers that are still on
    # their way after the burn-in fatten the posterior's tails
    mode, laplace = post.mode()
    target, t_names, t_center, t_cov = post, post.names, mode, laplace
    pr = config.priors
    widths = None
    if pr.hyper_widths:  # the ring-error widths marginalised (planck_bayes/bayes/posterior/hyper.py)
        from planck_bayes.bayes.posterior.hyper import WidthMarginal

        if marginalise_offsets and detectors:
            raise InputError("priors.hyper_widths", list(pr.hyper_widths),
                             "not with the offsets marginalised (sample them instead)")
        target = WidthMarginal(post, pr.hyper_widths, log_sd=pr.width_log_sd, nodes=pr.width_nodes)
        t_center, t_cov = target.laplace()
        widths = target.width_posterior()
    if marginalise_offsets and detectors:
        from planck_bayes.bayes.posterior.marginal import MarginalOffsets

        if post.n_globals != 6:
            raise InputError("drift.model", post.drift.model,
                             "marginalised offsets take the linear drift model only")
        target = MarginalOffsets(post)
        t_names, t_center, t_cov = target.names, mode[:6], laplace[:6, :6]
    seed = config.seed if seed is None else int(seed)
    identity = chain_identity(sim, config, post, detectors=detectors, ring_errors=ring_errors,
                              model_diameter=model_diameter,
                              marginalise_offsets=marginalise_offsets, beams=setup.beams)
    chains_dir = Path(chains_dir)
    h5 = chains_dir / f"{run}.h5"
    result = sample(target, t_center, t_cov, names=t_names, settings=config.sampling, seed=seed,
                    backend=ChainFile(h5, identity), progress=progress, max_steps=max_steps)
    samples = result.samples()
    tau = result.tau
    if marginalise_offsets and detectors:
        rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        flat = samples.reshape(-1, 6)
        offsets = target.draw_offsets(flat, rng).reshape(samples.shape[0], samples.shape[1], -1)
        samples = np.concatenate([samples, offsets], axis=2)
        tau = np.concatenate([tau, np.full(offsets.shape[2], np.nan)])
    truth = truth_arcsec(sim, post.names, post.drift, posterior=post)  # in the posterior's gauge
    attrs = {
        "config": json.dumps(sim.config.to_dict()),
        "seed": int(seed),
        "identity": json.dumps(identity),
        "lsq_estimate_arcsec": json.dumps(center.tolist()),
        "lsq_covariance_arcsec2": json.dumps(cov.tolist()),
        "converged": int(result.converged),
        "steps": int(len(result.chain)),
        "burn": int(result.burn), "thin": int(result.thin),
    }
    if truth is not None:
        attrs["truth_arcsec"] = json.dumps(truth)
    lsq_sd = dict(zip(post.names, np.sqrt(np.diag(cov))))
    # no per-ring log-likelihood where the model has none: the AR(1) star
    # tracker couples the rings, and with the widths marginalised the ring
    # terms at fixed widths are not the model's (docs/bayes.md)
    loglike = ring_transit = transits = predictive = None
    if not (post.noise.coupled_rings or pr.hyper_widths):
        loglike = ring_loglike_draws(post, samples)
        o = post.obs
        ring_transit, transits = transit_groups(o.ring, o.transit, o.transit_planet, post.rings)
        predictive = posterior_predictive(post, samples, np.random.default_rng(
            np.random.SeedSequence([seed, 2])))
    idata = to_inference_data(samples, result.log_prob[result.burn::result.thin],
                              result.acceptance, post.names, attrs=attrs, tau=tau,
                              log_likelihood=loglike, rings=post.rings,
                              ring_transit=ring_transit, transits=transits,
                              posterior_predictive=predictive,
                              steps=np.arange(len(result.chain))[result.burn::result.thin],
                              parameter_data={"truth": truth,
                                              "lsq_estimate": dict(zip(post.names, center)),
                                              "lsq_sd": lsq_sd},
                              widths=widths, **detection_data(post.obs))
    nc = save_netcdf(idata, chains_dir / f"{run}.nc")
    return PosteriorRun(idata=idata, result=result, lsq=setup.lsq, posterior=post, h5_path=h5,
                        nc_path=nc, truth=truth, widths=widths)
