"""The posterior of the calibration given the detections: a thin layer over
the stand-in of the forward model (:mod:`planck_bayes.bayes.model.surrogate`) and
the ring-noise operator (:mod:`planck_bayes.bayes.noise`).

Parameters (the user's edge: arcsec): the six globals ``psi_ref0``,
``psi_ref1``, ``alpha_frp0``, ``alpha_frp1``, ``rho0``, ``rho1``, with a
non-linear drift model (``drift``, :mod:`planck_bayes.model.drift`) its
coefficients ``psi_ref_c2 ..``, ``alpha_frp_c2 ..``, ``rho_c2 ..``, and the
offsets ``dx``, ``dy`` of any chosen set of detectors (the others stay at
their nominal positions). Every detection contributes its phase and its
amplitude.

Nuisances, marginalised analytically (the noise operator):

* the ring errors, common to every detection of a ring
  (:mod:`planck_bayes.model.perturbations`): the star tracker's error of
  the spin axis (two coordinates, ``noise.star_tracker_arcsec`` each) and
  the nutation (two components of the tilt, ``A cos(phi)`` and
  ``A sin(phi)``, Gaussian with variance ``A^2 / 2`` each: the covariance
  of the simulator's fixed-amplitude, random-phase tilt). Their effect on
  phases and amplitudes is linearised at the reference point. Their
  second-order effect on the amplitude (the curvature of the beam) blurs
  the profile by its mean and adds two more ring nuisances
  (:func:`~planck_bayes.bayes.noise.second_order_columns`);
* the peak amplitude of each (detector, transit) -- unknown brightness and
  calibration -- with a flat prior, projected out.

The log-likelihood is ``-r(theta)^T Pi r(theta) / 2`` with ``r`` the
residuals at ``theta`` and ``Pi`` built once at the reference point; the
determinant terms are constant. The approximation is the linearisation of
the nuisances' effect at the reference point (the ring errors are arcsec
against beams of arcmin; the amplitude profile moves by less than 1e-3 of
itself within the posterior).

The noise model's extensions (docs/noise.md), each off by default:
``star_tracker_corr=(sd [arcsec], length [rings])`` -- a star-tracker error correlated
over rings (AR(1), the ring blocks coupled through a banded precision:
:class:`~planck_bayes.bayes.noise.RingNoise`'s ``ar1``);
``amplitude_floor`` -- each amplitude's error sd in quadrature with that
fraction of the amplitude; ``ring_gain`` -- a gain common to a ring's
amplitudes, a ring nuisance of that prior sd. The widths as
hyperparameters: :mod:`planck_bayes.bayes.posterior.hyper` (:meth:`with_widths`).

Switches: ``ring_errors=False`` treats the detections as independent (the
honesty test shows that the posterior is then far too narrow);
``model_diameter=False`` holds each planet's disc at its mean over the
transit, the assumption behind the least-squares method's cross-scan bias
(docs/lsq.md), which the full model removes.
"""

from __future__ import annotations

import copy
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from planck_bayes.bayes.model.beam_nuisances import beam_nuisances
from planck_bayes.bayes.noise import RingNoise, second_order_columns
from planck_bayes.bayes.model.options import PosteriorOptions
from planck_bayes.bayes.model.priors import Priors, gauge_matrix, log_prior, prior_precision
from planck_bayes.bayes.model.surrogate import ForwardExpansion
from planck_bayes.detections.observations import Observations
from planck_bayes.errors import InputError
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.units import ARCSEC

__all__ = ["Posterior", "PosteriorOptions", "GLOBAL_NAMES", "RingResponses", "noise_options",
           "LogPosterior"]

GLOBAL_NAMES = CalibrationParameters.NAMES
#: Detection-evaluations per chunk of walkers in :meth:`Posterior.log_likelihood`.
CHUNK_ELEMENTS = 2**17


def noise_options(mission, config=None) -> dict:
    """The :class:`PosteriorOptions` fields of a mission's noise model: the
    correlated star tracker from its ``[noise]`` (what the simulator
    draws), the amplitude floor and the ring gain from ``[priors]``
    (``config``'s, default the mission's). Empty at the defaults."""
    n, p = mission.noise, (mission if config is None else config).priors
    out = {}
    if n.star_tracker_corr_arcsec > 0:
        out["star_tracker_corr"] = (n.star_tracker_corr_arcsec, n.star_tracker_corr_rings)
    if p.amplitude_floor_percent > 0:
        out["amplitude_floor"] = p.amplitude_floor_percent / 100.0
    if p.ring_gain_percent > 0:
        out["ring_gain"] = p.ring_gain_percent / 100.0
    return out


