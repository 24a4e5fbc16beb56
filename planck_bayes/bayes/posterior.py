"""The posterior of the calibration given the detections.

Parameters (the user's edge: arcsec): the six globals ``psi_ref0``,
``psi_ref1``, ``alpha_frp0``, ``alpha_frp1``, ``rho0``, ``rho1`` and the
offsets ``dx``, ``dy`` of any chosen set of detectors (the others stay at
their nominal positions). Every detection contributes its phase and its
amplitude.

The model is the package's forward model (:mod:`planck_bayes.model.geometry`
for phase and ordinate, :func:`planck_bayes.model.photometry.disc_beam_response`
for the amplitude). For speed it is evaluated through local expansions of
that same model, built once at a reference point (the posterior's mode,
found from the least-squares solution: see :class:`Posterior`), each with a
test of its size in
tests/test_likelihood.py:

1. Detector geometry: each detector's opening angle and phase lead, as
   functions of its rolled focal-plane position and of the boresight, to
   second order about its nominal position (error below 1e-10 rad for
   offsets, boresight changes and roll-induced displacements up to
   10 arcmin). The planet's own angle and phase about the reported spin
   axis are data, computed exactly once.
2. Amplitude profile: the disc-in-beam response of each detection to third
   order in the ordinate about its reference value, within 5 arcsec of it
   (error below 1e-6 of the peak); beyond, the exact response.

Nuisances, marginalised analytically:

* the ring errors, common to every detection of a ring: the star tracker's
  error of the spin axis (two coordinates, ``noise.star_tracker_arcsec``
  each) and the nutation (two components of the tilt, ``A cos(phi)`` and
  ``A sin(phi)``, Gaussian with variance ``A^2 / 2`` each: the covariance
  of the simulator's fixed-amplitude, random-phase tilt). Their effect on
  phases and amplitudes is linearised at the reference point: a rank-4
  covariance per ring, handled by the Woodbury identity. Their
  second-order effect on the amplitude (the curvature of the beam) blurs
  the profile by its mean and adds two more ring nuisances
  (:func:`_second_order_nuisances`);
* the peak amplitude of each (detector, transit) -- unknown brightness and
  calibration -- with a flat prior, which enters linearly: it is
  marginalised jointly with the ring errors, by projecting the
  amplitude residuals off the reference profile of each group in the
  metric of the ring-error covariance (one small dense matrix per transit,
  built once).

The nuisances thus give a fixed precision matrix ``Pi`` (built once at the
reference point) and the log-likelihood is ``-r(theta)^T Pi r(theta) / 2``
with ``r`` the exact-model residuals at ``theta``; the determinant terms
are constant. The approximation is the linearisation of the nuisances'
effect at the reference point (the ring errors are arcsec against beams
of arcmin; the amplitude profile moves by less than 1e-3 of itself within
the posterior).

Switches: ``ring_errors=False`` treats the detections as independent (the
honesty test shows that the posterior is then far too narrow);
``model_diameter=False`` holds each planet's disc at its mean over the
transit, the assumption behind the least-squares method's cross-scan bias
(docs/lsq.md), which the full model removes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from planck_bayes.errors import InputError
from planck_bayes.model.geometry import (
    CalibrationParameters,
    detector_expansion,
    spin_frame,
    transit,
)
from planck_bayes.detections.observations import Observations
from planck_bayes.model.perturbations import ring_error_responses
from planck_bayes.model.photometry import disc_beam_response
from planck_bayes.bayes.priors import Priors, gauge_matrix
from planck_bayes.units import ARCSEC

__all__ = ["Posterior", "GLOBAL_NAMES"]

GLOBAL_NAMES = CalibrationParameters.NAMES
_H_GEOM = 1e-4  # step of the geometry expansion [rad]
_H_RING = 1e-7  # step of the ring-error responses [rad]
_PROFILE_RANGE = 5 * ARCSEC  # beyond this from the reference, the exact profile
_AMPLITUDE_ITERATIONS = 2  # refits of the groups' amplitudes with the ring errors


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class _Expansion:
    """Value, gradient and Hessian of a function of (dx', dy', db)."""

    v0: np.ndarray  # (D,)
    g: np.ndarray  # (D, 3)
    h: np.ndarray  # (D, 3, 3)


def _detector_expansions(x, y, boresight):
    """Second-order expansions of opening angle and lead about (x, y, b)."""
    f0, grad, hess = detector_expansion(x, y, boresight, step=_H_GEOM, order=2)
    alpha = _Expansion(f0[:, 0], grad[..., 0], hess[..., 0])
    lead = _Expansion(f0[:, 1], grad[..., 1], hess[..., 1])
    return alpha, lead


def _second_order_nuisances(j_eta, prior_var, nutation, weight, ring, n_rings, rank=1):
    """The second-order effect of the ring errors on the ordinate, as
    unit-variance ring nuisances.

    With ``z`` the ring errors in units of their sd, detection ``d`` of a
    ring sees ``deta_d = jh_d . z`` (``jh = j_eta sd``). Split ``jh_d`` into
    the ring's weighted mean ``jbar`` and the deviation ``dj_d``, written on
    the ring's ``rank`` principal directions ``e_k`` as ``t_dk``; then,
    with ``v = jbar . z`` and ``w_k = e_k . z``,

        deta_d^2 = v^2 + 2 sum_k t_dk v w_k + O(dj^2),

    the dropped terms being quadratic in the detections' spread of response
    over the ring (tests/test_likelihood.py measures their size against the
    amplitude noise). The features ``v^2`` and ``v w_k`` are quadratic forms
    ``z^T A z``; their covariance follows from the fourth moments of ``z``:
    Gaussian for the star tracker, and for the nutation -- a tilt of fixed
    amplitude towards a uniformly random direction, ``z = sqrt(2) (cos phi,
    sin phi)`` -- half the Gaussian fourth moments, so that

        cov(z^T A z, z^T B z) = 2 tr(A B)
                                - (tr A_nn tr B_nn + 2 tr(A_nn B_nn)) / 2

    (``_nn``: the nutation block). The features are uncorrelated with the
    first-order terms (odd moments vanish). Their covariance per ring,
    ``U diag(lam) U^T``, gives the columns ``features U sqrt(lam)``.

    Parameters
    ----------
    j_eta : ndarray, shape (N, m)
        d(ordinate)/d(ring error) per detection.
    prior_var : ndarray, shape (m,)
        Variances of the ring errors [rad^2].
    nutation : ndarray of bool, shape (m,)
        Which ring errors are the nutation's components.
    weight : ndarray, shape (N,)
        Importance of each detection's second-order term (its squared
        coefficient over its amplitude variance), for the ring's mean and
        principal directions.
    ring : ndarray of int, shape (N,)
        Ring index of each detection, in ``0 .. n_rings - 1``.

    Returns
    -------
    ndarray, shape (N, q)
        Each detection's ``deta^2`` response to ``q = 1 + rank``
        unit-variance nuisances of its ring [rad^2].
    """
    m = j_eta.shape[1]
    rank = min(rank, m)
    jh = j_eta * np.sqrt(prior_var)
    wsum = np.bincount(ring, weights=weight, minlength=n_rings)
    wsum = np.where(wsum > 0, wsum, 1.0)
    jbar = np.stack([np.bincount(ring, weights=weight * jh[:, k], minlength=n_rings)
                     for k in range(m)], axis=1) / wsum[:, None]
    dj = jh - jbar[ring]
    scatter = np.zeros((n_rings, m, m))
    np.add.at(scatter, ring, weight[:, None, None] * dj[:, :, None] * dj[:, None, :])
    e = np.linalg.eigh(scatter)[1][:, :, ::-1][:, :, :rank]  # (n_rings, m, rank)
    t = np.einsum("nk,nkl->nl", dj, e[ring])
    features = np.concatenate([np.ones((len(ring), 1)), 2.0 * t], axis=1)  # (N, q)
    # quadratic forms per ring: v^2 and sym(v w_k)
    a = [jbar[:, :, None] * jbar[:, None, :]]
    for k in range(rank):
        ev = e[:, :, k]
        a.append(0.5 * (jbar[:, :, None] * ev[:, None, :] + ev[:, :, None] * jbar[:, None, :]))
    a = np.stack(a, axis=1)  # (n_rings, q, m, m)
    cov = 2.0 * np.einsum("raij,rbji->rab", a, a)
    if nutation.any():
        ann = a[:, :, nutation][:, :, :, nutation]
        tr = np.einsum("raii->ra", ann)
        cov -= 0.5 * (tr[:, :, None] * tr[:, None, :] + 2.0 * np.einsum("raij,rbji->rab", ann, ann))
    lam, u = np.linalg.eigh(cov)
    root = u * np.sqrt(np.clip(lam, 0.0, None))[:, None, :]  # (n_rings, q, q)
    return np.einsum("nq,nqp->np", features, root[ring])


def _monomials(theta):
    """The globals' monomials of :meth:`Posterior._monomial_matrix`, (W, 17)."""
    p0, p1, a0, a1, r0, r1 = theta.T
    return np.stack([np.ones_like(p0), p0, p1, a0, a1, r0, r1, r0 * r0, r0 * r1, r1 * r1,
                     r0 * a0, r0 * a1, r1 * a0, r1 * a1, a0 * a0, a0 * a1, a1 * a1], axis=1)


