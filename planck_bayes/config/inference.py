"""The inference's sections of the configuration: ``[priors]`` (with
``[priors.beams]``), ``[sampling]`` and ``[validation]`` (the TOML layout:
:mod:`planck_bayes.config`)."""

from __future__ import annotations

from dataclasses import dataclass

from planck_bayes.config.constraints import (at_least, at_most, between, each, non_negative,
                                             one_of, positive, setting)
from planck_bayes.mission.ephemeris import PLANETS

__all__ = ["PriorsConfig", "BeamPriorsConfig", "SamplingConfig", "ValidationConfig", "HYPER_WIDTHS",
           "FULL_TURN_ARCSEC", "MAX_WALKERS"]

#: The largest prior width [arcsec] the configuration accepts: a full turn.
FULL_TURN_ARCSEC = 1296000
#: The most walkers ``[sampling] n_walkers`` accepts.
MAX_WALKERS = 10000
HYPER_WIDTHS = ("star_tracker", "nutation")
_PRIOR_WIDTH = between(0, FULL_TURN_ARCSEC, high_open=False, reason=(
    f"must be positive and at most a full turn, {FULL_TURN_ARCSEC} arcsec"))
_OFF_OR_POSITIVE = non_negative(reason="must be zero (off) or positive")


@dataclass(frozen=True)
class BeamPriorsConfig:
    """What the posterior knows of the beams (``[priors.beams]``), for the
    extended model (planck_bayes/bayes/posterior/density.py, ``beams=``): each
    detector's beam is the instrument's nominal one (the table and the
    ``[beams]`` section, without scatter), uncertain by

    * ``fwhm_frac_sd``: its FWHM, a fraction (0.03 = 3 %);
    * ``ellipticity_sd``: its ellipticity (max / min FWHM);
    * ``angle_sd_deg``: the orientation of its major axis [deg];
    * ``tau_frac_sd``: the bolometer time constant, a fraction;

    Gaussian, independent (0: known exactly; all 0 by default). The
    posterior sees them as per-detector nuisances
    (planck_bayes/bayes/model/beam_nuisances.py): the cross-scan width and the
    along-scan drift of the peak, their widths propagated from these, and
    the time constant's phase lag. ``exclude_planets`` and
    ``exclude_above_ghz``: detections of those planets in channels above
    that frequency are left out of the posterior (the flight's rule for
    the bolometers' nonlinear response to Jupiter and Saturn; default:
    none).
    """

    fwhm_frac_sd: float = setting(0.0, _OFF_OR_POSITIVE)
    ellipticity_sd: float = setting(0.0, _OFF_OR_POSITIVE)
    angle_sd_deg: float = setting(0.0, _OFF_OR_POSITIVE)
    tau_frac_sd: float = setting(0.0, _OFF_OR_POSITIVE)
    exclude_planets: tuple = setting((), each(one_of(
        PLANETS, reason=f"not a planet of the package ({', '.join(PLANETS)})")))
    exclude_above_ghz: int = setting(0, _OFF_OR_POSITIVE)


@dataclass(frozen=True)
class PriorsConfig:
    """Gaussian prior widths of the posterior [arcsec] (planck_bayes/bayes/model/priors.py):
    10 arcmin on each global offset and drift, 1 arcmin on each sampled
    detector offset, 0.01 arcsec on the gauge combinations when every
    detector is sampled, 10 arcmin on each non-linear drift coefficient
    (``drift_sd_arcsec``; [drift] models other than linear).

    The noise model's hyperparameters (docs/noise.md): ``hyper_widths``
    lists the ring-error widths that are not taken as known
    (``"star_tracker"``, ``"nutation"``), each with a log-normal prior of
    median its ``[noise]`` value and log-sd ``width_log_sd`` (> 0),
    marginalised by Gauss-Hermite quadrature on ``width_nodes`` nodes per
    width; ``amplitude_floor_percent``: each amplitude's error sd becomes
    ``hypot(sigma_A, f A)``; ``ring_gain_percent``: a gain common to each
    ring's amplitudes, a ring nuisance of that prior sd (0: none)."""

    global_sd_arcsec: float = setting(600.0, _PRIOR_WIDTH)
    offset_sd_arcsec: float = setting(60.0, _PRIOR_WIDTH)
    gauge_sd_arcsec: float = setting(0.01, _PRIOR_WIDTH)
    drift_sd_arcsec: float = setting(600.0, _PRIOR_WIDTH)
    hyper_widths: tuple = setting((), each(one_of(
        HYPER_WIDTHS, reason=f"unknown width; known: {', '.join(HYPER_WIDTHS)}")))
    width_log_sd: float = setting(0.5, positive())
    width_nodes: int = setting(3, at_least(1, reason="must be positive"))
    amplitude_floor_percent: float = setting(0.0, non_negative("0: off"))
    ring_gain_percent: float = setting(0.0, non_negative("0: off"))
    beams: BeamPriorsConfig = BeamPriorsConfig()


@dataclass(frozen=True)
class SamplingConfig:
    """emcee settings (planck_bayes/bayes/sampling/driver.py, which takes this
    object as it is): walkers; convergence when the chain is longer than
    ``tau_factor`` tau, every parameter's effective sample size after
    burn-in is at least ``min_ess`` and tau changes by less than
    ``tau_rtol`` between checks; a hard cap ``max_steps``; a check (and an
    append to the chain file) every ``check_every`` steps. ``move``: emcee's
    proposal, ``"de"`` (differential evolution, emcee's ``DEMove``: a tau
    three times shorter than the stretch move's on the six globals) or ``"stretch"`` (emcee's default)."""

    n_walkers: int = setting(32, positive(), at_most(MAX_WALKERS, (
        f"must be at most {MAX_WALKERS} (the chain keeps walkers x parameters numbers per step)")))
    tau_factor: float = setting(50.0, positive())
    tau_rtol: float = setting(0.05, positive())
    min_ess: float = setting(1000.0, positive())
    move: str = setting("de", one_of(("de", "stretch"), reason='must be "de" or "stretch"'))
    max_steps: int = setting(20000, positive())
    check_every: int = setting(250, positive())


@dataclass(frozen=True)
class ValidationConfig:
    """The truth prior and the settings of ``planck-bayes validate``
    (planck_bayes/studies/validate.py).

    The prior each realisation's truth is drawn from:

    * ``global_halfwidth_arcsec = 60``: each of the six globals uniform
      within +- 60 arcsec of the configured ``[truth]`` value;
    * ``offset_sd_arcsec = 1``: every detector's (dx, dy) normal with 1
      arcsec sd, conditioned on the gauge (mean dx, mean dy, mean rotation:
      planck_bayes/bayes/model/priors.py) being that of the posterior's gauge
      prior, so that the globals describe the mean focal plane.

    The model has no beam or noise hyperparameters to draw (beams and
    noise levels are known to the posterior), so the prior has none.

    ``n_draws = 99``: L, the posterior draws the truth is ranked among
    (L + 1 = 100 rank values). ``emcee_steps = 400``, ``emcee_burn = 100``:
    each emcee chain, started from the Laplace approximation; the L draws
    are spread evenly over the kept steps of every walker (see
    :func:`planck_bayes.studies.validate.thinned_draws`). ``alpha = 0.01``: the
    false-alarm rate of each family of tests of the verdict.
    """

    global_halfwidth_arcsec: float = setting(60.0, positive())
    offset_sd_arcsec: float = setting(1.0, positive())
    n_draws: int = setting(99, at_least(10))
    emcee_steps: int = 400
    emcee_burn: int = 100
    alpha: float = setting(0.01, between(0, 0.5))