class RingResponses(NamedTuple):
    """The ring errors' first-order effect at the reference point."""

    j_psi: np.ndarray  #: (N, m) d(phase residual) / d(ring error)
    j_eta: np.ndarray  #: (N, m) d(ordinate) / d(ring error)
    prior_var: np.ndarray  #: (m,) [rad^2]
    nutation: np.ndarray  #: (m,) bool: the nutation's components


class LogPosterior:
    """``log_prior + log_likelihood`` as emcee calls it: one point (ndim,)
    gives a float, W points (W, ndim) an array (W,); anything not finite
    is -inf. Subclasses define ``log_prior`` and ``log_likelihood``."""

    def __call__(self, params):
        params = np.asarray(params, dtype=float)
        single = params.ndim == 1
        lp = self.log_prior(params) + self.log_likelihood(params)
        lp = np.where(np.isfinite(lp), lp, -np.inf)
        return lp[0] if single else lp


class Posterior(LogPosterior):
    """Log-posterior of the calibration, vectorised over walkers.

    Parameters
    ----------
    obs : Observations
    options : PosteriorOptions, optional
        The model's options (:mod:`planck_bayes.bayes.model.options`: the sampled
        detectors, priors, ring errors and their widths [arcsec], beams,
        drift...); default :class:`PosteriorOptions`'s.
    reference : CalibrationParameters, optional
        Where the expansions, the ring-error responses and the groups'
        peak amplitudes are built (default: zero offsets). Build it first
        at the least-squares solution, then at the posterior's mode
        (:meth:`recentred`, :meth:`mode`): see the class notes.
    reference_offsets_arcsec : array_like, shape (D, 2), optional
        Offsets [arcsec] of the sampled detectors at the reference point
        (default: zero).
    reference_drift_arcsec : array_like, shape (3, m), optional
        The drift's non-linear coefficients [arcsec] at the reference point.
    **fields
        Fields of :class:`PosteriorOptions` over ``options``
        (``Posterior(obs, detectors=("217-1",), ring_errors=False)``).

    Call it with parameters of shape (W, ndim) (or (ndim,)) in arcsec, in
    :attr:`names` order; it returns the log-posterior, shape (W,).

    Notes
    -----
    The ring errors' amplitude responses scale with each group's peak
    amplitude and with the profile's slope at the reference ordinate. Both
    must be right to a part in 1e4: Jupiter's detections respond to a
    1 arcsec ring error by up to 3000 times their noise. So the peak
    amplitudes are fitted with the ring errors marginalised (a fit under
    white noise alone is biased by the ring errors themselves, 0.2 % rms),
    and the reference must be the posterior's mode, not the least-squares
    solution, whose roll is off by arcsec and the ordinates by up to
    0.2 arcsec. With either left out the roll's posterior is 20-25 % too
    narrow once the nutation's floor is removed (docs/bayes.md).
    """

    def __init__(self, obs: Observations, options: PosteriorOptions | None = None, *,
                 reference=None, reference_offsets_arcsec=None, reference_drift_arcsec=None,
                 **fields):
        opts = PosteriorOptions() if options is None else options
        if fields:
            opts = opts.replace(**fields)
        self.options = opts
        if len(obs) == 0:
            raise InputError("detections", 0, "there are no detections to fit")
        detectors, priors, gauge = opts.detectors, opts.priors, opts.gauge
        ring_errors, model_diameter, use_amplitudes = (opts.ring_errors, opts.model_diameter,
                                                       opts.use_amplitudes)
        amplitude_floor, drift = opts.amplitude_floor, opts.drift
        # ring order: each ring's detections contiguous
        self.obs = obs = obs.subset(np.argsort(obs.ring, kind="stable"))
        self._obs_input = obs
        if amplitude_floor > 0:  # the fractional floor, in quadrature
            obs = self.obs = replace(obs, amp_err=np.hypot(obs.amp_err, amplitude_floor * np.abs(obs.amp)))
        self.star_tracker_corr = None  # (sd [rad], length [rings])
        if opts.star_tracker_corr is not None and opts.star_tracker_corr[0] > 0:
            self.star_tracker_corr = (opts.star_tracker_corr[0] * ARCSEC, opts.star_tracker_corr[1])
        self.ring_gain = float(opts.ring_gain)
        fp = obs.focal_plane
        self.priors = Priors() if priors is None else priors
        self.ring_errors, self.use_amplitudes = bool(ring_errors), bool(use_amplitudes)
        self.model_diameter = bool(model_diameter)
        self.reference = CalibrationParameters() if reference is None else reference
        self.drift = None if drift is None or drift.is_linear else drift
        m = 0 if self.drift is None else self.drift.n_extra
        self.reference_drift = (np.zeros((3, m)) if reference_drift_arcsec is None
                                else np.asarray(reference_drift_arcsec, dtype=float).reshape(3, m)
                                * ARCSEC)
        self.n_globals = 6 + 3 * m
        global_names = list(GLOBAL_NAMES) if self.drift is None else self.drift.names
        self.detectors = detectors
        self.sampled = np.array([fp.index(d) for d in self.detectors], dtype=np.int64)
        self.names = global_names + [f"{c}[{d}]" for d in self.detectors for c in ("dx", "dy")]
        self.ndim = len(self.names)
        use_gauge = gauge == "on" or (gauge == "auto" and len(self.detectors) == len(fp) > 1)
        self.gauge = gauge_matrix(fp.x[self.sampled], fp.y[self.sampled]) if use_gauge else None
        ref_off = np.zeros((len(self.sampled), 2))
        if reference_offsets_arcsec is not None:
            ref_off = np.asarray(reference_offsets_arcsec, dtype=float).reshape(
                len(self.sampled), 2) * ARCSEC
        self.reference_offsets = ref_off  # [rad]
        self.reference_params = np.concatenate([self.reference.as_vector(),
                                                self.reference_drift.ravel(), ref_off.ravel()]) / ARCSEC

        key = obs.det * max(obs.n_transits, 1) + obs.transit
        group_keys, self.groups = np.unique(key, return_inverse=True)
        self._group_transit = group_keys % max(obs.n_transits, 1)
        self.n_groups = len(group_keys)
        st, nut = opts.sigma_star_tracker_arcsec, opts.sigma_nutation_arcsec
        st = obs.sigma_star_tracker if st is None else st * ARCSEC
        nut = obs.sigma_nutation if nut is None else nut * ARCSEC
        self.sigma_star_tracker, self.sigma_nutation = float(st), float(nut)  # [rad]
        self.beams, self.beam_priors = opts.beams, opts.beam_priors
        self.width_scale = np.ones(len(fp))
        self._expand()
        w_a = 1.0 / obs.amp_err**2
        s0 = self.expansion.s0
        self.peak_amplitudes = (np.bincount(self.groups, weights=w_a * obs.amp * s0)
                                / np.bincount(self.groups, weights=w_a * s0**2))
        self.noise = self._noise(self.peak_amplitudes)
        bn = self.beam_nuisances
        fit_widths = bn is not None and len(bn.width_columns) > 0
        if self.use_amplitudes and (self.responses is not None or fit_widths):
            # the ring errors' amplitude responses scale with each group's
            # peak amplitude: the white-noise fit above is biased by the
            # ring errors themselves (0.2 % rms, up to 0.8 %, against
            # responses of up to 3000 sigma); replace it by the fit with the
            # ring errors marginalised, and rebuild. The beams' widths, where
            # they are nuisances, are fitted alike (a linearisation about the
            # nominal width would be wrong by thousands of sigma for Jupiter)
            for _ in range(int(opts.amplitude_iterations) + (2 if fit_widths else 0)):
                r_psi, r_amp = self.residuals(self.reference_params[None])
                amp, nuis = self.noise.linear_fit(r_psi, r_amp)
                self.peak_amplitudes = self.peak_amplitudes + amp[0]
                if fit_widths:
                    bn = self.beam_nuisances
                    # within 5 prior sd: far from the mode the fit can run away
                    sd = np.sqrt(bn.var[bn.width_columns])
                    self.width_scale[bn.width_detectors] = 1.0 + np.clip(
                        nuis[0, bn.width_columns], -5 * sd, 5 * sd)
                    self._expand()
                self.noise = self._noise(self.peak_amplitudes)

    def _expand(self):
        """The stand-in at the reference, the ring errors' responses and blur
        (at the widths' refits, the stand-in's geometry kept)."""
        if getattr(self, "expansion", None) is not None:
            self.expansion = self.expansion.with_width_scale(self.width_scale)
        else:
            self.expansion = ForwardExpansion(
                self.obs, sampled=self.sampled, reference=self.reference,
                reference_offsets=self.reference_offsets, model_diameter=self.model_diameter,
                groups=self.groups, beams=self.beams, width_scale=self.width_scale,
                drift=self.drift, reference_drift=self.reference_drift)
        self._ring_responses()

    def _ring_responses(self):
        """The ring errors' responses, prior variances and blur at the
        current widths."""
        e = self.expansion
        st, nut = self.sigma_star_tracker, self.sigma_nutation
        corr = 0.0 if self.star_tracker_corr is None else self.star_tracker_corr[0]
        self.responses = None
        self.blur = 0.0
        if self.ring_errors and (st > 0 or nut > 0 or corr > 0):
            # geometry only: the same for every width of the beams' refits
            if getattr(self, "_ring_jacobian", None) is None:
                self._ring_jacobian = e.ring_error_responses()
            j_psi, j_eta = self._ring_jacobian
            # a correlated star tracker without a white one: a white part
            # 1e-3 of it keeps the ring blocks' prior precision finite
            st_white = st if st > 0 or corr == 0 else 1e-3 * corr
            prior_var = np.array([st_white**2, st_white**2, nut**2 / 2, nut**2 / 2])
            keep = prior_var > 0
            self.responses = RingResponses(j_psi[:, keep], j_eta[:, keep], prior_var[keep],
                                           np.array([False, False, True, True])[keep])
            # the ring errors blur the profile: mean S'' var_eta / 2, exact
            # (with the correlated star tracker's stationary variance)
            total = prior_var + np.array([corr**2, corr**2, 0.0, 0.0])
            self.blur = 0.5 * e.s2 * np.sum(j_eta[:, keep]**2 * total[keep], axis=1)

    def _noise(self, peak):
        """The noise operator for the groups' peak amplitudes ``peak``."""
        ring, phase_var, amp_var, kw = self._noise_terms(peak)
        return RingNoise(ring, phase_var, amp_var, **kw)

    def _noise_terms(self, peak):
        """What the noise operator is built from, for the groups' peak
        amplitudes ``peak``: ``(ring, phase_var, amp_var, kw)``, the
        arguments of :class:`~planck_bayes.bayes.noise.RingNoise` (``kw``
        its keywords: the ring nuisances' responses and prior variances,
        the groups and their profile, the beams' and other nuisances)."""
        obs, e = self.obs, self.expansion
        var_a = obs.amp_err**2 if self.use_amplitudes else None
        kw = self._ring_terms(peak)
        if self.use_amplitudes:
            kw.update(groups=self.groups, profile=e.s0, group_block=self._group_transit)
        self.beam_nuisances = bn = beam_nuisances(e, peak, self.groups, self.beam_priors,
                                                  self.width_scale)
        self._shift = (0.0, 0.0)
        if bn is not None:
            kw.update(extra_psi=bn.e_psi, extra_amp=bn.e_amp, extra_var=bn.var)
            self._shift = bn.shift()
        return obs.ring, obs.phase_err**2, var_a, kw

    def _ring_terms(self, peak) -> dict:
        """The ring nuisances' keywords of the noise operator (``j_psi``,
        ``j_amp``, ``prior_var``, and ``ar1`` with the correlated star
        tracker), for the groups' peak amplitudes ``peak``: the ring errors'
        first- and second-order responses, and the ring gain; empty without
        ring nuisances."""
        obs, e = self.obs, self.expansion
        kw = {}
        if self.responses is not None:
            j_psi, j_eta, prior_var, nutation = self.responses
            k_amp = (peak[self.groups] * e.s1)[:, None] * j_eta
            # second order: S'' (deta^2 - var_eta) / 2, common to the ring
            # but not equal across its detections (the correlated star
            # tracker's part taken as if white: its second-order terms'
            # correlation across rings is left out)
            coef2 = 0.5 * peak[self.groups] * e.s2
            rings, r = np.unique(obs.ring, return_inverse=True)
            var2 = prior_var.copy()
            if self.star_tracker_corr is not None:
                var2[~nutation] += self.star_tracker_corr[0]**2
            cols2 = second_order_columns(j_eta, var2, nutation, coef2**2 / obs.amp_err**2,
                                         r, len(rings))
            k2 = coef2[:, None] * cols2
            kw = dict(j_psi=np.concatenate([j_psi, np.zeros_like(k2)], axis=1),
                      j_amp=np.concatenate([k_amp, k2], axis=1),
                      prior_var=np.concatenate([prior_var, np.ones(k2.shape[1])]))
            if self.star_tracker_corr is not None:
                kw["ar1"] = (np.nonzero(~nutation)[0], self.star_tracker_corr[0]**2,
                             self.star_tracker_corr[1])
        if self.ring_gain > 0 and self.use_amplitudes:
            # a gain common to the ring's amplitudes: response the model amplitude
            g_amp = (peak[self.groups] * e.s0)[:, None]
            if kw:
                kw["j_psi"] = np.concatenate([kw["j_psi"], np.zeros_like(g_amp)], axis=1)
                kw["j_amp"] = np.concatenate([kw["j_amp"], g_amp], axis=1)
                kw["prior_var"] = np.concatenate([kw["prior_var"], [self.ring_gain**2]])
            else:
                kw = dict(j_psi=np.zeros_like(g_amp), j_amp=g_amp, prior_var=np.array([self.ring_gain**2]))
        return kw

    def with_widths(self, sigma_star_tracker=None, sigma_nutation=None) -> "Posterior":
        """The same posterior with other ring-error widths [rad] (None:
        unchanged): the responses' prior variances and the blur rebuilt, the
        noise operator refilled with the new amplitude responses and prior
        variances (:meth:`_noise_like`: the values of a fresh build), the
        stand-in of the forward model, the reference and the groups' peak
        amplitudes shared (the hyperparameters' nodes,
        :mod:`planck_bayes.bayes.posterior.hyper`)."""
        out = copy.copy(self)
        if sigma_star_tracker is not None:
            out.sigma_star_tracker = float(sigma_star_tracker)
        if sigma_nutation is not None:
            out.sigma_nutation = float(sigma_nutation)
        out._ring_responses()
        out.noise = out._noise_like(self)
        return out

    def _noise_like(self, base) -> RingNoise:
        """The noise operator at this posterior's widths, from ``base``'s (a
        posterior that differs in its ring-error widths alone): where the
        ring errors' phase responses are the same, only the amplitude
        responses and the prior variances change, and
        :meth:`RingNoise.with_ring_amplitudes` refills ``base``'s operator
        (the same values as :meth:`_noise`'s build); otherwise it is built
        afresh."""
        a, b = self.responses, base.responses
        if (a is None or b is None or not self.use_amplitudes or a.j_psi.shape != b.j_psi.shape
                or not np.array_equal(a.nutation, b.nutation) or not np.array_equal(a.j_psi, b.j_psi)):
            return self._noise(self.peak_amplitudes)
        kw = self._ring_terms(self.peak_amplitudes)
        return base.noise.with_ring_amplitudes(kw["j_amp"], kw["prior_var"])

    # ------------------------------------------------------------------
    def split(self, params):
        """(theta [rad] (W, n_globals), offsets [rad] (W, D, 2)) from arcsec params
        (``n_globals`` = 6, plus 3 m for a non-linear drift model)."""
        p = np.atleast_2d(np.asarray(params, dtype=float)) * ARCSEC
        if p.shape[-1] != self.ndim:
            raise ValueError(f"expected {self.ndim} parameters ({', '.join(self.names)}), "
                             f"got {p.shape[-1]}")
        g = self.n_globals
        return p[:, :g], p[:, g:].reshape(p.shape[0], -1, 2)

    def model(self, params, *, exact=False):
        """Phase residuals [rad], model profiles (with the ring errors' blur)
        and ordinates [rad], each (W, N), at ``params`` [arcsec]: by the
        stand-in, or (``exact``) by the forward model itself."""
        theta, offsets = self.split(params)
        f = self.expansion.exact if exact else self.expansion
        r_psi, profile, eta = f(theta, offsets)
        return r_psi, profile + self.blur, eta

    def residuals(self, params):
        """Phase and amplitude residuals of the model, each (W, N)."""
        theta, offsets = self.split(params)
        if not self.use_amplitudes:
            return self.expansion(theta, offsets, phase_offset=self._shift[0])[0], None
        # amp - shift - c (blur + profile), c the groups' peak amplitudes,
        # formed with the profile's series
        c = self.peak_amplitudes[self.groups]
        r_psi, r_amp, _ = self.expansion(theta, offsets, scale=-c, phase_offset=self._shift[0],
                                         offset=self.obs.amp - self._shift[1] - c * self.blur)
        return r_psi, r_amp

    def replicate(self, params, rng, *, per_draw: int = 1):
        """Replicated detections at ``params`` (the posterior predictive).

        ``y_rep = y - e + d``: ``y`` the observed phases (and amplitudes),
        ``e`` the residuals at ``params`` less the linear nuisances' fit
        (:meth:`RingNoise.linear_part`: the groups' peak amplitudes and the
        beams' nuisances at their conditional mean, not drawn), ``d`` a
        draw of the errors from the likelihood's covariance
        (:meth:`RingNoise.draw`: white, and the ring errors from their
        priors).

        Parameters
        ----------
        params : array_like, shape (W, ndim) [arcsec]
        rng : numpy.random.Generator
        per_draw : int
            Replicates per parameter vector.

        Returns
        -------
        phase : ndarray, shape (W * per_draw, N) [rad]
        amplitude : ndarray, shape (W * per_draw, N) [K], or None
        """
        params = np.repeat(np.atleast_2d(np.asarray(params, dtype=float)), per_draw, axis=0)
        r_psi, r_amp = self.residuals(params)
        f_psi, f_amp = self.noise.linear_part(r_psi, r_amp)
        d_psi, d_amp = self.noise.draw(rng, len(params))
        phase = self.obs.phase - (r_psi - f_psi) + d_psi
        amp = None
        if self.use_amplitudes:
            amp = np.asarray(self.obs.amp, dtype=float) - (r_amp - f_amp) + d_amp
        return phase, amp

    def log_likelihood(self, params):
        """Log-likelihood with the nuisances marginalised, shape (W,), up
        to a constant: ``-r^T Pi r / 2``.

        Walkers are evaluated in equal chunks of at most
        :data:`CHUNK_ELEMENTS` detection-evaluations, so that every (W, N)
        temporary stays small enough to be reused from the heap and the
        cache: 64 walkers of the default mission go in two chunks of 32
        (``python benchmarks/bench_likelihood.py --chunks`` times the
        choices side by side).
        """
        params = np.atleast_2d(np.asarray(params, dtype=float))
        chunks = -(-len(params) * len(self.obs) // CHUNK_ELEMENTS)  # ceil
        chunks = max(1, min(chunks, -(-len(params) // 4)))  # at least 4 walkers a chunk
        quad = self._hot_quad if self.noise.has_hot_path else (
            lambda p: self.noise.quad(*self.residuals(p)))
        if chunks == 1:
            return -0.5 * quad(params)
        return np.concatenate([-0.5 * quad(p) for p in np.array_split(params, chunks)])

    def _hot_quad(self, params):
        """``r^T Pi r`` by the hot path: the stand-in's residuals whitened
        and stacked (:meth:`ForwardExpansion.stacked`), then the noise
        operator's :meth:`~planck_bayes.bayes.noise.RingNoise.quad_whitened`.
        Tested against ``noise.quad(*residuals(params))``."""
        theta, offsets = self.split(params)
        c = self.peak_amplitudes[self.groups]
        x = self.expansion.stacked(theta, offsets, weight=self.noise.whitening(), scale=-c,
                                   offset=self.obs.amp - self._shift[1] - c * self.blur,
                                   phase_offset=self._shift[0])
        return self.noise.quad_whitened(x)

    def log_likelihood_constant(self) -> float:
        """What :meth:`log_likelihood` leaves out: ``-logdet / 2 - (n -
        n_flat) log(2 pi) / 2`` (``n`` data values, ``n_flat`` flat-prior
        amplitudes, whose improper prior's constant is left out). With it
        the log-likelihood is normalised, comparable across the model's
        switches (:meth:`ring_loglike`)."""
        n = len(self.obs) * (2 if self.use_amplitudes else 1)
        return -0.5 * self.noise.logdet() - 0.5 * (n - self.noise.n_flat()) * np.log(2 * np.pi)

    @property
    def rings(self) -> np.ndarray:
        """The rings of :meth:`ring_loglike`'s columns, sorted."""
        return self.noise.rings

    def ring_loglike(self, params):
        """The normalised log-likelihood split by ring, shape (W, R) [nat].

        Ring ``r``'s term is the log-density of its detections given the
        parameters, the ring errors marginalised within the ring, and the
        linear nuisances (the groups' amplitudes, the beams' nuisances)
        at their conditional mean given all the detections:
        ``-(e_r^T C_r^-1 e_r + log det C_r + n_r log 2 pi) / 2``, plus a
        share, in proportion to the ring's detections, of what couples the
        rings: the nuisances' Occam factor ``-(y^T V^-1 y + log det G +
        log det V - n_flat log 2 pi) / 2``. The sum over the rings is
        ``log_likelihood(params) + log_likelihood_constant()``
        (docs/bayes.md: what this means for leave-one-ring-out).
        """
        chi2, penalty = self.noise.ring_quad(*self.residuals(params))
        noise = self.noise
        sizes = noise.ring_sizes()
        n_values = sizes * (2 if self.use_amplitudes else 1)
        own = -0.5 * (chi2 + noise.ring_logdet() + n_values * np.log(2 * np.pi))
        shared = -0.5 * (penalty + noise.shared_logdet()) + 0.5 * noise.n_flat() * np.log(2 * np.pi)
        return own + shared[:, None] * (sizes / sizes.sum())

    def apply_pi(self, r_psi, r_amp=None):
        """``Pi r`` for (W, N) phase and amplitude residuals:
        ``-(r . Pi r) / 2`` is :meth:`log_likelihood`."""
        return self.noise.apply_inverse(r_psi, r_amp)

    def log_prior(self, params):
        theta, offsets = self.split(params)
        return log_prior(self.priors, theta / ARCSEC, offsets / ARCSEC, self.gauge)


    # ------------------------------------------------------------------
    def recentred(self, params) -> "Posterior":
        """The same posterior rebuilt with its reference at ``params``
        (arcsec, :attr:`names` order), typically :meth:`mode`'s result."""
        theta, offsets = self.split(params)
        return Posterior(self._obs_input, self.options,
                         reference=CalibrationParameters.from_vector(theta[0, :6]),
                         reference_drift_arcsec=theta[0, 6:] / ARCSEC,
                         reference_offsets_arcsec=offsets[0] / ARCSEC)

    def mode(self, start=None, *, iterations=4, step=0.01):
        """The posterior's mode by Gauss-Newton, and the inverse Hessian
        there (the Laplace approximation of its covariance).

        Parameters
        ----------
        start : array_like, shape (ndim,), optional
            Starting point [arcsec] (default: the reference).
        iterations : int
            Gauss-Newton steps; the residuals are nearly linear, so two
            reach the mode to a small fraction of the posterior's sd.
        step : float
            Central-difference step of the Jacobian [arcsec].

        Returns
        -------
        x : ndarray, shape (ndim,) [arcsec]
        cov : ndarray, shape (ndim, ndim) [arcsec^2]
        """
        x = self.reference_params.copy() if start is None else np.array(start, dtype=float)
        if x.shape != (self.ndim,):
            raise ValueError(f"start must have {self.ndim} parameters, got shape {x.shape}")
        lam = prior_precision(self.priors, len(self.detectors), self.gauge,
                              n_globals=self.n_globals)
        n = self.ndim
        f = None
        for _ in range(int(iterations)):
            eye = np.eye(n) * step
            r_psi, r_amp = self.residuals(np.concatenate([x + eye, x - eye, x[None]]))
            jac = [(r_psi[:n] - r_psi[n:2 * n]) / (2 * step)]  # d residual / d param
            res = [r_psi[-1:]]
            if r_amp is not None:
                jac.append((r_amp[:n] - r_amp[n:2 * n]) / (2 * step))
                res.append(r_amp[-1:])
            u = self.apply_pi(*[np.concatenate([j, r]) for j, r in zip(jac, res)])
            hess = sum(j @ v[:n].T for j, v in zip(jac, u))
            grad = sum(j @ v[n] for j, v in zip(jac, u))
            hess = 0.5 * (hess + hess.T) + lam
            dx = -np.linalg.solve(hess, grad + lam @ x)
            # far from the mode (a start arcmin off) the full step can
            # overshoot: it is halved until the log-posterior does not drop
            # (by more than its rounding), 30 times at most
            f = self(x) if f is None else f
            for _ in range(30):
                f_new = self(x + dx)
                if f_new >= f - 1e-6:
                    break
                dx = 0.5 * dx
            x, f = x + dx, f_new
        return x, np.linalg.inv(hess)