class Posterior:
    """Log-posterior of the calibration, vectorised over walkers.

    Parameters
    ----------
    obs : Observations
    detectors : sequence of str
        Detectors whose offsets are sampled (may be empty).
    reference : CalibrationParameters, optional
        Where the expansions, the ring-error responses and the groups'
        peak amplitudes are built (default: zero offsets). Build it first
        at the least-squares solution, then at the posterior's mode
        (:meth:`recentred`, :meth:`mode`): see the class notes.
    reference_offsets : array_like, shape (D, 2), optional
        Offsets [rad] of the sampled detectors at the reference point
        (default: zero).
    priors : Priors
    ring_errors : bool
        Marginalise the ring-common star-tracker and nutation errors.
    model_diameter : bool
        Use each ring's disc of the planet (True) or the transit's mean.
    use_amplitudes : bool
        Include the amplitudes (the cross-scan information).
    gauge : {"auto", "on", "off"}
        The gauge prior (see :mod:`planck_bayes.bayes.priors`); "auto" applies it
        when every detector of the focal plane is sampled.
    sigma_star_tracker, sigma_nutation : float, optional
        Ring errors [rad]; default from the mission's noise configuration
        (``obs.sigma_pointing`` splits into these as the simulator draws).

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

    def __init__(self, obs: Observations, *, detectors=(), reference=None, priors=None,
                 ring_errors=True, model_diameter=True, use_amplitudes=True, gauge="auto",
                 sigma_star_tracker=None, sigma_nutation=None, reference_offsets=None):
        self._options = dict(detectors=detectors, priors=priors, ring_errors=ring_errors,
                             model_diameter=model_diameter, use_amplitudes=use_amplitudes,
                             gauge=gauge, sigma_star_tracker=sigma_star_tracker,
                             sigma_nutation=sigma_nutation)
        fp = obs.focal_plane
        if len(obs) == 0:
            raise InputError("detections", 0, "there are no detections to fit")
        # ring order: each ring's detections contiguous (sums by reduceat)
        obs = obs.subset(np.argsort(obs.ring, kind="stable"))
        self.obs = obs
        self.priors = Priors() if priors is None else priors
        self.ring_errors = bool(ring_errors)
        self.model_diameter = bool(model_diameter)
        self.use_amplitudes = bool(use_amplitudes)
        self.reference = CalibrationParameters() if reference is None else reference
        names = list(np.asarray(fp.names).astype(str))
        self.detectors = tuple(str(d) for d in detectors)
        for d in self.detectors:
            if d not in names:
                raise InputError("detectors", d, "not in the focal plane")
        if len(set(self.detectors)) != len(self.detectors):
            raise InputError("detectors", list(self.detectors), "repeated detector")
        self.sampled = np.array([names.index(d) for d in self.detectors], dtype=np.int64)
        self.names = list(GLOBAL_NAMES) + [f"{c}[{d}]" for d in self.detectors for c in ("dx", "dy")]
        self.ndim = len(self.names)
        if gauge not in ("auto", "on", "off"):
            raise InputError("gauge", gauge, "must be 'auto', 'on' or 'off'")
        use_gauge = gauge == "on" or (gauge == "auto" and len(self.detectors) == len(fp) > 1)
        self.gauge = gauge_matrix(fp.x[self.sampled], fp.y[self.sampled]) if use_gauge else None
        ref_off = np.zeros((len(self.sampled), 2))
        if reference_offsets is not None:
            ref_off = np.asarray(reference_offsets, dtype=float).reshape(len(self.sampled), 2)
        self.reference_offsets = ref_off
        self.reference_params = np.concatenate([self.reference.as_vector(), ref_off.ravel()]) / ARCSEC

        # --- data-only geometry: the planet about the reported spin axis
        s, q = obs.spin, obs.planet_vec
        e_n, e_t = spin_frame(s)
        q_s, q_n, q_t = (np.sum(q * s, 1), np.sum(q * e_n, 1), np.sum(q * e_t, 1))
        self._alpha_p = np.arctan2(np.hypot(q_n, q_t), q_s)
        psi_p = np.arctan2(q_t, q_n)
        self._dpsi = _wrap(obs.phase - psi_p)
        self._t = obs.t
        self._det = obs.det
        self._x = fp.x[obs.det]
        self._y = fp.y[obs.det]
        alpha_exp, lead_exp = _detector_expansions(fp.x, fp.y, obs.boresight)
        self._alpha_coef = self._coefficients(alpha_exp, obs.det)
        self._lead_coef = self._coefficients(lead_exp, obs.det)
        self._alpha_fast = self._roll_boresight_coefficients(self._alpha_coef)
        self._lead_fast = self._roll_boresight_coefficients(self._lead_coef)
        self._fast_matrix = self._monomial_matrix()
        self._offset_rows = np.flatnonzero(np.isin(obs.det, self.sampled))
        self._w_psi = 1.0 / obs.phase_err**2

        # --- reference ordinates, amplitude profile expansion
        ref = self.reference
        full = np.zeros((len(fp), 2))
        full[self.sampled] = ref_off
        x_ref, y_ref = self._x + full[obs.det, 0], self._y + full[obs.det, 1]
        psi_ref, d_alpha, rho = ref.at(obs.t)
        phase_ref, eta_ref = transit(s, q, x_ref, y_ref, boresight=obs.boresight + d_alpha,
                                     psi_ref=psi_ref, roll=rho)
        self._eta_ref = eta_ref
        key = obs.det * max(obs.n_transits, 1) + obs.transit
        self._groups, self._g = np.unique(key, return_inverse=True)
        self.n_groups = len(self._groups)
        radius = obs.radius
        if not self.model_diameter:
            mean_r = np.bincount(self._g, weights=radius) / np.bincount(self._g)
            radius = mean_r[self._g]
        sb = obs.sigma_beam
        self._radius, self._sigma_b = radius, sb
        hs = sb / 200.0
        vals = [disc_beam_response(eta_ref + k * hs, radius, sb, 1.0) for k in (-2, -1, 0, 1, 2)]
        self._s0 = vals[2]
        self._s1 = (vals[3] - vals[1]) / (2 * hs)
        self._s2 = (vals[3] - 2 * vals[2] + vals[1]) / hs**2
        self._s3 = (vals[4] - 2 * vals[3] + 2 * vals[1] - vals[0]) / (2 * hs**3)
        self._amp = obs.amp
        w_a = 1.0 / obs.amp_err**2
        c_ref = (np.bincount(self._g, weights=w_a * obs.amp * self._s0, minlength=self.n_groups)
                 / np.bincount(self._g, weights=w_a * self._s0**2, minlength=self.n_groups))
        self._c_ref = c_ref

        # --- ring errors: responses, per-ring Woodbury factors
        st, nut = (obs.sigma_star_tracker, obs.sigma_nutation)
        if sigma_star_tracker is not None:
            st = sigma_star_tracker
        if sigma_nutation is not None:
            nut = sigma_nutation
        self.sigma_star_tracker, self.sigma_nutation = float(st), float(nut)
        var_a = obs.amp_err**2
        self._rings, self._r = np.unique(obs.ring, return_inverse=True)
        self._linv = None
        self._minv = None
        self._blur = 0.0
        self._w_a = 1.0 / var_a
        self._responses = None
        if self.ring_errors and (st > 0 or nut > 0):
            j_psi, j_eta = self._ring_responses(s, q, ref, x_ref, y_ref)
            prior_var = np.array([st**2, st**2, nut**2 / 2, nut**2 / 2])
            keep = prior_var > 0
            self._responses = (j_psi[:, keep], j_eta[:, keep], prior_var[keep],
                               np.array([False, False, True, True])[keep])
        self._build_nuisances(c_ref)
        if self._responses is not None and self.use_amplitudes:
            # the ring errors' amplitude responses scale with each group's
            # peak amplitude: the white-noise fit above is biased by the
            # ring errors themselves (0.2 % rms, up to 0.8 %, against
            # responses of up to 3000 sigma); replace it by the fit with the
            # ring errors marginalised, and rebuild
            for _ in range(_AMPLITUDE_ITERATIONS):
                r_psi, r_amp = self.residuals(self.reference_params[None])
                _, u_amp = self._c_inv(r_psi, r_amp)
                c_ref = c_ref + self._group_fit(u_amp)[0]
                self._build_nuisances(c_ref)

    def _build_nuisances(self, c_ref):
        """The ring-error factors (Woodbury, per ring) and the amplitude
        projection, for the groups' peak amplitudes ``c_ref``."""
        self._c_ref = c_ref
        obs = self.obs
        n_r = len(self._rings)
        var_a = obs.amp_err**2
        if self._responses is not None:
            j_psi, j_eta, prior_var, nutation = self._responses
            k_amp = (c_ref[self._g] * self._s1)[:, None] * j_eta
            var_eta = np.sum(j_eta**2 * prior_var, axis=1)
            # second order: the ring errors blur the profile (mean
            # S'' var_eta / 2, exact) and add S'' (deta^2 - var_eta) / 2,
            # common to the ring but not equal across its detections:
            # ring nuisances from _second_order_nuisances
            self._blur = 0.5 * self._s2 * var_eta
            coef2 = 0.5 * c_ref[self._g] * self._s2
            cols2 = _second_order_nuisances(j_eta, prior_var, nutation, coef2**2 / var_a,
                                            self._r, n_r)
            k2 = coef2[:, None] * cols2
            j_psi = np.concatenate([j_psi, np.zeros_like(k2)], axis=1)
            k_amp = np.concatenate([k_amp, k2], axis=1)
            prior_var = np.concatenate([prior_var, np.ones(k2.shape[1])])
            m = len(prior_var)
            mat = np.zeros((n_r, m, m))
            np.add.at(mat, self._r, j_psi[:, :, None] * j_psi[:, None, :] * self._w_psi[:, None, None])
            if self.use_amplitudes:
                np.add.at(mat, self._r, k_amp[:, :, None] * k_amp[:, None, :] / var_a[:, None, None])
            mat += np.diag(1.0 / prior_var)
            self._linv = np.linalg.inv(np.linalg.cholesky(mat))  # (n_r, m, m)
            self._minv = np.einsum("rki,rkj->rij", self._linv, self._linv)  # M^-1
            self._jw_psi = j_psi * self._w_psi[:, None]
            self._kw_amp = k_amp / var_a[:, None]
            self._m = m
            # sparse (ring x component, detection) matrices: b = P r sums each
            # ring's weighted residuals; P^T maps M^-1 b back to detections
            rows = (self._r[:, None] * m + np.arange(m)).ravel()
            cols = np.repeat(np.arange(len(self._r)), m)
            shape = (n_r * m, len(self._r))
            self._p_psi = sparse.csr_matrix((self._jw_psi.ravel(), (rows, cols)), shape=shape)
            self._p_amp = sparse.csr_matrix((self._kw_amp.ravel(), (rows, cols)), shape=shape)
            self._p_psi_t = self._p_psi.T.tocsr()
            self._p_amp_t = self._p_amp.T.tocsr()
            # unweighted responses (detection, ring x component) and the prior
            # precision, for the stable form of the quadratic
            self._q_psi = sparse.csr_matrix((j_psi.ravel(), (cols, rows)), shape=shape[::-1])
            self._q_amp = sparse.csr_matrix((k_amp.ravel(), (cols, rows)), shape=shape[::-1])
            self._p_inv = np.tile(1.0 / prior_var, n_r)[:, None]
        if self.use_amplitudes:
            self._build_amplitude_projection(obs)


    def _build_amplitude_projection(self, obs):
        """Cholesky factors of the Gram matrix of the groups' reference
        profiles in the metric C^-1 (C: white noise plus ring errors), one
        block per transit (groups of different transits share no ring)."""
        s0, wa = self._s0, self._w_a
        n_g = self.n_groups
        gram = np.bincount(self._g, weights=wa * s0 * s0, minlength=n_g)
        group_transit = self._groups % max(obs.n_transits, 1)
        blocks = []
        if self._linv is not None:
            v = np.einsum("nk,nlk->nl", self._kw_amp * s0[:, None], self._linv[self._r])
        for t in np.unique(group_transit):
            idx = np.nonzero(group_transit == t)[0]
            block = np.diag(gram[idx])
            if self._linv is not None:
                local = -np.ones(n_g, dtype=np.int64)
                local[idx] = np.arange(len(idx))
                det_in = np.nonzero(np.isin(self._g, idx))[0]
                for r in np.unique(self._r[det_in]):
                    members = det_in[self._r[det_in] == r]
                    gl = local[self._g[members]]
                    vv = v[members]
                    np.add.at(block, (gl[:, None], gl[None, :]), -(vv @ vv.T))
            blocks.append((idx, np.linalg.inv(np.linalg.cholesky(block))))
        self._c_blocks = blocks

    def _ring_responses(self, s, q, ref, x, y):
        """d(phase, eta)/d(ring error) (star tracker, nutation) for
        detectors at (x, y): :func:`~planck_bayes.model.perturbations.ring_error_responses`."""
        psi_ref, d_alpha, rho = ref.at(self._t)
        return ring_error_responses(s, q, x, y, boresight=self.obs.boresight + d_alpha,
                                    psi_ref=psi_ref, roll=rho, step=_H_RING)

    # ------------------------------------------------------------------
    def recentred(self, params) -> "Posterior":
        """The same posterior rebuilt with its reference at ``params``
        (arcsec, :attr:`names` order), typically :meth:`mode`'s result."""
        theta, offsets = self.split(params)
        return Posterior(self.obs, reference=CalibrationParameters.from_vector(theta[0]),
                         reference_offsets=offsets[0], **self._options)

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
        lam = self.priors.precision(len(self.detectors), self.gauge)
        for _ in range(int(iterations)):
            eye = np.eye(self.ndim) * step
            r_psi, r_amp = self.residuals(np.concatenate([x + eye, x - eye, x[None]]))
            n = self.ndim
            j_psi = (r_psi[:n] - r_psi[n:2 * n]) / (2 * step)  # d residual / d param
            u_psi, u_amp = self.apply_pi(np.concatenate([j_psi, r_psi[-1:]]),
                                         None if r_amp is None else
                                         np.concatenate([(r_amp[:n] - r_amp[n:2 * n]) / (2 * step),
                                                         r_amp[-1:]]))
            hess = j_psi @ u_psi[:n].T
            grad = j_psi @ u_psi[n]
            if r_amp is not None:
                j_amp = (r_amp[:n] - r_amp[n:2 * n]) / (2 * step)
                hess = hess + j_amp @ u_amp[:n].T
                grad = grad + j_amp @ u_amp[n]
            hess = 0.5 * (hess + hess.T) + lam
            x = x - np.linalg.solve(hess, grad + lam @ x)
        return x, np.linalg.inv(hess)

    def split(self, params):
        """(theta [rad] (W, 6), offsets [rad] (W, D, 2)) from arcsec params."""
        p = np.atleast_2d(np.asarray(params, dtype=float)) * ARCSEC
        if p.shape[-1] != self.ndim:
            raise ValueError(f"expected {self.ndim} parameters ({', '.join(self.names)}), "
                             f"got {p.shape[-1]}")
        return p[:, :6], p[:, 6:].reshape(p.shape[0], -1, 2)

    def model(self, params):
        """Residuals of the phases [rad] and model amplitude profiles.

        Returns
        -------
        r_psi : ndarray, shape (W, N)
            Observed minus model phase.
        profile : ndarray, shape (W, N)
            Disc-in-beam response per unit brightness at the model ordinate.
        eta : ndarray, shape (W, N)
        """
        theta, offsets = self.split(params)
        t = self._t
        moved = offsets.shape[1] and np.any(offsets)
        every = moved and len(self._offset_rows) == len(t)  # nothing left at nominal
        if not every and np.max(np.abs(theta[:, 4]) + np.abs(theta[:, 5]) * np.max(np.abs(t))) < 1e-3:
            # phase residual and ordinate of the detectors at nominal are
            # quadratic in the globals: one matrix product for all walkers;
            # the sampled detectors' detections by the general series
            out = _monomials(theta) @ self._fast_matrix
            n = len(t)
            r_psi, eta = out[:, :n], out[:, n:]
            if moved:
                rows = self._offset_rows
                alpha_d, lead = self._general(theta, offsets, rows)
                r_psi[:, rows] = self._dpsi[rows] + lead - (theta[:, 0:1] + theta[:, 1:2] * t[rows])
                eta[:, rows] = self._alpha_p[rows] - alpha_d
            return self._profile(r_psi, eta)
        alpha_d, lead = self._general(theta, offsets if moved else offsets[:, :0], slice(None))
        return self._finish(alpha_d, lead, theta[:, 0:1] + theta[:, 1:2] * t)

    def _general(self, theta, offsets, rows):
        """Opening angle and phase lead of the detections ``rows`` by the
        second-order series in the rolled offsets and the boresight."""
        t = self._t[rows]
        d_alpha = theta[:, 2:3] + theta[:, 3:4] * t
        rho = theta[:, 4:5] + theta[:, 5:6] * t
        x0, y0 = self._x[rows], self._y[rows]
        x, y = x0, y0
        if offsets.shape[1]:
            n_det = len(self.obs.focal_plane)
            full = np.zeros((theta.shape[0], n_det, 2))
            full[:, self.sampled] = offsets
            det = self._det[rows]
            x = x + full[:, det, 0]
            y = y + full[:, det, 1]
        if np.max(np.abs(rho)) < 1e-2:
            r2 = rho * rho
            cr = 1.0 - r2 / 2 + r2 * r2 / 24
            sr = rho * (1.0 - r2 / 6 + r2 * r2 / 120)
        else:
            cr, sr = np.cos(rho), np.sin(rho)
        dx = x * cr + y * sr - x0
        dy = -x * sr + y * cr - y0
        db = np.broadcast_to(d_alpha, dx.shape)
        prods = (dx, dy, db, dx * dx, dy * dy, db * db, dx * dy, dx * db, dy * db)
        alpha_d = self._series(tuple(c[rows] for c in self._alpha_coef), prods)
        lead = self._series(tuple(c[rows] for c in self._lead_coef), prods)
        return alpha_d, lead

    def _finish(self, alpha_d, lead, psi_ref):
        return self._profile(self._dpsi + lead - psi_ref, self._alpha_p - alpha_d)

    def _profile(self, r_psi, eta):
        de = eta - self._eta_ref
        profile = self._s0 + self._blur + de * (self._s1 + de * (self._s2 / 2 + de * self._s3 / 6))
        far = np.abs(de) > _PROFILE_RANGE
        if far.any():  # outside the expansion's range: the exact profile
            cols = np.nonzero(far)[1]
            blur = self._blur if np.ndim(self._blur) == 0 else self._blur[cols]
            profile[far] = disc_beam_response(eta[far], self._radius[cols], self._sigma_b[cols],
                                              1.0) + blur
        return r_psi, profile, eta

    @staticmethod
    def _coefficients(e: _Expansion, det):
        """Per-detection coefficients of the second-order series in
        (dx, dy, db, dx^2, dy^2, db^2, dx dy, dx db, dy db)."""
        g, h = e.g[det], e.h[det]
        return (e.v0[det], g[:, 0], g[:, 1], g[:, 2], 0.5 * h[:, 0, 0], 0.5 * h[:, 1, 1],
                0.5 * h[:, 2, 2], h[:, 0, 1], h[:, 0, 2], h[:, 1, 2])

    def _roll_boresight_coefficients(self, coef):
        """The same series with the detectors at nominal, as a polynomial in
        the roll and the boresight change to second order: with
        dx = y rho - x rho^2/2, dy = -x rho - y rho^2/2, db = d_alpha
        (third-order terms below 1e-11 rad for |rho| < 1e-3 rad)."""
        v0, gx, gy, gb, hxx, hyy, hbb, hxy, hxb, hyb = coef  # h_ii are H_ii / 2
        x, y = self._x, self._y
        return (v0, gx * y - gy * x, gb,
                -(gx * x + gy * y) / 2 + hxx * y * y + hyy * x * x - hxy * x * y,
                hxb * y - hyb * x, hbb)

    @staticmethod
    def _fast(coef, rho, d_alpha):
        v0, c_r, c_a, c_rr, c_ra, c_aa = coef
        return v0 + rho * (c_r + rho * c_rr + d_alpha * c_ra) + d_alpha * (c_a + d_alpha * c_aa)

    def _monomial_matrix(self):
        """B such that ``_monomials(theta) @ B`` is ``[r_psi, eta]`` with
        the detectors at nominal: :meth:`_fast` of the roll and boresight
        series, with ``rho = rho0 + rho1 t`` and ``d_alpha = a0 + a1 t``
        expanded into the globals' monomials."""
        t = self._t
        one = np.ones_like(t)

        def rows(coef, sign):
            v0, c_r, c_a, c_rr, c_ra, c_aa = coef
            # monomials: 1, p0, p1, a0, a1, r0, r1, r0^2, r0 r1, r1^2, r0 a0,
            # r0 a1, r1 a0, r1 a1, a0^2, a0 a1, a1^2
            return sign * np.stack([v0, 0 * one, 0 * one, c_a, c_a * t, c_r, c_r * t,
                                    c_rr, 2 * c_rr * t, c_rr * t * t, c_ra, c_ra * t, c_ra * t,
                                    c_ra * t * t, c_aa, 2 * c_aa * t, c_aa * t * t])

        psi = rows(self._lead_fast, 1.0)
        psi[0] += self._dpsi
        psi[1] -= one
        psi[2] -= t
        eta = rows(self._alpha_fast, -1.0)
        eta[0] += self._alpha_p
        return np.concatenate([psi, eta], axis=1)

    @staticmethod
    def _series(coef, prods):
        out = coef[0] + coef[1] * prods[0]
        for c, p in zip(coef[2:], prods[1:]):
            out = out + c * p
        return out

    def log_likelihood(self, params):
        """Log-likelihood with the nuisances marginalised, shape (W,),
        up to a constant: ``-r^T Pi r / 2``.

        Computed in the stable form ``min over the nuisances of the
        chi-square plus their prior term`` (a sum of positive terms): first
        the groups' amplitudes at their generalised-least-squares values,
        then the ring errors at their conditional means."""
        r_psi, r_amp = self.residuals(params)
        if self._linv is None:
            if self.use_amplitudes:
                r_amp = r_amp - self._group_fit(r_amp * self._w_a)[:, self._g] * self._s0
            return -0.5 * self._stable_quad(r_psi, r_amp)
        w_count = r_psi.shape[0]
        b_psi = self._p_psi @ r_psi.T
        if not self.use_amplitudes:
            return -0.5 * self._stable_quad(r_psi, None, b_psi)
        b_amp = self._p_amp @ r_amp.T
        mb = np.matmul(self._minv, (b_psi + b_amp).reshape(-1, self._m, w_count)).reshape(b_psi.shape)
        u_amp = r_amp * self._w_a - (self._p_amp_t @ mb).T
        r_amp = r_amp - self._group_fit(u_amp)[:, self._g] * self._s0
        return -0.5 * self._stable_quad(r_psi, r_amp, b_psi)

    def _group_fit(self, u_amp):
        """Gram^-1 S^T C^-1 r: the groups' amplitude corrections, (W, G)."""
        w_count, n_g = u_amp.shape[0], self.n_groups
        gi = (self._g + n_g * np.arange(w_count)[:, None]).ravel()
        y = np.bincount(gi, weights=(u_amp * self._s0).ravel(),
                        minlength=w_count * n_g).reshape(w_count, n_g)
        coef = np.zeros_like(y)
        for idx, linv in self._c_blocks:
            coef[:, idx] = (y[:, idx] @ linv.T) @ linv
        return coef

    def _stable_quad(self, r_psi, r_amp, b_psi=None):
        """r^T C^-1 r as (r - J u)^T N^-1 (r - J u) + u^T P^-1 u at u = M^-1 b."""
        if self._linv is None:
            chi2 = np.sum(r_psi**2 * self._w_psi, axis=1)
            if r_amp is not None:
                chi2 = chi2 + np.sum(r_amp**2 * self._w_a, axis=1)
            return chi2
        b = self._p_psi @ r_psi.T if b_psi is None else b_psi
        if r_amp is not None:
            b = b + self._p_amp @ r_amp.T
        w_count = r_psi.shape[0]
        u = np.matmul(self._minv, b.reshape(-1, self._m, w_count)).reshape(b.shape)
        e_psi = r_psi - (self._q_psi @ u).T
        chi2 = np.sum(e_psi**2 * self._w_psi, axis=1) + np.sum(u * u * self._p_inv, axis=0)
        if r_amp is not None:
            e_amp = r_amp - (self._q_amp @ u).T
            chi2 = chi2 + np.sum(e_amp**2 * self._w_a, axis=1)
        return chi2

    def _ring_sums(self, r_psi, r_amp):
        """b = J^T N^-1 r per ring and M^-1 b, each (rings * m, W)."""
        b = self._p_psi @ r_psi.T
        if r_amp is not None:
            b = b + self._p_amp @ r_amp.T
        w_count = r_psi.shape[0]
        bb = b.reshape(-1, self._m, w_count)
        # M^-1 b as L^-T (L^-1 b): the explicit M^-1 loses digits that the
        # cancellations in C^-1 r (terms 1e7 times the result) expose
        lb = np.matmul(self._linv, bb)
        mb = np.matmul(np.swapaxes(self._linv, 1, 2), lb).reshape(b.shape)
        return b, mb

    def _c_inv(self, r_psi, r_amp):
        """C^-1 applied to residual vectors (white noise plus ring errors)."""
        u_psi = r_psi * self._w_psi
        u_amp = None if r_amp is None else r_amp * self._w_a
        if self._linv is not None:
            _, mb = self._ring_sums(r_psi, r_amp)
            u_psi = u_psi - (self._p_psi_t @ mb).T
            if r_amp is not None:
                u_amp = u_amp - (self._p_amp_t @ mb).T
        return u_psi, u_amp

    def apply_pi(self, r_psi, r_amp=None):
        """``Pi r``: the precision of the residuals with every nuisance
        marginalised, applied to (W, N) phase and amplitude residuals.
        ``-(r . Pi r) / 2`` is :meth:`log_likelihood`."""
        u_psi, u_amp = self._c_inv(r_psi, r_amp if self.use_amplitudes else None)
        if self.use_amplitudes:
            coef = self._group_fit(u_amp)
            c_psi, c_amp = self._c_inv(np.zeros_like(r_psi), coef[:, self._g] * self._s0)
            u_psi, u_amp = u_psi - c_psi, u_amp - c_amp
        return u_psi, u_amp

    def residuals(self, params):
        """Phase and amplitude residuals of the model, each (W, N)."""
        r_psi, profile, _ = self.model(params)
        r_amp = self._amp - self._c_ref[self._g] * profile if self.use_amplitudes else None
        return r_psi, r_amp

    def log_prior(self, params):
        theta, offsets = self.split(params)
        return self.priors.log_prior(theta / ARCSEC, offsets / ARCSEC, self.gauge)

    def __call__(self, params):
        params = np.asarray(params, dtype=float)
        single = params.ndim == 1
        lp = self.log_prior(params) + self.log_likelihood(params)
        lp = np.where(np.isfinite(lp), lp, -np.inf)
        return lp[0] if single else lp
