"""The posterior of the calibration given crossings: the ring posterior
(:class:`~planck_bayes.bayes.posterior.density.Posterior`) with the
crossing model's stand-in (:class:`~planck_bayes.bayes.model.crossing_surrogate.CrossingExpansion`)
in place of the ring model's.

Everything else is the ring posterior's: the parameters and their names,
the priors and the gauge, the noise operator (white phase and amplitude
errors, the (detector, transit) groups' peak amplitudes projected out,
the passes' attitude errors marginalised), the mode and its Laplace
covariance.

The attitude errors: on rings (:class:`~planck_bayes.model.local_attitude.RingAttitude`)
the ring model's (the star tracker's error of the spin axis, the
nutation: :mod:`planck_bayes.model.perturbations`). On a scan without
rings, each pass's attitude is off by a small rotation common to its
crossings, of sd ``sigma_star_tracker`` about each ecliptic axis (the
crossing list's, or the options' ``sigma_star_tracker_arcsec``), its
effect linearised at the reference
(:meth:`~planck_bayes.bayes.model.crossing_surrogate.CrossingExpansion.attitude_error_responses`).
The nutation (``sigma_nutation``, the crossing list's or the options'):
each pass's body tilted against its spin axis by that amplitude towards
a random direction fixed in the spinning frame
(:class:`~planck_bayes.model.local_attitude.TiltedAttitude`), taken as
the ring posterior takes its nutation: two Gaussian components of
variance ``A^2 / 2``, linearised at the reference
(:meth:`~planck_bayes.bayes.model.crossing_surrogate.CrossingExpansion.nutation_responses`),
the fixed amplitude's fourth moments in the second-order columns. A
correlated part beside the white one (the crossing list's
``sigma_attitude_corr`` and ``attitude_corr_s``, or the options'
``star_tracker_corr``, its length then in passes): about each axis an
AR(1) process over the passes, correlation ``exp(-|dk| / L)`` between
passes ``dk`` apart, ``L`` the correlation time over the spin period
(the passes number the spin periods), with the same responses; the
noise operator's AR(1) chain
(:class:`~planck_bayes.bayes.noise.RingNoise`'s ``ar1``) marginalises it,
its second-order effect on the amplitudes taken as if white (as the ring
posterior's).

The beams: circular Gaussians of the table's FWHM, or (``beams``,
:func:`~planck_bayes.model.beams.nominal_beams` of a circular model) of
a width known to ``beam_priors.fwhm_frac_sd``: each detector's width
scale a nuisance, fitted at the reference and marginalised, as the ring
posterior's (:mod:`planck_bayes.bayes.model.beam_nuisances`). The
beams' other nuisances (ellipticity, orientation, time constant) are
refused: on a precessing scan the direction of the scan across a
detector turns from crossing to crossing, which the ring model's
per-detector along-scan shift does not hold. On a ring's
detections (:meth:`~planck_bayes.detections.crossings.CrossingList.from_observations`)
it is the ring posterior (tests/test_crossing_posterior.py).
"""

from __future__ import annotations

import numpy as np

from planck_bayes.bayes.model.crossing_surrogate import CrossingExpansion, crossing_series
from planck_bayes.bayes.model.options import PosteriorOptions
from planck_bayes.bayes.posterior.density import Posterior, RingResponses
from planck_bayes.errors import InputError
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.model.local_attitude import RingAttitude
from planck_bayes.units import ARCSEC

__all__ = ["CrossingPosterior"]


class CrossingPosterior(Posterior):
    """Log-posterior of the calibration given a crossing list.

    Parameters
    ----------
    crossings : CrossingList
    options : PosteriorOptions, optional
        As :class:`Posterior`'s; ``beams`` circular (module notes), its
        ``beam_priors`` the FWHM's only.
    reference, reference_offsets_arcsec, reference_drift_arcsec
        As :class:`Posterior`'s.
    series : CrossingSeries, optional
        :func:`~planck_bayes.bayes.model.crossing_surrogate.crossing_series`
        of ``crossings`` (default: computed; it does not depend on the
        reference, so :meth:`recentred` passes it on).
    **fields
        Fields of :class:`PosteriorOptions` over ``options``. Where neither
        gives ``star_tracker_corr`` and the crossing list has a correlated
        attitude error, it is the list's: ``(sd [arcsec], attitude_corr_s
        / spin period [passes])``; ``star_tracker_corr=(0, 1)`` leaves it
        out.
    """

    def __init__(self, crossings, options=None, *, reference=None, reference_offsets_arcsec=None,
                 reference_drift_arcsec=None, series=None, **fields):
        self.crossings = crossings
        self.series = crossing_series(crossings) if series is None else series
        opts = PosteriorOptions() if options is None else options
        if fields:
            opts = opts.replace(**fields)
        if opts.star_tracker_corr is None and crossings.sigma_attitude_corr > 0:
            opts = opts.replace(star_tracker_corr=(
                crossings.sigma_attitude_corr / ARCSEC,
                crossings.attitude_corr_s * crossings.rate / (2 * np.pi)))
        bp = opts.beam_priors
        if opts.beams is not None and bp is not None:
            for name in ("ellipticity_sd", "angle_sd_deg", "tau_frac_sd"):
                if getattr(bp, name) > 0:
                    raise InputError(f"priors.beams.{name}", getattr(bp, name),
                                     "not modelled on crossings: the beams' width "
                                     "(fwhm_frac_sd) only")
        super().__init__(crossings.observations(), opts, reference=reference,
                         reference_offsets_arcsec=reference_offsets_arcsec,
                         reference_drift_arcsec=reference_drift_arcsec)

    def _expand(self):
        if getattr(self, "expansion", None) is not None:
            return super()._expand()
        order = np.argsort(self.crossings.ring, kind="stable")  # as Posterior orders obs
        self.expansion = CrossingExpansion(
            self.obs, self.crossings.subset(order), series=self.series[order],
            sampled=self.sampled, reference=self.reference,
            reference_offsets=self.reference_offsets, model_diameter=self.model_diameter,
            groups=self.groups, beams=self.beams, width_scale=self.width_scale,
            drift=self.drift, reference_drift=self.reference_drift)
        self._ring_responses()

    def _ring_responses(self):
        """The ring model's ring errors on rings; elsewhere the passes'
        attitude errors (module notes), their prior variances and blur."""
        if isinstance(self.crossings.attitude, RingAttitude):
            return super()._ring_responses()
        e = self.expansion
        sd, nut = self.sigma_star_tracker, self.sigma_nutation
        corr = 0.0 if self.star_tracker_corr is None else self.star_tracker_corr[0]
        self.responses, self.blur = None, 0.0
        if self.ring_errors and (sd > 0 or corr > 0 or nut > 0):
            # geometry only, computed once (the nutation's where it is on)
            if getattr(self, "_ring_jacobian", None) is None:
                self._ring_jacobian = e.attitude_error_responses()
            tilts = (np.zeros((len(self.obs), 2)),) * 2  # (phase, ordinate) responses
            if nut > 0:
                if getattr(self, "_nutation_jacobian", None) is None:
                    self._nutation_jacobian = e.nutation_responses()
                tilts = self._nutation_jacobian
            # (N, 5) each: three ecliptic axes, two tilts
            j_psi, j_eta = (np.concatenate([a, b], axis=1)
                            for a, b in zip(self._ring_jacobian, tilts))
            # a correlated error without a white one: a white part 1e-3 of
            # it keeps the pass blocks' prior precision finite (the ring
            # posterior's choice)
            white = sd if sd > 0 or corr == 0 else 1e-3 * corr
            # the nutation's two components, Gaussian of its covariance (A^2 / 2 each)
            prior_var = np.array([white**2] * 3 + [nut**2 / 2] * 2)
            nutation = np.array([False] * 3 + [True] * 2)
            keep = prior_var > 0
            # the AR(1) part: Posterior._noise_terms adds its columns (the
            # ecliptic axes') and chain
            self.responses = RingResponses(j_psi[:, keep], j_eta[:, keep], prior_var[keep],
                                           nutation[keep])
            total = prior_var + np.where(nutation, 0.0, corr**2)
            self.blur = 0.5 * e.s2 * np.sum(j_eta[:, keep]**2 * total[keep], axis=1)

    def recentred(self, params) -> "CrossingPosterior":
        """The same posterior rebuilt with its reference at ``params``
        (arcsec, :attr:`names` order), the crossing series shared."""
        theta, offsets = self.split(params)
        return CrossingPosterior(self.crossings, self.options, series=self.series,
                                 reference=CalibrationParameters.from_vector(theta[0, :6]),
                                 reference_drift_arcsec=theta[0, 6:] / ARCSEC,
                                 reference_offsets_arcsec=offsets[0] / ARCSEC)
